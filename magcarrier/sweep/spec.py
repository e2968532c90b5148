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
coil force is ``(1 + x)²`` the modelled one), ``susceptibility_mismatch``,
``diameter_mismatch`` and ``viscosity_mismatch`` (fractions; the fluid's viscosity, hence
the drag alone), ``current_levels`` (0 = continuous) and ``brownian`` (0/1). With
``design = "one_at_a_time"`` each axis is varied alone while the others stay at their
first value (the nominal); ``"grid"`` takes every combination.

``[sweep] metrics`` (optional) selects the metric columns (default: all of
:data:`METRICS`). The spec's *fingerprint* (SHA-256 of its canonical JSON) identifies
a sweep: a partial sweep is resumed only by the identical spec.

Every entry is checked when the spec is read, before any run: unknown tables and keys,
types (a list where a number is expected, a number where a table is), the sizes
bounded by :mod:`magcarrier.control.run_limits` (speeds, settle time, seeds, at most
:data:`~magcarrier.control.run_limits.MAX_SWEEP_RUNS` runs, counted without expanding the
cells) and every disturbance value against the simulator's own checks (``fps`` in
[1, 1000], ``latency_frames`` in 0-10, ...). The files it names (gains, scenes) are
checked by :func:`magcarrier.sweep.runner.check_inputs` before the first chunk.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from magcarrier.control.run_limits import (
    MAX_SEED,
    MAX_SWEEP_RUNS,
    check_duration,
    check_replicates,
    check_seed,
    check_speed,
)
from magcarrier.resources import source_root
from magcarrier.validation import ParameterError, require

__all__ = [
    "AXES",
    "METRICS",
    "RECORDED",
    "Cell",
    "ControllerSpec",
    "SweepSpec",
    "find_spec",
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
    "viscosity_mismatch": (float, 0.0),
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

RECORDED: dict[str, str] = {
    "reynolds_max": "peak particle Reynolds number (Eq 11) from the true speed (of a stopped "
    "run: before the stop, so at least this); above magcarrier.physics.particle.STOKES_RE_MAX "
    "(1) Stokes drag, the plant's, does not hold",
}
"""Columns every run table holds whatever ``metrics`` selects, and their meaning: what a
row's numbers rest on. They are not part of the spec, so adding one leaves the
fingerprints, and the resumption, of sweeps already on disk as they were (their rows from
before hold NaN there)."""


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
        check_replicates("sweep.seeds", self.seeds)
        check_seed("sweep.base_seed", self.base_seed)
        # replicate r runs with seed base_seed + r: the last one must still be a seed
        require(
            self.base_seed + self.seeds - 1 <= MAX_SEED,
            "sweep.base_seed",
            self.base_seed,
            f"<= {MAX_SEED - self.seeds + 1} (base_seed + seeds - 1 <= 2**63 - 1)",
        )
        require(
            isinstance(self.chunk_size, int) and self.chunk_size >= 1,
            "sweep.chunk_size",
            self.chunk_size,
            ">= 1",
        )
        check_duration("sweep.settle_time", self.settle_time, allow_zero=True)
        require(
            len(self.scenes) + len(self.random_scenes) >= 1,
            "scenes",
            self.scenes,
            "at least one scene (names or random)",
        )
        require(len(self.speeds) >= 1, "speeds.values", self.speeds, "at least one speed")
        for v in self.speeds:
            check_speed("speeds.values", v)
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
            require(
                c.kind != "mpc" or c.gains == "",
                f"controllers.{c.name}.gains",
                c.gains,
                "absent: the MPC takes no gain file (it runs on its defaults)",
            )
        for axis, values in self.axes.items():
            require(axis in AXES, "disturbances", axis, f"one of {sorted(AXES)}")
            require(len(values) >= 1, f"disturbances.{axis}", values, "a non-empty list")
            for v in values:
                _check_axis_value(axis, v)
        for m in self.metrics:
            require(m in METRICS, "sweep.metrics", m, f"one of {sorted(METRICS)}")
        require(
            self.n_runs <= MAX_SWEEP_RUNS,
            "number of runs (cells x scenes x speeds x seeds)",
            self.n_runs,
            f"<= {MAX_SWEEP_RUNS} (run_limits.MAX_SWEEP_RUNS): fewer seeds, values or cells",
        )

    # -- identity -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Canonical plain form (the fingerprint's input; what ``manifest.json`` stores)."""
        d = asdict(self)
        d["axes"] = {k: list(v) for k, v in sorted(self.axes.items())}
        return d

    def differences(self, stored: Mapping[str, Any]) -> list[str]:
        """The entries in which this spec differs from ``stored`` (a :meth:`to_dict` read
        back from JSON), one level into the disturbance axes (``axes.noise_std``).

        Parameters
        ----------
        stored : mapping
            A spec's canonical form, as ``manifest.json`` holds it.

        Returns
        -------
        list of str
            Sorted names; empty when the two are the same spec.
        """
        # the stored form went through JSON: compare the same form (tuples become lists)
        mine = json.loads(json.dumps(self.to_dict()))
        out = []
        for k in sorted(set(stored) | set(mine)):
            a, b = stored.get(k), mine.get(k)
            if k == "axes" and isinstance(a, dict) and isinstance(b, dict):
                out += [f"axes.{x}" for x in sorted(set(a) | set(b)) if a.get(x) != b.get(x)]
            elif a != b:
                out.append(k)
        return out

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
        return (len(self.scenes) + len(self.random_scenes)) * len(self.speeds) * self.seeds

    @property
    def n_cells(self) -> int:
        """Number of cells, counted without expanding them (:meth:`cells`)."""
        sizes = [len(self.axes.get(a, (0,))) for a in AXES]
        if self.design == "grid":
            combos = math.prod(sizes)
        else:
            combos = 1 + sum(n - 1 for n in sizes)
        return len(self.controllers) * combos

    @property
    def n_runs(self) -> int:
        """Total number of runs."""
        return self.n_cells * self.runs_per_cell


def _check_axis_value(axis: str, value: float | int) -> None:
    """A disturbance value checked by the simulator's own parameter classes (the same bounds
    a run would meet), naming the spec entry."""
    from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling

    build = {
        "meniscus_strength": lambda v: Meniscus(strength=v),
        "noise_std": lambda v: Disturbances(noise_std=v),
        "latency_frames": lambda v: Sampling(latency_frames=v),
        "fps": lambda v: Sampling(fps=v),
        "core_factor_mismatch": lambda v: Mismatch(core_factor=v),
        "susceptibility_mismatch": lambda v: Mismatch(susceptibility=v),
        "diameter_mismatch": lambda v: Mismatch(diameter=v),
        "viscosity_mismatch": lambda v: Mismatch(viscosity=v),
        "current_levels": lambda v: Disturbances(current_levels=v),
        "brownian": lambda v: require(v in (0, 1), "brownian", v, "0 or 1"),
    }[axis]
    try:
        build(value)
    except ParameterError as err:
        raise ParameterError(f"disturbances.{axis}", value, err.valid) from None


def _as_tuple(entry: str, v: Any, kind: type) -> tuple:
    values = v if isinstance(v, list) else [v]
    out = []
    for x in values:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ParameterError(entry, x, f"a number ({kind.__name__})")
        if kind is int:
            if isinstance(x, float) and not x.is_integer():  # 1.5, inf and nan
                raise ParameterError(entry, x, "an integer")
            out.append(int(x))
        elif isinstance(x, int) and abs(x) > 2**1023:  # TOML integers are unbounded here
            raise ParameterError(entry, x, "a finite number")
        else:
            out.append(float(x))
    return tuple(out)


def _scalar(entry: str, v: Any, kind: type) -> Any:
    """One number of ``kind`` (not a list of them)."""
    if isinstance(v, list):
        raise ParameterError(entry, v, f"one number ({kind.__name__}), not a list")
    return _as_tuple(entry, v, kind)[0]


def _table(entry: str, v: Any) -> dict[str, Any]:
    """A TOML table (a mapping), refused in one line when it is anything else."""
    require(isinstance(v, Mapping), entry, v, "a table")
    return dict(v)


def _text(entry: str, v: Any) -> str:
    require(isinstance(v, str), entry, v, "a string")
    return v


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
    sw = _table("sweep", d.get("sweep", {}))
    sw_keys = {"name", "model", "design", "seeds", "base_seed", "settle_time", "chunk_size",
               "metrics"}  # fmt: skip
    for k in sw:
        require(k in sw_keys, "sweep", k, f"one of {sorted(sw_keys)}")
    sc = _table("scenes", d.get("scenes", {}))
    for k in sc:
        require(k in ("names", "random"), "scenes", k, "'names' or 'random'")
    rnd = sc.get("random")
    random_seeds: tuple[int, ...] = ()
    if rnd is not None:
        require(isinstance(rnd, Mapping), "scenes.random", rnd, "{ count = N, seed = S }")
        for k in rnd:
            require(k in ("count", "seed"), "scenes.random", k, "'count' or 'seed'")
        count = int(_scalar("scenes.random.count", rnd.get("count", 0), int))
        seed0 = check_seed(
            "scenes.random.seed", _scalar("scenes.random.seed", rnd.get("seed", 0), int)
        )
        require(0 <= count <= 1000, "scenes.random.count", count, "in [0, 1000]")
        random_seeds = tuple(seed0 + i for i in range(count))
    names = sc.get("names", [])
    require(
        isinstance(names, list) and all(isinstance(n, str) for n in names),
        "scenes.names",
        names,
        "a list of scene names or paths",
    )
    sp = _table("speeds", d.get("speeds", {}))
    for k in sp:
        require(k == "values", "speeds", k, "'values' (m/s)")
    ctrls = []
    listed = d.get("controllers", [])
    require(isinstance(listed, list), "controllers", listed, "a list of [[controllers]] tables")
    for i, c in enumerate(listed):
        c = _table(f"controllers[{i}]", c)
        for k in c:
            require(k in ("name", "kind", "gains"), f"controllers[{i}]", k, "name, kind, gains")
        kind = _text(f"controllers[{i}].kind", c.get("kind", ""))
        ctrls.append(
            ControllerSpec(
                _text(f"controllers[{i}].name", c.get("name", kind)),
                kind,
                _text(
                    f"controllers[{i}].gains",
                    c.get("gains", "" if kind == "mpc" else f"{kind}_tuned.json"),
                ),
            )
        )
    axes = {}
    for k, v in _table("disturbances", d.get("disturbances", {})).items():
        require(k in AXES, "disturbances", k, f"one of {sorted(AXES)}")
        axes[k] = _as_tuple(f"disturbances.{k}", v, AXES[k][0])
    metrics = sw.get("metrics", list(METRICS))
    require(
        isinstance(metrics, list) and all(isinstance(m, str) for m in metrics),
        "sweep.metrics",
        metrics,
        f"a list of metric names ({', '.join(METRICS)})",
    )
    return SweepSpec(
        name=_text("sweep.name", sw.get("name", "sweep")),
        model=_text("sweep.model", sw.get("model", "full")),
        design=_text("sweep.design", sw.get("design", "grid")),
        seeds=int(_scalar("sweep.seeds", sw.get("seeds", 4), int)),
        base_seed=int(_scalar("sweep.base_seed", sw.get("base_seed", 0), int)),
        settle_time=float(_scalar("sweep.settle_time", sw.get("settle_time", 3.0), float)),
        chunk_size=int(_scalar("sweep.chunk_size", sw.get("chunk_size", 64), int)),
        scenes=tuple(names),
        random_scenes=random_seeds,
        speeds=_as_tuple("speeds.values", sp.get("values", []), float),
        controllers=tuple(ctrls),
        axes=axes,
        metrics=tuple(metrics),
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


def find_spec(spec: str | Path) -> Path:
    """A spec file: a path, or the name of a shipped spec (``data/sweeps/<name>.toml``)."""
    p = Path(spec)
    if p.is_file():
        return p
    root = source_root()
    here = Path(__file__).resolve().parents[1]
    for folder in [*([root / "data" / "sweeps"] if root else []), here / "_data" / "sweeps"]:
        cand = folder / f"{p.stem if p.suffix == '.toml' else p.name}.toml"
        if cand.is_file():
            return cand
    raise ParameterError("spec", str(spec), "a TOML file or a shipped sweep name (data/sweeps)")
