"""The actuation map: per-coil unit-current field and Jacobian over the water plane.

:meth:`ActuationMap.build` samples the exact four-coil model
(:meth:`magcarrier.physics.coil_array.CoilArray.unit_fields`) on an ``n × n`` grid of the water
plane ``z = 0`` and fits one interpolating bicubic spline
(:class:`scipy.interpolate.RectBivariateSpline`, ``s = 0``, C² across cells) per channel:
the in-plane field ``(B_x, B_y)`` of each coil at 1 A and its in-plane derivatives
``∂B_{x,y}/∂{x,y}`` (24 channels). The splines are then converted, exactly (to
rounding), to one bicubic polynomial per grid cell in the cell's centred coordinates
``u, v ∈ [-½, ½]``, stacked over the channels (:attr:`ActuationMap.coeffs`), so that
:meth:`ActuationMap.unit_fields` evaluates every channel at every point with a handful
of numpy operations (find the cell, gather its ``4 × 4 × 24`` coefficients, contract
with ``(1, u, u², u³)`` and ``(1, v, v², v³)``) instead of one spline call per channel.
The Jacobian channels are interpolated from the exact Jacobian, not differentiated
from the field channels; the two agree to the interpolation error (about 1e-6 of the
Jacobian's maximum at 0.2 mm spacing). In that plane ``B_z`` and its in-plane
derivatives vanish by the mirror symmetry ``z → −z`` of the array (the coil axes lie
in it), so the in-plane force needs nothing else. The force is the exact bilinear form::

    F = a ∇_xy |Σ_k I_k B_k|² = 2a (Σ_k I_k J_k)ᵀ (Σ_k I_k B_k),

cross terms between coils included. Points outside the mapped square are
evaluated at the nearest point of its edge (use :meth:`ActuationMap.contains`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import RectBivariateSpline

from magcarrier.physics.coil_array import COIL_NAMES, CoilArray
from magcarrier.physics.particle import Particle
from magcarrier.validation import require, require_finite_array, require_int, require_positive

__all__ = ["ActuationMap", "paper_model_force"]


@dataclass(frozen=True, eq=False)
class ActuationMap:
    """Spline interpolant of the per-coil unit fields over the water plane.

    Build with :meth:`build`; the fields are read-only afterwards.

    Attributes
    ----------
    array : CoilArray
        The coil array that was sampled.
    half_width : float
        The map covers ``[−half_width, half_width]²`` (m).
    grid : ndarray, shape (n,)
        Sample coordinates along x and y (m).
    b : ndarray, shape (4, n, n, 2)
        Sampled in-plane unit fields ``(B_x, B_y)`` (T/A), index ``[k, ix, iy, c]``.
    jac : ndarray, shape (4, n, n, 2, 2)
        Sampled ``∂B_c/∂x_j`` (T/(m·A)), index ``[k, ix, iy, c, j]``.
    coeffs : ndarray, shape (n - 1, n - 1, 4, 4, 24)
        Bicubic coefficients of each cell, index ``[ix, iy, a, b, ch]``: in cell
        ``(ix, iy)`` channel ``ch`` is ``Σ_ab coeffs[ix, iy, a, b, ch]·u^a·v^b`` with
        ``u = (x - x_c)/Δ``, ``v = (y - y_c)/Δ`` around the cell centre ``(x_c, y_c)``;
        channels ``ch = 6k + c`` are ``B_x, B_y, ∂B_x/∂x, ∂B_x/∂y, ∂B_y/∂x, ∂B_y/∂y``
        of coil ``k`` (units as ``b`` and ``jac``).
    """

    array: CoilArray
    half_width: float
    grid: NDArray[np.float64] = field(repr=False)
    b: NDArray[np.float64] = field(repr=False)
    jac: NDArray[np.float64] = field(repr=False)
    coeffs: NDArray[np.float64] = field(repr=False)

    @classmethod
    def build(
        cls, array: CoilArray | None = None, half_width: float = 5e-3, n: int = 101
    ) -> ActuationMap:
        """Sample the exact model on an ``n × n`` grid and fit the splines.

        Parameters
        ----------
        array : CoilArray, optional
            The coil array (default: the paper's).
        half_width : float
            Half side of the mapped square (m); default 5 mm (the 10 × 10 mm reservoir).
            Must leave the coil faces outside: ``< array.face_distance``.
        n : int
            Samples per axis, >= 4; default 101 (0.1 mm spacing). The cell coefficients
            take ``3072·(n - 1)²`` bytes (7.7 MB at n = 51, 31 MB at n = 101). Measured
            max error against the exact field at off-grid points, relative to each
            channel's maximum: B 8e-8 / 4e-9 / 2e-10 and ∂B/∂x 4e-7 / 2e-8 / 1.5e-9 at
            n = 26 / 51 / 101 (``tests/test_actuation.py``).

        Returns
        -------
        ActuationMap
        """
        array = array or CoilArray()
        require_positive("half_width", half_width)
        require(
            half_width < array.face_distance,
            "half_width",
            half_width,
            f"< face_distance ({array.face_distance:g})",
        )
        n = require_int("n", n, minimum=4)
        g = np.linspace(-half_width, half_width, n)
        xx, yy = np.meshgrid(g, g, indexing="ij")
        pts = np.stack([xx, yy, np.zeros_like(xx)], axis=-1)
        b3, j3 = array.unit_fields(pts)
        b = np.ascontiguousarray(b3[..., :2])
        jac = np.ascontiguousarray(j3[..., :2, :2])
        chans = np.concatenate([b.reshape(4, n, n, 2), jac.reshape(4, n, n, 4)], axis=-1)
        # Each channel's spline is one bicubic polynomial per cell: sample it at 4 × 4
        # points strictly inside every cell and solve the (well-conditioned) Vandermonde
        # systems for its coefficients in the cell's centred coordinates.
        nodes = np.array([-0.375, -0.125, 0.125, 0.375])
        inv_v = np.linalg.inv(nodes[:, None] ** np.arange(4))  # (4 coeffs, 4 nodes)
        step = g[1] - g[0]
        at = (0.5 * (g[:-1] + g[1:])[:, None] + step * nodes).ravel()  # (4(n-1),)
        coeffs = np.empty((n - 1, n - 1, 4, 4, 24))
        for k in range(4):
            for c in range(6):
                spl = RectBivariateSpline(g, g, chans[k, :, :, c], kx=3, ky=3, s=0)
                vals = spl(at, at).reshape(n - 1, 4, n - 1, 4)  # [ix, node_x, iy, node_y]
                coeffs[..., 6 * k + c] = np.einsum("ar,xrys,bs->xyab", inv_v, vals, inv_v)
        coeffs.setflags(write=False)
        return cls(array, float(half_width), g, b, jac, coeffs)

    def contains(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether points (m), shape (..., 2), lie inside the mapped square; shape (...,)."""
        p = require_finite_array("xy", xy)
        return np.all(np.abs(p) <= self.half_width, axis=-1)

    def unit_fields(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Interpolated per-coil unit fields and Jacobians.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Points in the water plane (m).

        Returns
        -------
        b : ndarray, shape (..., 4, 2)
            In-plane field of each coil at 1 A (T/A).
        jac : ndarray, shape (..., 4, 2, 2)
            ``∂B_c/∂x_j`` of each coil at 1 A (T/(m·A)).
        """
        p = require_finite_array("xy", xy)
        require(p.ndim >= 1 and p.shape[-1] == 2, "xy", p, "an array of shape (..., 2)")
        shape = p.shape[:-1]
        vals = self._channels(p.reshape(-1, 2)).reshape(*shape, 4, 6)
        return vals[..., :2], vals[..., 2:].reshape(*shape, 4, 2, 2)

    def _channels(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """All 24 channels at finite points ``q`` (P, 2) m, clamped to the map; (P, 24)."""
        g, hw = self.grid, self.half_width
        s = (np.minimum(np.maximum(q, -hw), hw) + hw) * ((g.size - 1) / (2.0 * hw))
        cell = np.minimum(s.astype(np.intp), g.size - 2)  # s >= 0: truncation is floor
        u = s - cell - 0.5  # centred cell coordinates in [-1/2, 1/2], (P, 2)
        pw = np.empty((*u.shape, 4))  # 1, u, u², u³ (products: faster than a power)
        pw[..., 0] = 1.0
        pw[..., 1] = u
        np.multiply(u, u, out=pw[..., 2])
        np.multiply(pw[..., 2], u, out=pw[..., 3])
        c = self.coeffs[cell[:, 0], cell[:, 1]].reshape(-1, 4, 96)  # (P, a, b·ch)
        cy = (pw[:, 0, None, :] @ c).reshape(-1, 4, 24)  # Σ_a u^a c_ab: (P, b, ch)
        return (pw[:, 1, None, :] @ cy)[:, 0]

    def _grad_b2(self, p: NDArray[np.float64], i: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`grad_b2` for validated ``p`` (..., 2) m and ``i`` (..., 4) A; T²/m."""
        vals = self._channels(p.reshape(-1, 2)).reshape(*p.shape[:-1], 4, 6)
        # the superposed field and Jacobian first, Σ_k I_k (B_k, J_k): (..., 6)
        m = (i[..., None, :] @ vals)[..., 0, :]
        # ∇_j |B|² = 2 Σ_c B_c ∂B_c/∂x_j, channels (B_x, B_y, ∂_xB_x, ∂_yB_x, ∂_xB_y, ∂_yB_y)
        return 2.0 * (m[..., 0:1] * m[..., 2:4] + m[..., 1:2] * m[..., 4:6])

    def grad_b2(self, xy: ArrayLike, currents: ArrayLike) -> NDArray[np.float64]:
        """In-plane ``∇|Σ_k I_k B_k|²`` (T²/m), shape (..., 2).

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Points (m).
        currents : array_like, shape (..., 4)
            Coil currents (A), order ``(+x, −x, +y, −y)``; broadcast against ``xy``.
        """
        i = require_finite_array("currents", currents)
        require(i.ndim >= 1 and i.shape[-1] == 4, "currents", i, "an array of shape (..., 4)")
        p = require_finite_array("xy", xy)
        require(p.ndim >= 1 and p.shape[-1] == 2, "xy", p, "an array of shape (..., 2)")
        return self._grad_b2(p, i)

    def force(
        self, xy: ArrayLike, currents: ArrayLike, particle: Particle | None = None
    ) -> NDArray[np.float64]:
        """Magnetic force on the particle, ``a ∇|B|²`` (N), shape (..., 2).

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Particle positions (m).
        currents : array_like, shape (..., 4)
            Coil currents (A), broadcast against ``xy``.
        particle : Particle, optional
            Default: the paper's particle.
        """
        particle = particle or Particle()
        return particle.magnetic_coefficient * self.grad_b2(xy, currents)

    def unit_force(self, xy: ArrayLike, particle: Particle | None = None) -> NDArray[np.float64]:
        """Force of each coil alone per ampere squared (N/A²), shape (..., 4, 2).

        ``2a J_kᵀ B_k``: no cross terms; the force of coil ``k`` at current ``I`` is
        ``I² · unit_force[..., k, :]``.
        """
        particle = particle or Particle()
        b, jac = self.unit_fields(xy)
        return 2.0 * particle.magnetic_coefficient * np.einsum("...kcj,...kc->...kj", jac, b)


_DIRECTIONS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def paper_model_force(
    xy: ArrayLike,
    currents: ArrayLike,
    f_of_distance: Callable[[NDArray[np.float64]], ArrayLike],
    face_distance: float = 15e-3,
    particle: Particle | None = None,
) -> NDArray[np.float64]:
    """The paper's force model: each coil alone, on its axis (Eq 10), summed.

    ``F = a Σ_k I_k² f(d − xy·u_k) u_k`` with ``u_k`` the direction toward coil ``k``
    (order ``(+x, −x, +y, −y)``): no transverse component, no cross terms, the
    axial profile used even off the axis.

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        Particle positions (m).
    currents : array_like, shape (..., 4)
        Coil currents (A), broadcast against ``xy``.
    f_of_distance : callable
        ``|∂B̃²/∂x|`` (T²/(m·A²)) as a function of the distance from a coil face (m),
        e.g. a :class:`magcarrier.physics.eq9_fit.CubicFit`, :func:`magcarrier.paper.eq9_paper`
        (vectorised) or :func:`magcarrier.physics.eq9_fit.axial_db2_dx` bound to a coil.
    face_distance : float
        Distance from the centre to each face (m).
    particle : Particle, optional
        Default: the paper's particle.

    Returns
    -------
    ndarray, shape (..., 2)
        Force (N).
    """
    particle = particle or Particle()
    p = require_finite_array("xy", xy)
    require(p.ndim >= 1 and p.shape[-1] == 2, "xy", p, "an array of shape (..., 2)")
    i = require_finite_array("currents", currents)
    require(
        i.ndim >= 1 and i.shape[-1] == len(COIL_NAMES), "currents", i, "an array of shape (..., 4)"
    )
    dist = face_distance - p @ _DIRECTIONS.T  # (..., 4)
    f = np.asarray(f_of_distance(dist), dtype=float)
    return particle.magnetic_coefficient * np.einsum("...k,kc->...c", i**2 * f, _DIRECTIONS)
