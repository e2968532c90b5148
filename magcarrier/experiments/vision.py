"""Fig 11: particle detection and tracking on synthetic frames — computation, tables, report rows.

:func:`run` sweeps the detector over seeded positions and noise levels
(:func:`magcarrier.experiments.vision_eval.detection_errors`), calibrates the pixel size
from the particle (§3.2) and runs the tracked track
(:func:`magcarrier.experiments.vision_eval.simulated_track`); :func:`tables` gives the CSV
columns and :func:`section` the report rows and notes of the ``06_vision`` notebook.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.experiments.vision_eval import (
    DetectionErrors,
    TrackRun,
    detection_errors,
    simulated_track,
)
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int, require_positive
from magcarrier.vision.pixel_calibration import Calibration
from magcarrier.vision.render import RenderConfig

__all__ = [
    "MODERATE_NOISE",
    "NOTES",
    "RADIUS_TOLERANCE",
    "NoiseLevel",
    "VisionResult",
    "noise_summary",
    "radius_within",
    "run",
    "section",
    "tables",
]

MODERATE_NOISE = 3.0
"""The default sensor noise σ, grey levels: the main detection-error sample."""

RADIUS_TOLERANCE = 0.02
"""Relative radius error counted as "within" (2 %)."""

NOTES = (
    "Synthetic frames (`magcarrier.vision.render`): 7.0 µm/px so the whole 3×3 mm ROI fits the 640×480 view "
    "(4.48×3.36 mm; the 100 µm particle spans 14.3 px), uneven illumination, 25 debris specks smaller than the "
    "particle, meniscus shadows along the left and right borders, optical blur, sensor noise. The paper reports no "
    "detection accuracy or time; its LabVIEW chain is reproduced stage by stage (Fig 11 panels a–f) with a robust "
    "threshold and a sub-pixel refinement (|residual|-weighted centroid; radius from a least-squares fit of the "
    "radial profile with a blurred disk, or a disk with a rim). The tracked run moves at 30–140 µm/s (the paper's "
    "44–58 µm/s in between); the filter gains little over the detections because their error is dominated by "
    "slowly varying biases (the particle passing over debris), not by white noise."
)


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


@dataclass(frozen=True)
class VisionResult:
    """Everything the ``06_vision`` notebook reports.

    Parameters
    ----------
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
    """

    config: RenderConfig
    sweep: dict[float, DetectionErrors]
    calibrated: Calibration
    track: TrackRun
    duration: float

    @property
    def main(self) -> DetectionErrors:
        """The detection errors at :data:`MODERATE_NOISE`."""
        return self.sweep[MODERATE_NOISE]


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


def run(
    config: RenderConfig | None = None,
    *,
    n_frames: int = 400,
    noise_levels: Sequence[float] = (1.5, 3.0, 6.0, 10.0),
    duration: float = 60.0,
    seed: int = 0,
) -> VisionResult:
    """Sweep the detector over noise levels, calibrate from the particle, run the tracker.

    Parameters
    ----------
    config : RenderConfig, optional
        Default ``RenderConfig()``; its ``noise_std`` is replaced per level.
    n_frames : int
        Seeded positions per noise level (≥ 1).
    noise_levels : sequence of float
        Sensor noise σ, grey levels; must contain :data:`MODERATE_NOISE`.
    duration : float
        Length of the tracked run, s (> 0).
    seed : int
        Seed of scenes, positions and noise.

    Returns
    -------
    VisionResult

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """
    require_int("n_frames", n_frames, minimum=1)
    require(
        MODERATE_NOISE in noise_levels,
        "noise_levels",
        tuple(noise_levels),
        f"must contain {MODERATE_NOISE:g}",
    )
    require_positive("duration", duration)
    config = RenderConfig() if config is None else config
    sweep = {
        s: detection_errors(dataclasses.replace(config, noise_std=s), n_frames, seed)
        for s in noise_levels
    }
    main = sweep[MODERATE_NOISE]
    cal_fit = Calibration.from_particle(
        float(np.median(main.radius_rel[main.found] + 1) * config.radius_px)
    )
    track = simulated_track(config, duration=duration, seed=seed)
    return VisionResult(config, sweep, cal_fit, track, float(duration))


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
    return rows, NOTES
