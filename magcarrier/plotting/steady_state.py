"""Fig 15 figures: steady-state error against speed, and the tracks near the wall.

Inputs are duck-typed rows (``scenario``, ``gains``, ``controller``, ``meniscus``,
``speeds`` m/s, ``sse_um``, ``sse_sd_um``, ``diverged``) and simulation results (SI);
axes in µm/s, µm and mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from magcarrier.plotting.tracking_sim import draw_tracking

__all__ = ["plot_fig15_sse", "plot_fig15_tracks"]

_GAIN_LABELS = {
    ("pid", "hand"): "hand (= A-NPID hand's initial gains)",
    ("pid", "tuned"): "tuned (linear part)",
    ("anpid", "hand"): "hand, paper's MIT rule",
    ("anpid", "hand_normalized"): "hand, normalised MIT rule",
    ("anpid", "tuned"): "tuned, paper's MIT rule",
}


def plot_fig15_tracks(scene: Any, panels: Sequence[tuple[Any, str]], j: int = 0) -> Figure:
    """One panel per ``(result, title)``: scene, reference and particle path of run ``j``."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (result, title) in zip(axes[0], panels, strict=True):
        draw_tracking(ax, scene, result, j=j, title=title)
    fig.tight_layout()
    return fig


def plot_fig15_sse(
    rows: Sequence[Any], paper_sse_um: dict[str, float], runaway_um: float = 5000.0
) -> Figure:
    """Fig 15: steady-state error (µm, log) vs speed; one panel per scenario.

    Colour: controller and gain set; solid: meniscus on, dotted: off; × at the top: the run
    diverged or its SSE exceeds ``runaway_um`` (µm);
    error bars: standard deviation over the noise seeds. A PID row identical to one
    already drawn (gain sets sharing their linear part) is drawn once.
    """
    models = list(dict.fromkeys(r.scenario for r in rows))
    ncol = min(len(models), 2)
    nrow = int(np.ceil(len(models) / ncol))
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(5.2 * ncol, 3.8 * nrow), sharey=True, squeeze=False
    )
    axes = axes.ravel()
    colors = {
        ("pid", "tuned"): "tab:blue",
        ("anpid", "tuned"): "tab:orange",
        ("pid", "hand"): "tab:green",
        ("anpid", "hand"): "tab:red",
        ("anpid", "hand_normalized"): "tab:purple",
    }
    markers = {"pid": "s", "anpid": "o"}
    for ax, model in zip(axes, models, strict=False):
        drawn: set[tuple] = set()
        for r in (r for r in rows if r.scenario == model):
            key = (r.controller, r.meniscus, r.sse_um)
            if key in drawn:
                continue
            drawn.add(key)
            color = colors.get((r.controller, r.gains), "k")
            speeds = np.array(r.speeds) * 1e6
            sse = np.array(r.sse_um, dtype=float)
            bad = np.array(r.diverged) | ~np.isfinite(sse) | (sse > runaway_um)
            if bad.any():
                ax.plot(speeds[bad], np.full(bad.sum(), 1e4), "x", color=color, ms=9)
            if r.sse_sd_um and (~bad).any():
                ax.errorbar(
                    speeds[~bad],
                    np.clip(sse[~bad], 1e-2, 1e4),
                    yerr=np.array(r.sse_sd_um)[~bad],
                    fmt="none",
                    ecolor=color,
                    elinewidth=0.8,
                    capsize=2,
                )
            ax.plot(
                speeds,
                np.where(bad, 1e4, np.clip(sse, 1e-2, 1e4)),
                "-" if r.meniscus else ":",
                marker=markers[r.controller],
                color=color,
                label=f"{'A-NPID' if r.controller == 'anpid' else 'PID'} "
                f"{_GAIN_LABELS.get((r.controller, r.gains), r.gains)}"
                f"{'' if r.meniscus else ' (no meniscus)'}",
            )
        for kind, v in paper_sse_um.items():
            ax.axhline(v, color="k", lw=0.8, ls="--" if kind == "pid" else "-.")
            ax.annotate(
                f"paper {'PID' if kind == 'pid' else 'A-NPID'} ≈ {v:g} µm",
                (0.02, v),
                xycoords=("axes fraction", "data"),
                fontsize=7,
                va="bottom",
            )
        ax.set_yscale("log")
        ax.set_xlabel("average speed (µm/s)")
        ax.set_title(model, fontsize=9)
    for ax in axes[len(models) :]:
        ax.set_visible(False)
    for ax in axes[::ncol]:
        ax.set_ylabel("steady-state error (µm)")
    axes[ncol - 1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    return fig
