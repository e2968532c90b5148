"""One electromagnet: the paper's coil (Eq 8) and its exact 3-D field.

Coil frame: axis ``+z``, windings in ``−winding_length <= z <= 0`` and
``inner_radius <= ρ <= outer_radius``, face at ``z = 0``, the reservoir at ``z > 0``.

The winding is modelled exactly as the paper's Eq 8 writes it (r_s = r_i, both
iterators from 1): ``n_radial = round((r_o − r_i)/d_w)`` layers of loops of radius
``r_i + j·d_w`` (``j = 1 … n_radial``) at depths ``i·d_w`` behind the face
(``i = 1 … n_axial``, ``n_axial = round(l_w/d_w)``), i.e. 14 × 100 = 1,400 loops for
the paper's coil, each carrying the coil current. Eq 8 is the sum of the on-axis
loop fields ``μ0 I R²/(2 (R² + z²)^{3/2})`` times μr, so it needs no extra factor.
:meth:`Coil.field` is the exact off-axis field of the same loops (elliptic
integrals, :mod:`magcarrier.physics.loops`) times ``core_factor``; on the axis it equals
:meth:`Coil.axial_field`. The core factor multiplies the air-core field the way the
paper does (μr = 100); :mod:`magcarrier.physics.iron_core` gives an independent estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.physics.loops import (
    MU0,
    CylField,
    cyl_to_cartesian,
    grad_b2_from,
    loop_sum,
    thin_solenoid_field_cyl,
)
from magcarrier.validation import (
    ParameterError,
    require,
    require_finite,
    require_finite_array,
    require_int,
    require_points,
    require_positive,
)

__all__ = ["Coil"]


@dataclass(frozen=True)
class Coil:
    """The paper's electromagnet (all lengths in metres).

    Parameters
    ----------
    turns : int
        Number of turns; must equal ``n_radial · n_axial`` (1,400 = 14 × 100).
    wire_diameter : float
        Wire diameter ``d_w`` (m); 0.7 mm.
    inner_radius : float
        Inner winding radius ``r_i`` (m); 10 mm.
    outer_radius : float
        Outer winding radius ``r_o`` (m); 19.8 mm, > ``inner_radius``.
    winding_length : float
        Axial length of the windings ``l_w`` (m); 70 mm.
    core_factor : float
        Factor multiplying the air-core field (the paper's μr = 100); > 0.
    core_length : float
        Length of the steel core ``l_c`` (m); 80 mm (used by :mod:`magcarrier.physics.iron_core`).

    Examples
    --------
    >>> from magcarrier import Coil
    >>> coil = Coil()  # the paper's electromagnet
    >>> coil.n_radial, coil.n_axial
    (14, 100)
    >>> f"{coil.axial_field(15e-3, 1.0) * 1e3:.0f} mT"  # on the axis, 15 mm from the face, 1 A
    '341 mT'
    """

    turns: int = 1400
    wire_diameter: float = 0.7e-3
    inner_radius: float = 10e-3
    outer_radius: float = 19.8e-3
    winding_length: float = 70e-3
    core_factor: float = 100.0
    core_length: float = 80e-3

    def __post_init__(self) -> None:
        require_int("turns", self.turns, minimum=1)
        for name in ("wire_diameter", "inner_radius", "outer_radius", "winding_length"):
            require_positive(name, getattr(self, name))
        require_positive("core_factor", self.core_factor)
        require_positive("core_length", self.core_length)
        require(
            self.outer_radius > self.inner_radius,
            "outer_radius",
            self.outer_radius,
            f"> inner_radius ({self.inner_radius:g})",
        )
        build = self.outer_radius - self.inner_radius
        require(
            self.wire_diameter <= min(build, self.winding_length),
            "wire_diameter",
            self.wire_diameter,
            f"<= min(outer_radius - inner_radius, winding_length) ({min(build, self.winding_length):g})",
        )
        n = self.n_radial * self.n_axial
        require(
            self.turns == n,
            "turns",
            self.turns,
            f"== n_radial × n_axial = {self.n_radial} × {self.n_axial} = {n} "
            "(perfectly stacked winding, Eq 8)",
        )

    # --- geometry -----------------------------------------------------------------
    @property
    def n_radial(self) -> int:
        """Layers in the radial direction, ``round((r_o − r_i)/d_w)`` (14)."""
        return max(1, round((self.outer_radius - self.inner_radius) / self.wire_diameter))

    @property
    def n_axial(self) -> int:
        """Turns per layer in the axial direction, ``round(l_w/d_w)`` (100)."""
        return max(1, round(self.winding_length / self.wire_diameter))

    @cached_property
    def loop_radii(self) -> NDArray[np.float64]:
        """Loop radii ``r_i + j·d_w``, ``j = 1 … n_radial`` (m), shape (n_radial,)."""
        return self.inner_radius + self.wire_diameter * np.arange(1, self.n_radial + 1)

    @cached_property
    def loop_depths(self) -> NDArray[np.float64]:
        """Loop depths ``i·d_w`` behind the face, ``i = 1 … n_axial`` (m), shape (n_axial,)."""
        return self.wire_diameter * np.arange(1, self.n_axial + 1)

    # --- Eq 8 -----------------------------------------------------------------------
    def axial_field(self, z: ArrayLike, current: float) -> NDArray[np.float64]:
        """Eq 8: field on the axis, ``μ0 μr/2 Σ_i Σ_j R_j²/(R_j² + (z + i d_w)²)^{3/2} · I``.

        Parameters
        ----------
        z : array_like, shape (...,)
            Distance from the coil face along the axis (m), ``z >= 0``.
        current : float
            Coil current (A).

        Returns
        -------
        ndarray, shape (...,)
            ``B_z`` (T).
        """
        z = require_finite_array("z", z)
        require(bool(np.all(z >= 0)), "z", z, ">= 0 (in front of the coil face)")
        current = require_finite("current", current)
        r2 = self.loop_radii**2
        zz = z[..., None, None] + self.loop_depths[:, None]
        s = np.sum(r2 / (r2 + zz**2) ** 1.5, axis=(-2, -1))
        return MU0 * self.core_factor / 2.0 * s * current

    # --- exact 3-D field --------------------------------------------------------------
    def field_cyl(self, rho: ArrayLike, z: ArrayLike, current: float = 1.0) -> CylField:
        """Cylindrical components and derivatives of the field (coil frame).

        Parameters
        ----------
        rho, z : array_like, shape (...,)
            Distance from the axis and axial coordinate (m), outside the winding.
        current : float
            Coil current (A).

        Returns
        -------
        CylField
            ``B_ρ, B_z, B_ρ/ρ, ∂B_z/∂z, ∂B_z/∂ρ`` (T, T/m), shape (...,).
        """
        rho = require_finite_array("rho", rho)
        z = require_finite_array("z", z)
        current = require_finite("current", current)
        self._check_outside(rho, z)
        return self._loop_field(rho, z, current)

    def _loop_field(
        self, rho: NDArray[np.float64], z: NDArray[np.float64], current: float
    ) -> CylField:
        """:meth:`field_cyl` on already validated input."""
        f = loop_sum(self.loop_radii, -self.loop_depths, rho, z)
        k = self.core_factor * current
        return CylField(f.b_rho * k, f.b_z * k, f.g * k, f.dbz_dz * k, f.dbz_drho * k)

    def field_and_jacobian(
        self, points: ArrayLike, current: float = 1.0
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Field and its Jacobian at points in the coil frame.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Points (m), outside the winding.
        current : float
            Coil current (A).

        Returns
        -------
        b : ndarray, shape (..., 3)
            Field (T).
        jac : ndarray, shape (..., 3, 3)
            ``jac[..., i, j] = ∂B_i/∂x_j`` (T/m).
        """
        p, rho = self._outside_points(points)
        f = self._loop_field(rho, p[..., 2], require_finite("current", current))
        return cyl_to_cartesian(f, p[..., 0], p[..., 1])

    def field(self, points: ArrayLike, current: float) -> NDArray[np.float64]:
        """Exact field ``B`` (T), shape (..., 3), of the 1,400 loops times ``core_factor``.

        ``points`` (m, shape (..., 3), coil frame, outside the winding) and
        ``current`` (A) as in :meth:`field_and_jacobian`, of which this is the field.
        """
        return self.field_and_jacobian(points, current)[0]

    def field_sheets(self, points: ArrayLike, current: float) -> NDArray[np.float64]:
        """Continuous winding-pack option: each radial layer as a current sheet.

        Layer ``j`` (radius ``r_i + j·d_w``) becomes a thin solenoid of surface current
        ``I/d_w`` spanning the ``n_axial`` turns' extent, ``−(l_w + d_w/2) … −d_w/2``
        (each turn of Eq 8 standing for ``d_w`` of length), closed form of
        :func:`magcarrier.physics.loops.thin_solenoid_field_cyl`, times ``core_factor``. It
        differs from the discrete loops of :meth:`field` by ~1e-4 over the reservoir.

        ``points`` (m, shape (..., 3), coil frame, outside the winding) and
        ``current`` (A) as in :meth:`field_and_jacobian`; returns ``B`` (T), shape
        (..., 3).
        """
        p, rho = self._outside_points(points)
        current = require_finite("current", current)
        d = self.wire_diameter
        length = self.n_axial * d
        centre = -(self.loop_depths[0] + self.loop_depths[-1]) / 2.0
        b_rho = np.zeros(rho.shape)
        b_z = np.zeros(rho.shape)
        for radius in self.loop_radii:
            br, bz = thin_solenoid_field_cyl(radius, length, rho, p[..., 2] - centre)
            b_rho += br
            b_z += bz
        k = self.core_factor * current / d
        g = np.divide(b_rho, rho, out=np.zeros_like(rho), where=rho > 0)  # B_ρ/ρ, 0 on the axis
        return np.stack([k * g * p[..., 0], k * g * p[..., 1], k * b_z], -1)

    def grad_b2(self, points: ArrayLike, current: float) -> NDArray[np.float64]:
        """Gradient of ``|B|²`` (T²/m), shape (..., 3): ``2 Jᵀ B`` from the analytic Jacobian.

        ``points`` (m, shape (..., 3), coil frame, outside the winding) and
        ``current`` (A) as in :meth:`field_and_jacobian`.
        """
        b, jac = self.field_and_jacobian(points, current)
        return grad_b2_from(b, jac)

    def _outside_points(self, points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Validated points (..., 3) (m) outside the winding, and their ``ρ`` (...,) (m)."""
        p = require_points("points", points)
        rho = np.hypot(p[..., 0], p[..., 1])
        self._check_outside(rho, p[..., 2])
        return p, rho

    def _check_outside(self, rho: NDArray[np.float64], z: NDArray[np.float64]) -> None:
        inside = (
            (rho >= self.inner_radius)
            & (rho <= self.outer_radius)
            & (z >= -self.winding_length)
            & (z <= 0.0)
        )
        if np.any(inside):
            k = np.flatnonzero(inside.ravel())[0]
            bad = np.array(
                [
                    np.broadcast_to(rho, inside.shape).ravel()[k],
                    np.broadcast_to(z, inside.shape).ravel()[k],
                ]
            )
            raise ParameterError(
                "points",
                bad,
                f"outside the winding (not rho in [{self.inner_radius:g}, {self.outer_radius:g}] "
                f"and z in [{-self.winding_length:g}, 0]); (rho, z) shown",
            )
