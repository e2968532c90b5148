"""The wall meniscus's load in closed form: consistent terms, and the PI loop's ramp lag."""

import numpy as np
import pytest

from magcarrier.control.controllers import PID
from magcarrier.control.disturbances import Meniscus, apparent_weight
from magcarrier.control.meniscus_load import wall_meniscus
from magcarrier.experiments._common import planned
from magcarrier.physics.particle import Particle
from magcarrier.validation import ParameterError

W = apparent_weight(Particle())


@pytest.fixture(scope="module")
def wall():
    scene, path = planned("wall_goal")
    return wall_meniscus(scene.goal, path)


def test_wall_meniscus_quantities_are_consistent(wall):
    w = wall
    assert w.wall_distance == pytest.approx(0.6e-3)
    np.testing.assert_allclose(w.force, Meniscus().force(w.goal, W))
    assert w.drift_speed == pytest.approx(np.linalg.norm(w.force) / w.drag)
    assert w.stiffness_rate == pytest.approx(w.stiffness[0, 0] / w.drag)
    # the load grows toward the wall; near the goal d|F|/ds is about the x stiffness
    assert 0.3 * w.stiffness[0, 0] < w.force_gradient_along_path < 1.5 * w.stiffness[0, 0]
    with pytest.raises(ParameterError, match="ki"):
        w.ramp_lag(35e-6, 0.0)


def test_a_stronger_meniscus_scales_the_load(wall):
    scene, path = planned("wall_goal")
    w3 = wall_meniscus(scene.goal, path, Meniscus(strength=3.0))
    np.testing.assert_allclose(w3.force, 3.0 * wall.force, rtol=1e-12)
    assert w3.force_gradient_along_path == pytest.approx(3.0 * wall.force_gradient_along_path)


@pytest.mark.slow
def test_ramp_lag_matches_a_pi_loop_facing_a_ramping_load(wall):
    # x' = u + d(t) with d = -ρ t (loop units), PI on the error: e → ρ/k_i
    w = wall
    v, kp, ki = 58e-6, 2.0, 0.2
    rho = v * w.force_gradient_along_path / w.drag
    pid = PID(kp=kp, ki=ki)
    s = pid.init_state(())
    x, dt = 0.0, 1e-2  # 200 s: 21 time constants of the slow pole (s = -0.106 /s)
    for k in range(20_000):
        s, u = pid.step(s, 0.0, x, dt)
        x += (float(u) - rho * k * dt) * dt
    assert -x == pytest.approx(float(w.ramp_lag(v, ki)), rel=1e-6)
