"""Adaptation study figures: failure fraction over seeds vs γ, figures of merit vs γ, gains over time.

Inputs are plain columns (one entry per cell, see
:attr:`magcarrier.experiments.adaptation.Result.cells`) and
:class:`~magcarrier.control.simulator.SimResult`-like objects (duck-typed: ``t``,
``gains``); γ in loop units, SSE in µm, ISE in mm²·s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "draw_boundaries",
    "plot_adaptation_failure",
    "plot_adaptation_gains",
    "plot_adaptation_map",
]

_RULES = ("mit", "normalized")
_RULE_TITLES = {"mit": "paper's MIT rule", "normalized": "normalised MIT rule"}
_GAINS = ("gamma1", "gamma2", "gamma3")
_ADAPTED = {"gamma1": "k_p", "gamma2": "k_i", "gamma3": "k_d"}
_TEST_STYLE = {"wall": ("o", "-"), "fig8": ("s", "--")}


def _offset(k: int, n: int) -> float:
    """Multiplicative x offset of series ``k`` of ``n`` (log axis), so error bars do not overlap;
    the series span a fifth of a decade, well inside the half-decade grid step."""
    return float(10 ** (0.2 / max(n - 1, 1) * (k - (n - 1) / 2)))


def draw_boundaries(
    ax: Axes,
    onset: float,
    every: float | None,
    chosen: float,
    excess: float | None = None,
) -> None:
    """Vertical lines marking γ values: failure onset (red dashed), every seed fails
    (dark red dotted), the paired failure excess boundary (purple dash-dot), chosen γ
    (green).

    Parameters
    ----------
    ax : Axes
        Axes whose x axis is the adaptation rate γ in loop units (loop units per
        (m²·s) for the paper's MIT rule, per s for the normalised rule; the same units
        as the plotted data).
    onset : float
        γ of the failure onset (≥ 1 seed fails), same units; not drawn when not finite
        (inf: no swept γ fails).
    every : float or None
        γ at which every seed fails, same units; not drawn when None or not finite.
    chosen : float
        The chosen γ, same units; not drawn when <= 0 (0: the fixed gains, not adapted).
    excess : float or None
        γ of the boundary by the paired failure excess, same units; not drawn when None or
        not finite.
    """
    if np.isfinite(onset):
        ax.axvline(onset, color="red", ls="--", lw=1, label="onset (≥ 1 seed fails)")
    if every is not None and np.isfinite(every):
        ax.axvline(every, color="darkred", ls=":", lw=1.5, label="every seed fails")
    if excess is not None and np.isfinite(excess):
        ax.axvline(excess, color="purple", ls="-.", lw=1, label="paired excess boundary")
    if chosen > 0:
        ax.axvline(chosen, color="green", lw=1.5, label="chosen")


def plot_adaptation_failure(
    cells: Mapping[str, np.ndarray],
    onset: Mapping[tuple[str, str], float],
    every: Mapping[tuple[str, str], float],
    chosen: Mapping[str, Mapping[str, float]],
    n_seeds: int,
    confidence: float = 0.95,
    excess: Mapping[tuple[str, str], float] | None = None,
) -> Figure:
    """Failure fraction over the seeds vs γ_i, with its Wilson interval, per rule (rows)
    and adapted gain (columns); one colour per plant, marker/line style per test.

    Parameters
    ----------
    cells : mapping of str to ndarray
        Columns ``rule, test, plant, gain, gamma, fail_frac, fail_lo, fail_hi``.
    onset, every : mapping
        ``(rule, gain) → γ`` of the failure onset and of every seed failing (inf: none).
    chosen : mapping
        ``rule → {gain: γ}``.
    n_seeds : int
        Seeds per cell (for the title).
    confidence : float
        Level of the ``fail_lo, fail_hi`` interval, in (0, 1) (for the title).
    excess : mapping, optional
        ``(rule, gain) → γ`` of the paired failure excess boundary (inf: none).
    """
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), squeeze=False)
    plants = list(dict.fromkeys(cells["plant"]))
    tests = list(dict.fromkeys(cells["test"]))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n_series = len(plants) * len(tests)
    for r, rule in enumerate(_RULES):
        for c, gname in enumerate(_GAINS):
            ax = axes[r, c]
            for k, plant in enumerate(plants):
                for t, test in enumerate(tests):
                    sel = (
                        (cells["rule"] == rule)
                        & (cells["gain"] == gname)
                        & (cells["plant"] == plant)
                        & (cells["test"] == test)
                    )
                    g = np.asarray(cells["gamma"][sel], dtype=float)
                    f = np.asarray(cells["fail_frac"][sel], dtype=float)
                    lo = np.asarray(cells["fail_lo"][sel], dtype=float)
                    hi = np.asarray(cells["fail_hi"][sel], dtype=float)
                    marker, ls = _TEST_STYLE.get(test, ("^", "-."))
                    ax.errorbar(
                        g * _offset(k * len(tests) + t, n_series),
                        f,
                        yerr=np.vstack([f - lo, hi - f]),
                        fmt=marker + ls,
                        ms=3,
                        lw=0.8,
                        capsize=2,
                        color=colors[k % len(colors)],
                        label=f"{test}/{plant}",
                    )
            draw_boundaries(
                ax,
                onset.get((rule, gname), np.inf),
                every.get((rule, gname), np.inf),
                chosen.get(rule, {}).get(gname, 0.0),
                (excess or {}).get((rule, gname)),
            )
            ax.set_xscale("log")
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"{_RULE_TITLES[rule]}: γ{c + 1} ({_ADAPTED[gname]})", fontsize=9)
            ax.set_xlabel("γ (loop units)")
            if c == 0:
                ax.set_ylabel("failure fraction")
    axes[0, 0].legend(fontsize=6, ncol=2, loc="center left")
    fig.suptitle(
        f"Failure fraction over {n_seeds} seeds vs adaptation rate (bars: {confidence * 100:g} % "
        "Wilson interval)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def plot_adaptation_map(
    cells: Mapping[str, np.ndarray],
    boundary: Mapping[tuple[str, str], float],
    chosen: Mapping[str, Mapping[str, float]],
    test: str,
    columns: tuple[str, str, str],
    ylabel: str,
    confidence: float = 0.95,
) -> Figure:
    """A figure of merit's median over the seeds (bars: its interval) vs γ_i for each
    rule (rows) and adapted gain (columns), one line per plant.

    Cells where some seed failed are marked with a red ×; the fixed gains' median
    (γ = 0) is a dotted line; the failure onset a dashed red line, the chosen γ green.

    Parameters
    ----------
    cells : mapping of str to ndarray
        Columns ``rule, test, plant, gain, gamma, n_failed`` and ``columns``.
    boundary : mapping
        ``(rule, gain) → failure onset γ`` (inf: none).
    chosen : mapping
        ``rule → {gain: γ}``.
    test : str
        Which test's cells to draw.
    columns : (str, str, str)
        Median, lower and upper bound columns (log scale; NaN bounds: no bar).
    ylabel : str
        The axis label.
    confidence : float
        Level of the median's interval, in (0, 1) (for the title).
    """
    med_c, lo_c, hi_c = columns
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), squeeze=False)
    plants = list(dict.fromkeys(cells["plant"]))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, rule in enumerate(_RULES):
        for c, gname in enumerate(_GAINS):
            ax = axes[r, c]
            for k, plant in enumerate(plants):
                base = (cells["rule"] == rule) & (cells["test"] == test) & (cells["plant"] == plant)
                sel = base & (cells["gain"] == gname)
                g = np.asarray(cells["gamma"][sel], dtype=float) * _offset(k, len(plants))
                y, lo, hi = (
                    np.asarray(cells[col][sel], dtype=float) for col in (med_c, lo_c, hi_c)
                )
                y, lo, hi = (np.where(np.isfinite(v), v, np.nan) for v in (y, lo, hi))
                col = colors[k % len(colors)]
                err = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)])
                ax.errorbar(g, y, yerr=err, fmt="o-", ms=3, lw=0.8, capsize=2, color=col,
                            label=plant)  # fmt: skip
                bad = np.asarray(cells["n_failed"][sel]) > 0
                ax.plot(g[bad], y[bad], "x", color="red", ms=8, mew=2)
                fixed = cells[med_c][base & (cells["gain"] == "none")]
                if fixed.size and np.isfinite(fixed[0]):
                    ax.axhline(float(fixed[0]), color=col, ls=":", lw=0.8)
            draw_boundaries(
                ax, boundary.get((rule, gname), np.inf), None, chosen.get(rule, {}).get(gname, 0.0)
            )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{_RULE_TITLES[rule]}: γ{c + 1} ({_ADAPTED[gname]})", fontsize=9)
            ax.set_xlabel("γ (loop units)")
            if c == 0:
                ax.set_ylabel(ylabel)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(
        f"{ylabel}: median over seeds vs adaptation rate (bars: {confidence * 100:g} % interval, "
        "× some seed "
        "failed, dotted: fixed gains)",
        fontsize=10,
    )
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
    axes[0, 0].legend(fontsize=6, ncol=3, loc="upper left")
    fig.suptitle("A-NPID gains with the chosen γ (first seed)", fontsize=10)
    fig.tight_layout()
    return fig
