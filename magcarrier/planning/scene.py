"""Planning scenes: a virtual fluidic channel with circular clots, a start and a goal.

A :class:`Scene` holds, in the reservoir frame (origin at the reservoir centre,
x and y in metres), the channel **edges** (polylines, the vessel walls), the
**obstacles** (circular clots), the **start** and **goal** of the particle and the
particle radius. Scenes are stored one per TOML file in ``data/scenes/``::

    name = "paper"
    description = "..."          # optional
    start = [x, y]
    goal = [x, y]
    particle_radius = 50e-6      # optional; default from the particle model
    [[edge]]
    points = [[x0, y0], [x1, y1], ...]
    [[obstacle]]
    center = [x, y]
    radius = r

:func:`scene_path` finds a scene by name: first in the folders listed in
``$MAGCARRIER_SCENES`` (``os.pathsep``-separated), then in ``data/scenes/`` of the
source checkout. An installed wheel does not carry ``data/``: point the variable at
a copy of ``data/scenes`` (or pass file paths, as ``Scene.load`` and the CLI accept).

A scene validates itself at construction: every coordinate inside the paper's
10 × 10 mm reservoir (centred on the origin; a hint when they look like millimetres),
finite numbers, edges of at least two
points that neither cross themselves nor each other, positive radii, and a start
and goal that keep the particle radius clear of every obstacle and edge and, when
there are exactly two edges, lie inside the channel between them (the polygon
closed by joining the edges' ends). :meth:`Scene.load` reports every problem as a
``ValueError`` naming the file, the entry and the problem.

The channel's two closing segments (its open **ends**) are not walls: they carry
no repulsive potential (the paper's Eq 21 sums obstacles and edges only), but a
path that crosses one has left the channel, and :meth:`Scene.collides` says so.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from numpy.typing import ArrayLike, NDArray

from magcarrier.paper import RESERVOIR_SIZE
from magcarrier.planning.geometry import (
    SegmentSet,
    point_circle_distance,
    point_segment_distance,
    segment_circle_clearance,
    segment_segment_distance,
    segments_cross,
)
from magcarrier.resources import data_dir
from magcarrier.validation import (
    ParameterError,
    require,
    require_in_range,
    require_points,
    require_positive,
)

__all__ = [
    "SCENES_DIR",
    "SCENES_ENV",
    "Obstacle",
    "Scene",
    "default_particle_radius",
    "find_scene",
    "random_scene",
    "scene_dirs",
    "scene_path",
]

#: Folder of the shipped scenes: ``data/scenes/`` in a source checkout, else the package data.
SCENES_DIR = data_dir("scenes")

#: Environment variable naming extra scene folders (``os.pathsep``-separated),
#: searched before :data:`SCENES_DIR`; set it where the package is installed
#: without the source tree, e.g. ``MAGCARRIER_SCENES=/path/to/magcarrier/data/scenes``.
SCENES_ENV = "MAGCARRIER_SCENES"


def default_particle_radius() -> float:
    """Radius of the default particle, m (:class:`magcarrier.physics.particle.Particle`)."""
    # Lazy: importing magcarrier.physics loads its package (scipy.interpolate/integrate for
    # the actuation map and the iron core), which reading or planning a scene never needs.
    from magcarrier.physics.particle import Particle

    return float(Particle().radius)


def scene_dirs() -> list[Path]:
    """Folders searched for named scenes: those in ``$MAGCARRIER_SCENES``, then :data:`SCENES_DIR`."""
    extra = [Path(d) for d in os.environ.get(SCENES_ENV, "").split(os.pathsep) if d]
    return [*extra, SCENES_DIR]


def scene_path(name: str) -> Path:
    """Path of a named scene, e.g. ``scene_path("paper")`` → ``data/scenes/paper.toml``.

    Parameters
    ----------
    name : str
        File stem of the scene (``"paper"``, ``"straight"``, ``"blocked"`` …).

    Returns
    -------
    Path
        ``<folder>/<name>.toml`` in the first folder of :func:`scene_dirs` that has it.

    Raises
    ------
    FileNotFoundError
        Naming the folders searched, when none has the scene (an installed package
        without the source tree needs ``$MAGCARRIER_SCENES``, see :data:`SCENES_ENV`).
    """
    dirs = scene_dirs()
    for d in dirs:
        f = d / f"{name}.toml"
        if f.is_file():
            return f
    raise FileNotFoundError(
        f"scene {name!r} not found in {', '.join(map(str, dirs))} "
        f"(set {SCENES_ENV} to a folder of scene TOML files)"
    )


def find_scene(scene: str | Path) -> Path:
    """A scene file, or the file of a named scene (:func:`scene_path`).

    Parameters
    ----------
    scene : str or Path
        Path of a scene TOML file, or a bare name without suffix or folder
        (``"paper"``) looked up with :func:`scene_path`.

    Returns
    -------
    Path
        An existing file.

    Raises
    ------
    FileNotFoundError
        ``"scene file not found: …"`` for a path that is not a file (``"… is a folder
        …"`` for a folder); the message of :func:`scene_path` for an unknown name.
    """
    file = Path(scene)
    if file.is_file():
        return file
    if file.is_dir():
        raise FileNotFoundError(
            f"scene {str(scene)!r} is a folder, expected a scene TOML file or a scene name"
        )
    if file.suffix or len(file.parts) != 1:
        raise FileNotFoundError(f"scene file not found: {file}")
    return scene_path(str(file))


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A circular clot.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre, m.
    radius : float
        Radius, m, > 0.
    """

    center: NDArray[np.float64]
    radius: float

    def __post_init__(self) -> None:
        c = require_points("center", self.center, dim=2)
        require(c.shape == (2,), "center", c, "an array of shape (2,)")
        c.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", require_positive("radius", self.radius))


def _polyline(name: str, value: ArrayLike) -> NDArray[np.float64]:
    p = require_points(name, value, dim=2)
    require(p.ndim == 2 and p.shape[0] >= 2, name, p, "an array of shape (k, 2), k >= 2")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    require(bool(np.all(seg > 0)), name, p, "free of repeated consecutive points")
    return p


def _self_intersects(p: NDArray[np.float64]) -> bool:
    """Whether a polyline crosses, touches or folds back on itself."""
    a, b = p[:-1], p[1:]
    k = a.shape[0]
    if k >= 2:  # adjacent segments folding back (collinear, opposite directions)
        u, v = b[:-1] - a[:-1], b[1:] - a[1:]
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        dot = np.einsum("ij,ij->i", u, v)
        if np.any((np.abs(cross) <= 1e-12 * np.hypot(*u.T) * np.hypot(*v.T)) & (dot < 0)):
            return True
    if k >= 3:
        d = segment_segment_distance(a, b, a, b)
        i, j = np.triu_indices(k, 2)
        if np.any(d[i, j] == 0.0):
            return True
    return False


@dataclass(frozen=True, eq=False)
class Scene:
    """A planning scene in the reservoir frame (SI).

    Parameters
    ----------
    name : str
        Identifier (non-empty).
    start, goal : array_like, shape (2,)
        Start and goal of the particle centre, m.
    edges : tuple of array_like, each shape (k, 2)
        Channel walls as polylines, m.
    obstacles : tuple of Obstacle
        Circular clots.
    particle_radius : float
        Particle radius, m; default :func:`default_particle_radius`.
    description : str
        Free text (where the coordinates come from).

    Raises
    ------
    ParameterError
        Naming the entry (``start``, ``edge[1]``, ``obstacle[0].radius`` …) and the problem.

    Examples
    --------
    >>> from magcarrier import Scene
    >>> from magcarrier.planning import find_scene
    >>> scene = Scene.load(find_scene("paper"))  # data/scenes/paper.toml
    >>> len(scene.obstacles), (scene.start * 1e3).tolist(), (scene.goal * 1e3).tolist()  # mm
    (3, [-1.3, -0.91], [1.3, 0.7])
    >>> bool(scene.clearance([scene.start])[0] > 0)
    True
    """

    name: str
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    edges: tuple[NDArray[np.float64], ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    particle_radius: float = field(default_factory=default_particle_radius)
    description: str = ""

    def __post_init__(self) -> None:
        require(
            isinstance(self.name, str) and bool(self.name), "name", self.name, "a non-empty string"
        )
        set_ = object.__setattr__
        for key in ("start", "goal"):
            v = require_points(key, getattr(self, key), dim=2)
            require(v.shape == (2,), key, v, "an array of shape (2,)")
            v.setflags(write=False)
            set_(self, key, v)
        # a particle that fits the reservoir (under half its side)
        set_(self, "particle_radius", require_in_range(
            "particle_radius", self.particle_radius, 0.0, RESERVOIR_HALF_WIDTH, lo_open=True, hi_open=True
        ))  # fmt: skip
        edges = []
        for i, e in enumerate(self.edges):
            p = _polyline(f"edge[{i}]", e)
            require(
                not _self_intersects(p), f"edge[{i}]", p, "a polyline that does not cross itself"
            )
            p.setflags(write=False)
            edges.append(p)
        set_(self, "edges", tuple(edges))
        for i, o in enumerate(self.obstacles):
            require(isinstance(o, Obstacle), f"obstacle[{i}]", o, "an Obstacle")
        set_(self, "obstacles", tuple(self.obstacles))
        _check_reservoir(self)
        for i in range(len(edges)):
            for j in range(i + 1, len(edges)):
                a, b = edges[i], edges[j]
                gap = segment_segment_distance(a[:-1], a[1:], b[:-1], b[1:]).min()
                require(gap > 0, f"edge[{i}]/edge[{j}]", gap, "edges that do not cross or touch")
        # cached flat geometry for the planner. Every item is a segment: an obstacle
        # is a degenerate segment (its centre) with its radius subtracted.
        centers = np.array([o.center for o in self.obstacles]).reshape(-1, 2)
        radii = np.array([o.radius for o in self.obstacles], dtype=np.float64)
        set_(self, "_centers", centers)
        set_(self, "_radii", radii)
        if edges:
            a = np.concatenate([e[:-1] for e in edges])
            b = np.concatenate([e[1:] for e in edges])
            owner = np.concatenate([np.full(len(e) - 1, i) for i, e in enumerate(edges)])
        else:
            a = b = np.zeros((0, 2))
            owner = np.zeros(0, dtype=int)
        set_(self, "_seg_a", a)
        set_(self, "_seg_b", b)
        set_(self, "_seg_owner", owner)
        poly = self.channel_polygon()
        if poly is None:
            ends_a = ends_b = np.zeros((0, 2))
        else:  # the two closing segments of the channel polygon (its open ends)
            n0 = len(edges[0])
            ends_a = np.array([poly[n0 - 1], poly[-1]])
            ends_b = np.array([poly[n0], poly[0]])
        set_(self, "_ends_a", ends_a)
        set_(self, "_ends_b", ends_b)
        n_o = len(radii)
        set_(self, "_all_a", np.concatenate([centers, a, ends_a]))
        set_(self, "_all_b", np.concatenate([centers, b, ends_b]))
        set_(self, "_all_r", np.concatenate([radii, np.zeros(len(a) + len(ends_a))]))
        set_(self, "_all_segments", SegmentSet(self._all_a, self._all_b))
        bounds = n_o + np.cumsum([0] + [len(e) - 1 for e in edges])
        slices = tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
        set_(self, "_edge_slices", slices)
        k_max = max((len(e) - 1 for e in edges), default=0)
        inf_slot = n_o + len(a) + len(ends_a)  # index of an appended +inf column
        pad = np.full((len(edges), k_max), inf_slot, dtype=int)
        for i, (s0, s1) in enumerate(slices):
            pad[i, : s1 - s0] = np.arange(s0, s1)
        set_(self, "_edge_pad", pad)
        for key in ("start", "goal"):
            p = getattr(self, key)
            d, _ = self.item_distances(p)
            c = float(np.min(d, initial=np.inf))
            if c < self.particle_radius:
                k = int(np.argmin(d))
                item = f"obstacle[{k}]" if k < n_o else f"edge[{k - n_o}]"
                where = "inside" if c < 0 else "too close to"
                raise ParameterError(
                    key,
                    p,
                    f"at least particle_radius ({self.particle_radius:g} m) from every obstacle "
                    f"and edge ({where} {item}: clearance {c:g} m)",
                )
            if len(edges) == 2:
                require(
                    bool(self.inside_channel(p)),
                    key,
                    p,
                    "inside the channel between edge[0] and edge[1]",
                )

    # ------------------------------------------------------------------ geometry
    @property
    def centers(self) -> NDArray[np.float64]:
        """Obstacle centres, shape (m, 2), m."""
        return self._centers

    @property
    def radii(self) -> NDArray[np.float64]:
        """Obstacle radii, shape (m,), m."""
        return self._radii

    @property
    def segments(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int_]]:
        """All edge segments: start points (k, 2) m, end points (k, 2) m, owning edge (k,)."""
        return self._seg_a, self._seg_b, self._seg_owner

    def channel_polygon(self) -> NDArray[np.float64] | None:
        """The channel as a closed polygon (vertices (v, 2), m), or None without two edges.

        The two edges are joined end to end in the order that does not make the
        closing segments cross.
        """
        if len(self.edges) != 2:
            return None
        e0, e1 = self.edges
        crossed = segment_segment_distance(e0[-1], e1[-1], e1[0], e0[0])[0, 0] == 0.0
        return np.concatenate([e0, e1 if crossed else e1[::-1]])

    def inside_channel(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether points (..., 2), m, lie inside the channel polygon (all True without two edges)."""
        from matplotlib.path import Path as MplPath  # lazy: matplotlib only for channel scenes

        p = np.asarray(points, dtype=np.float64)
        poly = self.channel_polygon()
        if poly is None:
            return np.ones(p.shape[:-1], dtype=bool)
        inside = MplPath(poly, closed=False).contains_points(p.reshape(-1, 2))
        return inside.reshape(p.shape[:-1])

    def inside_reservoir(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether the particle centred at each point (..., 2), m, is inside the reservoir.

        The reservoir is the square of side :data:`RESERVOIR_HALF_WIDTH` × 2 about the origin;
        the particle is inside when ``|x|, |y| <= RESERVOIR_HALF_WIDTH - particle_radius``
        (its wall is a physical boundary that no planner may cross, although an obstacle
        may reach through it), to within 1 pm (the rounding of grid coordinates: a start
        allowed at the limit stays inside).
        """
        p = np.asarray(points, dtype=np.float64)
        return np.all(np.abs(p) <= RESERVOIR_HALF_WIDTH - self.particle_radius + 1e-12, axis=-1)

    @property
    def ends(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The channel's open ends (closing segments of :meth:`channel_polygon`): (e, 2) each, m.

        Empty unless the scene has exactly two edges. They are not walls (no
        repulsion, Eq 21 has only obstacles and edges) but a path must not cross them.
        """
        return self._ends_a, self._ends_b

    def item_distances(
        self, points: ArrayLike, ends: bool = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distance from points to each obstacle surface and each edge, with gradients.

        Parameters
        ----------
        points : array_like, shape (..., 2)
            Query points, m.
        ends : bool
            Also return the distances to the channel's open ends (:attr:`ends`) as
            the last columns.

        Returns
        -------
        d : ndarray, shape (..., n_obstacles + n_edges [+ n_ends])
            Obstacles first (signed, negative inside), then edges (distance to the
            nearest segment of each polyline), then ends if asked, m.
        grad : ndarray, shape (..., n_obstacles + n_edges [+ n_ends], 2)
            Gradient of each distance (unit vectors; zero where undefined).
        """
        p = np.asarray(points, dtype=np.float64)
        ds, gs = self._all_segments.distance(p)
        ds = ds - self._all_r
        n_o, n_e = self._radii.shape[0], len(self.edges)
        if not n_e:
            return ds[..., :n_o], gs[..., :n_o, :]
        n_items = n_o + self._seg_a.shape[0]
        if ds.ndim == 1:  # one point (the planner's hot loop): slices are much cheaper
            m = n_o + n_e + (ds.shape[0] - n_items if ends else 0)
            d, g = np.empty(m), np.empty((m, 2))
            d[:n_o], g[:n_o] = ds[:n_o], gs[:n_o]
            for i, (s0, s1) in enumerate(self._edge_slices):
                k = s0 + int(np.argmin(ds[s0:s1]))
                d[n_o + i], g[n_o + i] = ds[k], gs[k]
            if ends:
                d[n_o + n_e :], g[n_o + n_e :] = ds[n_items:], gs[n_items:]
            return d, g
        # nearest segment of each edge: gather into (..., n_edges, k_max), pad with +inf
        pad = self._edge_pad
        ds_pad = np.concatenate([ds, np.full((*ds.shape[:-1], 1), np.inf)], axis=-1)[..., pad]
        k = np.argmin(ds_pad, axis=-1)
        idx = pad[np.arange(pad.shape[0]), k]
        de = np.take_along_axis(ds, idx, axis=-1)
        ge = np.take_along_axis(gs, idx[..., None], axis=-2)
        parts_d, parts_g = [ds[..., :n_o], de], [gs[..., :n_o, :], ge]
        if ends:
            parts_d.append(ds[..., n_items:])
            parts_g.append(gs[..., n_items:, :])
        return np.concatenate(parts_d, axis=-1), np.concatenate(parts_g, axis=-2)

    def clearance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from points to the nearest obstacle surface or edge segment.

        Parameters
        ----------
        points : array_like, shape (..., 2)
            Query points, m.

        Returns
        -------
        ndarray, shape (...,)
            m; negative inside an obstacle; ``inf`` in an empty scene.
        """
        p = np.asarray(points, dtype=np.float64)
        dc, _ = point_circle_distance(p, self._centers, self._radii)
        ds, _ = point_segment_distance(p, self._seg_a, self._seg_b)
        d = np.concatenate([dc, ds], axis=-1)
        return np.min(d, axis=-1, initial=np.inf)

    def path_clearance(self, path: ArrayLike) -> float:
        """Smallest clearance along a polyline, every segment checked (not only vertices).

        Parameters
        ----------
        path : array_like, shape (n, 2)
            Polyline, m (n >= 1).

        Returns
        -------
        float
            m; negative when a segment enters an obstacle, 0 when it touches or
            crosses an edge; ``inf`` in an empty scene.
        """
        p = require_points("path", path, dim=2).reshape(-1, 2)
        if p.shape[0] == 1:
            return float(self.clearance(p[0]))
        p0, p1 = p[:-1], p[1:]
        out = np.inf
        if self._radii.size:
            out = min(
                out, float(segment_circle_clearance(p0, p1, self._centers, self._radii).min())
            )
        if self._seg_a.size:
            out = min(out, float(segment_segment_distance(p0, p1, self._seg_a, self._seg_b).min()))
        return out

    def leaves_channel(self, path: ArrayLike) -> bool:
        """Whether a polyline (n, 2), m, crosses one of the channel's open :attr:`ends`."""
        p = require_points("path", path, dim=2).reshape(-1, 2)
        if p.shape[0] < 2 or not self._ends_a.size:
            return False
        return bool(segments_cross(p[:-1], p[1:], self._ends_a, self._ends_b).any())

    def collides(self, path: ArrayLike, radius: float | None = None) -> bool:
        """Whether a disc of ``radius`` swept along the polyline hits an obstacle or edge.

        Also True when the path leaves the channel through one of its open ends.

        Parameters
        ----------
        path : array_like, shape (n, 2)
            Polyline, m.
        radius : float, optional
            Disc radius, m; default ``self.particle_radius``.
        """
        r = (
            self.particle_radius
            if radius is None
            else require_positive("radius", radius, allow_zero=True)
        )
        return self.path_clearance(path) < r or self.leaves_channel(path)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """The scene as plain TOML-ready data (lists of floats)."""
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d["start"] = self.start.tolist()
        d["goal"] = self.goal.tolist()
        d["particle_radius"] = self.particle_radius
        d["edge"] = [{"points": e.tolist()} for e in self.edges]
        d["obstacle"] = [{"center": o.center.tolist(), "radius": o.radius} for o in self.obstacles]
        return d

    def save(self, path: str | Path) -> Path:
        """Write the scene as TOML and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(tomli_w.dumps(self.to_dict()).encode())
        return path

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scene:
        """Build a scene from parsed TOML data.

        Raises
        ------
        ParameterError
            Naming the entry and the problem (missing or unknown key, bad value).
        """
        _keys(
            data,
            "scene",
            required={"name", "start", "goal"},
            optional={"description", "particle_radius", "edge", "obstacle"},
        )
        edges_in = data.get("edge", [])
        obst_in = data.get("obstacle", [])
        require(isinstance(edges_in, list), "edge", edges_in, "an array of tables [[edge]]")
        require(isinstance(obst_in, list), "obstacle", obst_in, "an array of tables [[obstacle]]")
        edges = []
        for i, e in enumerate(edges_in):
            _keys(e, f"edge[{i}]", required={"points"})
            edges.append(_numbers(f"edge[{i}].points", e["points"]))
        obstacles = []
        for i, o in enumerate(obst_in):
            _keys(o, f"obstacle[{i}]", required={"center", "radius"})
            try:
                obstacles.append(
                    Obstacle(_numbers(f"obstacle[{i}].center", o["center"]), o["radius"])
                )
            except ParameterError as err:
                if err.name.startswith("obstacle["):
                    raise
                raise ParameterError(f"obstacle[{i}].{err.name}", err.value, err.valid) from None
        kwargs: dict[str, Any] = {}
        if "particle_radius" in data:
            kwargs["particle_radius"] = data["particle_radius"]
        return cls(
            name=data["name"],
            start=_numbers("start", data["start"]),
            goal=_numbers("goal", data["goal"]),
            edges=tuple(edges),
            obstacles=tuple(obstacles),
            description=str(data.get("description", "")),
            **kwargs,
        )

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read and validate a scene TOML file.

        Raises
        ------
        ValueError
            ``"<file>: <entry> = ... is out of range: must be ..."`` for every
            validation problem, ``"<file>: invalid TOML: ..."`` on a syntax error,
            ``"<file>: binary data ..."`` / ``"not UTF-8 text"`` / ``"is a folder"``
            for a file that is not TOML text (a UTF-8 byte-order mark is accepted).
        OSError
            When the file cannot be read.
        """
        path = Path(path)
        text = _read_text(path, "scene TOML")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{path}: invalid TOML: {err}") from None
        try:
            return cls.from_dict(data)
        except ParameterError as err:
            raise ValueError(f"{path}: {err}") from None


RESERVOIR_HALF_WIDTH = RESERVOIR_SIZE / 2
"""Half side of the paper's square reservoir, m: every scene coordinate lies in
``[-RESERVOIR_HALF_WIDTH, RESERVOIR_HALF_WIDTH]`` (start and goal one particle radius
inside)."""


def _check_reservoir(scene: Scene) -> None:
    """Raise :class:`ParameterError` for the first entry outside the reservoir (with a
    hint when the coordinates look like millimetres or micrometres)."""
    h = RESERVOIR_HALF_WIDTH
    entries: list[tuple[str, NDArray[np.float64], float]] = [
        ("start", scene.start, h - scene.particle_radius),
        ("goal", scene.goal, h - scene.particle_radius),
        *((f"edge[{i}]", e, h) for i, e in enumerate(scene.edges)),
        *((f"obstacle[{i}].center", o.center, h) for i, o in enumerate(scene.obstacles)),
    ]
    worst = max((float(np.max(np.abs(v))) for _, v, _ in entries), default=0.0)
    for name, v, lim in entries:
        if np.max(np.abs(v)) <= lim:
            continue
        hint = ""
        for unit, scale in (("millimetres", 1e-3), ("micrometres", 1e-6)):
            # in that unit the scene fits the reservoir, and is not plausibly metres
            if 10 * h <= worst and worst * scale <= h:
                hint = (
                    f"; the coordinates look like {unit}: scenes are in metres "
                    f"(e.g. {1.5:g} mm = 1.5e-3)"
                )
                break
        raise ParameterError(
            name,
            v,
            f"inside the {RESERVOIR_SIZE * 1e3:g} x {RESERVOIR_SIZE * 1e3:g} mm reservoir, "
            f"|x|, |y| <= {lim:g} m{hint}",
        )


def _read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark is dropped).

    Raises
    ------
    ValueError
        Naming the file when it is a folder, binary, or not UTF-8.
    """
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, expected a {what} file")
    data = path.read_bytes()
    if b"\x00" in data:
        raise ValueError(f"{path}: binary data (NUL bytes), expected a {what} text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path}: not UTF-8 text (byte {err.start}: {data[err.start : err.start + 1]!r}), "
            f"expected a {what} text file"
        ) from None


def _keys(table: Any, entry: str, required: set[str], optional: set[str] = frozenset()) -> None:
    require(isinstance(table, Mapping), entry, table, "a table")
    missing = sorted(required - set(table))
    require(not missing, f"{entry}.{missing[0]}" if missing else entry, "missing", "present")
    unknown = sorted(set(table) - required - set(optional))
    require(
        not unknown,
        f"{entry}.{unknown[0]}" if unknown else entry,
        "unknown key",
        f"one of {sorted(required | set(optional))}",
    )


def _numbers(entry: str, value: Any) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(entry, value, "numbers") from None
    return arr


def random_scene(
    seed: int,
    n_obstacles: int | None = None,
    *,
    particle_radius: float | None = None,
    min_gap: float = 250e-6,
    max_tries: int = 200,
) -> Scene:
    """A seeded random solvable channel scene inside the 3 mm × 3 mm region of interest.

    The channel runs along x from -1.5 mm to 1.5 mm, 0.6–1.0 mm wide (measured
    along y), with a random gentle bend; 1–5 clots of radius 80–200 µm sit at
    distinct x positions. Every clot leaves a gap of at least ``min_gap`` (surface
    to surface) on at least one side, and clots are at least ``min_gap`` apart, so a
    collision-free path from start (x = -1.35 mm) to goal (x = 1.35 mm) exists.

    Parameters
    ----------
    seed : int
        Seed of :func:`numpy.random.default_rng`.
    n_obstacles : int, optional
        Number of clots (1–5); random when None.
    particle_radius : float, optional
        m; default :func:`default_particle_radius`.
    min_gap : float
        Smallest passable gap, m (must exceed the particle diameter).
    max_tries : int
        Rejection-sampling attempts per clot.

    Returns
    -------
    Scene
    """
    rng = np.random.default_rng(seed)
    r_p = default_particle_radius() if particle_radius is None else particle_radius
    require(min_gap > 2 * r_p, "min_gap", min_gap, f"> particle diameter ({2 * r_p:g} m)")
    n = int(rng.integers(1, 6)) if n_obstacles is None else n_obstacles
    require(1 <= n <= 5, "n_obstacles", n, "in [1, 5]")
    width = rng.uniform(0.6e-3, 1.0e-3)
    xs = np.linspace(-1.5e-3, 1.5e-3, 5)
    ys = np.concatenate([[0.0], rng.uniform(-0.2e-3, 0.2e-3, 3), [0.0]])
    ys = ys + rng.uniform(-0.15e-3, 0.15e-3)
    lower = np.column_stack([xs, ys - width / 2])
    upper = np.column_stack([xs, ys + width / 2])
    obstacles: list[Obstacle] = []
    for _ in range(n):
        for _ in range(max_tries):
            r = rng.uniform(80e-6, 200e-6)
            x = rng.uniform(-1.0e-3, 1.0e-3)
            yc = float(np.interp(x, xs, ys))
            y = yc + rng.uniform(-width / 2, width / 2)
            lo, hi = y - r - (yc - width / 2), (yc + width / 2) - (y + r)  # side gaps (approx.)
            c = np.array([x, y])
            far = all(np.hypot(*(c - o.center)) - r - o.radius >= min_gap for o in obstacles)
            if max(lo, hi) >= min_gap * 1.3 and far:
                obstacles.append(Obstacle(c, r))
                break
    start = np.array([-1.35e-3, float(np.interp(-1.35e-3, xs, ys))])
    goal = np.array([1.35e-3, float(np.interp(1.35e-3, xs, ys))])
    return Scene(
        name=f"random-{seed}",
        start=start,
        goal=goal,
        edges=(lower, upper),
        obstacles=tuple(obstacles),
        particle_radius=r_p,
        description=f"random_scene(seed={seed})",
    )
