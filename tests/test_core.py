"""Core-factor estimate: mutual inductance, demagnetising factor, rod field."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import roots_legendre

from magcarrier.physics.coil import Coil
from magcarrier.physics.iron_core import CoreModel, coaxial_mutual_inductance, demagnetising_factor
from magcarrier.physics.loops import MU0, loop_field_cyl, loop_sum
from magcarrier.validation import ParameterError


@pytest.mark.parametrize(
    ("a", "b", "s"), [(0.01, 0.01, 0.005), (0.01, 0.02, 0.002), (0.02, 0.005, 0.0)]
)
def test_mutual_inductance_is_the_flux_of_one_loop_through_the_other(a, b, s):
    flux, _ = quad(lambda r: 2 * np.pi * r * float(loop_field_cyl(a, r, s).b_z), 0, b, limit=200)
    assert float(coaxial_mutual_inductance(a, b, s)) == pytest.approx(flux, rel=1e-7)


@pytest.mark.slow
def test_demagnetising_factor_matches_a_direct_volume_average():
    """Mean B_z of a uniformly magnetised cylinder (ring stack), midpoint rule."""
    a, length = 0.5, 1.0
    nodes, w = roots_legendre(1500)
    pos = length / 2 * (nodes + 1)
    nr, nz = 40, 40
    r = (np.arange(nr) + 0.5) / nr * a
    z = (np.arange(nz) + 0.5) / nz * length
    rr, zz = np.meshgrid(r, z, indexing="ij")
    bz = loop_sum([a], pos, rr, zz, w * length / 2).b_z
    mean = np.sum(bz * 2 * np.pi * rr * (a / nr) * (length / nz)) / (np.pi * a * a * length)
    assert demagnetising_factor(length, 2 * a) == pytest.approx(1 - mean / MU0, abs=2e-4)


def test_demagnetising_factor_limits_and_monotonicity():
    ratios = [0.05, 0.5, 1.0, 4.0, 20.0, 200.0]
    n = [demagnetising_factor(g, 1.0) for g in ratios]
    assert all(x > y for x, y in itertools.pairwise(n))
    assert n[0] > 0.85  # thin disc → 1
    assert n[-1] < 0.005  # long rod → 0
    # long-rod asymptote of the magnetometric factor, 4/(3π γ)
    assert n[-1] == pytest.approx(4 / (3 * np.pi * 200.0), rel=0.02)
    # a cylinder with L/D ≈ 0.9 is as demagnetising as a sphere (N = 1/3)
    assert demagnetising_factor(0.9, 1.0) == pytest.approx(1 / 3, abs=0.01)


def test_rod_field_is_a_finite_solenoid_on_axis():
    model = CoreModel()
    z = np.array([5e-3, 15e-3, 30e-3])
    m = model.magnetisation(1.0)
    a, lc = model.coil.inner_radius, model.coil.core_length
    expected = MU0 * m / 2 * ((z + lc) / np.hypot(z + lc, a) - z / np.hypot(z, a))
    np.testing.assert_allclose(model.rod_field(0 * z, z, 1.0).b_z, expected, rtol=1e-9)


def test_core_factor_is_about_five_at_15_mm_and_one_without_steel():
    model = CoreModel()
    f15 = float(model.factor(np.array([15e-3]))[0])
    assert 4.0 < f15 < 6.5
    assert 0.05 < model.demagnetising_factor < 0.15
    assert model.apparent_susceptibility < 1 / model.demagnetising_factor
    f = model.factor(np.linspace(0, 30e-3, 7))
    assert np.all(np.diff(f) < 0)  # the rod's field decays faster than the winding's
    np.testing.assert_allclose(CoreModel(permeability=1.0).factor(np.array([0.01])), 1.0)
    # the coil's own core_factor is ignored by the estimate
    assert CoreModel(Coil(core_factor=7.0)).factor(np.array([15e-3]))[0] == pytest.approx(f15)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"permeability": 0.0}, "permeability"),
        ({"rings": 2}, "rings"),
        ({"axial_samples": 1}, "axial_samples"),
    ],
)
def test_bad_core_parameters_raise(kwargs, name):
    with pytest.raises(ParameterError) as err:
        CoreModel(**kwargs)
    assert err.value.name == name


def test_bad_demagnetising_inputs_raise():
    with pytest.raises(ParameterError, match="length"):
        demagnetising_factor(0.0, 1.0)
    with pytest.raises(ParameterError, match="diameter"):
        demagnetising_factor(1.0, -1.0)
    with pytest.raises(ParameterError, match="z"):
        CoreModel().factor([np.nan])


def test_equivalent_core_factor_reproduces_the_force_at_its_distance():
    model = CoreModel()
    k = model.equivalent_core_factor(15e-3)
    x = np.array([15e-3])
    from magcarrier.physics.eq9_fit import axial_db2_dx

    assert axial_db2_dx(Coil(core_factor=k), x)[0] == pytest.approx(model.axial_db2_dx(x)[0])
    assert k > float(model.factor(x)[0])  # the rod's field falls faster: its gradient counts more
    with pytest.raises(ParameterError, match="distance"):
        model.equivalent_core_factor(-1.0)


def test_rod_field_rejects_non_finite_points():
    core = CoreModel()
    for rho, z, name in (([np.nan], [0.02], "rho"), ([0.0], [np.inf], "z")):
        with pytest.raises(ParameterError, match=name):
            core.rod_field(rho, z)
