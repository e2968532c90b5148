"""Figures of rig runs (Fig 13): trajectory among the obstacles, x(t) and y(t) vs reference.

Inputs are :class:`magcarrier.rig.dataset.RigDataset` runs (SI); axes are in mm
and s. The measured position is the tracker's estimate (what the rig knows).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from magcarrier.plotting.scene import draw_scene
from magcarrier.rig.dataset import RigDataset

__all__ = ["fig13", "plot_axes", "plot_path", "plot_run"]

MM = 1e3


def plot_path(ax: Axes, ds: RigDataset, scene: Any = None, title: str | None = None) -> None:
    """Reference and measured path of one run in the water plane (mm)."""
    if scene is not None:
        draw_scene(ax, scene, label=False, margin=True)
    ref, est = ds.xy("ref") * MM, ds.xy("est") * MM
    ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:blue", lw=1.2, label="reference")
    ax.plot(est[:, 0], est[:, 1], "-", color="tab:orange", lw=1.0, label="particle (measured)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if title:
        ax.set_title(title)


def plot_axes(ax: Axes, ds: RigDataset, title: str | None = None) -> None:
    """x(t) and y(t) of one run against the reference (mm vs s)."""
    t = ds["t_s"]
    for key, color in (("x", "tab:blue"), ("y", "tab:red")):
        ax.plot(t, ds[f"ref_{key}_m"] * MM, "--", color=color, lw=1.2, label=f"{key} reference")
        ax.plot(
            t, ds[f"est_{key}_m"] * MM, "-", color=color, lw=0.9, alpha=0.7, label=f"{key} measured"
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (mm)")
    if title:
        ax.set_title(title)


def plot_run(ds: RigDataset, scene: Any = None) -> Figure:
    """One run: path in the plane and x(t), y(t) against the reference.

    Parameters
    ----------
    ds : RigDataset
        The run.
    scene : magcarrier.planning.scene.Scene, optional
        Drawn under the path (default: the scene in the metadata).
    """
    from magcarrier.experiments.rig_tracking import dataset_scene, run_metrics

    scene = scene if scene is not None else dataset_scene(ds)
    m = run_metrics(ds, scene)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    plot_path(a, ds, scene, f"{ds.meta.get('name', ds.path.name)}: {ds.outcome}")
    a.legend(fontsize=7, loc="upper left")
    plot_axes(b, ds, f"ISE x {m['ise_x_mm2s']:.3g}, y {m['ise_y_mm2s']:.3g} mm²·s")
    b.legend(fontsize=7, ncol=2)
    return fig


def fig13(
    datasets: Sequence[RigDataset],
    scene: Any = None,
    labels: Sequence[str] | None = None,
    paper_ise: Sequence[tuple[float, float]] | None = None,
) -> Figure:
    """Fig 13: one column per run, path (top, A-C) and x(t), y(t) (bottom, D-F).

    Parameters
    ----------
    datasets : sequence of RigDataset
        The runs (e.g. at 58, 44 and 35 µm/s).
    scene : magcarrier.planning.scene.Scene, optional
        Drawn under each path (default: each run's recorded scene).
    labels : sequence of str, optional
        Column titles.
    paper_ise : sequence of (float, float), optional
        The paper's ISE (x, y) per run, mm²·s, written beside ours.
    """
    from magcarrier.experiments.rig_tracking import dataset_scene, run_metrics

    n = len(datasets)
    if n == 0:
        raise ValueError("fig13 needs at least one dataset")
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 8.4), layout="constrained", squeeze=False)
    letters = "ABCDEFGHIJKL"
    for j, ds in enumerate(datasets):
        sc = scene if scene is not None else dataset_scene(ds)
        m = run_metrics(ds, sc)
        label = labels[j] if labels else ds.meta.get("name", ds.path.name)
        plot_path(axes[0, j], ds, sc, f"({letters[j]}) {label}")
        title = f"({letters[n + j]}) ISE x {m['ise_x_mm2s']:.3g}, y {m['ise_y_mm2s']:.3g} mm²·s"
        if paper_ise is not None:
            px, py = paper_ise[j]
            title += f"\npaper: {px:g}, {py:g}"
        plot_axes(axes[1, j], ds, title)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    axes[1, 0].legend(fontsize=7, ncol=2)
    return fig
