"""Fig 11: particle detection and tracking — rendered frames with ground truth, and real
brightfield frames nobody here drew.

Shape of :mod:`magcarrier.experiments`: :class:`Params` → :func:`run` → :class:`VisionResult`;
:func:`section`, :func:`tables`, :func:`figures`.

*Rendered frames* (:mod:`magcarrier.vision.render`, truth known): :func:`detection_errors`
measures centre and radius errors (and time) over seeded positions and noise levels, the
pixel size is calibrated from the particle (§3.2), and :func:`simulated_track` renders a
particle on a smooth curve at the camera's frame rate (timestamp jitter, dropped frames),
runs detector and tracker as the rig loop does (search window around the tracker's
prediction) and smooths the recorded detections offline.

*Real frames* (:func:`real_frames_study`): the trackpy-examples brightfield sequence in
``../shared/data/brightfield/`` (or any folder of frames): every particle of every frame
(:func:`magcarrier.vision.detect.detect_all`), one tracker per particle
(:meth:`magcarrier.vision.tracker.Tracker.update_many`, counting losses and switches),
radii against the nominal 2.12 µm at 0.15193 µm/px, and agreement with trackpy's
``locate_brightfield_ring`` as an independent reference. When the folder is absent the
study is skipped and the report says so.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.reporting.report import Row
from magcarrier.resources import source_root
from magcarrier.validation import require, require_in_range, require_int, require_positive
from magcarrier.vision.detect import Detection, DetectorParams, detect, detect_all, detect_stages
from magcarrier.vision.pixel_calibration import Calibration
from magcarrier.vision.render import RenderConfig, Renderer
from magcarrier.vision.tracker import SmoothedTrack, Tracker, TrackerParams, smooth

__all__ = [
    "MODERATE_NOISE",
    "NOTES",
    "RADIUS_TOLERANCE",
    "REAL_NOMINAL_RADIUS_PX",
    "DetectionErrors",
    "NoiseLevel",
    "Params",
    "RealFrames",
    "TrackRun",
    "VisionResult",
    "default_frames_dir",
    "detection_errors",
    "figures",
    "load_frames",
    "noise_summary",
    "radius_within",
    "real_frames_study",
    "run",
    "section",
    "simulated_track",
    "tables",
    "trackpy_ring_fit",
]

MODERATE_NOISE = 3.0
"""The default sensor noise σ, grey levels: the main detection-error sample."""

RADIUS_TOLERANCE = 0.02
"""Relative radius error counted as "within" (2 %)."""

NOTES = (
    "Synthetic frames (`magcarrier.vision.render`): {px_um:.1f} µm/px so the whole 3×3 mm ROI fits the "
    "{w}×{h} view ({fov_x:.2f}×{fov_y:.2f} mm; the particle spans {d_px:.1f} px), uneven illumination, "
    "{n_debris} debris specks smaller than the particle, meniscus shadows along the left and right borders, "
    "optical blur, sensor noise. The paper reports no detection accuracy or time; its LabVIEW chain is "
    "reproduced stage by stage (Fig 11 panels a–f) with a robust threshold and a sub-pixel refinement "
    "(|residual|-weighted centroid; the radius read off the radial profile at the edge that is the particle's "
    "for its appearance: a disk's blurred edge, a ring's or rim's outer edge, a defocused bead's halo — see "
    "`magcarrier.vision.detect.APPEARANCES`). The tracked run moves along a Lissajous curve across the ROI; "
    "the filter gains little over the detections because their error is dominated by slowly varying biases "
    "(the particle passing over debris), not by white noise."
)
"""Notes of the report section (formatted with the rendered frames' geometry)."""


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

    Returns
    -------
    list of NoiseLevel
    """
    return [
        NoiseLevel(s, e.rms_px, radius_within(e), float(e.found.mean())) for s, e in sweep.items()
    ]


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


# -- real brightfield frames -------------------------------------------------------------
REAL_PIXEL_SIZE = 0.15193e-6
"""Pixel size of the shared brightfield frames (trackpy-examples' notebook), m/px."""

REAL_DIAMETER = 2.12e-6
"""Nominal diameter of their particles, m."""

REAL_NOMINAL_RADIUS_PX = REAL_DIAMETER / 2.0 / REAL_PIXEL_SIZE
"""Nominal particle radius in those frames, px (≈ 6.98)."""

REAL_FPS = 7.0
"""Their frame rate (about 7 frames/s), 1/s."""


def default_frames_dir() -> Path | None:
    """``../shared/data/brightfield`` next to the repository (None outside a checkout)."""
    root = source_root()
    return None if root is None else root.parent / "shared" / "data" / "brightfield"


def load_frames(folder: str | Path | None, limit: int = 0) -> tuple[list[str], list[NDArray]]:
    """Grey frames (``*.png``, ``*.tif``, ``*.jpg``, sorted by name) of a folder.

    Parameters
    ----------
    folder : path or None
        The folder; ``None`` or a missing folder gives no frames.
    limit : int
        Most frames read (0: all).

    Returns
    -------
    names : list of str
    frames : list of ndarray of uint8 or uint16, shape (H, W)
    """
    import cv2

    if folder is None or not Path(folder).is_dir():
        return [], []
    files = sorted(
        f for f in Path(folder).iterdir() if f.suffix.lower() in (".png", ".tif", ".tiff", ".jpg")
    )
    if limit:
        files = files[:limit]
    frames = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH) for f in files]
    return [f.name for f in files], [im for im in frames if im is not None]


def trackpy_ring_fit(frame: NDArray, seeds_xy: NDArray, diameter: int = 15) -> NDArray[np.float64]:
    """trackpy's ``locate_brightfield_ring`` refinement from given starting points.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grey frame.
    seeds_xy : ndarray, shape (n, 2)
        Starting ``(column, row)`` of each particle, px.
    diameter : int
        trackpy's odd feature diameter, px (the trackpy-examples notebook: 15).

    Returns
    -------
    ndarray, shape (n, 3)
        ``(x, y, r)`` per seed, px, NaN where trackpy gave nothing.
    """
    import pandas as pd
    import trackpy

    out = np.full((len(seeds_xy), 3), np.nan)
    for i, (x, y) in enumerate(np.asarray(seeds_xy, dtype=float)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = trackpy.locate_brightfield_ring(
                frame, diameter, previous_coords=pd.DataFrame({"x": [x], "y": [y]}), processes=1
            )
        if len(f):
            out[i] = f["x"].iloc[0], f["y"].iloc[0], f["r"].iloc[0]
    return out


@dataclass(frozen=True)
class RealFrames:
    """The detector and tracker on a folder of real frames.

    Parameters
    ----------
    folder : str
        Where the frames came from ("" when none were found).
    names : list of str
        Frame file names.
    detections : list of ndarray, shape (n_k, 4)
        Per frame, every detection ``(x, y, radius, quality)``, px.
    tracks : ndarray, shape (n_tracks, n_frames, 2)
        Tracked centre of each particle acquired in the first frame, px (NaN: not held).
    radii : ndarray, shape (n_tracks, n_frames)
        Detected radius on each track, px.
    appearance : list of str
        Appearance of each first-frame detection.
    losses, switches : int
        Tracker losses and switches over all tracks.
    ambiguous : int
        Track-frames with more than one candidate inside the gate.
    reference : ndarray, shape (n_frames, n_tracks, 3) or None
        trackpy's ring fit ``(x, y, r)`` per track and frame, px (None: not run).
    first_frame : ndarray or None
        The first frame (for the figure).
    detect_ms : ndarray, shape (n_frames,)
        Wall time of :func:`detect_all` per frame, ms.
    message : str
        Why the study was skipped (empty when it ran).
    """

    folder: str
    names: list[str]
    detections: list[NDArray[np.float64]]
    tracks: NDArray[np.float64]
    radii: NDArray[np.float64]
    appearance: list[str]
    losses: int
    switches: int
    ambiguous: int
    reference: NDArray[np.float64] | None
    first_frame: NDArray | None
    detect_ms: NDArray[np.float64]
    message: str = ""

    @property
    def ran(self) -> bool:
        """Whether any frame was analysed."""
        return len(self.names) > 0

    @property
    def found_all(self) -> bool:
        """Whether every track has a detection in every frame."""
        return bool(self.ran and np.all(np.isfinite(self.tracks)))

    def centre_offsets(self) -> NDArray[np.float64]:
        """Distance of each tracked centre to trackpy's ring fit, px, shape (n_tracks·n_frames,)."""
        if self.reference is None:
            return np.zeros(0)
        ref = np.transpose(self.reference[..., :2], (1, 0, 2))
        d = np.linalg.norm(self.tracks - ref, axis=-1).ravel()
        return d[np.isfinite(d)]

    def radius_spread(self) -> NDArray[np.float64]:
        """Frame-to-frame relative spread (std / mean) of each track's radius."""
        return np.nanstd(self.radii, axis=1) / np.nanmean(self.radii, axis=1)


def _absent(folder: object, message: str) -> RealFrames:
    z = np.zeros((0, 0))
    return RealFrames(str(folder or ""), [], [], np.zeros((0, 0, 2)), z, [], 0, 0, 0, None, None,
                      np.zeros(0), message)  # fmt: skip


def real_frames_study(
    folder: str | Path | None,
    *,
    limit: int = 0,
    reference: bool = True,
    params: DetectorParams | None = None,
    fps: float = REAL_FPS,
    pixel_size: float = REAL_PIXEL_SIZE,
) -> RealFrames:
    """Detect and track every particle of a folder of real frames; compare with trackpy.

    Parameters
    ----------
    folder : path or None
        Folder of frames (None or missing: the study is skipped, ``message`` says why).
    limit : int
        Most frames used (0: all).
    reference : bool
        Run trackpy's ``locate_brightfield_ring`` (needs trackpy), started from our centres.
    params : DetectorParams, optional
        Detector settings (default: ``appearance="auto"``).
    fps : float
        Frame rate for the trackers' time stamps, 1/s.
    pixel_size : float
        m/px, to run the trackers in metres.

    Returns
    -------
    RealFrames
    """
    require_int("limit", limit, minimum=0)
    require_positive("fps", fps)
    require_positive("pixel_size", pixel_size)
    names, frames = load_frames(folder, limit)
    if not frames:
        return _absent(folder, f"no frames found in {folder} (folder absent or empty)")
    dets: list[list[Detection]] = []
    times = np.zeros(len(frames))
    for k, f in enumerate(frames):
        t0 = time.perf_counter()
        dets.append(detect_all(f, params))
        times[k] = (time.perf_counter() - t0) * 1e3
    first = dets[0]
    n_t, n_f = len(first), len(frames)
    # diffusing beads: steps of a few px per frame, no drift to speak of
    tp = TrackerParams(
        accel_std=2e-4,
        measurement_std=0.2 * pixel_size,
        max_misses=3,
        init_velocity_std=2.0 * pixel_size * fps,
    )
    trackers = [Tracker(tp, keep_history=False) for _ in range(n_t)]
    tracks = np.full((n_t, n_f, 2), np.nan)
    radii = np.full((n_t, n_f), np.nan)
    ambiguous = 0
    for k, ds in enumerate(dets):
        xy = np.array([[d.x, d.y] for d in ds]).reshape(-1, 2)
        for i, trk in enumerate(trackers):
            cand = xy * pixel_size
            if k == 0:
                cand = cand[i : i + 1]  # track i starts on detection i
            est, j = trk.update_many(k / fps, cand)
            ambiguous += int(est.in_gate > 1)
            if j is not None:
                jj = i if k == 0 else j
                tracks[i, k] = xy[jj]
                radii[i, k] = ds[jj].radius
    ref = None
    if reference:
        ref = np.full((n_f, n_t, 3), np.nan)
        for k, f in enumerate(frames):
            seeds = tracks[:, k]
            ok = np.all(np.isfinite(seeds), axis=1)
            if ok.any():
                ref[k, ok] = trackpy_ring_fit(f, seeds[ok])
    return RealFrames(
        str(folder), names, [np.array([[d.x, d.y, d.radius, d.quality] for d in ds]).reshape(-1, 4) for ds in dets],
        tracks, radii, [d.appearance for d in first], sum(t.losses for t in trackers),
        sum(t.switches for t in trackers), ambiguous, ref, frames[0], times,
    )  # fmt: skip


@dataclass(frozen=True)
class Params:
    """Inputs of the vision experiment.

    Parameters
    ----------
    n_frames : int
        Seeded positions per noise level (≥ 1).
    noise_levels : tuple of float
        Sensor noise σ, grey levels; must contain :data:`MODERATE_NOISE`.
    duration : float
        Length of the tracked run, s (> 0).
    seed : int
        Seed of scenes, positions and noise.
    frames_dir : str, optional
        Folder of real frames; default :func:`default_frames_dir`.
    real_limit : int
        Most real frames used (0: all).
    reference : bool
        Compare the real frames with trackpy's ring fit.
    quick : bool
        Small sizes (20 positions, one noise level, 2 s, 2 real frames) for tests.
    config : RenderConfig
        Frame appearance of the rendered frames.
    """

    n_frames: int = 400
    noise_levels: tuple[float, ...] = (1.5, 3.0, 6.0, 10.0)
    duration: float = 60.0
    seed: int = 0
    frames_dir: str | None = None
    real_limit: int = 0
    reference: bool = True
    quick: bool = False
    config: RenderConfig = field(default_factory=RenderConfig)

    def __post_init__(self) -> None:
        require_int("n_frames", self.n_frames, minimum=1)
        object.__setattr__(self, "noise_levels", tuple(float(v) for v in self.noise_levels))
        require(
            MODERATE_NOISE in self.noise_levels,
            "noise_levels",
            self.noise_levels,
            f"must contain {MODERATE_NOISE:g}",
        )
        require_positive("duration", self.duration)
        require_int("real_limit", self.real_limit, minimum=0)
        require(isinstance(self.config, RenderConfig), "config", self.config, "a RenderConfig")

    def effective(self) -> Params:
        """These parameters, shrunk when ``quick``."""
        if not self.quick:
            return self
        return dataclasses.replace(
            self,
            n_frames=min(self.n_frames, 20),
            noise_levels=(MODERATE_NOISE,),
            duration=min(self.duration, 2.0),
            real_limit=min(self.real_limit or 2, 2),
            quick=False,
        )


@dataclass(frozen=True)
class VisionResult:
    """Everything the ``06_vision`` notebook reports.

    Parameters
    ----------
    params : Params
        The (effective) inputs.
    config : RenderConfig
        Frame appearance at the moderate noise level.
    sweep : dict of float to DetectionErrors
        Detection errors per noise σ (grey levels).
    calibrated : Calibration
        Pixel size from the median detected radius and the 100 µm diameter.
    track : TrackRun
        The tracked run.
    duration : float
        Its length, s.
    stages : tuple
        ``(Detection | None, Stages)`` of one rendered frame (Fig 11).
    real : RealFrames
        The real-frames study (``real.ran`` False when the folder is absent).
    """

    params: Params
    config: RenderConfig
    sweep: dict[float, DetectionErrors]
    calibrated: Calibration
    track: TrackRun
    duration: float
    stages: tuple[Any, Any]
    real: RealFrames

    @property
    def main(self) -> DetectionErrors:
        """The detection errors at :data:`MODERATE_NOISE`."""
        return self.sweep[MODERATE_NOISE]


def run(params: Params | None = None) -> VisionResult:
    """Sweep the detector over noise levels, calibrate, track; then the real frames.

    Parameters
    ----------
    params : Params, optional
        Inputs (``params.quick`` shrinks them).

    Returns
    -------
    VisionResult

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """
    p = (params if params is not None else Params()).effective()
    config = p.config
    sweep = {
        s: detection_errors(dataclasses.replace(config, noise_std=s), p.n_frames, p.seed)
        for s in p.noise_levels
    }
    main = sweep[MODERATE_NOISE]
    cal_fit = Calibration.from_particle(
        float(np.median(main.radius_rel[main.found] + 1) * config.radius_px)
    )
    track = simulated_track(config, duration=p.duration, seed=p.seed)
    frame, _ = Renderer(config, p.seed).render(np.array([0.25e-3, 0.4e-3]), 0)
    stages = detect_stages(frame)
    folder = p.frames_dir if p.frames_dir is not None else default_frames_dir()
    reference = p.reference
    if reference:
        try:
            import trackpy  # noqa: F401
        except ImportError:
            reference = False
    real = real_frames_study(folder, limit=p.real_limit, reference=reference)
    return VisionResult(p, config, sweep, cal_fit, track, float(p.duration), stages, real)


def tables(res: VisionResult) -> dict[str, dict[str, NDArray]]:
    """CSV columns: detection errors at moderate noise, the noise sweep, the tracked run.

    Parameters
    ----------
    res : VisionResult

    Returns
    -------
    dict
        ``detection_errors`` (mm, px, %, ms), ``noise_sweep``, ``track`` (s, mm).
    """
    main, run_ = res.main, res.track
    levels = noise_summary(res.sweep)
    sm = run_.smoothed.position
    return {
        "detection_errors": {
            "x_true_mm": main.positions[:, 0] * 1e3,
            "y_true_mm": main.positions[:, 1] * 1e3,
            "err_col_px": main.errors_px[:, 0],
            "err_row_px": main.errors_px[:, 1],
            "radius_err_pct": main.radius_rel * 100,
            "detect_ms": main.times_s * 1e3,
        },
        "noise_sweep": {
            "noise_std_grey": np.array([v.noise_std for v in levels]),
            "rms_centre_px": np.array([v.rms_px for v in levels]),
            "radius_within_2pct": np.array([v.radius_within for v in levels]),
            "found": np.array([v.found for v in levels]),
        },
        "track": {
            "t_s": run_.t,
            "x_true_mm": run_.truth[:, 0] * 1e3,
            "y_true_mm": run_.truth[:, 1] * 1e3,
            "x_meas_mm": run_.measured[:, 0] * 1e3,
            "y_meas_mm": run_.measured[:, 1] * 1e3,
            "x_filt_mm": run_.filtered[:, 0] * 1e3,
            "y_filt_mm": run_.filtered[:, 1] * 1e3,
            "x_smooth_mm": sm[:, 0] * 1e3,
            "y_smooth_mm": sm[:, 1] * 1e3,
        },
    }


def section(res: VisionResult) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 11.

    Parameters
    ----------
    res : VisionResult

    Returns
    -------
    rows : list of Row
        The pipeline, centre RMS (px, µm), radius accuracy (%), calibrated pixel size
        (µm/px), detection and loop times (ms), track RMS (µm), accuracy per noise level.
    notes : str
        Markdown notes.
    """
    main, run_, cal = res.main, res.track, res.config.calibration
    det_ms = float(np.median(main.times_s) * 1e3)
    loop_ms = float(np.median(run_.times_s) * 1e3)
    within = radius_within(main) * 100
    rows = [
        Row("Fig 11", "pipeline", "ROI → grey → threshold → clean → circle → centroid (LabVIEW Vision Assistant)",
            "same stages in OpenCV + sub-pixel refinement", "",
            "robust median ± 6·MAD threshold on the background-normalised image (Otsu splits the background)"),
        Row("Fig 11", "centre RMS error, moderate noise (σ = 3 grey levels)", "not reported", main.rms_px, "px",
            f"{main.found.sum()}/{main.found.size} frames found; target ≤ 0.1 px"),
        Row("Fig 11", "centre RMS error, moderate noise", "not reported", main.rms_px * cal.pixel_size * 1e6, "µm",
            f"{cal.pixel_size * 1e6:.1f} µm/px"),
        Row("Fig 11", "frames with radius within 2 %", "not reported", within, "%",
            "misses: debris specks touching the particle"),
        Row("§3.2", "pixel size from the 100 µm particle", "calibrated, value not given", res.calibrated.pixel_size * 1e6,
            "µm/px", f"true {cal.pixel_size * 1e6:.2f} µm/px (whole 3×3 mm ROI in the 640×480 view)"),
        Row("§3.2", "detection time per 640×480 frame (median)", "within 33–40 ms (25–30 fps)", det_ms, "ms",
            "whole frame, no prediction; target ≤ 1 ms; timed in the notebook on a shared CPU, the benchmark is figures/bench/BENCH.md (vision)"),
        Row("§3.2", "detection + tracker per frame in the loop (median)", "—", loop_ms, "ms",
            "window around the tracker's prediction; target ≤ 1.5 ms; shared CPU, see the benchmark"),
        Row("tracking", "position RMS: detections / Kalman / RTS", "—",
            f"{run_.rms('measured') * 1e6:.2f} / {run_.rms('filtered') * 1e6:.2f} / {run_.rms('smoothed') * 1e6:.2f}", "µm",
            f"{res.duration:g} s at ~30 fps with jitter, {np.isnan(run_.measured[:, 0]).sum()} frames without detection"),
    ]  # fmt: skip
    for v in noise_summary(res.sweep):
        rows.append(Row("Fig 11", f"centre RMS error at noise σ = {v.noise_std:g}", "not reported", v.rms_px, "px",
                        f"radius within 2 %: {v.radius_within * 100:.0f} %, found {v.found * 100:.0f} %"))  # fmt: skip
    rows += _real_rows(res.real)
    c = res.config
    fov = cal.field_of_view
    notes = NOTES.format(px_um=cal.pixel_size * 1e6, w=cal.width, h=cal.height, fov_x=fov[0] * 1e3,
                         fov_y=fov[1] * 1e3, d_px=2 * c.radius_px, n_debris=c.n_debris)  # fmt: skip
    return rows, notes + " " + _real_notes(res.real)


def _real_rows(r: RealFrames) -> list[Row]:
    if not r.ran:
        return [
            Row(
                "real frames",
                "brightfield frames (trackpy-examples)",
                "—",
                "not run",
                "",
                r.message,
            )
        ]
    n_t, n_f = r.tracks.shape[:2]
    held = int(np.isfinite(r.tracks[..., 0]).sum())
    rad = r.radii[np.isfinite(r.radii)]
    rel = np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1
    rows = [
        Row("real frames", "particles tracked × frames", "—", f"{n_t} × {n_f}", "",
            f"held {held}/{n_t * n_f} track-frames; {r.losses} losses, {r.switches} switches, "
            f"{r.ambiguous} ambiguous; appearance {', '.join(sorted(set(r.appearance)))}"),
        Row("real frames", "radius (median, all track-frames)", f"nominal {REAL_NOMINAL_RADIUS_PX:.2f}",
            float(np.median(rad)), "px",
            f"{rel * 100:+.1f} % vs nominal; range {rad.min():.2f}–{rad.max():.2f} px; "
            f"frame-to-frame spread ≤ {np.nanmax(r.radius_spread()) * 100:.1f} % per particle"),
        Row("real frames", "detect_all per frame (median)", "—", float(np.median(r.detect_ms)), "ms",
            f"{r.first_frame.shape[1]}×{r.first_frame.shape[0]} frames, shared CPU"),
    ]  # fmt: skip
    off = r.centre_offsets()
    if off.size:
        ref_r = r.reference[..., 2]
        rows.append(Row("real frames", "centre vs trackpy locate_brightfield_ring (median)", "—",
                        float(np.median(off)), "px",
                        f"95th percentile {np.percentile(off, 95):.2f} px; trackpy ring radius median "
                        f"{np.nanmedian(ref_r):.2f} px (the dark ring, not the edge)"))  # fmt: skip
    return rows


def _real_notes(r: RealFrames) -> str:
    if not r.ran:
        return f"Real brightfield frames: not analysed — {r.message}."
    rad = r.radii[np.isfinite(r.radii)]
    return (
        f"Real brightfield frames ({len(r.names)} frames from {Path(r.folder).name}/, trackpy-examples): "
        f"the detector measures a defocused transparent bead's radius midway between the bright core's "
        f"zero crossing and the dark fringe's minimum (appearance 'halo'); its median radius is "
        f"{np.median(rad):.2f} px against the nominal {REAL_NOMINAL_RADIUS_PX:.2f} px "
        f"({(np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1) * 100:+.1f} %). "
        f"trackpy's ring fit measures the dark fringe itself"
        + (f" ({np.nanmedian(r.reference[..., 2]):.2f} px)." if r.reference is not None else ".")
    )


def figures(res: VisionResult) -> dict[str, Any]:
    """Fig 11 stages, detection errors, the tracked run; the real frames when present.

    Parameters
    ----------
    res : VisionResult

    Returns
    -------
    dict of str to Figure
        ``fig11_stages``, ``detection_errors``, ``track``; with real frames also
        ``real_detections``, ``real_tracks``, ``real_radii``.
    """
    from magcarrier.plotting import vision as pv

    main, run_ = res.main, res.track
    det, stages = res.stages
    out = {
        "fig11_stages": pv.plot_fig11_stages(stages, det),
        "detection_errors": pv.plot_detection_errors(
            main.errors_px[main.found], main.radius_rel[main.found], res.config.calibration.pixel_size
        ),
        "track": pv.plot_track(run_.t, run_.truth, run_.measured, run_.filtered, run_.smoothed.position),
    }  # fmt: skip
    r = res.real
    if r.ran:
        ref = None if r.reference is None else r.reference[0]
        out["real_detections"] = pv.plot_real_detections(r.first_frame, r.detections[0], ref)
        out["real_tracks"] = pv.plot_real_tracks(r.tracks, r.first_frame)
        ref_r = None if r.reference is None else r.reference[..., 2].ravel()
        out["real_radii"] = pv.plot_real_radii(r.radii.ravel(), REAL_NOMINAL_RADIUS_PX, ref_r)
    return out
