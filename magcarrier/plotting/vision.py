"""Vision figures: Fig 11 stages, detection-error histograms, raw vs filtered track, and
the real brightfield frames (detections, tracks, radii, mean squared displacement).

Inputs are pixels (images, detector output) or SI metres; axes show px, µm or mm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from magcarrier.vision.detect import Detection, Stages

__all__ = [
    "draw_detections",
    "plot_detection_errors",
    "plot_fig11_stages",
    "plot_real_detections",
    "plot_real_msd",
    "plot_real_radii",
    "plot_real_tracks",
    "plot_track",
]


def _show(ax, img, title: str, shape: tuple[int, int], offset: tuple[int, int]) -> None:
    h, w = shape
    x0, y0 = offset
    extent = (x0 - 0.5, x0 + w - 0.5, y0 + h - 0.5, y0 - 0.5)
    if img.ndim == 3:
        ax.imshow(img[..., ::-1], extent=extent, interpolation="nearest")  # BGR → RGB
    else:
        ax.imshow(img, cmap="gray", extent=extent, interpolation="nearest", vmin=0, vmax=255)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_fig11_stages(stages: Stages, detection: Detection | None, zoom_px: float = 30.0) -> Figure:
    """Fig 11: the detector's stages on one frame.

    Parameters
    ----------
    stages : Stages
        From :func:`magcarrier.vision.detect_stages`.
    detection : Detection or None
        The detected particle (circle and centre drawn when given).
    zoom_px : float
        Half-size of the zoomed panels, px.

    Returns
    -------
    Figure
        Six panels: colour, greyscale, background-normalised residual, binary,
        cleaned, and a zoom on the detected circle and centre.
    """
    shape = stages.grey.shape
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.2), layout="constrained")
    off = stages.offset
    _show(axes[0, 0], stages.colour, "(a) colour frame (BGR)", shape, off)
    _show(axes[0, 1], stages.grey, "(b) greyscale", shape, off)
    _show(axes[0, 2], stages.residual, "(c) grey − background (128 = 0)", shape, off)
    _show(axes[1, 0], stages.binary, "(d) binary (robust threshold)", shape, off)
    _show(axes[1, 1], stages.cleaned, "(e) cleaned: debris, shadows removed", shape, off)
    ax = axes[1, 2]
    _show(ax, stages.colour, "(f) circle and sub-pixel centre", shape, off)
    if detection is not None:
        for a in axes.flat[:5]:
            a.add_patch(
                Circle(
                    (detection.x, detection.y),
                    3 * detection.radius,
                    fill=False,
                    ec="tab:orange",
                    lw=0.8,
                    ls="--",
                )
            )
        ax.add_patch(
            Circle((detection.x, detection.y), detection.radius, fill=False, ec="tab:cyan", lw=1.2)
        )
        ax.plot(detection.x, detection.y, "+", color="tab:cyan", ms=10, mew=1.2)
        ax.set_xlim(detection.x - zoom_px, detection.x + zoom_px)
        ax.set_ylim(detection.y + zoom_px, detection.y - zoom_px)
        ax.set_title(
            f"(f) centre ({detection.x:.2f}, {detection.y:.2f}) px, r = {detection.radius:.2f} px",
            fontsize=9,
        )
    return fig


def plot_detection_errors(
    errors_px: ArrayLike, radius_rel_error: ArrayLike, pixel_size: float
) -> Figure:
    """Histograms of the detector's centre and radius errors.

    Parameters
    ----------
    errors_px : array_like, shape (n, 2)
        Detected minus true centre (column, row), px.
    radius_rel_error : array_like, shape (n,)
        Detected / true radius − 1.
    pixel_size : float
        m/px, for the µm axis labels.

    Returns
    -------
    Figure
    """
    e = np.asarray(errors_px, dtype=float)
    r = np.asarray(radius_rel_error, dtype=float)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), layout="constrained")
    lim = max(0.05, float(np.nanpercentile(np.abs(e), 99.5)))
    bins = np.linspace(-lim, lim, 41)
    for ax, k, name in ((axes[0], 0, "column (x)"), (axes[1], 1, "row (y)")):
        ax.hist(e[:, k], bins=bins, color="tab:blue", alpha=0.8)
        rms = float(np.sqrt(np.mean(e[:, k] ** 2)))
        ax.set_xlabel(f"centre error, {name} [px]")
        ax.set_title(f"RMS {rms:.3f} px = {rms * pixel_size * 1e6:.2f} µm", fontsize=9)
    axes[0].set_ylabel("frames")
    axes[2].hist(r * 100, bins=41, color="tab:green", alpha=0.8)
    axes[2].set_xlabel("radius error [%]")
    axes[2].set_title(f"within 2 %: {np.mean(np.abs(r) <= 0.02) * 100:.1f} % of frames", fontsize=9)
    return fig


def plot_track(
    t: ArrayLike,
    truth: ArrayLike,
    measured: ArrayLike,
    filtered: ArrayLike,
    smoothed: ArrayLike | None = None,
) -> Figure:
    """Raw detections vs Kalman-filtered (and RTS-smoothed) track.

    Parameters
    ----------
    t : array_like, shape (n,)
        Frame times, s.
    truth, measured, filtered : array_like, shape (n, 2)
        True, detected (NaN rows: no detection) and filtered positions, m.
    smoothed : array_like, shape (n, 2), optional
        RTS-smoothed positions, m.

    Returns
    -------
    Figure
        Left: the paths in the water plane (mm). Right: position error vs time (µm).
    """
    tt = np.asarray(t, dtype=float)
    tr, me, fi = (np.asarray(a, dtype=float) for a in (truth, measured, filtered))
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    a0.plot(tr[:, 0] * 1e3, tr[:, 1] * 1e3, "k-", lw=2.5, alpha=0.3, label="truth")
    a0.plot(me[:, 0] * 1e3, me[:, 1] * 1e3, ".", ms=2, color="tab:red", label="detections")
    a0.plot(fi[:, 0] * 1e3, fi[:, 1] * 1e3, "-", lw=0.8, color="tab:blue", label="Kalman filter")
    a0.set_xlabel("x [mm]")
    a0.set_ylabel("y [mm]")
    a0.set_aspect("equal")
    a0.legend(fontsize=8)

    def err(a: np.ndarray) -> np.ndarray:
        return np.linalg.norm(a - tr, axis=1) * 1e6

    a1.plot(tt, err(me), ".", ms=2, color="tab:red", label="detections")
    a1.plot(tt, err(fi), "-", lw=0.8, color="tab:blue", label="Kalman filter")
    if smoothed is not None:
        a1.plot(
            tt,
            err(np.asarray(smoothed, dtype=float)),
            "-",
            lw=0.8,
            color="tab:green",
            label="RTS smoother",
        )
    miss = np.isnan(me[:, 0])
    if miss.any():
        floor = 0.5 * float(np.nanmin(err(fi))) if np.isfinite(err(fi)).any() else 0.01
        a1.plot(tt[miss], np.full(miss.sum(), floor), "|", color="k", ms=8, label="no detection")
    a1.set_yscale("log")
    a1.set_xlabel("t [s]")
    a1.set_ylabel("position error [µm]")
    a1.legend(fontsize=8)
    return fig


def draw_detections(ax, detections: ArrayLike, reference: ArrayLike | None = None) -> None:
    """Circles and centres of detections (and a reference's centres) on an image Axes.

    Parameters
    ----------
    ax : Axes
        Showing the frame in pixel coordinates.
    detections : array_like, shape (n, >= 3)
        ``(x, y, radius, ...)``, px.
    reference : array_like, shape (m, >= 2), optional
        Reference centres ``(x, y, ...)``, px (drawn as crosses).
    """
    d = np.asarray(detections, dtype=float)
    d = d.reshape(-1, d.shape[-1]) if d.size else np.zeros((0, 3))
    for x, y, r in d[:, :3]:
        ax.add_patch(Circle((x, y), r, fill=False, ec="tab:cyan", lw=1.0))
    ax.plot(d[:, 0], d[:, 1], "+", color="tab:cyan", ms=6, label="ours (detect_all)")
    if reference is not None:
        ref = np.asarray(reference, dtype=float).reshape(-1, np.shape(reference)[-1])
        ax.plot(ref[:, 0], ref[:, 1], "x", color="tab:orange", ms=6, label="trackpy locate")


def plot_real_detections(
    frame: ArrayLike, detections: ArrayLike, reference: ArrayLike | None = None
) -> Figure:
    """A real frame with every detection (radius circle, centre) and trackpy's centres.

    Parameters
    ----------
    frame : array_like, shape (H, W)
        Grey frame.
    detections : array_like, shape (n, >= 3)
        ``(x, y, radius, ...)``, px.
    reference : array_like, shape (m, >= 2), optional
        A reference's centres (trackpy's ``locate``), px.

    Returns
    -------
    Figure
        Left: the whole frame; right: a zoom on the first detection.
    """
    img = np.asarray(frame)
    d = np.asarray(detections, dtype=float)
    d = d.reshape(-1, d.shape[-1]) if d.size else np.zeros((0, 3))
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 5.4), layout="constrained")
    for ax in (a0, a1):
        ax.imshow(img, cmap="gray", interpolation="nearest")
        draw_detections(ax, d, reference)
        ax.set_xlabel("column [px]")
    a0.set_ylabel("row [px]")
    a0.set_title(f"{len(d)} detections", fontsize=9)
    a0.legend(fontsize=8, loc="lower right")
    if len(d):
        x, y, r = d[0, :3]
        a1.set_xlim(x - 3 * r, x + 3 * r)
        a1.set_ylim(y + 3 * r, y - 3 * r)
        a1.set_title(f"zoom: ({x:.2f}, {y:.2f}) px, r = {r:.2f} px", fontsize=9)
    return fig


def plot_real_tracks(tracks: ArrayLike, frame: ArrayLike | None = None) -> Figure:
    """The tracked particles over the sequence, on the first frame.

    Parameters
    ----------
    tracks : array_like, shape (n_tracks, n_frames, 2)
        Tracked centres, px (NaN: not held).
    frame : array_like, shape (H, W), optional
        Background image.

    Returns
    -------
    Figure
        Left: the paths on the frame; middle: each path relative to its start, px;
        right: each track's distance from its start, px.
    """
    tr = np.asarray(tracks, dtype=float)
    fig, (a0, am, a1) = plt.subplots(1, 3, figsize=(14, 4.8), layout="constrained")
    if frame is not None:
        a0.imshow(np.asarray(frame), cmap="gray", interpolation="nearest")
    for i, t in enumerate(tr):
        a0.plot(t[:, 0], t[:, 1], "-", lw=1.2, label=f"track {i}")
        rel = t - t[0]
        am.plot(rel[:, 0], rel[:, 1], ".-", lw=0.8, ms=3, label=f"track {i}")
        a1.plot(np.linalg.norm(rel, axis=1), ".-", lw=0.8, label=f"track {i}")
    a0.set_xlabel("column [px]")
    a0.set_ylabel("row [px]")
    a0.legend(fontsize=7)
    am.set_aspect("equal")
    am.invert_yaxis()
    am.set_xlabel("Δ column from the first frame [px]")
    am.set_ylabel("Δ row [px]")
    a1.set_xlabel("frame")
    a1.set_ylabel("displacement from the first frame [px]")
    return fig


def plot_real_radii(radii: ArrayLike, nominal: float) -> Figure:
    """Distribution of the detected radii against the nominal radius.

    Parameters
    ----------
    radii : array_like, shape (n,)
        Detected radii, px (NaN ignored).
    nominal : float
        Nominal particle radius, px.

    Returns
    -------
    Figure
    """
    r = np.asarray(radii, dtype=float)
    r = r[np.isfinite(r)]
    fig, ax = plt.subplots(figsize=(6.5, 3.8), layout="constrained")
    lo = min([r.min(initial=nominal), nominal * 0.85])
    hi = max([r.max(initial=nominal), nominal * 1.15])
    ax.hist(r, bins=np.linspace(lo, hi, 50), color="tab:blue", alpha=0.8, label="ours (edge)")
    ax.axvline(nominal, color="k", lw=1.2, label=f"nominal {nominal:.2f} px")
    ax.axvspan(nominal * 0.9, nominal * 1.1, color="k", alpha=0.08, label="±10 %")
    ax.set_xlabel("radius [px]")
    ax.set_ylabel("detections")
    ax.legend(fontsize=8)
    return fig


def plot_real_msd(
    lag_s: ArrayLike,
    msds: dict[str, ArrayLike],
    fits: dict[str, tuple[float, float]],
    max_lag_fit: int,
    per_particle: dict[str, ArrayLike],
    intervals: dict[str, tuple[float, float, float]],
) -> Figure:
    """Real tracks' mean squared displacement and the static error read off its intercept.

    Parameters
    ----------
    lag_s : array_like, shape (L,)
        Lag times, s.
    msds : dict of str to array_like, shape (n_tracks, L)
        Per detector (legend label): each track's 2-D MSD, px².
    fits : dict of str to (float, float)
        Per detector: the fitted ``(σ², D)``, px² per axis and px²/s (the line 4Dτ + 4σ²).
    max_lag_fit : int
        Lags 1 … ``max_lag_fit`` were fitted (shaded).
    per_particle : dict of str to array_like, shape (n,)
        Per detector: σ² per axis of each particle, px², the same particle at the same index
        in every detector (NaN: not fitted); detectors absent from ``msds`` are skipped.
    intervals : dict of str to (float, float, float)
        Per detector: mean σ² and its interval ``(mean, lo, hi)``, px².

    Returns
    -------
    Figure
        Left: MSD against lag (thin: each track; markers: their mean; line: the fit, down
        to its intercept 4σ² at τ = 0). Right: each particle's σ², paired across detectors,
        with the mean and its interval.
    """
    lag = np.asarray(lag_s, dtype=float)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    labels = list(msds)
    colours = dict(zip(labels, ("tab:blue", "tab:orange", "tab:green"), strict=False))
    tau = np.linspace(0.0, lag[min(max_lag_fit, lag.size) - 1], 50)
    for k in labels:
        m = np.asarray(msds[k], dtype=float)
        a0.plot(lag, m.T, "-", lw=0.6, alpha=0.35, color=colours[k])
        a0.plot(
            lag, np.nanmean(m, axis=0), "o", ms=4, color=colours[k], label=f"{k}: mean of tracks"
        )
        s2, d = fits[k]
        a0.plot(tau, 4 * d * tau + 4 * s2, "--", lw=1.2, color=colours[k],
                label=f"{k}: fit, 4σ² = {4 * s2:+.3f} px²")  # fmt: skip
    a0.axvspan(0, lag[min(max_lag_fit, lag.size) - 1], color="k", alpha=0.06, label="lags fitted")
    a0.set_xlabel("lag τ [s]")
    a0.set_ylabel("MSD [px²]")
    a0.set_xlim(left=0)
    a0.legend(fontsize=7)
    pp = np.array([np.asarray(per_particle[k], dtype=float) for k in labels])
    x = np.arange(len(labels))
    a1.plot(x, pp, "-", color="0.6", lw=0.8)
    for i, k in enumerate(labels):
        a1.plot(np.full(pp.shape[1], i), pp[i], "o", ms=5, color=colours[k], alpha=0.7)
        m, lo, hi = intervals[k]
        a1.errorbar(i + 0.15, m, yerr=[[m - lo], [hi - m]], fmt="s", color="k", capsize=4)
    a1.axhline(0, color="k", lw=0.8)
    a1.set_xticks(x, labels)
    a1.set_xlim(-0.5, len(labels) - 0.5)
    a1.set_ylabel("σ² per axis [px²]")
    a1.set_title("per particle (lines pair them); mean and 95 % interval", fontsize=9)
    return fig
