"""Figures of the rig's plant calibration: the study's figure
(:mod:`magcarrier.experiments.rig_calibration`, drawn for its report section
:mod:`magcarrier.reporting.sections.rig_calibration`) and ``rig calibrate``'s fit figures.

Duck-typed on plain results (no rig or experiment import): a plant fit has
``calibration.core_factors``/``core_factors_se``/``model_core_factor``, ``t``,
``measured``, ``predicted`` (m/s), ``latencies``, ``costs``; a field fit has
``core_factors``, ``core_factors_se``, ``measured``, ``predicted`` (T) and ``data``.
"""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

__all__ = [
    "draw_factor_errors",
    "draw_latency_profile",
    "draw_normalised_errors",
    "draw_paired_change",
    "draw_velocity_residuals",
    "plot_calibration_fit",
    "plot_field_fit",
    "plot_rig_calibration",
]

_LABELS = ("+x", "-x", "+y", "-y")


def draw_velocity_residuals(ax: Axes, t: ArrayLike, residuals: ArrayLike) -> None:
    """Velocity residual (µm/s) of each axis against time (s)."""
    r = np.asarray(residuals, dtype=float) * 1e6
    tt = np.asarray(t, dtype=float)
    ax.plot(tt, r[:, 0], ".", ms=1.5, label="x")
    ax.plot(tt, r[:, 1], ".", ms=1.5, label="y")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("measured − model velocity (µm/s)")
    ax.legend(markerscale=6, loc="upper right")


def draw_latency_profile(ax: Axes, latencies: ArrayLike, costs: ArrayLike, best: int) -> None:
    """Sum of squared residuals against the assumed latency (frames), best marked."""
    lat = np.asarray(latencies)
    c = np.asarray(costs, dtype=float)
    ax.semilogy(lat, c, "o-")
    ax.semilogy([best], [c[list(lat).index(best)]], "r*", ms=14, label=f"fit: {best} frames")
    ax.set_xlabel("assumed latency (frames)")
    ax.set_ylabel("Σ residual² ((µm/s)²)")
    ax.legend()


def draw_factor_errors(
    ax: Axes, true: ArrayLike, fitted: ArrayLike, se: ArrayLike, tolerance: float = 0.05
) -> None:
    """Relative error of fitted per-coil factors against the truth (trials × 4), with ±2σ.

    Parameters
    ----------
    true, fitted, se : array_like, shape (n_trials, 4)
        True factor, fitted factor and its standard error.
    tolerance : float
        The ±tolerance band drawn (relative).
    """
    tr = np.atleast_2d(np.asarray(true, dtype=float))
    fi = np.atleast_2d(np.asarray(fitted, dtype=float))
    s = np.atleast_2d(np.asarray(se, dtype=float))
    rel = (fi - tr) / tr * 100
    err = 2 * s / tr * 100
    n = tr.shape[0]
    for k in range(4):
        x = k + np.linspace(-0.3, 0.3, n) if n > 1 else np.array([k])
        ax.errorbar(x, rel[:, k], yerr=err[:, k], fmt="o", ms=3, capsize=2)
    ax.axhline(0, color="0.5", lw=0.8)
    reach = float(np.nanmax(np.abs(rel) + err)) if rel.size else 0.0
    tol = tolerance * 100
    if reach >= 0.5 * tol:  # the target band is on the scale of the errors: draw it
        ax.axhspan(-tol, tol, color="0.9", zorder=0, label=f"±{tol:g} % target")
        ax.legend(loc="upper right")
    else:  # far inside the target: zoom on the errors, say where the target is
        ax.set_ylim(-1.5 * reach, 1.5 * reach)
        ax.text(0.02, 0.95, f"target ±{tol:g} % is off this scale", transform=ax.transAxes,
                va="top", fontsize=9, color="0.3")  # fmt: skip
    ax.set_xticks(range(4), [f"coil {lab}" for lab in _LABELS])
    ax.set_ylabel("fitted − true core factor (%), ±2σ")


def plot_calibration_fit(fit: Any) -> Figure:
    """One plant fit: factors with 2σ, latency profile, velocity residuals."""
    c = fit.calibration
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    v = np.asarray(c.core_factors)
    se = np.asarray(c.core_factors_se if c.core_factors_se is not None else np.zeros(4))
    axes[0].bar(range(4), v, yerr=2 * se, capsize=4, color="C0")
    axes[0].axhline(c.model_core_factor, color="k", ls="--", label="model")
    axes[0].set_xticks(range(4), [f"coil {lab}" for lab in _LABELS])
    axes[0].set_ylabel("effective core factor (±2σ)")
    axes[0].legend()
    draw_latency_profile(axes[1], fit.latencies, fit.costs, c.latency_frames)
    draw_velocity_residuals(axes[2], fit.t, np.asarray(fit.measured) - np.asarray(fit.predicted))
    return fig


def plot_field_fit(fit: Any) -> Figure:
    """Gaussmeter fit: measured against modelled field per coil, and the residuals."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    m = np.asarray(fit.measured) * 1e3
    p = np.asarray(fit.predicted) * 1e3
    coil = np.asarray(fit.data.coil)
    d = np.asarray(fit.data.distance) * 1e3
    for k in range(4):
        sel = coil == k
        if sel.any():
            axes[0].plot(d[sel], m[sel], "o", ms=3, label=f"{_LABELS[k]} measured")
            axes[0].plot(d[sel], p[sel], "-", lw=0.8)
            axes[1].plot(d[sel], m[sel] - p[sel], "o", ms=3, label=_LABELS[k])
    axes[0].set_xlabel("distance from the face (mm)")
    axes[0].set_ylabel("|B| (mT)")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("distance from the face (mm)")
    axes[1].set_ylabel("measured − model (mT)")
    axes[1].legend(fontsize=8)
    return fig


def draw_normalised_errors(ax: Axes, true: ArrayLike, fitted: ArrayLike, se: ArrayLike) -> None:
    """Histogram of ``(fitted − true)/σ`` over every coil of every trial, with N(0, 1).

    Honest standard errors give a standard normal; a wider histogram means the fit's
    σ are too small (its 2σ intervals cover less than 95 %).

    Parameters
    ----------
    true, fitted, se : array_like, shape (n_trials, 4)
        True factor, fitted factor and its standard error.
    """
    z = (np.asarray(fitted, dtype=float) - np.asarray(true, dtype=float)) / np.asarray(
        se, dtype=float
    )
    z = z[np.isfinite(z)].ravel()
    reach = max(4.0, float(np.ceil(np.abs(z).max()))) if z.size else 4.0
    ax.hist(z, bins=np.linspace(-reach, reach, 17), density=True, color="C0", alpha=0.7,
            label=f"{z.size} coil factors")  # fmt: skip
    g = np.linspace(-reach, reach, 200)
    ax.plot(g, np.exp(-0.5 * g**2) / np.sqrt(2 * np.pi), "k-", lw=1, label="N(0, 1)")
    for v in (-2, 2):
        ax.axvline(v, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("(fitted − true) / σ")
    ax.set_ylabel("density")
    ax.legend(loc="upper right", fontsize=8)


def draw_paired_change(ax: Axes, metrics: dict[str, tuple[ArrayLike, ArrayLike]]) -> None:
    """Per-draw relative change (%) of each metric and arm against the uncalibrated arm.

    Parameters
    ----------
    metrics : dict
        ``{label: (uncalibrated (n,), arm (n,))}`` (e.g. ``"ISE, calibrated"``); one
        column of points per label, its mean marked.
    """
    for k, (a, b) in enumerate(metrics.values()):
        a = np.asarray(a, dtype=float)
        d = (np.asarray(b, dtype=float) - a) / a * 100
        x = k + (np.linspace(-0.25, 0.25, d.size) if d.size > 1 else np.zeros(d.size))
        ax.plot(x, d, "o", ms=3, color=f"C{k}")
        if d.size:
            ax.plot([k - 0.35, k + 0.35], [d.mean()] * 2, "k-", lw=2)
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xticks(range(len(metrics)), list(metrics))
    ax.set_ylabel("change vs uncalibrated, per plant draw (%)")


def plot_rig_calibration(
    true: ArrayLike,
    fitted: ArrayLike,
    se: ArrayLike,
    example_fit: Any,
    tolerance: float = 0.05,
    closed_loop: dict[str, tuple[ArrayLike, ArrayLike]] | None = None,
) -> Figure:
    """Fitted against true factors over seeded trials, their normalised errors, one
    trial's residuals and (if given, ``{label: (uncalibrated, arm)}``,
    :func:`draw_paired_change`) the closed-loop change per plant draw."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.4), constrained_layout=True)
    ax = axes.ravel()
    draw_factor_errors(ax[0], true, fitted, se, tolerance)
    n = np.atleast_2d(np.asarray(true)).shape[0]
    ax[0].set_title(f"per-coil factor over {n} seeded trials (unseen true plants)")
    draw_normalised_errors(ax[1], true, fitted, se)
    ax[1].set_title("normalised factor errors (all coils, all trials)")
    draw_velocity_residuals(
        ax[2], example_fit.t, np.asarray(example_fit.measured) - np.asarray(example_fit.predicted)
    )
    ax[2].set_title("velocity residuals of trial 0")
    if closed_loop:
        draw_paired_change(ax[3], closed_loop)
        ax[3].set_title("closed loop on the trials' plants (A-NPID)")
    else:
        ax[3].axis("off")
        ax[3].text(0.5, 0.5, "closed-loop comparison not run (n_seeds = 0)", ha="center",
                   va="center", transform=ax[3].transAxes, color="0.3")  # fmt: skip
    return fig
