"""Detector and tracker accuracy: against rendered ground truth, and without it.

Frames from :class:`~magcarrier.vision.render.Renderer` carry the particle's true centre
and radius, so the detector's and the tracker's errors can be measured exactly:

* :func:`detection_errors` — the detector at seeded uniform positions in the region of
  interest (centre error in px, relative radius error, time per frame);
  :func:`noise_summary` condenses one such sample per sensor-noise level
  (:class:`NoiseLevel`: RMS centre error, share of radii within :data:`RADIUS_TOLERANCE`,
  share of frames found);
* :func:`simulated_track` — a particle on a smooth curve at a camera's frame rate
  (timestamp jitter, dropped frames), detected and tracked as the rig loop does (search
  window around the tracker's prediction), then smoothed offline (:class:`TrackRun`).

Frames without a ground truth (real microscope frames of diffusing particles) still show the
detector's random error: it adds a constant to the tracks' mean squared displacement,
``MSD(τ) = 2d·D·τ + 2d·σ²`` in ``d`` dimensions (:func:`msd`, :func:`static_error`, and
:func:`static_error_difference` for two detectors on the same particles).

Examples
--------
>>> errs = detection_errors(n=3, seed=0)
>>> errs.found.shape
(3,)
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.analysis.statistics import CONFIDENCE, PairedDifference, check_confidence
from magcarrier.validation import require, require_in_range, require_int, require_positive
from magcarrier.vision.detect import DetectorParams, detect
from magcarrier.vision.render import RenderConfig, Renderer
from magcarrier.vision.tracker import SmoothedTrack, Tracker, TrackerParams, smooth

__all__ = [
    "MSD_MAX_LAG",
    "RADIUS_TOLERANCE",
    "ROI_HALF_WIDTH",
    "DetectionErrors",
    "NoiseLevel",
    "StaticError",
    "TrackRun",
    "detection_errors",
    "msd",
    "noise_summary",
    "radius_within",
    "simulated_track",
    "static_error",
    "static_error_difference",
]

RADIUS_TOLERANCE = 0.02
"""Relative radius error counted as "within" (2 %)."""

ROI_HALF_WIDTH = 1.5e-3
"""Half-width of the paper's 3 mm × 3 mm region of interest, m."""


@dataclass(frozen=True)
class DetectionErrors:
    """Detector errors over rendered frames.

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        True particle positions, m.
    errors_px : ndarray, shape (n, 2)
        Detected minus true centre (column, row), px (NaN where not found).
    radius_rel : ndarray, shape (n,)
        Detected / true radius − 1 (NaN where not found).
    found : ndarray of bool, shape (n,)
    times_s : ndarray, shape (n,)
        Wall time of each :func:`detect` call, s.
    """

    positions: NDArray[np.float64]
    errors_px: NDArray[np.float64]
    radius_rel: NDArray[np.float64]
    found: NDArray[np.bool_]
    times_s: NDArray[np.float64]

    @property
    def rms_px(self) -> float:
        """RMS centre error over the found frames, px."""
        e = self.errors_px[self.found]
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def detection_errors(
    config: RenderConfig | None = None,
    n: int = 200,
    seed: int = 0,
    params: DetectorParams | None = None,
    half_width: float = ROI_HALF_WIDTH,
) -> DetectionErrors:
    """Detect the particle at ``n`` seeded uniform positions in the ROI.

    Parameters
    ----------
    config : RenderConfig, optional
        Frame appearance.
    n : int
        Number of frames.
    seed : int
        Seed of the scene, the positions and the noise.
    params : DetectorParams, optional
        Detector settings.
    half_width : float
        Half-width of the square of positions, m.

    Returns
    -------
    DetectionErrors
    """
    cfg = config if config is not None else RenderConfig()
    n = require_int("n", n, minimum=1)
    hw = require_positive("half_width", half_width)
    rend = Renderer(cfg, seed)
    pos = np.random.default_rng([seed, 1]).uniform(-hw, hw, (n, 2))
    err = np.full((n, 2), np.nan)
    rad = np.full(n, np.nan)
    times = np.zeros(n)
    for k in range(n):
        img, truth = rend.render(pos[k], k)
        t0 = time.perf_counter()
        d = detect(img, params)
        times[k] = time.perf_counter() - t0
        if d is not None:
            err[k] = d.xy - truth.center_px
            rad[k] = d.radius / truth.radius_px - 1.0
    return DetectionErrors(pos, err, rad, ~np.isnan(rad), times)


@dataclass(frozen=True)
class NoiseLevel:
    """Detector accuracy at one noise level.

    Parameters
    ----------
    noise_std : float
        Sensor noise σ, grey levels.
    rms_px : float
        RMS centre error over the found frames, px.
    radius_within : float
        Fraction of found frames with the radius within :data:`RADIUS_TOLERANCE`.
    found : float
        Fraction of frames with a detection.
    """

    noise_std: float
    rms_px: float
    radius_within: float
    found: float


def radius_within(errors: DetectionErrors, tolerance: float = RADIUS_TOLERANCE) -> float:
    """Fraction of found frames whose relative radius error is within ``tolerance``.

    Parameters
    ----------
    errors : DetectionErrors
    tolerance : float
        Relative tolerance (> 0).

    Returns
    -------
    float
        In [0, 1].
    """
    require_positive("tolerance", tolerance)
    return float(np.mean(np.abs(errors.radius_rel[errors.found]) <= tolerance))


def noise_summary(sweep: dict[float, DetectionErrors]) -> list[NoiseLevel]:
    """Accuracy per noise level, in the order of ``sweep``.

    Parameters
    ----------
    sweep : dict of float to DetectionErrors
        Detection errors keyed by the sensor noise σ, grey levels.

    Returns
    -------
    list of NoiseLevel
    """
    return [
        NoiseLevel(s, e.rms_px, radius_within(e), float(e.found.mean())) for s, e in sweep.items()
    ]


@dataclass(frozen=True)
class TrackRun:
    """A simulated run: truth, detections and tracker estimates.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Frame timestamps, s.
    truth : ndarray, shape (n, 2)
        True positions, m.
    measured : ndarray, shape (n, 2)
        Detections mapped to metres (NaN rows: no detection).
    filtered : ndarray, shape (n, 2)
        Online tracker estimates, m.
    smoothed : SmoothedTrack
        Offline RTS smoothing of ``measured``.
    times_s : ndarray, shape (n,)
        Wall time of detection + tracker update per frame, s.
    """

    t: NDArray[np.float64]
    truth: NDArray[np.float64]
    measured: NDArray[np.float64]
    filtered: NDArray[np.float64]
    smoothed: SmoothedTrack
    times_s: NDArray[np.float64]

    def rms(self, which: str) -> float:
        """RMS position error (m) of ``"measured"``, ``"filtered"`` or ``"smoothed"``."""
        require(
            which in ("measured", "filtered", "smoothed"),
            "which",
            which,
            "'measured', 'filtered' or 'smoothed'",
        )
        a = self.smoothed.position if which == "smoothed" else getattr(self, which)
        e = np.linalg.norm(a - self.truth, axis=1)
        return float(np.sqrt(np.nanmean(e**2)))


def simulated_track(
    config: RenderConfig | None = None,
    duration: float = 60.0,
    period: float = 120.0,
    fps: float = 30.0,
    seed: int = 0,
    drop_probability: float = 0.03,
    tracker: TrackerParams | None = None,
    params: DetectorParams | None = None,
) -> TrackRun:
    """Render, detect and track a particle on a smooth curve across the ROI.

    The curve is a Lissajous figure ``x = 1.2 mm · sin(2π t / T), y = 1.2 mm ·
    sin(4π t / T + π/4)`` with ``T = period`` (at 120 s the speed is 30–140 µm/s,
    the paper's 44–58 µm/s range in between); frame times jitter by ±15 % of the
    frame period; each frame is dropped (rendered without the particle) with
    ``drop_probability``.

    Parameters
    ----------
    config : RenderConfig, optional
        Frame appearance.
    duration : float
        Run length, s.
    period : float
        Period of the curve, s (the whole figure is drawn in one period).
    fps : float
        Nominal frame rate, 1/s.
    seed : int
        Seed of scene, noise, jitter and drops.
    drop_probability : float
        Probability of a frame without the particle, in [0, 1).
    tracker : TrackerParams, optional
        Tracker settings; default: measurement noise 1 µm.
    params : DetectorParams, optional
        Detector settings.

    Returns
    -------
    TrackRun
    """
    cfg = config if config is not None else RenderConfig()
    dur = require_positive("duration", duration)
    per = require_positive("period", period)
    rate = require_positive("fps", fps)
    p_drop = require_in_range("drop_probability", drop_probability, 0.0, 1.0, hi_open=True)
    rng = np.random.default_rng([seed, 2])
    n = max(int(dur * rate), 2)
    t = (np.arange(n) + rng.uniform(-0.15, 0.15, n)) / rate
    t -= t[0]
    w = 2 * np.pi / per
    truth = 1.2e-3 * np.column_stack([np.sin(w * t), np.sin(2 * w * t + np.pi / 4)])
    drop = rng.random(n) < p_drop
    rend = Renderer(cfg, seed)
    cal = cfg.calibration
    trk = Tracker(tracker)
    measured = np.full((n, 2), np.nan)
    filtered = np.full((n, 2), np.nan)
    times = np.zeros(n)
    for k in range(n):
        img, _ = rend.render(None if drop[k] else truth[k], k)
        t0 = time.perf_counter()
        # as in the rig loop: the detector searches a window around the tracker's prediction
        pred = trk.predict_position(t[k])
        d = detect(img, params, prediction=None if pred is None else cal.to_pixels(pred))
        z = None if d is None else cal.to_world(d.xy)
        est = trk.update(float(t[k]), z)
        times[k] = time.perf_counter() - t0
        if z is not None:
            measured[k] = z
        if not est.lost:
            filtered[k] = est.position
    sm = smooth(t, measured, trk.params)
    return TrackRun(t, truth, measured, filtered, sm, times)


MSD_MAX_LAG = 4
"""Largest lag (frames) of the static-error fit by default: lags 1 … 4 (:func:`static_error`)."""


def msd(tracks: ArrayLike, max_lag: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Mean squared displacement of each track at lags 1 … ``max_lag`` frames.

    The time average over every pair of points ``lag`` frames apart where both are present,
    summed over the axes: trackpy's ``motion.imsd`` (its ``msd`` column) per track.

    Parameters
    ----------
    tracks : array_like, shape (n_tracks, n_frames, d)
        Positions in any length unit L (NaN: not seen in that frame; a point with any NaN
        coordinate counts as missing).
    max_lag : int
        Largest lag, frames (≥ 1).

    Returns
    -------
    msd : ndarray, shape (n_tracks, max_lag)
        L² (NaN where a track has no pair at that lag).
    counts : ndarray of int, shape (n_tracks, max_lag)
        Pairs averaged at each lag.

    Raises
    ------
    ParameterError
        On tracks that are not 3-D or ``max_lag < 1``.
    """
    x = np.asarray(tracks, dtype=float)
    require(x.ndim == 3, "tracks", x.shape, "shape (n_tracks, n_frames, d)")
    max_lag = require_int("max_lag", max_lag, minimum=1)
    sums = np.zeros((x.shape[0], max_lag))
    counts = np.zeros((x.shape[0], max_lag), dtype=np.int64)
    for k in range(min(max_lag, x.shape[1] - 1)):
        d2 = np.sum((x[:, k + 1 :] - x[:, : -(k + 1)]) ** 2, axis=-1)
        ok = np.isfinite(d2)
        sums[:, k] = np.where(ok, d2, 0.0).sum(axis=1)
        counts[:, k] = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan), counts


@dataclass(frozen=True)
class StaticError:
    """Static localisation error and diffusion coefficient, per track and over the tracks.

    Per track ``i``, :func:`static_error` fits ``MSD(τ) = 2d·D·τ + 2d·σ²`` and gives
    ``sigma2[i]`` (σ² per axis, which noise can make negative) and ``diffusion[i]``; the
    estimates over the tracks are their means, with Student-t intervals over the tracks.

    Parameters
    ----------
    sigma2 : ndarray, shape (n,)
        Static error variance per axis of each fitted track, L².
    diffusion : ndarray, shape (n,)
        Diffusion coefficient of each fitted track, L²/s.
    points : ndarray of int, shape (n,)
        Positions of each fitted track.
    track_index : ndarray of int, shape (n,)
        Which input tracks were fitted (those with a pair at every fitted lag).
    max_lag : int
        Lags 1 … ``max_lag`` were fitted.
    dt : float
        Frame interval, s.
    exposure : float
        Exposure time corrected for (motion blur), s.
    confidence : float
        Level of the intervals.
    """

    sigma2: NDArray[np.float64]
    diffusion: NDArray[np.float64]
    points: NDArray[np.int64]
    track_index: NDArray[np.int64]
    max_lag: int
    dt: float
    exposure: float
    confidence: float = CONFIDENCE

    @property
    def n_tracks(self) -> int:
        """Tracks fitted."""
        return int(self.sigma2.size)

    @property
    def n_points(self) -> int:
        """Positions in the fitted tracks."""
        return int(self.points.sum())

    def sigma2_interval(self) -> tuple[float, float, float]:
        """Mean σ² per axis over the tracks and its interval ``(mean, lo, hi)``, L²."""
        from magcarrier.sweep.summary import mean_ci

        return mean_ci(self.sigma2, self.confidence)

    def diffusion_interval(self) -> tuple[float, float, float]:
        """Mean D over the tracks and its interval ``(mean, lo, hi)``, L²/s."""
        from magcarrier.sweep.summary import mean_ci

        return mean_ci(self.diffusion, self.confidence)

    @property
    def resolved(self) -> bool:
        """Whether the interval of σ² lies above 0 (a two-sided interval of σ exists)."""
        return bool(self.sigma2_interval()[1] > 0)

    def sigma(self) -> tuple[float, float, float]:
        """σ per axis ``(estimate, lo, hi)``, L: the square roots of :meth:`sigma2_interval`.

        A negative σ² (noise) gives an estimate of 0; when the interval of σ² holds 0, ``lo``
        is 0 and ``hi`` is the one-sided upper bound at :attr:`confidence` (the two-sided
        interval's upper end at ``2·confidence − 1``).
        """
        from magcarrier.sweep.summary import mean_ci

        m, lo, hi = self.sigma2_interval()
        if not lo > 0:
            hi = mean_ci(self.sigma2, 2 * self.confidence - 1)[2]
        est, lo, hi = (
            float(np.sqrt(v)) if v > 0 else (0.0 if v <= 0 else np.nan) for v in (m, lo, hi)
        )
        return est, lo, hi


def static_error(
    tracks: ArrayLike,
    dt: float,
    *,
    max_lag: int = MSD_MAX_LAG,
    exposure: float = 0.0,
    confidence: float = CONFIDENCE,
) -> StaticError:
    """Static localisation error σ and diffusion coefficient D from each track's MSD intercept.

    For free diffusion seen with a static (frame-to-frame independent, zero-mean) position
    error of variance σ² per axis, ``MSD(τ) = 2d·D·τ + 2d·σ²`` in ``d`` dimensions; an
    exposure ``t_e`` (motion blur) lowers it by ``2d·D·t_e/3`` (Savin & Doyle 2005,
    Biophys. J. 88, 623; Michalet 2010, Phys. Rev. E 82, 041914), which this corrects for
    when ``exposure`` is given. Each track's MSD (:func:`msd`) at lags 1 … ``max_lag`` is
    fitted by weighted least squares, weights ``counts / (n·(2n² + 1))`` at lag ``n``: the
    inverse of the variance of a pure-diffusion MSD point (Qian, Sheetz & Elson 1991,
    Biophys. J. 60, 910), so lag 1 counts most. Only the first few lags: at larger lags an
    MSD point averages fewer, overlapping displacements, is noisier and correlated with its
    neighbours, and Michalet (2010) finds the best number of fitted points small for short
    tracks. A constant bias of the centres (the same offset in every frame) cancels in every
    displacement: σ is the random part of the error only.

    The estimate over the tracks is the mean of the per-track fits with a Student-t interval
    over the tracks: with a handful of tracks (five particles) a percentile bootstrap over
    them covers well below its nominal level, the t-interval close to it (a fixed-seed sweep
    in ``tests/test_msd_accuracy.py``: about 85 % against 94 % at five tracks of 25 frames). σ² can come out negative by noise; :meth:`StaticError.sigma` then
    gives a one-sided upper bound.

    Parameters
    ----------
    tracks : array_like, shape (n_tracks, n_frames, d)
        Positions, length unit L (NaN: not seen); raw detections, not filtered ones (a
        filter would smooth away the error measured here).
    dt : float
        Frame interval, s (> 0).
    max_lag : int
        Fit lags 1 … ``max_lag`` (≥ 2: an intercept and a slope).
    exposure : float
        Exposure time of each frame, s, in [0, dt]; 0: no motion-blur correction.
    confidence : float
        Level of the intervals, in (0, 1).

    Returns
    -------
    StaticError
        Tracks without a pair at every fitted lag are left out.

    Raises
    ------
    ParameterError
        On an invalid argument.
    """
    dt = require_positive("dt", dt)
    max_lag = require_int("max_lag", max_lag, minimum=2)
    exposure = require_in_range("exposure", exposure, 0.0, dt)
    confidence = check_confidence(confidence)
    x = np.asarray(tracks, dtype=float)
    m, counts = msd(x, max_lag)
    keep = np.flatnonzero(np.all(counts > 0, axis=1))
    d = x.shape[-1]
    n = np.arange(1, max_lag + 1, dtype=float)
    # 1 / Var[MSD(n)] of pure diffusion (Qian et al.), up to a factor common to all lags
    w = counts[keep] / (n * (2 * n**2 + 1))
    design = np.column_stack([np.ones_like(n), n * dt])
    # weighted normal equations of every track at once: (XᵀWX) c = XᵀWy
    lhs = np.einsum("tl,la,lb->tab", w, design, design)
    rhs = np.einsum("tl,la,tl->ta", w, design, m[keep])
    coef = np.linalg.solve(lhs, rhs[..., None])[..., 0] if keep.size else np.zeros((0, 2))
    diffusion = coef[:, 1] / (2 * d)
    # blur makes the intercept 2d·(σ² − D·t_e/3) (Savin & Doyle): add the blur term back
    sigma2 = coef[:, 0] / (2 * d) + diffusion * exposure / 3
    points = np.isfinite(x[keep]).all(axis=-1).sum(axis=1)
    return StaticError(sigma2, diffusion, points, keep, max_lag, dt, exposure, confidence)


def static_error_difference(
    a: StaticError,
    b: StaticError,
    pairs: ArrayLike | None = None,
    *,
    quantity: str = "sigma2",
) -> PairedDifference:
    """Paired difference ``a − b`` of two detectors' per-track estimates on the same particles.

    The particles' motion is common to both detectors, so it cancels in the per-particle
    difference, and so does motion blur (the same ``D·t_e/3`` for both): what is left is the
    difference of their errors. Mean over the particles both fitted, Student-t interval over
    them (as :func:`static_error`).

    Parameters
    ----------
    a, b : StaticError
        The two estimates, same confidence.
    pairs : array_like of int, shape (n_tracks_a,), optional
        For each input track of ``a``, the index of the same particle's input track of ``b``
        (−1: none); default: the same index.
    quantity : str
        ``"sigma2"`` (L²) or ``"diffusion"`` (L²/s).

    Returns
    -------
    PairedDifference
        ``degenerate`` when every particle gives the same difference.

    Raises
    ------
    ParameterError
        On an unknown quantity or different confidences.
    """
    from magcarrier.sweep.summary import mean_ci

    require(quantity in ("sigma2", "diffusion"), "quantity", quantity, "'sigma2' or 'diffusion'")
    require(a.confidence == b.confidence, "b.confidence", b.confidence, f"{a.confidence}")
    va, vb = getattr(a, quantity), getattr(b, quantity)
    to_b = dict(zip(b.track_index.tolist(), range(b.n_tracks), strict=True))
    partner = a.track_index if pairs is None else np.asarray(pairs, dtype=int)[a.track_index]
    both = [(i, to_b[j]) for i, j in enumerate(partner.tolist()) if j in to_b]
    diff = np.array([va[i] - vb[j] for i, j in both])
    mean, lo, hi = mean_ci(diff, a.confidence)
    flat = diff.size > 1 and np.ptp(diff) <= 1e-12 * max(1.0, abs(mean))
    return PairedDifference(mean, lo, hi, int(diff.size), a.confidence, bool(flat))
