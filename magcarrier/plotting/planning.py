"""Planning figures (paper Fig 6): repulsive potential surface, channel and clots, path.

Inputs are SI (m); axes are in mm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.apf import APFParams, PlanResult, repulsive_potential
from magcarrier.planning.scene import Scene
from magcarrier.plotting.scene import draw_scene

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["figure_fig06", "plot_repulsive_surface", "potential_grid"]

MM = 1e3


def potential_grid(
    scene: Scene,
    params: APFParams,
    half_width: float = 1.5e-3,
    n: int = 121,
    cap: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Repulsive potential (Eq 18 summed as in Eq 21) on a square grid around the origin.

    Parameters
    ----------
    scene : Scene
    params : APFParams
    half_width : float
        Half side of the square, m (1.5 mm: the paper's 3 × 3 mm ROI).
    n : int
        Grid points per side.
    cap : float, optional
        Upper clip of the potential (dimensionless) for display; default: the
        potential at D = Q*/4 of a single item, ``½ η (3/Q*)²``.

    Returns
    -------
    x, y : ndarray, shape (n, n)
        Grid coordinates, m.
    u : ndarray, shape (n, n)
        Clipped repulsive potential (dimensionless).
    """
    g = np.linspace(-half_width, half_width, n)
    x, y = np.meshgrid(g, g)
    u = repulsive_potential(scene, np.stack([x, y], axis=-1), params)
    if cap is None:
        cap = 0.5 * params.eta * (3.0 / params.q_star) ** 2
    return x, y, np.minimum(u, cap)


def plot_repulsive_surface(
    ax: Axes, scene: Scene, params: APFParams, half_width: float = 1.5e-3, n: int = 121
) -> None:
    """Fig 6A: the repulsive potential as a 3-D surface (``ax`` must be a 3-D axes).

    Points outside the channel (when the scene has two edges) are not drawn.
    """
    x, y, u = potential_grid(scene, params, half_width, n)
    u = np.where(scene.inside_channel(np.stack([x, y], axis=-1)), u, np.nan)
    ax.plot_surface(
        x * MM, y * MM, u, cmap="viridis", linewidth=0, antialiased=False, rstride=1, cstride=1
    )
    ax.view_init(elev=55, azim=-65)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("U_rep (clipped)")


def figure_fig06(
    scene: Scene, result: PlanResult, params: APFParams, half_width: float = 1.5e-3, n: int = 121
) -> Figure:
    """Paper Fig 6: (A) repulsive potential surface, (B) channel and clots, (C) planned path.

    Parameters
    ----------
    scene : Scene
    result : PlanResult
        The planned path (panel C).
    params : APFParams
        The planner parameters used for the potential (panel A).
    half_width : float
        Half side of the plotted square, m.
    n : int
        Grid points per side of panel A.

    Returns
    -------
    Figure
    """
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(14, 4.6))
    ax_a = fig.add_subplot(1, 3, 1, projection="3d")
    plot_repulsive_surface(ax_a, scene, params, half_width, n)
    ax_a.set_title("(A) repulsive potential")
    ax_b = fig.add_subplot(1, 3, 2)
    draw_scene(ax_b, scene)
    ax_b.set_title("(B) channel and clots")
    ax_c = fig.add_subplot(1, 3, 3)
    draw_scene(ax_c, scene, result.path)
    ax_c.set_title(f"(C) APF path: {result.status}, {result.length * MM:.2f} mm")
    for ax in (ax_b, ax_c):
        ax.set_xlim(-half_width * MM, half_width * MM)
        ax.set_ylim(-half_width * MM, half_width * MM)
    fig.tight_layout()
    return fig
