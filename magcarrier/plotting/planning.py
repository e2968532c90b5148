"""Fig 6: repulsive potential surface, channel and clots, planned path.

Inputs are SI (m); axes are in mm. The potential is computed by
:func:`magcarrier.planning.potential_map.potential_grid` and passed in as arrays.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from magcarrier.planning.apf import PlanResult
from magcarrier.planning.scene import Scene
from magcarrier.plotting.scene import draw_scene

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["draw_repulsive_surface", "plot_fig06_planning"]

MM = 1e3


def draw_repulsive_surface(ax: Axes, x: ArrayLike, y: ArrayLike, u: ArrayLike) -> None:
    """Fig 6A: the repulsive potential as a 3-D surface (``ax`` must be a 3-D axes).

    Parameters
    ----------
    ax : matplotlib 3-D Axes
    x, y : array_like, shape (n, n)
        Grid coordinates, m.
    u : array_like, shape (n, n)
        Potential (dimensionless); NaN where nothing is drawn (outside the channel).
    """
    ax.plot_surface(
        np.asarray(x) * MM,
        np.asarray(y) * MM,
        np.asarray(u),
        cmap="viridis",
        linewidth=0,
        antialiased=False,
        rstride=1,
        cstride=1,
    )
    ax.view_init(elev=55, azim=-65)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("U_rep (clipped)")


def plot_fig06_planning(
    scene: Scene,
    result: PlanResult,
    potential: tuple[ArrayLike, ArrayLike, ArrayLike],
    half_width: float = 1.5e-3,
) -> Figure:
    """Paper Fig 6: (A) repulsive potential surface, (B) channel and clots, (C) planned path.

    Parameters
    ----------
    scene : Scene
    result : PlanResult
        The planned path (panel C).
    potential : tuple of 3 array_like, each shape (n, n)
        ``(x, y, u)``: grid (m) and clipped potential, NaN outside the channel (panel A).
    half_width : float
        Half side of the plotted square, m.

    Returns
    -------
    Figure
    """
    import matplotlib.pyplot as plt  # lazy: matplotlib start-up

    fig = plt.figure(figsize=(14, 4.6))
    ax_a = fig.add_subplot(1, 3, 1, projection="3d")
    draw_repulsive_surface(ax_a, *potential)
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
