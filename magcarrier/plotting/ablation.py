"""Ablation figures: cell means with 95 % confidence intervals, and the adaptive cells' gains.

Inputs are plain statistics (duck-typed: ``mean, lo, hi``) and
:class:`~magcarrier.control.simulator.SimResult`-like runs (``t``, ``gains``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_ablation_ci", "plot_ablation_gains"]


def plot_ablation_ci(
    stats: Mapping[tuple[str, str], Any],
    tests: Sequence[str],
    cells: Sequence[str],
    ylabels: Mapping[str, str],
) -> Figure:
    """One panel per test: each cell's mean with its 95 % interval (log scale).

    Parameters
    ----------
    stats : mapping
        ``(test, cell) → stat`` with ``mean, lo, hi``.
    tests, cells : sequence of str
        Panel and bar order.
    ylabels : mapping
        ``test → axis label``.
    """
    fig, axes = plt.subplots(1, len(tests), figsize=(3.6 * len(tests), 3.8), squeeze=False)
    x = np.arange(len(cells))
    for ax, test in zip(axes[0], tests, strict=True):
        m = np.array([stats[test, c].mean for c in cells], dtype=float)
        lo = np.array([stats[test, c].lo for c in cells], dtype=float)
        hi = np.array([stats[test, c].hi for c in cells], dtype=float)
        ax.errorbar(x, m, yerr=[m - lo, hi - m], fmt="o", capsize=4, color="tab:blue")
        ax.set_xticks(x, cells, rotation=60, ha="right", fontsize=7)
        if np.all(m[np.isfinite(m)] > 0):
            ax.set_yscale("log")
        ax.set_title("wall test" if test == "wall" else f"Fig 8 test {test}", fontsize=9)
        ax.set_ylabel(ylabels[test])
    fig.suptitle("Ablation: mean and 95 % confidence interval over the seeds", fontsize=10)
    fig.tight_layout()
    return fig


def plot_ablation_gains(runs: Mapping[tuple[str, str], Any]) -> Figure:
    """Gains relative to their start, ``k(t)/k(0)`` (x axis), one panel per (test, cell).

    Parameters
    ----------
    runs : mapping
        ``(test, cell) → result`` with ``t`` (n,) and ``gains["kp"|"ki"|"kd"]`` (n, 1, 2).
    """
    keys = list(runs)
    ncol = 4
    nrow = max(1, -(-len(keys) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    for ax in axes.ravel()[len(keys) :]:
        ax.set_visible(False)
    for ax, key in zip(axes.ravel(), keys, strict=False):
        res = runs[key]
        for name, col in (("kp", "tab:blue"), ("ki", "tab:orange"), ("kd", "tab:green")):
            g = np.asarray(res.gains[name][:, 0, 0], dtype=float)
            ax.plot(res.t, g / g[0] if g[0] > 0 else g, color=col, lw=1, label=name)
        ax.axhline(1.0, color="0.6", lw=0.6)
        ax.set_title(f"{key[1]}, {'wall' if key[0] == 'wall' else 'test ' + key[0]}", fontsize=8)
        ax.set_xlabel("t (s)", fontsize=8)
        ax.set_ylabel("k(t)/k(0), x", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Adapted gains (seed 0, x axis)", fontsize=10)
    fig.tight_layout()
    return fig
