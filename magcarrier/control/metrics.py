"""Closed-loop performance metrics, SI inside (m, s; ISE in m²·s).

Definitions (per run of a batch; samples at the controller ticks, true positions):

* **ISE** per axis: ``∫ (r - x)² dt`` over ``[0, t_end]`` (rectangle rule on the
  ticks), ``t_end`` = end of the reference + settling time. Paper unit mm²·s:
  multiply by :data:`M2_TO_MM2`.
* **Steady-state error**: mean distance to the goal over the last ``window`` seconds
  before ``t_end`` (µm at the edges: :data:`M_TO_UM`).
* **Maximum deviation**: largest distance to the reference over the run.
* **Reached / time to goal**: the distance to the goal stays within ``reach_tol``
  from some time until ``t_end``; the time is the first such tick (NaN if never).
* **Collision**: the particle's centre comes closer than its radius to an obstacle or
  edge of the scene (:meth:`magcarrier.planning.scene.Scene.clearance`) at any tick.
* **Saturation**: fraction of ticks with at least one current at the limit.
* **Peak Reynolds number**: the particle's largest Reynolds number (Eq 11) over
  ``[0, t_end]``, from its true speed; above
  :data:`magcarrier.physics.particle.STOKES_RE_MAX` the Stokes drag the plant rests on
  no longer holds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import require_positive

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.planning.scene import Scene

__all__ = [
    "M2_TO_MM2",
    "M_TO_UM",
    "Metrics",
    "collisions",
    "evaluate",
    "ise",
    "max_deviation",
    "peak_reynolds",
    "saturation_fraction",
    "steady_state_error",
    "time_to_reach",
]

M2_TO_MM2 = 1e6
"""m²·s → mm²·s."""
M_TO_UM = 1e6
"""m → µm."""

Array = NDArray[np.float64]


def _mask(t: Array, t_end: ArrayLike) -> NDArray[np.bool_]:
    """(n, B) mask of the ticks inside each run's ``[0, t_end]``."""
    return t[:, None] <= np.asarray(t_end, dtype=float)[None, :] + 1e-12


def ise(t: ArrayLike, ref: ArrayLike, pos: ArrayLike, t_end: ArrayLike | None = None) -> Array:
    """Integral of squared error per axis, m²·s.

    Parameters
    ----------
    t : array_like, shape (n,)
        Tick times, s (uniform spacing).
    ref, pos : array_like, shape (n, B, 2)
        Reference and true positions, m.
    t_end : array_like, shape (B,), optional
        End of each run's integration window, s (default: the last tick).

    Returns
    -------
    ndarray, shape (B, 2)
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(ref, dtype=float)
    p = np.asarray(pos, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    te = np.full(r.shape[1], t[-1]) if t_end is None else t_end
    m = _mask(t, te)[..., None]
    return np.sum(np.where(m, (r - p) ** 2, 0.0), axis=0) * dt


def steady_state_error(
    t: ArrayLike, pos: ArrayLike, goal: ArrayLike, t_end: ArrayLike, window: float = 1.0
) -> Array:
    """Mean distance to the goal over ``[t_end - window, t_end]``, m, shape (B,).

    Parameters
    ----------
    t : array_like, shape (n,)
        Tick times, s.
    pos : array_like, shape (n, B, 2)
        True positions, m.
    goal : array_like, shape (B, 2)
        Goal per run, m.
    t_end : array_like, shape (B,)
        End of each run, s.
    window : float
        Averaging window, s (> 0).
    """
    window = require_positive("window", window)
    t = np.asarray(t, dtype=float)
    te = np.asarray(t_end, dtype=float)
    d = np.linalg.norm(np.asarray(pos, float) - np.asarray(goal, float)[None], axis=-1)
    m = _mask(t, te) & (t[:, None] >= te[None, :] - window - 1e-12)
    return np.sum(np.where(m, d, 0.0), axis=0) / np.maximum(m.sum(axis=0), 1)


def max_deviation(
    t: ArrayLike, ref: ArrayLike, pos: ArrayLike, t_end: ArrayLike | None = None
) -> Array:
    """Largest distance between reference and position, m, shape (B,)."""
    t = np.asarray(t, dtype=float)
    d = np.linalg.norm(np.asarray(ref, float) - np.asarray(pos, float), axis=-1)
    te = np.full(d.shape[1], t[-1]) if t_end is None else t_end
    return np.max(np.where(_mask(t, te), d, 0.0), axis=0)


def time_to_reach(
    t: ArrayLike, pos: ArrayLike, goal: ArrayLike, t_end: ArrayLike, tol: float
) -> tuple[NDArray[np.bool_], Array]:
    """Whether and when each run settles within ``tol`` of the goal until ``t_end``.

    Returns
    -------
    reached : ndarray of bool, shape (B,)
    time : ndarray, shape (B,)
        First tick from which the distance stays ``<= tol`` until ``t_end``, s (NaN if not).
    """
    tol = require_positive("reach_tol", tol)
    t = np.asarray(t, dtype=float)
    d = np.linalg.norm(np.asarray(pos, float) - np.asarray(goal, float)[None], axis=-1)
    inside = _mask(t, t_end)
    bad = (d > tol) & inside  # (n, B)
    n = t.size
    # last bad tick per run; reached when the last in-window tick is good
    idx = np.where(bad.any(axis=0), n - 1 - np.argmax(bad[::-1], axis=0), -1)
    last_in = inside.sum(axis=0) - 1
    reached = idx < last_in
    first_good = np.clip(idx + 1, 0, n - 1)
    return reached, np.where(reached, t[first_good], np.nan)


def collisions(scene: Scene | None, pos: ArrayLike, radius: float | None = None) -> NDArray:
    """Whether each run touches an obstacle or edge at any tick, shape (B,).

    Parameters
    ----------
    scene : Scene or None
        The scene (None: no obstacles, never collides).
    pos : array_like, shape (n, B, 2)
        True positions, m.
    radius : float, optional
        Particle radius, m (default ``scene.particle_radius``).
    """
    p = np.asarray(pos, dtype=float)
    if scene is None:
        return np.zeros(p.shape[1], dtype=bool)
    r = scene.particle_radius if radius is None else radius
    return np.any(scene.clearance(p) < r, axis=0)


def saturation_fraction(currents: ArrayLike, i_max: float) -> Array:
    """Fraction of ticks with any current at ``i_max`` (within 1e-12 A), shape (B,)."""
    i = np.asarray(currents, dtype=float)
    return np.mean(np.any(i >= i_max - 1e-12, axis=-1), axis=0)


def peak_reynolds(
    t: ArrayLike, vel: ArrayLike, t_end: ArrayLike, reynolds_per_speed: float
) -> Array:
    """Largest particle Reynolds number (Eq 11) of each run over ``[0, t_end]``, shape (B,).

    Parameters
    ----------
    t : array_like, shape (n,)
        Tick times, s.
    vel : array_like, shape (n, B, 2)
        True velocity, m/s; ticks where it is not finite are left out.
    t_end : array_like, shape (B,)
        End of each run's evaluation window, s.
    reynolds_per_speed : float
        ``Re / |v|`` of the particle, s/m (``Particle.reynolds(1.0)``: ``2 ρ r_p / η``), > 0.

    Returns
    -------
    ndarray, shape (B,)
        Dimensionless; 0 for a run that never moved.
    """
    coef = require_positive("reynolds_per_speed", reynolds_per_speed)
    t = np.asarray(t, dtype=float)
    speed = np.hypot(*np.moveaxis(np.asarray(vel, dtype=float), -1, 0))  # (n, B)
    speed = np.where(_mask(t, t_end) & np.isfinite(speed), speed, 0.0)
    return coef * np.max(speed, axis=0, initial=0.0)


@dataclass(frozen=True)
class Metrics:
    """Metrics of a batch of runs, SI (see the module docstring); arrays of length B.

    Attributes
    ----------
    ise : ndarray, shape (B, 2)
        m²·s per axis.
    sse : ndarray, shape (B,)
        Steady-state error, m.
    max_dev : ndarray, shape (B,)
        Maximum deviation from the reference, m.
    reached : ndarray of bool, shape (B,)
    time_to_goal : ndarray, shape (B,)
        s (NaN where not reached).
    collided : ndarray of bool, shape (B,)
    saturation : ndarray, shape (B,)
        Fraction of saturated ticks.
    duration : ndarray, shape (B,)
        Evaluated run length ``t_end``, s.
    reynolds : ndarray, shape (B,) or None
        Peak particle Reynolds number (:func:`peak_reynolds`); None where the velocity
        and the particle were not given. A run the run monitor stopped is frozen at its
        last valid tick, so its peak is that of the ticks before the stop, a lower bound
        (the step that left the reservoir is not among them).
    """

    ise: Array
    sse: Array
    max_dev: Array
    reached: NDArray[np.bool_]
    time_to_goal: Array
    collided: NDArray[np.bool_]
    saturation: Array
    duration: Array
    reynolds: Array | None = None

    def summary(self, j: int = 0) -> dict[str, float | bool]:
        """Run ``j`` in edge units: the CLI's JSON keys (mm²·s, µm, s; ``reynolds_max``
        dimensionless, where known)."""
        out: dict[str, float | bool] = {
            "ise_x_mm2s": float(self.ise[j, 0] * M2_TO_MM2),
            "ise_y_mm2s": float(self.ise[j, 1] * M2_TO_MM2),
            "sse_um": float(self.sse[j] * M_TO_UM),
            "max_dev_um": float(self.max_dev[j] * M_TO_UM),
            "reached": bool(self.reached[j]),
            "collided": bool(self.collided[j]),
            "duration_s": float(self.duration[j]),
        }
        if self.reynolds is not None:
            out["reynolds_max"] = float(self.reynolds[j])
        return out


def evaluate(
    t: ArrayLike,
    ref: ArrayLike,
    pos: ArrayLike,
    goal: ArrayLike,
    t_end: ArrayLike,
    currents: ArrayLike,
    i_max: float,
    *,
    scene: Scene | None = None,
    window: float = 1.0,
    reach_tol: float = 50e-6,
    radius: float | None = None,
    vel: ArrayLike | None = None,
    reynolds_per_speed: float | None = None,
) -> Metrics:
    """All metrics of a batch of runs (arrays as in the functions above).

    Parameters
    ----------
    t : array_like, shape (n,)
    ref, pos : array_like, shape (n, B, 2)
    goal : array_like, shape (B, 2)
    t_end : array_like, shape (B,)
    currents : array_like, shape (n, B, 4)
    i_max : float
    scene : Scene, optional
    window : float
        Steady-state window, s.
    reach_tol : float
        Goal tolerance, m (default 50 µm, half the particle's diameter).
    radius : float, optional
        Particle radius for the collision test, m (default ``scene.particle_radius``).
    vel : array_like, shape (n, B, 2), optional
        True velocity, m/s; with ``reynolds_per_speed`` (s/m) it gives
        :attr:`Metrics.reynolds` (:func:`peak_reynolds`), else that is None.
    reynolds_per_speed : float, optional
        ``Re / |v|`` of the simulated particle, s/m.
    """
    te = np.asarray(t_end, dtype=float)
    reynolds = None
    if vel is not None and reynolds_per_speed is not None:
        reynolds = peak_reynolds(t, vel, te, reynolds_per_speed)
    reached, ttg = time_to_reach(t, pos, goal, te, reach_tol)
    return Metrics(
        ise=ise(t, ref, pos, te),
        sse=steady_state_error(t, pos, goal, te, window),
        max_dev=max_deviation(t, ref, pos, te),
        reached=reached,
        time_to_goal=ttg,
        collided=collisions(scene, pos, radius),
        saturation=saturation_fraction(currents, i_max),
        duration=te,
        reynolds=reynolds,
    )
