"""Four-coil array and actuation map: symmetry, superposition, exact force, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.physics.actuation import ActuationMap
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray
from magcarrier.physics.particle import Particle
from magcarrier.validation import ParameterError

ARRAY = CoilArray()
ROT90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +x → +y


@pytest.fixture(scope="module")
def amap() -> ActuationMap:
    return ActuationMap.build(ARRAY, n=61)


def _plane_points(n: int, seed: int, half: float = 5e-3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-half, half, (n, 2))
    return np.concatenate([xy, np.zeros((n, 1))], axis=1)


def test_each_coil_is_the_coil_model_seen_from_its_side():
    p = np.array([[1e-3, 2e-3, 0.5e-3]])
    b, jac = ARRAY.unit_fields(p)
    # +x coil: coil-frame axial distance is 15 mm − x, transverse offset (y, z)
    local = np.array([[0.5e-3, 2e-3, 15e-3 - 1e-3]])
    bl = Coil().field(local, 1.0)[0]
    np.testing.assert_allclose(b[0, 0, 0], -bl[2], rtol=1e-12)
    assert b[0, 0, 0] < 0  # field points into the reservoir, i.e. along −x
    g = ARRAY.grad_b2(np.zeros((1, 3)), [1.0, 0, 0, 0])
    assert g[0, 0] > 0  # pulls toward +x
    assert np.all(np.isfinite(jac))


def test_fourfold_symmetry_of_unit_fields():
    p = _plane_points(20, 1)
    b, jac = ARRAY.unit_fields(p)
    b_rot, jac_rot = ARRAY.unit_fields(p @ ROT90.T)
    # rotating by +90° maps coil +x → +y and −x → −y
    for k_from, k_to in [(0, 2), (1, 3)]:
        np.testing.assert_allclose(b_rot[k_to], b[k_from] @ ROT90.T, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(
            jac_rot[k_to], ROT90 @ jac[k_from] @ ROT90.T, rtol=1e-9, atol=1e-12
        )
    # mirror x → −x swaps the ±x coils
    mirror = np.diag([-1.0, 1.0, 1.0])
    b_m, _ = ARRAY.unit_fields(p @ mirror)
    np.testing.assert_allclose(b_m[1], b[0] @ mirror, rtol=1e-10, atol=1e-14)


def test_field_vanishes_out_of_plane_in_water_plane_and_superposes():
    p = _plane_points(30, 2)
    b, jac = ARRAY.unit_fields(p)
    scale = np.abs(b).max()
    np.testing.assert_allclose(b[..., 2], 0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(jac[..., 2, :2], 0.0, atol=1e-10 * np.abs(jac).max())
    cur = np.array([0.3, 1.2, -0.4, 2.0])
    np.testing.assert_allclose(ARRAY.field(p, cur), np.einsum("k,kpi->pi", cur, b), rtol=1e-12)


def test_grad_b2_matches_finite_differences_with_cross_terms():
    p = _plane_points(25, 3)
    cur = np.array([1.0, 0.5, 0.8, 0.2])
    g = ARRAY.grad_b2(p, cur)
    h = 1e-7
    gfd = np.empty_like(g)
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        gfd[:, k] = (
            np.sum(ARRAY.field(p + d, cur) ** 2, -1) - np.sum(ARRAY.field(p - d, cur) ** 2, -1)
        ) / (2 * h)
    np.testing.assert_allclose(g, gfd, rtol=1e-5, atol=1e-6 * np.abs(gfd).max())
    single = sum(c**2 * ARRAY.grad_b2(p, np.eye(4)[k]) for k, c in enumerate(cur))
    assert np.abs(g - single).max() > 1e-3 * np.abs(g).max()  # cross terms matter


def test_actuation_map_matches_exact_model(amap):
    p = _plane_points(40, 4, half=4.9e-3)
    rng = np.random.default_rng(5)
    cur = rng.uniform(0, 2, (40, 4))
    g = amap.grad_b2(p[:, :2], cur)
    exact = np.stack([ARRAY.grad_b2(p[i], cur[i])[:2] for i in range(len(p))])
    assert np.abs(g - exact).max() < 1e-5 * np.abs(exact).max()
    part = Particle()
    f = amap.force(p[:, :2], cur, part)
    np.testing.assert_allclose(f, part.magnetic_coefficient * g, rtol=1e-12)


def test_unit_force_is_single_coil_force_per_ampere_squared(amap):
    xy = np.array([[1e-3, -2e-3], [0.0, 0.0]])
    uf = amap.unit_force(xy)
    assert uf.shape == (2, 4, 2)
    for k in range(4):
        i = np.zeros(4)
        i[k] = 1.7
        np.testing.assert_allclose(amap.force(xy, i), 1.7**2 * uf[:, k], rtol=1e-10)
    assert uf[1, 0, 0] > 0 and uf[1, 1, 0] < 0 and uf[1, 2, 1] > 0 and uf[1, 3, 1] < 0


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_map_is_symmetric_under_quarter_turn(x, y):
    amap = _MAP
    xy = np.array([x, y]) * 4e-3
    cur = np.array([1.0, 0.2, 0.0, 0.0])
    f = amap.grad_b2(xy, cur)
    f_rot = amap.grad_b2(ROT90[:2, :2] @ xy, np.array([0.0, 0.0, 1.0, 0.2]))
    np.testing.assert_allclose(f_rot, ROT90[:2, :2] @ f, rtol=1e-6, atol=1e-8 * np.abs(f).max())


_MAP = ActuationMap.build(n=41)


def test_batch_shapes_and_clamping(amap):
    xy = np.zeros((3, 5, 2))
    cur = np.ones((3, 5, 4))
    assert amap.force(xy, cur).shape == (3, 5, 2)
    assert amap.grad_b2(np.zeros(2), np.ones(4)).shape == (2,)
    inside = amap.contains(np.array([[0.0, 0.0], [6e-3, 0.0]]))
    assert inside.tolist() == [True, False]
    edge = amap.grad_b2(np.array([5e-3, 0.0]), np.ones(4))
    np.testing.assert_allclose(amap.grad_b2(np.array([7e-3, 0.0]), np.ones(4)), edge)


def test_bad_input_raises(amap):
    with pytest.raises(ParameterError, match="face_distance"):
        CoilArray(face_distance=0.0)
    with pytest.raises(ParameterError, match="coil"):
        CoilArray(coil="paper")
    with pytest.raises(ParameterError, match="currents"):
        ARRAY.field(np.zeros(3), [1.0, 0.0])
    with pytest.raises(ParameterError, match="currents"):
        ARRAY.grad_b2(np.zeros(3), [1.0, 0.0, np.nan, 0.0])
    with pytest.raises(ParameterError, match="points"):
        ARRAY.field(np.full(3, np.inf), np.ones(4))
    with pytest.raises(ParameterError, match="outside the winding"):
        ARRAY.field(np.array([20e-3, 12e-3, 0.0]), np.ones(4))
    with pytest.raises(ParameterError, match="half_width"):
        ActuationMap.build(half_width=20e-3)
    with pytest.raises(ParameterError, match="half_width"):
        ActuationMap.build(half_width=-1.0)
    with pytest.raises(ParameterError, match="n"):
        ActuationMap.build(n=2)
    with pytest.raises(ParameterError, match="xy"):
        amap.force(np.zeros(3), np.ones(4))
    with pytest.raises(ParameterError, match="currents"):
        amap.force(np.zeros(2), np.ones(3))
    with pytest.raises(ParameterError, match="xy"):
        amap.contains([np.nan, 0.0])


def test_paper_model_equals_exact_force_on_the_axis_of_a_single_coil(amap):
    """On the +x axis with only the +x coil on, Eq 10 with Eq 8's profile is exact."""
    from magcarrier.physics.actuation import paper_model_force
    from magcarrier.physics.eq9_fit import axial_db2_dx

    coil = ARRAY.coil
    xy = np.array([[-4e-3, 0.0], [0.0, 0.0], [3e-3, 0.0]])
    cur = np.array([1.5, 0.0, 0.0, 0.0])
    part = Particle()
    pp = paper_model_force(xy, cur, lambda d: axial_db2_dx(coil, d.ravel()).reshape(d.shape))
    exact = part.force(np.stack([ARRAY.grad_b2(np.append(p, 0.0), cur)[:2] for p in xy]))
    np.testing.assert_allclose(pp, exact, rtol=1e-9, atol=1e-12 * np.abs(exact).max())
    # off the axis, the paper's model has no transverse force; the exact one does
    off = np.array([[0.0, 3e-3]])
    assert paper_model_force(off, cur, lambda d: np.ones_like(d))[0, 1] == 0.0
    assert abs(amap.force(off, cur)[0, 1]) > 0.01 * abs(amap.force(off, cur)[0, 0])
    with pytest.raises(ParameterError, match="currents"):
        paper_model_force(xy, np.ones(3), np.ones_like)
    with pytest.raises(ParameterError, match="xy"):
        paper_model_force(np.zeros(3), np.ones(4), np.ones_like)


def test_plane_grid():
    from magcarrier.physics.coil_array import plane_grid

    g, pts = plane_grid(2e-3, 5)
    np.testing.assert_allclose(g, [-2e-3, -1e-3, 0, 1e-3, 2e-3])
    assert pts.shape == (5, 5, 3) and pts[4, 0, 0] == 2e-3 and pts[0, 4, 1] == 2e-3
    with pytest.raises(ParameterError, match="half_width"):
        plane_grid(0.0, 5)
    with pytest.raises(ParameterError, match="n"):
        plane_grid(1e-3, 1)


def test_superposed_field_is_divergence_and_curl_free_in_the_reservoir():
    """Finite differences of the field itself (not the analytic Jacobian), 3-D points."""
    rng = np.random.default_rng(11)
    p = rng.uniform([-5e-3, -5e-3, -2e-3], [5e-3, 5e-3, 2e-3], (30, 3))
    cur = np.array([1.0, -0.3, 0.6, 1.4])
    h = 1e-7
    jac = np.stack(
        [(ARRAY.field(p + h * e, cur) - ARRAY.field(p - h * e, cur)) / (2 * h) for e in np.eye(3)],
        axis=-1,
    )
    scale = np.linalg.norm(jac, axis=(1, 2))
    assert np.max(np.abs(np.trace(jac, axis1=1, axis2=2)) / scale) < 1e-6
    assert np.max(np.linalg.norm(jac - np.swapaxes(jac, 1, 2), axis=(1, 2)) / scale) < 1e-6
    _, analytic = ARRAY.field_and_jacobian(p, cur)
    np.testing.assert_allclose(analytic, jac, rtol=0, atol=1e-6 * scale.max())
