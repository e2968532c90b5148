"""ActuationMap: the stacked per-cell bicubic evaluation against scipy's splines and the
exact four-coil field; smoothness and gradient consistency of the interpolant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline

from magcarrier.physics.actuation import ActuationMap
from magcarrier.physics.coil_array import CoilArray
from magcarrier.validation import ParameterError

ARRAY = CoilArray()
MAP = ActuationMap.build(ARRAY, n=51)  # the simulator's default resolution
HW = MAP.half_width


def _exact(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact in-plane unit fields (..., 4, 2) and Jacobians (..., 4, 2, 2) of the array."""
    p3 = np.concatenate([xy, np.zeros((*xy.shape[:-1], 1))], axis=-1)
    b, jac = ARRAY.unit_fields(p3)
    return np.moveaxis(b[..., :2], 0, -2), np.moveaxis(jac[..., :2, :2], 0, -3)


def _off_grid(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-HW, HW, (n, 2))


def test_cells_reproduce_scipy_splines_of_every_channel():
    """The stacked cell polynomials are the not-a-knot bicubic splines of each channel."""
    g, n = MAP.grid, MAP.grid.size
    xy = _off_grid(500, 1)
    xy[:4] = [[-HW, -HW], [HW, HW], [g[3], g[7]], [0.0, 0.0]]  # corners and nodes too
    b, jac = MAP.unit_fields(xy)
    chans = np.concatenate([MAP.b.reshape(4, n, n, 2), MAP.jac.reshape(4, n, n, 4)], axis=-1)
    for k in range(4):
        ours = np.concatenate([b[:, k], jac[:, k].reshape(-1, 4)], axis=-1)
        for c in range(6):
            ref = RectBivariateSpline(g, g, chans[k, :, :, c], kx=3, ky=3, s=0).ev(
                xy[:, 0], xy[:, 1]
            )
            scale = np.abs(chans[k, :, :, c]).max()
            np.testing.assert_allclose(ours[:, c], ref, rtol=0, atol=1e-12 * scale)


def test_interpolates_the_samples_at_the_nodes():
    g = MAP.grid
    xx, yy = np.meshgrid(g, g, indexing="ij")
    b, jac = MAP.unit_fields(np.stack([xx, yy], axis=-1))
    np.testing.assert_allclose(b, np.moveaxis(MAP.b, 0, -2), rtol=0, atol=1e-12 * MAP.b.max())
    np.testing.assert_allclose(
        jac, np.moveaxis(MAP.jac, 0, -3), rtol=0, atol=1e-12 * np.abs(MAP.jac).max()
    )


@pytest.mark.slow
@pytest.mark.parametrize(("n", "tol_b", "tol_j"), [(26, 3e-7, 2e-6), (51, 2e-8, 1e-7)])
def test_error_against_the_exact_field_off_the_grid(n, tol_b, tol_j):
    """Max error at random off-grid points relative to the channel's max; O(Δ⁴) for B.

    Measured: n = 26 (0.4 mm): B 8e-8, J 4e-7; n = 51 (0.2 mm): B 4e-9, J 2e-8.
    """
    amap = MAP if n == 51 else ActuationMap.build(ARRAY, n=n)
    xy = _off_grid(2000, n)
    b, jac = amap.unit_fields(xy)
    be, je = _exact(xy)
    assert np.abs(b - be).max() <= tol_b * np.abs(be).max()
    assert np.abs(jac - je).max() <= tol_j * np.abs(je).max()
    cur = np.array([0.7, 0.0, 0.4, 0.0])
    p3 = np.concatenate([xy, np.zeros((len(xy), 1))], axis=-1)
    ge = ARRAY.grad_b2(p3, cur)[:, :2]
    assert np.abs(amap.grad_b2(xy, cur) - ge).max() <= 2 * tol_j * np.abs(ge).max()


def test_jacobian_channels_agree_with_the_derivative_of_the_field_channels():
    """Gradient consistency: ∂(interpolated B)/∂x_j ≈ interpolated ∂B/∂x_j, and the
    interpolated Jacobian is curl-free (∂B_x/∂y = ∂B_y/∂x) as the field in free space."""
    h = 1e-7
    xy = _off_grid(1000, 2) * (1 - 4 * h / HW)  # keep xy ± h inside the map
    jac = MAP.unit_fields(xy)[1]
    fd = np.stack(
        [
            (MAP.unit_fields(xy + d)[0] - MAP.unit_fields(xy - d)[0]) / (2 * h)
            for d in (np.array([h, 0.0]), np.array([0.0, h]))
        ],
        axis=-1,
    )
    scale = np.abs(jac).max()
    assert np.abs(fd - jac).max() <= 5e-6 * scale
    np.testing.assert_allclose(jac[..., 0, 1], jac[..., 1, 0], rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("axis", [0, 1])
def test_c2_across_every_cell_edge(axis):
    """Adjacent cells' polynomials agree on their common edge in value, slope and
    curvature across it (coefficient by coefficient, so for every point of the edge)."""
    c = np.moveaxis(MAP.coeffs, (axis, 2 + axis), (0, 2))  # [i along axis, j, a across, ..]
    a = np.arange(4.0)[:, None, None]
    scale = np.abs(c).max(axis=(0, 1, 2, 3))
    for order in range(3):
        # d^order/du^order of Σ_a c_a u^a at u = +1/2 (left cell) and u = -1/2 (right cell)
        fac = np.prod([a - m for m in range(order)], axis=0) if order else np.ones_like(a)
        left = np.sum(c[:-1] * (fac * 0.5 ** np.maximum(a - order, 0)), axis=2)
        right = np.sum(c[1:] * (fac * (-0.5) ** np.maximum(a - order, 0)), axis=2)
        assert np.max(np.abs(left - right) / scale) <= 1e-9, order


def test_grad_b2_is_the_bilinear_form_of_the_unit_fields_and_broadcasts():
    xy = np.array([1.2e-3, -0.7e-3])
    cur = np.random.default_rng(3).uniform(0, 1, (5, 4))
    g = MAP.grad_b2(xy, cur)
    b, jac = MAP.unit_fields(xy)
    bt = cur @ b.reshape(4, 2)
    jt = np.einsum("nk,kcj->ncj", cur, jac)
    np.testing.assert_allclose(g, 2 * np.einsum("ncj,nc->nj", jt, bt), rtol=1e-12)
    assert MAP.grad_b2(np.zeros((3, 1, 2)), np.ones((7, 4))).shape == (3, 7, 2)


def test_clamps_outside_and_coefficients_are_read_only():
    inside, outside = np.array([HW, -0.3e-3]), np.array([HW + 2e-3, -0.3e-3])
    for a, b in zip(MAP.unit_fields(inside), MAP.unit_fields(outside), strict=True):
        np.testing.assert_array_equal(a, b)
    assert MAP.coeffs.shape == (50, 50, 4, 4, 24)
    with pytest.raises(ValueError):
        MAP.coeffs[0, 0, 0, 0, 0] = 1.0


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: MAP.unit_fields(np.zeros(3)), "xy"),
        (lambda: MAP.unit_fields(np.array([np.nan, 0.0])), "xy"),
        (lambda: MAP.unit_fields(np.float64(0.0)), "xy"),
        (lambda: MAP.grad_b2(np.zeros(3), np.ones(4)), "xy"),
        (lambda: MAP.grad_b2(np.array([np.inf, 0.0]), np.ones(4)), "xy"),
        (lambda: MAP.grad_b2(np.zeros(2), np.array([1.0, np.nan, 0.0, 0.0])), "currents"),
        (lambda: MAP.unit_force(np.zeros(4)), "xy"),
    ],
)
def test_bad_input_raises(call, name):
    with pytest.raises(ParameterError, match=name):
        call()
