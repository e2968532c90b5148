"""Gain trajectories of an adaptive controller (wherever an A-NPID is shown).

Takes a duck-typed simulation result (``t`` (n,), ``gains`` {"kp", "ki", "kd"}: (n, B, 2),
``model_error`` (n, B, 2) or None, SI); axes in loop units, µm and s.
"""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["draw_gains", "draw_model_error", "plot_gains"]


def draw_gains(ax: Axes, result: Any, scale: float, j: int = 0) -> None:
    """``k_p, k_i, k_d`` of run ``j`` per axis over time, in loop units (gain / ``scale``)."""
    for name in ("kp", "ki", "kd"):
        for k, ls in ((0, "-"), (1, "--")):
            ax.plot(result.t, result.gains[name][:, j, k] / scale, ls, label=f"{name} {'xy'[k]}")
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gain (loop units)")
    ax.legend(fontsize=7, ncol=3)


def draw_model_error(ax: Axes, result: Any, j: int = 0) -> None:
    """The MIT rule's model error ``e_m`` of run ``j`` per axis, µm."""
    if result.model_error is None:
        ax.set_visible(False)
        return
    for k in (0, 1):
        ax.plot(result.t, result.model_error[:, j, k] * 1e6, label=f"e_m {'xy'[k]}")
    ax.set_ylabel("model error e_m (µm)")
    ax.set_xlabel("t (s)")
    ax.legend(fontsize=7)


def plot_gains(result: Any, scale: float, j: int = 0, title: str = "") -> Figure:
    """A-NPID gains (loop units: divided by ``scale``) and model error over time."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    draw_gains(axes[0], result, scale, j)
    draw_model_error(axes[1], result, j)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
