"""The particle in the water plane: two plant models and their exact integrator.

Motion (Eq 13–14) per axis: ``m·dv/dt = F - c·v``, ``dx/dt = v`` with Stokes drag
``c = 6πηr``. For a force held over a step ``h`` the solution is exact
(:func:`exact_step`)::

    v(h) = F/c + (v0 - F/c)·e^{-h/T}
    x(h) = x0 + F/c·h + (v0 - F/c)·T·(1 - e^{-h/T}),    T = m/c

so the stiff mechanical time constant (``T`` < 1 ms for a 100 µm particle, far below a
30 fps frame) costs nothing: ``T → 0`` (``mass = 0``) is the overdamped limit
``x(h) = x0 + F/c·h``. :class:`ExactStep` is the same step with ``h``, ``m`` and ``c``
fixed, its exponentials computed once (the simulator's inner loop). Position-dependent forces are re-evaluated at each plant
sub-step (see :mod:`magcarrier.control.simulator`).

Two model levels share the interface ``force(xy (...,2) m, currents (...,4) A) -> (...,2) N``
and the attributes ``mass`` (kg) and ``drag`` (N·s/m):

* :class:`PaperPlant` — the paper's linear model (Eq 27–28): per axis
  ``F = a·b·I_axis`` with the constant ``b`` and the *signed* axis current
  ``I_x = I(+x) - I(-x)``, ``I_y = I(+y) - I(-y)``, i.e. ``V/I = K/(Ts+1)``,
  ``K = a·b/c``, ``T = m/c``.
* :class:`FullPlant` — the force of the four coils at the particle's position from
  :class:`magcarrier.physics.actuation.ActuationMap` (∝ I², cross terms included).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    require_positive,
    require_positive_array,
)

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.particle import Particle

__all__ = ["ExactStep", "FullPlant", "PaperPlant", "Plant", "exact_step"]

Array = NDArray[np.float64]


def _step_coefficients(dt: float, mass: ArrayLike, drag: ArrayLike) -> tuple[Array, Array, Array]:
    """``(c, T·(1 - e^{-dt/T}), e^{-dt/T})`` with a trailing axis, ``T = m/c`` (0 → 0)."""
    m = np.asarray(mass, dtype=float)[..., None]
    c = np.asarray(drag, dtype=float)[..., None]
    tau = m / c
    with np.errstate(divide="ignore", invalid="ignore"):
        decay = np.where(tau > 0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)
    return c, tau * (1.0 - decay), decay


def _advance(
    pos: ArrayLike,
    vel: ArrayLike,
    force: ArrayLike,
    dt: float,
    coefficients: tuple[Array, Array, Array],
) -> tuple[Array, Array]:
    """The exact step with the coefficients of :func:`_step_coefficients`."""
    c, lag, decay = coefficients
    v_inf = np.asarray(force, dtype=float) / c
    dv = np.asarray(vel, dtype=float) - v_inf
    return np.asarray(pos, dtype=float) + v_inf * dt + dv * lag, v_inf + dv * decay


def exact_step(
    pos: ArrayLike,
    vel: ArrayLike,
    force: ArrayLike,
    dt: float,
    mass: ArrayLike,
    drag: ArrayLike,
) -> tuple[Array, Array]:
    """Advance ``m·v' = F - c·v, x' = v`` by ``dt`` exactly, ``F`` held over the step.

    For many steps of the same ``dt``, :class:`ExactStep` computes the exponentials once.

    Parameters
    ----------
    pos, vel : array_like, shape (..., 2)
        Position (m) and velocity (m/s) at the start.
    force : array_like, shape (..., 2)
        Force, N, constant over the step.
    dt : float
        Step, s (> 0).
    mass : array_like
        Mass, kg (>= 0; 0 is the overdamped limit), broadcastable to ``pos[..., 0]``.
    drag : array_like
        Stokes drag coefficient ``c``, N·s/m (> 0), broadcastable like ``mass``.

    Returns
    -------
    pos, vel : ndarray, shape (..., 2)
        State at the end of the step.
    """
    return _advance(pos, vel, force, dt, _step_coefficients(dt, mass, drag))


@dataclass(frozen=True, eq=False)
class ExactStep:
    """:func:`exact_step` with ``dt``, mass and drag fixed: the exponentials computed once.

    Parameters
    ----------
    dt : float
        Step, s (> 0).
    mass : float or array_like
        Mass, kg (>= 0; 0 is the overdamped limit), broadcastable to ``pos[..., 0]``.
    drag : float or array_like
        Stokes drag coefficient ``c``, N·s/m (> 0), broadcastable like ``mass``.

    Examples
    --------
    >>> step = ExactStep(1e-3, mass=0.0, drag=1e-6)
    >>> pos, vel = step(np.zeros(2), np.zeros(2), np.array([1e-9, 0.0]))
    >>> pos.tolist()
    [1e-06, 0.0]
    """

    dt: float
    mass: ArrayLike
    drag: ArrayLike
    _coefficients: tuple[Array, Array, Array] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        require_positive("dt", self.dt)
        m = require_positive_array("mass", self.mass, allow_zero=True)
        c = require_positive_array("drag", self.drag)
        object.__setattr__(self, "_coefficients", _step_coefficients(self.dt, m, c))

    def __call__(self, pos: ArrayLike, vel: ArrayLike, force: ArrayLike) -> tuple[Array, Array]:
        """Advance position (m) and velocity (m/s), shape (..., 2), under ``force`` (N) held
        over the step; returns the new ``(pos, vel)``."""
        return _advance(pos, vel, force, self.dt, self._coefficients)


@dataclass(frozen=True)
class PaperPlant:
    """The paper's per-axis first-order plant ``V/I = K/(Ts+1)`` (Eq 27–28).

    Parameters
    ----------
    magnetic_coefficient : float
        ``a = V·χ/(μ0(1+χ))`` (m³·A/(T·m) = SI, Eq 27), > 0.
    b : float
        The constant ``b`` (T²/m, > 0): ``∂B̃²/∂x`` at the reservoir centre; the paper's
        28 T²/m or Eq 8's 18.8 T²/m (:func:`magcarrier.paper.b_value`; the
        reproduction default is the paper's, see :mod:`magcarrier.paper`).
    drag : float
        ``c = 6πηr``, N·s/m (> 0).
    mass : float
        Particle mass, kg (>= 0).
    force_scale : float or array_like
        Multiplies the force (model mismatch, e.g. a different core factor: force ∝ μr²);
        an array broadcasts over the batch.
    """

    magnetic_coefficient: float
    b: float
    drag: float
    mass: float
    force_scale: ArrayLike = 1.0

    def __post_init__(self) -> None:
        require_positive("magnetic_coefficient", self.magnetic_coefficient)
        require_positive("b", self.b)
        require_positive("drag", self.drag)
        require_positive("mass", self.mass, allow_zero=True)
        require_positive_array("force_scale", self.force_scale)

    @classmethod
    def from_particle(
        cls, particle: Particle, b: float | str | None = None, **kw: Any
    ) -> PaperPlant:
        """Build from a :class:`~magcarrier.physics.particle.Particle` and ``b``.

        ``b`` is a value in T²/m or a name resolved by :func:`magcarrier.paper.b_value`:
        ``"paper"`` (28 T²/m, the default) or ``"eq8"`` (18.8 T²/m, Eq 8 at 15 mm).
        """
        from magcarrier.paper import b_value

        b = b_value(b)
        return cls(particle.magnetic_coefficient, b, particle.drag_coefficient, particle.mass, **kw)

    @property
    def gain(self) -> float:
        """DC gain ``K = a·b/c`` of Eq 28, (m/s)/A."""
        return self.magnetic_coefficient * self.b / self.drag

    @property
    def time_constant(self) -> float:
        """Time constant ``T = m/c`` of Eq 28, s."""
        return self.mass / self.drag

    def force(self, xy: ArrayLike, currents: ArrayLike) -> Array:
        """Force ``a·b·(I(+x)-I(-x), I(+y)-I(-y))``, N, shape (..., 2); ``xy`` is unused."""
        i = np.asarray(currents, dtype=float)
        axis = np.stack([i[..., 0] - i[..., 1], i[..., 2] - i[..., 3]], axis=-1)
        scale = np.asarray(self.force_scale, dtype=float)[..., None]
        return scale * self.magnetic_coefficient * self.b * axis


@dataclass(frozen=True, eq=False)
class FullPlant:
    """The four-coil force at the particle's position (actuation map), with Stokes drag.

    Parameters
    ----------
    actuation : ActuationMap
        Interpolated per-coil fields over the water plane.
    particle : Particle
        The *true* particle (size, χ, density).
    force_scale : float or array_like
        Multiplies the force (model mismatch of the core factor: force ∝ μr²); > 0.
    """

    actuation: ActuationMap
    particle: Particle
    force_scale: ArrayLike = 1.0

    def __post_init__(self) -> None:
        require_positive_array("force_scale", self.force_scale)

    @property
    def mass(self) -> float:
        """Particle mass, kg."""
        return self.particle.mass

    @property
    def drag(self) -> float:
        """Stokes drag coefficient ``c``, N·s/m."""
        return self.particle.drag_coefficient

    @cached_property
    def _gain(self) -> Array:
        """``force_scale · a`` with a trailing axis, N·m/T²."""
        fs = np.asarray(self.force_scale, dtype=float)[..., None]
        return fs * self.particle.magnetic_coefficient

    def force(self, xy: ArrayLike, currents: ArrayLike) -> Array:
        """Magnetic force at ``xy`` (..., 2) m for ``currents`` (..., 4) A, N, shape (..., 2).

        ``force_scale · a ∇|B|²`` (:meth:`ActuationMap.grad_b2 <magcarrier.physics.actuation.ActuationMap.grad_b2>`).
        """
        return self._gain * self.actuation.grad_b2(xy, currents)

    def _force(self, xy: Array, currents: Array) -> Array:
        """:meth:`force` for arrays already checked (finite, shapes (..., 2) and (..., 4)),
        as the simulator's own state and allocated currents are."""
        return self._gain * self.actuation._grad_b2(xy, currents)


Plant = PaperPlant | FullPlant
"""Either plant model."""
