"""Exact 2-D distances and their gradients: points, segments, circles.

Everything is vectorised: the functions broadcast a batch of query points or
segments ``(..., 2)`` against a set of circles ``(m, ...)`` or segments
``(k, ...)`` and return one value per pair. Distances are to the nearest point
of the surface (circle boundary, segment), not to a centre and not on a grid.
Circle distances are *signed*: negative inside the circle.

Gradients are the unit vector from the nearest surface point to the query
point (the gradient of the distance function). Where it is undefined (a point
exactly at a circle centre or exactly on a segment) the gradient returned is
zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import require, require_points

_Array = NDArray[np.float64]

__all__ = [
    "SegmentSet",
    "point_circle_distance",
    "point_segment_distance",
    "segment_circle_clearance",
    "segment_segment_distance",
    "segments_cross",
    "segments_intersect",
]


def _unit(v: NDArray[np.float64], norm: NDArray[np.float64]) -> NDArray[np.float64]:
    """``v / norm`` with zero where ``norm == 0``."""
    return v / np.where(norm > 0, norm, np.inf)[..., None]


def point_circle_distance(
    points: ArrayLike, centers: ArrayLike, radii: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed distance from points (..., 2) to circles, and its gradient.

    A circle is a degenerate segment (its centre) less its radius: this is
    :func:`point_segment_distance` to ``centers`` (shape (m, 2), m) minus ``radii``
    (shape (m,), m). Returns ``d = |p − c| − r`` (m, negative inside), shape
    (..., m), and ``grad = (p − c)/|p − c|``, shape (..., m, 2), zero at a centre.
    """
    d, grad = point_segment_distance(points, centers, centers)
    return d - np.asarray(radii, dtype=np.float64).reshape(-1), grad


def _squared_length(ab: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|ab|²`` of segment vectors (..., 2), ``inf`` for a degenerate segment (so u = 0)."""
    den = ab[..., 0] * ab[..., 0] + ab[..., 1] * ab[..., 1]
    return np.where(den > 0, den, np.inf)


def _nearest(p: _Array, a: _Array, ab: _Array, den: _Array) -> _Array:
    """Nearest points on segments ``a → a + ab`` (``den`` from :func:`_squared_length`) to ``p``."""
    ap = p - a
    num = ap[..., 0] * ab[..., 0] + ap[..., 1] * ab[..., 1]
    u = np.minimum(np.maximum(num / den, 0.0), 1.0)
    return a + u[..., None] * ab


def _nearest_on_segments(
    p: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Nearest points on segments ``a→b`` to ``p`` (all broadcast together)."""
    ab = b - a
    return _nearest(p, a, ab, _squared_length(ab))


@dataclass(frozen=True, eq=False)
class SegmentSet:
    """Segments ``a[i] → b[i]`` prepared for many distance queries (the planner's hot loop).

    Parameters
    ----------
    a, b : array_like, shape (k, 2)
        Segment end points, m (a degenerate segment ``a == b`` is a point); finite.
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]

    def __post_init__(self) -> None:
        a = require_points("a", self.a, dim=2).reshape(-1, 2)
        b = require_points("b", self.b, dim=2).reshape(-1, 2)
        require(b.shape == a.shape, "b", b, f"an array of shape {a.shape} (as a)")
        ab = b - a
        for name, v in (("a", a), ("b", b), ("_ab", ab), ("_den", _squared_length(ab))):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def distance(self, points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:func:`point_segment_distance` from points (..., 2), m, to these segments."""
        p = np.asarray(points, dtype=np.float64)[..., None, :]
        v = p - _nearest(p, self.a, self._ab, self._den)
        norm = np.hypot(v[..., 0], v[..., 1])
        return norm, _unit(v, norm)


def point_segment_distance(
    points: ArrayLike, a: ArrayLike, b: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distance from points to line segments and its gradient.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Query points, m.
    a, b : array_like, shape (k, 2)
        Segment end points, m (a degenerate segment ``a == b`` is a point).

    Returns
    -------
    d : ndarray, shape (..., k)
        Distance to the nearest point of each segment, m (>= 0).
    grad : ndarray, shape (..., k, 2)
        Unit vector from the nearest point to the query point; zero on the segment.
    """
    return SegmentSet(a, b).distance(points)


def _orientation_cross(
    p0: NDArray[np.float64],
    p1: NDArray[np.float64],
    q0: NDArray[np.float64],
    q1: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Proper crossing (interiors cross at one point) of broadcast segment pairs."""
    rx, ry = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1]
    sx, sy = q1[..., 0] - q0[..., 0], q1[..., 1] - q0[..., 1]
    d1 = sx * (p0[..., 1] - q0[..., 1]) - sy * (p0[..., 0] - q0[..., 0])
    d2 = sx * (p1[..., 1] - q0[..., 1]) - sy * (p1[..., 0] - q0[..., 0])
    d3 = rx * (q0[..., 1] - p0[..., 1]) - ry * (q0[..., 0] - p0[..., 0])
    d4 = rx * (q1[..., 1] - p0[..., 1]) - ry * (q1[..., 0] - p0[..., 0])
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def _segment_pairs(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
) -> tuple[NDArray[np.float64], ...]:
    """Two sets of segments, (n, 2) and (k, 2), as arrays broadcasting to (n, k, 2)."""
    p0, p1, q0, q1 = (np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in (p0, p1, q0, q1))
    return p0[:, None, :], p1[:, None, :], q0[None, :, :], q1[None, :, :]


def segment_segment_distance(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
) -> NDArray[np.float64]:
    """Minimum distance between every pair of segments (0 when they cross or touch).

    Parameters
    ----------
    p0, p1 : array_like, shape (n, 2)
        First set of segments, m.
    q0, q1 : array_like, shape (k, 2)
        Second set of segments, m.

    Returns
    -------
    ndarray, shape (n, k)
        Distance, m.
    """
    p0, p1, q0, q1 = _segment_pairs(p0, p1, q0, q1)
    crossing = _orientation_cross(p0, p1, q0, q1)

    def _pd(x: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]):
        v = x - _nearest_on_segments(x, a, b)
        return np.hypot(v[..., 0], v[..., 1])

    end = np.minimum(
        np.minimum(_pd(p0, q0, q1), _pd(p1, q0, q1)),
        np.minimum(_pd(q0, p0, p1), _pd(q1, p0, p1)),
    )
    return np.where(crossing, 0.0, end)


def segments_cross(p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike) -> NDArray[np.bool_]:
    """Whether segments ``p0→p1`` cross segments ``q0→q1`` (interiors, one point each).

    Touching at an end point or collinear overlap is *not* a crossing here; use
    :func:`segments_intersect` for that. Cheap (orientation tests only). Inputs as
    :func:`segment_segment_distance` (shapes (n, 2) and (k, 2), m); returns a bool
    array of shape (n, k).
    """
    return _orientation_cross(*_segment_pairs(p0, p1, q0, q1))


def segments_intersect(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
) -> NDArray[np.bool_]:
    """Whether segments ``p0→p1`` and ``q0→q1`` share a point (touching counts).

    ``segment_segment_distance(p0, p1, q0, q1) == 0``: inputs as
    :func:`segment_segment_distance` (shapes (n, 2) and (k, 2), m); returns a bool
    array of shape (n, k).
    """
    return segment_segment_distance(p0, p1, q0, q1) == 0.0


def segment_circle_clearance(
    p0: ArrayLike, p1: ArrayLike, centers: ArrayLike, radii: ArrayLike
) -> NDArray[np.float64]:
    """Signed clearance between segments and circles (negative when a segment enters one).

    Parameters
    ----------
    p0, p1 : array_like, shape (n, 2)
        Segment end points, m.
    centers : array_like, shape (m, 2)
        Circle centres, m.
    radii : array_like, shape (m,)
        Circle radii, m.

    Returns
    -------
    ndarray, shape (n, m)
        Distance from each segment to each circle's centre minus its radius, m.
    """
    p0, p1, c, _ = _segment_pairs(p0, p1, centers, centers)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    cc, a, b = np.broadcast_arrays(c, p0, p1)
    v = cc - _nearest_on_segments(cc, a, b)
    return np.hypot(v[..., 0], v[..., 1]) - r
