"""MPC comparison figures (issue 16): metrics with 95 % intervals, tracking error over time.

Inputs are plain dicts of numbers and arrays (no experiment objects).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["COLORS", "plot_mpc_comparison", "plot_mpc_tracking_error"]

COLORS = {"pid": "tab:gray", "anpid": "tab:blue", "mpc": "tab:red"}


def plot_mpc_comparison(
    labels: Sequence[str],
    controllers: Sequence[str],
    stats: Mapping[str, Mapping[str, Mapping[str, float]]],
    metrics: Mapping[str, str],
) -> Figure:
    """One panel per metric: grouped bars (tests × controllers) with 95 % error bars.

    ``stats[label][controller][metric]`` and ``[metric + "_lo" / "_hi"]`` in the unit of
    ``metrics[metric]`` (its axis label); log scale (the errors span decades).
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(metrics), 1, figsize=(8, 2.6 * len(metrics)), sharex=True)
    x = np.arange(len(labels))
    w = 0.8 / len(controllers)
    for ax, (key, ylabel) in zip(np.atleast_1d(axes), metrics.items(), strict=True):
        for k, c in enumerate(controllers):
            m = np.array([stats[lb][c][key] for lb in labels])
            lo = np.array([stats[lb][c][key + "_lo"] for lb in labels])
            hi = np.array([stats[lb][c][key + "_hi"] for lb in labels])
            ax.bar(
                x + (k - (len(controllers) - 1) / 2) * w,
                m,
                w,
                yerr=[np.nan_to_num(m - lo), np.nan_to_num(hi - m)],
                capsize=2,
                color=COLORS.get(c),
                label=c,
            )
        ax.set_ylabel(ylabel)
        ax.set_yscale("log")
    axes = np.atleast_1d(axes)
    axes[0].legend(ncol=len(controllers))
    axes[-1].set_xticks(x, list(labels), rotation=15)
    fig.tight_layout()
    return fig


def plot_mpc_tracking_error(
    traces: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
) -> Figure:
    """Distance to the reference (m, drawn in µm) over time, one panel per test."""
    import matplotlib.pyplot as plt

    n = len(traces)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), squeeze=False)
    for ax, (label, by) in zip(axes[:, 0], traces.items(), strict=True):
        for c, (t, e) in by.items():
            ax.plot(t, np.asarray(e) * 1e6, color=COLORS.get(c), lw=0.8, label=c)
        ax.set_yscale("log")
        ax.set_ylabel("error (µm)")
        ax.set_title(label, fontsize=9)
    axes[0, 0].legend(ncol=3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return fig
