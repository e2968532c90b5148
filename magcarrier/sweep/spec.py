"""The declarative sweep spec (TOML): what to vary, how often, what to measure.

A spec file looks like ``data/sweeps/example.toml``::

    [sweep]
    name = "example"
    model = "full"              # plant: "paper" or "full"
    design = "grid"             # "grid" (every combination) or "one_at_a_time"
    seeds = 4                   # replicates per cell
    base_seed = 0               # replicate r uses seed base_seed + r in every cell
    settle_time = 3.0           # s held at the goal after the reference ends
    chunk_size = 64             # seeds per chunk (one vectorised batch, one file)

    [scenes]
    names = ["straight"]        # shipped scene names or TOML paths
    random = { count = 2, seed = 7 }   # optional: random_scene(seed + i), i < count

    [speeds]
    values = [2.5e-4, 5e-4]     # m/s

    [[controllers]]
    name = "pid"
    kind = "pid"                # pid | npid | anpid | mpc (mpc: no gain file, its defaults)
    gains = "pid_tuned.json"    # a file in data/gains or a path

    [disturbances]              # each key an axis, each value the list of its values
    meniscus_strength = [0.0, 1.0]
    noise_std = [0.0, 2e-6]     # m

Disturbance axes (SI): ``meniscus_strength`` (0 = no meniscus), ``noise_std`` (m),
``latency_frames``, ``fps`` (frames/s), ``core_factor_mismatch`` (fraction: the true
coil force is ``(1 + x)²`` the modelled one), ``susceptibility_mismatch`` and
``diameter_mismatch`` (fractions), ``current_levels`` (0 = continuous) and ``brownian``
(0/1). With ``design = "one_at_a_time"`` each axis is varied alone while the others
stay at their first value (the nominal); ``"grid"`` takes every combination.

``[sweep] metrics`` (optional) selects the metric columns (default: all of
:data:`METRICS`). The spec's *fingerprint* (SHA-256 of its canonical JSON) identifies
a sweep: a partial sweep is resumed only by the identical spec.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from magcarrier.validation import ParameterError, require

__all__ = [
    "AXES",
    "METRICS",
    "Cell",
    "ControllerSpec",
    "SweepSpec",
    "load_spec",
]

AXES: dict[str, tuple[type, float | int]] = {
    "meniscus_strength": (float, 0.0),
    "noise_std": (float, 0.0),
    "latency_frames": (int, 1),
    "fps": (float, 30.0),
    "core_factor_mismatch": (float, 0.0),
    "susceptibility_mismatch": (float, 0.0),
    "diameter_mismatch": (float, 0.0),
    "current_levels": (int, 0),
    "brownian": (int, 0),
}
"""Disturbance axes: name → (type, value when the spec does not list the axis)."""

METRICS: dict[str, str] = {
    "reached": "goal reached within the tolerance and held to the end (bool)",
    "collided": "the particle touched an obstacle or an edge (bool)",
    "ise_x_mm2s": "integral of the squared tracking error, x, mm²·s",
    "ise_y_mm2s": "integral of the squared tracking error, y, mm²·s",
    "sse_um": "steady-state error over the last window, µm",
    "max_dev_um": "largest deviation from the reference, µm",
    "time_to_goal_s": "time to reach the goal, s (NaN where not reached)",
    "saturation_s": "time with a coil current at its limit (saturated ticks / fps), s",
    "duration_s": "evaluated run length (reference + settle), s",
    "outcome": "'ok' or the run monitor's stop (non_finite, left_reservoir, runaway)",
}
"""Metric columns of the run table and their meaning."""


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of the sweep: a label, a kind and a gain file (loop units)."""

    name: str
    kind: str
    gains: str


@dataclass(frozen=True)
class Cell:
    """One group of runs sharing a loop structure: a controller and disturbance values.

    ``values`` maps every axis of :data:`AXES` to its value in this cell.
    """

    controller: ControllerSpec
    values: tuple[tuple[str, float | int], ...]

    def value(self, axis: str) -> float | int:
        return dict(self.values)[axis]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep spec (see the module docstring).

    Parameters
    ----------
    name : str
    model : {"paper", "full"}
    design : {"grid", "one_at_a_time"}
    seeds : int
        Replicates per cell (>= 1).
    base_seed : int
    settle_time : float
        s (>= 0).
    chunk_size : int
        Runs per chunk (>= 1).
    scenes : tuple of str
        Shipped scene names or paths.
    random_scenes : tuple of int
        Seeds of :func:`magcarrier.planning.scene.random_scene`.
    speeds : tuple of float
        m/s, each in (0, 0.1).
    controllers : tuple of ControllerSpec
    axes : dict of str to tuple
        Disturbance axes listed by the spec and their values.
    metrics : tuple of str
    """

    name: str
    model: str
    design: str
    seeds: int
    base_seed: int
    settle_time: float
    chunk_size: int
    scenes: tuple[str, ...]
    random_scenes: tuple[int, ...]
    speeds: tuple[float, ...]
    controllers: tuple[ControllerSpec, ...]
    axes: dict[str, tuple[float | int, ...]] = field(default_factory=dict)
    metrics: tuple[str, ...] = tuple(METRICS)

    def __post_init__(self) -> None:
        require(self.model in ("paper", "full"), "sweep.model", self.model, "'paper' or 'full'")
        require(
            self.design in ("grid", "one_at_a_time"),
            "sweep.design",
            self.design,
            "'grid' or 'one_at_a_time'",
        )
        require(self.seeds >= 1, "sweep.seeds", self.seeds, ">= 1")
        require(self.chunk_size >= 1, "sweep.chunk_size", self.chunk_size, ">= 1")
        require(self.settle_time >= 0, "sweep.settle_time", self.settle_time, ">= 0 (s)")
        require(
            len(self.scenes) + len(self.random_scenes) >= 1,
            "scenes",
            self.scenes,
            "at least one scene (names or random)",
        )
        require(len(self.speeds) >= 1, "speeds.values", self.speeds, "at least one speed")
        for v in self.speeds:
            require(0 < v < 0.1, "speeds.values", v, "in (0, 0.1) m/s")
        require(len(self.controllers) >= 1, "controllers", (), "at least one [[controllers]]")
        names = [c.name for c in self.controllers]
        require(len(set(names)) == len(names), "controllers.name", names, "distinct names")
        for c in self.controllers:
            require(
                c.kind in ("pid", "npid", "anpid", "mpc"),
                f"controllers.{c.name}.kind",
                c.kind,
                "pid, npid, anpid or mpc",
            )
        for axis, values in self.axes.items():
            require(axis in AXES, "disturbances", axis, f"one of {sorted(AXES)}")
            require(len(values) >= 1, f"disturbances.{axis}", values, "a non-empty list")
        for m in self.metrics:
            require(m in METRICS, "sweep.metrics", m, f"one of {sorted(METRICS)}")

    # -- identity -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Canonical plain form (the fingerprint's input)."""
        d = asdict(self)
        d["axes"] = {k: list(v) for k, v in sorted(self.axes.items())}
        return d

    @property
    def fingerprint(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`to_dict`."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    # -- expansion ----------------------------------------------------------------------
    @property
    def scene_keys(self) -> tuple[str, ...]:
        """Scene labels: the names given, then ``random-<seed>``."""
        return (*self.scenes, *(f"random-{s}" for s in self.random_scenes))

    def axis_values(self) -> dict[str, tuple[float | int, ...]]:
        """Every axis of :data:`AXES` with its values (default value when not listed)."""
        return {a: tuple(self.axes.get(a, (AXES[a][1],))) for a in AXES}

    def cells(self) -> list[Cell]:
        """The cells (controller × disturbance combination), in a fixed order."""
        vals = self.axis_values()
        names = list(vals)
        if self.design == "grid":
            combos = list(itertools.product(*vals.values()))
        else:
            nominal = tuple(v[0] for v in vals.values())
            combos = [nominal]
            for i, a in enumerate(names):
                for v in vals[a][1:]:
                    c = list(nominal)
                    c[i] = v
                    combos.append(tuple(c))
        return [
            Cell(ctrl, tuple(zip(names, combo, strict=True)))
            for ctrl in self.controllers
            for combo in combos
        ]

    @property
    def runs_per_cell(self) -> int:
        """Scenes × speeds × seeds."""
        return len(self.scene_keys) * len(self.speeds) * self.seeds

    @property
    def n_runs(self) -> int:
        """Total number of runs."""
        return len(self.cells()) * self.runs_per_cell


def _as_tuple(entry: str, v: Any, kind: type) -> tuple:
    values = v if isinstance(v, list) else [v]
    out = []
    for x in values:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ParameterError(entry, x, f"a number ({kind.__name__})")
        if kind is int and float(x) != int(x):
            raise ParameterError(entry, x, "an integer")
        out.append(kind(x))
    return tuple(out)


def spec_from_mapping(d: Mapping[str, Any]) -> SweepSpec:
    """Build a :class:`SweepSpec` from the parsed TOML tables.

    Raises
    ------
    ParameterError
        On unknown tables or keys, or values out of range (naming the entry).
    """
    known = {"sweep", "scenes", "speeds", "controllers", "disturbances"}
    for k in d:
        require(k in known, "spec table", k, f"one of {sorted(known)}")
    sw = dict(d.get("sweep", {}))
    sw_keys = {"name", "model", "design", "seeds", "base_seed", "settle_time", "chunk_size",
               "metrics"}  # fmt: skip
    for k in sw:
        require(k in sw_keys, "sweep", k, f"one of {sorted(sw_keys)}")
    sc = dict(d.get("scenes", {}))
    for k in sc:
        require(k in ("names", "random"), "scenes", k, "'names' or 'random'")
    rnd = sc.get("random")
    random_seeds: tuple[int, ...] = ()
    if rnd is not None:
        require(isinstance(rnd, Mapping), "scenes.random", rnd, "{ count = N, seed = S }")
        count = int(_as_tuple("scenes.random.count", rnd.get("count", 0), int)[0])
        seed0 = int(_as_tuple("scenes.random.seed", rnd.get("seed", 0), int)[0])
        require(0 <= count <= 1000, "scenes.random.count", count, "in [0, 1000]")
        random_seeds = tuple(seed0 + i for i in range(count))
    names = sc.get("names", [])
    require(
        isinstance(names, list) and all(isinstance(n, str) for n in names),
        "scenes.names",
        names,
        "a list of scene names or paths",
    )
    sp = dict(d.get("speeds", {}))
    for k in sp:
        require(k == "values", "speeds", k, "'values' (m/s)")
    ctrls = []
    for i, c in enumerate(d.get("controllers", [])):
        require(isinstance(c, Mapping), f"controllers[{i}]", c, "a table")
        for k in c:
            require(k in ("name", "kind", "gains"), f"controllers[{i}]", k, "name, kind, gains")
        kind = str(c.get("kind", ""))
        ctrls.append(
            ControllerSpec(
                str(c.get("name", kind)),
                kind,
                str(c.get("gains", "" if kind == "mpc" else f"{kind}_tuned.json")),
            )
        )
    axes = {}
    for k, v in dict(d.get("disturbances", {})).items():
        require(k in AXES, "disturbances", k, f"one of {sorted(AXES)}")
        axes[k] = _as_tuple(f"disturbances.{k}", v, AXES[k][0])
    return SweepSpec(
        name=str(sw.get("name", "sweep")),
        model=str(sw.get("model", "full")),
        design=str(sw.get("design", "grid")),
        seeds=int(_as_tuple("sweep.seeds", sw.get("seeds", 4), int)[0]),
        base_seed=int(_as_tuple("sweep.base_seed", sw.get("base_seed", 0), int)[0]),
        settle_time=float(_as_tuple("sweep.settle_time", sw.get("settle_time", 3.0), float)[0]),
        chunk_size=int(_as_tuple("sweep.chunk_size", sw.get("chunk_size", 64), int)[0]),
        scenes=tuple(names),
        random_scenes=random_seeds,
        speeds=_as_tuple("speeds.values", sp.get("values", []), float),
        controllers=tuple(ctrls),
        axes=axes,
        metrics=tuple(sw.get("metrics", tuple(METRICS))),
    )


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec TOML file.

    Raises
    ------
    ParameterError
        On a missing or malformed file (naming it) or invalid entries.
    """
    p = Path(path)
    try:
        d = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise ParameterError("spec", str(p), f"a readable TOML file ({err.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ParameterError("spec", str(p), f"valid TOML ({err})") from None
    return spec_from_mapping(d)
