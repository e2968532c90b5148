"""Fig 15 experiment pieces: meniscus stiffness, wall analysis, batched configurations."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.controllers import PID
from magcarrier.control.disturbances import Disturbances, Meniscus, apparent_weight
from magcarrier.control.simulator import System, simulate
from magcarrier.experiments.control_runs import (
    Fig15Scenario,
    _run_configs,
    fig15,
    gain_set,
    wall_meniscus,
)
from magcarrier.physics.particle import Particle
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError

W = apparent_weight(Particle())


@pytest.mark.parametrize("p", [[4.4e-3, 0.3e-3], [-3.7e-3, 2.1e-3], [0.0, 0.0], [4.9e-3, -4.8e-3]])
def test_meniscus_stiffness_is_minus_the_force_jacobian(p):
    m = Meniscus(strength=1.3)
    p = np.array(p)
    h = 1e-8
    fd = np.stack([(m.force(p + d, W) - m.force(p - d, W)) / (2 * h) for d in np.eye(2) * h], -1)
    np.testing.assert_allclose(m.stiffness(p, W), -fd, rtol=1e-5, atol=1e-15)
    # curvature = derivative of the slope (finite difference)
    fd_c = [(m.slope(p + d)[i] - m.slope(p - d)[i]) / (2 * h) for i, d in enumerate(np.eye(2) * h)]
    np.testing.assert_allclose(m.curvature(p), fd_c, rtol=1e-6)


def test_meniscus_is_a_restoring_spring_that_stiffens_toward_the_wall():
    m = Meniscus()
    xs = np.array([[0.0, 0.0], [2e-3, 0.0], [4e-3, 0.0], [4.9e-3, 0.0]])
    k = m.stiffness(xs, W)
    assert k.shape == (4, 2, 2)
    assert np.all(np.diff(k[:, 0, 0]) > 0) and np.all(k[:, 0, 0] > 0)
    np.testing.assert_allclose(m.stiffness(-xs, W), k)  # mirror symmetry


def test_wall_meniscus_quantities_are_consistent():
    w = wall_meniscus()
    assert w.wall_distance == pytest.approx(0.6e-3)
    np.testing.assert_allclose(w.force, Meniscus().force(w.goal, W))
    assert w.drift_speed == pytest.approx(np.linalg.norm(w.force) / w.drag)
    assert w.stiffness_rate == pytest.approx(w.stiffness[0, 0] / w.drag)
    # the load grows toward the wall; near the goal d|F|/ds is about the x stiffness
    assert 0.3 * w.stiffness[0, 0] < w.force_gradient_along_path < 1.5 * w.stiffness[0, 0]
    with pytest.raises(ParameterError, match="ki"):
        w.ramp_lag(35e-6, 0.0)


def test_ramp_lag_matches_a_pi_loop_facing_a_ramping_load():
    # x' = u + d(t) with d = -ρ t (loop units), PI on the error: e → ρ/k_i
    w = wall_meniscus()
    v, kp, ki = 58e-6, 2.0, 0.2
    rho = v * w.force_gradient_along_path / w.drag
    pid = PID(kp=kp, ki=ki)
    s = pid.init_state(())
    x, dt = 0.0, 1e-3
    for k in range(200_000):
        s, u = pid.step(s, 0.0, x, dt)
        x += (float(u) - rho * k * dt) * dt
    assert -x == pytest.approx(float(w.ramp_lag(v, ki)), rel=1e-2)


def test_run_configs_batch_equals_separate_runs_and_shares_identical_ones():
    _, path = fig15_path()
    trajs = [Trajectory.from_path(path, speed=v) for v in (58e-6, 80e-6)]
    system = System.build("paper")
    dist = Disturbances(meniscus=Meniscus(), noise_std=1e-6)
    tuned = gain_set("tuned")
    configs = {
        ("hand", "anpid"): gain_set("hand"),
        ("tuned", "anpid"): tuned,
        ("hand", "pid"): gain_set("hand", "pid"),
        ("again", "pid"): gain_set("hand", "pid"),
    }
    out = _run_configs(configs, trajs, system, None, dist, [0, 1], 0.5)
    assert out["hand", "pid"] is out["again", "pid"]
    from magcarrier.control.tuning import controller_from_gains

    one = simulate(
        trajs,
        controller_from_gains("anpid", tuned, system),
        system,
        disturbances=dist,
        seed=[0, 1],
        settle_time=0.5,
    )
    np.testing.assert_allclose(out["tuned", "anpid"].pos, one.pos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["tuned", "anpid"].gains["ki"], one.gains["ki"], rtol=1e-12)
    assert out["tuned", "anpid"].batch == 2


def fig15_path():
    from magcarrier.experiments.control_runs import planned

    return planned("wall_goal")


def test_fig15_pid_is_the_linear_part_and_rows_average_the_seeds():
    sc = Fig15Scenario("paper model", meniscus=(True,))
    _, _, rows, runs = fig15(
        speeds=(80e-6,),
        gain_sets=("hand", "hand_normalized"),
        scenarios=(sc,),
        settle_time=1.0,
        n_seeds=2,
    )
    assert len(rows) == 4
    by = {(r.gains, r.controller): r for r in rows}
    # both hand sets share k_p, k_i, k_d: one PID run for both
    assert by["hand", "pid"].sse_um == by["hand_normalized", "pid"].sse_um
    assert runs["paper model/hand/pid/on"].batch == 2
    res = runs["paper model/hand_normalized/anpid/on"]
    sse = res.metrics().sse * 1e6
    assert by["hand_normalized", "anpid"].sse_um[0] == pytest.approx(sse.mean())
    assert by["hand_normalized", "anpid"].sse_sd_um[0] == pytest.approx(sse.std())
    # the adaptation moved the gains; the PID's stayed put
    assert np.ptp(res.gains["kp"]) > 0
    np.testing.assert_array_equal(np.ptp(runs["paper model/hand/pid/on"].gains["kp"], axis=0), 0)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"label": ""}, "label"),
        ({"label": "x", "model": "exact"}, "model"),
        ({"label": "x", "current_levels": -1}, "current_levels"),
        ({"label": "x", "meniscus": ()}, "meniscus"),
        ({"label": "x", "core_factor": 0.0}, "core_factor"),
        ({"label": "x", "noise_std": -1e-6}, "noise_std"),
    ],
)
def test_invalid_scenarios_name_the_parameter(kw, name):
    with pytest.raises(ParameterError, match=name):
        Fig15Scenario(**kw)


def test_fig15_rejects_no_seeds():
    with pytest.raises(ParameterError, match="n_seeds"):
        fig15(n_seeds=0, scenarios=())
