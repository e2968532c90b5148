"""Disturbances and imperfections of the closed loop: each seeded, documented, switchable.

* :class:`Meniscus` — the concave meniscus near the reservoir wall (Fig 14) as a
  position-dependent force (physics below).
* :class:`Mismatch` — the true particle and coils differ from the controller's model by
  set fractions (core factor, χm, diameter).
* :class:`Sampling` — camera rate (25–30 frames/s), plant sub-steps per frame, and
  camera latency in frames.
* :class:`Disturbances` — the meniscus, measurement noise, Brownian motion and the
  current quantisation of the PWM drivers
  (mismatch and sampling are given to :meth:`magcarrier.control.simulator.System.build` and
  :func:`magcarrier.control.simulator.simulate`).

Meniscus physics (our choice; the paper gives no model)
-------------------------------------------------------
Water wets the reservoir wall and rises on it; away from a vertical wall the
small-slope solution of the Young–Laplace equation is ``h(d) = h0·exp(-d/ℓc)`` with
``d`` the distance to the wall, the capillary length ``ℓc = sqrt(σ/(ρ g)) ≈ 2.7 mm``
for water, and the rise at the wall ``h0 = ℓc·sqrt(2(1 - sin θ))`` for a contact
angle ``θ`` (default 60°, typical of PMMA/polystyrene: ``h0 ≈ 1.4 mm``; the slope at
the wall is ≈ 0.52). The reservoir is a square of half-width ``half_width`` (5 mm)
centred at the origin and the four walls' profiles add. The particle floats at the
interface, held by surface tension, like a body on a frictionless incline: its
apparent weight ``W = (ρp - ρf)·V·g`` has the tangential component
``F = -W·∇h/sqrt(1 + |∇h|²)`` (down-slope, i.e. *away from the wall* for a particle
denser than water). For the default 100 µm particle ``W ≈ 2 nN`` (depends on P's
density), so ``|F| ≈ 1 nN`` at the wall and ≈ 0.5 nN 2 mm from it: what the paper's
actuation (``a·b ≈ 1.7 µN/A``: the model drag over
:attr:`magcarrier.control.simulator.System.output_scale`) gives for about 0.6 mA, a
small fraction of its currents. ``strength`` scales the force (negative: up-slope,
e.g. to model a light particle or the Cheerios-type capillary attraction instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    require,
    require_finite,
    require_in_range,
    require_int,
    require_points,
    require_positive,
)

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.physics.particle import Particle

__all__ = [
    "BOLTZMANN",
    "GRAVITY",
    "Disturbances",
    "Meniscus",
    "Mismatch",
    "Sampling",
    "apparent_weight",
]

GRAVITY = 9.80665
"""Standard gravity, m/s²."""
BOLTZMANN = 1.380649e-23
"""Boltzmann constant, J/K."""


def apparent_weight(particle: Particle) -> float:
    """Weight minus buoyancy of a fully immersed particle, ``(ρp - ρf)·V·g``, N."""
    return (particle.density - particle.fluid_density) * particle.volume * GRAVITY


@dataclass(frozen=True)
class Meniscus:
    """Concave meniscus of a square reservoir as a force on the floating particle.

    Parameters
    ----------
    capillary_length : float
        ``ℓc``, m (> 0); 2.7e-3 for water at 20 °C.
    contact_angle : float
        Contact angle of water on the wall, rad, in [0, π/2]; sets ``h0``.
    half_width : float
        Half the reservoir side, m (> 0); walls at ``x, y = ±half_width``.
    strength : float
        Multiplies the force (1: down-slope for a dense particle; negative: up-slope).
    """

    capillary_length: float = 2.7e-3
    contact_angle: float = np.deg2rad(60.0)
    half_width: float = 5e-3
    strength: float = 1.0

    def __post_init__(self) -> None:
        require_positive("capillary_length", self.capillary_length)
        require_in_range("contact_angle", self.contact_angle, 0.0, np.pi / 2)
        require_positive("half_width", self.half_width)
        require_finite("strength", self.strength)

    @property
    def wall_height(self) -> float:
        """Rise ``h0 = ℓc·sqrt(2(1 - sin θ))`` of the water at the wall, m."""
        return self.capillary_length * np.sqrt(2.0 * (1.0 - np.sin(self.contact_angle)))

    def height(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Surface height above the flat centre, m, at ``xy`` (..., 2) m; shape (...)."""
        p = require_points("xy", xy, dim=2)
        lc, w = self.capillary_length, self.half_width
        h = np.exp(-(w - p) / lc) + np.exp(-(w + p) / lc)
        return self.wall_height * h.sum(axis=-1)

    def slope(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Surface gradient ``∇h`` (dimensionless), shape (..., 2)."""
        p = np.asarray(xy, dtype=float)
        lc, w = self.capillary_length, self.half_width
        return (self.wall_height / lc) * (np.exp(-(w - p) / lc) - np.exp(-(w + p) / lc))

    def force(self, xy: ArrayLike, weight: float | ArrayLike) -> NDArray[np.float64]:
        """Down-slope force ``-strength·W·∇h/sqrt(1+|∇h|²)``, N, shape (..., 2).

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Particle position, m.
        weight : float or array_like
            Apparent weight ``W`` of the particle, N (:func:`apparent_weight`).
        """
        g = self.slope(xy)
        norm = np.sqrt(1.0 + np.sum(g * g, axis=-1, keepdims=True))
        w = np.asarray(weight, dtype=float)[..., None]
        return -self.strength * w * g / norm

    def curvature(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Diagonal of the Hessian of ``h``, ``∂²h/∂x², ∂²h/∂y²`` (1/m), shape (..., 2).

        The profile is a sum of one-axis terms, so the mixed derivatives are 0.
        """
        p = np.asarray(xy, dtype=float)
        lc, w = self.capillary_length, self.half_width
        return (self.wall_height / lc**2) * (np.exp(-(w - p) / lc) + np.exp(-(w + p) / lc))

    def stiffness(self, xy: ArrayLike, weight: float | ArrayLike) -> NDArray[np.float64]:
        """Stiffness matrix ``K = -∂F/∂xy`` of :meth:`force`, N/m, shape (..., 2, 2).

        The meniscus acts on a closed loop like a position-dependent spring: ``K`` adds
        to the loop's proportional stiffness (``k_p`` in force units), so a fixed-gain
        loop sees a plant that changes as the particle approaches the wall.
        ``K_ij = strength·W·(δ_ij·h_jj/n - g_i·g_j·h_jj/n³)``, ``n = sqrt(1+|∇h|²)``.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Particle position, m.
        weight : float or array_like
            Apparent weight ``W``, N.
        """
        g = self.slope(xy)
        c = self.curvature(xy)
        n = np.sqrt(1.0 + np.sum(g * g, axis=-1))[..., None, None]
        eye = np.eye(2)
        k = eye * c[..., None, :] / n - g[..., :, None] * g[..., None, :] * c[..., None, :] / n**3
        w = np.asarray(weight, dtype=float)[..., None, None]
        return self.strength * w * k


@dataclass(frozen=True)
class Mismatch:
    """Relative errors of the controller's model against the true system.

    The true values are ``nominal·(1 + fraction)``. The coil field scales with the core
    factor, so the true force is ``(1 + core_factor)²`` times the modelled one.

    Parameters
    ----------
    core_factor, susceptibility, diameter : float
        Fractions, each > -1 (0: no mismatch).
    viscosity : float
        Fraction of the fluid's viscosity, > -1: the drag alone (water's viscosity falls
        by about 2.4 % per kelvin near 20 °C, so a rig a few kelvin off its nominal
        temperature has a drag error of that size that no force calibration sees).
    """

    core_factor: float = 0.0
    susceptibility: float = 0.0
    diameter: float = 0.0
    viscosity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("core_factor", "susceptibility", "diameter", "viscosity"):
            require_in_range(name, getattr(self, name), -1.0, None, lo_open=True)

    def true_particle(self, particle: Particle) -> Particle:
        """The particle with the mismatched diameter, susceptibility and fluid viscosity."""
        from dataclasses import replace

        return replace(
            particle,
            diameter=particle.diameter * (1.0 + self.diameter),
            susceptibility=particle.susceptibility * (1.0 + self.susceptibility),
            viscosity=particle.viscosity * (1.0 + self.viscosity),
        )

    @property
    def force_scale(self) -> float:
        """Factor on the coil force from the core-factor error, ``(1 + core_factor)²``."""
        return (1.0 + self.core_factor) ** 2

    @property
    def is_zero(self) -> bool:
        """True when every fraction is 0."""
        return (
            self.core_factor == 0
            and self.susceptibility == 0
            and self.diameter == 0
            and self.viscosity == 0
        )


@dataclass(frozen=True)
class Sampling:
    """Camera-rate controller with a finer plant step.

    Parameters
    ----------
    fps : float
        Camera frames (= controller samples) per second, in [1, 1000]; the rig gives 25–30.
    substeps : int
        Plant integration steps per frame (>= 1), each with the force re-evaluated at
        the particle's current position (currents held over the frame).
    latency_frames : int
        Frames between exposure and the controller using the measurement (0–10); 1 by
        default (the rig's processing delay).
    """

    fps: float = 30.0
    substeps: int = 4
    latency_frames: int = 1

    def __post_init__(self) -> None:
        require_in_range("fps", self.fps, 1.0, 1000.0)
        require_int("substeps", self.substeps, minimum=1, maximum=10_000)
        require_int("latency_frames", self.latency_frames, minimum=0, maximum=10)

    @property
    def dt(self) -> float:
        """Controller period, s."""
        return 1.0 / self.fps


@dataclass(frozen=True)
class Disturbances:
    """The seeded, switchable disturbances of a simulated run (all off by default).

    Parameters
    ----------
    meniscus : Meniscus or None
        Wall meniscus force; ``None`` switches it off.
    noise_std : float
        Standard deviation of the position measurement noise per axis, m (>= 0).
    brownian : bool
        Add Brownian displacements (overdamped, ``D = kT/c``) at every plant sub-step.
    temperature : float
        Water temperature for the Brownian motion, K (> 0).
    current_levels : int
        Quantise the coil currents to ``i_max/current_levels`` steps (255: the rig's 8-bit
        PWM duty); 0 = continuous.
    """

    meniscus: Meniscus | None = None
    noise_std: float = 0.0
    brownian: bool = False
    temperature: float = 293.15
    current_levels: int = 0

    def __post_init__(self) -> None:
        require_positive("noise_std", self.noise_std, allow_zero=True)
        require_int("current_levels", self.current_levels, minimum=0, maximum=1_000_000)
        require_positive("temperature", self.temperature)
        require(
            self.meniscus is None or isinstance(self.meniscus, Meniscus),
            "meniscus",
            self.meniscus,
            "a Meniscus or None",
        )

    def diffusion(self, drag: float) -> float:
        """Brownian diffusion coefficient ``kT/c``, m²/s (0 when switched off)."""
        return BOLTZMANN * self.temperature / drag if self.brownian else 0.0

    @property
    def stochastic(self) -> bool:
        """Whether the run draws random numbers (noise or Brownian motion)."""
        return self.noise_std > 0 or self.brownian
