"""Grid search with clearance: Dijkstra on an 8-connected occupancy grid, then string pulling.

Beside the potential field (:mod:`magcarrier.planning.apf`) and fast marching
(:mod:`magcarrier.planning.fmm`), all returning the same
:class:`~magcarrier.planning.apf.PlanResult`.

* **Grid** (:func:`occupancy_grid`, shared with fast marching): cell centres every
  ``cell`` m over the scene's bounding box (edges, obstacles, start and goal) plus
  ``pad``, the particle radius, ``margin`` and two cells (room to pass round the
  outermost item), cut at the reservoir's walls; a cell is free when its exact clearance
  (:meth:`Scene.clearance`) is at least the particle radius plus ``margin`` and it lies
  inside the channel and the reservoir (:meth:`Scene.inside_reservoir`). A start or goal
  whose own cell is not free (nearer a wall than the margin) enters the grid by the
  nearest free cell a clear straight segment reaches (:func:`entry_cell`).
* **Search**: :func:`scipy.sparse.csgraph.dijkstra` from the start cell over the free
  cells (8 neighbours; an edge's cost is its length times
  ``1 + clearance_weight·max(0, 1 - c/clearance_scale)`` at its far cell, ``c`` the
  clearance beyond the particle radius), so the search trades length against distance
  to the walls. A* would expand fewer cells, but scipy's compiled Dijkstra over a
  ~10⁵-cell grid already runs in a few ms and needs no heuristic.
* **Path**: the start, the cell chain, the goal; then greedy string pulling: from each
  anchor the farthest later vertex whose straight segment keeps the cell chain's own
  smallest clearance less half a cell (and at least the particle radius; exact segment
  clearance, every candidate checked at once) becomes the next anchor, so shortcuts do
  not narrow the bottleneck the search chose by more than half a cell; the pulled
  path is densified (a point every cell) and pulled again ``refine`` times, which moves
  its corners off the cell centres toward the taut path. With
  ``clearance_weight = 0`` this approximates the shortest path at ``margin`` (pulling
  over grid vertices, not an any-angle search: around a 0.3 mm clot it is 2.6 % longer
  than the tangent–arc–tangent closed form; ``tests/test_planners_grid_fmm.py``).

Status: ``"reached"`` with a collision-free path inside the reservoir (checked
exactly), or ``"no_path"`` when start and goal are not connected in the free grid (or
the start or goal reaches no free cell).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.apf import PlanResult
from magcarrier.planning.geometry import (
    segment_circle_clearance,
    segment_segment_distance,
    segments_cross,
)
from magcarrier.planning.scene import RESERVOIR_HALF_WIDTH, Scene
from magcarrier.planning.trajectory import arc_length
from magcarrier.validation import require_int, require_positive

__all__ = [
    "Grid",
    "GridParams",
    "clearance_field",
    "entry_cell",
    "no_path",
    "occupancy_grid",
    "plan",
    "segment_clearances",
    "string_pull",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GridParams:
    """Parameters of the grid search.

    Parameters
    ----------
    cell : float
        Grid spacing, m (> 0); default 10 µm (a tenth of the particle diameter).
    margin : float
        Clearance kept beyond the particle radius by every cell and segment, m (>= 0);
        default 10 µm.
    clearance_weight : float
        Extra relative cost of an edge at zero clearance (>= 0); default 2 (an edge
        touching the margin costs three times its length). 0: shortest path.
    clearance_scale : float
        Clearance beyond which an edge pays no extra cost, m (> 0); default 100 µm.
    pad : float
        Margin added around the scene's bounding box, m (>= 0); default 50 µm.
    max_cells : int
        Largest grid (cells) allowed; the spacing grows to fit (>= 100); default 400 000.
    refine : int
        Passes of densify-and-pull after the first string pulling (>= 0); default 2.
    """

    cell: float = 10e-6
    margin: float = 10e-6
    clearance_weight: float = 2.0
    clearance_scale: float = 100e-6
    pad: float = 50e-6
    max_cells: int = 400_000
    refine: int = 2

    def __post_init__(self) -> None:
        require_positive("cell", self.cell)
        require_positive("margin", self.margin, allow_zero=True)
        require_int("refine", self.refine, minimum=0, maximum=20)
        require_positive("clearance_weight", self.clearance_weight, allow_zero=True)
        require_positive("clearance_scale", self.clearance_scale)
        require_positive("pad", self.pad, allow_zero=True)
        require_int("max_cells", self.max_cells, minimum=100)


@dataclass(frozen=True, eq=False)
class Grid:
    """Occupancy grid of a scene.

    Parameters
    ----------
    x, y : ndarray, shape (nx,), (ny,)
        Cell-centre coordinates, m.
    clearance : ndarray, shape (ny, nx)
        Exact clearance of each cell centre to the nearest obstacle surface or edge, m.
    free : ndarray of bool, shape (ny, nx)
        Cells the particle centre may occupy (clearance >= radius + margin, inside the
        channel).
    cell : float
        Spacing, m.
    """

    x: Array
    y: Array
    clearance: Array
    free: NDArray[np.bool_]
    cell: float

    def index(self, p: Array) -> tuple[int, int]:
        """``(row, col)`` of the cell nearest to point ``p`` (m), clipped to the grid."""
        j = int(np.clip(round((p[0] - self.x[0]) / self.cell), 0, self.x.size - 1))
        i = int(np.clip(round((p[1] - self.y[0]) / self.cell), 0, self.y.size - 1))
        return i, j

    def point(self, i: int | NDArray, j: int | NDArray) -> Array:
        """Cell centre(s) of ``(row, col)``, m, shape (..., 2)."""
        return np.stack(np.broadcast_arrays(self.x[j], self.y[i]), axis=-1)


def occupancy_grid(scene: Scene, cell: float, margin: float, pad: float, max_cells: int) -> Grid:
    """The occupancy grid of ``scene`` (see the module docstring).

    Parameters
    ----------
    scene : Scene
    cell : float
        Requested spacing, m; enlarged when the box would need more than ``max_cells``.
    margin : float
        Clearance beyond the particle radius a free cell keeps, m.
    pad : float
        Margin around the bounding box, m, beyond the particle radius, ``margin`` and two
        cells (room to pass the outermost item); the grid ends at the reservoir's walls.
    max_cells : int
        Largest number of cells.

    Returns
    -------
    Grid
    """
    pts = [scene.start[None], scene.goal[None], *scene.edges]
    if scene.obstacles:
        r = scene.radii[:, None]
        pts += [scene.centers - r, scene.centers + r]
    allp = np.concatenate(pts)
    # room for a path around the outermost item: the particle, the margin and two cells
    # beyond the bounding box and the pad, but not beyond the reservoir (where clipped, the
    # first cells lie on the limit of the particle's centre)
    grow = pad + scene.particle_radius + margin + 2.0 * cell
    limit = RESERVOIR_HALF_WIDTH - scene.particle_radius
    lo = np.maximum(allp.min(axis=0) - grow, -limit)
    hi = np.minimum(allp.max(axis=0) + grow, limit)
    span = hi - lo
    cell = max(cell, math.sqrt(span[0] * span[1] / max_cells))
    nx, ny = (math.ceil(s / cell) + 1 for s in span)
    x = lo[0] + cell * np.arange(nx)
    y = lo[1] + cell * np.arange(ny)
    xx, yy = np.meshgrid(x, y)
    clear = clearance_field(scene, xx, yy)
    free = clear >= scene.particle_radius + margin
    # a start or goal whose own cell lies beyond the reservoir's limit enters the grid by
    # a neighbour (entry_cell)
    pts_xy = np.stack([xx, yy], axis=-1)
    free &= scene.inside_channel(pts_xy) & scene.inside_reservoir(pts_xy)
    return Grid(x, y, clear, free, cell)


def entry_cell(
    grid: Grid, scene: Scene, p: Array, usable: NDArray[np.bool_], margin: float
) -> tuple[int, int] | None:
    """The cell a path from (or to) point ``p`` enters the grid by, or None.

    ``p``'s own cell when it is ``usable``; else the nearest usable cell within
    ``2·margin`` and two cells of it that a straight segment from ``p`` reaches with the
    particle's clearance (a start the scene allows may lie closer than the planner's
    margin to a wall: it leaves it along that segment).

    Parameters
    ----------
    grid : Grid
    scene : Scene
    p : ndarray, shape (2,)
        Start or goal, m.
    usable : ndarray of bool, shape (ny, nx)
        Cells a path may use (free cells; for fast marching, those the front reached).
    margin : float
        The planner's clearance beyond the particle radius, m.

    Returns
    -------
    tuple of int or None
        ``(row, col)``.
    """
    i0, j0 = grid.index(p)
    if usable[i0, j0]:
        return i0, j0
    w = min(math.ceil(2.0 * margin / grid.cell) + 2, 32)
    ii, jj = np.mgrid[max(i0 - w, 0) : i0 + w + 1, max(j0 - w, 0) : j0 + w + 1]
    ii, jj = ii.ravel(), jj.ravel()
    keep = (ii < grid.y.size) & (jj < grid.x.size)
    ii, jj = ii[keep], jj[keep]
    keep = usable[ii, jj]
    ii, jj = ii[keep], jj[keep]
    if not ii.size:
        return None
    cells = grid.point(ii, jj)
    order = np.argsort(np.hypot(*(cells - p).T), kind="stable")
    clear = segment_clearances(scene, np.broadcast_to(p, cells.shape), cells)
    for k in order:
        if clear[k] >= scene.particle_radius and not scene.leaves_channel(np.stack([p, cells[k]])):
            return int(ii[k]), int(jj[k])
    return None


def clearance_field(scene: Scene, xx: Array, yy: Array) -> Array:
    """:meth:`Scene.clearance` on a grid, one item at a time (no (points, items) temporaries).

    Parameters
    ----------
    scene : Scene
    xx, yy : ndarray, shape (ny, nx)
        Point coordinates, m.

    Returns
    -------
    ndarray, shape (ny, nx)
        Distance to the nearest obstacle surface or edge segment, m (negative inside an
        obstacle; ``inf`` in an empty scene). Equal to ``scene.clearance`` (tested).
    """
    out = np.full(xx.shape, np.inf)
    for (cx, cy), r in zip(scene.centers, scene.radii, strict=True):
        np.minimum(out, np.hypot(xx - cx, yy - cy) - r, out=out)
    a, b, _ = scene.segments
    for (ax, ay), (bx, by) in zip(a, b, strict=True):
        ux, uy = bx - ax, by - ay
        den = ux * ux + uy * uy
        dx, dy = xx - ax, yy - ay
        if den > 0:
            t = np.clip((dx * ux + dy * uy) / den, 0.0, 1.0)
            dx -= t * ux
            dy -= t * uy
        np.minimum(out, np.hypot(dx, dy), out=out)
    return out


def segment_clearances(scene: Scene, p0: Array, p1: Array) -> Array:
    """Exact clearance of each segment ``p0[k] → p1[k]`` (shapes (n, 2), m), shape (n,).

    ``-inf`` where the segment crosses one of the channel's open ends.
    """
    out = np.full(p0.shape[0], np.inf)
    if scene.radii.size:
        out = np.minimum(out, segment_circle_clearance(p0, p1, scene.centers, scene.radii).min(1))
    a, b, _ = scene.segments
    if a.size:
        out = np.minimum(out, segment_segment_distance(p0, p1, a, b).min(axis=1))
    ea, eb = scene.ends
    if ea.size:
        out = np.where(segments_cross(p0, p1, ea, eb).any(axis=1), -np.inf, out)
    return out


def string_pull(scene: Scene, path: Array, clearance: float) -> Array:
    """Greedy shortcutting of a polyline keeping every segment's clearance >= ``clearance``.

    Parameters
    ----------
    scene : Scene
    path : ndarray, shape (n, 2)
        Collision-free polyline, m.
    clearance : float
        Smallest clearance a new segment may have, m.

    Returns
    -------
    ndarray, shape (k, 2)
        Subset of the vertices (first and last kept), m.
    """
    keep = [0]
    i, n = 0, path.shape[0]
    while i < n - 1:
        cand = np.arange(i + 1, n)
        ok = segment_clearances(scene, np.repeat(path[i : i + 1], cand.size, 0), path[cand])
        good = cand[ok >= clearance]
        j = int(good.max()) if good.size else i + 1
        keep.append(j)
        i = j
    return path[keep]


def _neighbours() -> tuple[NDArray[np.int_], NDArray[np.int_], Array]:
    di = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    dj = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    return di, dj, np.hypot(di, dj)


def _graph(grid: Grid, scene: Scene, params: GridParams):
    import scipy.sparse as sp

    ny, nx = grid.free.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    c = np.clip(grid.clearance - scene.particle_radius, 0.0, None)
    factor = 1.0 + params.clearance_weight * np.clip(1.0 - c / params.clearance_scale, 0.0, 1.0)
    rows, cols, vals = [], [], []
    for di, dj, length in zip(*_neighbours(), strict=True):
        i0, i1 = max(0, -di), ny - max(0, di)
        j0, j1 = max(0, -dj), nx - max(0, dj)
        a = (slice(i0, i1), slice(j0, j1))
        b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
        ok = grid.free[a] & grid.free[b]
        if di and dj:  # a diagonal move must not cut a blocked corner
            ok &= grid.free[i0 + di : i1 + di, j0:j1] & grid.free[i0:i1, j0 + dj : j1 + dj]
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        vals.append(length * grid.cell * factor[b][ok])
    n = ny * nx
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )


def plan(scene: Scene, params: GridParams | None = None) -> PlanResult:
    """Plan ``scene.start`` → ``scene.goal`` by Dijkstra on the occupancy grid.

    Parameters
    ----------
    scene : Scene
    params : GridParams, optional
        Default ``GridParams()``.

    Returns
    -------
    PlanResult
        ``status`` ``"reached"`` (path checked collision-free, exactly) or ``"no_path"``;
        ``iterations`` is the number of free cells searched.
    """
    from scipy.sparse.csgraph import dijkstra

    params = GridParams() if params is None else params
    t0 = time.perf_counter()
    grid = occupancy_grid(scene, params.cell, params.margin, params.pad, params.max_cells)
    s = entry_cell(grid, scene, scene.start, grid.free, params.margin)
    g = entry_cell(grid, scene, scene.goal, grid.free, params.margin)
    nx = grid.x.size
    n_free = int(grid.free.sum())
    need = scene.particle_radius + params.margin
    if s is None or g is None:
        which = "start" if s is None else "goal"
        return no_path(scene, t0, n_free, f"the {which} reaches no cell free at the margin")
    graph = _graph(grid, scene, params)
    si, gi = s[0] * nx + s[1], g[0] * nx + g[1]
    dist, pred = dijkstra(graph, indices=si, return_predecessors=True)
    if not np.isfinite(dist[gi]):
        return no_path(scene, t0, n_free, "start and goal are not connected in the free grid")
    chain = [gi]
    while chain[-1] != si:
        chain.append(int(pred[chain[-1]]))
    chain = np.array(chain[::-1])
    cells = grid.point(chain // nx, chain % nx)
    path = np.vstack([scene.start, cells[1:-1], scene.goal])
    # the start/goal may sit off their cells' centres: keep the path's first/last
    # segments only if they are clear, else go through the cell centre
    if segment_clearances(scene, path[:1], path[1:2])[0] < need:
        path = np.vstack([scene.start, cells[:1], path[1:]])
    if segment_clearances(scene, path[-2:-1], path[-1:])[0] < need:
        path = np.vstack([path[:-1], cells[-1:], path[-1:]])
    # shortcuts may dip half a cell below the chain's bottleneck (never below the
    # particle radius): without that slack a chain tangent to a clot cannot be pulled
    # past the tangent point
    level = max(scene.particle_radius, _min_clear(scene, path) - 0.5 * grid.cell)
    path = string_pull(scene, path, level)
    for _ in range(params.refine):  # densify and pull again: corners move off the grid
        path = string_pull(scene, _densify(path, grid.cell), level)
    return _result(scene, path, t0, n_free, "goal reached")


def _densify(path: Array, spacing: float) -> Array:
    """The polyline with points inserted every ``spacing`` m (vertices kept)."""
    out = [path[:1]]
    for a, b in itertools.pairwise(path):
        k = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing))
        out.append(a + (b - a) * (np.arange(1, k + 1)[:, None] / k))
    return np.concatenate(out)


def _min_clear(scene: Scene, path: Array) -> float:
    return float(segment_clearances(scene, path[:-1], path[1:]).min(initial=np.inf))


def no_path(scene: Scene, t0: float, n: int, message: str) -> PlanResult:
    """The ``"no_path"`` result: the start alone, ``n`` iterations, time since ``t0``."""
    return PlanResult(
        status="no_path",
        path=scene.start[None].copy(),
        iterations=n,
        wall_time_s=time.perf_counter() - t0,
        length=0.0,
        min_clearance=float(scene.clearance(scene.start)),
        message=message,
    )


def _result(scene: Scene, path: Array, t0: float, n: int, message: str) -> PlanResult:
    clear = scene.path_clearance(path)
    inside = bool(scene.inside_reservoir(path).all())
    ok = clear >= scene.particle_radius and not scene.leaves_channel(path) and inside
    if not ok:
        message = (
            f"path collides (clearance {clear:g} m)" if inside else "path leaves the reservoir"
        )
    return PlanResult(
        status="reached" if ok else "no_path",
        path=path,
        iterations=n,
        wall_time_s=time.perf_counter() - t0,
        length=float(arc_length(path)[-1]),
        min_clearance=clear,
        message=message,
    )
