"""Planning figures (paper Fig 6): repulsive potential surface, channel and clots, path.

Inputs are SI (m); axes are in mm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.patches import Circle
from numpy.typing import ArrayLike, NDArray

from magcarrier.planner import APFParams, PlanResult, repulsive_potential
from magcarrier.scene import Scene

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["figure_fig06", "plot_repulsive_surface", "plot_scene", "potential_grid"]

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


def plot_scene(
    ax: Axes,
    scene: Scene,
    path: ArrayLike | None = None,
    *,
    label: bool = True,
    margin: bool = False,
) -> None:
    """Draw the channel edges, clots, start, goal and optionally a path (axes in mm).

    Parameters
    ----------
    ax : matplotlib Axes
    scene : Scene
    path : array_like, shape (n, 2), optional
        Path to draw, m.
    label : bool
        Add a legend.
    margin : bool
        Also draw each clot inflated by the particle radius (dotted): the centre of a
        particle that touches the clot lies on that circle.
    """
    for i, e in enumerate(scene.edges):
        ax.plot(e[:, 0] * MM, e[:, 1] * MM, "k-", lw=2, label="edges" if i == 0 else None)
    for i, o in enumerate(scene.obstacles):
        ax.add_patch(
            Circle(
                o.center * MM,
                o.radius * MM,
                color="firebrick",
                alpha=0.8,
                label="clots" if i == 0 else None,
            )
        )
        if margin:
            ax.add_patch(
                Circle(
                    o.center * MM,
                    (o.radius + scene.particle_radius) * MM,
                    fill=False,
                    ls=":",
                    color="firebrick",
                )
            )
    if path is not None:
        p = np.asarray(path)
        ax.plot(p[:, 0] * MM, p[:, 1] * MM, "-", color="tab:blue", lw=1.5, label="APF path")
    ax.plot(*(scene.start * MM), "o", color="tab:green", ms=7, label="start")
    ax.plot(*(scene.goal * MM), "*", color="gold", mec="k", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if label:
        ax.legend(loc="upper left", fontsize=7)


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
    plot_scene(ax_b, scene)
    ax_b.set_title("(B) channel and clots")
    ax_c = fig.add_subplot(1, 3, 3)
    plot_scene(ax_c, scene, result.path)
    ax_c.set_title(f"(C) APF path: {result.status}, {result.length * MM:.2f} mm")
    for ax in (ax_b, ax_c):
        ax.set_xlim(-half_width * MM, half_width * MM)
        ax.set_ylim(-half_width * MM, half_width * MM)
    fig.tight_layout()
    return fig
