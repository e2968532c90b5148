"""Fig 8 figures: tracking in the scene and x(t)/y(t) against the reference.

Inputs are duck-typed simulation results (``t`` (n,), ``ref``/``pos`` (n, B, 2), SI) and
tests (``label``, ``gains``, ``speed`` m/s, ``result``, ``metrics.ise`` (B, 2) m²·s); axes
in mm and s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from magcarrier.plotting.scene import draw_scene

__all__ = ["draw_axes_vs_time", "draw_tracking", "plot_fig08_tracking"]

MM = 1e3


def draw_tracking(ax: Axes, scene: Any, result: Any, j: int = 0, title: str = "") -> None:
    """Scene, reference path and the particle's actual path of run ``j`` (axes in mm)."""
    draw_scene(ax, scene, None, label=False)
    ref = result.ref[:, j]
    pos = result.pos[:, j]
    ax.plot(ref[:, 0] * MM, ref[:, 1] * MM, "--", color="tab:blue", lw=1.2, label="reference")
    ax.plot(pos[:, 0] * MM, pos[:, 1] * MM, "-", color="tab:orange", lw=1.2, label="particle")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)


def draw_axes_vs_time(ax: Axes, result: Any, j: int = 0, title: str = "") -> None:
    """x(t) and y(t) of run ``j`` against the reference (mm vs s)."""
    t = result.t
    for k, (name, color) in enumerate((("x", "tab:red"), ("y", "tab:green"))):
        ax.plot(t, result.ref[:, j, k] * MM, "--", color=color, lw=1, label=f"{name} ref")
        ax.plot(t, result.pos[:, j, k] * MM, "-", color=color, lw=1.2, label=f"{name}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (mm)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)


def plot_fig08_tracking(
    scene: Any, tests: Sequence[Any], paper_ise: dict[str, tuple[float, float]]
) -> Figure:
    """Fig 8: tracking (A–C) and x/y against time (D–F) with ISEs, ours and the paper's (mm²·s)."""
    fig, axes = plt.subplots(2, len(tests), figsize=(4.2 * len(tests), 7.5))
    axes = np.atleast_2d(axes)
    for i, test in enumerate(tests):
        ise = test.metrics.ise[0] * 1e6
        px, py = paper_ise[test.label]
        draw_tracking(
            axes[0, i],
            scene,
            test.result,
            title=f"{test.label}: {test.gains} gains, {test.speed * 1e6:.0f} µm/s",
        )
        draw_axes_vs_time(
            axes[1, i],
            test.result,
            title=(f"{'DEF'[i]}: ISE x {ise[0]:.3g}, y {ise[1]:.3g} mm²·s\n(paper {px:g}, {py:g})"),
        )
    fig.tight_layout()
    return fig
