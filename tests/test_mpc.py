"""MPC: QP against independent solvers, observer poles, start-up, bounds, fallback, closed loop."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from magcarrier.control.disturbances import Disturbances, Meniscus, Sampling, apparent_weight
from magcarrier.control.mpc import MPC, observer_gains
from magcarrier.control.simulator import System, simulate
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError

DT = 1.0 / 30.0
PAPER = System.build("paper")


def reference_plan(mpc: MPC, e0: float, lo: float, hi: float, x_prev: float = 0.0):
    """The first step's QP (no latency, no disturbance, still reference) as a bounded
    least-squares problem in the commands, solved by scipy (independent of OSQP)."""
    n = mpc.horizon
    u_ref = mpc.length_scale / (DT * mpc.gain)  # the command moving ℓ in one frame
    s = np.tril(np.ones((n, n)))
    d = np.eye(n) - np.eye(n, k=-1)
    c = np.full(n, e0 / mpc.length_scale)
    e1 = np.zeros(n)
    e1[0] = x_prev / u_ref
    A = np.vstack([s, np.sqrt(mpc.input_weight) * np.eye(n), np.sqrt(mpc.rate_weight) * d])
    b = np.concatenate([-c, np.zeros(n), np.sqrt(mpc.rate_weight) * e1])
    return lsq_linear(A, b, bounds=(lo / u_ref, hi / u_ref), tol=1e-12).x * u_ref


# a weak plant (full output moves 33 µm per frame) so that the bounds become active
WEAK = {"gain": 1e-3, "u_max": 1.0, "latency_frames": 0, "time_limit": np.inf, "tolerance": 1e-8}


@pytest.mark.parametrize("e0", [3e-6, -20e-6, 100e-6, -500e-6])
def test_first_plan_equals_bounded_least_squares(e0):
    mpc = MPC(**WEAK)
    st = mpc.init_state(())
    st, u = mpc.step(st, 0.0, e0, DT)
    want = reference_plan(mpc, e0, -mpc.u_max, mpc.u_max)
    np.testing.assert_allclose(st.plan, want, atol=1e-4 * mpc.u_max)
    assert u == pytest.approx(want[0], abs=1e-4 * mpc.u_max)
    assert -mpc.u_max <= u <= mpc.u_max
    assert np.sign(u) == -np.sign(e0)  # drive toward the reference


def test_a_large_error_saturates_the_command():
    mpc = MPC(**WEAK)
    st, u = mpc.step(mpc.init_state(()), 1e-3, 0.0, DT)
    assert u == pytest.approx(mpc.u_max, rel=1e-4)
    assert np.all(st.plan[:5] == pytest.approx(mpc.u_max, rel=1e-4))


def test_observer_poles_are_the_double_pole_asked_for():
    l1, l2 = observer_gains(DT, 0.3)
    m = np.array([[1 - l1, DT], [-l2 / DT, 1.0]])
    np.testing.assert_allclose(np.linalg.eigvals(m), np.exp(-DT / 0.3), rtol=1e-6)


def _open_loop(mpc: MPC, d: float, frames: int, noise: float = 0.0, seed: int = 0):
    """The MPC on a bare integrator ``p += h·(g·u + d)`` with a camera ``L`` frames late
    (the first frame shown until then, as in the simulator); the states after each step."""
    rng = np.random.default_rng(seed)
    lag, p, shown, states = mpc.latency_frames, 0.0, [], []
    st = mpc.init_state(())
    for k in range(frames):
        shown.append(p + noise * rng.standard_normal())
        st, u = mpc.step(st, 0.0, shown[max(k - lag, 0)], DT)
        states.append(st)
        p += DT * (mpc.gain * u + d)
    return states


@pytest.mark.parametrize("lag", [0, 1, 3])
def test_frames_startup_recovers_a_constant_disturbance_from_two_frames(lag):
    """Without noise the fit's line through two frames is the disturbance exactly; the
    observer alone, started from zero, is still far from it."""
    d = 250e-6  # m/s, the meniscus's pull at the wall test's start
    mpc = MPC(gain=1.0, u_max=1.0, latency_frames=lag, time_limit=np.inf, tolerance=1e-8)
    states = _open_loop(mpc, d, lag + 4)
    assert states[lag].dist == 0.0  # one frame: the prior
    for st in states[lag + 1 :]:
        assert st.dist == pytest.approx(d, rel=1e-9)
    zero = _open_loop(replace(mpc, startup="zero"), d, lag + 4)
    assert zero[-1].dist < 0.5 * d


def test_frames_startup_spread_falls_with_the_frames_and_hands_over():
    """With 1 µm noise the fit's spread after n frames is σ·sqrt(12/(n(n²-1)))/h (a line's
    slope); after the window the observer continues from the fit."""
    d, sigma, n = 100e-6, 1e-6, 9
    mpc = MPC(gain=1.0, u_max=1.0, time_limit=np.inf, startup_frames=n)
    ends = np.array([_open_loop(mpc, d, n + 1, sigma, seed)[n].dist for seed in range(200)])
    want = sigma * np.sqrt(12.0 / (n * (n * n - 1))) / DT
    assert np.std(ends) == pytest.approx(want, rel=0.2)
    assert np.mean(ends) == pytest.approx(d, abs=3 * want / np.sqrt(ends.size))
    after = _open_loop(mpc, d, n + 10, sigma)
    assert all(st.dist == pytest.approx(d, abs=5 * want) for st in after[n:])


def test_model_startup_starts_from_the_meniscus_velocity():
    men = Meniscus()
    mpc = MPC.for_system(PAPER, startup="model", meniscus=men, time_limit=np.inf)
    assert mpc.particle is PAPER.model_particle
    y = np.array([1.5e-3, -1.0e-3])  # the wall test's start
    st, _ = mpc.step(mpc.init_state((2,)), y, y, DT)
    c = PAPER.model_particle.drag_coefficient
    want = men.force(y, apparent_weight(PAPER.model_particle)) / c
    np.testing.assert_allclose(st.dist, want, rtol=1e-12)
    assert np.hypot(*want) > 200e-6  # the pull the estimate would otherwise learn slowly


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"startup": "guess"}, "startup"),
        ({"startup": "model"}, "meniscus"),
        ({"startup": "model+frames"}, "meniscus"),
        ({"startup_frames": 1}, "startup_frames"),
        ({"meniscus": Meniscus()}, "particle"),
    ],
)
def test_startup_options_are_validated(kw, name):
    with pytest.raises(ParameterError, match=name):
        MPC(gain=1.0, **kw)


def _start_deviation(controller, seeds=(0, 1, 2)):
    """Largest distance to the reference in the first second of the wall test (58 µm/s,
    meniscus on, 1 µm noise, nominal paper plant), per seed."""
    from magcarrier.experiments._common import planned

    _, path = planned("wall_goal")
    full = Trajectory.from_path(path, speed=58e-6)
    keep = full.t <= 1.5
    traj = Trajectory(full.t[keep], full.pos[keep], full.vel[keep])
    dist = Disturbances(meniscus=Meniscus(), noise_std=1e-6)
    res = simulate(traj, controller, PAPER, disturbances=dist, seed=list(seeds), settle_time=0.0)
    err = np.hypot(*np.moveaxis(res.pos - res.ref, -1, 0))  # (n, B)
    return err[res.t <= 1.0].max(axis=0)


def test_wall_start_is_no_worse_than_the_pid():
    """Started from zero the MPC's estimate lets the meniscus pull the particle ~44 µm away
    (2.5× the PID); the frames fit brings it to the PID's, the meniscus model below it."""
    from magcarrier.control.gains import controller_from_gains
    from magcarrier.experiments._common import gain_set

    pid = _start_deviation(controller_from_gains("pid", gain_set("tuned", "pid"), PAPER))
    mpc = {
        s: _start_deviation(
            MPC.for_system(PAPER, time_limit=np.inf, startup=s,
                           **({"meniscus": Meniscus()} if s.startswith("model") else {}))
        )
        for s in ("zero", "frames", "model+frames")
    }  # fmt: skip
    assert np.all(mpc["zero"] > 2.0 * pid)
    assert np.mean(mpc["frames"]) <= np.mean(pid)
    assert np.all(mpc["model+frames"] < 0.5 * pid)


def test_for_system_uses_the_models_gain():
    mpc = MPC.for_system(PAPER)
    assert mpc.gain == pytest.approx(PAPER.plant.gain)  # K = a·b/c, (m/s)/A
    assert mpc.u_max == pytest.approx(PAPER.i_max)
    assert MPC.for_system(PAPER, max_duty=0.5).u_max == pytest.approx(0.5 * PAPER.i_max)
    full = System.build("full")
    m2 = MPC.for_system(full, Sampling(latency_frames=2))
    assert m2.gain == pytest.approx(1.0 / full.model_particle.drag_coefficient)
    assert m2.latency_frames == 2
    assert m2.actuation is full.actuation


def test_force_bounds_are_single_coil_pulls_at_the_current_cap():
    full = System.build("full")
    mpc = MPC.for_system(full, max_duty=0.8)
    p = np.array([[0.0, 0.0], [1e-3, -0.5e-3]])
    lo, hi = mpc.bounds(p)
    uf = full.actuation.unit_force(p, full.model_particle)
    cap2 = (full.i_max * 0.8) ** 2
    np.testing.assert_allclose(hi[:, 0], uf[:, 0, 0] * cap2)
    np.testing.assert_allclose(lo[:, 1], uf[:, 3, 1] * cap2)
    assert np.all(lo < 0) and np.all(hi > 0)
    # at the centre the four pulls are equal by symmetry
    assert hi[0, 0] == pytest.approx(-lo[0, 0], rel=1e-6)
    assert hi[0, 0] == pytest.approx(hi[0, 1], rel=1e-6)


def test_batch_equals_single_runs():
    mpc = MPC.for_system(PAPER, time_limit=np.inf)
    refs = np.array([[10e-6, -5e-6], [0.0, 30e-6], [-200e-6, 1e-6]])
    sb = mpc.init_state((3, 2))
    singles = [mpc.init_state((2,)) for _ in range(3)]
    for k in range(20):
        y = refs * (1 - np.exp(-k / 10.0)) * 0.5
        sb, ub = mpc.step(sb, refs, y, DT)
        for j in range(3):
            singles[j], uj = mpc.step(singles[j], refs[j], y[j], DT)
            np.testing.assert_allclose(ub[j], uj, rtol=1e-3, atol=1e-6 * mpc.u_max)


def test_time_limit_falls_back_to_the_shifted_plan_and_counts_it():
    mpc = MPC.for_system(PAPER, time_limit=np.inf)
    st = mpc.init_state((2,))
    st, _ = mpc.step(st, [50e-6, 0.0], [0.0, 0.0], DT)
    plan = st.plan.copy()
    starved = MPC.for_system(PAPER, time_limit=1e-9)
    st2 = st._replace(qp=None)  # a new solver with the tiny budget
    st2, u = starved.step(st2, [50e-6, 0.0], [0.0, 0.0], DT)
    assert st2.fallback.all()
    assert st2.fallbacks.tolist() == [1, 1]
    np.testing.assert_allclose(u, plan[1])
    st3, u3 = starved.step(st2, [50e-6, 0.0], [0.0, 0.0], DT)
    assert st3.fallbacks.tolist() == [2, 2]
    np.testing.assert_allclose(u3, plan[2])


def _wall_run(mpc, force_scale=1.0, latency=1):
    system = System.build("paper")
    if force_scale != 1.0:
        system = replace(system, plant=replace(system.plant, force_scale=force_scale))
    path = np.array([[0.0, 0.0], [0.3e-3, 0.0]])
    traj = Trajectory.from_path(path, speed=100e-6)
    dist = Disturbances(noise_std=1e-6)
    res = simulate(
        traj,
        mpc,
        system,
        disturbances=dist,
        seed=[0, 1, 2],
        settle_time=3.0,
        sampling=Sampling(latency_frames=latency),
    )
    return res, res.metrics()


def test_closed_loop_is_offset_free_under_force_mismatch():
    mpc = MPC.for_system(PAPER, time_limit=np.inf)
    res, m = _wall_run(mpc, force_scale=0.6)
    assert m.reached.all()
    assert np.all(m.sse < 2e-6)
    # without the disturbance estimate (a very slow observer) the ramp lags
    slow = MPC.for_system(PAPER, time_limit=np.inf, observer_time=1e4)
    _, m_slow = _wall_run(slow, force_scale=0.6)
    assert np.all(m.ise.sum(-1) < m_slow.ise.sum(-1))
    assert np.isnan(res.gains["kp"]).all()
    assert not res.info["diverged"].any()


def test_latency_in_the_model_helps_with_a_latent_camera():
    with_lat = MPC.for_system(PAPER, Sampling(latency_frames=3), time_limit=np.inf)
    without = MPC.for_system(PAPER, latency_frames=0, time_limit=np.inf)
    _, m1 = _wall_run(with_lat, latency=3)
    _, m0 = _wall_run(without, latency=3)
    assert m1.ise.sum() < m0.ise.sum()


def test_meniscus_and_full_model():
    full = System.build("full")
    mpc = MPC.for_system(full, time_limit=np.inf)
    path = np.array([[0.0, 0.0], [0.2e-3, 0.2e-3]])
    traj = Trajectory.from_path(path, speed=100e-6)
    res = simulate(traj, mpc, full, disturbances=Disturbances(meniscus=Meniscus()), settle_time=2.0)
    m = res.metrics()
    assert m.reached.all()
    assert float(m.sse[0]) < 3e-6


def test_state_requires_the_xy_axis_with_a_map():
    mpc = MPC.for_system(System.build("full"))
    with pytest.raises(ParameterError, match="batch_shape"):
        mpc.init_state((3,))


def test_bumpless_holds_the_output():
    mpc = MPC.for_system(PAPER, time_limit=np.inf)
    st = mpc.bumpless(mpc.init_state((2,)), [0.0, 0.0], [0.0, 0.0], [0.3, -0.2])
    assert st.dist.tolist() == pytest.approx([-0.3 * mpc.gain, 0.2 * mpc.gain])
    assert np.all(st.steps >= mpc.latency_frames + mpc.startup_frames)  # no start-up fit
    st, u = mpc.step(st, [0.0, 0.0], [0.0, 0.0], DT)
    np.testing.assert_allclose(u, [0.3, -0.2], atol=0.05)  # keeps cancelling d


@pytest.mark.parametrize(
    "kw",
    [
        {"gain": 0.0},
        {"u_max": -1.0},
        {"u_max": np.inf},
        {"horizon": 0},
        {"horizon": 101},
        {"length_scale": 0.0},
        {"input_weight": -1.0},
        {"rate_weight": np.nan},
        {"latency_frames": 11},
        {"observer_time": 0.0},
        {"i_max": 0.0},
        {"max_duty": 0.0},
        {"max_duty": 1.5},
        {"time_limit": 0.0},
        {"time_limit": np.nan},
        {"max_iter": 1},
        {"tolerance": 0.0},
    ],
)
def test_invalid_parameters_name_the_parameter(kw):
    (name,) = kw
    args = {"gain": 1.0, **kw}
    with pytest.raises(ParameterError, match=name):
        MPC(**args)


def test_actuation_and_particle_go_together():
    full = System.build("full")
    with pytest.raises(ParameterError, match="particle"):
        MPC(gain=1.0, actuation=full.actuation)


def test_step_rejects_a_bad_dt():
    mpc = MPC.for_system(PAPER)
    with pytest.raises(ParameterError, match="dt"):
        mpc.step(mpc.init_state(()), 0.0, 0.0, 0.0)


def test_cli_simulate_with_mpc(capsys):
    import json

    from magcarrier.cli import main

    code = main(
        [
            "simulate",
            "--scene",
            "straight",
            "--controller",
            "mpc",
            "--speed",
            "1e-3",
            "--settle",
            "3",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["reached"] and not out["collided"]
    assert out["sse_um"] < 3.0, {k: v for k, v in out.items() if k != "gains"}


def test_rig_controller_builds_the_mpc():
    from magcarrier.rig.run.session import rig_controller

    mpc = rig_controller("mpc", i_max=0.5)
    assert isinstance(mpc, MPC)
    assert mpc.i_max == 0.5 and mpc.current_output
    assert mpc.time_limit == pytest.approx(3e-3)
    assert rig_controller("mpc", {"horizon": 8}).horizon == 8
    st = mpc.init_state((2,))
    st, u = mpc.step(st, [1e-4, 0.0], [0.0, 0.0], DT)
    assert np.all(np.abs(u) <= 0.5)


def test_current_output_is_the_current_of_the_planned_force():
    rig = System.build("full", "paper")
    mpc = MPC.for_system(rig, time_limit=np.inf)
    assert mpc.current_output and mpc.gain == pytest.approx(1 / rig.model_particle.drag_coefficient)
    st, cur = mpc.step(mpc.init_state((2,)), [30e-6, -20e-6], [0.0, 0.0], DT)
    force = st.output  # the state keeps the planned force (N)
    uf = rig.actuation.unit_force(np.zeros(2), rig.model_particle)
    per = np.array(
        [uf[0, 0] if force[0] >= 0 else -uf[1, 0], uf[2, 1] if force[1] >= 0 else -uf[3, 1]]
    )
    np.testing.assert_allclose(cur, np.sign(force) * np.sqrt(np.abs(force) / per), rtol=1e-9)
    assert np.sign(cur).tolist() == [1.0, -1.0]
    with pytest.raises(ParameterError, match="current_output"):
        MPC(gain=1.0, current_output=True)
