"""The actuation map: per-coil unit-current field and Jacobian over the water plane.

:meth:`ActuationMap.build` samples the exact four-coil model
(:meth:`magcarrier.array.CoilArray.unit_fields`) on an ``n × n`` grid of the water
plane ``z = 0`` and fits one bicubic spline (:class:`scipy.interpolate.RectBivariateSpline`)
per channel: the in-plane field ``(B_x, B_y)`` of each coil at 1 A and its in-plane
derivatives ``∂B_{x,y}/∂{x,y}``. In that plane ``B_z`` and its in-plane derivatives
vanish by the mirror symmetry ``z → −z`` of the array (the coil axes lie in it), so
the in-plane force needs nothing else. The force is the exact bilinear form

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

from magcarrier.array import COIL_NAMES, CoilArray
from magcarrier.particle import Particle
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
    """

    array: CoilArray
    half_width: float
    grid: NDArray[np.float64] = field(repr=False)
    b: NDArray[np.float64] = field(repr=False)
    jac: NDArray[np.float64] = field(repr=False)
    _splines: tuple[RectBivariateSpline, ...] = field(repr=False)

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
            Samples per axis, >= 4; default 101 (0.1 mm spacing).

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
        splines = tuple(
            RectBivariateSpline(g, g, chans[k, :, :, c], kx=3, ky=3, s=0)
            for k in range(4)
            for c in range(6)
        )
        return cls(array, float(half_width), g, b, jac, splines)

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
        q = np.clip(p.reshape(-1, 2), -self.half_width, self.half_width)
        vals = np.stack([s.ev(q[:, 0], q[:, 1]) for s in self._splines], axis=-1)
        vals = vals.reshape(*shape, 4, 6)
        return vals[..., :2], vals[..., 2:].reshape(*shape, 4, 2, 2)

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
        b, jac = self.unit_fields(xy)
        bt = np.einsum("...k,...kc->...c", i, b)
        jt = np.einsum("...k,...kcj->...cj", i, jac)
        return 2.0 * np.einsum("...cj,...c->...j", jt, bt)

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
        e.g. a :class:`magcarrier.fit.CubicFit`, :func:`magcarrier.paper.eq9_paper`
        (vectorised) or :func:`magcarrier.fit.axial_db2_dx` bound to a coil.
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
