"""MPC vs PID vs A-NPID over plant draws: Fig 8's tracking tests, Fig 15's wall test, its start.

:func:`run` simulates every test for every controller on the same plants: ``n_draws``
plants drawn from a :class:`~magcarrier.control.plant_draws.PlantPrior` (force and drag
errors, meniscus strength, camera latency), draw ``j`` with noise seed ``j`` for every
controller, so that each comparison is paired (common plants, common noise):

* **Fig 8 tests** (paper scene's APF path, meniscus off as in the paper's simulation,
  1 µm measurement noise): A = hand gains at 1 mm/s, B = hand gains at 250 µm/s, C =
  tuned gains at 1 mm/s. PID is the gain set's linear part, A-NPID the whole set.
* **Fig 15 wall test** (the ``wall_goal`` scene, goal against the wall, meniscus on at
  the draw's strength, 1 µm noise) at the paper's experimental speeds, tuned gains.
* **The wall start**: the wall test at its first speed (in quick mode too) for
  ``start_time`` + :data:`START_EXTRA` s, for PID, A-NPID and the MPC with each start-up of its
  disturbance estimate (:data:`magcarrier.control.mpc.STARTUPS`); the largest distance to
  the reference in the first ``start_time`` s. The meniscus pulls at ~250 µm/s where the
  wall test starts: an estimate started from zero lets it drive the particle away for
  the observer's time constant (44 µm, against 1.5 µm with the meniscus off).

Every controller is designed for the nominal model and the draw is the truth: PID and
A-NPID from their gain sets, the MPC with its defaults (one frame of latency in its
model, no solver time limit: offline, a time-limited solve is not reproducible) and, in
the wall tests, :data:`WALL_STARTUP`: its model's meniscus at the nominal strength as the
prior of the disturbance estimate, refitted from the first frames.

Metrics per run (:mod:`magcarrier.analysis.draws`): ISE (x + y), steady-state error
(mean distance to the goal over the last second), largest deviation from the reference,
success (goal reached, no contact, not stopped). :func:`stats`: per test and controller,
the mean over the draws with its 95 % Student-t interval and the failed runs (against the
PID of the same draw) with a Wilson interval. :func:`rankings`: per test and metric, the
paired differences over the draws of every pair of controllers (BCa bootstrap); a
controller is *the lowest* only when its paired intervals against both others exclude 0.

The full study takes minutes: ``magcarrier mpc study`` saves its per-draw results as a
record in :data:`CACHE` (:func:`save`); :func:`obtain` reads it back when it is of the same
parameters and runs the study otherwise (quick mode always runs). The seeded
simulated-rig runs (:mod:`magcarrier.experiments.mpc_rig`) are compared from their
datasets each time. :mod:`magcarrier.reporting.sections.mpc_comparison` presents it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.analysis import records
from magcarrier.analysis.draws import (
    OUTCOMES,
    Ranking,
    draw_columns,
    draw_setup,
    ended_ok,
    failed_draws,
    mean_stats,
    outcomes,
    stack,
)
from magcarrier.analysis.statistics import paired_difference
from magcarrier.control.plant_draws import PlantDraw, PlantPrior, draw_plants
from magcarrier.experiments.params import check_fields
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.analysis.statistics import PairedDifference
    from magcarrier.experiments.mpc_rig import RigComparison

__all__ = [
    "CACHE",
    "CONTROLLERS",
    "METRICS",
    "PAIRS",
    "RECORD_VERSION",
    "SCALES",
    "START_ARMS",
    "WALL_STARTUP",
    "Params",
    "Result",
    "from_record",
    "held",
    "obtain",
    "params_record",
    "pid_held",
    "rankings",
    "run",
    "save",
    "setups",
    "start_deviation",
    "start_differences",
    "start_run",
    "stats",
    "tables",
    "to_record",
]

CONTROLLERS = ("pid", "anpid", "mpc")

METRICS = ("ise_m2s", "sse_m", "max_dev_m")
"""The metrics every ranking reports (SI: m²·s, m, m)."""

PAIRS = tuple((b, a) for a, b in combinations(CONTROLLERS, 2))
"""The compared pairs ``(a, b)``, differences ``a − b``: A-NPID − PID, MPC − PID, MPC − A-NPID."""

SCALES = {"ise_m2s": (1e6, "mm²·s"), "sse_m": (1e6, "µm"), "max_dev_m": (1e6, "µm")}
"""Metric → (factor from SI, unit) of the edge units :func:`stats` reports in."""

WALL_STARTUP = "model+frames"
"""The MPC's start-up in the wall tests. On the wall start over plant draws it gave the
smallest deviation of the four (``"frames"`` alone cannot act before two frames are in,
during which the meniscus moves the particle ~16 µm); a meniscus model wrong by ×0.5–2
is corrected by the frames."""

START_ARMS = ("pid", "anpid", *(f"mpc {s}" for s in ("zero", "frames", "model", "model+frames")))
"""The arms of the wall start: PID, A-NPID and the MPC with each start-up."""

START_EXTRA = 0.5
"""Reference simulated past ``start_time`` in the wall start, s."""

QUICK_WALL_SPEED = 1e-3
"""Wall-test speed in quick mode, m/s (a 3 s reference instead of a minute)."""

QUICK_DRAWS = 4
"""Plant draws in quick mode."""

FIG8_TESTS = (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned"))
"""Fig 8's tests: label, average speed (m/s), gain set."""

CACHE = "data/studies/mpc.json"
"""Where ``magcarrier mpc study`` saves the full study (relative to the source checkout)."""

RECORD_VERSION = 1
"""Version of :func:`to_record`'s layout."""


@dataclass(frozen=True)
class Params:
    """Inputs of the MPC comparison.

    Parameters
    ----------
    n_draws : int
        Plant draws, each with its own noise seed (>= 2; the report compares on 20).
    quick : bool
        Test mode: :data:`QUICK_DRAWS` draws, test C and the wall test at
        :data:`QUICK_WALL_SPEED` only, 1.5 s settling.
    noise_std : float
        Measurement noise, m (> 0).
    wall_speeds : tuple of float
        Speeds of the wall test, m/s (default the paper's experimental speeds).
    settle_time : float
        Time held at the goal after the reference ends, s (> 1: the SSE window is 1 s).
    prior : PlantPrior
        What the plants are drawn from (default :class:`PlantPrior` ``()``).
    draw_seed : int
        Seed of the draws (>= 0).
    start_time : float
        Window of the wall start's deviation from t = 0, s (> 0).
    rig : bool
        Compare the seeded simulated-rig runs too (when they are shipped).
    """

    n_draws: int = 20
    quick: bool = False
    noise_std: float = 1e-6
    wall_speeds: tuple[float, ...] = paper.EXPERIMENT_SPEEDS
    settle_time: float = 3.0
    prior: PlantPrior = field(default_factory=PlantPrior)
    draw_seed: int = 0
    start_time: float = 1.0
    rig: bool = True

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("noise_std", "start_time"),
            counts={"n_draws": (2, 10_000), "draw_seed": 0},
        )
        require(
            len(self.wall_speeds) >= 1 and all(v > 0 for v in self.wall_speeds),
            "wall_speeds",
            self.wall_speeds,
            "a non-empty tuple of speeds > 0 (m/s)",
        )
        require(self.settle_time > 1.0, "settle_time", self.settle_time, "> 1 s")
        require(isinstance(self.prior, PlantPrior), "prior", self.prior, "a PlantPrior")

    @property
    def draws_used(self) -> int:
        """Plant draws run (:data:`QUICK_DRAWS` in quick mode)."""
        return QUICK_DRAWS if self.quick else self.n_draws

    def draws(self) -> tuple[PlantDraw, ...]:
        """The plants every controller runs on."""
        return draw_plants(self.prior, self.draws_used, self.draw_seed)

    @property
    def speeds(self) -> tuple[float, ...]:
        """Wall-test speeds run, m/s."""
        return (QUICK_WALL_SPEED,) if self.quick else self.wall_speeds

    @property
    def settle(self) -> float:
        """Settling time run, s."""
        return 1.5 if self.quick else self.settle_time


@dataclass(frozen=True, eq=False)
class Result:
    """Per test (label) and controller, per-draw metrics (SI); the wall start per arm.

    ``metrics[label][controller]`` holds arrays of shape (n_draws,): ``ise_m2s``,
    ``sse_m``, ``max_dev_m``, ``success``; ``start[arm]`` the distance to the reference
    over ``start_t`` (s), shape (n_draws, len(start_t)), m; ``rig`` the simulated-rig
    comparison (None when not asked for or not shipped); ``source`` says whether the
    result was run here or read from a record.
    """

    params: Params
    draws: tuple[PlantDraw, ...]
    labels: list[str]
    descriptions: dict[str, str]
    metrics: dict[str, dict[str, dict[str, NDArray]]]
    start_t: NDArray
    start: dict[str, NDArray]
    rig: RigComparison | None = None
    source: str = "run here"


def _mpc(system: Any, startup: str) -> Any:
    from magcarrier.control.disturbances import Meniscus
    from magcarrier.control.mpc import MPC

    # the model's meniscus is the nominal one: the draws' strength is unknown to it
    men = {"meniscus": Meniscus()} if startup.startswith("model") else {}
    return MPC.for_system(system, time_limit=math.inf, startup=startup, **men)


def _maker(arm: str, gains: str, meniscus: bool) -> Any:
    """``system -> controller`` of an arm (a controller kind or ``"mpc <startup>"``)."""
    from magcarrier.control.gains import controller_from_gains
    from magcarrier.experiments._common import gain_set

    if arm.startswith("mpc"):
        startup = arm.partition(" ")[2] or (WALL_STARTUP if meniscus else "frames")
        return lambda system: _mpc(system, startup)
    return lambda system: controller_from_gains(arm, gain_set(gains, arm), system)


def _simulate(traj: Any, make: Any, draw: PlantDraw, meniscus: bool, params: Params, settle: float):
    from magcarrier.control.simulator import simulate

    system = draw.system()
    setup = draw_setup(draw, meniscus=meniscus, noise_std=params.noise_std)
    return simulate(traj, make(system), system, **setup, seed=draw.index, settle_time=settle)


def _test(scene: Any, traj: Any, gains: str, meniscus: bool, params: Params, draws) -> dict:
    """Per controller: the metrics and success per draw."""
    out: dict[str, dict[str, NDArray]] = {}
    for kind in CONTROLLERS:
        make = _maker(kind, gains, meniscus)
        runs = [outcomes(_simulate(traj, make, d, meniscus, params, params.settle), scene)
                for d in draws]  # fmt: skip
        o = stack([{kind: {k: v[0] for k, v in r.items()}} for r in runs], [kind], OUTCOMES)[kind]
        out[kind] = {**{k: o[k] for k in METRICS}, "success": ended_ok(o)}
    return out


def start_run(params: Params, draw: PlantDraw, arm: str) -> tuple[NDArray, NDArray]:
    """One run of the wall start, ``arm`` (:data:`START_ARMS`) on ``draw``: the tick times
    (s) and the particle's distance to the reference (m), each shape (n,)."""
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    require(arm in START_ARMS, "arm", arm, f"one of {START_ARMS}")
    _, wpath = planned("wall_goal")
    # a paper speed in quick mode too: at 1 mm/s the first second is about tracking the
    # moving reference, not about the meniscus
    full = Trajectory.from_path(wpath, speed=params.wall_speeds[0])
    keep = full.t <= params.start_time + START_EXTRA
    traj = Trajectory(full.t[keep], full.pos[keep], full.vel[keep])
    res = _simulate(traj, _maker(arm, "tuned", True), draw, True, params, 0.0)
    return res.t, np.hypot(*(res.pos[:, 0] - res.ref[:, 0]).T)


def _wall_start(params: Params, draws: tuple[PlantDraw, ...]) -> tuple[NDArray, dict]:
    runs = {arm: [start_run(params, d, arm) for d in draws] for arm in START_ARMS}
    t = runs[START_ARMS[-1]][-1][0]  # every run has the same ticks
    return t, {arm: np.asarray([e for _, e in r]) for arm, r in runs.items()}


def setups(params: Params) -> list[tuple[str, str, float, str, bool]]:
    """The tests run, in order: ``(label, scene, speed in m/s, gain set, meniscus on)``."""
    fig8 = [(f"Fig 8 {lb}", "paper", v, g, False) for lb, v, g in FIG8_TESTS
            if not params.quick or lb == "C"]  # fmt: skip
    wall = [
        (f"Fig 15 wall {v * 1e6:.0f} µm/s", "wall_goal", v, "tuned", True) for v in params.speeds
    ]
    return fig8 + wall


def run(params: Params) -> Result:
    """Simulate every test and the wall start for every controller on the same draws."""
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    draws = params.draws()
    desc, metrics = {}, {}
    for key, scene_name, v, gains, men in setups(params):
        scene, path = planned(scene_name)
        traj = Trajectory.from_path(path, speed=v)
        metrics[key] = _test(scene, traj, gains, men, params, draws)
        men_text = "meniscus on" if men else "no meniscus"
        desc[key] = f"{scene_name} path, {v * 1e6:.0f} µm/s, {gains} gains, {men_text}"
    start_t, start = _wall_start(params, draws)
    return _with_rig(Result(params, draws, list(metrics), desc, metrics, start_t, start))


def _with_rig(result: Result) -> Result:
    if not result.params.rig:
        return result
    from magcarrier.experiments import mpc_rig

    runs = mpc_rig.shipped()
    return replace(result, rig=mpc_rig.compare(runs)) if runs else result


# ---------------------------------------------------------------------- record (the cache)
def params_record(params: Params) -> dict[str, Any]:
    """``params`` as JSON-able values (what a record is checked against; ``rig`` is not
    part of it: the rig runs are read from their datasets)."""
    p = params
    return {"n_draws": p.draws_used, "quick": p.quick, "noise_std": p.noise_std,
            "wall_speeds": list(p.speeds), "start_speed": p.wall_speeds[0],
            "settle_time": p.settle, "prior": records.plain(asdict(p.prior)),
            "draw_seed": p.draw_seed, "start_time": p.start_time}  # fmt: skip


_KEYS = (*METRICS, "success")
"""The record's per-draw lists of every test and controller."""


def _layout(params: Params, labels: list[str]) -> dict[str, Any]:
    n = params.draws_used
    keys = tuple(f"{lb}: {k}" for lb in labels for k in _KEYS)
    return {
        "what": "MPC comparison record",
        "version": RECORD_VERSION,
        "params": params_record(params),
        "series": (
            records.Series("metrics", keys, n, "n_draws", CONTROLLERS),
            records.Series("start", ("distance_m",), n, "n_draws", START_ARMS),
        ),
    }


def _labels(params: Params) -> list[str]:
    return [t[0] for t in setups(params)]


def to_record(result: Result, **extra: Any) -> dict[str, Any]:
    """The per-draw results as JSON-able lists (:func:`from_record` reads them back):
    ``version``, ``params`` (:func:`params_record`), ``draws`` (each draw's fields),
    ``descriptions``, ``metrics`` (``"<test>: <metric>"`` → controller → n_draws values),
    ``start`` (``t_s`` and ``distance_m``: arm → n_draws lists), then ``extra``."""
    r = result
    metrics, start = _layout(r.params, r.labels)["series"]
    flat = {(f"{lb}: {k}", c): v for lb, per in r.metrics.items() for c, ks in per.items()
            for k, v in ks.items()}  # fmt: skip
    return {
        "version": RECORD_VERSION,
        "params": params_record(r.params),
        "draws": [asdict(d) for d in r.draws],
        "descriptions": r.descriptions,
        "metrics": metrics.lists(lambda key, c: flat[key, c]),
        "start": {"t_s": r.start_t.tolist(), **start.lists(lambda _, a: r.start[a])},
        **extra,
    }


def from_record(params: Params, record: Any, path: str | None = None) -> Result:
    """The result from a saved record (:func:`to_record`) of ``params``.

    Raises
    ------
    ValueError
        Naming ``path``: a record of another version or other parameters, a missing
        metric or arm, or draws other than ``params`` draws.
    """
    labels = _labels(params)
    layout = _layout(params, labels)
    records.check(record, path, **layout)
    draws = params.draws()
    if record.get("draws") != [asdict(d) for d in draws]:
        raise ValueError(f"{path}: MPC comparison record holds other plant draws than its params")
    m = layout["series"][0].arrays(record, {f"{lb}: success": bool for lb in labels})
    metrics = {
        lb: {c: {k: m[f"{lb}: {k}", c] for k in _KEYS} for c in CONTROLLERS} for lb in labels
    }
    start = {a: v for (_, a), v in layout["series"][1].arrays(record).items()}
    st = record["start"]
    source = f"saved record {path or CACHE} ({record.get('saved_by', 'unknown')})"
    t = np.asarray(st["t_s"], dtype=float)
    res = Result(
        params, draws, labels, dict(record["descriptions"]), metrics, t, start, source=source
    )
    return _with_rig(res)


def save(result: Result, path: str | Path) -> Path:
    """Write ``result`` as a record to ``path`` (:func:`magcarrier.analysis.records.write`)."""
    return records.write(path, to_record(result, saved_by="magcarrier mpc study"))


def obtain(params: Params, *, recompute: bool = False, path: str | Path | None = None) -> Result:
    """The study's result: read from the saved record (default :data:`CACHE` in the source
    checkout) when it is of ``params``, else run (always in quick mode, the record being of
    the full study, and with ``recompute``); ``source`` says which, and why."""
    return records.obtain(
        records.checkout_path(CACHE) if path is None else path,
        skip="asked to recompute" if recompute else "quick mode" if params.quick else None,
        problem=lambda rec: records.problem(rec, **_layout(params, _labels(params))),
        load=lambda rec: from_record(params, rec, CACHE if path is None else str(path)),
        run=lambda: run(params),
    )


# ---------------------------------------------------------------------- tables
def start_deviation(result: Result) -> dict[str, NDArray]:
    """Per wall-start arm: the largest distance to the reference in the first
    ``start_time`` s, per draw (m)."""
    window = result.start_t <= result.params.start_time + 1e-9
    return {a: e[:, window].max(axis=1) for a, e in result.start.items()}


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """Per test, controller and draw; per wall-start arm and draw; per rig run (edge units)."""
    cells = [(lb, c) for lb in result.labels for c in result.metrics[lb]]
    fails = {lb: _failed(result, lb) for lb in result.labels}
    plants = draw_columns(result.draws)

    def joined(key: str) -> NDArray:
        return np.concatenate([result.metrics[lb][c][key] for lb, c in cells])

    out = {"mpc_comparison": {
        "test": np.repeat([lb for lb, _ in cells], len(result.draws)),
        "controller": np.repeat([c for _, c in cells], len(result.draws)),
        **{k: np.tile(plants[f], len(cells)) for k, f in (("draw", "draw"),
           ("force_error", "force_error"), ("drag_error", "drag_error"),
           ("meniscus", "meniscus_factor"), ("latency_frames", "latency_frames"))},
        "ise_mm2s": joined("ise_m2s") * 1e6, "sse_um": joined("sse_m") * 1e6,
        "max_dev_um": joined("max_dev_m") * 1e6, "success": joined("success"),
        "failed": np.concatenate([fails[lb][c] for lb, c in cells]),
    }}  # fmt: skip
    dev = start_deviation(result)
    out["mpc_wall_start"] = {
        "arm": np.repeat(START_ARMS, len(result.draws)),
        "draw": np.tile([d.index for d in result.draws], len(START_ARMS)),
        "start_dev_um": np.concatenate([dev[a] * 1e6 for a in START_ARMS]),
    }
    rig = result.rig
    if rig is not None:
        kinds = list(rig.metrics)
        out["mpc_rig"] = {
            "controller": np.repeat(kinds, len(rig.seeds)),
            "seed": np.tile(rig.seeds, len(kinds)),
            "run": np.concatenate([rig.names[k] for k in kinds]),
            **{name: np.concatenate([rig.metrics[k][m] * 1e6 for k in kinds]) for name, m in
               (("ise_mm2s", "ise_m2s"), ("sse_um", "sse_m"), ("max_dev_um", "max_dev_m"))},
            "reached": np.concatenate([rig.reached[k] for k in kinds]),
        }  # fmt: skip
    return out


# ---------------------------------------------------------------------- statistics
def _failed(result: Result, label: str) -> dict[str, NDArray[np.bool_]]:
    m = result.metrics[label]
    keys = ("ise_m2s", "sse_m")
    return {c: failed_draws(m[c], m["pid"], keys=keys, ok=m[c]["success"]) for c in CONTROLLERS}


def stats(result: Result) -> dict[str, dict[str, dict[str, float]]]:
    """``[label][controller]``: mean/lo/hi over the draws of each metric (edge units) and
    the failed runs (``failed`` of ``n``, Wilson ``failed_lo``/``failed_hi`` as fractions;
    :func:`~magcarrier.analysis.draws.mean_stats`)."""
    scales = {k: f for k, (f, _) in SCALES.items()}
    return {lb: mean_stats(result.metrics[lb], _failed(result, lb), scales) for lb in result.labels}


def held(
    result: Result, label: str, controllers: tuple[str, ...] = CONTROLLERS
) -> NDArray[np.bool_]:
    """The draws of test ``label`` on which none of ``controllers`` failed."""
    fails = _failed(result, label)
    return ~np.any([fails[c] for c in controllers], axis=0)


def rankings(result: Result, *, held_only: bool = False) -> list[Ranking]:
    """Per test and metric (:data:`METRICS`): the paired differences of :data:`PAIRS`, over
    every draw or, with ``held_only``, over the draws on which no controller failed
    (:func:`held`; a test with fewer than 2 such draws is left out)."""
    out = []
    for label in result.labels:
        keep = held(result, label) if held_only else np.ones(len(result.draws), bool)
        if keep.sum() >= 2:
            out += [Ranking.of(label, k, result.metrics[label], PAIRS, keep) for k in METRICS]
    return out


def pid_held(result: Result) -> NDArray[np.bool_] | None:
    """The draws on which the PID did not fail in the wall test at the wall start's speed
    (its tuned gains lose stability on many draws, which swamps a comparison at the start);
    None when that test was not run (quick mode)."""
    label = f"Fig 15 wall {result.params.wall_speeds[0] * 1e6:.0f} µm/s"
    return held(result, label, ("pid",)) if label in result.metrics else None


def start_differences(
    result: Result, where: NDArray[np.bool_] | None = None
) -> dict[str, PairedDifference]:
    """Per wall-start arm but the PID: its start deviation − the PID's, paired over the
    draws (m), or over the draws ``where`` is True."""
    keep = slice(None) if where is None else np.asarray(where, dtype=bool)
    dev = start_deviation(result)
    return {a: paired_difference(dev[a][keep], dev["pid"][keep]) for a in START_ARMS if a != "pid"}
