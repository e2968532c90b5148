"""Reference trajectories: a planned path resampled by arc length and timed.

A :class:`Trajectory` is what the controllers consume: sample times ``t`` (s),
positions ``pos`` (m) and velocities ``vel`` (m/s) in the reservoir frame.
:meth:`Trajectory.at` interpolates it at any time, holding the start before the
first sample and the goal after the last one (with zero velocity outside).

:meth:`Trajectory.from_path` times a path in one of two ways:

* at a given **average speed** (m/s): the duration is ``length / speed``;
* the paper's way, by the **sampling period of the reference data**: the path is
  resampled into points of equal arc-length spacing ``ds`` (as many as the path
  has vertices) and the reference advances ``points_per_sample`` of them every
  ``sample_period`` seconds, so the average speed is
  ``points_per_sample * ds / sample_period``. Lowering the sampling rate slows
  the particle, which is how the paper goes from 1 mm/s to 250 µm/s.

With ``smooth=True`` the speed ramps up from and down to zero with raised-cosine
ramps (each ``ramp_fraction`` of the duration), and the plateau speed is raised
so that the *average* speed is still the requested one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.paper import PAPER_SPEEDS  # re-exported: the paper's speeds, one source
from magcarrier.validation import (
    ParameterError,
    require,
    require_in_range,
    require_int,
    require_points,
    require_positive,
)

__all__ = ["PAPER_SPEEDS", "Trajectory", "arc_length", "resample_path", "speed_profile"]


def arc_length(path: ArrayLike) -> NDArray[np.float64]:
    """Cumulative arc length along a polyline.

    Parameters
    ----------
    path : array_like, shape (n, 2)
        Vertices, m.

    Returns
    -------
    ndarray, shape (n,)
        Arc length from the first vertex to each vertex, m (``s[0] == 0``).
    """
    p = require_points("path", path, dim=2)
    require(p.ndim == 2 and p.shape[0] >= 1, "path", p, "an array of shape (n, 2), n >= 1")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_path(path: ArrayLike, n: int) -> NDArray[np.float64]:
    """Resample a polyline into ``n`` points of equal arc-length spacing.

    Parameters
    ----------
    path : array_like, shape (m, 2)
        Vertices, m; repeated vertices are allowed.
    n : int
        Number of output points, >= 2.

    Returns
    -------
    ndarray, shape (n, 2)
        Points on the polyline, m, first and last equal to the path's ends.
    """
    n = require_int("n", n, minimum=2)
    p = require_points("path", path, dim=2)
    s = arc_length(p)
    require(s[-1] > 0, "path length", s[-1], "> 0 (the path must not be a single point)")
    keep = np.concatenate([[True], np.diff(s) > 0])  # drop repeated vertices for np.interp
    s, p = s[keep], p[keep]
    si = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(si, s, p[:, 0]), np.interp(si, s, p[:, 1])])


def speed_profile(
    t: ArrayLike, duration: float, length: float, *, smooth: bool, ramp_fraction: float = 0.1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Arc length travelled and speed at times ``t`` for a path of ``length`` in ``duration``.

    Parameters
    ----------
    t : array_like, shape (...,)
        Times from the start, s (clipped to ``[0, duration]``).
    duration : float
        Total time, s, > 0.
    length : float
        Path length, m, >= 0.
    smooth : bool
        Raised-cosine ramps at both ends (zero speed at start and stop); otherwise
        constant speed ``length / duration``.
    ramp_fraction : float
        Fraction of the duration taken by each ramp, in (0, 0.5].

    Returns
    -------
    s : ndarray, shape (...,)
        Arc length, m, from 0 to ``length``.
    v : ndarray, shape (...,)
        Speed ds/dt, m/s; its time average is ``length / duration``.
    """
    duration = require_positive("duration", duration)
    length = require_positive("length", length, allow_zero=True)
    f = require_in_range("ramp_fraction", ramp_fraction, 0.0, 0.5, lo_open=True)
    tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, duration)
    if not smooth:
        v_avg = length / duration
        return v_avg * tt, np.full_like(tt, v_avg)
    tr = f * duration
    v_peak = length / (duration * (1.0 - f))  # each ramp integrates to tr / 2 at unit peak
    w = np.pi / tr
    up = tt < tr
    down = tt > duration - tr
    s = v_peak * (tt - tr / 2.0)
    v = np.full_like(tt, v_peak)
    s = np.where(up, v_peak * (tt / 2.0 - np.sin(w * tt) / (2.0 * w)), s)
    v = np.where(up, v_peak * (1.0 - np.cos(w * tt)) / 2.0, v)
    tb = duration - tt
    s = np.where(down, length - v_peak * (tb / 2.0 - np.sin(w * tb) / (2.0 * w)), s)
    v = np.where(down, v_peak * (1.0 - np.cos(w * tb)) / 2.0, v)
    return s, v


@dataclass(frozen=True)
class Trajectory:
    """A timed reference: positions and velocities at increasing sample times.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, strictly increasing, n >= 1.
    pos : array_like, shape (n, 2)
        Reference positions, m (reservoir frame).
    vel : array_like, shape (n, 2)
        Reference velocities, m/s.

    Raises
    ------
    ParameterError
        On non-finite values, mismatched shapes or non-increasing times.

    Examples
    --------
    >>> from magcarrier import Trajectory
    >>> ref = Trajectory.from_path([[0.0, 0.0], [1e-3, 0.0]], speed=100e-6)  # 1 mm at 100 µm/s
    >>> ref.duration, ref.length
    (10.0, 0.001)
    >>> pos, vel = ref.at(5.0)
    >>> (pos * 1e3).tolist()  # mm, half-way
    [0.5, 0.0]
    """

    t: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        require(t.ndim == 1 and t.size >= 1, "t", t, "an array of shape (n,), n >= 1")
        require(bool(np.all(np.isfinite(t))), "t", t, "finite (no NaN or inf)")
        require(bool(np.all(np.diff(t) > 0)), "t", t, "strictly increasing")
        pos = require_points("pos", self.pos, dim=2)
        vel = require_points("vel", self.vel, dim=2)
        require(pos.shape == (t.size, 2), "pos", pos, f"an array of shape ({t.size}, 2)")
        require(vel.shape == (t.size, 2), "vel", vel, f"an array of shape ({t.size}, 2)")
        for name, arr in (("t", t), ("pos", pos), ("vel", vel)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        """Length of the polyline through the sampled positions, m."""
        return float(arc_length(self.pos)[-1])

    @property
    def average_speed(self) -> float:
        """Path length over duration, m/s (0 for a single sample)."""
        return self.length / self.duration if self.duration > 0 else 0.0

    def at(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Reference position and velocity at times ``t`` (linear interpolation).

        Parameters
        ----------
        t : array_like, shape (...,)
            Times, s. Before ``self.t[0]`` the start is held, after ``self.t[-1]``
            the goal is held; the velocity is zero outside the sampled span.

        Returns
        -------
        pos : ndarray, shape (..., 2)
            Positions, m.
        vel : ndarray, shape (..., 2)
            Velocities, m/s.
        """
        tq = np.asarray(t, dtype=np.float64)
        flat = tq.ravel()
        pos = np.stack([np.interp(flat, self.t, self.pos[:, k]) for k in range(2)], axis=-1)
        vel = np.stack([np.interp(flat, self.t, self.vel[:, k]) for k in range(2)], axis=-1)
        outside = (flat < self.t[0]) | (flat > self.t[-1])
        vel[outside] = 0.0
        return pos.reshape(*tq.shape, 2), vel.reshape(*tq.shape, 2)

    @classmethod
    def hold(cls, position: ArrayLike) -> Trajectory:
        """A single-sample trajectory that holds ``position`` (m) at all times."""
        p = require_points("position", position, dim=2).reshape(1, 2)
        return cls(np.zeros(1), p, np.zeros((1, 2)))

    @classmethod
    def from_path(
        cls,
        path: ArrayLike,
        speed: float | None = None,
        sample_period: float | None = None,
        points_per_sample: int = 1,
        smooth: bool = True,
        *,
        ramp_fraction: float = 0.1,
        dt: float | None = None,
        t0: float = 0.0,
    ) -> Trajectory:
        """Time-parameterise a path (arc-length resampling) for the controllers.

        Give exactly one of ``speed`` and ``sample_period``.

        Parameters
        ----------
        path : array_like, shape (m, 2)
            Planned path, m (e.g. ``PlanResult.path``), m >= 2, length > 0.
        speed : float, optional
            Average speed, m/s.
        sample_period : float, optional
            The paper's way: period, s, at which the reference advances by
            ``points_per_sample`` points of the arc-length resampled path (as many
            points as ``path`` has vertices).
        points_per_sample : int
            Resampled points advanced per ``sample_period`` (>= 1).
        smooth : bool
            Smooth start and stop (raised-cosine speed ramps, zero end speeds).
        ramp_fraction : float
            Fraction of the duration in each ramp, in (0, 0.5].
        dt : float, optional
            Output sample spacing, s. Default: ``sample_period`` when given, else
            the time to travel one resampled spacing at the average speed, but at
            most ``duration / 200`` (so that a coarse path is still finely timed).
        t0 : float
            Time of the first sample, s.

        Returns
        -------
        Trajectory
            Samples from ``t0`` to ``t0 + length / average_speed``; the first and
            last positions are the path's ends.

        Raises
        ------
        ParameterError
            If neither or both of ``speed`` and ``sample_period`` are given, or any
            value is out of range (e.g. a zero-length path).
        """
        if (speed is None) == (sample_period is None):
            raise ParameterError(
                "speed/sample_period", (speed, sample_period), "exactly one of the two given"
            )
        p = require_points("path", path, dim=2)
        require(p.ndim == 2 and p.shape[0] >= 2, "path", p, "an array of shape (m, 2), m >= 2")
        n = p.shape[0]
        fine = resample_path(p, n)
        length = float(arc_length(p)[-1])
        ds = length / (n - 1)
        if speed is not None:
            v_avg = require_positive("speed", speed)
            step = min(ds / v_avg, length / v_avg / 200.0)
        else:
            period = require_positive("sample_period", sample_period)
            k = require_int("points_per_sample", points_per_sample, minimum=1)
            v_avg = k * ds / period
            step = period
        if dt is not None:
            step = require_positive("dt", dt)
        t0 = float(require_in_range("t0", t0))
        duration = length / v_avg
        m = max(int(np.ceil(duration / step - 1e-9)), 1) + 1
        tau = np.linspace(0.0, duration, m)
        s, v = speed_profile(tau, duration, length, smooth=smooth, ramp_fraction=ramp_fraction)
        sf = arc_length(fine)
        pos = np.column_stack([np.interp(s, sf, fine[:, 0]), np.interp(s, sf, fine[:, 1])])
        seg = np.diff(fine, axis=0)
        tangents = seg / np.linalg.norm(seg, axis=1, keepdims=True)
        idx = np.clip(np.searchsorted(sf, s, side="right") - 1, 0, n - 2)
        vel = tangents[idx] * v[:, None]
        return cls(t0 + tau, pos, vel)
