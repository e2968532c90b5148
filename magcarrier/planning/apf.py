"""Artificial-potential-field path planning (paper Eq 15–22) with escapes.

The particle centre descends the total potential (Eq 21)

``U_tot(p) = ½ ξ |p − p_goal|² + Σ_i U_rep,i(p) + Σ_j U_edge,j(p)``

with, for each obstacle and each edge (Eq 18),

``U_rep(p) = ½ η (1/D(p) − 1/Q*)²`` if ``D(p) <= Q*`` else 0,

by gradient steps ``p ← p − α ∇U_tot`` (Eq 22) until ``|x − x_goal| <= threshold``
and ``|y − y_goal| <= threshold`` (the paper's per-axis test).

Choices the paper leaves open (documented here, parameters in :class:`APFParams`):

* ``D(p)`` is the exact distance from the particle centre to the nearest point of
  the obstacle surface or edge polyline **minus the particle radius** (the
  obstacles are inflated by the particle so that ``D > 0`` means no contact).
* Units: U is dimensionless, ξ in 1/m², η in m², Q* in m, α in m².
* Step-length bound: each step is clipped (direction kept) to at most
  ``max_step`` and at most half the current clearance ``D_min``; the cap is
  halved whenever a step reverses the previous one (zig-zag damping along a clot
  or wall) and grows back by 25 % per step otherwise. Because a
  distance function is 1-Lipschitz, every point of every segment then keeps
  ``D >= D_min / 2 > 0``: no step can jump through a thin clot or across an edge,
  and the whole path is collision-free by construction (it is still checked).
* When the goal is reached, the exact goal is appended as the last point.
* Stall detection: over the last ``window`` iterations the net displacement is
  below ``stall_fraction * window * max_step``. The stall is a
  ``local_minimum`` when the distance walked in the window is also that small
  (the steps shrink), an ``oscillation`` otherwise (it moves but goes nowhere).
* Escapes (``escape="wall_follow"``, default): first, if the goal is within
  ``shortcut_radius`` and the straight segment to it is clear, finish along it;
  otherwise follow the boundary of the nearest obstacle/edge at clearance
  ``min(D_min, follow_clearance)`` (a Bug-style boundary walk on the level set of
  the clearance) on a side drawn with the seeded generator, until the particle
  is closer to the goal than at the stall by ``leave_margin``; then resume the
  descent. If that side fails within ``follow_max_steps``, the walk is undone and
  the other side is tried. ``escape="random_walk"`` instead takes
  ``random_walk_steps`` seeded random steps (each bounded like a descent step).
  Every escape is reported in :attr:`PlanResult.escapes`.
* Budgets: ``max_iterations`` (descent and escape steps together) and
  ``max_wall_time_s``; when either runs out the status is ``max_iterations``
  (the message says which). A path that did not reach the goal is never
  reported as reached.
* The reservoir's walls are not in the potential (Eq 21 has clots and vessel edges
  only): a path that reaches the goal past a clot reaching through a wall, outside the
  reservoir, is ``left_reservoir``, not reached (:meth:`Scene.inside_reservoir`).
* Scale: from :data:`TREE_MIN_OBSTACLES` clots on, each step evaluates only the
  clots that can be within Q* (or the nearest one), found with a
  :class:`scipy.spatial.cKDTree` of the centres built once per plan; the final
  clearance check queries it per chunk of path segments. Far clots add exact zeros
  to the (sequential) sums, so the planned path is the same, bit for bit, as with
  the dense sums over every clot (tested); on 10,000 clots a plan takes about a
  tenth of the time (``make bench``).
* :func:`narrow_passages` warns (a :class:`PlannerWarning`, with the numbers)
  when Q* exceeds half the free width of a passage (between two items, after
  inflating both by the particle radius) — a classic cause of APF local minima.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from magcarrier.exceptions import PlannerWarning
from magcarrier.planning.geometry import (
    point_segment_distance,
    segment_circle_clearance,
    segment_segment_distance,
)
from magcarrier.planning.scene import Scene
from magcarrier.planning.trajectory import arc_length
from magcarrier.validation import require, require_in_range, require_int, require_positive

__all__ = [
    "STATUSES",
    "APFParams",
    "Escape",
    "Passage",
    "PlanResult",
    "PlannerWarning",
    "attractive_potential",
    "narrow_passages",
    "plan",
    "potential_gradient",
    "repulsive_potential",
    "total_potential",
]

STATUSES = ("reached", "local_minimum", "oscillation", "max_iterations", "left_reservoir")
ESCAPES = ("none", "wall_follow", "random_walk")


@dataclass(frozen=True)
class APFParams:
    """Parameters of the potential-field planner (paper Eq 15–22 and our additions).

    Parameters
    ----------
    xi : float
        ξ, attractive gain, 1/m² (Eq 15).
    eta : float
        η, repulsive gain, m² (Eq 18).
    q_star : float
        Q*, radius of influence of every obstacle and edge, m (Eq 18).
    alpha : float
        α, gradient-descent step factor, m² (Eq 22).
    threshold : float
        Goal tolerance per axis, m (the paper's stop test).
    max_step : float
        Upper bound on a step length, m (the step is also <= D_min / 2).
    max_iterations : int
        Budget of steps (descent and escapes).
    max_wall_time_s : float
        Budget of wall-clock time, s.
    window : int
        Iterations over which a stall is detected.
    stall_fraction : float
        Stall when the net displacement over ``window`` is below
        ``stall_fraction * window * max_step``; in (0, 1).
    escape : str
        ``"wall_follow"`` (default), ``"random_walk"`` or ``"none"`` (plain APF).
    max_escapes : int
        Maximum number of escapes (>= 0).
    seed : int
        Seed of the escape generator (side choice, random walk).
    shortcut_radius : float
        On a stall closer than this to the goal, finish straight if clear, m.
    follow_clearance : float
        Largest clearance D (beyond the particle radius) kept while following a boundary, m.
    follow_max_steps : int
        Steps allowed for one boundary walk on one side.
    leave_margin : float
        A boundary walk ends when the goal is this much closer than at the stall, m.
    random_walk_steps : int
        Steps of one random-walk escape.
    """

    xi: float = 1.0e6
    eta: float = 1.0e-10
    q_star: float = 80e-6
    alpha: float = 3.0e-7
    threshold: float = 5e-6
    max_step: float = 50e-6
    max_iterations: int = 20_000
    max_wall_time_s: float = 2.0
    window: int = 25
    stall_fraction: float = 0.1
    escape: str = "wall_follow"
    max_escapes: int = 20
    seed: int = 0
    shortcut_radius: float = 300e-6
    follow_clearance: float = 30e-6
    follow_max_steps: int = 600
    leave_margin: float = 40e-6
    random_walk_steps: int = 30

    def __post_init__(self) -> None:
        for name in (
            "xi",
            "eta",
            "q_star",
            "alpha",
            "threshold",
            "max_step",
            "max_wall_time_s",
            "shortcut_radius",
            "follow_clearance",
            "leave_margin",
        ):
            require_positive(name, getattr(self, name))
        require_int("max_iterations", self.max_iterations, minimum=1)
        require_int("window", self.window, minimum=2)
        require_in_range(
            "stall_fraction", self.stall_fraction, 0.0, 1.0, lo_open=True, hi_open=True
        )
        require(self.escape in ESCAPES, "escape", self.escape, f"one of {ESCAPES}")
        require_int("max_escapes", self.max_escapes, minimum=0)
        require_int("seed", self.seed, minimum=0)
        require_int("follow_max_steps", self.follow_max_steps, minimum=1)
        require_int("random_walk_steps", self.random_walk_steps, minimum=1)


@dataclass(frozen=True)
class Escape:
    """One escape from a stall.

    Parameters
    ----------
    iteration : int
        Iteration at which the stall was detected.
    kind : str
        ``"local_minimum"`` or ``"oscillation"``.
    position : tuple of float
        Stall position (x, y), m.
    strategy : str
        ``"shortcut"``, ``"wall_follow"`` or ``"random_walk"``.
    side : int
        Boundary-walk side (+1 counter-clockwise, -1 clockwise; 0 otherwise).
    success : bool
        Whether the escape left the stall.
    steps : int
        Steps the escape took (kept in the path).
    """

    iteration: int
    kind: str
    position: tuple[float, float]
    strategy: str
    side: int
    success: bool
    steps: int


@dataclass(frozen=True)
class PlanResult:
    """Outcome of :func:`plan`.

    Parameters
    ----------
    status : str
        One of :data:`STATUSES`; only ``"reached"`` means the path ends at the goal.
    path : ndarray, shape (n, 2)
        Planned points, m (start first; the goal last when reached).
    iterations : int
        Steps taken (descent and escapes).
    wall_time_s : float
        Planning time, s.
    escapes : tuple of Escape
        Escapes performed, in order.
    length : float
        Path length, m.
    min_clearance : float
        Smallest distance from any path segment to an obstacle surface or edge, m.
    warnings : tuple of str
        Planner warnings (e.g. Q* wider than half a passage).
    message : str
        Why planning stopped.
    """

    status: str
    path: NDArray[np.float64]
    iterations: int
    wall_time_s: float
    escapes: tuple[Escape, ...] = ()
    length: float = 0.0
    min_clearance: float = math.inf
    warnings: tuple[str, ...] = ()
    message: str = ""

    @property
    def reached(self) -> bool:
        """Whether the goal was reached."""
        return self.status == "reached"

    def to_dict(self) -> dict:
        """JSON-ready summary (SI), path as a list of [x, y] (m).

        ``min_clearance_m`` is None when nothing bounds it (a scene without obstacles
        and edges), so that the output stays strict JSON (no ``Infinity``).
        """
        return {
            "status": self.status,
            "points": int(self.path.shape[0]),
            "length_m": self.length,
            "min_clearance_m": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "iterations": self.iterations,
            "wall_time_s": self.wall_time_s,
            "escapes": len(self.escapes),
            "warnings": list(self.warnings),
            "message": self.message,
            "path": self.path.tolist(),
        }


# ---------------------------------------------------------------------- potentials
def attractive_potential(scene: Scene, points: ArrayLike, params: APFParams) -> NDArray[np.float64]:
    """Eq 15: ``½ ξ |p − p_goal|²`` at points (..., 2), m → (...,) dimensionless."""
    d = np.asarray(points, dtype=np.float64) - scene.goal
    return 0.5 * params.xi * np.einsum("...i,...i->...", d, d)


def _clearances(
    scene: Scene, points: ArrayLike, ends: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inflated item distances D (..., items[+ends]), m, and their gradients (..., ·, 2)."""
    d, g = scene.item_distances(points, ends=ends)
    return d - scene.particle_radius, g


def repulsive_potential(scene: Scene, points: ArrayLike, params: APFParams) -> NDArray[np.float64]:
    """Eq 18 summed over every obstacle and edge (Eq 21's sums) at points (..., 2), m.

    Returns
    -------
    ndarray, shape (...,)
        Dimensionless; ``inf`` where the particle touches an item (D <= 0).
    """
    D, _ = _clearances(scene, points)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(D <= params.q_star, 0.5 * params.eta * (1.0 / D - 1.0 / params.q_star) ** 2, 0)
    u = np.where(D <= 0, np.inf, u)
    return np.sum(u, axis=-1)


def total_potential(scene: Scene, points: ArrayLike, params: APFParams) -> NDArray[np.float64]:
    """Eq 21: attractive plus every repulsive potential at points (..., 2), m → (...,)."""
    return attractive_potential(scene, points, params) + repulsive_potential(scene, points, params)


def potential_gradient(
    scene: Scene, points: ArrayLike, params: APFParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """∇U_tot (Eq 17 plus Eq 19 per item) and the smallest clearance D_min.

    Parameters
    ----------
    scene : Scene
    points : array_like, shape (..., 2)
        m.
    params : APFParams

    Returns
    -------
    grad : ndarray, shape (..., 2)
        1/m.
    d_min : ndarray, shape (...,)
        Smallest inflated clearance to obstacles, edges and the channel's open
        ends, m (``inf`` in an empty scene).
    """
    p = np.asarray(points, dtype=np.float64)
    D_all, G_all = _clearances(scene, p, ends=True)
    return _gradient(scene, p, params, D_all, G_all, len(scene.obstacles) + len(scene.edges))


def _gradient(
    scene: Scene,
    p: NDArray[np.float64],
    params: APFParams,
    D_all: NDArray[np.float64],
    G_all: NDArray[np.float64],
    n: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`potential_gradient` from clearances D (..., k) and gradients (..., k, 2).

    The first ``n`` items repel (obstacles, edges); the rest (open ends) only bound
    ``D_min``. Items farther than Q* contribute exactly zero, so any subset that holds
    every item with ``D <= Q*`` and the nearest item, in the same order, gives the same
    result.
    """
    D, G = D_all[..., :n], G_all[..., :n, :]
    inside = (D <= params.q_star) & (D > 0)
    inv = 1.0 / np.where(inside, D, params.q_star)  # outside: 1/Q*, which gives coef = 0
    coef = params.eta * (1.0 / params.q_star - inv) * inv * inv
    # summed item after item (a reduction over the non-contiguous item axis is sequential),
    # so the exact zeros of far items change nothing: any subset in the same order gives
    # the same bits
    grad = params.xi * (p - scene.goal) + np.add.reduce(coef[..., None] * G, axis=-2)
    # D_min includes the channel's open ends: steps never cross them either
    return grad, D_all.min(axis=-1, initial=np.inf)


# ---------------------------------------------------------------------- passages
@dataclass(frozen=True)
class Passage:
    """The gap between two scene items (obstacle ``obstacle[i]`` or ``edge[j]``).

    Parameters
    ----------
    between : tuple of str
        The two items.
    gap : float
        Surface-to-surface distance, m.
    free_width : float
        ``gap − 2 · particle_radius``, m: the width left for the inflated particle.
    """

    between: tuple[str, str]
    gap: float
    free_width: float


def narrow_passages(scene: Scene, q_star: float) -> list[Passage]:
    """Passable gaps between scene items narrower than ``2 · q_star`` (after inflation).

    Parameters
    ----------
    scene : Scene
    q_star : float
        Q*, m.

    Returns
    -------
    list of Passage
        Gaps with ``0 < free_width < 2 q_star``, narrowest first; APF may stall in them.

    Notes
    -----
    Near-linear in the number of obstacles: obstacle pairs come from a
    :class:`scipy.spatial.cKDTree` of the centres (pairs closer than the widest
    possible narrow gap), obstacle-edge gaps from one vectorised distance per edge.
    """
    return _narrow_gaps(scene, q_star).passages()


def _narrow_gaps(scene: Scene, q_star: float) -> _Gaps:
    """:func:`narrow_passages` as arrays (no per-passage objects)."""
    c, r = scene.centers, scene.radii
    pr = scene.particle_radius
    limit = 2.0 * pr + 2.0 * q_star  # a gap narrower than this is a narrow passage
    # candidates as (item a, item b, gap) arrays; item k < n_o is obstacle[k], else edge[k - n_o]
    n_o = len(r)
    parts: list[tuple[NDArray[np.int_], NDArray[np.int_], NDArray[np.float64]]] = []
    if n_o >= 2:  # obstacle pairs: candidates from a KD-tree of the centres
        pairs = cKDTree(c).query_pairs(2.0 * float(r.max()) + limit, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        parts.append((i, j, np.hypot(*(c[i] - c[j]).T) - r[i] - r[j]))
    for k, e in enumerate(scene.edges):  # obstacle-edge: one vectorised distance per edge
        if n_o:
            g = point_segment_distance(c, e[:-1], e[1:])[0].min(axis=-1) - r
            parts.append((np.arange(n_o), np.full(n_o, n_o + k), g))
    for a in range(len(scene.edges)):
        for b in range(a + 1, len(scene.edges)):
            ea, eb = scene.edges[a], scene.edges[b]
            g = segment_segment_distance(ea[:-1], ea[1:], eb[:-1], eb[1:]).min()
            parts.append((np.array([n_o + a]), np.array([n_o + b]), np.atleast_1d(g)))
    if not parts:
        parts.append((np.zeros(0, int), np.zeros(0, int), np.zeros(0)))
    ia, ib, gap = (np.concatenate(x) for x in zip(*parts, strict=True))
    free = gap - 2.0 * pr
    keep = np.flatnonzero((free > 0.0) & (free < 2.0 * q_star))
    keep = keep[np.argsort(free[keep], kind="stable")]
    return _Gaps(n_o, ia[keep], ib[keep], gap[keep], free[keep])


@dataclass(frozen=True)
class _Gaps:
    """Narrow passages as arrays, narrowest first (item k < n_o: obstacle[k], else an edge)."""

    n_o: int
    a: NDArray[np.int_]
    b: NDArray[np.int_]
    gap: NDArray[np.float64]
    free: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.gap)

    def item(self, k: int) -> str:
        return f"obstacle[{k}]" if k < self.n_o else f"edge[{k - self.n_o}]"

    def passages(self, limit: int | None = None) -> list[Passage]:
        """The first ``limit`` (all) as :class:`Passage`."""
        return [
            Passage(
                (self.item(int(self.a[k])), self.item(int(self.b[k]))),
                float(self.gap[k]),
                float(self.free[k]),
            )
            for k in range(len(self) if limit is None else min(limit, len(self)))
        ]


# ---------------------------------------------------------------------- item index
TREE_MIN_OBSTACLES = 32
"""From this many obstacles on, :func:`plan` finds them with a KD-tree (else dense sums)."""

_PAD = 1.0 + 1e-9  # ball radii are padded so that round-off never drops a boundary item
_CHUNK = 16  # path segments per KD-tree query in the final clearance check


class _Items:
    """The items of one scene near a point, for one :func:`plan` (built once per plan).

    Below :data:`TREE_MIN_OBSTACLES` obstacles (or with ``tree=False``) every item is
    evaluated, as :func:`potential_gradient` does. Otherwise the obstacles come from a
    :class:`scipy.spatial.cKDTree` of their centres: those that can be within Q* of the
    particle (centre closer than ``Q* + particle radius + largest radius``), and, when
    none is, those that can be the nearest one (a nearest-centre query bounds the
    nearest surface). Edges and open ends are few and always evaluated. The subset
    holds every item that repels and the nearest item, in the dense order, so
    gradient, ``D_min`` and the nearest item equal the dense ones bit for bit (the
    repulsive sum is sequential, and far items add exact zeros).
    """

    def __init__(self, scene: Scene, params: APFParams, tree: bool | None = None) -> None:
        self.scene, self.params = scene, params
        n_o = len(scene.obstacles)
        use = n_o >= TREE_MIN_OBSTACLES if tree is None else bool(tree) and n_o > 0
        self.tree = cKDTree(scene.centers) if use else None
        if self.tree is not None:
            self.walls = replace(scene, obstacles=())  # edges and open ends only
            self.r_max = float(scene.radii.max())
            self.reach = (params.q_star + scene.particle_radius + self.r_max) * _PAD
            self._no_walls = (np.zeros(0), np.zeros((0, 2)))

    def near(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        """Inflated clearances D (k,), m, gradients (k, 2) and the number of repelling
        items for a point p (2,), m: obstacles (a subset, in index order), edges, ends."""
        sc = self.scene
        if self.tree is None:
            D, G = _clearances(sc, p, ends=True)
            return D, G, len(sc.obstacles) + len(sc.edges)
        idx = self.tree.query_ball_point(p, self.reach, return_sorted=True)
        if idx:
            Do, Go = self._obstacles(p, idx)
        if not idx or Do.min() - sc.particle_radius > self.params.q_star:
            s, j = self.tree.query(p)  # none repels: take every candidate nearest surface
            reach = (s - sc.radii[j] + self.r_max) * _PAD
            idx = self.tree.query_ball_point(p, reach, return_sorted=True)
            Do, Go = self._obstacles(p, idx)
        Dw, Gw = self.walls.item_distances(p, ends=True) if sc.edges else self._no_walls
        D = np.concatenate([Do - sc.particle_radius, Dw - sc.particle_radius])
        return D, np.concatenate([Go, Gw]), len(idx) + len(sc.edges)

    def _obstacles(
        self, p: NDArray[np.float64], idx: list[int]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:func:`point_circle_distance` to the obstacles ``idx`` (the same arithmetic,
        without its per-call input validation: p is the planner's own finite point)."""
        v = p - self.scene.centers[idx]
        norm = np.hypot(v[:, 0], v[:, 1])
        return norm - self.scene.radii[idx], v / np.where(norm > 0, norm, np.inf)[:, None]

    def gradient(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """:func:`potential_gradient` at one point p (2,), m."""
        D, G, n = self.near(p)
        g, d_min = _gradient(self.scene, p, self.params, D, G, n)
        return g, float(d_min)

    def path_clearance(self, path: NDArray[np.float64]) -> float:
        """:meth:`Scene.path_clearance` of a polyline (n, 2), m (the same value)."""
        sc = self.scene
        if self.tree is None or path.shape[0] < 2:
            return sc.path_clearance(path)
        out = self.walls.path_clearance(path)
        # a vertex's distance to its nearest centre's surface bounds the path's clearance
        s, j = self.tree.query(path)
        bound = s - sc.radii[j]
        for k in range(0, path.shape[0] - 1, _CHUNK):
            q = path[k : k + _CHUNK + 1]  # these segments lie in the ball (m, rad)
            m = q.mean(axis=0)
            rad = float(np.hypot(*(q - m).T).max())
            reach = (rad + float(bound[k : k + _CHUNK + 1].min()) + self.r_max) * _PAD
            idx = self.tree.query_ball_point(m, reach)
            if idx:
                c = segment_circle_clearance(q[:-1], q[1:], sc.centers[idx], sc.radii[idx])
                out = min(out, float(c.min()))
        return out

    def collides(self, path: NDArray[np.float64]) -> bool:
        """:meth:`Scene.collides` of a polyline (n, 2), m."""
        return self.path_clearance(path) < self.scene.particle_radius or bool(
            self.scene.leaves_channel(path)
        )


# ---------------------------------------------------------------------- planner
@dataclass
class _Run:
    scene: Scene
    params: APFParams
    t0: float
    pts: list[NDArray[np.float64]] = field(default_factory=list)
    iterations: int = 0
    rng: np.random.Generator | None = None
    stop: str = ""
    items: _Items | None = None

    def __post_init__(self) -> None:
        self._goal = tuple(self.scene.goal.tolist())
        if self.items is None:
            self.items = _Items(self.scene, self.params)

    @property
    def p(self) -> NDArray[np.float64]:
        return self.pts[-1]

    def at_goal(self, p: NDArray[np.float64]) -> bool:
        (x, y), (gx, gy) = p.tolist(), self._goal
        return abs(x - gx) <= self.params.threshold and abs(y - gy) <= self.params.threshold

    def budget_left(self) -> bool:
        """Whether another step fits the iteration and wall-time budgets; if not, say why."""
        if self.iterations >= self.params.max_iterations:
            self.stop = f"iteration budget ({self.params.max_iterations}) exhausted"
            return False
        if time.perf_counter() - self.t0 > self.params.max_wall_time_s:
            self.stop = f"wall-time budget ({self.params.max_wall_time_s:g} s) exhausted"
            return False
        return True

    def bounded(
        self, step: NDArray[np.float64], d_min: float, cap: float | None = None
    ) -> NDArray[np.float64]:
        n = math.hypot(*step.tolist())
        lim = min(self.params.max_step if cap is None else cap, 0.5 * d_min)
        return step * (lim / n) if n > lim else step

    def push(self, step: NDArray[np.float64]) -> None:
        self.pts.append(self.p + step)
        self.iterations += 1

    def descend(self) -> str | None:
        """Gradient descent until reached, stalled or out of budget; return the stall kind."""
        prm = self.params
        w = prm.window
        limit = prm.stall_fraction * w * prm.max_step
        start = len(self.pts)
        cap, prev = prm.max_step, None
        while self.budget_left():
            g, d_min = self.items.gradient(self.p)
            step = -prm.alpha * g
            if prev is not None:  # zig-zag damping: halve the cap when the step reverses
                turn = step[0] * prev[0] + step[1] * prev[1] < 0.0
                cap = 0.5 * cap if turn else min(prm.max_step, 1.25 * cap)
            prev = self.bounded(step, d_min, cap)
            self.push(prev)
            if self.at_goal(self.p):
                return None
            if len(self.pts) - start > w:
                net = math.dist(self.pts[-1].tolist(), self.pts[-1 - w].tolist())
                if net < limit:
                    seg = np.diff(np.asarray(self.pts[-1 - w :]), axis=0)
                    walked = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
                    return "local_minimum" if walked < 2.0 * limit else "oscillation"
        return None

    def follow(self, side: int, level: float, d_leave: float) -> bool:
        """Walk the clearance level set on ``side`` until closer than ``d_leave`` to the goal."""
        prm = self.params
        for _ in range(prm.follow_max_steps):
            if not self.budget_left():
                return False
            D, G, _ = self.items.near(self.p)
            k = int(np.argmin(D))
            n = G[k]
            tangent = side * np.array([-n[1], n[0]])
            step = prm.max_step * tangent + 0.5 * (level - D[k]) * n
            self.push(self.bounded(step, float(D[k])))
            if self.at_goal(self.p) or math.dist(self.p, self.scene.goal) < d_leave:
                return True
        return False

    def random_walk(self) -> None:
        prm = self.params
        for _ in range(prm.random_walk_steps):
            if not self.budget_left():
                return
            D, _, _ = self.items.near(self.p)
            theta = self.rng.uniform(0.0, 2.0 * np.pi)
            step = prm.max_step * np.array([np.cos(theta), np.sin(theta)])
            self.push(self.bounded(step, float(np.min(D, initial=np.inf))))

    def shortcut(self) -> bool:
        """Finish straight to the goal if it is near and the segment is clear."""
        p, goal = self.p, self.scene.goal
        dist = math.dist(p, goal)
        if dist > self.params.shortcut_radius:
            return False
        if self.items.collides(np.array([p, goal])):
            return False
        n = max(math.ceil(dist / self.params.max_step), 1)
        for u in np.linspace(0.0, 1.0, n + 1)[1:]:
            self.pts.append(p + u * (goal - p))
        self.iterations += n
        return True


MAX_PASSAGE_WARNINGS = 5
"""Narrow passages reported one by one; the rest are summarised in one more warning."""


def _passage_notes(gaps: _Gaps, q_star: float) -> list[str]:
    """Warning lines for the narrowest :data:`MAX_PASSAGE_WARNINGS` passages and a summary."""
    notes = [
        f"Q* = {q_star * 1e6:.1f} µm exceeds half the free width of the passage between "
        f"{ps.between[0]} and {ps.between[1]} ({ps.free_width * 1e6:.1f} µm free of "
        f"{ps.gap * 1e6:.1f} µm, half = {ps.free_width * 5e5:.1f} µm): APF may stall there"
        for ps in gaps.passages(MAX_PASSAGE_WARNINGS)
    ]
    rest = len(gaps) - MAX_PASSAGE_WARNINGS
    if rest > 0:
        notes.append(
            f"... and {rest} more passages narrower than 2 Q* = {2 * q_star * 1e6:.1f} µm "
            f"(free widths up to {gaps.free[-1] * 1e6:.1f} µm; narrow_passages(scene, q_star) "
            "lists them all)"
        )
    return notes


def plan(scene: Scene, params: APFParams | None = None) -> PlanResult:
    """Plan a collision-free path from ``scene.start`` to ``scene.goal`` (Eq 15–22).

    Parameters
    ----------
    scene : Scene
        The channel, clots, start and goal.
    params : APFParams, optional
        Planner parameters; default ``APFParams()`` (tuned for ``data/scenes/paper.toml``).

    Returns
    -------
    PlanResult
        ``status == "reached"`` only when the last point is the goal and every
        segment keeps at least the particle radius from every obstacle and edge.

    Warns
    -----
    PlannerWarning
        When Q* exceeds half the free width of a passage (the numbers are given; at
        most :data:`MAX_PASSAGE_WARNINGS` of them, then one summary).

    Raises
    ------
    TypeError
        When ``scene`` is not a :class:`Scene` (e.g. a scene name) or ``params`` not
        an :class:`APFParams`.

    Examples
    --------
    >>> from magcarrier import Scene, plan
    >>> from magcarrier.planning import find_scene
    >>> res = plan(Scene.load(find_scene("paper")))
    >>> res.status, res.path.shape[1]
    ('reached', 2)
    >>> bool(res.min_clearance > 0), bool(res.length > 0)
    (True, True)
    """
    if not isinstance(scene, Scene):
        hint = (
            f" (load it first: Scene.load(find_scene({scene!r})))" if isinstance(scene, str) else ""
        )
        raise TypeError(
            f"plan(scene=...): expected a magcarrier.planning.scene.Scene, got "
            f"{type(scene).__name__} {scene!r}{hint}"
        )
    params = APFParams() if params is None else params
    if not isinstance(params, APFParams):
        raise TypeError(
            f"plan(params=...): expected an APFParams or None, got {type(params).__name__} {params!r}"
        )
    t0 = time.perf_counter()  # the passage check counts against the wall-time budget
    notes = _passage_notes(_narrow_gaps(scene, params.q_star), params.q_star)
    for msg in notes:
        warnings.warn(msg, PlannerWarning, stacklevel=2)
    # one generator for the whole plan (side choices and random walks in the order they
    # happen): the same scene and seed give the same path
    run = _Run(scene, params, t0, [scene.start.copy()], rng=np.random.default_rng(params.seed))
    escapes: list[Escape] = []
    status, message = "max_iterations", ""
    visits: dict[tuple[int, int], int] = {}  # stalls per leave_margin-sized cell
    # Descend (Eq 22 on the gradient of Eq 21) until the per-axis goal test holds or the
    # descent stalls; each stall gets one escape, then the descent resumes from where the
    # escape left the particle.
    while True:
        if run.at_goal(run.p):  # the start, or where an escape ended
            status, message = "reached", "goal reached"
            break
        kind = run.descend()
        if kind is None:  # descend stops without a stall only at the goal or out of budget
            if run.at_goal(run.p):
                status, message = "reached", "goal reached"
            else:
                status, message = "max_iterations", run.stop
            break
        stall_at, stall_it = run.p.copy(), run.iterations
        pos = (float(stall_at[0]), float(stall_at[1]))
        if params.escape == "none" or len(escapes) >= params.max_escapes:
            status = kind
            message = f"{kind} at ({pos[0]:.6g}, {pos[1]:.6g}) m after {len(escapes)} escapes"
            break
        # near the goal, a stall is the goal's pull balanced by a nearby item's push:
        # finish along the straight segment when it is clear
        if run.shortcut():
            escapes.append(
                Escape(stall_it, kind, pos, "shortcut", 0, True, run.iterations - stall_it)
            )
            continue
        if params.escape == "random_walk":
            run.random_walk()
            escapes.append(
                Escape(stall_it, kind, pos, "random_walk", 0, True, run.iterations - stall_it)
            )
            continue
        # Bug-style boundary walk: leave the wall only once closer to the goal than at the
        # stall. A descent that falls back into the same minimum (same cell) must get one
        # more leave_margin closer each time, so that walk and descent do not cycle between
        # the same minimum and the same stretch of wall.
        cell = (round(pos[0] / params.leave_margin), round(pos[1] / params.leave_margin))
        count = visits.get(cell, 0)
        visits[cell] = count + 1
        d_leave = math.dist(stall_at, scene.goal) - params.leave_margin * (1 + count)
        # walk at the stall's own clearance (known to be free), at most follow_clearance:
        # the walk hugs the blocking item instead of circling it wide
        _, d_min = run.items.gradient(stall_at)
        level = min(d_min, params.follow_clearance)
        first = 1 if run.rng.random() < 0.5 else -1  # no side is better a priori: seeded draw
        ok, side = False, first
        for side in (first, -first):
            keep = len(run.pts)
            ok = run.follow(side, level, d_leave)
            escapes.append(
                Escape(stall_it, kind, pos, "wall_follow", side, ok, len(run.pts) - keep)
            )
            if ok or run.stop:  # escaped, or out of budget (no other walk can run)
                break
            del run.pts[keep:]  # undo the failed walk (the budget it used stays spent)
        if not ok:
            status = "max_iterations" if run.stop else kind
            message = run.stop or f"{kind} at ({pos[0]:.6g}, {pos[1]:.6g}) m: both walks failed"
            break
    path = np.asarray(run.pts)
    if status == "reached" and np.any(path[-1] != scene.goal):
        closed = np.vstack([path, scene.goal])
        # clear if the last point's clearance D exceeds the segment length (1-Lipschitz);
        # otherwise check the segment exactly
        _, d_last = run.items.gradient(path[-1])
        if d_last >= math.dist(path[-1], scene.goal) or not run.items.collides(closed[-2:]):
            path = closed
    outside = ~scene.inside_reservoir(path)
    if status == "reached" and outside.any():
        # the potential has no term for the reservoir's walls: a path round a clot that
        # reaches through a wall would pass outside the reservoir, which the particle cannot
        x, y = path[np.argmax(outside)]
        status = "left_reservoir"
        message = f"the path leaves the reservoir at ({x:.6g}, {y:.6g}) m"
    clearance = run.items.path_clearance(path)
    if status == "reached" and (clearance < scene.particle_radius or scene.leaves_channel(path)):
        # impossible by construction (steps <= D/2); never report such a path as reached
        raise RuntimeError("planner produced a colliding path; please report this bug")
    wall = time.perf_counter() - t0
    return PlanResult(
        status=status,
        path=path,
        iterations=run.iterations,
        wall_time_s=wall,
        escapes=tuple(escapes),
        length=float(arc_length(path)[-1]),
        min_clearance=clearance,
        warnings=tuple(notes),
        message=message,
    )
