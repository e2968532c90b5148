"""Evaluating the detector and the tracker on rendered frames with ground truth.

:func:`detection_errors` measures centre and radius errors (and time) over
seeded positions in the region of interest; :func:`simulated_track` renders a
particle moving along a smooth curve across the ROI at the camera's frame rate
(with timestamp jitter and dropped frames), runs detector and tracker as the
rig loop does (search window around the tracker's prediction), and smooths the
recorded detections offline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.validation import require, require_in_range, require_int, require_positive
from magcarrier.vision.detect import DetectorParams, detect
from magcarrier.vision.render import RenderConfig, Renderer
from magcarrier.vision.tracker import SmoothedTrack, Tracker, TrackerParams, smooth

__all__ = ["DetectionErrors", "TrackRun", "detection_errors", "simulated_track"]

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
