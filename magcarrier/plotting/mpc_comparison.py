"""MPC comparison figures: metrics with 95 % intervals, the distance to the reference at
the wall start.

Inputs are plain dicts of numbers and arrays (no experiment objects).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["COLORS", "plot_mpc_comparison", "plot_wall_start"]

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


def plot_wall_start(t: np.ndarray, distances: Mapping[str, np.ndarray], window: float) -> Figure:
    """Distance to the reference at the wall start (m, drawn in µm), one panel per arm.

    ``distances[arm]`` has shape (draws, len(t)): the median over the draws as a line, the
    range as a band, on a log scale (a draw on which a loop loses stability reaches
    millimetres); the dashed line ends the window the deviation is taken over (s).
    """
    import matplotlib.pyplot as plt

    n = len(distances)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), sharex=True, sharey=True,
                             squeeze=False)  # fmt: skip
    for ax, (arm, e) in zip(axes.flat, distances.items(), strict=False):
        um = np.asarray(e) * 1e6
        color = COLORS.get(arm.split()[0])
        ax.fill_between(t, um.min(axis=0), um.max(axis=0), color=color, alpha=0.25, lw=0)
        ax.plot(t, np.median(um, axis=0), color=color, lw=1.2)
        ax.axvline(window, color="k", ls="--", lw=0.6)
        ax.set_yscale("log")
        ax.set_title(arm, fontsize=9)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("distance (µm)")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.tight_layout()
    return fig
