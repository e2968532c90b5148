"""The paramagnetic microparticle: moment, force, drag and plant constants (Eq 2–4, 11–14, 27–28).

Density: the particles are Micromod PLA-M (iron oxide in a poly(lactic acid)
matrix). PLA is ~1.25 g/cm³ and the iron-oxide loading raises it; we take
1.4×10³ kg/m³, the value typical of that class of magnetic PLA particles (the
paper gives none). It only sets the mass and the time constant ``T = m/c``
(~0.8 ms for 100 µm), far below the camera period, so the choice barely matters.

Force of the *induced* moment (``force_model``). The paper applies Eq 1,
``F = ∇(m·B)``, to the induced moment ``m = a₀B`` of Eq 3 and gets Eq 4,
``F = a₀∇(B²)`` with ``a₀ = V χ/(μ0(1+χ))``. For a moment that is *induced* by the
field (linear, reversible magnetisation) the energy is ``U = -½ m·B``, so the force is
``∇(½ m·B) = (a₀/2)∇(B²)``: half of Eq 4 (e.g. Jackson §5.16; Furlani, *Permanent
Magnet and Electromechanical Devices*, §2.11). ``force_model="paper"`` (the
reproduction default) keeps the paper's factor 1; ``"induced"`` uses ½. The factor is
carried by :attr:`Particle.magnetic_coefficient` (the ``a`` of ``F = a∇B²``, which every
plant and the allocation use), while :meth:`Particle.moment` always uses ``a₀``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.physics.loops import MU0
from magcarrier.validation import require, require_finite_array, require_positive

__all__ = ["FORCE_FACTORS", "PLA_M_DENSITY", "STOKES_RE_MAX", "Particle"]

FORCE_FACTORS = {"paper": 1.0, "induced": 0.5}
"""Factor on Eq 4's force per ``force_model``: the paper's ``∇(m·B)`` (1) or the
induced-moment ``∇(½ m·B)`` (½); see the module docstring."""

PLA_M_DENSITY = 1.4e3
"""Chosen density of a PLA/iron-oxide particle (kg/m³); see the module docstring."""

STOKES_RE_MAX = 1.0
"""Largest particle Reynolds number (Eq 11) at which Stokes drag (Eq 12) is taken to hold:
the first inertial (Oseen) correction multiplies the drag by ``1 + 3 Re/16``, 19 % at 1."""


@dataclass(frozen=True)
class Particle:
    """A spherical paramagnetic particle in water (SI).

    Parameters
    ----------
    diameter : float
        Particle diameter (m); 100 µm.
    susceptibility : float
        Magnetic susceptibility χm (dimensionless); 0.17.
    density : float
        Particle density (kg/m³); :data:`PLA_M_DENSITY`.
    viscosity : float
        Fluid dynamic viscosity η (Pa·s); 1 mPa·s.
    fluid_density : float
        Fluid density ρ (kg/m³); 998.2.
    force_model : {"paper", "induced"}
        ``"paper"`` (default): Eq 4 as printed, ``F = a₀∇B²``; ``"induced"``: the force of
        an induced moment, ``∇(½ m·B) = (a₀/2)∇B²`` (see the module docstring).

    Examples
    --------
    >>> from magcarrier import Particle
    >>> p = Particle()
    >>> round(p.radius * 1e6)  # µm
    50
    >>> f = p.force([18.8, 0.0, 0.0])  # for ∇|B|² = 18.8 T²/m along x
    >>> f"{f[0] * 1e6:.2f} µN"
    '1.14 µN'
    >>> f"{p.drag_coefficient:.3g} N s/m"  # Stokes, 6πηr
    '9.42e-07 N s/m'
    """

    diameter: float = 100e-6
    susceptibility: float = 0.17
    density: float = PLA_M_DENSITY
    viscosity: float = 1e-3
    fluid_density: float = 998.2
    force_model: Literal["paper", "induced"] = "paper"

    def __post_init__(self) -> None:
        for name in ("diameter", "susceptibility", "density", "viscosity", "fluid_density"):
            require_positive(name, getattr(self, name))
        require(
            self.force_model in FORCE_FACTORS,
            "force_model",
            self.force_model,
            "'paper' (Eq 4 as printed) or 'induced' (½ of it)",
        )

    @property
    def radius(self) -> float:
        """Radius r_p (m)."""
        return self.diameter / 2.0

    @property
    def volume(self) -> float:
        """Volume V_p = 4/3 π r_p³ (m³)."""
        return 4.0 / 3.0 * np.pi * self.radius**3

    @property
    def mass(self) -> float:
        """Mass m = ρ_p V_p (kg)."""
        return self.density * self.volume

    @property
    def moment_coefficient(self) -> float:
        """``a₀ = V_p χm / (μ0 (1 + χm))`` of Eq 3 (m³/(μ0) units: A·m²/T), ``m = a₀ B``."""
        return self.volume * self.susceptibility / (MU0 * (1.0 + self.susceptibility))

    @property
    def force_factor(self) -> float:
        """Factor on Eq 4's force: 1 (``force_model="paper"``) or ½ (``"induced"``)."""
        return FORCE_FACTORS[self.force_model]

    @property
    def magnetic_coefficient(self) -> float:
        """``a`` of ``F = a ∇B²`` (Eq 4/27; N·m/T²): ``force_factor · a₀``, i.e. the
        paper's ``V_p χm / (μ0 (1 + χm))`` by default and half of it for ``"induced"``."""
        return self.force_factor * self.moment_coefficient

    @property
    def drag_coefficient(self) -> float:
        """Stokes drag coefficient ``c = 6π η r_p`` (N·s/m), Eq 12."""
        return 6.0 * np.pi * self.viscosity * self.radius

    @property
    def time_constant(self) -> float:
        """Time constant ``T = m/c`` of Eq 28 (s)."""
        return self.mass / self.drag_coefficient

    def moment(self, b: ArrayLike) -> NDArray[np.float64]:
        """Induced magnetic moment Eq 3, ``m = a₀ B`` (A·m²), for ``B`` (T) of shape (..., 3)
        (independent of ``force_model``)."""
        return self.moment_coefficient * require_finite_array("b", b)

    def force(self, grad_b2: ArrayLike) -> NDArray[np.float64]:
        """Magnetic force Eq 4, ``F = a ∇(B²)`` (N), for ``∇B²`` (T²/m) of any shape
        (``a`` = :attr:`magnetic_coefficient`, per ``force_model``)."""
        return self.magnetic_coefficient * require_finite_array("grad_b2", grad_b2)

    def axial_force(self, db2_dx: ArrayLike, current: ArrayLike) -> NDArray[np.float64]:
        """Eq 7/10: one coil on its axis, ``F = a (∂B̃²/∂x) I²`` (N).

        Parameters
        ----------
        db2_dx : array_like
            ``∂B̃²/∂x`` per ampere squared (T²/(m·A²)), e.g. Eq 9's ``f̃(x)``
            (:func:`magcarrier.paper.eq9_paper`) or :func:`magcarrier.physics.eq9_fit.axial_db2_dx`.
        current : array_like
            Coil current ``I`` (A); broadcast with ``db2_dx``.

        Returns
        -------
        ndarray
            Force along the coil axis (N), the broadcast shape.
        """
        i = require_finite_array("current", current)
        return self.magnetic_coefficient * require_finite_array("db2_dx", db2_dx) * i * i

    def drag(self, velocity: ArrayLike) -> NDArray[np.float64]:
        """Stokes drag Eq 12 as a vector, ``−c v`` (N), for ``v`` (m/s) of any shape."""
        return -self.drag_coefficient * require_finite_array("velocity", velocity)

    def reynolds(self, speed: ArrayLike) -> NDArray[np.float64]:
        """Reynolds number Eq 11, ``Re = 2 ρ v r_p / η``, for speed (m/s) of any shape."""
        v = np.abs(require_finite_array("speed", speed))
        return 2.0 * self.fluid_density * v * self.radius / self.viscosity

    def stokes_holds(self, speed: ArrayLike, re_max: float = STOKES_RE_MAX) -> NDArray[np.bool_]:
        """Whether Stokes drag (Eq 12) is valid at ``speed`` (m/s): ``Re <= re_max``.

        The first inertial correction (Oseen) multiplies the drag by ``1 + 3 Re/16``,
        so at the default ``re_max`` (:data:`STOKES_RE_MAX` = 1) Eq 12 is within ~19 %; at
        the paper's 1 mm/s (Re ≈ 0.1) within 2 %.

        Parameters
        ----------
        speed : array_like
            Speed (m/s), any shape.
        re_max : float
            Largest Reynolds number (Eq 11) accepted, > 0.

        Returns
        -------
        ndarray of bool, same shape as ``speed``.
        """
        return self.reynolds(speed) <= require_positive("re_max", re_max)

    def terminal_velocity(self, force: ArrayLike) -> NDArray[np.float64]:
        """Steady velocity of Eq 13 with ``a_p = 0``, ``v = F/c`` (m/s), any shape."""
        return require_finite_array("force", force) / self.drag_coefficient

    def acceleration(self, force: ArrayLike, velocity: ArrayLike) -> NDArray[np.float64]:
        """Eq 13/14, ``a_p = (F − c v)/m`` (m/s²), broadcast over any shape."""
        f = require_finite_array("force", force)
        v = require_finite_array("velocity", velocity)
        return (f - self.drag_coefficient * v) / self.mass

    def plant_gain(self, b: float) -> float:
        """DC gain of Eq 28, ``K = a b / c``.

        Parameters
        ----------
        b : float
            ``|∂B̃²/∂x|`` per unit current squared (T²/(m·A²)), e.g.
            :func:`magcarrier.paper.b_constant`.

        Returns
        -------
        float
            ``K`` in m/(s·A²): terminal speed per ampere squared (the paper writes
            ``F(s) = I``, but the force of Eq 10 goes with ``I²``).
        """
        return self.magnetic_coefficient * require_positive("b", b) / self.drag_coefficient
