"""Robustness sweep figures: success rate and error against each varied axis, per controller.

Inputs are the summary table of :func:`magcarrier.sweep.summary.summarize` (a
DataFrame with ``controller, axis, value, n, success_rate, success_lo, success_hi``
and ``<metric>_mean/_lo/_hi``), drawn with 95 % intervals as error bars. Values are
shown as given (SI), axis labels carry the unit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["AXIS_LABELS", "draw_axis_metric", "plot_robustness_error", "plot_robustness_success"]

AXIS_LABELS = {
    "scene": "scene",
    "speed_m_s": "speed (m/s)",
    "meniscus_strength": "meniscus strength (×)",
    "noise_std": "noise σ (m)",
    "latency_frames": "latency (frames)",
    "fps": "frame rate (1/s)",
    "core_factor_mismatch": "core-factor mismatch",
    "susceptibility_mismatch": "χ mismatch",
    "diameter_mismatch": "diameter mismatch",
    "viscosity_mismatch": "viscosity mismatch",
    "current_levels": "current levels",
    "brownian": "Brownian (0/1)",
    "all": "all runs",
}


def draw_axis_metric(ax: Axes, summary: Any, axis: str, metric: str, ylabel: str) -> None:
    """One panel: ``metric`` (``success_rate`` or an error's ``_mean``) against the values
    of ``axis``, one line with 95 % error bars per controller.

    Parameters
    ----------
    ax : Axes
    summary : DataFrame
        Rows of :func:`magcarrier.sweep.summary.summarize`.
    axis : str
        The varied axis.
    metric : str
        Column stem: ``"success"`` (rate) or an error metric (``"ise_mm2s"``).
    ylabel : str
    """
    rows = summary[summary["axis"] == axis]
    values = list(dict.fromkeys(rows["value"]))
    xs = np.arange(len(values))
    ctrls = list(dict.fromkeys(rows["controller"]))
    width = 0.12 * (len(ctrls) - 1)
    for i, ctrl in enumerate(ctrls):
        r = rows[rows["controller"] == ctrl].set_index("value").reindex(values)
        mid = r["success_rate"] if metric == "success" else r[f"{metric}_mean"]
        lo, hi = r[f"{metric}_lo"], r[f"{metric}_hi"]
        err = np.vstack([np.abs(mid - lo), np.abs(hi - mid)])
        off = (i - (len(ctrls) - 1) / 2) * (width / max(len(ctrls) - 1, 1))
        ax.errorbar(xs + off, mid, yerr=err, marker="o", capsize=3, label=str(ctrl))
    ax.set_xticks(xs, values)
    ax.set_xlabel(AXIS_LABELS.get(axis, axis))
    ax.set_ylabel(ylabel)
    if metric == "success":
        ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)


def _grid(summary: Any, metric: str, ylabel: str, title: str) -> Figure:
    import matplotlib.pyplot as plt  # lazy: matplotlib start-up is slow

    axes = list(dict.fromkeys(summary["axis"]))
    ncol = min(3, len(axes))
    nrow = int(np.ceil(len(axes) / ncol))
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
    for ax, axis in zip(axs.ravel(), axes, strict=False):
        draw_axis_metric(ax, summary, axis, metric, ylabel)
    for ax in axs.ravel()[len(axes) :]:
        ax.set_visible(False)
    axs.ravel()[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_robustness_success(summary: Any) -> Figure:
    """Success rate (95 % Wilson intervals) against each varied axis, per controller."""
    return _grid(summary, "success", "success rate", "Success rate (95 % CI)")


def plot_robustness_error(summary: Any, metric: str = "ise_mm2s") -> Figure:
    """Mean error (95 % t intervals) against each varied axis, per controller."""
    labels = {"ise_mm2s": "ISE x+y (mm²·s)", "max_dev_um": "max deviation (µm)",
              "sse_um": "steady-state error (µm)"}  # fmt: skip
    return _grid(
        summary, metric, labels.get(metric, metric), f"{labels.get(metric, metric)}, mean (95 % CI)"
    )
