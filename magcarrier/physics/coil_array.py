"""The paper's four-coil array around the reservoir (superposed field and ∇|B|²).

Reservoir frame: origin at the reservoir centre, ``x`` and ``y`` in the water
plane, ``z`` up. Coil order everywhere: ``(+x, −x, +y, −y)``; the "+x coil" sits on
the ``+x`` side with its face ``face_distance`` from the centre and its axis along
``−x`` (its own ``+z`` points into the reservoir), so it pulls a paramagnetic
particle toward ``+x``. "Same current direction in all coils" (paper §2.1) is
taken as: a positive current makes every coil's field at its face point into the
reservoir (all four present the same pole to the workspace); the fields of two
opposite coils therefore oppose each other at the centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.physics.coil import Coil
from magcarrier.physics.loops import grad_b2_from
from magcarrier.validation import (
    require,
    require_finite_array,
    require_int,
    require_points,
    require_positive,
)

__all__ = ["COIL_NAMES", "CoilArray", "plane_grid"]

COIL_NAMES = ("+x", "-x", "+y", "-y")
"""Coil order used by every array of currents."""

_OUTWARD = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])


@dataclass(frozen=True)
class CoilArray:
    """Four identical coils on ``+x, −x, +y, −y`` around the reservoir centre.

    Parameters
    ----------
    coil : Coil
        The electromagnet (default: the paper's).
    face_distance : float
        Distance from the reservoir centre to each coil face (m); 15 mm.

    Examples
    --------
    >>> from magcarrier import CoilArray
    >>> coils = CoilArray()
    >>> (coils.face_centres * 1e3).round(1).tolist()  # mm
    [[15.0, 0.0, 0.0], [-15.0, 0.0, 0.0], [0.0, 15.0, 0.0], [0.0, -15.0, 0.0]]
    >>> g = coils.grad_b2([[0.0, 0.0, 0.0]], [1.0, 0.0, 0.0, 0.0])  # +x coil at 1 A
    >>> bool(g[0, 0] > 0), g[0, 1:].tolist()  # ∇|B|² at the centre points at the +x coil
    (True, [0.0, 0.0])
    """

    coil: Coil = field(default_factory=Coil)
    face_distance: float = 15e-3

    def __post_init__(self) -> None:
        require(isinstance(self.coil, Coil), "coil", self.coil, "a magcarrier.physics.coil.Coil")
        require_positive("face_distance", self.face_distance)

    @cached_property
    def rotations(self) -> NDArray[np.float64]:
        """Rotation matrices reservoir → coil frame, shape (4, 3, 3).

        Row 2 of each is the coil axis (``−`` outward direction); rows 0 and 1
        complete a right-handed frame.
        """
        rots = np.empty((4, 3, 3))
        up = np.array([0.0, 0.0, 1.0])
        for k, out in enumerate(_OUTWARD):
            ez = -out
            ex = up
            ey = np.cross(ez, ex)
            rots[k] = np.stack([ex, ey, ez])
        return rots

    @cached_property
    def face_centres(self) -> NDArray[np.float64]:
        """Centres of the four coil faces in the reservoir frame (m), shape (4, 3)."""
        return _OUTWARD * self.face_distance

    def to_coil_frame(self, points: ArrayLike) -> NDArray[np.float64]:
        """Points in each coil's frame, shape (4, ..., 3) (m)."""
        p = require_points("points", points)
        rel = p[None] - self.face_centres.reshape(4, *([1] * (p.ndim - 1)), 3)
        return np.einsum("kij,k...j->k...i", self.rotations, rel)

    def unit_fields(self, points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-coil field and Jacobian at 1 A, in the reservoir frame.

        All four coils are evaluated in one call of the loop sum, so points that are
        images of each other under the array's symmetry share their work.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Points in the reservoir frame (m).

        Returns
        -------
        b : ndarray, shape (4, ..., 3)
            Field of each coil at 1 A (T/A).
        jac : ndarray, shape (4, ..., 3, 3)
            ``jac[k, ..., i, j] = ∂B_i/∂x_j`` of coil ``k`` at 1 A (T/(m·A)).
        """
        local = self.to_coil_frame(points)
        b, jac = self.coil.field_and_jacobian(local, 1.0)
        rot = self.rotations
        shape = (4, *([1] * (local.ndim - 2)))
        rt = rot.reshape(*shape, 3, 3)
        b_g = (b[..., None, :] @ rt)[..., 0, :]  # Rᵀ b
        jac_g = np.swapaxes(rt, -1, -2) @ jac @ rt  # Rᵀ J R
        return b_g, jac_g

    def field_and_jacobian(
        self, points: ArrayLike, currents: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Superposed field of the four coils and its Jacobian.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Points in the reservoir frame (m).
        currents : array_like, shape (4,)
            Coil currents (A), order ``(+x, −x, +y, −y)``.

        Returns
        -------
        b : ndarray, shape (..., 3)
            ``B`` (T).
        jac : ndarray, shape (..., 3, 3)
            ``jac[..., i, j] = ∂B_i/∂x_j`` (T/m).
        """
        i = _currents(currents)
        b, jac = self.unit_fields(points)
        return np.tensordot(i, b, axes=(0, 0)), np.tensordot(i, jac, axes=(0, 0))

    def field(self, points: ArrayLike, currents: ArrayLike) -> NDArray[np.float64]:
        """Superposed field ``B`` (T), shape (..., 3), of the four coils.

        ``points`` (m, shape (..., 3), reservoir frame) and ``currents`` (A, shape
        (4,), order ``(+x, −x, +y, −y)``) as in :meth:`field_and_jacobian`.
        """
        i = _currents(currents)
        b, _ = self.unit_fields(points)
        return np.tensordot(i, b, axes=(0, 0))

    def grad_b2(self, points: ArrayLike, currents: ArrayLike) -> NDArray[np.float64]:
        """Gradient of ``|B|²`` (T²/m), shape (..., 3), of the superposed field: ``2 Jᵀ B``.

        ``points`` (m, shape (..., 3), reservoir frame) and ``currents`` (A, shape
        (4,), order ``(+x, −x, +y, −y)``) as in :meth:`field_and_jacobian`.
        """
        b, jac = self.field_and_jacobian(points, currents)
        return grad_b2_from(b, jac)


def _currents(currents: ArrayLike) -> NDArray[np.float64]:
    i = require_finite_array("currents", currents)
    require(i.shape == (4,), "currents", i, "an array of shape (4,) ordered (+x, -x, +y, -y)")
    return i


def plane_grid(half_width: float, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A square ``n × n`` grid of the water plane ``z = 0``.

    Parameters
    ----------
    half_width : float
        Half side (m), > 0.
    n : int
        Points per axis, >= 2.

    Returns
    -------
    grid : ndarray, shape (n,)
        Coordinates along x and y (m).
    points : ndarray, shape (n, n, 3)
        Points ``[ix, iy] = (grid[ix], grid[iy], 0)`` (m).
    """
    require_positive("half_width", half_width)
    n = require_int("n", n, minimum=2)
    g = np.linspace(-half_width, half_width, n)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    return g, np.stack([xx, yy, np.zeros_like(xx)], axis=-1)
