"""Vision figures: Fig 11 stages, detection-error histograms, raw vs filtered track.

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

__all__ = ["plot_detection_errors", "plot_fig11_stages", "plot_track"]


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
