"""Batch closed-loop simulator and metrics."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.controllers import ANPID, PID
from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.metrics import ise, steady_state_error, time_to_reach
from magcarrier.control.simulator import System, simulate
from magcarrier.physics.particle import Particle
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError

PATH = np.array([[-1e-3, -0.5e-3], [0.0, 0.2e-3], [1.2e-3, 0.4e-3]])
TRAJ = Trajectory.from_path(PATH, speed=1e-3)
PAPER = System.build("paper")
PID_PAPER = PID(kp=3.0, ki=2.0, kd=0.05, tf=0.05, u_min=-2.0, u_max=2.0)
NOISY = Disturbances(meniscus=Meniscus(), noise_std=2e-6, brownian=True)


def test_batch_equals_single_runs():
    kps = np.array([2.0, 3.0, 5.0])
    seeds = [3, 4, 5]
    trajs = [TRAJ, Trajectory.from_path(PATH, speed=0.5e-3), TRAJ]
    batch = simulate(
        trajs,
        PID(kp=kps, ki=2.0, u_min=-2, u_max=2),
        PAPER,
        disturbances=NOISY,
        seed=seeds,
        settle_time=0.5,
    )
    assert batch.batch == 3
    for j in range(3):
        one = simulate(
            trajs[j],
            PID(kp=kps[j], ki=2.0, u_min=-2, u_max=2),
            PAPER,
            disturbances=NOISY,
            seed=seeds[j],
            settle_time=0.5,
        )
        n = one.t.size
        np.testing.assert_allclose(batch.pos[:n, j], one.pos[:, 0], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(batch.currents[:n, j], one.currents[:, 0])
        mb, mo = batch.metrics(), one.metrics()
        np.testing.assert_allclose(mb.ise[j], mo.ise[0], rtol=1e-9)
        assert mb.sse[j] == pytest.approx(mo.sse[0], rel=1e-9)


def test_take_and_run_slice_every_logged_array_along_the_batch():
    res = simulate(
        TRAJ,
        ANPID(kp=np.array([2.0, 3.0, 5.0]), ki=2.0, u_min=-2, u_max=2),
        PAPER,
        seed=[1, 2, 3],
        settle_time=0.2,
    )
    part = res.take(slice(1, 3))
    assert part.batch == 2 and part.t is res.t and part.i_max == res.i_max
    np.testing.assert_array_equal(part.pos, res.pos[:, 1:3])
    np.testing.assert_array_equal(part.model_error, res.model_error[:, 1:3])
    np.testing.assert_array_equal(part.gains["kp"], res.gains["kp"][:, 1:3])
    np.testing.assert_array_equal(part.goal, res.goal[1:3])
    assert part.info["diverged"].shape == (2,) and part.info["fps"] == res.info["fps"]
    one = res.run(2)
    assert one.batch == 1
    np.testing.assert_array_equal(one.currents[:, 0], res.currents[:, 2])
    assert one.metrics().sse[0] == pytest.approx(res.metrics().sse[2], rel=1e-12)


def test_deterministic_for_a_seed_and_different_across_seeds():
    a = simulate(TRAJ, PID_PAPER, PAPER, disturbances=NOISY, seed=7, settle_time=0.2)
    b = simulate(TRAJ, PID_PAPER, PAPER, disturbances=NOISY, seed=7, settle_time=0.2)
    c = simulate(TRAJ, PID_PAPER, PAPER, disturbances=NOISY, seed=8, settle_time=0.2)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert not np.array_equal(a.pos, c.pos)


def test_pid_integral_rejects_the_meniscus_at_the_goal():
    goal_near_wall = Trajectory.hold([4.2e-3, 0.0])
    dist = Disturbances(meniscus=Meniscus())
    with_i = simulate(goal_near_wall, PID_PAPER, PAPER, disturbances=dist, settle_time=8.0)
    no_i = simulate(
        goal_near_wall, PID(kp=3.0, u_min=-2, u_max=2), PAPER, disturbances=dist, settle_time=8.0
    )
    sse_i = with_i.metrics().sse[0]
    sse_p = no_i.metrics().sse[0]
    # P only: offset F/(a·b·kp) toward the centre (meniscus pushes away from the wall)
    f = Meniscus().force(np.array([4.2e-3, 0.0]), _weight())[0]
    offset = abs(f / (PAPER.plant.magnetic_coefficient * PAPER.plant.b * 3.0))
    assert sse_p == pytest.approx(offset, rel=0.1)
    assert no_i.pos[-1, 0, 0] < 4.2e-3
    assert sse_i < 0.01 * sse_p


def _weight():
    from magcarrier.control.disturbances import apparent_weight

    return apparent_weight(Particle())


def test_meniscus_pushes_away_from_the_wall_and_grows_toward_it():
    m = Meniscus()
    w = _weight()
    xs = np.array([[2e-3, 0], [3e-3, 0], [4e-3, 0], [4.9e-3, 0]])
    f = m.force(xs, w)
    assert np.all(f[:, 0] < 0) and np.all(np.diff(np.abs(f[:, 0])) > 0)
    np.testing.assert_allclose(m.force(-xs, w), -f)  # mirror symmetry
    assert abs(m.force(np.zeros(2), w)).max() < 1e-25
    # slope = gradient of the height profile (finite difference)
    p = np.array([3.7e-3, -2.1e-3])
    eps = 1e-7
    fd = [(m.height(p + d) - m.height(p - d)) / (2 * eps) for d in np.eye(2) * eps]
    np.testing.assert_allclose(m.slope(p), fd, rtol=1e-6)


def test_anpid_in_closed_loop_reduces_model_error():
    ctrl = ANPID(kp=0.5, gamma1=1e7, tm=0.3, u_min=-2, u_max=2, v1=0, v2=0, v3=0)
    # a slow back-and-forth reference, repeated so the adaptation has time
    path = np.array([[0, 0], [1e-3, 0], [0, 0], [1e-3, 0], [0, 0], [1e-3, 0], [0, 0.0]])
    traj = Trajectory.from_path(path, speed=0.5e-3, smooth=False)
    res = simulate(traj, ctrl, PAPER, settle_time=0.0)
    em = np.abs(res.model_error[:, 0, 0])
    n = em.size // 3
    assert em[-n:].mean() < 0.5 * em[:n].mean()
    assert res.gains["kp"][-1, 0, 0] > 0.5  # k_p was raised and is in the log


def test_full_model_tracks_and_logs_currents():
    sys = System.build("full")
    c = sys.particle.drag_coefficient
    ctrl = PID(kp=8 * c, ki=8 * c, u_max=1e-6, u_min=-1e-6)
    res = simulate(TRAJ, ctrl, sys, settle_time=3.0)
    m = res.metrics()
    assert m.reached[0] and m.max_dev[0] < 150e-6 and m.sse[0] < 20e-6
    assert np.all(res.currents >= 0) and np.all(res.currents <= 2.0)


def test_full_model_batch_equals_single_runs_and_a_plain_step_by_step_loop():
    """The full-model loop (map force, meniscus, precomputed exact step, per-run force
    scale) equals its runs done one by one, and run 0 equals a plain loop written with
    the public pieces only: plant.force, Meniscus.force, exact_step, allocate."""
    from magcarrier.control.allocation import allocate
    from magcarrier.control.disturbances import apparent_weight
    from magcarrier.control.plant import FullPlant, exact_step

    base = System.build("full")
    scales = np.array([1.0, 0.8, 1.3])
    sys = System(
        FullPlant(base.actuation, base.particle, force_scale=scales),
        base.particle,
        base.model_particle,
        base.actuation,
        base.mode,
    )
    c = sys.particle.drag_coefficient
    ctrl = PID(kp=8 * c, ki=4 * c, kd=0.01 * c, tf=0.03, u_min=-1e-6, u_max=1e-6)
    dist = Disturbances(meniscus=Meniscus(), noise_std=1e-6, brownian=True)
    batch = simulate(TRAJ, ctrl, sys, disturbances=dist, seed=[1, 2, 3], settle_time=0.5)
    for j in range(3):
        one_sys = System(
            FullPlant(base.actuation, base.particle, force_scale=scales[j]),
            base.particle,
            base.model_particle,
            base.actuation,
            base.mode,
        )
        one = simulate(TRAJ, ctrl, one_sys, disturbances=dist, seed=j + 1, settle_time=0.5)
        # bit-identical: every run's Newton allocation stops on its own residual, so no
        # run depends on the others (closed loops near instability amplify any rounding)
        np.testing.assert_array_equal(batch.pos[:, j], one.pos[:, 0])
        np.testing.assert_array_equal(batch.currents[:, j], one.currents[:, 0])

    # plain reference loop, no noise: sample, control, allocate, 4 exact sub-steps
    quiet = Disturbances(meniscus=Meniscus())
    res = simulate(TRAJ, ctrl, base, disturbances=quiet, settle_time=0.5)
    smp, weight = Sampling(), apparent_weight(base.particle)
    h = smp.dt / smp.substeps
    pos, vel, state = TRAJ.pos[:1].copy(), np.zeros((1, 2)), ctrl.init_state((1, 2))
    frames = []
    for k in range(res.t.size):
        np.testing.assert_allclose(pos, res.pos[k], rtol=0, atol=1e-15)
        frames.append(pos.copy())
        y = frames[max(k - smp.latency_frames, 0)]
        state, u = ctrl.step(state, res.ref[k], y, smp.dt)
        cur = allocate(u, y, base.actuation, base.model_particle, base.mode)
        np.testing.assert_allclose(cur, res.currents[k], rtol=1e-12, atol=1e-15)
        for _ in range(smp.substeps):
            f = base.plant.force(pos, cur) + quiet.meniscus.force(pos, weight)
            pos, vel = exact_step(pos, vel, f, h, base.plant.mass, base.plant.drag)


def test_mismatch_changes_the_truth_not_the_model():
    sys = System.build("paper", mismatch=Mismatch(core_factor=0.1, diameter=-0.2))
    assert sys.plant.force_scale == pytest.approx(1.21)
    assert sys.particle.diameter == pytest.approx(80e-6)
    assert sys.model_particle.diameter == pytest.approx(100e-6)


def test_current_quantisation_and_core_factor():
    dist = Disturbances(current_levels=255)
    res = simulate(TRAJ, PID_PAPER, PAPER, disturbances=dist, settle_time=0.2)
    steps = res.currents / (2.0 / 255)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    weak = System.build("paper", core_factor=5.0)
    assert weak.plant.b == pytest.approx(PAPER.plant.b * (5.0 / 100.0) ** 2)
    assert weak.output_scale == pytest.approx(PAPER.output_scale * 400.0)
    with pytest.raises(ParameterError, match="current_levels"):
        Disturbances(current_levels=-1)
    with pytest.raises(ParameterError, match="core_factor"):
        System.build("paper", core_factor=0.0)


def test_latency_delays_the_measurement_by_whole_frames():
    res = simulate(TRAJ, PID_PAPER, PAPER, sampling=Sampling(latency_frames=2), settle_time=0)
    np.testing.assert_array_equal(res.meas[2:, 0], res.pos[:-2, 0])
    np.testing.assert_array_equal(res.meas[:2, 0], res.pos[[0, 0], 0])


def test_metrics_against_closed_forms():
    t = np.arange(101) * 0.01
    ref = np.zeros((101, 1, 2))
    pos = np.zeros((101, 1, 2))
    pos[..., 0] = 2e-3  # constant error 2 mm on x over 1.01 s
    np.testing.assert_allclose(ise(t, ref, pos), [[4e-6 * 1.01, 0.0]])
    goal = np.zeros((1, 2))
    assert steady_state_error(t, pos, goal, [1.0], window=0.5)[0] == pytest.approx(2e-3)
    d = np.where(t < 0.3, 1e-3, 1e-6)
    pos2 = np.stack([d, 0 * d], axis=-1)[:, None, :]
    reached, when = time_to_reach(t, pos2, goal, [1.0], tol=1e-5)
    assert reached[0] and when[0] == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: simulate(TRAJ, PID(kp=np.ones(3)), PAPER, seed=[1, 2]), "batch"),
        (lambda: simulate([], PID(), PAPER), "trajectory"),
        (lambda: simulate(TRAJ, PID(), PAPER, settle_time=-1.0), "settle_time"),
        (lambda: System.build("exact"), "model"),
        (lambda: Sampling(fps=0.5), "fps"),
        (lambda: Sampling(substeps=0), "substeps"),
        (lambda: Disturbances(noise_std=-1e-6), "noise_std"),
        (lambda: Meniscus(contact_angle=2.0), "contact_angle"),
        (lambda: Mismatch(diameter=-1.0), "diameter"),
        (lambda: Trajectory.from_path(PATH, speed=-1.0), "speed"),
        (lambda: Sampling(latency_frames=11), "latency_frames"),
        (lambda: Meniscus(capillary_length=0.0), "capillary_length"),
        (lambda: Meniscus(half_width=-1e-3), "half_width"),
        (lambda: Meniscus(strength=float("nan")), "strength"),
        (lambda: Disturbances(temperature=0.0), "temperature"),
        (lambda: Disturbances(meniscus="yes"), "meniscus"),
        (lambda: System.build("paper", i_max=0.0), "i_max"),
        (lambda: System(PAPER.plant, Particle(), Particle(), mode="push"), "mode"),
        (
            lambda: steady_state_error(
                np.zeros(2), np.zeros((2, 1, 2)), np.zeros((1, 2)), [1.0], 0
            ),
            "window",
        ),
        (
            lambda: time_to_reach(np.zeros(2), np.zeros((2, 1, 2)), np.zeros((1, 2)), [1.0], -1.0),
            "reach_tol",
        ),
    ],
)
def test_invalid_simulation_inputs(call, name):
    with pytest.raises(ParameterError, match=name):
        call()


# -- the compiled kernel against the numpy reference engine --------------------------------
ROUGH = Disturbances(meniscus=Meniscus(), noise_std=2e-6, brownian=True, current_levels=255)


def _tuned(kind: str, system: System, file: str | None = None):
    from magcarrier.control.gains import GAINS_DIR, KINDS, controller_from_gains, load_gains

    file = file or f"{'anpid' if kind == 'npid' else kind}_tuned"
    _, gains = load_gains(GAINS_DIR / f"{file}.json")
    allowed = set(KINDS[kind].__dataclass_fields__)
    return controller_from_gains(kind, {k: v for k, v in gains.items() if k in allowed}, system)


#: controller → its gain file in data/gains (gain sets that keep every run below "ok")
KERNEL_CASES = {
    "pid": ("pid", "pid_tuned"),
    "npid": ("npid", "anpid_tuned"),
    "anpid": ("anpid", "anpid_hand"),
    "anpid_normalized": ("anpid", "anpid_hand_normalized"),
}


@pytest.mark.parametrize("model", ["paper", "full"])
@pytest.mark.parametrize("kind", ["pid", "npid", "anpid", "anpid_normalized"])
def test_kernel_agrees_with_the_numpy_engine(model, kind):
    """Every controller, both plants, all disturbances on (meniscus, noise, Brownian
    motion, 8-bit currents), a mismatched truth, 3 sub-steps: trajectories agree to 1 nm,
    currents and gains to rounding."""
    system = System.build(model, mismatch=Mismatch(core_factor=0.1, diameter=-0.05))
    ctrl = _tuned(KERNEL_CASES[kind][0], system, KERNEL_CASES[kind][1])
    trajs = [TRAJ, Trajectory.from_path(PATH[::-1], speed=0.7e-3)]
    kw = dict(
        sampling=Sampling(fps=30.0, substeps=3, latency_frames=1),
        disturbances=ROUGH,
        seed=[4, 5],
        settle_time=1.0,
    )
    ref = simulate(trajs, ctrl, system, engine="numpy", **kw)
    fast = simulate(trajs, ctrl, system, engine="numba", **kw)
    assert ref.info["engine"] == "numpy" and fast.info["engine"] == "numba"
    assert list(ref.info["outcome"]) == list(fast.info["outcome"]) == ["ok", "ok"]
    assert np.abs(fast.pos - ref.pos).max() <= 1e-9
    np.testing.assert_allclose(fast.currents, ref.currents, rtol=1e-6, atol=1e-9)
    for name in ref.gains:
        np.testing.assert_allclose(fast.gains[name], ref.gains[name], rtol=1e-6, atol=0)
    if ref.model_error is not None:
        np.testing.assert_allclose(fast.model_error, ref.model_error, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.info["diverged"], ref.info["diverged"])


def test_kernel_reproduces_the_run_monitor_stops():
    """A run that leaves the reservoir is stopped, frozen and reported the same way by
    both engines; when every run has stopped the logs end at the same tick."""
    sys_ = System.build("paper")
    sc = sys_.output_scale
    lim = sys_.output_limit
    wild = dict(kp=3.0 * sc, ki=2.0 * sc, u_min=-lim, u_max=lim, w1=100.0)
    for v1 in ([0.0, 0.5 * sc], [0.5 * sc, 0.4 * sc]):  # one run stops / both stop
        from magcarrier.control.controllers import NPID

        ctrl = NPID(v1=np.array(v1), **wild)
        a = simulate(TRAJ, ctrl, sys_, disturbances=NOISY, seed=[1, 2], engine="numpy")
        b = simulate(TRAJ, ctrl, sys_, disturbances=NOISY, seed=[1, 2], engine="numba")
        assert "left_reservoir" in list(a.info["outcome"])
        for key in ("outcome", "stop_message"):
            assert list(a.info[key]) == list(b.info[key])
        np.testing.assert_array_equal(a.info["stop_time"], b.info["stop_time"])
        assert a.info["ticks_simulated"] == b.info["ticks_simulated"]
        assert np.abs(a.pos - b.pos).max() <= 1e-9


def test_kernel_batch_equals_single_runs_bit_for_bit():
    sys_ = System.build("full")
    ctrl = _tuned("anpid", sys_)
    trajs = [TRAJ, Trajectory.from_path(PATH, speed=0.5e-3), TRAJ]
    batch = simulate(trajs, ctrl, sys_, disturbances=ROUGH, seed=[3, 4, 5], settle_time=0.3)
    for j in range(3):
        one = simulate(trajs[j], ctrl, sys_, disturbances=ROUGH, seed=3 + j, settle_time=0.3)
        n = one.t.size
        np.testing.assert_array_equal(batch.pos[:n, j], one.pos[:, 0])
        np.testing.assert_array_equal(batch.gains["kp"][:n, j], one.gains["kp"][:, 0])


def test_engine_selection_and_unsupported_loops():
    from magcarrier.control.simulator import kernel_supports

    odd = ANPID(kp=1.0, km=np.array([1.0, 1.0]))  # a per-run reference-model gain
    assert not kernel_supports(odd, PAPER) and kernel_supports(PID_PAPER, PAPER)
    res = simulate(TRAJ, odd, PAPER, settle_time=0.1)
    assert res.info["engine"] == "numpy"
    with pytest.raises(ParameterError, match="engine"):
        simulate(TRAJ, odd, PAPER, settle_time=0.1, engine="numba")
    with pytest.raises(ParameterError, match="engine"):
        simulate(TRAJ, PID_PAPER, PAPER, settle_time=0.1, engine="fortran")


def test_warm_up_compiles_the_kernel_which_imports_no_simulator():
    """The simulator imports the kernel, never the reverse (not even inside a function)."""
    import ast
    from pathlib import Path

    from magcarrier.control import kernel
    from magcarrier.control.simulator import warm_up

    tree = ast.parse(Path(kernel.__file__).read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not {m for m in imported if m and m.startswith("magcarrier")}
    assert warm_up() > 0 and kernel.compile_seconds() is not None


def test_random_streams_are_the_spawned_children_of_each_seed():
    """Run j's measurement noise is child 0 and its Brownian steps child 1 of
    ``SeedSequence(seeds[j]).spawn(2)``, drawn tick by tick (the documented streams)."""
    from magcarrier.control.run_limits import RunLimits
    from magcarrier.control.simulator import _draw_random, _prepare_batch

    seeds = [3, 9, 3]
    sampling = Sampling(fps=30.0, substeps=3, latency_frames=0)
    res = simulate(TRAJ, PID_PAPER, PAPER, sampling=sampling, disturbances=NOISY, seed=seeds)
    n = res.t.size
    batch = _prepare_batch(TRAJ, PID_PAPER, PAPER, seeds, 3.0, None, sampling, NOISY, RunLimits())
    noise, kicks = _draw_random(batch, NOISY, PAPER, sampling)
    step = np.sqrt(2 * NOISY.diffusion(PAPER.plant.drag) * sampling.dt / sampling.substeps)
    for j, s in enumerate(seeds):
        child_noise, child_kick = np.random.SeedSequence(s).spawn(2)
        expect = NOISY.noise_std * np.random.default_rng(child_noise).standard_normal((n, 2))
        np.testing.assert_array_equal(noise[:, j], expect)
        # latency 0: the controller sees this tick's frame, the true position plus noise
        np.testing.assert_allclose(res.meas[:, j] - res.pos[:, j], expect, rtol=0, atol=1e-15)
        kick = step * np.random.default_rng(child_kick).standard_normal((n, sampling.substeps, 2))
        np.testing.assert_array_equal(kicks[:, :, j], kick)
    np.testing.assert_array_equal(noise[:, 0], noise[:, 2])  # same seed, same stream


def test_collisions_are_judged_with_the_simulated_particles_own_radius():
    """A 300 µm particle on the paper scene's path passes 56 µm from a clot: clear for the
    scene's 50 µm particle, a collision for its own 150 µm radius, which the run's metrics
    use (and a 100 µm particle's metrics are the scene's)."""
    from magcarrier.control.gains import GAINS_DIR, controller_from_gains, load_gains
    from magcarrier.control.metrics import collisions
    from magcarrier.experiments._common import planned

    scene, path = planned("paper")
    _, g = load_gains(GAINS_DIR / "pid_tuned.json")
    traj = Trajectory.from_path(path, speed=1e-3)
    for diameter, hits in ((300e-6, True), (100e-6, False)):
        system = System.build("paper", particle=Particle(diameter=diameter))
        res = simulate(traj, controller_from_gains("pid", g, system), system,
                       disturbances=Disturbances(noise_std=1e-6), settle_time=1.0)  # fmt: skip
        assert res.info["particle_radius"] == pytest.approx(diameter / 2)
        clearance = scene.clearance(res.pos).min()
        assert (clearance < diameter / 2) == hits
        assert bool(res.metrics(scene).collided[0]) == hits
        assert not collisions(scene, res.pos)[0]  # at the scene's own 50 µm it is clear
