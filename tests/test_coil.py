"""Coil and loop field against independent truths (closed forms, magpylib, Maxwell)."""

from __future__ import annotations

import magpylib
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.physics.coil import Coil
from magcarrier.physics.loops import (
    MU0,
    cyl_to_cartesian,
    loop_axial_field,
    loop_field_cyl,
    loop_sum,
)
from magcarrier.validation import ParameterError

COIL = Coil()


def _outside_points(coil: Coil, n: int, seed: int) -> np.ndarray:
    """Random points in a box around the coil, outside the winding."""
    rng = np.random.default_rng(seed)
    p = rng.uniform([-0.04, -0.04, -0.1], [0.04, 0.04, 0.04], size=(4 * n, 3))
    rho = np.hypot(p[:, 0], p[:, 1])
    inside = (
        (rho >= coil.inner_radius - 0.3e-3)
        & (rho <= coil.outer_radius + 0.3e-3)
        & (p[:, 2] >= -coil.winding_length - 0.3e-3)
        & (p[:, 2] <= 0.3e-3)
    )
    return p[~inside][:n]


def _fd_jacobian(fun, p: np.ndarray, h: float = 1e-7) -> np.ndarray:
    jac = np.empty((*p.shape, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        jac[..., k] = (fun(p + d) - fun(p - d)) / (2 * h)
    return jac


def test_one_loop_on_axis_closed_form():
    a = 0.013
    z = np.linspace(-0.05, 0.05, 41)
    f = loop_field_cyl(a, 0.0, z)
    expected = MU0 * a**2 / (2 * (a**2 + z**2) ** 1.5)
    np.testing.assert_allclose(f.b_z, expected, rtol=1e-13)
    np.testing.assert_allclose(f.b_rho, 0.0, atol=1e-20)
    np.testing.assert_allclose(loop_axial_field(a, z), expected, rtol=1e-14)


def test_eq8_is_the_sum_of_per_loop_axial_fields():
    """Eq 8's μ0 μr/2 Σ R²/(R²+z²)^{3/2} is μr Σ (μ0 I R²/(2 (R²+z²)^{3/2})): no factor missing."""
    z = np.array([0.0, 5e-3, 15e-3, 40e-3])
    per_loop = sum(loop_axial_field(r, z + d) for r in COIL.loop_radii for d in COIL.loop_depths)
    np.testing.assert_allclose(COIL.axial_field(z, 0.8), 100.0 * 0.8 * per_loop, rtol=1e-12)
    assert COIL.loop_radii[0] == pytest.approx(10.7e-3)
    assert COIL.loop_radii[-1] == pytest.approx(19.8e-3)
    assert COIL.loop_depths[-1] == pytest.approx(70e-3)
    assert (COIL.n_radial, COIL.n_axial) == (14, 100)


def test_long_solenoid_interior_is_mu0_n_i():
    coil = Coil(
        turns=2000,
        wire_diameter=0.1e-3,
        inner_radius=1e-3,
        outer_radius=1.1e-3,
        winding_length=200e-3,
        core_factor=1.0,
    )
    current = 1.5
    pts = np.array([[0.0, 0.0, -0.1], [3e-4, 2e-4, -0.1], [0.0, 5e-4, -0.09]])
    b = coil.field(pts, current)
    np.testing.assert_allclose(b[:, 2], MU0 * current / coil.wire_diameter, rtol=2e-4)
    np.testing.assert_allclose(b[:, :2], 0.0, atol=1e-4 * MU0 * current / coil.wire_diameter)


def test_far_field_is_a_dipole():
    coil = Coil(core_factor=3.0)
    current = 0.7
    moment = 3.0 * current * np.pi * np.sum(coil.loop_radii**2) * coil.n_axial
    centre = np.array([0.0, 0.0, -np.mean(coil.loop_depths)])
    rng = np.random.default_rng(3)
    d = rng.normal(size=(20, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 5.0
    pts = centre + r * d
    m = np.array([0.0, 0.0, moment])
    expected = MU0 / (4 * np.pi * r**3) * (3 * (d @ m)[:, None] * d - m)
    b = coil.field(pts, current)
    err = np.linalg.norm(b - expected, axis=1) / np.linalg.norm(expected, axis=1)
    assert err.max() < 1e-3


def test_field_matches_magpylib_on_random_points():
    pts = _outside_points(COIL, 150, seed=1)
    current = 0.8
    radii, depths = np.meshgrid(COIL.loop_radii, COIL.loop_depths, indexing="ij")
    n_loops = radii.size
    obs = np.repeat(pts, n_loops, axis=0)
    pos = np.zeros((len(pts) * n_loops, 3))
    pos[:, 2] = np.tile(-depths.ravel(), len(pts))
    ref = magpylib.func.circle_field(
        "B", obs, np.tile(2 * radii.ravel(), len(pts)), current, positions=pos
    )
    ref = COIL.core_factor * ref.reshape(len(pts), n_loops, 3).sum(axis=1)
    ours = COIL.field(pts, current)
    err = np.linalg.norm(ours - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert err.max() <= 1e-6


def test_field_on_axis_equals_eq8():
    z = np.linspace(0.0, 0.05, 26)
    pts = np.stack([0 * z, 0 * z, z], axis=-1)
    b = COIL.field(pts, 0.8)
    np.testing.assert_allclose(b[:, 2], COIL.axial_field(z, 0.8), rtol=1e-12)
    np.testing.assert_allclose(b[:, :2], 0.0, atol=1e-15)


def test_maxwell_div_and_curl_vanish_outside_windings():
    """∇·B and ∇×B from finite differences of the closed-form field, not from the Jacobian."""
    pts = _outside_points(COIL, 60, seed=2)
    jac = _fd_jacobian(lambda p: COIL.field(p, 1.0), pts)
    scale = np.linalg.norm(jac, axis=(1, 2))
    div = np.trace(jac, axis1=1, axis2=2)
    curl = jac - np.swapaxes(jac, 1, 2)
    assert np.max(np.abs(div) / scale) < 1e-6
    assert np.max(np.linalg.norm(curl, axis=(1, 2)) / scale) < 1e-6


def test_analytic_jacobian_and_grad_b2_match_finite_differences():
    pts = _outside_points(COIL, 60, seed=4)
    _, jac = COIL.field_and_jacobian(pts, 1.3)
    jfd = _fd_jacobian(lambda p: COIL.field(p, 1.3), pts)
    err = np.linalg.norm(jac - jfd, axis=(1, 2)) / np.linalg.norm(jfd, axis=(1, 2))
    assert err.max() < 1e-6
    g = COIL.grad_b2(pts, 1.3)
    gfd = _fd_jacobian(lambda p: np.sum(COIL.field(p, 1.3) ** 2, axis=-1)[..., None], pts)[:, 0]
    np.testing.assert_allclose(g, gfd, rtol=1e-5, atol=1e-6 * np.abs(gfd).max())


def test_near_axis_series_joins_the_closed_form():
    a, z = 0.012, 0.01
    r0 = np.sqrt(1e-6 * (a * a + z * z))
    lo = loop_field_cyl(a, r0 * (1 - 1e-9), z)
    hi = loop_field_cyl(a, r0 * (1 + 1e-9), z)
    for name in ("b_z", "g", "dbz_dz"):
        assert getattr(lo, name) == pytest.approx(getattr(hi, name), rel=1e-8)
    assert lo.dbz_drho == pytest.approx(hi.dbz_drho, rel=1e-6)


def test_loop_sum_equals_direct_sum_and_handles_empty_input():
    rng = np.random.default_rng(5)
    rho = rng.uniform(0, 0.03, 50)
    z = rng.uniform(0.001, 0.05, 50)
    radii = [0.01, 0.015]
    pos = [-0.002, -0.004, -0.006]
    w = [1.0, 2.0, -0.5]
    f = loop_sum(radii, pos, rho, z, w)
    bz = sum(
        wi * loop_field_cyl(r, rho, z - p).b_z for r in radii for p, wi in zip(pos, w, strict=True)
    )
    np.testing.assert_allclose(f.b_z, bz, rtol=1e-12)
    empty = loop_sum(radii, pos, np.zeros(0), np.zeros(0))
    assert empty.b_z.shape == (0,)


@given(
    st.floats(0.0, 0.03),
    st.floats(0.001, 0.05),
    st.floats(0.0, 2 * np.pi),
    st.floats(-2.0, 2.0),
)
def test_axisymmetry_and_linearity(rho, z, phi, current):
    p0 = np.array([rho, 0.0, z])
    c, s = np.cos(phi), np.sin(phi)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    b0 = COIL.field(p0, 1.0)
    b1 = COIL.field(rot @ p0, current)
    np.testing.assert_allclose(b1, current * rot @ b0, rtol=1e-9, atol=1e-12)


def test_cyl_to_cartesian_on_axis_is_finite():
    f = loop_field_cyl(0.01, 0.0, 0.02)
    b, jac = cyl_to_cartesian(f, 0.0, 0.0)
    assert np.all(np.isfinite(b)) and np.all(np.isfinite(jac))
    assert jac[0, 0] == pytest.approx(-0.5 * jac[2, 2])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"turns": 0}, "turns"),
        ({"turns": 1400.0}, "turns"),
        ({"turns": 1000}, "turns"),
        ({"wire_diameter": 0.0}, "wire_diameter"),
        ({"wire_diameter": -1e-3}, "wire_diameter"),
        ({"inner_radius": 0.0}, "inner_radius"),
        ({"outer_radius": -1.0}, "outer_radius"),
        ({"outer_radius": 9e-3}, "outer_radius"),
        ({"outer_radius": 10e-3}, "outer_radius"),
        ({"winding_length": 0.0}, "winding_length"),
        ({"wire_diameter": 12e-3}, "wire_diameter"),
        ({"core_factor": 0.0}, "core_factor"),
        ({"core_factor": float("nan")}, "core_factor"),
        ({"core_length": -0.08}, "core_length"),
    ],
)
def test_bad_coil_parameters_raise(kwargs, name):
    with pytest.raises(ParameterError) as err:
        Coil(**kwargs)
    assert err.value.name == name
    # the message names the parameter, its value and the valid range
    value = kwargs.get(name, getattr(Coil(), name))
    assert str(err.value).startswith(f"{name} = {value!r} is out of range: must be ")
    assert err.value.valid


def test_bad_points_raise():
    with pytest.raises(ParameterError, match="points"):
        COIL.field([[0.0, 0.0, np.nan]], 1.0)
    with pytest.raises(ParameterError, match="points"):
        COIL.field([[0.0, 0.0]], 1.0)
    with pytest.raises(ParameterError, match="outside the winding"):
        COIL.field([[15e-3, 0.0, -10e-3]], 1.0)
    with pytest.raises(ParameterError, match="outside the winding"):
        COIL.grad_b2(np.array([[0.0, 0.0, 0.01], [0.0, 12e-3, 0.0]]), 1.0)
    with pytest.raises(ParameterError, match="current"):
        COIL.field([[0.0, 0.0, 0.01]], np.inf)
    with pytest.raises(ParameterError, match="z"):
        COIL.axial_field(-1e-3, 1.0)
    with pytest.raises(ParameterError, match="z"):
        COIL.axial_field([np.nan], 1.0)
    with pytest.raises(ParameterError, match="rho"):
        COIL.field_cyl([np.nan], [0.01], 1.0)


def test_thin_solenoid_closed_form_matches_magpylib_cylinder():
    """A current sheet K equals a uniformly magnetised cylinder of polarisation μ0 K."""
    from magcarrier.physics.loops import thin_solenoid_field_cyl

    rng = np.random.default_rng(7)
    a, length = 0.01, 0.05
    pts = rng.uniform(-0.04, 0.04, (100, 3))
    rho = np.hypot(pts[:, 0], pts[:, 1])
    br, bz = thin_solenoid_field_cyl(a, length, rho, pts[:, 2])
    ref = magpylib.func.cylinder_field(
        "B", pts, np.tile([2 * a, length], (100, 1)), np.tile([0.0, 0.0, MU0], (100, 1))
    )
    ref_rho = (ref[:, 0] * pts[:, 0] + ref[:, 1] * pts[:, 1]) / rho
    scale = np.linalg.norm(ref, axis=1)
    assert np.max(np.abs(bz - ref[:, 2]) / scale) < 1e-9
    assert np.max(np.abs(br - ref_rho) / scale) < 1e-9
    # long sheet: μ0 K inside
    assert thin_solenoid_field_cyl(a, 100.0, 0.003, 0.0)[1] == pytest.approx(MU0, rel=1e-6)


def test_sheet_option_is_close_to_the_loop_model_outside_the_winding():
    pts = _outside_points(COIL, 100, seed=8)
    pts = pts[pts[:, 2] > 2e-3]  # in front of the face, where the particle lives
    b_loops = COIL.field(pts, 1.0)
    b_sheets = COIL.field_sheets(pts, 1.0)
    err = np.linalg.norm(b_sheets - b_loops, axis=1) / np.linalg.norm(b_loops, axis=1)
    assert 1e-7 < err.max() < 2e-3  # different models, same coil
    on_axis = COIL.field_sheets(np.array([0.0, 0.0, 0.015]), 1.0)
    assert on_axis[0] == 0.0 and on_axis[1] == 0.0
    with pytest.raises(ParameterError, match="outside the winding"):
        COIL.field_sheets([[15e-3, 0.0, -10e-3]], 1.0)
