"""Planner comparison figures: paths on the paper scene, distributions, closed loop.

Inputs are plain arrays and dicts (no experiment objects); lengths in m are drawn in mm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "COLORS",
    "draw_distribution",
    "plot_planners_closed_loop",
    "plot_planners_paths",
    "plot_planners_stats",
]

COLORS = {"apf": "tab:blue", "fmm": "tab:orange", "grid": "tab:green"}


def plot_planners_paths(scene: Any, paths: Mapping[str, np.ndarray]) -> Figure:
    """The scene (walls, clots) with each planner's path (m, drawn in mm)."""
    import matplotlib.pyplot as plt

    from magcarrier.plotting.scene import draw_scene

    fig, ax = plt.subplots(figsize=(5.5, 5))
    draw_scene(ax, scene, None, label=False, margin=True)
    for name, p in paths.items():
        p = np.asarray(p, dtype=float)
        ax.plot(p[:, 0] * 1e3, p[:, 1] * 1e3, color=COLORS.get(name), lw=1.5, label=name)
    ax.legend(loc="upper left")
    ax.set_title(f"{scene.name}: planned paths")
    return fig


def draw_distribution(ax: Axes, names: Sequence[str], values: np.ndarray, label: str) -> None:
    """Box plot of ``values`` (n_planners, n_scenes), NaNs (failed plans) left out."""
    data = [v[np.isfinite(v)] for v in np.asarray(values, dtype=float)]
    bp = ax.boxplot(data, showfliers=True, patch_artist=True)
    for patch, name in zip(bp["boxes"], names, strict=True):
        patch.set_facecolor(COLORS.get(name, "0.8"))
        patch.set_alpha(0.6)
    ax.set_xticks(range(1, len(names) + 1), list(names))
    ax.set_ylabel(label)


def plot_planners_stats(names: Sequence[str], metrics: Mapping[str, np.ndarray]) -> Figure:
    """One box-plot panel per metric (each value array of shape (n_planners, n_scenes))."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.4))
    for ax, (label, v) in zip(np.atleast_1d(axes), metrics.items(), strict=True):
        draw_distribution(ax, names, v, label)
        if "time" in label:
            ax.set_yscale("log")
    fig.tight_layout()
    return fig


def plot_planners_closed_loop(
    names: Sequence[str], controllers: Sequence[str], stats: Mapping[tuple[str, str], Mapping]
) -> Figure:
    """Success rate and mean max deviation (95 % intervals) per planner and controller.

    ``stats[(planner, controller)]`` holds ``success, success_lo, success_hi, maxdev_um,
    maxdev_lo, maxdev_hi``.
    """
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.4))
    w = 0.8 / max(1, len(controllers))
    x = np.arange(len(names))
    for k, c in enumerate(controllers):
        s = [stats.get((p, c)) for p in names]
        ok = [v is not None for v in s]
        xs = x[ok] + (k - (len(controllers) - 1) / 2) * w
        sv = [v for v in s if v is not None]
        succ = np.array([v["success"] for v in sv]) * 100
        lo = succ - np.array([v["success_lo"] for v in sv]) * 100
        hi = np.array([v["success_hi"] for v in sv]) * 100 - succ
        a1.bar(xs, succ, w, yerr=[lo, hi], capsize=3, label=c)
        md = np.array([v["maxdev_um"] for v in sv])
        mlo = md - np.array([v["maxdev_lo"] for v in sv])
        mhi = np.array([v["maxdev_hi"] for v in sv]) - md
        a2.bar(xs, md, w, yerr=[np.nan_to_num(mlo), np.nan_to_num(mhi)], capsize=3, label=c)
    for ax in (a1, a2):
        ax.set_xticks(x, list(names))
    a1.set_ylabel("success (%)")
    a1.set_ylim(0, 105)
    a2.set_ylabel("max deviation from the path (µm)")
    a1.legend()
    fig.tight_layout()
    return fig
