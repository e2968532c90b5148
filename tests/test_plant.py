"""Plant models: step response against K(1 - e^{-t/T}), exact integration, force models."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import expm

from magcarrier.control.plant import ExactStep, FullPlant, PaperPlant, exact_step
from magcarrier.control.simulator import default_actuation
from magcarrier.physics.particle import Particle
from magcarrier.validation import ParameterError


def test_paper_plant_constants_follow_eq_28():
    p = Particle()
    plant = PaperPlant.from_particle(p, b=28.0)
    assert plant.gain == pytest.approx(p.magnetic_coefficient * 28.0 / p.drag_coefficient)
    assert plant.time_constant == pytest.approx(p.mass / p.drag_coefficient)


def test_step_response_matches_first_order_closed_form():
    plant = PaperPlant.from_particle(Particle(), b=28.0)
    k, tau = plant.gain, plant.time_constant
    current = 0.01  # A on the +x coil
    cur = np.array([[current, 0.0, 0.0, 0.0]])
    pos = np.zeros((1, 2))
    vel = np.zeros((1, 2))
    h = tau / 7
    ts, vs, xs = [0.0], [0.0], [0.0]
    for i in range(60):
        pos, vel = exact_step(pos, vel, plant.force(pos, cur), h, plant.mass, plant.drag)
        ts.append((i + 1) * h)
        vs.append(vel[0, 0])
        xs.append(pos[0, 0])
    t = np.array(ts)
    np.testing.assert_allclose(vs, k * current * (1 - np.exp(-t / tau)), rtol=1e-10, atol=1e-18)
    x_ref = k * current * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(xs, x_ref, rtol=1e-9, atol=1e-20)
    assert vel[0, 1] == 0.0


@given(
    force=st.floats(-1e-8, 1e-8),
    v0=st.floats(-1e-2, 1e-2),
    dt=st.floats(1e-5, 0.1),
)
def test_exact_step_agrees_with_the_matrix_exponential(force, v0, dt):
    """m·dv/dt = F − c·v is linear: its state (x, v, 1) after dt is expm(A·dt) applied to
    (0, v0, 1), with A's third column carrying the constant force (scipy's expm, not the
    formula under test). Up to ≈ 134 time constants m/c in one step."""
    m, c = 7e-10, 9.4e-7
    a = np.array([[0.0, 1.0, 0.0], [0.0, -c / m, force / m], [0.0, 0.0, 0.0]])
    want = expm(a * dt) @ np.array([0.0, v0, 1.0])
    x, v = exact_step(np.zeros(2), np.array([v0, 0.0]), np.array([force, 0.0]), dt, m, c)
    assert x[0] == pytest.approx(want[0], rel=1e-9, abs=1e-16)
    assert v[0] == pytest.approx(want[1], rel=1e-9, abs=1e-14)


def test_massless_limit_is_overdamped():
    x, v = exact_step(np.zeros(2), np.ones(2), np.array([2e-9, -1e-9]), 0.01, 0.0, 1e-6)
    np.testing.assert_allclose(v, [2e-3, -1e-3])
    np.testing.assert_allclose(x, [2e-5, -1e-5])


def test_paper_plant_uses_signed_axis_current():
    plant = PaperPlant(1.0, 2.0, 1.0, 0.0, force_scale=np.array([1.0, 3.0]))
    f = plant.force(np.zeros((2, 2)), np.array([[0.5, 0.2, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(f, [[0.6, -2.0], [0.0, 6.0]])


def test_full_plant_force_grows_with_current_squared_and_points_to_the_coil():
    plant = FullPlant(default_actuation(), Particle())
    xy = np.array([[0.5e-3, -0.3e-3]])
    f1 = plant.force(xy, np.array([[0.5, 0, 0, 0]]))
    f2 = plant.force(xy, np.array([[1.0, 0, 0, 0]]))
    np.testing.assert_allclose(f2, 4 * f1, rtol=1e-12)
    assert f1[0, 0] > 0
    fm = plant.force(xy, np.array([[0, 0, 0, 1.0]]))
    assert fm[0, 1] < 0
    assert plant.mass == Particle().mass and plant.drag == Particle().drag_coefficient


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"magnetic_coefficient": 0.0}, "magnetic_coefficient"),
        ({"b": -1.0}, "b"),
        ({"drag": 0.0}, "drag"),
        ({"mass": -1.0}, "mass"),
        ({"force_scale": np.array([1.0, -1.0])}, "force_scale"),
    ],
)
def test_invalid_plant_parameters(kwargs, name):
    base = {"magnetic_coefficient": 1.0, "b": 1.0, "drag": 1.0, "mass": 0.0}
    base.update(kwargs)
    with pytest.raises(ParameterError, match=name):
        PaperPlant(**base)


def test_full_plant_rejects_a_bad_force_scale():
    with pytest.raises(ParameterError, match="force_scale"):
        FullPlant(default_actuation(), Particle(), force_scale=0.0)


@given(
    force=st.floats(-1e-8, 1e-8),
    v0=st.floats(-1e-2, 1e-2),
    dt=st.floats(1e-5, 0.1),
    mass=st.sampled_from([0.0, 7e-10, 3e-9]),
)
def test_precomputed_step_equals_exact_step(force, v0, dt, mass):
    step = ExactStep(dt, mass, 9.4e-7)
    pos, vel = np.array([[1e-3, -2e-3]]), np.array([[v0, -v0]])
    f = np.array([[force, 0.5 * force]])
    for got, want in zip(step(pos, vel, f), exact_step(pos, vel, f, dt, mass, 9.4e-7), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-300)


def test_precomputed_step_broadcasts_per_run_mass_and_drag():
    mass, drag = np.array([0.0, 7e-10]), np.array([1e-6, 2e-6])
    step = ExactStep(0.01, mass, drag)
    pos, vel = step(np.zeros((2, 2)), np.zeros((2, 2)), np.full((2, 2), 1e-9))
    for j in range(2):
        x1, v1 = exact_step(np.zeros(2), np.zeros(2), np.full(2, 1e-9), 0.01, mass[j], drag[j])
        np.testing.assert_allclose(pos[j], x1, rtol=1e-14)
        np.testing.assert_allclose(vel[j], v1, rtol=1e-14)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-3}, "dt"),
        ({"mass": -1e-9}, "mass"),
        ({"mass": np.array([1e-9, np.nan])}, "mass"),
        ({"drag": 0.0}, "drag"),
        ({"drag": np.array([1e-6, -1e-6])}, "drag"),
    ],
)
def test_precomputed_step_rejects_bad_parameters(kwargs, name):
    base = {"dt": 1e-3, "mass": 1e-9, "drag": 1e-6}
    base.update(kwargs)
    with pytest.raises(ParameterError, match=name):
        ExactStep(**base)


def test_full_plant_force_is_scaled_map_force_and_unchecked_path_agrees():
    act, part = default_actuation(), Particle()
    scale = np.array([1.0, 0.5, 2.0])
    plant = FullPlant(act, part, force_scale=scale)
    xy = np.array([[0.5e-3, -0.3e-3], [-2e-3, 1e-3], [4e-3, 4e-3]])
    cur = np.array([[0.5, 0, 0.2, 0], [0, 1.0, 0, 0.3], [0.1, 0, 0, 0.9]])
    want = scale[:, None] * act.force(xy, cur, part)
    np.testing.assert_allclose(plant.force(xy, cur), want, rtol=1e-12)
    np.testing.assert_array_equal(plant._force(xy, cur), plant.force(xy, cur))
    with pytest.raises(ParameterError, match="xy"):
        plant.force(np.zeros(3), cur)
    with pytest.raises(ParameterError, match="currents"):
        plant.force(xy, np.full((3, 4), np.nan))
