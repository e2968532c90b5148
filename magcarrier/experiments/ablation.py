"""Ablation of the A-NPID over plant draws: which part of the controller helps, where.

Cells (one controller each, all from the same initial ``k_p, k_i, k_d``):

* ``PID`` — fixed gains;
* ``NPID`` — fixed gains plus the Eq 24 terms ``τ_i = v_i cosh(w_i e)``;
* ``A-PID (<rule>)`` — adaptation (Eq 26) without the τ terms;
* ``A-NPID (<rule>)`` — both;

for ``rule`` = the paper's MIT rule and the normalised rule, plus NPID at the τ shares
:attr:`Params.tau_shares` and :data:`EQUIVALENT_PID`. Tests: Fig 8's A (hand gains,
1 mm/s), B (hand gains, 250 µm/s) and C (tuned gains, 1 mm/s) on the paper scene's path
without the meniscus, and Fig 15's wall test (``wall_goal``, meniscus on, hand gains,
:attr:`Params.wall_speed`). Metrics: the ISE (x + y, mm²·s), the steady-state error (SSE,
µm) and the maximum deviation (µm).

**Plant draws, paired** (:mod:`magcarrier.analysis.draws`). Every cell runs on the *same*
:attr:`Params.n_draws` plants drawn from :attr:`Params.prior`, draw ``j`` with noise seed
``j`` (1 µm measurement noise and Brownian motion); the controllers know only the nominal
model. Two cells are compared by the per-draw relative difference ``(a − b)/b`` (BCa
bootstrap) on the draws where neither failed; "lower" or "higher" needs the interval to
exclude 0, and an interval of zero width (the same difference on every draw) is marked,
not taken as evidence. A cell's summary is the mean over its non-failed draws with a
bootstrap interval, beside its failure count and Wilson interval.

**Failures** (per draw): a run fails when it was stopped (left the reservoir, ran away,
non-finite output), when its ISE or SSE is more than 10× the PID's on the same draw, and,
on the goal tests :attr:`Params.goal_tests` (the wall test: its measure is the error at the
goal), when it does not reach the goal (within 50 µm) or touches an edge or obstacle. On
Fig 8's tracking tests, measured by the ISE along the path, reaching and collisions are
reported beside, not as failures: there the hand-gain PID, the reference of every
comparison, is not meant to settle at the goal (the paper: "neither the position tracking
nor the steady-state error are satisfying"), and the planned path passes within 37 µm of
touching an obstacle (its clearance is 87 µm, the particle's radius 50 µm).

**Eq 24 scaling** (:class:`~magcarrier.control.tau_scaling.TauScaling`, computed per test
from the PID on the *nominal* plant, the model a designer has, over the draws' noise
seeds): ``w_i = x/e95``, ``v_i = s·k_i/cosh(x)`` (:attr:`Params.tau_arg` ``x``,
:attr:`Params.tau_share` ``s``), so the τ term adds the share ``s`` to its linear gain at
``|e| = e95`` and ``s/cosh(x)`` at ``e = 0``.

**Adaptation rates**: the adaptation study's chosen γ
(:func:`~magcarrier.control.gain_sweep.chosen_gains`), the projection bound of the adapted
gains raised to at least :attr:`Params.gain_headroom` times the largest initial gain.
**Cache.** The full study (4 tests × 30 draws × 10 controllers) is saved as a record,
:data:`CACHE` (``magcarrier ablate --write data/studies``); :func:`obtain` reads it when it
was made with the same parameters and gain files, re-runs draw 0 here (the gains' figure,
and a check that it reproduces the stored numbers) and otherwise runs the study.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis import records
from magcarrier.analysis.draws import (
    CellSummary,
    Comparison,
    GainTrace,
    by_latency,
    compare,
    comparison_columns,
    draw_columns,
    draw_setup,
    failed_draws,
    outcomes,
    rerun_difference,
    simulate_configs,
    stack,
    summarise,
    summary_columns,
)
from magcarrier.control.disturbances import Disturbances, Meniscus
from magcarrier.control.gain_sweep import RULES
from magcarrier.control.gain_sweep import chosen_gains as adaptation_gains
from magcarrier.control.gains import ANPID_GAIN_MAX, load_gains
from magcarrier.control.plant_draws import PlantDraw, PlantPrior, draw_plants
from magcarrier.control.simulator import System
from magcarrier.control.tau_scaling import TauScaling
from magcarrier.experiments.params import check_fields
from magcarrier.resources import data_dir
from magcarrier.validation import require, require_int

__all__ = [
    "CACHE",
    "CELLS",
    "EQUIVALENT_PID",
    "MAIN_METRIC",
    "METRICS",
    "PAIRS",
    "RECORD_VERSION",
    "TESTS",
    "TEST_SETUP",
    "Params",
    "Result",
    "adaptation_gains",
    "cache_path",
    "failures_by_latency",
    "from_record",
    "obtain",
    "params_record",
    "record_problem",
    "run",
    "run_draw",
    "share_cell",
    "tables",
    "to_record",
    "write_cache",
]

CELLS = ("PID", "NPID", "A-PID (MIT)", "A-NPID (MIT)", "A-PID (normalised)",
         "A-NPID (normalised)")  # fmt: skip
"""The ablation cells, in report order."""

EQUIVALENT_PID = "PID, gains x (1 + τ share at the median |e|)"
"""A fixed-gain PID as strong as the NPID at its typical error: does the non-linearity
matter, or only the extra gain?"""

PAIRS = (
    ("NPID", "PID"), ("NPID", EQUIVALENT_PID),
    ("A-PID (MIT)", "PID"), ("A-NPID (MIT)", "PID"),
    ("A-NPID (MIT)", "A-PID (MIT)"), ("A-NPID (MIT)", "NPID"),
    ("A-PID (normalised)", "PID"), ("A-NPID (normalised)", "PID"),
    ("A-NPID (normalised)", "A-PID (normalised)"), ("A-NPID (normalised)", "NPID"),
)  # fmt: skip
"""The compared pairs ``(a, b)``: each part of the controller against the controller
without it (plus the NPID share sweep against the PID, see :func:`share_cell`)."""

TESTS = ("A", "B", "C", "wall")
"""Fig 8 tests A, B, C and Fig 15's wall test."""

METRICS = {"ise_mm2s": "mm²·s", "sse_um": "µm", "max_dev_um": "µm"}
"""Metric → unit."""

TEST_SETUP = {
    "A": ("paper", 1e-3, "hand", False),
    "B": ("paper", 250e-6, "hand", False),
    "C": ("paper", 1e-3, "tuned", False),
    "wall": ("wall_goal", None, "hand", True),
}
"""Test → (scene, speed in m/s (None: :attr:`Params.wall_speed`), initial gain set,
meniscus on)."""
MAIN_METRIC = {"A": "ise_mm2s", "B": "ise_mm2s", "C": "ise_mm2s", "wall": "sse_um"}
"""Test → the metric its cells are compared on (ISE on the Fig 8 path, SSE at the wall)."""

_RUN_KEYS = ("ise_mm2s", "sse_um", "max_dev_um", "reached", "collided", "status")
"""What a run leaves per draw (the record's lists; :data:`~magcarrier.analysis.draws.OUTCOMES`)."""

_DTYPES = {"reached": bool, "collided": bool, "status": str}
"""The record's lists that are not metrics (a non-finite metric was written as null)."""

RECORD_VERSION = 1
"""Version of :func:`to_record`'s layout."""

CACHE = "data/studies/ablation.json"
"""The full study's record, relative to the source checkout."""

REGENERATE = "magcarrier ablate --write data/studies"
"""The command that writes :data:`CACHE`."""


def share_cell(share: float) -> str:
    """Name of the NPID cell at τ share ``share`` (e.g. ``"NPID@0.5"``)."""
    return f"NPID@{share:g}"


@dataclass(frozen=True)
class Params:
    """Inputs of the ablation.

    Parameters
    ----------
    quick : bool
        Small sizes for tests (tests A and wall, 4 draws, 1 s settling, 200 µm/s).
    n_draws : int
        Plant draws every cell runs on (>= 2; the report's intervals want >= 20).
    prior : PlantPrior
        Priors the plants are drawn from.
    draw_seed : int
        Seed of :func:`~magcarrier.control.plant_draws.draw_plants` (>= 0).
    tests : tuple of str
        Subset of :data:`TESTS`.
    goal_tests : tuple of str
        Tests on which not reaching the goal or a collision counts as a failure.
    wall_speed : float
        Speed of the wall test, m/s (> 0).
    settle_time : float
        Time held at the goal, s (> 0).
    noise_std : float
        Measurement noise, m (>= 0); Brownian motion is always on.
    tau_arg : float
        ``x = w_i·e95`` (> 0).
    tau_share : float
        ``s``: share of the linear gain added by τ at ``e95`` (> 0).
    tau_shares : tuple of float
        Shares of the NPID side sweep (each > 0).
    gain_headroom : float
        Adapted-gain bound at least this times the largest initial gain (>= 1).
    n_resamples : int
        Bootstrap resamples of every interval (>= 100).
    """

    quick: bool = False
    n_draws: int = 30
    prior: PlantPrior = field(default_factory=PlantPrior)
    draw_seed: int = 0
    tests: tuple[str, ...] = TESTS
    goal_tests: tuple[str, ...] = ("wall",)
    wall_speed: float = 44e-6
    settle_time: float = 3.0
    noise_std: float = 1e-6
    tau_arg: float = 2.0
    tau_share: float = 0.5
    tau_shares: tuple[float, ...] = field(default_factory=lambda: (0.1, 0.5, 1.0, 2.0))
    gain_headroom: float = 1.5
    n_resamples: int = 9999

    def __post_init__(self) -> None:
        check_fields(self, counts={"n_draws": (2, 10_000), "draw_seed": 0})
        require(isinstance(self.prior, PlantPrior), "prior", self.prior, "a PlantPrior")
        require(len(self.tests) >= 1 and all(t in TESTS for t in self.tests), "tests",
                self.tests, f"a non-empty subset of {TESTS}")  # fmt: skip
        require(all(t in TESTS for t in self.goal_tests), "goal_tests", self.goal_tests,
                f"a subset of {TESTS}")  # fmt: skip
        check_fields(self, positive=("wall_speed", "settle_time", "tau_arg", "tau_share"),
                     nonnegative=("noise_std",))  # fmt: skip
        require(len(self.tau_shares) >= 1 and all(s > 0 for s in self.tau_shares),
                "tau_shares", self.tau_shares, "a non-empty tuple of shares > 0")  # fmt: skip
        require(self.gain_headroom >= 1, "gain_headroom", self.gain_headroom, ">= 1")
        check_fields(self, counts={"n_resamples": (100, 1_000_000)})

    @classmethod
    def quick_params(cls) -> Params:
        """Seconds: tests A and wall, 4 draws, 1 s settling, 200 µm/s, two NPID shares."""
        return cls(quick=True, n_draws=4, tests=("A", "wall"), wall_speed=200e-6,
                   settle_time=1.0, tau_shares=(0.5, 1.0))  # fmt: skip

    @classmethod
    def of(cls, quick: bool) -> Params:
        """:meth:`quick_params` when ``quick``, else ``Params()``."""
        return cls.quick_params() if quick else cls()

    @property
    def shares(self) -> tuple[float, ...]:
        """The NPID shares run: :attr:`tau_shares` and :attr:`tau_share`, ascending."""
        return tuple(sorted({*self.tau_shares, self.tau_share}))

    @property
    def cells(self) -> tuple[str, ...]:
        """Every cell run on each test: :data:`CELLS`, :data:`EQUIVALENT_PID`, the shares."""
        return (*CELLS, EQUIVALENT_PID, *(share_cell(s) for s in self.shares))


@dataclass(frozen=True, eq=False)
class Result:
    """What the ablation computed.

    Attributes
    ----------
    params : Params
    draws : tuple of PlantDraw
        The plants every cell ran on (draw ``j``: noise seed ``j``).
    runs : dict of (test, cell) to dict of str to ndarray, shape (n_draws,)
        Per draw: the metrics of :data:`METRICS` (mm²·s, µm), ``reached``, ``collided``
        and ``status`` (``"ok"``, a stop outcome of the run monitor, or ``"non-finite"``).
    failed : dict of (test, cell) to ndarray of bool, shape (n_draws,)
        The failure rule (module docstring) per draw.
    summaries : dict of (test, cell, metric) to CellSummary
    comparisons : dict of (test, a, b) to Comparison
        :data:`PAIRS` and each NPID share against the PID, on the test's main metric.
    tau : dict of str to dict
        Per test: ``e95_um``, ``median_um``, ``w_per_m`` (1/m), ``v_loop`` (loop units)
        and the τ share of each gain at e = 0, the median ``|e|`` and ``e95``.
    gamma : dict of str to dict
        The γ (loop units) and source file of each rule.
    traces : dict of (test, cell) to GainTrace
        The adaptive cells' gains on draw 0 (:class:`~magcarrier.analysis.draws.GainTrace`).
    scale : float
        Output scale of the paper system (A per loop unit).
    b_label : str
        The paper model's ``b``.
    source : str
        Where the per-draw numbers come from (run here, or the cache and its check).
    """

    params: Params
    draws: tuple[PlantDraw, ...]
    runs: dict[tuple[str, str], dict[str, NDArray]]
    failed: dict[tuple[str, str], NDArray]
    summaries: dict[tuple[str, str, str], CellSummary]
    comparisons: dict[tuple[str, str, str], Comparison]
    tau: dict[str, dict[str, Any]]
    gamma: dict[str, dict[str, Any]]
    traces: dict[tuple[str, str], GainTrace]
    scale: float
    b_label: str
    source: str = "run here"


def _initial(gain_set: str) -> dict[str, Any]:
    _, g = load_gains(data_dir("gains") / f"anpid_{gain_set}.json")
    return {k: g[k] for k in ("tf", "kp", "ki", "kd", "tm") if k in g}


def _trajectory(test: str, p: Params) -> tuple[Any, Any, bool, str]:
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    scene_name, speed, gain_set, men = TEST_SETUP[test]
    scene, path = planned(scene_name)
    traj = Trajectory.from_path(path, speed=p.wall_speed if speed is None else speed)
    return scene, traj, men, gain_set


def _nominal(p: Params) -> System:
    """The nominal system of the prior's model level: what the controllers are built on
    (the paper's linear plant, or the full coil model, whose output is a force)."""
    return System.build(p.prior.model)


def _simulate(configs: list[dict[str, Any]], traj: Any, system: System, p: Params,
              seeds: list[int], **setup: Any) -> Any:  # fmt: skip
    # built on the nominal model's output scale: the controller does not know the draw
    return simulate_configs(configs, traj, system, seeds, model=_nominal(p),
                            settle_time=p.settle_time, **setup)  # fmt: skip


@dataclass(frozen=True, eq=False)
class _Test:
    """One test's set-up: its path, the controllers of each batch (of (cell, config)
    pairs), the τ scaling."""

    name: str
    scene: Any
    traj: Any
    meniscus: bool
    groups: tuple[tuple[tuple[str, dict[str, Any]], ...], ...]
    tau: dict[str, Any]


def _adaptive(part: Mapping[str, Any], base: Mapping[str, Any], bound: float) -> dict[str, Any]:
    """A rule's adaptive part on a test: its projection bound raised to at least
    ``bound``, and the test's reference-model time constant ``tm``."""
    gain_max = max(float(part.get("gain_max", ANPID_GAIN_MAX)), bound)
    return {**part, "gain_max": gain_max, "tm": base.get("tm", part.get("tm", 0.5))}


def _setup(test: str, p: Params, adapt: Mapping[str, tuple[dict[str, Any], str]]) -> _Test:
    """The test's controllers, with the Eq 24 scaling from the PID on the nominal plant."""
    scene, traj, men, gain_set = _trajectory(test, p)
    base = _initial(gain_set)
    bound = p.gain_headroom * max(base["kp"], base["ki"], base["kd"])
    mit, norm = (_adaptive(adapt[r][0], base, bound) for r in RULES)
    # the PID, NPID and the equivalent PID are the MIT batch's A-NPID with γ = 0 (and
    # v = 0): one batch; the bound only clips adapted gains, so it does not touch them
    fixed = {**base, **mit, **{f"gamma{i}": 0.0 for i in (1, 2, 3)}}
    pid = {**fixed, "v1": 0.0, "v2": 0.0, "v3": 0.0}
    dist = Disturbances(meniscus=Meniscus() if men else None, noise_std=p.noise_std, brownian=True)
    nominal = _simulate([pid], traj, _nominal(p), p, list(range(p.n_draws)),
                        disturbances=dist)  # fmt: skip
    e = (nominal.ref - nominal.pos)[nominal.t <= nominal.t_end.min()]  # every run's window
    scaling = TauScaling.of_errors(e, base, p.tau_arg)
    taus, t_main = scaling.terms, scaling.terms(p.tau_share)
    tau = scaling.summary(p.tau_share)
    k_eq = 1.0 + tau["share_at_median"]
    mit_batch = [
        ("PID", pid),
        ("A-PID (MIT)", {**base, **mit, "v1": 0.0, "v2": 0.0, "v3": 0.0}),
        ("A-NPID (MIT)", {**base, **mit, **t_main}),
        (EQUIVALENT_PID, {**pid, **{g: base[g] * k_eq for g in ("kp", "ki", "kd")}}),
        *((share_cell(s), {**fixed, **taus(s)}) for s in p.shares),
    ]
    norm_batch = [
        ("A-PID (normalised)", {**base, **norm, "v1": 0.0, "v2": 0.0, "v3": 0.0}),
        ("A-NPID (normalised)", {**base, **norm, **t_main}),
    ]
    return _Test(test, scene, traj, men, (tuple(mit_batch), tuple(norm_batch)), tau)


def _run_draw(
    t: _Test, draw: PlantDraw, p: Params, *, keep: bool = False
) -> tuple[dict[str, dict[str, Any]], dict[str, GainTrace]]:
    """Every cell of test ``t`` on plant ``draw`` (noise seed ``draw.index``): per cell
    :data:`_RUN_KEYS` → the run's value, and with ``keep`` the adaptive cells' gains."""
    system = draw.system()
    setup = draw_setup(draw, meniscus=t.meniscus, noise_std=p.noise_std, brownian=True)
    out: dict[str, dict[str, Any]] = {}
    traces: dict[str, GainTrace] = {}
    for group in t.groups:
        res = _simulate([cfg for _, cfg in group], t.traj, system, p, [draw.index], **setup)
        vals = outcomes(res, t.scene, edge=True)
        for q, (cell, _) in enumerate(group):
            out[cell] = {k: v[q] for k, v in vals.items()}
            if keep and cell.startswith("A-"):
                traces[cell] = GainTrace.of(res, q)
    out["NPID"] = out[share_cell(p.tau_share)]  # the NPID cell is the sweep's main share
    return out, traces


def run_draw(params: Params, test: str, index: int) -> dict[str, dict[str, Any]]:
    """Every cell of ``test`` (one of ``params.tests``) on draw ``index`` of ``params``'
    plants, as :func:`run` does: cell → ``ise_mm2s, sse_um, max_dev_um`` (mm²·s, µm),
    ``reached``, ``collided``, ``status``."""
    require(test in params.tests, "test", test, f"one of {params.tests}")
    require_int("index", index, minimum=0, maximum=params.n_draws - 1)
    adapt = {r: adaptation_gains(r) for r in RULES}
    draw = draw_plants(params.prior, params.n_draws, params.draw_seed)[index]
    return _run_draw(_setup(test, params, adapt), draw, params)[0]


def _assemble(
    p: Params,
    draws: tuple[PlantDraw, ...],
    runs: dict[tuple[str, str], dict[str, NDArray]],
    tau: dict[str, dict[str, Any]],
    traces: dict[tuple[str, str], GainTrace],
    gamma: dict[str, dict[str, Any]],
    source: str,
) -> Result:
    """Failures, summaries and paired comparisons from the per-draw runs."""
    from magcarrier.paper import b_label

    failed: dict[tuple[str, str], NDArray] = {}
    summaries: dict[tuple[str, str, str], CellSummary] = {}
    comparisons: dict[tuple[str, str, str], Comparison] = {}
    for test in p.tests:
        on = {c: runs[test, c] for c in p.cells}
        goal = test in p.goal_tests
        fails = {c: failed_draws(r, on["PID"], keys=("ise_mm2s", "sse_um"), goal=goal)
                 for c, r in on.items()}  # fmt: skip
        for cell, r in on.items():
            failed[test, cell] = fails[cell]
            for m in METRICS:
                summaries[test, cell, m] = summarise(r[m], fails[cell], r, p.n_resamples)
        for a, b in (*PAIRS, *((share_cell(s), "PID") for s in p.tau_shares)):
            comparisons[test, a, b] = compare(a, b, on, fails, MAIN_METRIC[test], relative=True,
                                              n_resamples=p.n_resamples)  # fmt: skip
    scale = _nominal(p).output_scale
    return Result(p, draws, runs, failed, summaries, comparisons, tau, gamma, traces, scale,
                  b_label(), source)  # fmt: skip


def _gamma(adapt: Mapping[str, tuple[dict[str, Any], str]]) -> dict[str, dict[str, Any]]:
    return {
        r: {**{k: v for k, v in adapt[r][0].items() if k.startswith("gamma")}, "file": adapt[r][1]}
        for r in RULES
    }


def _run_tests(
    p: Params, adapt: Mapping[str, tuple[dict[str, Any], str]], draws: tuple[PlantDraw, ...]
) -> tuple[dict[str, list[dict[str, dict[str, Any]]]], dict, dict]:
    """Every test on ``draws``: per test the per-draw cells (:func:`_run_draw`), the τ
    scaling per test and the adaptive cells' gains on draw 0."""
    per_test, tau, traces = {}, {}, {}
    for test in p.tests:
        t = _setup(test, p, adapt)
        tau[test], per_test[test] = t.tau, []
        for d in draws:
            out, tr = _run_draw(t, d, p, keep=d.index == 0)
            per_test[test].append(out)
            traces.update({(test, c): g for c, g in tr.items()})
    return per_test, tau, traces


def run(params: Params | None = None) -> Result:
    """Run every cell of every test on the same ``n_draws`` plant draws (default
    ``Params()``)."""
    p = params or Params()
    adapt = {r: adaptation_gains(r) for r in RULES}
    draws = draw_plants(p.prior, p.n_draws, p.draw_seed)
    per_test, tau, traces = _run_tests(p, adapt, draws)
    runs = {(test, c): v for test, per_draw in per_test.items()
            for c, v in stack(per_draw, p.cells, _RUN_KEYS).items()}  # fmt: skip
    return _assemble(p, draws, runs, tau, traces, _gamma(adapt), "run here")


def failures_by_latency(res: Result, test: str, cell: str) -> dict[int, tuple[int, int]]:
    """Failed draws of ``cell`` on ``test`` per latency (:func:`~magcarrier.analysis.draws.by_latency`)."""
    return by_latency(res.draws, res.failed[test, cell])


# --- the saved record ----------------------------------------------------------------------


def params_record(params: Params) -> dict[str, Any]:
    """``params`` as JSON-able values (the prior as a dict, tuples as lists) with ``gains``:
    the initial gains of each gain set and each rule's adaptive part and file. A record is
    of a study only when both agree: a changed gain file (e.g. new γ from the adaptation
    study) makes the cache stale."""
    adapt = {r: adaptation_gains(r) for r in RULES}
    gains = {
        "initial": {g: _initial(g) for g in sorted({s[2] for s in TEST_SETUP.values()})},
        "adaptation": {r: {**adapt[r][0], "file": adapt[r][1]} for r in RULES},
    }
    return records.plain({**asdict(params), "gains": gains})


def _layout(params: Params) -> dict[str, Any]:
    return {
        "what": "ablation record",
        "version": RECORD_VERSION,
        "params": params_record(params),
        "series": tuple(
            records.Series(f"test_{t}", _RUN_KEYS, params.n_draws, "n_draws", params.cells)
            for t in params.tests
        ),
    }


def record_problem(params: Params, record: Any) -> str | None:
    """Why ``record`` is not a record of this study with ``params`` (one clause: version,
    parameters or gain files, a missing cell or list), or None."""
    return records.problem(record, **_layout(params))


def to_record(result: Result, **extra: Any) -> dict[str, Any]:
    """The per-draw runs as a JSON-able record (:func:`write_cache`): ``version``,
    ``params`` (:func:`params_record`), ``saved_by``, ``draws`` (the plants, for a reader),
    per test ``test_<name>``: for each of ``ise_mm2s``, ``sse_um``, ``max_dev_um``,
    ``reached``, ``collided``, ``status`` a list of ``n_draws`` values per cell; then
    ``extra``."""
    p = result.params
    out: dict[str, Any] = {
        "version": RECORD_VERSION,
        "params": params_record(p),
        "saved_by": REGENERATE,
        "draws": [asdict(d) for d in result.draws],
    }
    for t, series in zip(p.tests, _layout(p)["series"], strict=True):
        out[series.group] = series.lists(lambda k, c, t=t: result.runs[t, c][k])
    return {**out, **extra}


def write_cache(result: Result, out_dir: str | Path) -> Path:
    """Write ``result``'s record as ``out_dir/ablation.json`` (atomically); the path."""
    return records.write(Path(out_dir) / Path(CACHE).name, to_record(result))


def from_record(params: Params, record: dict[str, Any], path: str | None = None) -> Result:
    """The study's result from a saved record of ``params`` (read from ``path``, as the
    report names it), with draw 0 of every test re-run here: the adaptive cells' gains for
    the figure, and the result's ``source`` states the largest relative difference of its
    metrics from the record's and whether every run ended the same way.

    Raises
    ------
    ValueError
        One line naming ``path`` and what is wrong, if the record is not of ``params``.
    """
    records.check(record, path, **_layout(params))
    p = params
    adapt = {r: adaptation_gains(r) for r in RULES}
    draws = draw_plants(p.prior, p.n_draws, p.draw_seed)
    runs = {}
    for t, series in zip(p.tests, _layout(p)["series"], strict=True):
        lists = series.arrays(record, _DTYPES)
        runs.update({(t, c): {k: lists[k, c] for k in _RUN_KEYS} for c in p.cells})
    per_test, tau, traces = _run_tests(p, adapt, draws[:1])
    checks = [rerun_difference({c: runs[t, c] for c in p.cells}, per_test[t][0], METRICS)
              for t in p.tests]  # fmt: skip
    worst, same = max(w for w, _ in checks), all(s for _, s in checks)
    name = path or "the saved record"
    source = (
        f"the saved record `{name}` (written by `{record.get('saved_by', REGENERATE)}`); draw 0 "
        f"re-run here reproduces its metrics to a relative {worst:.1g}"
        + ("" if same else ", but not every run ends as stored")
    )
    return _assemble(p, draws, runs, tau, traces, _gamma(adapt), source)


def cache_path() -> Path | None:
    """:data:`CACHE` in the source checkout (None when the package is installed)."""
    return records.checkout_path(CACHE)


def obtain(
    params: Params | None = None, *, recompute: bool = False, path: str | Path | None = None
) -> Result:
    """The study's result (default ``Params()``): from the saved record when it is of
    ``params`` (default :func:`cache_path`, not read for quick parameters: it is of the full
    study), else run here (also with ``recompute``); ``source`` says where the numbers come
    from, and why the study was run here."""
    p = params or Params()
    skip = "asked to recompute" if recompute else None
    if p.quick and path is None:  # the saved record is of the full study
        skip = "quick mode, a small version"
    return records.obtain(
        cache_path() if path is None else Path(path),
        skip=skip,
        problem=lambda rec: record_problem(p, rec),
        load=lambda rec: from_record(p, rec, CACHE if path is None else str(path)),
        run=lambda: run(p),
    )


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV tables: ``ablation_stats`` (test, cell, metric: mean and interval over the
    non-failed draws, blank where every draw gives the same value; failures with their
    Wilson interval; reached, collided), ``ablation_paired`` (test, a, b, metric: mean
    relative difference ``(a − b)/b`` and interval over the draws neither failed),
    ``ablation_tau`` (per test: e95 µm, median ``|e|`` µm, w 1/m, v in loop units, shares)
    and ``ablation_draws`` (the plants)."""
    keys = [k for k in res.summaries if not k[1].startswith("NPID@")]
    stats = {
        "test": np.array([k[0] for k in keys]),
        "cell": np.array([k[1] for k in keys]),
        "metric": np.array([k[2] for k in keys]),
        **summary_columns([res.summaries[k] for k in keys]),
    }
    paired = {
        "test": np.array([k[0] for k in res.comparisons]),
        **comparison_columns(list(res.comparisons.values()), mean="mean_rel_diff"),
    }
    tests = list(res.tau)
    tau = {
        "test": np.array(tests),
        "e95_um": np.array([res.tau[t]["e95_um"] for t in tests]),
        "median_abs_error_um": np.array([res.tau[t]["median_um"] for t in tests]),
        "w_per_m": np.array([res.tau[t]["w_per_m"] for t in tests]),
        **{f"{v}_loop_units": np.array([res.tau[t]["v_loop"][v] for t in tests]) for v in ("v1", "v2", "v3")},
        **{s: np.array([res.tau[t][s] for t in tests]) for s in ("share_at_0", "share_at_median", "share_at_e95")},
    }  # fmt: skip
    return {
        "ablation_stats": stats,
        "ablation_paired": paired,
        "ablation_tau": tau,
        "ablation_draws": draw_columns(res.draws),
    }
