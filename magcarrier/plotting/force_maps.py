"""Four-coil field, ∇B² and speed maps; Eq 10 vs the exact force; the core factor.

Inputs are SI; axes in mm, mT, T²/m, mm/s.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

__all__ = ["plot_fig04b_core_factor", "plot_fig04b_maps", "plot_fig04b_model_departure"]


def plot_fig04b_maps(
    grid: ArrayLike,
    b: ArrayLike,
    grad_b2: ArrayLike,
    speed: ArrayLike,
    title: str,
    roi: float | None = None,
) -> Figure:
    """``|B|``, ``∇|B|²`` (colour = magnitude, arrows = direction) and terminal speed over a square.

    Parameters
    ----------
    grid : array_like, shape (n,)
        Coordinates along x and y (m).
    b : array_like, shape (n, n, 3)
        Field (T), index ``[ix, iy]``.
    grad_b2 : array_like, shape (n, n, 2)
        In-plane ``∇|B|²`` (T²/m).
    speed : array_like, shape (n, n)
        Terminal speed ``|F|/c`` (m/s).
    title : str
        Figure title.
    roi : float, optional
        Side of a region of interest to outline (m).
    """
    g = np.asarray(grid) * 1e3
    b = np.asarray(b)
    gr = np.asarray(grad_b2)
    sp = np.asarray(speed)
    ext = (g[0], g[-1], g[0], g[-1])
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    panels = [
        (np.linalg.norm(b, axis=-1) * 1e3, "|B| (mT)"),
        (np.linalg.norm(gr, axis=-1), "|∇B²| (T²/m)"),
        (sp * 1e3, "terminal speed (mm/s)"),
    ]
    step = max(1, len(g) // 15)
    for a, (val, lab) in zip(ax, panels, strict=True):
        im = a.imshow(val.T, origin="lower", extent=ext, cmap="viridis")
        fig.colorbar(im, ax=a, label=lab)
        a.set(xlabel="x (mm)", ylabel="y (mm)")
        if roi is not None:
            h = roi / 2 * 1e3
            a.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], "w--", lw=1)
    q = gr[::step, ::step]
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(norm == 0, 1, norm)
    gg = g[::step]
    ax[1].quiver(
        gg[:, None] * np.ones_like(gg),
        np.ones_like(gg)[:, None] * gg,
        q[..., 0],
        q[..., 1],
        color="w",
    )
    fig.suptitle(title)
    return fig


def plot_fig04b_model_departure(
    grid: ArrayLike,
    exact: ArrayLike,
    paper: ArrayLike,
    titles: Sequence[str],
) -> Figure:
    """Departure ``|F − F_paper| / max|F_paper|`` and the angle between the two forces.

    The departure is normalised by the largest paper force over the square (a local
    ratio is meaningless where the paper's force vanishes, e.g. between two opposed coils).

    Parameters
    ----------
    grid : array_like, shape (n,)
        Coordinates along x and y (m).
    exact, paper : array_like, shape (c, n, n, 2)
        Exact 2-D force and the paper's on-axis, one-coil-at-a-time force for ``c``
        current cases (N).
    titles : sequence of str, length c
        One title per case.
    """
    g = np.asarray(grid) * 1e3
    ex = np.asarray(exact)
    pp = np.asarray(paper)
    ext = (g[0], g[-1], g[0], g[-1])
    c = ex.shape[0]
    fig, ax = plt.subplots(2, c, figsize=(4.6 * c, 7.5), constrained_layout=True, squeeze=False)
    for k in range(c):
        rel = np.linalg.norm(ex[k] - pp[k], axis=-1) / np.linalg.norm(pp[k], axis=-1).max()
        cosang = np.sum(ex[k] * pp[k], -1) / (
            np.linalg.norm(ex[k], axis=-1) * np.linalg.norm(pp[k], axis=-1)
        )
        ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
        im = ax[0, k].imshow(rel.T * 100, origin="lower", extent=ext, cmap="magma")
        fig.colorbar(im, ax=ax[0, k], label="|F − F_paper| / max|F_paper| (%)")
        ax[0, k].set(title=titles[k], xlabel="x (mm)", ylabel="y (mm)")
        im = ax[1, k].imshow(ang.T, origin="lower", extent=ext, cmap="cividis")
        fig.colorbar(im, ax=ax[1, k], label="angle between forces (deg)")
        ax[1, k].set(xlabel="x (mm)", ylabel="y (mm)")
    fig.suptitle("Exact 2-D force vs the paper's on-axis, one-coil-at-a-time model (Eq 10)")
    return fig


def plot_fig04b_core_factor(z: ArrayLike, factor: ArrayLike, paper_factor: float) -> Figure:
    """Core factor ``B/B_air`` on the axis vs distance, with the paper's constant μr.

    Parameters
    ----------
    z : array_like, shape (n,)
        Distance from the face (m).
    factor : array_like, shape (n,)
        Estimated factor.
    paper_factor : float
        The paper's μr.
    """
    fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
    ax.semilogy(np.asarray(z) * 1e3, factor, label="demagnetisation estimate")
    ax.axhline(paper_factor, color="C3", ls="--", label=f"paper μr = {paper_factor:g}")
    ax.set(xlabel="distance from the coil face (mm)", ylabel="B / B_air on the axis")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return fig
