"""Control figures (paper Fig 8 and Fig 15): tracking in the scene, x(t)/y(t), gains, SSE.

Inputs are SI (m, s); axes are in mm, µm and s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np

from magcarrier.plotting.scene import draw_scene

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from magcarrier.control.simulator import SimResult
    from magcarrier.experiments.control_runs import Fig8Test, Fig15Row
    from magcarrier.planning.scene import Scene

__all__ = [
    "figure_fig08",
    "figure_fig15",
    "figure_gains",
    "plot_axes_vs_time",
    "plot_tracking",
]

MM = 1e3
RUNAWAY_UM = 5000.0
"""SSE above which a Fig 15 run counts as a runaway (drawn as × at the top), µm."""
_GAIN_LABELS = {
    ("pid", "hand"): "hand (= A-NPID hand's initial gains)",
    ("pid", "tuned"): "tuned (linear part)",
    ("anpid", "hand"): "hand, paper's MIT rule",
    ("anpid", "hand_normalized"): "hand, normalised MIT rule",
    ("anpid", "tuned"): "tuned, paper's MIT rule",
}


def plot_tracking(ax: Axes, scene: Scene, result: SimResult, j: int = 0, title: str = "") -> None:
    """Scene, reference path and the particle's actual path of run ``j`` (axes in mm)."""
    draw_scene(ax, scene, None, label=False)
    ref = result.ref[:, j]
    pos = result.pos[:, j]
    ax.plot(ref[:, 0] * MM, ref[:, 1] * MM, "--", color="tab:blue", lw=1.2, label="reference")
    ax.plot(pos[:, 0] * MM, pos[:, 1] * MM, "-", color="tab:orange", lw=1.2, label="particle")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)


def plot_axes_vs_time(ax: Axes, result: SimResult, j: int = 0, title: str = "") -> None:
    """x(t) and y(t) of run ``j`` against the reference (mm vs s)."""
    t = result.t
    for k, (name, color) in enumerate((("x", "tab:red"), ("y", "tab:green"))):
        ax.plot(t, result.ref[:, j, k] * MM, "--", color=color, lw=1, label=f"{name} ref")
        ax.plot(t, result.pos[:, j, k] * MM, "-", color=color, lw=1.2, label=f"{name}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (mm)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)


def figure_fig08(scene: Scene, tests: Sequence[Fig8Test], paper_ise: dict) -> Figure:
    """Fig 8: tracking (A–C) and x/y against time (D–F) with ISEs, ours and the paper's."""
    fig, axes = plt.subplots(2, len(tests), figsize=(4.2 * len(tests), 7.5))
    axes = np.atleast_2d(axes)
    for i, test in enumerate(tests):
        ise = test.metrics.ise[0] * 1e6
        px, py = paper_ise[test.label]
        plot_tracking(
            axes[0, i],
            scene,
            test.result,
            title=f"{test.label}: {test.gains} gains, {test.speed * 1e6:.0f} µm/s",
        )
        plot_axes_vs_time(
            axes[1, i],
            test.result,
            title=(f"{'DEF'[i]}: ISE x {ise[0]:.3g}, y {ise[1]:.3g} mm²·s\n(paper {px:g}, {py:g})"),
        )
    fig.tight_layout()
    return fig


def figure_gains(result: SimResult, scale: float, j: int = 0, title: str = "") -> Figure:
    """A-NPID gains (loop units: divided by ``scale``) and model error over time."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for name in ("kp", "ki", "kd"):
        for k, ls in ((0, "-"), (1, "--")):
            axes[0].plot(
                result.t, result.gains[name][:, j, k] / scale, ls, label=f"{name} {'xy'[k]}"
            )
    axes[0].set_yscale("symlog", linthresh=1e-2)
    axes[0].set_xlabel("t (s)")
    axes[0].set_ylabel("gain (loop units)")
    axes[0].legend(fontsize=7, ncol=3)
    if result.model_error is not None:
        for k in (0, 1):
            axes[1].plot(result.t, result.model_error[:, j, k] * 1e6, label=f"e_m {'xy'[k]}")
        axes[1].set_ylabel("model error e_m (µm)")
        axes[1].set_xlabel("t (s)")
        axes[1].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def figure_fig15(rows: Sequence[Fig15Row], paper_sse_um: dict[str, float]) -> Figure:
    """Fig 15: steady-state error (µm, log) vs speed; one panel per scenario.

    Colour: controller and gain set; solid: meniscus on, dotted: off; × at the top: the run
    diverged or its SSE exceeds :data:`RUNAWAY_UM`;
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
            bad = np.array(r.diverged) | ~np.isfinite(sse) | (sse > RUNAWAY_UM)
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
