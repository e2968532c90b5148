"""Independent estimate of the steel core's effect (the paper's bare μr = 100 vs demagnetisation).

The paper multiplies the air-core field by μr ≈ 100. A finite rod magnetised by
the coil is limited by its own demagnetising field: with the magnetometric
demagnetising factor ``N`` of a cylinder, a rod of permeability μr in an applied
field ``H_a`` takes the magnetisation

    M = χ_app H_a,   χ_app = (μr − 1) / (1 + N (μr − 1))

(for μr ≫ 1/N this is ≈ 1/N, whatever μr). Model used here (all SI):

* rod: radius = the coil's inner radius (it fills the bore), length ``l_c``, front
  flush with the coil face, so it occupies ``−l_c <= z <= 0`` (the extra
  ``l_c − l_w`` sticks out behind the winding; the paper does not say where);
* ``N``: exact magnetometric factor of a uniformly magnetised cylinder, from the
  mean flux through its cross-sections, ``N = 1 − ⟨B_z⟩/(μ0 M)`` with
  ``⟨B_z⟩ = (1/(π a² L)) ∫₀^L 2 (L − s) M_aa(s)/μ0 ds · μ0 M``, where ``M_aa(s)`` is
  Maxwell's mutual inductance of two coaxial loops of radius ``a`` at distance ``s``
  (:func:`demagnetising_factor`);
* ``H_a``: the air-core field of the winding averaged along the rod's axis; the rod
  is taken uniformly magnetised, i.e. an equivalent solenoid of surface current
  ``K = M`` on the rod surface, whose field is computed with :func:`magcarrier.physics.loops.loop_sum`
  (Gauss–Legendre rings along the rod);
* the core factor at a point is ``(B_air + B_rod)/B_air``; it depends on distance.

With the paper's coil this gives about 5× at 15 mm instead of 100×.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import quad
from scipy.special import ellipe, ellipkm1, roots_legendre

from magcarrier.physics.coil import Coil
from magcarrier.physics.loops import MU0, CylField, loop_sum
from magcarrier.validation import (
    require_finite,
    require_finite_array,
    require_int,
    require_positive,
)

__all__ = [
    "CoreModel",
    "coaxial_mutual_inductance",
    "demagnetising_factor",
]


def coaxial_mutual_inductance(a: float, b: float, s: ArrayLike) -> NDArray[np.float64]:
    """Maxwell's mutual inductance of two coaxial circular loops (H).

    ``M = μ0 √(ab) [(2/k − k) K(k²) − (2/k) E(k²)]``, ``k² = 4ab/((a+b)² + s²)``.

    Parameters
    ----------
    a, b : float
        Loop radii (m).
    s : array_like
        Axial distance between the loop planes (m), any shape; ``s = 0`` with
        ``a = b`` diverges.
    """
    s = np.asarray(s, dtype=float)
    den = (a + b) ** 2 + s**2
    m = 4.0 * a * b / den
    p = ((a - b) ** 2 + s**2) / den  # 1 − m without cancellation
    k = np.sqrt(m)
    return MU0 * np.sqrt(a * b) * ((2.0 / k - k) * ellipkm1(p) - 2.0 / k * ellipe(m))


def demagnetising_factor(length: float, diameter: float) -> float:
    """Magnetometric (volume-averaged) demagnetising factor of a cylinder along its axis.

    Parameters
    ----------
    length, diameter : float
        Cylinder length and diameter (m), > 0.

    Returns
    -------
    float
        ``N`` in (0, 1): about 0.27 for ``L = D``, → 0 for long rods, → 1 for discs.
    """
    length = require_positive("length", length)
    a = require_positive("diameter", diameter) / 2.0

    def integrand(s: float) -> float:
        return 2.0 * (length - s) * float(coaxial_mutual_inductance(a, a, s)) / MU0

    # log singularity at s = 0; tell quad where the scale changes
    pts = [x for x in (a * 1e-3, a * 1e-1, a) if x < length]
    val, _ = quad(integrand, 0.0, length, points=pts, limit=200, epsabs=0, epsrel=1e-11)
    mean_bz_over_mu0m = val / (np.pi * a * a * length)
    return 1.0 - mean_bz_over_mu0m


_COMPONENTS = ("b_rho", "b_z", "g", "dbz_dz", "dbz_drho")


@dataclass(frozen=True)
class CoreModel:
    """Demagnetisation-limited core of a coil (see the module docstring).

    Parameters
    ----------
    coil : Coil
        The coil (its ``core_factor`` is ignored: the winding is taken as air-cored).
    permeability : float
        Relative permeability of the steel μr, > 0; 100 as in the paper.
    rings : int
        Gauss–Legendre rings representing the rod's surface current; >= 8.
    axial_samples : int
        Samples of the applied field along the rod's axis for its mean; >= 8.
    """

    coil: Coil = field(default_factory=Coil)
    permeability: float = 100.0
    rings: int = 400
    axial_samples: int = 801

    def __post_init__(self) -> None:
        require_positive("permeability", self.permeability)
        require_int("rings", self.rings, minimum=8)
        require_int("axial_samples", self.axial_samples, minimum=8)

    @property
    def air_coil(self) -> Coil:
        """The winding with ``core_factor = 1``."""
        return replace(self.coil, core_factor=1.0)

    @cached_property
    def demagnetising_factor(self) -> float:
        """``N`` of the rod (length ``core_length``, diameter ``2 inner_radius``)."""
        return demagnetising_factor(self.coil.core_length, 2.0 * self.coil.inner_radius)

    @property
    def apparent_susceptibility(self) -> float:
        """``χ_app = (μr − 1)/(1 + N (μr − 1))``, ``M = χ_app H_a``."""
        chi = self.permeability - 1.0
        return chi / (1.0 + self.demagnetising_factor * chi)

    @property
    def effective_permeability(self) -> float:
        """``μr / (1 + N (μr − 1))`` (the usual "effective permeability" of a rod)."""
        return self.permeability / (1.0 + self.demagnetising_factor * (self.permeability - 1.0))

    def mean_applied_field(self, current: float = 1.0) -> float:
        """Air-core ``H_a`` averaged along the rod's axis (A/m) at ``current`` (A)."""
        return self._mean_applied_field_per_amp * require_finite("current", current)

    @cached_property
    def _mean_applied_field_per_amp(self) -> float:
        z = np.linspace(-self.coil.core_length, 0.0, self.axial_samples)
        bz = self.air_coil.field_cyl(np.zeros_like(z), z, 1.0).b_z
        return float(np.trapezoid(bz, z) / self.coil.core_length / MU0)

    def magnetisation(self, current: float = 1.0) -> float:
        """Uniform rod magnetisation ``M = χ_app ⟨H_a⟩`` (A/m)."""
        return self.apparent_susceptibility * self.mean_applied_field(current)

    def rod_field(self, rho: ArrayLike, z: ArrayLike, current: float = 1.0) -> CylField:
        """Field of the magnetised rod as a surface-current solenoid, ``K = M``.

        Parameters
        ----------
        rho, z : array_like, shape (...,)
            Coil-frame cylindrical coordinates (m), outside the rod surface.
        current : float
            Coil current (A).

        Returns
        -------
        CylField
            Components (T, T/m), shape (...,).
        """
        rho = require_finite_array("rho", rho)
        z = require_finite_array("z", z)
        pos, w = self._rings
        return loop_sum([self.coil.inner_radius], pos, rho, z, self.magnetisation(current) * w)

    @cached_property
    def _rings(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Gauss–Legendre ring positions in ``[−l_c, 0]`` (m) and lengths (m)."""
        nodes, w = roots_legendre(self.rings)
        lc = self.coil.core_length
        return -lc / 2.0 * (1.0 - nodes), w * lc / 2.0

    def field_cyl(self, rho: ArrayLike, z: ArrayLike, current: float = 1.0) -> CylField:
        """Winding (air core) plus magnetised rod, coil frame (T, T/m), shape (...,)."""
        air = self.air_coil.field_cyl(rho, z, current)
        rod = self.rod_field(rho, z, current)
        return CylField(*(getattr(air, k) + getattr(rod, k) for k in _COMPONENTS))

    def axial_db2_dx(self, z: ArrayLike) -> NDArray[np.float64]:
        """``|∂B̃²/∂x|`` on the axis at 1 A with this core (T²/(m·A²)), ``z`` (m) of shape (n,)."""
        z = require_finite_array("z", z)
        f = self.field_cyl(np.zeros_like(z), z, 1.0)
        return -2.0 * f.b_z * f.dbz_dz

    def equivalent_core_factor(self, distance: float = 15e-3) -> float:
        """Scalar ``core_factor`` giving this core's ``|∂B̃²/∂x|`` at ``distance`` (m) on the axis.

        Use it as ``Coil(core_factor=...)`` to carry the estimate through the array
        and actuation map (exact at that distance; the true factor varies with it).
        """
        z = np.array([require_positive("distance", distance, allow_zero=True)])
        air = self.air_coil.field_cyl(np.zeros(1), z, 1.0)
        air_db2 = -2.0 * air.b_z * air.dbz_dz
        return float(np.sqrt(self.axial_db2_dx(z)[0] / air_db2[0]))

    def factor(self, z: ArrayLike) -> NDArray[np.float64]:
        """Core factor on the axis, ``(B_air + B_rod)/B_air``, at distances ``z`` (m) >= 0."""
        z = require_finite_array("z", z)
        air = self.air_coil.field_cyl(np.zeros_like(z), z, 1.0).b_z
        rod = self.rod_field(np.zeros_like(z), z, 1.0).b_z
        return (air + rod) / air
