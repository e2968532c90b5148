"""Fig 11: particle detection and tracking — rendered frames with ground truth, and real
brightfield frames nobody here drew.

Shape of :mod:`magcarrier.experiments`: :class:`Params` → :func:`run` → :class:`VisionResult`,
and :func:`tables`; :mod:`magcarrier.reporting.sections.vision` presents the result.

*Rendered frames* (:mod:`magcarrier.vision.render`, truth known): the detector's centre and
radius errors (and time) over seeded positions at each noise level
(:func:`magcarrier.vision.accuracy.detection_errors`), the pixel size calibrated from the
particle (§3.2), and a particle tracked on a smooth curve at the camera's frame rate as the
rig loop does (:func:`magcarrier.vision.accuracy.simulated_track`).

*Real frames* (:func:`magcarrier.vision.real_frames.real_frames_study`): the
trackpy-examples brightfield sequence shipped in ``data/brightfield/`` (or any folder of
frames): every particle of every frame, one tracker per particle, radii against the nominal
2.12 µm at 0.15193 µm/px. Their static localisation error has no ground truth to compare
with, and a reference refined from our own centres would follow them; it is estimated from
the tracks' mean-squared-displacement intercept instead (:func:`real_static_errors`,
:func:`magcarrier.vision.accuracy.static_error`), for our detector and, side by side, for
trackpy's own ``locate`` + ``link`` on the same frames, with their paired difference per
particle. When the folder is absent or empty the study is skipped and the report says so.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis.statistics import PairedDifference
from magcarrier.validation import require, require_int, require_positive
from magcarrier.vision.accuracy import (
    MSD_MAX_LAG,
    DetectionErrors,
    StaticError,
    TrackRun,
    detection_errors,
    noise_summary,
    simulated_track,
    static_error,
    static_error_difference,
)
from magcarrier.vision.detect import detect_stages
from magcarrier.vision.pixel_calibration import Calibration
from magcarrier.vision.real_frames import (
    REAL_FPS,
    RealFrames,
    default_frames_dir,
    real_frames_study,
)
from magcarrier.vision.render import RenderConfig, Renderer

__all__ = [
    "MODERATE_NOISE",
    "REAL_MSD_LAGS",
    "Params",
    "RealStaticErrors",
    "VisionResult",
    "per_particle",
    "real_static_errors",
    "run",
    "tables",
]

MODERATE_NOISE = 3.0
"""The default sensor noise σ, grey levels: the main detection-error sample."""

REAL_MSD_LAGS = 2
"""Lags (1 … 2) of the real tracks' static-error fit: the intercept ``2·MSD(1) − MSD(2)``.

The shortest fit assumes the MSD linear between τ and 2τ only; a fit over more lags also
reads any bend of the MSD (diffusion hindered near the substrate, a bead caged or briefly
stuck: beads "diffusing in quasi-2-D on a substrate") as an intercept, and with 25 frames
the points beyond lag 2 add little. The longer fit is reported beside it
(:attr:`Params.check_lags`), with their per-particle difference."""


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
        Folder of real frames; default
        :func:`~magcarrier.vision.real_frames.default_frames_dir`.
    real_limit : int
        Most real frames used (0: all).
    reference : bool
        Run trackpy's own ``locate`` + ``link`` on the real frames beside ours.
    msd_lags : int
        The real tracks' MSD is fitted over lags 1 … ``msd_lags`` (≥ 2; :data:`REAL_MSD_LAGS`).
    check_lags : int
        The same fit over lags 1 … ``check_lags`` (≥ 2), reported beside it: how much the
        estimate depends on the lags fitted.
    quick : bool
        Small sizes (20 positions, one noise level, 2 s, 8 real frames) for tests.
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
    msd_lags: int = REAL_MSD_LAGS
    check_lags: int = MSD_MAX_LAG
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
        require_int("msd_lags", self.msd_lags, minimum=2)
        require_int("check_lags", self.check_lags, minimum=2)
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
            real_limit=min(self.real_limit or 8, 8),
            quick=False,
        )


@dataclass(frozen=True)
class RealStaticErrors:
    """The real tracks' static localisation error and diffusion, ours beside trackpy's.

    Parameters
    ----------
    ours : StaticError
        Our tracks (raw detections; the tracker only associates them), lags 1 … ``msd_lags``,
        px and px²/s.
    trackpy : StaticError or None
        trackpy's tracks, the same fit (None: trackpy not run).
    sigma2_diff, diffusion_diff : PairedDifference or None
        Ours − trackpy's σ² (px²) and D (px²/s), per particle both tracked.
    ours_check : StaticError
        Ours with lags 1 … ``check_lags``.
    trackpy_check : StaticError or None
        trackpy's with lags 1 … ``check_lags``.
    bend : PairedDifference
        Our σ² over lags 1 … ``check_lags`` minus over lags 1 … ``msd_lags``, per particle:
        resolved when the two fits disagree beyond their noise.
    """

    ours: StaticError
    trackpy: StaticError | None
    sigma2_diff: PairedDifference | None
    diffusion_diff: PairedDifference | None
    ours_check: StaticError
    trackpy_check: StaticError | None
    bend: PairedDifference


def real_static_errors(
    real: RealFrames,
    max_lag: int = REAL_MSD_LAGS,
    check_lags: int = MSD_MAX_LAG,
    fps: float = REAL_FPS,
) -> RealStaticErrors:
    """MSD-intercept static error of our real tracks and of trackpy's, and their difference.

    Parameters
    ----------
    real : RealFrames
        A study that ran.
    max_lag : int
        Fit lags 1 … ``max_lag`` (≥ 2).
    check_lags : int
        The second fit's lags 1 … ``check_lags`` (≥ 2).
    fps : float
        Frame rate, 1/s (σ² does not depend on it; D scales with it).

    Returns
    -------
    RealStaticErrors
    """
    dt = 1.0 / require_positive("fps", fps)
    ours = static_error(real.tracks, dt, max_lag=max_lag)
    check = static_error(real.tracks, dt, max_lag=check_lags)
    bend = static_error_difference(check, ours)
    if real.trackpy is None:
        return RealStaticErrors(ours, None, None, None, check, None, bend)
    theirs = static_error(real.trackpy, dt, max_lag=max_lag)
    return RealStaticErrors(
        ours,
        theirs,
        static_error_difference(ours, theirs, real.pairs),
        static_error_difference(ours, theirs, real.pairs, quantity="diffusion"),
        check,
        static_error(real.trackpy, dt, max_lag=check_lags),
        bend,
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
    static : RealStaticErrors or None
        Their static localisation error (None when no real frame was analysed).
    """

    params: Params
    config: RenderConfig
    sweep: dict[float, DetectionErrors]
    calibrated: Calibration
    track: TrackRun
    duration: float
    stages: tuple[Any, Any]
    real: RealFrames
    static: RealStaticErrors | None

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
    static = real_static_errors(real, p.msd_lags, p.check_lags) if real.ran else None
    return VisionResult(p, config, sweep, cal_fit, track, float(p.duration), stages, real, static)


def tables(res: VisionResult) -> dict[str, dict[str, NDArray]]:
    """CSV columns: detection errors at moderate noise, the noise sweep, the tracked run, and
    the real frames' per-particle static error.

    Parameters
    ----------
    res : VisionResult

    Returns
    -------
    dict
        ``detection_errors`` (mm, px, %, ms), ``noise_sweep``, ``track`` (s, mm); with real
        frames also ``real_static_error`` (one row per particle we tracked: ours and its
        trackpy partner's σ² per axis, px², and D, px²/s; NaN where not fitted).
    """
    main, run_ = res.main, res.track
    levels = noise_summary(res.sweep)
    sm = run_.smoothed.position
    out = {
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
    if res.static is not None:
        out["real_static_error"] = per_particle(res.static, res.real)
    return out


def _per_track(e: StaticError | None, n: int) -> tuple[NDArray, NDArray, NDArray]:
    """σ², D and points of tracks 0 … n − 1 (NaN, NaN, 0 where not fitted)."""
    s2, dd, pts = np.full(n + 1, np.nan), np.full(n + 1, np.nan), np.zeros(n + 1, dtype=int)
    if e is not None:
        s2[e.track_index], dd[e.track_index], pts[e.track_index] = e.sigma2, e.diffusion, e.points
    return s2, dd, pts  # index −1 (no partner): the NaN row at n


def per_particle(st: RealStaticErrors, real: RealFrames) -> dict[str, NDArray]:
    """Per particle we tracked: ours and its trackpy partner's σ², D and points.

    Parameters
    ----------
    st : RealStaticErrors
    real : RealFrames
        The study ``st`` was computed from.

    Returns
    -------
    dict of str to ndarray, shape (n_tracks,) each
        ``track``, ``points``, ``sigma2_px2``, ``D_px2_s``, ``trackpy_track`` (−1: no
        partner), ``trackpy_points``, ``trackpy_sigma2_px2``, ``trackpy_D_px2_s`` (NaN where
        not fitted).
    """
    n_t = real.tracks.shape[0]
    n_ref = 0 if real.trackpy is None else real.trackpy.shape[0]
    s2, dd, pts = _per_track(st.ours, n_t)
    t_s2, t_dd, t_pts = (a[real.pairs] for a in _per_track(st.trackpy, n_ref))
    return {
        "track": np.arange(n_t),
        "points": pts[:n_t],
        "sigma2_px2": s2[:n_t],
        "D_px2_s": dd[:n_t],
        "trackpy_track": real.pairs,
        "trackpy_points": t_pts,
        "trackpy_sigma2_px2": t_s2,
        "trackpy_D_px2_s": t_dd,
    }
