"""Fast-marching planner on the scene's distance field (scikit-fmm).

After Belharet, Folio & Ferreira (fast marching for magnetic microrobot navigation in
vessels): the arrival time ``T`` of a front leaving the goal solves the eikonal
equation ``|∇T|·F = 1`` with a speed ``F`` that grows with the clearance, and the path
is the steepest descent of ``T`` from the start. ``T`` has no local minimum other than
the goal (a property of the eikonal solution), so the descent cannot stall the way a
potential field can, and a higher speed away from the walls keeps the path near the
middle of the free space.

* Grid: :func:`magcarrier.planning.grid_search.occupancy_grid` (cells every ``cell`` m,
  exact clearances, free when the clearance exceeds the particle radius plus ``margin``
  and the cell is inside the channel); blocked cells are masked for
  :func:`skfmm.travel_time`.
* Speed: ``F = clip((c - r_p)/clearance_scale, min_speed, 1)`` with ``c`` the clearance
  of the cell (m/s in arbitrary units: only the ratios matter); ``min_speed`` > 0 keeps
  ``T`` finite near the margin.
* Front: ``φ = |p - goal| - cell`` (zero level one cell around the goal); scikit-fmm's
  second-order scheme.
* Descent: from the start, steps of ``step`` cells along ``-∇T`` (central differences,
  bilinearly interpolated; blocked cells hold a large ``T`` so that the gradient points
  away from them), until the goal is within two cells and the straight segment to it is
  clear; then the goal is appended. Every ``keep_every``-th point is kept. Where the
  nearest cell's ``T`` has not fallen for four cells' worth of steps (a ridge of ``T``,
  behind a clot in line with the start and the goal, along which the central differences
  lead into the clot), one step goes to the lowest of the eight neighbouring cells, which
  is lower (``T`` has no minimum but the goal's).
* The path is then checked exactly (segment clearances against the particle radius,
  open channel ends, the reservoir's walls): status ``"reached"`` only for a
  collision-free path inside the reservoir; ``"no_path"``
  when ``T`` is not finite at the start (no connection), the descent did not arrive
  within ``max_steps``, or the check failed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.apf import PlanResult
from magcarrier.planning.grid_search import (
    Grid,
    entry_cell,
    no_path,
    occupancy_grid,
    segment_clearances,
)
from magcarrier.planning.scene import Scene
from magcarrier.planning.trajectory import arc_length
from magcarrier.validation import require_in_range, require_int, require_positive

__all__ = ["FMMParams", "arrival_time", "plan"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FMMParams:
    """Parameters of the fast-marching planner.

    Parameters
    ----------
    cell : float
        Grid spacing, m (> 0); default 10 µm.
    margin : float
        Clearance beyond the particle radius a free cell keeps, m (>= 0); default 10 µm.
    clearance_scale : float
        Clearance beyond the particle radius at which the speed saturates, m (> 0);
        default 100 µm.
    min_speed : float
        Speed at the margin relative to the saturated speed, in (0, 1]; default 0.05.
    step : float
        Descent step, in cells, in (0, 1]; default 0.5.
    keep_every : int
        Keep every k-th descent point (>= 1); default 4.
    max_steps : int
        Descent budget (>= 10); default 20 000.
    pad : float
        Margin around the scene's bounding box, m (>= 0); default 50 µm.
    max_cells : int
        Largest grid (cells; the spacing grows to fit), >= 100; default 400 000.
    """

    cell: float = 10e-6
    margin: float = 10e-6
    clearance_scale: float = 100e-6
    min_speed: float = 0.05
    step: float = 0.5
    keep_every: int = 4
    max_steps: int = 20_000
    pad: float = 50e-6
    max_cells: int = 400_000

    def __post_init__(self) -> None:
        require_positive("cell", self.cell)
        require_positive("margin", self.margin, allow_zero=True)
        require_positive("clearance_scale", self.clearance_scale)
        require_in_range("min_speed", self.min_speed, 0.0, 1.0, lo_open=True)
        require_in_range("step", self.step, 0.0, 1.0, lo_open=True)
        require_int("keep_every", self.keep_every, minimum=1)
        require_int("max_steps", self.max_steps, minimum=10)
        require_positive("pad", self.pad, allow_zero=True)
        require_int("max_cells", self.max_cells, minimum=100)


def arrival_time(scene: Scene, params: FMMParams | None = None) -> tuple[Grid, Array]:
    """The occupancy grid and the front's arrival time ``T`` from the goal.

    Parameters
    ----------
    scene : Scene
    params : FMMParams, optional

    Returns
    -------
    grid : Grid
    T : ndarray, shape (ny, nx)
        Arrival time (s·m/m in the speed's arbitrary unit), ``inf`` at blocked or
        unreachable cells.
    """
    import skfmm

    params = FMMParams() if params is None else params
    grid = occupancy_grid(scene, params.cell, params.margin, params.pad, params.max_cells)
    xx, yy = np.meshgrid(grid.x, grid.y)
    phi = np.hypot(xx - scene.goal[0], yy - scene.goal[1]) - grid.cell
    c = grid.clearance - scene.particle_radius
    speed = np.clip(c / params.clearance_scale, params.min_speed, 1.0)
    free = grid.free | (phi <= 0)  # the goal's own disc is never masked
    if not np.any(free & (phi > 0)) or not np.any(phi <= 0):
        return grid, np.full(phi.shape, np.inf)
    t = skfmm.travel_time(np.ma.MaskedArray(phi, ~free), speed, dx=grid.cell, order=2)
    return grid, np.ma.filled(t.astype(float), np.inf)


def _descend(
    grid: Grid, t: Array, start: Array, goal: Array, scene: Scene, params: FMMParams
) -> tuple[list[tuple[float, float]], bool, int]:
    """Steepest descent of ``T`` from ``start``; returns points, arrived, steps."""
    finite = np.isfinite(t)
    big = 2.0 * float(t[finite].max()) if finite.any() else 1.0
    tf = np.where(finite, t, big)
    gy, gx = np.gradient(tf)
    gx, gy = gx.tolist(), gy.tolist()
    x0, y0, h = float(grid.x[0]), float(grid.y[0]), float(grid.cell)
    nx, ny = grid.x.size, grid.y.size
    px, py = float(start[0]), float(start[1])
    gxg, gyg = float(goal[0]), float(goal[1])
    pts = [(px, py)]
    step = params.step * h
    near = 2.0 * h
    need = scene.particle_radius
    tl = tf.tolist()
    best, since = math.inf, 0
    patience = max(8, math.ceil(4.0 / params.step))  # steps of four cells without progress
    for k in range(params.max_steps):
        if math.hypot(px - gxg, py - gyg) <= near:
            seg = segment_clearances(scene, np.array([[px, py]]), goal[None])[0]
            if seg >= need:
                return pts, True, k
        ci = min(max(round((py - y0) / h), 0), ny - 1)
        cj = min(max(round((px - x0) / h), 0), nx - 1)
        if tl[ci][cj] < best:
            best, since = tl[ci][cj], 0
        else:
            since += 1
        if since >= patience:
            # on a ridge of T (a start in line with a clot and the goal: the central
            # differences across the ridge cancel, the descent runs along it into the
            # clot): one step to the lowest of the eight neighbouring cells, where T falls
            nbrs = [(ci + di, cj + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
                    if (di or dj) and 0 <= ci + di < ny and 0 <= cj + dj < nx]  # fmt: skip
            ni, nj = min(nbrs, key=lambda c: tl[c[0]][c[1]])
            if tl[ni][nj] >= tl[ci][cj]:
                return pts, False, k
            px, py = x0 + nj * h, y0 + ni * h
            pts.append((px, py))
            best, since = tl[ni][nj], 0
            continue
        fx = min(max((px - x0) / h, 0.0), nx - 1.000001)
        fy = min(max((py - y0) / h, 0.0), ny - 1.000001)
        j, i = int(fx), int(fy)
        ax, ay = fx - j, fy - i
        w00, w01, w10, w11 = (1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay
        r0, r1 = gx[i], gx[i + 1]
        dx = w00 * r0[j] + w01 * r0[j + 1] + w10 * r1[j] + w11 * r1[j + 1]
        r0, r1 = gy[i], gy[i + 1]
        dy = w00 * r0[j] + w01 * r0[j + 1] + w10 * r1[j] + w11 * r1[j + 1]
        norm = math.hypot(dx, dy)
        if norm == 0.0:
            return pts, False, k
        px -= step * dx / norm
        py -= step * dy / norm
        pts.append((px, py))
    return pts, False, params.max_steps


def plan(scene: Scene, params: FMMParams | None = None) -> PlanResult:
    """Plan ``scene.start`` → ``scene.goal`` by fast marching on the distance field.

    Parameters
    ----------
    scene : Scene
    params : FMMParams, optional
        Default ``FMMParams()``.

    Returns
    -------
    PlanResult
        ``status`` ``"reached"`` (collision-free, checked exactly) or ``"no_path"``;
        ``iterations`` is the number of descent steps.
    """
    params = FMMParams() if params is None else params
    t0 = time.perf_counter()
    grid, t = arrival_time(scene, params)
    s = entry_cell(grid, scene, scene.start, np.isfinite(t), params.margin)
    if s is None:
        msg = "the front from the goal does not reach the start (no free connection)"
        return no_path(scene, t0, 0, msg)
    if s == grid.index(scene.start):
        pts, arrived, steps = _descend(grid, t, scene.start, scene.goal, scene, params)
    else:  # a start nearer a wall than the margin: along a clear segment to the front
        pts, arrived, steps = _descend(grid, t, grid.point(*s), scene.goal, scene, params)
        pts = [tuple(scene.start), *pts]
    path = np.asarray(pts)
    keep = np.arange(0, path.shape[0], params.keep_every)
    path = path[keep] if keep[-1] == path.shape[0] - 1 else np.vstack([path[keep], path[-1:]])
    if arrived:
        path = np.vstack([path, scene.goal])
    clear = scene.path_clearance(path)
    inside = bool(scene.inside_reservoir(path).all())
    ok = arrived and clear >= scene.particle_radius and not scene.leaves_channel(path) and inside
    if ok:
        message = "goal reached"
    elif arrived and not inside:
        message = "descent path leaves the reservoir"
    elif arrived:
        message = f"descent path collides (clearance {clear:g} m)"
    else:
        message = f"descent did not reach the goal in {steps} steps"
    return PlanResult(
        status="reached" if ok else "no_path",
        path=path,
        iterations=steps,
        wall_time_s=time.perf_counter() - t0,
        length=float(arc_length(path)[-1]),
        min_clearance=clear,
        message=message,
    )
