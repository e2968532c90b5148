"""Ablation figures: each cell's paired difference from the PID over the plant draws, and
the adaptive cells' gains.

Inputs are duck-typed: differences with ``mean, lo, hi, n, degenerate`` (fractions, as
:class:`~magcarrier.analysis.statistics.PairedDifference`), failure counts, and gain
traces with ``t, kp, ki, kd`` (:class:`~magcarrier.experiments.ablation.GainTrace`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_ablation_gains", "plot_ablation_paired"]


def plot_ablation_paired(
    diffs: Mapping[tuple[str, str], Any],
    failed: Mapping[tuple[str, str], tuple[int, int]],
    tests: Sequence[str],
    cells: Sequence[str],
    titles: Mapping[str, str],
) -> Figure:
    """One panel per test: each cell's mean relative difference from the PID (%) with its
    95 % interval; a difference the same on every draw is a hollow marker without a bar,
    a cell without a draw to compare is written as its failure count.

    Parameters
    ----------
    diffs : mapping
        ``(test, cell) → difference`` (``mean, lo, hi`` as fractions, ``n``, ``degenerate``).
    failed : mapping
        ``(test, cell) → (failed draws, draws)``.
    tests, cells : sequence of str
        Panel and marker order.
    titles : mapping
        ``test → panel title`` (naming the metric).
    """
    fig, axes = plt.subplots(1, len(tests), figsize=(3.8 * len(tests), 4.2), squeeze=False)
    x = np.arange(len(cells))
    for ax, test in zip(axes[0], tests, strict=True):
        ax.axhline(0.0, color="0.5", lw=0.8)
        for i, cell in enumerate(cells):
            d = diffs[test, cell]
            k, n = failed[test, cell]
            if d.n == 0:
                # no value to place it by: at the panel's foot, above the cell's tick
                ax.annotate(f"failed\n{k}/{n}", (i, 0.03), xycoords=("data", "axes fraction"),
                            ha="center", va="bottom", fontsize=7, color="tab:red")  # fmt: skip
                continue
            m = 100 * d.mean
            if d.degenerate or not (np.isfinite(d.lo) and np.isfinite(d.hi)):
                ax.plot(i, m, "o", mfc="none", color="tab:blue")
            else:
                err = [[m - 100 * d.lo], [100 * d.hi - m]]
                ax.errorbar(i, m, yerr=err, fmt="o", capsize=4, color="tab:blue")
            if k:
                ax.annotate(f"{k}/{n} failed", (i, m), xytext=(4, 4), textcoords="offset points",
                            fontsize=6, color="tab:red")  # fmt: skip
        ax.set_xticks(x, cells, rotation=60, ha="right", fontsize=7)
        ax.set_title(titles[test], fontsize=9)
        ax.set_ylabel("(cell − PID) / PID, per draw (%)")
    fig.suptitle(
        "Ablation: paired difference from the PID over the plant draws (mean, 95 % bootstrap)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def plot_ablation_gains(traces: Mapping[tuple[str, str], Any]) -> Figure:
    """Gains relative to their start, ``k(t)/k(0)`` (x axis), one panel per (test, cell).

    Parameters
    ----------
    traces : mapping
        ``(test, cell) → trace`` with ``t`` (n,) and ``kp, ki, kd`` (n,).
    """
    keys = list(traces)
    ncol = 4
    nrow = max(1, -(-len(keys) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    for ax in axes.ravel()[len(keys) :]:
        ax.set_visible(False)
    for ax, key in zip(axes.ravel(), keys, strict=False):
        tr = traces[key]
        for name, col in (("kp", "tab:blue"), ("ki", "tab:orange"), ("kd", "tab:green")):
            g = np.asarray(getattr(tr, name), dtype=float)
            ax.plot(tr.t, g / g[0] if g[0] > 0 else g, color=col, lw=1, label=name)
        ax.axhline(1.0, color="0.6", lw=0.6)
        ax.set_title(f"{key[1]}, {'wall' if key[0] == 'wall' else 'test ' + key[0]}", fontsize=8)
        ax.set_xlabel("t (s)", fontsize=8)
        ax.set_ylabel("k(t)/k(0), x", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Adapted gains (plant draw 0, x axis)", fontsize=10)
    fig.tight_layout()
    return fig
