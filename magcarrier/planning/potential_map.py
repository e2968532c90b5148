"""The APF's repulsive potential on a square grid, the surface of Fig 6A.

:func:`potential_grid` evaluates Eq 18 summed over a scene's obstacles and walls (Eq 21,
:func:`magcarrier.planning.apf.repulsive_potential`) on a grid around the origin, clipped
from above: the potential grows without bound at an obstacle's edge, and a surface plot
would show nothing else.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from magcarrier.paper import ROI_SIZE
from magcarrier.planning.apf import APFParams, repulsive_potential
from magcarrier.planning.scene import Scene

__all__ = ["potential_grid"]


def potential_grid(
    scene: Scene,
    params: APFParams,
    half_width: float = ROI_SIZE / 2,
    n: int = 121,
    cap: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Repulsive potential (Eq 18 summed as in Eq 21) on a square grid around the origin.

    Parameters
    ----------
    scene : Scene
    params : APFParams
    half_width : float
        Half side of the square, m (default: half the paper's ROI).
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

    Examples
    --------
    >>> from magcarrier.planning.scene import Scene, scene_path
    >>> x, y, u = potential_grid(Scene.load(scene_path("paper")), APFParams(), n=5)
    >>> u.shape
    (5, 5)
    """
    g = np.linspace(-half_width, half_width, n)
    x, y = np.meshgrid(g, g)
    u = repulsive_potential(scene, np.stack([x, y], axis=-1), params)
    if cap is None:
        cap = 0.5 * params.eta * (3.0 / params.q_star) ** 2
    return x, y, np.minimum(u, cap)
