"""Figures of the coil field, the Eq 9 fit and the four-coil force maps (Figs 3, 4, 4b).

Inputs are SI; axes are in mm, mT, T²/m, µN or mm/s as labelled.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from magcarrier.physics.eq9_fit import CubicFit

__all__ = [
    "plot_core_factor",
    "plot_fig3",
    "plot_fig4",
    "plot_model_departure",
    "plot_plane_maps",
]


def plot_fig3(z: ArrayLike, b: ArrayLike, db_dz: ArrayLike, current: float) -> Figure:
    """Fig 3 A–C: ``B``, ``∂B/∂x`` and ``∂(B²)/∂x`` on the coil axis.

    Parameters
    ----------
    z : array_like, shape (n,)
        Distance from the coil face (m).
    b : array_like, shape (n,)
        Axial field (T).
    db_dz : array_like, shape (n,)
        Its derivative along the axis, away from the coil (T/m).
    current : float
        The current (A), for the title.
    """
    z = np.asarray(z)
    b = np.asarray(b)
    db = np.asarray(db_dz)
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    ax[0].plot(z * 1e3, b * 1e3)
    ax[0].set(xlabel="x (mm)", ylabel="B (mT)", title="(A) B on the axis")
    ax[1].plot(z * 1e3, db)
    ax[1].set(xlabel="x (mm)", ylabel="∂B/∂x (T/m)", title="(B) ∇B")
    ax[2].plot(z * 1e3, 2 * b * db)
    ax[2].set(xlabel="x (mm)", ylabel="∂(B²)/∂x (T²/m)", title="(C) ∇(B²)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"Eq 8 at I = {current:g} A (x away from the coil face)")
    return fig


def plot_fig4(fit: CubicFit, paper_coeffs: Sequence[float]) -> Figure:
    """Fig 4: Eq 8 samples of ``|∂B̃²/∂x|``, our cubic, the paper's Eq 9, and residuals.

    Parameters
    ----------
    fit : CubicFit
        Our fit (SI).
    paper_coeffs : sequence of 4 float
        Eq 9 as printed (mT²/mm, x in mm), highest power first.
    """
    xm = fit.x * 1e3
    fig, ax = plt.subplots(
        2, 1, figsize=(6.5, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax[0].plot(xm, fit.y * 1e3, "k.", ms=3, label="Eq 8 (1 A)")
    ax[0].plot(xm, fit(fit.x) * 1e3, "C0-", label="our cubic")
    ax[0].plot(xm, np.polyval(paper_coeffs, xm), "C3--", label="paper Eq 9")
    ax[0].set(ylabel="|∂B̃²/∂x| (mT²/mm)", title=f"Fig 4: cubic fit, R² = {fit.r2:.4f}")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].plot(xm, fit.residuals * 1e3, "C0-")
    ax[1].set(xlabel="x (mm)", ylabel="residual (mT²/mm)")
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_plane_maps(
    grid: ArrayLike,
    b: ArrayLike,
    grad_b2: ArrayLike,
    speed: ArrayLike,
    title: str,
    roi: float | None = None,
) -> Figure:
    """|B|, ∇|B|² (colour = magnitude, arrows = direction) and terminal speed over a square.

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


def plot_model_departure(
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


def plot_core_factor(z: ArrayLike, factor: ArrayLike, paper_factor: float) -> Figure:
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
