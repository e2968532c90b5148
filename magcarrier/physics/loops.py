"""Exact field of coaxial circular current loops and its analytic Jacobian.

One loop of radius ``a`` in the plane ``z = 0``, centred on the ``z`` axis, carrying
1 A counter-clockwise seen from ``+z``, has at cylindrical coordinates ``(ρ, ζ)``
(Simpson et al., NASA/TM-2001; Smythe, *Static and Dynamic Electricity*)::

    B_z = μ0/(2π) [(a² − ρ² − ζ²) E(m) + α² K(m)] / (α² β)
    B_ρ = μ0/(2π) ζ [(a² + ρ² + ζ²) E(m) − α² K(m)] / (α² β ρ)

with ``α² = a² + ρ² + ζ² − 2aρ``, ``β² = a² + ρ² + ζ² + 2aρ``, ``m = 4aρ/β²`` and
``K``, ``E`` the complete elliptic integrals of parameter ``m``
(:func:`scipy.special.ellipk`, :func:`scipy.special.ellipe`). The Jacobian uses the
analytic derivatives ``dK/dm``, ``dE/dm`` and the chain rule; ``∂B_ρ/∂ζ = ∂B_z/∂ρ``
(curl-free) and ``∂B_ρ/∂ρ = −∂B_z/∂ζ − B_ρ/ρ`` (divergence-free) give the rest.
Very near the axis (``ρ² < 1e-6 (a² + ζ²)``) the off-axis power series of the
on-axis field (to ``ρ⁴``) replaces the closed form, which there loses digits to
cancellation; both agree to ~1e-10 at the switch.

:func:`loop_sum` sums many coaxial loops (every radius at every axial position) at
many points, evaluating each distinct ``(ρ, ζ)`` pair once: on a regular grid whose
spacing divides the loop pitch this removes most of the work (see
:func:`loop_sum`). :func:`thin_solenoid_field_cyl` is the closed form of a
continuous current sheet (a winding layer without discrete turns). Everything is
SI: metres, amperes, tesla.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ellipe, ellipk, elliprf, elliprj

__all__ = [
    "MU0",
    "CylField",
    "cyl_to_cartesian",
    "grad_b2_from",
    "loop_axial_field",
    "loop_field_cyl",
    "loop_sum",
    "thin_solenoid_field_cyl",
]

MU0 = 4e-7 * np.pi
"""Vacuum permeability used throughout (T·m/A), as in the paper."""

_NEAR_AXIS = 1e-6  # switch to the power series below ρ²/(a²+ζ²) = this
_QUANTUM = 1e-12  # m; (ρ, ζ) pairs closer than this are evaluated once
_CHUNK = 200_000  # loop evaluations per block (bounds memory to ~50 MB)


@dataclass(frozen=True)
class CylField:
    """Axisymmetric field and its derivatives at points, cylindrical components.

    All arrays share one shape ``(...,)``; units T and T/m (per the loop currents).

    Attributes
    ----------
    b_rho : ndarray
        Radial component ``B_ρ`` (T).
    b_z : ndarray
        Axial component ``B_z`` (T).
    g : ndarray
        ``B_ρ/ρ`` (T/m), finite on the axis (where it is ``−½ ∂B_z/∂ζ``).
    dbz_dz : ndarray
        ``∂B_z/∂ζ`` (T/m).
    dbz_drho : ndarray
        ``∂B_z/∂ρ = ∂B_ρ/∂ζ`` (T/m).
    """

    b_rho: NDArray[np.float64]
    b_z: NDArray[np.float64]
    g: NDArray[np.float64]
    dbz_dz: NDArray[np.float64]
    dbz_drho: NDArray[np.float64]


def loop_axial_field(radius: ArrayLike, z: ArrayLike) -> NDArray[np.float64]:
    """On-axis field of a 1 A loop, ``μ0 a² / (2 (a² + z²)^{3/2})`` (T), broadcast."""
    a2 = np.asarray(radius, dtype=float) ** 2
    return MU0 * a2 / (2.0 * (a2 + np.asarray(z, dtype=float) ** 2) ** 1.5)


def loop_field_cyl(radius: ArrayLike, rho: ArrayLike, zeta: ArrayLike) -> CylField:
    """Field and derivatives of one 1 A loop of radius ``radius`` at ``z = 0``.

    Parameters
    ----------
    radius : array_like
        Loop radius ``a`` (m), > 0.
    rho : array_like
        Distance from the axis ``ρ`` (m), >= 0.
    zeta : array_like
        Axial coordinate relative to the loop plane ``ζ`` (m).
        The three inputs broadcast to one shape ``(...,)``; points on the wire
        (``ρ = a``, ``ζ = 0``) give non-finite values.

    Returns
    -------
    CylField
        Components of shape ``(...,)``, per ampere.
    """
    a, r, z = np.broadcast_arrays(
        np.asarray(radius, dtype=float), np.asarray(rho, dtype=float), np.asarray(zeta, dtype=float)
    )
    out = [np.empty(a.shape) for _ in range(5)]
    u = a * a + z * z
    near = r * r < _NEAR_AXIS * u
    if np.any(near):
        vals = _near_axis(a[near], r[near], z[near])
        for o, v in zip(out, vals, strict=True):
            o[near] = v
    far = ~near
    if np.any(far):
        vals = _closed_form(a[far], r[far], z[far])
        for o, v in zip(out, vals, strict=True):
            o[far] = v
    return CylField(*out)


def _near_axis(a, r, z):
    """Off-axis expansion of the on-axis field (exact to O(ρ⁵))."""
    u = a * a + z * z
    k = MU0 * a * a / 2.0
    f0 = u**-1.5
    f1 = -3.0 * z * u**-2.5
    f2 = (12.0 * z * z - 3.0 * a * a) * u**-3.5
    f3 = (45.0 * a * a * z - 60.0 * z**3) * u**-4.5
    f4 = (45.0 * a**4 - 540.0 * a * a * z * z + 360.0 * z**4) * u**-5.5
    r2 = r * r
    g = k * (-0.5 * f1 + r2 / 16.0 * f3)
    bz = k * (f0 - r2 / 4.0 * f2 + r2 * r2 / 64.0 * f4)
    dbz_dz = k * (f1 - r2 / 4.0 * f3)
    dbz_dr = k * (-0.5 * r * f2 + r * r2 / 16.0 * f4)
    return r * g, bz, g, dbz_dz, dbz_dr


def _closed_form(a, r, z):
    """Elliptic-integral closed form and its chain-rule derivatives."""
    c0 = MU0 / (2.0 * np.pi)
    s = a * a + r * r + z * z
    al2 = s - 2.0 * a * r
    be2 = s + 2.0 * a * r
    be = np.sqrt(be2)
    m = 4.0 * a * r / be2
    kk = ellipk(m)
    ee = ellipe(m)
    dk = (ee - (1.0 - m) * kk) / (2.0 * m * (1.0 - m))
    de = (ee - kk) / (2.0 * m)
    be4 = be2 * be2
    m_r = 4.0 * a * (a * a - r * r + z * z) / be4
    m_z = -8.0 * a * r * z / be4
    p = a * a - r * r - z * z
    nz = p * ee + al2 * kk
    d = al2 * be
    bz = c0 * nz / d
    g = c0 * z * (s * ee - al2 * kk) / (d * r * r)

    def dbz(p_q, al2_q, be2_q, m_q):
        nz_q = p_q * ee + p * de * m_q + al2_q * kk + al2 * dk * m_q
        d_q = al2_q * be + al2 * be2_q / (2.0 * be)
        return c0 * (nz_q * d - nz * d_q) / (d * d)

    dbz_dr = dbz(-2.0 * r, 2.0 * (r - a), 2.0 * (r + a), m_r)
    dbz_dz = dbz(-2.0 * z, 2.0 * z, 2.0 * z, m_z)
    return r * g, bz, g, dbz_dz, dbz_dr


def loop_sum(
    radii: ArrayLike,
    positions: ArrayLike,
    rho: ArrayLike,
    z: ArrayLike,
    weights: ArrayLike | None = None,
) -> CylField:
    """Field of a pack of coaxial loops: every radius at every axial position.

    ``Σ_i w_i Σ_j loop(radii[j], ρ, z − positions[i])`` with its derivatives.

    Each distinct pair ``(ρ, z − positions[i])`` (to 1e-12 m) is evaluated once for all
    radii and re-used wherever it recurs: points that share ``ρ`` and whose ``z``
    differ by a multiple of the loop pitch share most pairs. Nothing is cached
    between calls.

    Parameters
    ----------
    radii : array_like, shape (n_r,)
        Loop radii (m).
    positions : array_like, shape (n_p,)
        Axial positions of the loop planes (m).
    rho, z : array_like, shape (...,)
        Cylindrical coordinates of the points (m), broadcast together.
    weights : array_like, shape (n_p,), optional
        Current (A) in the loops at each axial position; default 1 A.

    Returns
    -------
    CylField
        Summed components of shape ``(...,)`` (T, T/m).
    """
    radii = np.atleast_1d(np.asarray(radii, dtype=float))
    pos = np.atleast_1d(np.asarray(positions, dtype=float))
    w = np.ones_like(pos) if weights is None else np.broadcast_to(weights, pos.shape).astype(float)
    r, zz = np.broadcast_arrays(np.asarray(rho, dtype=float), np.asarray(z, dtype=float))
    shape = r.shape
    r = r.ravel()
    zz = zz.ravel()
    if r.size == 0:
        return CylField(*np.zeros((5, *shape)))
    # distinct points (ρ, z), then distinct (ρ, ζ = z − position) pairs; both found
    # through ranks of the quantised coordinates, so that the (points × positions)
    # pairs are deduplicated by table look-ups instead of a sort
    ir = _rank(np.rint(r / _QUANTUM).astype(np.int64))
    kz = np.rint(zz / _QUANTUM).astype(np.int64)
    iz = _rank(kz)
    p_first, p_inv = _dedupe(ir, iz, int(ir.max()) + 1, int(iz.max()) + 1)
    rp, zp = r[p_first], zz[p_first]
    uz_first = np.zeros(int(iz.max()) + 1, dtype=np.intp)
    uz_first[iz] = np.arange(iz.size)
    kpos = np.rint(pos / _QUANTUM).astype(np.int64)
    zeta_table = _rank((kz[uz_first][:, None] - kpos[None, :]).ravel()).reshape(-1, len(pos))
    izeta = zeta_table[iz[p_first]]  # (n_pts, n_p) ranks of ζ
    iradial = np.broadcast_to(ir[p_first][:, None], izeta.shape).ravel()
    first, inv = _dedupe(iradial, izeta.ravel(), int(ir.max()) + 1, int(zeta_table.max()) + 1)
    inv = inv.reshape(izeta.shape)
    pair_r = rp[first // len(pos)]
    pair_z = zp[first // len(pos)] - pos[first % len(pos)]
    vals = _sum_radii(radii, pair_r, pair_z)  # (5, n_pairs)
    per_pt = np.empty((5, len(p_first)))
    step = max(1, _CHUNK // max(1, len(pos)))
    for i0 in range(0, len(p_first), step):
        sl = slice(i0, i0 + step)
        per_pt[:, sl] = vals[:, inv[sl]] @ w
    full = per_pt[:, p_inv].reshape((5, *shape))
    return CylField(*full)


def _rank(a: NDArray[np.int64]) -> NDArray[np.intp]:
    """Rank of each element among the distinct values of ``a`` (same shape)."""
    return np.unique(a, return_inverse=True)[1].reshape(a.shape)


def _dedupe(
    a: NDArray[np.intp], b: NDArray[np.intp], na: int, nb: int
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Distinct ``(a, b)`` rank pairs: an original index of each, and each element's pair.

    Uses a dense ``na × nb`` occupancy table when it is small enough, else a sort.
    """
    code = a.astype(np.int64) * nb + b
    if na * nb <= max(4 * code.size, 1 << 20):
        present = np.zeros(na * nb, dtype=bool)
        present[code] = True
        slot = np.cumsum(present) - 1
        inv = slot[code]
        n_u = int(slot[-1]) + 1
    else:
        _, inv = np.unique(code, return_inverse=True)
        inv = inv.ravel()
        n_u = int(inv.max()) + 1
    first = np.empty(n_u, dtype=np.intp)
    first[inv] = np.arange(code.size)
    return first, inv


def _sum_radii(radii, rho, zeta):
    """Sum of :func:`loop_field_cyl` over ``radii`` at 1-D pairs, in blocks."""
    out = np.empty((5, len(rho)))
    step = max(1, _CHUNK // len(radii))
    for i0 in range(0, len(rho), step):
        sl = slice(i0, i0 + step)
        f = loop_field_cyl(radii[:, None], rho[None, sl], zeta[None, sl])
        for k, comp in enumerate((f.b_rho, f.b_z, f.g, f.dbz_dz, f.dbz_drho)):
            out[k, sl] = comp.sum(axis=0)
    return out


def cyl_to_cartesian(
    f: CylField, x: ArrayLike, y: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cartesian field and Jacobian of an axisymmetric field about the ``z`` axis.

    Parameters
    ----------
    f : CylField
        Cylindrical components at the points, shape ``(...,)``.
    x, y : array_like, shape (...,)
        Transverse coordinates of the same points (m).

    Returns
    -------
    b : ndarray, shape (..., 3)
        ``(B_x, B_y, B_z)`` (T).
    jac : ndarray, shape (..., 3, 3)
        ``jac[..., i, j] = ∂B_i/∂x_j`` (T/m); symmetric and traceless.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    rho = np.hypot(x, y)
    on_axis = rho == 0.0
    safe = np.where(on_axis, 1.0, rho)
    c = np.where(on_axis, 1.0, x / safe)
    s = np.where(on_axis, 0.0, y / safe)
    b = np.stack([f.g * x, f.g * y, f.b_z], axis=-1)
    brr = -f.dbz_dz - f.g  # ∂B_ρ/∂ρ
    jac = np.empty((*rho.shape, 3, 3))
    jac[..., 0, 0] = brr * c * c + f.g * s * s
    jac[..., 1, 1] = brr * s * s + f.g * c * c
    jac[..., 0, 1] = jac[..., 1, 0] = (brr - f.g) * c * s
    jac[..., 0, 2] = jac[..., 2, 0] = f.dbz_drho * c
    jac[..., 1, 2] = jac[..., 2, 1] = f.dbz_drho * s
    jac[..., 2, 2] = f.dbz_dz
    return b, jac


def grad_b2_from(b: NDArray[np.float64], jac: NDArray[np.float64]) -> NDArray[np.float64]:
    """``∇|B|² = 2 Jᵀ B`` from a field (..., 3) (T) and its Jacobian (..., 3, 3) (T/m); T²/m."""
    return 2.0 * (b[..., None, :] @ jac)[..., 0, :]


def _cel(kc: NDArray[np.float64], p: NDArray[np.float64], a: float, b: ArrayLike):
    """Bulirsch's complete elliptic integral ``cel(kc, p, a, b)`` via Carlson's RF, RJ (p > 0)."""
    zero = np.zeros_like(kc)
    one = np.ones_like(kc)
    k2 = kc * kc
    return a * elliprf(zero, k2, one) + (np.asarray(b) - p * a) / 3.0 * elliprj(zero, k2, one, p)


def thin_solenoid_field_cyl(
    radius: float, length: float, rho: ArrayLike, zeta: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Field of a thin finite solenoid (current sheet), per ampere-turn per metre.

    Closed form of Derby & Olbert, Am. J. Phys. 78, 229 (2010), with Bulirsch's
    ``cel`` written through Carlson's integrals (:func:`scipy.special.elliprf`,
    :func:`scipy.special.elliprj`). The sheet has radius ``radius`` and spans
    ``−length/2 <= ζ <= length/2``; its surface current is 1 A/m (multiply by ``n I``).

    Parameters
    ----------
    radius, length : float
        Sheet radius and length (m).
    rho, zeta : array_like, shape (...,)
        Cylindrical coordinates relative to the sheet's centre (m); not on the sheet.

    Returns
    -------
    b_rho, b_z : ndarray, shape (...,)
        Field components (T per A/m).
    """
    rho, zeta = np.broadcast_arrays(np.asarray(rho, dtype=float), np.asarray(zeta, dtype=float))
    a = float(radius)
    half = float(length) / 2.0
    b0 = MU0 / np.pi
    gamma = (a - rho) / (a + rho)
    b_rho = np.zeros(rho.shape)
    b_z = np.zeros(rho.shape)
    for sign, zz in ((1.0, zeta + half), (-1.0, zeta - half)):
        den = np.sqrt(zz * zz + (a + rho) ** 2)
        alpha = a / den
        beta = zz / den
        kc = np.sqrt(zz * zz + (a - rho) ** 2) / den
        b_rho += sign * b0 * alpha * _cel(kc, np.ones_like(kc), 1.0, -1.0)
        b_z += sign * b0 * a / (a + rho) * beta * _cel(kc, gamma * gamma, 1.0, gamma)
    return b_rho, b_z
