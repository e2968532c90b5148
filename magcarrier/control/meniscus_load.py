"""The load the wall meniscus puts on the loop at a goal near the wall, in closed form.

Near a reservoir wall the meniscus (:class:`~magcarrier.control.disturbances.Meniscus`)
pushes the particle with a force that grows toward the wall. :func:`wall_meniscus` turns
it into the terms a loop designer compares with the gains (:class:`WallMeniscus`): the
force and its stiffness at the goal, the drift speed the uncompensated force would give
(Stokes drag), the stiffness as a proportional rate, and the ramp of the force along the
end of the path — the load a PI loop's integrator has to follow while arriving
(:meth:`WallMeniscus.ramp_lag`). Fig 15's wall goal (``data/scenes/wall_goal.toml``) is
the case the report quotes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from magcarrier.control.disturbances import Meniscus, apparent_weight
from magcarrier.physics.particle import Particle
from magcarrier.validation import require_positive_array

__all__ = ["WallMeniscus", "wall_meniscus"]


@dataclass(frozen=True)
class WallMeniscus:
    """The meniscus at a goal near the wall in closed-form terms (SI).

    Attributes
    ----------
    goal : ndarray, shape (2,)
        The goal, m.
    wall_distance : float
        Goal to the nearest wall, m.
    force : ndarray, shape (2,)
        Meniscus force at the goal, N.
    stiffness : ndarray, shape (2, 2)
        ``-∂F/∂xy`` at the goal, N/m (:meth:`Meniscus.stiffness`).
    drag : float
        Stokes drag ``c``, N·s/m.
    drift_speed : float
        ``|F|/c``: the speed the uncompensated force would give, m/s.
    stiffness_rate : float
        ``K_xx/c``, 1/s: the meniscus's contribution to the loop's proportional rate
        (compare ``k_p`` in loop units, 1/s).
    force_gradient_along_path : float
        ``d|F|/ds`` over the last 1 mm of the path, N/m.
    """

    goal: np.ndarray
    wall_distance: float
    force: np.ndarray
    stiffness: np.ndarray
    drag: float
    drift_speed: float
    stiffness_rate: float
    force_gradient_along_path: float

    def ramp_lag(self, speed: ArrayLike, ki: ArrayLike) -> np.ndarray:
        """Lag of a fixed-gain PI loop behind the meniscus force growing along the path, m.

        A type-1 loop (``u = k_p e + k_i ∫e`` in loop units, 1/s and 1/s²) facing a
        disturbance velocity that ramps at ``ρ = v·(dF/ds)/c`` settles to the error
        ``ρ/k_i`` (independent of ``k_p``); it decays after the particle stops with the
        loop's slow root ``≈ k_i/k_p``. An upper bound of the SSE that a slow integrator
        leaves right after the arrival.

        Parameters
        ----------
        speed : array_like
            Average speed, m/s.
        ki : array_like
            Integral gain, loop units (1/s²), > 0.

        Returns
        -------
        ndarray
            The lag ``ρ/k_i``, m, broadcast over ``speed`` and ``ki``.
        """
        ki = require_positive_array("ki", ki, unit="1/s², loop units")
        v = np.asarray(speed, dtype=float)
        return v * self.force_gradient_along_path / self.drag / ki


def wall_meniscus(
    goal: ArrayLike, path: ArrayLike, meniscus: Meniscus | None = None
) -> WallMeniscus:
    """Evaluate ``meniscus`` (default :class:`Meniscus`) at ``goal`` and along ``path``.

    Parameters
    ----------
    goal : array_like, shape (2,)
        The goal, m.
    path : array_like, shape (n, 2)
        The planned path that ends at the goal, m (its last 1 mm gives the ramp of the load).
    meniscus : Meniscus, optional
        The meniscus (default ``Meniscus()``).

    Returns
    -------
    WallMeniscus
    """
    men = meniscus or Meniscus()
    path = np.asarray(path, dtype=float)
    particle = Particle()
    # the meniscus pushes with the apparent weight (weight less buoyancy) resolved down the
    # tilted surface, so the particle's weight, not the coil force, sets its scale
    weight = apparent_weight(particle)
    goal = np.asarray(goal, dtype=float)
    f = men.force(goal, weight)
    k = men.stiffness(goal, weight)
    # Stokes drag turns a force into the velocity the loop must cancel (loop units are m/s)
    c = particle.drag_coefficient
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    # the load the integrator has to follow while arriving: |F| along the last 1 mm of the
    # path, where the capillary profile steepens; a straight-line fit gives its ramp dF/ds
    last = s >= s[-1] - 1e-3
    fmag = np.linalg.norm(men.force(path[last], weight), axis=-1)
    grad = float(np.polyfit(s[last], fmag, 1)[0])
    return WallMeniscus(
        goal=goal,
        wall_distance=float(men.half_width - np.max(np.abs(goal))),
        force=f,
        stiffness=k,
        drag=c,
        drift_speed=float(np.linalg.norm(f) / c),
        stiffness_rate=float(k[0, 0] / c),
        force_gradient_along_path=grad,
    )
