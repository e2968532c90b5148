"""Report section of Fig 11: detection and tracking rows, notes and figures.

Presents :class:`magcarrier.experiments.vision.VisionResult`: the rendered frames'
accuracy and timing, the tracked run, and the real brightfield frames (or why they were
not analysed).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from magcarrier.analysis.statistics import PairedDifference
from magcarrier.experiments.vision import (
    REAL_MSD_LAGS,
    RealStaticErrors,
    VisionResult,
    per_particle,
)
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row
from magcarrier.vision.accuracy import (
    StaticError,
    msd,
    noise_summary,
    radius_within,
)
from magcarrier.vision.real_frames import (
    REAL_FPS,
    REAL_NOMINAL_RADIUS_PX,
    REAL_PIXEL_SIZE,
    RealFrames,
    default_frames_dir,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["NOTES", "figures", "section"]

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
    track_rms = " / ".join(f"{run_.rms(k) * 1e6:.2f}" for k in ("measured", "filtered", "smoothed"))
    rows = [
        Row("Fig 11", "pipeline", "ROI → grey → threshold → clean → circle → centroid (LabVIEW Vision Assistant)",
            "same stages in OpenCV + sub-pixel refinement", "",
            "robust median ± 6·MAD threshold on the background-normalised image (Otsu splits the background)"),
        Row("Fig 11", "centre RMS error, moderate noise (σ = 3 grey levels)", "not reported", main.rms_px, "px",
            f"{main.found.sum()}/{main.found.size} frames found; target ≤ 0.1 px", judge(None, main.rms_px)),
        Row("Fig 11", "centre RMS error, moderate noise", "not reported", main.rms_px * cal.pixel_size * 1e6, "µm",
            f"{cal.pixel_size * 1e6:.1f} µm/px", judge(None, main.rms_px * cal.pixel_size * 1e6)),
        Row("Fig 11", "frames with radius within 2 %", "not reported", within, "%",
            "misses: debris specks touching the particle", judge(None, within)),
        Row("§3.2", "pixel size from the 100 µm particle", "calibrated, value not given", res.calibrated.pixel_size * 1e6,
            "µm/px", f"true {cal.pixel_size * 1e6:.2f} µm/px (whole 3×3 mm ROI in the 640×480 view)",
            judge(None, res.calibrated.pixel_size * 1e6)),
        Row("§3.2", "detection time per 640×480 frame (median)", "within 33–40 ms (25–30 fps)", det_ms, "ms",
            "whole frame, no prediction; target ≤ 1 ms; timed in the notebook on a shared CPU, the benchmark is figures/bench/BENCH.md (vision)"),
        Row("§3.2", "detection + tracker per frame in the loop (median)", "—", loop_ms, "ms",
            "window around the tracker's prediction; target ≤ 1.5 ms; shared CPU, see the benchmark"),
        Row("tracking", "position RMS: detections / Kalman / RTS", "—",
            track_rms, "µm",
            f"{res.duration:g} s at ~30 fps with jitter, {np.isnan(run_.measured[:, 0]).sum()} frames without detection",
            judge(None, track_rms)),
    ]  # fmt: skip
    for v in noise_summary(res.sweep):
        rows.append(Row("Fig 11", f"centre RMS error at noise σ = {v.noise_std:g}", "not reported", v.rms_px, "px",
                        f"radius within 2 %: {v.radius_within * 100:.0f} %, found {v.found * 100:.0f} %",
                        judge(None, v.rms_px)))  # fmt: skip
    rows += _real_rows(res.real, res.static)
    c = res.config
    fov = cal.field_of_view
    notes = NOTES.format(px_um=cal.pixel_size * 1e6, w=cal.width, h=cal.height, fov_x=fov[0] * 1e3,
                         fov_y=fov[1] * 1e3, d_px=2 * c.radius_px, n_debris=c.n_debris)  # fmt: skip
    return rows, notes + " " + _real_notes(res.real, res.static)


_REAL = "hardware dataset"
"""Evidence of the real brightfield frames' rows: frames recorded on a real microscope,
not rendered — but not on our rig (trackpy-examples); the paper reports no accuracy, so
they are beyond it."""


def _source(r: RealFrames) -> str:
    """Where the real frames came from, as the report names it."""
    shipped = Path(r.folder).resolve() == default_frames_dir().resolve()
    return "trackpy-examples" if shipped else f"{Path(r.folder).name}/"


def _real_claim(value: object, r: RealFrames) -> Claim:
    c = judge(None, value, evidence=_REAL)
    return dataclasses.replace(c, basis=f"{c.basis}; real frames ({_source(r)}), not our rig")


def _real_rows(r: RealFrames, st: RealStaticErrors | None) -> list[Row]:
    if not r.ran:
        return [
            Row(
                "real frames",
                "brightfield frames",
                "—",
                "not run",
                "",
                r.message,
            )
        ]
    n_t, n_f = r.tracks.shape[:2]
    if n_t == 0:  # nothing to track: the first frame held no particle the detector accepts
        found = sum(len(d) for d in r.detections)
        return [
            Row("real frames", "particles tracked × frames", "—", f"0 × {n_f}", "",
                f"no particle found in the first frame ({found} detections in all {n_f} frames); "
                "tracks start from the first frame's particles",
                _real_claim("none found", r)),
        ]  # fmt: skip
    held = int(np.isfinite(r.tracks[..., 0]).sum())
    rad = r.radii[np.isfinite(r.radii)]
    rel = np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1
    ref = ""
    if r.trackpy is not None:
        n_paired = int((r.pairs >= 0).sum())
        ref = f"; trackpy locate + link: {r.trackpy.shape[0]} tracks, {n_paired} paired with ours"
    tp_ms = f"; trackpy locate {np.median(r.trackpy_ms):.0f} ms" if r.trackpy_ms.size else ""
    rows = [
        Row("real frames", "particles tracked × frames", "—", f"{n_t} × {n_f}", "",
            f"held {held}/{n_t * n_f} track-frames; {r.losses} losses, {r.switches} switches, "
            f"{r.ambiguous} ambiguous; appearance {', '.join(sorted(set(r.appearance)))}{ref}"),
        Row("real frames", "radius (median, all track-frames)", f"nominal {REAL_NOMINAL_RADIUS_PX:.2f}",
            float(np.median(rad)), "px",
            f"{rel * 100:+.1f} % vs nominal; range {rad.min():.2f}–{rad.max():.2f} px; "
            f"frame-to-frame spread ≤ {np.nanmax(r.radius_spread()) * 100:.1f} % per particle",
            _real_claim(float(np.median(rad)), r)),
        Row("real frames", "detect_all per frame (median)", "—", float(np.median(r.detect_ms)), "ms",
            f"{r.first_frame.shape[1]}×{r.first_frame.shape[0]} frames, shared CPU{tp_ms}"),
    ]  # fmt: skip
    return rows + _static_rows(r, st)


_NM = REAL_PIXEL_SIZE * 1e9
"""nm per px of the real frames."""

_UM2 = (REAL_PIXEL_SIZE * 1e6) ** 2
"""µm² per px² of the real frames."""


def _interval(v: tuple[float, float, float], f: str = "+.4f") -> str:
    return f"{v[0]:{f}} [{v[1]:{f}}, {v[2]:{f}}]"


def _sigma_rows(who: str, e: StaticError, r: RealFrames) -> list[Row]:
    """σ per axis (px, nm) and D (µm²/s) of one detector's tracks."""
    est, lo, hi = e.sigma()
    lags = f"MSD intercept, lags 1–{e.max_lag}"
    basis = f"{e.n_tracks} tracks, {e.n_points} points; σ² = {_interval(e.sigma2_interval())} px² per axis"
    if e.resolved:
        q, v = f"static error σ per axis, {who} ({lags})", est
        why = f"95 % interval [{lo:.3f}, {hi:.3f}] px; {basis}"
    else:
        q, v = f"static error σ per axis, {who} ({lags}): one-sided 95 % upper bound", hi
        why = f"the interval of σ² holds 0, so only a bound; {basis}"
    d = tuple(x * _UM2 for x in e.diffusion_interval())
    return [
        Row("real frames", q, "not reported", v, "px", why, _real_claim(v, r)),
        Row("real frames", q.replace("static error σ", "static error σ in nm"), "not reported", v * _NM,
            "nm", f"{REAL_PIXEL_SIZE * 1e6:.5f} µm/px", _real_claim(v * _NM, r)),
        Row("real frames", f"diffusion coefficient D, {who} ({lags})", "—", d[0], "µm²/s",
            f"95 % interval [{d[1]:.4f}, {d[2]:.4f}] µm²/s over {e.n_tracks} tracks; "
            f"frame rate ≈ {REAL_FPS:g} /s (D scales with it, σ does not)", _real_claim(d[0], r)),
    ]  # fmt: skip


def _verdict(d: PairedDifference, lower: str, higher: str, same: str) -> str:
    return {-1: lower, 1: higher, 0: same}[d.sign]


def _static_rows(r: RealFrames, st: RealStaticErrors | None) -> list[Row]:
    if st is None or st.ours.n_tracks < 2:
        lags = REAL_MSD_LAGS if st is None else st.ours.max_lag
        return [Row("real frames", "static error σ (MSD intercept)", "not reported", "not run", "",
                    f"needs ≥ 2 tracks with a pair at every lag 1–{lags}; {r.tracks.shape[1]} frames",
                    _real_claim("not run", r))]  # fmt: skip
    rows = _sigma_rows("ours", st.ours, r)
    if st.trackpy is None or st.sigma2_diff is None or st.sigma2_diff.n < 2:
        return rows
    rows += _sigma_rows("trackpy locate", st.trackpy, r)
    ds, dd = st.sigma2_diff, st.diffusion_diff
    dd_um = tuple(x * _UM2 for x in (dd.mean, dd.lo, dd.hi))
    dist = np.linalg.norm(r.offsets(), axis=-1)
    dist = dist[np.isfinite(dist)]
    rows += [
        Row("real frames", "σ² per axis, ours − trackpy locate (paired per particle)", "not reported",
            ds.mean, "px²", f"95 % interval [{ds.lo:+.4f}, {ds.hi:+.4f}] px² over {ds.n} particles: "
            + _verdict(ds, "ours lower", "ours higher", "not resolved (holds 0)"), _real_claim(ds.mean, r)),
        Row("real frames", "D, ours − trackpy locate (paired per particle)", "—", dd_um[0], "µm²/s",
            f"95 % interval [{dd_um[1]:+.4f}, {dd_um[2]:+.4f}] µm²/s: "
            + _verdict(dd, "ours lower", "ours higher", "agree (holds 0)"), _real_claim(dd_um[0], r)),
        Row("real frames", "centre distance to trackpy locate (median, paired tracks)", "—",
            float(np.median(dist)), "px", f"95th percentile {np.percentile(dist, 95):.2f} px over "
            f"{dist.size} track-frames; mostly a constant offset, which the MSD does not see", _real_claim(float(np.median(dist)), r)),
    ]  # fmt: skip
    return rows


def _fit_words(lags: int) -> str:
    if lags == 2:
        return "its intercept is 2·MSD(1) − MSD(2) (lags 1–2: the MSD need be linear between them only)"
    return f"it is fitted over lags 1–{lags} (weighted least squares, lag 1 weighing most)"


def _static_notes(r: RealFrames, st: RealStaticErrors | None) -> str:
    if st is None or st.ours.n_tracks < 2:
        return ""
    o, c = st.ours, st.ours_check
    txt = (
        f"Their static localisation error has no ground truth, and a reference refined from our own "
        f"centres would follow them; it is read off the tracks instead: a bead diffusing with "
        f"coefficient D, seen with a random centre error σ per axis, has MSD(τ) = 4Dτ + 4σ². Per "
        f"track, {_fit_words(o.max_lag)}; σ² and D are the means over the {o.n_tracks} tracks, with "
        f"95 % Student-t intervals over them. Ours: σ² = {_interval(o.sigma2_interval())} px² per axis"
    )
    if st.trackpy is None or st.sigma2_diff is None or st.sigma2_diff.n < 2:
        return txt + "; trackpy was not run."
    t, ds, dd, b = st.trackpy, st.sigma2_diff, st.diffusion_diff, st.bend
    d_o, d_t = (tuple(x * _UM2 for x in e.diffusion_interval()) for e in (o, t))
    off = r.offsets()
    centred = off - np.nanmean(off, axis=1, keepdims=True)  # each particle's own mean offset out
    s2 = float(np.nanmean(np.nanvar(centred, axis=1, ddof=1)))
    mean_off = np.nanmean(off, axis=(0, 1))
    blur = float(np.mean([o.diffusion_interval()[0], t.diffusion_interval()[0]])) * 1e-3 / 3
    return txt + (
        f"; trackpy's own locate + link on the same frames (nothing of ours as a seed): "
        f"σ² = {_interval(t.sigma2_interval())} px². Per particle, ours − trackpy's σ² = "
        f"{_interval((ds.mean, ds.lo, ds.hi))} px²: "
        + _verdict(ds, "ours is lower.", "ours is higher.",
                   f"the interval holds 0, so neither is resolved lower with {ds.n} particles × "
                   f"{r.tracks.shape[1]} frames.")
        + f" D, a consistency check: ours {_interval(d_o, '.4f')} µm²/s, trackpy's "
        f"{_interval(d_t, '.4f')} µm²/s; paired, "
        + _verdict(dd, "ours is lower", "ours is higher", "they agree (the interval of the difference holds 0)")
        + f". Fitted over lags 1–{c.max_lag} instead, σ² = {_interval(c.sigma2_interval())} px² (ours), "
        f"{_interval(st.trackpy_check.sigma2_interval())} px² (trackpy's); per particle, that fit "
        f"minus the first is {_interval((b.mean, b.lo, b.hi))} px² for ours: "
        + _verdict(b, "lower beyond its noise (the MSD bends upwards over those lags).",
                   "higher beyond its noise: the MSD bends over those lags, and the longer fit "
                   "reads the bend as error.",
                   "the two fits agree within their noise.")
        + f" The frames' exposure time is not recorded: motion blur over an exposure t_e lowers the "
        f"intercept by 4D·t_e/3 (Savin & Doyle 2005), so the true σ² is higher than the fit's by "
        f"D·t_e/3 = {blur:.4f} px² per ms of exposure, the same for both detectors (it cancels in "
        f"their difference). A constant offset of the centres cancels in every displacement, so "
        f"the MSD sees the random error only: ours and trackpy's centres differ by a mean "
        f"({mean_off[0]:+.2f}, {mean_off[1]:+.2f}) px (x, y), and their frame-to-frame difference "
        f"scatters by {np.sqrt(s2):.3f} px per axis, so σ²(ours) + σ²(trackpy) ≥ {s2:.4f} px² unless "
        f"their errors are anti-correlated: at least one of the two has σ ≥ {np.sqrt(s2 / 2):.3f} px."
    )  # fmt: skip


def _real_notes(r: RealFrames, st: RealStaticErrors | None) -> str:
    if not r.ran:
        return f"Real brightfield frames: not analysed — {r.message}."
    if r.tracks.shape[0] == 0:
        return (f"Real frames ({len(r.names)} frames from {Path(r.folder).name}/): the detector "
                "found no particle in the first frame, so nothing was tracked.")  # fmt: skip
    rad = r.radii[np.isfinite(r.radii)]
    return (
        f"Real brightfield frames ({len(r.names)} frames from {Path(r.folder).name}/, {_source(r)}): "
        f"the detector measures a defocused transparent bead's radius midway between the bright core's "
        f"zero crossing and the dark fringe's minimum (appearance 'halo'); its median radius is "
        f"{np.median(rad):.2f} px against the nominal {REAL_NOMINAL_RADIUS_PX:.2f} px "
        f"({(np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1) * 100:+.1f} %). " + _static_notes(r, st)
    ).rstrip()


def figures(res: VisionResult) -> dict[str, Figure]:
    """Fig 11 stages, detection errors, the tracked run; the real frames when present.

    Parameters
    ----------
    res : VisionResult

    Returns
    -------
    dict of str to Figure
        ``fig11_stages``, ``detection_errors``, ``track``; with real frames also
        ``real_detections``, ``real_tracks``, ``real_radii`` and, when the MSD was fitted,
        ``real_msd``.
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
        ref = None if r.trackpy is None else r.trackpy[:, 0]
        out["real_detections"] = pv.plot_real_detections(r.first_frame, r.detections[0], ref)
        out["real_tracks"] = pv.plot_real_tracks(r.tracks, r.first_frame)
        out["real_radii"] = pv.plot_real_radii(r.radii.ravel(), REAL_NOMINAL_RADIUS_PX)
    st = res.static
    if st is not None and st.ours.n_tracks >= 2:
        shown = {"ours": (r.tracks, st.ours)}
        if st.trackpy is not None:
            shown["trackpy locate"] = (r.trackpy, st.trackpy)
        n_lag = min(2 * st.ours.max_lag, r.tracks.shape[1] - 1)
        per = per_particle(st, r)
        out["real_msd"] = pv.plot_real_msd(
            np.arange(1, n_lag + 1) / REAL_FPS,
            {k: msd(tr, n_lag)[0] for k, (tr, _) in shown.items()},
            {k: (e.sigma2_interval()[0], e.diffusion_interval()[0]) for k, (_, e) in shown.items()},
            st.ours.max_lag,
            {"ours": per["sigma2_px2"], "trackpy locate": per["trackpy_sigma2_px2"]},
            {k: e.sigma2_interval() for k, (_, e) in shown.items()},
        )
    return out
