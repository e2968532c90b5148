"""Particle constants (Eq 2–4, 11–14, 27–28) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.paper import REYNOLDS_BOUND, SPEED_BOUND, b_constant
from magcarrier.physics.loops import MU0
from magcarrier.physics.particle import PLA_M_DENSITY, Particle
from magcarrier.validation import ParameterError

P = Particle()


def test_paper_defaults_and_closed_forms():
    r = 50e-6
    assert P.radius == r
    assert P.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=1e-15)
    assert P.mass == pytest.approx(PLA_M_DENSITY * 4 / 3 * np.pi * r**3)
    a = 4 / 3 * np.pi * r**3 * 0.17 / (4e-7 * np.pi * 1.17)
    assert P.magnetic_coefficient == pytest.approx(a, rel=1e-14)
    assert P.drag_coefficient == pytest.approx(6 * np.pi * 1e-3 * r)
    assert P.time_constant == pytest.approx(P.mass / (6 * np.pi * 1e-3 * r))
    # T = 2 ρ_p r² / (9 η) for a sphere
    assert P.time_constant == pytest.approx(2 * PLA_M_DENSITY * r**2 / (9 * 1e-3))


def test_reynolds_at_the_papers_speed_bound_is_below_its_bound():
    re = P.reynolds(SPEED_BOUND)
    assert re == pytest.approx(2 * 998.2 * 1e-3 * 50e-6 / 1e-3)
    assert re < REYNOLDS_BOUND  # Stokes drag (Eq 12) holds


def test_moment_force_drag_and_terminal_velocity():
    b = np.array([0.1, -0.2, 0.05])
    m = P.moment(b)
    np.testing.assert_allclose(m, P.volume * 0.17 / (MU0 * 1.17) * b)
    g = np.array([[3.0, -4.0]])
    f = P.force(g)
    v = P.terminal_velocity(f)
    np.testing.assert_allclose(P.drag(v) + f, 0.0, atol=1e-25)
    np.testing.assert_allclose(P.acceleration(f, v), 0.0, atol=1e-12)
    np.testing.assert_allclose(P.acceleration(f, 0 * v), f / P.mass)


def test_plant_gain_is_terminal_speed_per_ampere_squared():
    b = b_constant("si")
    k = P.plant_gain(b)
    assert k == pytest.approx(float(P.terminal_velocity(P.force(b))))


@given(st.floats(1e-6, 1e-3), st.floats(1e-3, 1.0), st.floats(0.1, 10.0))
def test_force_scales_with_volume_and_speed_with_r_squared(d, chi, g):
    p = Particle(diameter=d, susceptibility=chi)
    q = Particle(diameter=2 * d, susceptibility=chi)
    assert float(q.force(g)) == pytest.approx(8 * float(p.force(g)), rel=1e-12)
    assert q.plant_gain(g) == pytest.approx(4 * p.plant_gain(g), rel=1e-12)


@pytest.mark.parametrize(
    "name", ["diameter", "susceptibility", "density", "viscosity", "fluid_density"]
)
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_bad_parameters_raise(name, value):
    with pytest.raises(ParameterError) as err:
        Particle(**{name: value})
    assert err.value.name == name


def test_bad_arrays_raise():
    with pytest.raises(ParameterError, match="grad_b2"):
        P.force([np.nan])
    with pytest.raises(ParameterError, match="speed"):
        P.reynolds(np.inf)
    with pytest.raises(ParameterError, match="b"):
        P.plant_gain(-1.0)
    with pytest.raises(ParameterError, match="velocity"):
        P.drag([np.nan])


def test_stokes_check_against_the_reynolds_closed_form():
    # Re = 2 ρ v r / η = 1 at v = η / (2 ρ r) = 1e-3 / (2 · 998.2 · 50e-6) ≈ 10.02 mm/s
    v1 = 1e-3 / (2 * 998.2 * 50e-6)
    ok = P.stokes_holds(np.array([SPEED_BOUND, 0.99 * v1, 1.01 * v1, 1.2]))
    assert ok.tolist() == [True, True, False, False]
    assert bool(P.stokes_holds(SPEED_BOUND, re_max=REYNOLDS_BOUND))
    assert not bool(P.stokes_holds(-2 * SPEED_BOUND, re_max=REYNOLDS_BOUND))  # |v| counts
    with pytest.raises(ParameterError, match="re_max"):
        P.stokes_holds(1e-3, re_max=0.0)


def test_eq10_force_is_eq4_with_the_axial_profile_times_current_squared():
    from magcarrier.paper import eq9_paper

    f_tilde = eq9_paper(15e-3)  # T²/(m·A²)
    r = 50e-6
    a = 4 / 3 * np.pi * r**3 * 0.17 / (4e-7 * np.pi * 1.17)
    f = P.axial_force(f_tilde, np.array([0.5, 1.0, -2.0]))
    np.testing.assert_allclose(f, a * f_tilde * np.array([0.25, 1.0, 4.0]), rtol=1e-14)
    np.testing.assert_allclose(f[2], P.force(f_tilde * 4.0), rtol=1e-14)
    with pytest.raises(ParameterError, match="current"):
        P.axial_force(f_tilde, np.nan)
    with pytest.raises(ParameterError, match="db2_dx"):
        P.axial_force([np.inf], 1.0)


def test_induced_moment_force_is_the_energy_gradient_on_a_loop_axis():
    # on the axis of a current loop B(x) = μ0 I R² / (2 (R² + x²)^{3/2}); an induced moment
    # m = a0 B has the energy U = -½ m·B, so F = -dU/dx = a0 B dB/dx (closed form)
    radius, current = 5e-3, 1.0
    x = np.linspace(2e-3, 20e-3, 7)

    def field(xx):
        return MU0 * current * radius**2 / (2 * (radius**2 + xx**2) ** 1.5)

    db = -3 * MU0 * current * radius**2 * x / (2 * (radius**2 + x**2) ** 2.5)
    grad_b2 = 2 * field(x) * db
    induced = Particle(force_model="induced")
    a0 = induced.moment_coefficient
    np.testing.assert_allclose(induced.force(grad_b2), a0 * field(x) * db, rtol=1e-12)
    # the same by a numerical derivative of the energy built from moment()
    h = 1e-7

    def energy(xx):
        b = np.stack([field(xx), 0 * xx, 0 * xx], axis=-1)
        return -0.5 * np.sum(induced.moment(b) * b, axis=-1)

    numeric = -(energy(x + h) - energy(x - h)) / (2 * h)
    np.testing.assert_allclose(induced.force(grad_b2), numeric, rtol=1e-6)
    # the paper's Eq 4 is twice that; the moment itself does not depend on the choice
    np.testing.assert_allclose(P.force(grad_b2), 2 * induced.force(grad_b2), rtol=1e-15)
    assert P.moment_coefficient == induced.moment_coefficient == P.magnetic_coefficient
    assert induced.plant_gain(1.0) == pytest.approx(0.5 * P.plant_gain(1.0), rel=1e-15)
    assert P.force_factor == 1.0 and induced.force_factor == 0.5


def test_unknown_force_model_raises():
    with pytest.raises(ParameterError, match="force_model"):
        Particle(force_model="half")


def test_b_by_name_and_value():
    from magcarrier.paper import B_CONSTANT_SI, b_label, b_value, eq9_mean, eq9_paper

    assert b_value() == b_value("paper") == pytest.approx(28.0)
    assert b_value("eq8") == b_value("si") == B_CONSTANT_SI
    assert b_value(3.5) == 3.5
    assert "paper" in b_label() and "Eq 8" in b_label("eq8") and "3.5" in b_label(3.5)
    # the mean of Eq 9 over 10–20 mm against a dense Simpson rule
    from scipy.integrate import simpson

    xs = np.linspace(10e-3, 20e-3, 2001)
    ys = np.array([eq9_paper(v) for v in xs])
    assert eq9_mean() == pytest.approx(simpson(ys, x=xs) / 10e-3, rel=1e-10)
    assert eq9_mean() == pytest.approx(27.32, abs=0.01)
    for bad in ("eq9", -1.0, 0.0):
        with pytest.raises(ParameterError, match="b"):
            b_value(bad)
    with pytest.raises(ParameterError, match="x1"):
        eq9_mean(20e-3, 10e-3)


def test_system_and_plant_take_b_by_name():
    from magcarrier.control.plant import PaperPlant
    from magcarrier.control.simulator import System

    p8 = PaperPlant.from_particle(P, "eq8")
    pp = PaperPlant.from_particle(P)
    assert p8.gain / pp.gain == pytest.approx(b_constant("si") / b_constant("paper"))
    s8 = System.build("paper", b="eq8")
    assert s8.plant.b == b_constant("si") and s8.b == b_constant("si")
    assert System.build("paper").plant.b == b_constant("paper")
    # the output scale follows the model's b (the gains in loop units stay the same loop)
    assert s8.output_scale * s8.plant.gain == pytest.approx(1.0)
    with pytest.raises(ParameterError, match="b"):
        System.build("paper", b="nope")
