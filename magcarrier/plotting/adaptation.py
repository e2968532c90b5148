"""Adaptation study figures: stability maps (metric vs γ, divergence marked) and gains over time.

Inputs are plain columns and :class:`~magcarrier.control.simulator.SimResult`-like
objects (duck-typed: ``t``, ``gains``); γ in loop units, SSE in µm, ISE in mm²·s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_adaptation_gains", "plot_adaptation_map"]

_RULES = ("mit", "normalized")
_RULE_TITLES = {"mit": "paper's MIT rule", "normalized": "normalised MIT rule"}
_GAINS = ("gamma1", "gamma2", "gamma3")
_ADAPTED = {"gamma1": "k_p", "gamma2": "k_i", "gamma3": "k_d"}


def plot_adaptation_map(
    sweep: Mapping[str, np.ndarray],
    boundary: Mapping[tuple[str, str], float],
    chosen: Mapping[str, Mapping[str, float]],
    test: str,
    metric: str,
    ylabel: str,
) -> Figure:
    """Metric vs γ_i for each rule (rows) and adapted gain (columns), one line per plant.

    Failed runs are drawn as red ×; the fixed-gain value (γ = 0) as a dotted line;
    the boundary as a dashed red line and the chosen γ as a green line.

    Parameters
    ----------
    sweep : mapping of str to ndarray
        Columns ``rule, test, plant, gain, gamma, diverged`` and ``metric``.
    boundary : mapping
        ``(rule, gain) → smallest diverging γ`` (inf: none).
    chosen : mapping
        ``rule → {gain: γ}``.
    test : str
        Which test's rows to draw.
    metric : str
        Column to draw (log scale).
    ylabel : str
        Its axis label.
    """
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), squeeze=False)
    plants = list(dict.fromkeys(sweep["plant"]))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, rule in enumerate(_RULES):
        for c, gname in enumerate(_GAINS):
            ax = axes[r, c]
            for k, plant in enumerate(plants):
                base = (sweep["rule"] == rule) & (sweep["test"] == test) & (sweep["plant"] == plant)
                sel = base & (sweep["gain"] == gname)
                g = sweep["gamma"][sel]
                y = np.asarray(sweep[metric][sel], dtype=float)
                y = np.where(np.isfinite(y), y, np.nan)
                col = colors[k % len(colors)]
                ax.plot(g, y, "o-", ms=3, color=col, label=plant)
                bad = sweep["failed"][sel]
                ax.plot(g[bad], y[bad], "x", color="red", ms=8, mew=2)
                fixed = sweep[metric][base & (sweep["gain"] == "none")]
                if fixed.size:
                    ax.axhline(float(fixed[0]), color=col, ls=":", lw=0.8)
            b = boundary.get((rule, gname), np.inf)
            if np.isfinite(b):
                ax.axvline(b, color="red", ls="--", lw=1, label="boundary")
            ch = chosen.get(rule, {}).get(gname, 0.0)
            if ch > 0:
                ax.axvline(ch, color="green", lw=1.5, label="chosen")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{_RULE_TITLES[rule]}: γ{c + 1} ({_ADAPTED[gname]})", fontsize=9)
            ax.set_xlabel("γ (loop units)")
            if c == 0:
                ax.set_ylabel(ylabel)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{ylabel} vs adaptation rate (× failed, dotted: fixed gains)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_adaptation_gains(runs: Mapping[tuple[str, str, str], Any], scale: float) -> Figure:
    """Gains relative to their start, ``k(t)/k(0)``, x axis solid / y dashed, per run.

    Parameters
    ----------
    runs : mapping
        ``(rule, test, plant) → result`` with ``t`` (n,) and ``gains["kp"|"ki"|"kd"]``
        (n, 1, 2).
    scale : float
        Output scale (unused for the ratio; kept so callers pass loop-unit context).
    """
    keys = list(runs)
    fig, axes = plt.subplots(
        1, max(len(keys), 1), figsize=(4.2 * max(len(keys), 1), 3.4), squeeze=False
    )
    for ax, key in zip(axes[0], keys, strict=False):
        res = runs[key]
        for name, col in (("kp", "tab:blue"), ("ki", "tab:orange"), ("kd", "tab:green")):
            g = np.asarray(res.gains[name][:, 0], dtype=float)
            g0 = np.where(g[0] > 0, g[0], np.nan)
            for k, ls in ((0, "-"), (1, "--")):
                ax.plot(res.t, g[:, k] / g0[k], ls, color=col, lw=1, label=f"{name} {'xy'[k]}")
        ax.set_title(f"{_RULE_TITLES[key[0]]}, {key[1]} test, {key[2]}", fontsize=8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("k(t) / k(0)")
    axes[0, 0].legend(fontsize=6, ncol=3)
    fig.suptitle("A-NPID gains with the chosen γ", fontsize=10)
    fig.tight_layout()
    return fig
