"""How much a planned path turns: its total turning angle and its peak curvature.

A planner's polyline has corners where a smooth path would bend. :func:`path_curvature`
resamples the path at a fixed arc-length spacing (20 µm by default) and measures the
heading change between successive chords: their sum is the total turning, and the largest
change over its local spacing is the peak curvature, so a corner counts as its angle
spread over one spacing instead of as an infinite curvature.

Examples
--------
>>> import numpy as np
>>> th = np.linspace(0.0, np.pi / 2, 400)
>>> turning, kappa = path_curvature(0.5e-3 * np.column_stack([np.cos(th), np.sin(th)]))
>>> round(kappa * 0.5e-3, 2)  # a quarter circle of radius 0.5 mm: 1 / r
1.0
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.trajectory import arc_length, resample_path
from magcarrier.validation import require_positive

__all__ = ["CURVATURE_SPACING", "path_curvature"]

CURVATURE_SPACING = 20e-6
"""Arc-length spacing at which :func:`path_curvature` resamples a path, m."""


def path_curvature(
    path: NDArray[np.float64], spacing: float = CURVATURE_SPACING
) -> tuple[float, float]:
    """Total turning and peak curvature of a polyline resampled every ``spacing``.

    Parameters
    ----------
    path : ndarray, shape (n, 2)
        Vertices, m.
    spacing : float
        Resampling step along the path, m (> 0).

    Returns
    -------
    turning : float
        Sum of the heading changes ``|Δθ|``, rad.
    peak : float
        Largest ``|Δθ| / Δs`` (``Δs`` the mean of the two chords at the vertex), 1/m;
        ``(0, 0)`` for a path of fewer than 3 vertices or of zero length.
    """
    require_positive("spacing", spacing)
    total = float(arc_length(path)[-1])
    if path.shape[0] < 3 or total <= 0:
        return 0.0, 0.0
    n = max(3, math.ceil(total / spacing) + 1)
    p = resample_path(path, n)
    d = np.diff(p, axis=0)
    th = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    dth = np.abs(np.diff(th))
    ds = np.hypot(d[:, 0], d[:, 1])
    kappa = dth / np.maximum(0.5 * (ds[1:] + ds[:-1]), 1e-12)
    return float(dth.sum()), float(kappa.max())
