"""Drawing a scene: channel edges, clots, start, goal and a path, into given axes.

Inputs are SI (m); axes are in mm. Used by every figure that shows the scene.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.patches import Circle
from numpy.typing import ArrayLike

from magcarrier.planning.scene import Scene

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = ["draw_scene"]

MM = 1e3


def draw_scene(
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
