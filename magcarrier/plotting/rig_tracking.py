"""Figures of rig runs (Fig 13): path among the obstacles, x(t)/y(t) against the reference
with a fitted lag model, the controller's gains over time, and the ISE against the speed
of the counterfactual loops beside the paper's runs and ours (drawn for
:mod:`magcarrier.reporting.sections.rig_tracking`, and one run's for ``rig replay --plot``).

Takes plain arrays or duck-typed run results (anything with the attributes named
below, e.g. :class:`magcarrier.experiments.rig_tracking.RunAnalysis`); imports no
experiment or rig module. Inputs are SI (m, s); axes are in mm and s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from magcarrier.plotting.scene import draw_scene

__all__ = [
    "draw_axes_vs_time",
    "draw_gains",
    "draw_path",
    "plot_fig13_gains",
    "plot_fig13_mechanism",
    "plot_fig13_rig_tracking",
    "plot_run",
]

MM = 1e3
_LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWX"


def draw_path(
    ax: Axes, ref: ArrayLike, pos: ArrayLike, scene: Any = None, title: str | None = None
) -> None:
    """Reference (n, 2) and measured path (n, 2), m, in the water plane (axes in mm)."""
    if scene is not None:
        draw_scene(ax, scene, label=False, margin=True)
    r, p = np.asarray(ref) * MM, np.asarray(pos) * MM
    ax.plot(r[:, 0], r[:, 1], "--", color="tab:blue", lw=1.2, label="reference")
    ax.plot(p[:, 0], p[:, 1], "-", color="tab:orange", lw=1.0, label="particle (measured)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if title:
        ax.set_title(title, fontsize=9)


def draw_axes_vs_time(
    ax: Axes,
    t: ArrayLike,
    ref: ArrayLike,
    pos: ArrayLike,
    model: ArrayLike | None = None,
    title: str | None = None,
) -> None:
    """x(t), y(t) against the reference (mm vs s); ``model`` (n, 2) dotted, if given."""
    t = np.asarray(t)
    r, p = np.asarray(ref) * MM, np.asarray(pos) * MM
    m = None if model is None else np.asarray(model) * MM
    for k, (name, color) in enumerate((("x", "tab:blue"), ("y", "tab:red"))):
        ax.plot(t, r[:, k], "--", color=color, lw=1.2, label=f"{name} reference")
        ax.plot(t, p[:, k], "-", color=color, lw=0.9, alpha=0.7, label=f"{name} measured")
        if m is not None:
            ax.plot(t, m[:, k], ":", color="k", lw=0.9, label="lag model" if k == 0 else None)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (mm)")
    if title:
        ax.set_title(title, fontsize=9)


def draw_gains(
    ax: Axes, t: ArrayLike, gains: dict[str, ArrayLike], title: str | None = None
) -> None:
    """Each gain (n, 2 axes) relative to its start, % (``kp``, ``ki``, ``kd``; zero starts skipped)."""
    t = np.asarray(t)
    for name, ls in (("kp", "-"), ("ki", "--"), ("kd", ":")):
        if name not in gains:
            continue
        g = np.asarray(gains[name], dtype=float)
        for k in (0, 1):
            g0 = g[0, k]
            if not np.isfinite(g0) or g0 == 0:
                continue
            ax.plot(t, (g[:, k] / g0 - 1) * 100, ls, lw=1, label=f"{name} {'xy'[k]}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gain − start (%)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)


def plot_fig13_rig_tracking(runs: Sequence[Any], title: str | None = None) -> Figure:
    """Fig 13: one column per run, path (top) and x(t), y(t) with the lag model (bottom).

    Parameters
    ----------
    runs : sequence
        Objects with ``t`` (n,), ``ref``, ``pos``, ``model`` (n, 2) m, ``scene``
        (or None), ``speed`` m/s, ``state``, ``ise`` (2,) m²·s, ``lag.tau`` s and
        ``paper_ise`` ((x, y) mm²·s or None).
    title : str, optional
        Figure title.
    """
    n = len(runs)
    if n == 0:
        raise ValueError("plot_fig13_rig_tracking needs at least one run")
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 8.4), layout="constrained", squeeze=False)
    for j, r in enumerate(runs):
        state = "" if r.state == "complete" else f" [{r.state}]"
        draw_path(
            axes[0, j], r.ref, r.pos, r.scene, f"({_LETTERS[j]}) {r.speed * 1e6:.0f} µm/s{state}"
        )
        ise = np.asarray(r.ise) * 1e6
        sub = (
            f"({_LETTERS[n + j]}) ISE x {ise[0]:.3g}, y {ise[1]:.3g} mm²·s; lag τ {r.lag.tau:.2g} s"
        )
        if r.paper_ise is not None:
            sub += f"\npaper: {r.paper_ise[0]:g}, {r.paper_ise[1]:g} mm²·s"
        draw_axes_vs_time(axes[1, j], r.t, r.ref, r.pos, r.model, sub)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    axes[1, 0].legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_fig13_gains(runs: Sequence[Any]) -> Figure:
    """The adaptive gains of each run relative to their start (one panel per run).

    ``runs``: objects with ``gains_t`` (m,), ``gains`` ({"kp", "ki", "kd"}: (m, 2)),
    ``speed`` m/s and ``group``.
    """
    n = len(runs)
    if n == 0:
        raise ValueError("plot_fig13_gains needs at least one run")
    fig, axes = plt.subplots(1, n, figsize=(4.4 * n, 3.4), layout="constrained", squeeze=False)
    for ax, r in zip(axes[0], runs, strict=True):
        draw_gains(ax, r.gains_t, r.gains, f"{r.group}, {r.speed * 1e6:.0f} µm/s")
    return fig


_LOOP_STYLE = {"square": ("tab:orange", "o", "square law (force ∝ I²)"),
               "linear": ("tab:blue", "s", "linear (force ∝ output)")}  # fmt: skip


def plot_fig13_mechanism(mech: Any, rig: Sequence[tuple[str, Sequence[Any]]] = ()) -> Figure:
    """ISE x + y against the speed, log-log: (A) over the run, (B) over a fixed duration.

    Parameters
    ----------
    mech : object
        The counterfactual runs, like :class:`magcarrier.experiments.fig13_mechanism.Result`:
        ``speeds`` (S,) m/s, ``durations`` (S,) s, ``ise[loop]`` (S, K, 2) m²·s,
        ``predicted[loop]`` (S,) m²·s, ``exponents[(loop, measure)].value``,
        ``params.fixed_duration`` s, ``fixed(loop)`` (S, K) m²·s, and ``paper`` with
        ``speeds`` (n,) m/s and ``total`` (n,) m²·s.
    rig : sequence of (str, sequence)
        Labelled groups of rig runs, each with ``speed`` m/s, ``ise`` (2,) m²·s and
        ``duration`` s.

    Returns
    -------
    Figure
        Seed means with their range, the loop equations' prediction (line), the paper's runs
        (panel A: the paper gives run totals only) and the rig runs (both panels).
    """
    t0 = mech.params.fixed_duration
    v = np.asarray(mech.speeds) * 1e6
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    for ax, measure in zip(axes, ("total", "fixed"), strict=True):
        scale = 1.0 if measure == "total" else t0 / np.asarray(mech.durations)
        for loop, (color, marker, label) in _LOOP_STYLE.items():
            vals = (
                np.sum(mech.ise[loop], axis=-1) if measure == "total" else mech.fixed(loop)
            ) * MM**2
            mean = vals.mean(axis=1)
            err = np.vstack([mean - vals.min(axis=1), vals.max(axis=1) - mean])
            n = mech.exponents[(loop, measure)].value
            ax.errorbar(
                v, mean, yerr=err, fmt=marker, color=color, ms=5, label=f"{label}: v^{n:.2f}"
            )
            ax.plot(v, np.asarray(mech.predicted[loop]) * scale * MM**2, "--", color=color, lw=1)
        for (name, runs), marker in zip(rig, "^vD<>", strict=False):
            rv = np.array([r.speed for r in runs]) * 1e6
            tot = np.array([float(np.sum(r.ise)) for r in runs]) * MM**2
            if measure == "fixed":
                tot = tot * t0 / np.array([r.duration for r in runs])
            ax.plot(rv, tot, marker, color="tab:green", mfc="none", label=f"simulated rig: {name}")
        if measure == "total":
            ax.plot(np.asarray(mech.paper.speeds) * 1e6, np.asarray(mech.paper.total) * MM**2,
                    "k*", ms=9, label="paper (Fig 13D-F)")  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("average reference speed (µm/s)")
        ax.set_ylabel("ISE x + y (mm²·s)")
        title = "over the run (duration ∝ 1/v)" if measure == "total" else f"over a fixed {t0:g} s"
        ax.set_title(f"({'AB'[measure == 'fixed']}) {title}; dashed: loop equations", fontsize=9)
        ax.legend(fontsize=7)
    return fig


def plot_run(
    t: ArrayLike,
    ref: ArrayLike,
    pos: ArrayLike,
    scene: Any = None,
    title: str = "",
    subtitle: str = "",
) -> Figure:
    """One run: path in the plane and x(t), y(t) against the reference.

    Parameters
    ----------
    t : array_like, shape (n,)
        Frame times, s.
    ref, pos : array_like, shape (n, 2)
        Reference and measured position, m.
    scene : magcarrier.planning.scene.Scene, optional
        Drawn under the path.
    title, subtitle : str
        Titles of the path and time panels.
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    draw_path(a, ref, pos, scene, title)
    a.legend(fontsize=7, loc="upper left")
    draw_axes_vs_time(b, t, ref, pos, None, subtitle)
    b.legend(fontsize=7, ncol=2)
    return fig
