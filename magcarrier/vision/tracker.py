"""Kalman tracking of the particle position (filterpy), online and offline.

A constant-velocity model per axis, state ``[x, vx, y, vy]`` (m, m/s), process
noise of piecewise-constant white acceleration (the closed form of
:func:`filterpy.common.Q_discrete_white_noise`), measurement noise ``R`` from the
detector's measured error. Each frame carries its own timestamp, so ``dt`` varies. On a frame
without detection the filter only predicts (coasts). A measurement is first
tested against the prediction with the squared Mahalanobis distance
``yᵀ S⁻¹ y`` (before any update) and rejected above the χ²(2) quantile of
``gate_probability`` (except for the first three measurements of a new track,
whose velocity is not known yet). After more than ``max_misses`` consecutive
frames without an accepted measurement the track is *lost*; the next measurement
starts a new track segment (re-acquisition). :func:`smooth` runs the same filter over a
recorded dataset and then the Rauch–Tung–Striebel smoother
(:meth:`filterpy.kalman.KalmanFilter.rts_smoother`) on each segment.

Optionally the commanded magnetic force drives the prediction (an overdamped
particle moves at ``F / c``); :func:`smooth` does not take forces (filterpy's
RTS smoother has no control input), so offline smoothing is undriven.

*Several particles.* :meth:`Tracker.update_many` takes every detection of a frame
(:func:`magcarrier.vision.detect.detect_all`): the track continues with the candidate of
smallest Mahalanobis distance inside the gate, so another particle or debris only takes
over when the chosen one is absent *and* the intruder lies inside the gate.
:class:`TrackEstimate` says how many candidates were inside the gate; a track re-acquired
after a loss at a place the lost track's coasted prediction does not explain (outside
its gate) is flagged ``switched`` (it is most likely another particle); the tracker counts
``losses`` and ``switches``. :class:`ParticleFollower` is the rig loop's detector with
that selection in the image (it keeps to the size and appearance of the particle it
acquired).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from magcarrier.validation import (
    require,
    require_finite,
    require_in_range,
    require_int,
    require_positive,
)
from magcarrier.vision.detect import Detection, DetectorParams, detect_all
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "ParticleFollower",
    "SmoothedTrack",
    "TrackEstimate",
    "Tracker",
    "TrackerParams",
    "smooth",
]

_UNGATED_UPDATES = 3  # accepted measurements of a new track before the gate applies
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class TrackerParams:
    """Settings of the Kalman tracker (SI).

    Parameters
    ----------
    accel_std : float
        Standard deviation of the white-noise acceleration, m/s² (> 0).
    measurement_std : float
        Standard deviation of one position measurement per axis, m (> 0); set it
        from the detector's measured error times the pixel size.
    gate_probability : float
        Probability mass of the χ²(2) validation gate, in (0, 1).
    max_misses : int
        Consecutive frames without an accepted measurement before the track is lost.
    init_velocity_std : float
        Standard deviation of the velocity when a track starts, m/s (> 0).
    drag_coefficient : float, optional
        Stokes drag ``c = 6πηr`` of the particle, N·s/m (e.g.
        ``Particle().drag_coefficient``); needed to drive the prediction with the
        commanded force.
    """

    accel_std: float = 1e-3
    measurement_std: float = 1e-6
    gate_probability: float = 0.9999
    max_misses: int = 15
    init_velocity_std: float = 5e-4
    drag_coefficient: float | None = None

    def __post_init__(self) -> None:
        require_positive("accel_std", self.accel_std)
        require_positive("measurement_std", self.measurement_std)
        require_in_range(
            "gate_probability", self.gate_probability, 0, 1, lo_open=True, hi_open=True
        )
        require_int("max_misses", self.max_misses, minimum=0)
        require_positive("init_velocity_std", self.init_velocity_std)
        if self.drag_coefficient is not None:
            require_positive("drag_coefficient", self.drag_coefficient)

    @classmethod
    def from_detector(cls, rms_px: float, pixel_size: float, **kwargs: object) -> TrackerParams:
        """Settings with ``R`` from the detector's measured error.

        Parameters
        ----------
        rms_px : float
            Detector's RMS centre error (both axes together), px, e.g.
            ``magcarrier.vision.accuracy.detection_errors(...).rms_px``.
        pixel_size : float
            m/px.
        **kwargs
            Other fields.
        """
        rms = require_positive("rms_px", rms_px)
        px = require_positive("pixel_size", pixel_size)
        return cls(measurement_std=rms / np.sqrt(2.0) * px, **kwargs)  # type: ignore[arg-type]

    @property
    def gate(self) -> float:
        """Threshold on the squared Mahalanobis distance (χ²(2) quantile)."""
        return float(chi2.ppf(self.gate_probability, df=2))


@dataclass(frozen=True)
class TrackEstimate:
    """The tracker's output at one frame.

    Parameters
    ----------
    t : float
        Frame time, s.
    position : ndarray of shape (2,)
        Estimated position, m (NaN before the first measurement).
    velocity : ndarray of shape (2,)
        Estimated velocity, m/s (NaN before the first measurement); with a force
        drive, the commanded velocity ``F / c`` plus the estimated drift.
    covariance : ndarray of shape (4, 4)
        State covariance, order ``[x, vx, y, vy]`` (SI).
    status : {"idle", "tracking", "coasting", "lost"}
        ``coasting``: predicted only (no or rejected measurement).
    accepted : bool
        Whether this frame's measurement updated the filter.
    mahalanobis2 : float
        Squared Mahalanobis distance of the measurement to the prediction
        (NaN without measurement or when a track (re)starts).
    segment : int
        Track segment (incremented at each (re)acquisition; -1 before the first).
    in_gate : int
        Candidates inside the gate at this frame (:meth:`Tracker.update_many`; 0 or 1
        with :meth:`Tracker.update`); more than one: an ambiguous frame.
    switched : bool
        This frame re-acquired a lost track at a place its coasted prediction does not
        explain (outside the gate): probably another particle.
    """

    t: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    covariance: NDArray[np.float64]
    status: str
    accepted: bool
    mahalanobis2: float
    segment: int
    in_gate: int = 0
    switched: bool = False

    @property
    def lost(self) -> bool:
        """Whether no track is held."""
        return self.status in ("idle", "lost")


class Tracker:
    """Online Kalman tracker of the particle's position.

    Parameters
    ----------
    params : TrackerParams, optional
        Noise levels and gating.
    keep_history : bool
        Keep every frame's state for :func:`smooth` (turn off for long online runs).

    Examples
    --------
    >>> from magcarrier import Tracker
    >>> tracker = Tracker()
    >>> for k in range(3):
    ...     est = tracker.update(k / 30, [k * 1e-6, 0.0])  # 30 µm/s along x, 30 fps
    >>> est.status, est.segment
    ('tracking', 0)
    >>> round(float(est.velocity[0]) * 1e6)  # µm/s
    30
    """

    def __init__(self, params: TrackerParams | None = None, keep_history: bool = True) -> None:
        self.params = params if params is not None else TrackerParams()
        self.keep_history = bool(keep_history)
        self._gate = self.params.gate
        self.kf = KalmanFilter(dim_x=4, dim_z=2)
        self.kf.H = _H.copy()
        self.kf.R = np.eye(2) * self.params.measurement_std**2
        self.reset()

    def reset(self) -> None:
        """Forget the track and the history."""
        self._t: float | None = None
        self._status = "idle"
        self._misses = 0
        self._updates = 0
        self._u = np.zeros(2)
        self._segment = -1
        self._last: tuple[float, NDArray, NDArray] | None = None  # (t, x, P) when lost
        self.losses = 0
        self.switches = 0
        self.history: list[tuple[float, NDArray, NDArray, NDArray, NDArray, int, bool]] = []

    @property
    def lost(self) -> bool:
        """Whether no track is held (before the first detection or after losing it)."""
        return self._status in ("idle", "lost")

    @property
    def status(self) -> str:
        """``"idle"``, ``"tracking"``, ``"coasting"`` or ``"lost"``."""
        return self._status

    @staticmethod
    def transition(dt: float) -> NDArray[np.float64]:
        """Constant-velocity state transition over ``dt`` s, shape (4, 4)."""
        return np.array(
            [[1.0, dt, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, dt], [0.0, 0.0, 0.0, 1.0]]
        )

    def process_noise(self, dt: float) -> NDArray[np.float64]:
        """Process noise over ``dt`` s, shape (4, 4), (m, m/s)².

        The closed form of :func:`filterpy.common.Q_discrete_white_noise` (``dim=2``,
        ``block_size=2``; the tests compare the two), written out because filterpy's
        general version (``scipy.linalg.block_diag`` per call) cost more than the
        rest of a tracker step.
        """
        v = self.params.accel_std**2
        a, b, c = v * dt**4 / 4.0, v * dt**3 / 2.0, v * dt**2
        return np.array([[a, b, 0.0, 0.0], [b, c, 0.0, 0.0], [0.0, 0.0, a, b], [0.0, 0.0, b, c]])

    @staticmethod
    def _drive(dt: float) -> NDArray[np.float64]:
        """Control matrix (4, 2): a velocity command ``u`` moves the position by ``u·dt``."""
        return np.array([[dt, 0.0], [0.0, 0.0], [0.0, dt], [0.0, 0.0]])

    def predict_position(self, t: float) -> NDArray[np.float64] | None:
        """Predicted position at time ``t`` (s), m, shape (2,); ``None`` when lost."""
        if self.lost or self._t is None:
            return None
        dt = require_finite("t", t) - self._t
        x = self.transition(dt) @ self.kf.x[:, 0]
        return x[[0, 2]] + self._u * dt  # the last commanded velocity is held

    def update(
        self, t: float, measurement: ArrayLike | None, force: ArrayLike | None = None
    ) -> TrackEstimate:
        """Advance to time ``t`` and fuse a measurement.

        Parameters
        ----------
        t : float
            Frame timestamp, s (strictly increasing).
        measurement : array_like of shape (2,) or None
            Detected position, m; ``None`` for a frame without detection.
        force : array_like of shape (2,), optional
            Magnetic force commanded over the interval since the previous frame, N
            (needs ``params.drag_coefficient``). The overdamped particle's commanded
            velocity ``F / c`` then drives the position (``B·u``, zero-order hold);
            the velocity state holds the drift the command does not explain, and
            the reported velocity is their sum.

        Returns
        -------
        TrackEstimate
            The estimate after this frame.
        """
        t = require_finite("t", t)
        if self._t is not None:
            require(t > self._t, "t", t, f"> the previous frame time {self._t}")
        z = None
        if measurement is not None:
            z = require_point("measurement", measurement, "metres or None")
        u = np.zeros(2)
        if force is not None:
            c = self.params.drag_coefficient
            require(c is not None, "drag_coefficient", c, "set to drive the tracker by a force")
            u = require_point("force", force, "N") / c
        kf, d2, accepted = self.kf, float("nan"), False
        if self.lost:
            if z is None:
                self._t = t if self._status == "lost" else None
                return self._estimate(t, accepted, d2)
            switched = self._is_switch(t, z)
            self.switches += int(switched)
            self._start(t, z)
            self._record(t, self.transition(0.0), np.zeros((4, 4)), True)
            return self._estimate(t, True, d2, in_gate=1, switched=switched)
        dt = t - self._t
        f, q = self.transition(dt), self.process_noise(dt)
        kf.predict(u=u.reshape(2, 1), B=self._drive(dt), F=f, Q=q)
        self._u = u
        if z is not None:
            y = z - _H @ kf.x[:, 0]
            s = _H @ kf.P @ _H.T + kf.R
            d2 = float(y @ np.linalg.solve(s, y))  # gate before the update
            # the first updates of a track are not gated: its velocity is still unknown
            accepted = d2 <= self._gate or self._updates < _UNGATED_UPDATES
            if accepted:
                kf.update(z)
        self._t = t
        if accepted:
            self._misses, self._status = 0, "tracking"
            self._updates += 1
        else:
            self._misses += 1
            self._status = "lost" if self._misses > self.params.max_misses else "coasting"
            if self._status == "lost":
                self.losses += 1
                self._last = (t, kf.x[:, 0].copy(), kf.P.copy())
        self._record(t, f, q, accepted)
        return self._estimate(t, accepted, d2, in_gate=int(accepted))

    def gate_distances(self, t: float, candidates: ArrayLike) -> NDArray[np.float64]:
        """Squared Mahalanobis distances of candidate positions to the prediction at ``t``.

        Parameters
        ----------
        t : float
            Frame time, s.
        candidates : array_like of shape (n, 2)
            Candidate positions, m.

        Returns
        -------
        ndarray of shape (n,)
            Distances (χ²(2) scale); all NaN when no track is held.
        """
        c = np.asarray(candidates, dtype=float).reshape(-1, 2)
        require(bool(np.all(np.isfinite(c))), "candidates", c, "finite positions, m")
        if self.lost or self._t is None:
            return np.full(c.shape[0], np.nan)
        dt = require_finite("t", t) - self._t
        f = self.transition(dt)
        x = f @ self.kf.x[:, 0]
        p = f @ self.kf.P @ f.T + self.process_noise(dt) if dt > 0 else self.kf.P
        pred = x[[0, 2]] + self._u * dt
        s = _H @ p @ _H.T + self.kf.R
        y = c - pred
        return np.einsum("ni,ij,nj->n", y, np.linalg.inv(s), y)

    def update_many(
        self, t: float, candidates: ArrayLike | None, force: ArrayLike | None = None
    ) -> tuple[TrackEstimate, int | None]:
        """Advance to ``t`` with every candidate of a frame and keep to the tracked one.

        The candidate of smallest Mahalanobis distance to the prediction is fused if it
        lies inside the gate (a new or re-acquired track takes the first candidate:
        order them by preference, e.g. quality, or nearest to the lost position).

        Parameters
        ----------
        t : float
            Frame timestamp, s.
        candidates : array_like of shape (n, 2) or None
            Candidate positions, m (``None`` or empty: no detection).
        force : array_like of shape (2,), optional
            As in :meth:`update`.

        Returns
        -------
        estimate : TrackEstimate
            With ``in_gate`` the number of candidates inside the gate.
        index : int or None
            The candidate used (``None``: none).
        """
        c = np.zeros((0, 2)) if candidates is None else np.asarray(candidates, dtype=float)
        c = c.reshape(-1, 2)
        if c.shape[0] == 0:
            return self.update(t, None, force), None
        if self.lost:
            return self.update(t, c[0], force), 0
        d2 = self.gate_distances(t, c)
        k = int(np.argmin(d2))
        n_in = int(np.count_nonzero(d2 <= self._gate))
        ungated = self._updates < _UNGATED_UPDATES  # update() accepts these ungated
        est = self.update(t, c[k], force)
        if est.accepted and (n_in or ungated):
            est = replace(est, in_gate=max(n_in, 1))
        return est, (k if est.accepted else None)

    def _is_switch(self, t: float, z: NDArray[np.float64]) -> bool:
        """Whether re-acquiring at ``z`` is outside the lost track's coasted gate."""
        if self._last is None:
            return False
        t0, x0, p0 = self._last
        dt = max(t - t0, 0.0)
        f = self.transition(dt)
        x = f @ x0
        p = f @ p0 @ f.T + self.process_noise(dt) if dt > 0 else p0
        s = _H @ p @ _H.T + self.kf.R
        y = z - x[[0, 2]]
        return bool(y @ np.linalg.solve(s, y) > self._gate)

    def _start(self, t: float, z: NDArray[np.float64]) -> None:
        p = self.params
        self.kf.x = np.array([[z[0]], [0.0], [z[1]], [0.0]])
        self.kf.P = np.diag([p.measurement_std**2, p.init_velocity_std**2] * 2)
        self._t, self._status, self._misses, self._updates = t, "tracking", 0, 1
        self._u = np.zeros(2)
        self._segment += 1

    def _record(self, t: float, f: NDArray, q: NDArray, accepted: bool) -> None:
        if not self.keep_history:
            return
        self.history.append(
            (t, self.kf.x[:, 0].copy(), self.kf.P.copy(), f, q, self._segment, accepted)
        )

    def _estimate(
        self, t: float, accepted: bool, d2: float, in_gate: int = 0, switched: bool = False
    ) -> TrackEstimate:
        if self._segment < 0:
            nan = np.full(2, np.nan)
            return TrackEstimate(
                t, nan, nan.copy(), np.full((4, 4), np.nan), self._status, False, d2, -1
            )
        x = self.kf.x[:, 0]
        return TrackEstimate(
            t,
            x[[0, 2]].copy(),
            x[[1, 3]] + self._u,
            self.kf.P.copy(),
            self._status,
            accepted,
            d2,
            self._segment,
            in_gate,
            switched,
        )


@dataclass(frozen=True)
class SmoothedTrack:
    """Offline estimate of a recorded track.

    Parameters
    ----------
    t : ndarray of shape (n,)
        Frame times, s.
    position, velocity : ndarray of shape (n, 2)
        RTS-smoothed position (m) and velocity (m/s); NaN where no track was held.
    filtered : ndarray of shape (n, 2)
        Forward (online) filter position, m.
    accepted : ndarray of bool, shape (n,)
        Whether each frame's measurement was used.
    segment : ndarray of int, shape (n,)
        Track segment of each frame (-1: none).
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    filtered: NDArray[np.float64]
    accepted: NDArray[np.bool_]
    segment: NDArray[np.int_]


def smooth(
    t: ArrayLike, measurements: ArrayLike, params: TrackerParams | None = None
) -> SmoothedTrack:
    """Filter and RTS-smooth a recorded track.

    Parameters
    ----------
    t : array_like of shape (n,)
        Frame times, s (strictly increasing).
    measurements : array_like of shape (n, 2)
        Detected positions, m; rows of NaN for frames without detection.
    params : TrackerParams, optional
        Tracker settings.

    Returns
    -------
    SmoothedTrack
        Forward-filtered and smoothed estimates.
    """
    tt = np.asarray(t, dtype=float)
    z = np.asarray(measurements, dtype=float)
    require(tt.ndim == 1 and tt.size >= 1, "t", tt, "a 1-D array of frame times")
    require(bool(np.all(np.isfinite(tt))), "t", tt, "finite")
    require(z.shape == (tt.size, 2), "measurements", z, f"shape ({tt.size}, 2)")
    require(not np.any(np.isinf(z)), "measurements", z, "finite or NaN rows")
    trk = Tracker(params)
    n = tt.size
    filt = np.full((n, 2), np.nan)
    for k in range(n):
        zk = None if np.any(np.isnan(z[k])) else z[k]
        est = trk.update(float(tt[k]), zk)
        if not est.lost:
            filt[k] = est.position
    pos, vel = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
    acc, seg = np.zeros(n, bool), np.full(n, -1)
    # history rows are the frames with a track; map them back by time
    idx = np.searchsorted(tt, [h[0] for h in trk.history])
    segs = np.array([h[5] for h in trk.history], dtype=int)
    acc[idx] = [h[6] for h in trk.history]
    seg[idx] = segs
    for s in np.unique(segs):
        rows = np.flatnonzero(segs == s)
        xs = np.array([trk.history[i][1] for i in rows])
        ps = np.array([trk.history[i][2] for i in rows])
        fs = np.array([trk.history[i][3] for i in rows])
        qs = np.array([trk.history[i][4] for i in rows])
        if rows.size >= 2:
            xs = trk.kf.rts_smoother(xs[:, :, None], ps, fs, qs)[0][:, :, 0]
        pos[idx[rows]] = xs[:, [0, 2]]
        vel[idx[rows]] = xs[:, [1, 3]]
    return SmoothedTrack(tt, pos, vel, filt, acc, seg)


class ParticleFollower:
    """Detector for the tracking loop that keeps to one particle among several.

    Called as ``follower(image, prediction_px)`` (the signature of
    :data:`magcarrier.rig.run.loop.Detector`). It runs :func:`~magcarrier.vision.detect.detect_all`
    in the window around the prediction only (so a bead elsewhere in the view is never
    returned while the track is held), keeps the candidates that look like the particle it
    acquired (same appearance and contrast sign, radius within ``radius_tolerance``) and
    returns the one nearest the prediction; the tracker's gate then decides. Without a
    prediction (start, or a lost track) it searches the whole frame and takes the compatible
    candidate nearest the last position it had, else the one of best quality.

    Parameters
    ----------
    params : DetectorParams, optional
        Detector settings.
    radius_tolerance : float
        Accepted relative radius difference to the followed particle, in (0, 1).
    """

    def __init__(self, params: DetectorParams | None = None, radius_tolerance: float = 0.3) -> None:
        self.params = params if params is not None else DetectorParams()
        self.radius_tolerance = require_in_range(
            "radius_tolerance", radius_tolerance, 0.0, 1.0, lo_open=True, hi_open=True
        )
        self.reset()

    def reset(self) -> None:
        """Forget the followed particle."""
        self.target: Detection | None = None
        self.candidates: list[Detection] = []

    def warm_up(self) -> None:
        """Run the detector once on a synthetic frame, whole and windowed, without following.

        The first detection in a process pays one-time costs (lazy imports, loading
        compiled code) of hundreds of ms; a loop calls this before its camera's first
        frame so that no frame pays them (and none is dropped meanwhile). The follower's
        state is unchanged.
        """
        from magcarrier.vision import _subpixel
        from magcarrier.vision.render import render_frame

        _subpixel.warm_up()  # every compiled loop, also those only rings and halos reach
        frame, truth = render_frame([0.0, 0.0])
        detect_all(frame, self.params)
        detect_all(frame, self.params, prediction=np.asarray(truth.center_px, dtype=float))

    def _compatible(self, d: Detection) -> bool:
        t = self.target
        if t is None:
            return True
        return (
            d.appearance == t.appearance
            and np.sign(d.contrast) == np.sign(t.contrast)
            and abs(d.radius / t.radius - 1.0) <= self.radius_tolerance
        )

    def __call__(self, image: NDArray, prediction: ArrayLike | None = None) -> Detection | None:
        """The followed particle's detection in ``image`` (``None``: not found).

        Parameters
        ----------
        image : ndarray
            Frame (as :func:`~magcarrier.vision.detect.detect` takes it).
        prediction : array_like of shape (2,), optional
            Expected centre ``(column, row)``, px.
        """
        if prediction is not None:
            pred = require_point("prediction", prediction, "px (column, row)")
            found = detect_all(image, self.params, prediction=pred)
        else:
            found = detect_all(image, self.params)
        cands = [d for d in found if self._compatible(d)]
        self.candidates = cands
        if not cands:
            return None
        if prediction is not None:
            best = min(cands, key=lambda d: (d.x - pred[0]) ** 2 + (d.y - pred[1]) ** 2)
        elif self.target is not None:
            tx, ty = self.target.x, self.target.y
            best = min(cands, key=lambda d: (d.x - tx) ** 2 + (d.y - ty) ** 2)
        else:
            best = cands[0]  # best quality
        self.target = best
        return best
