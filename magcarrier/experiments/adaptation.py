"""Adaptation study: where each MIT rule adapts, where it diverges, which γ to use, and the
paper's three-gain A-NPID.

For the paper's MIT rule (Eq 26, ``adaptation="mit"``) and the normalised rule
(``"normalized"``, :mod:`magcarrier.control.controllers`), each adaptation rate
``γ_1, γ_2, γ_3`` is swept alone (the other two at 0) on a grid of at most half a decade
(:attr:`Params.gammas_mit`, :attr:`Params.gammas_normalized`), starting from the hand gains
of each rule's gain file (``data/gains/anpid_hand.json``, ``anpid_hand_normalized.json``:
same ``k_p, k_i, k_d, w_i``), on two tests:

* ``wall``: the Fig 15 scene (``wall_goal``) at :attr:`Params.wall_speed` with the
  meniscus on; the figure of merit is the steady-state error (SSE, µm);
* ``fig8``: the Fig 8 path (``paper`` scene) at :attr:`Params.fig8_speed` without the
  meniscus; the figure of merit is the ISE (x + y, mm²·s);

and on plant variants (:func:`plant_variants`): the paper model, the full four-coil
model, the true force 30 % below / above the controller's model, and the rig-like
combination of Fig 15. A **cell** is one (test, plant, rule, adapted gain, γ) over
:attr:`Params.n_seeds` noise seeds, beside the fixed-gain run (every γ = 0) on the same
seeds (:mod:`magcarrier.control.gain_sweep`). The runs are judged as
:mod:`magcarrier.analysis.adaptation_sweep` states (failure against the fixed gains'
worst seed, paired failure and the failure excess, at the level :data:`CONFIDENCE`), the
five boundaries of a rule and gain pool every test and plant (``excess`` is the study's),
and the **chosen γ** (a performance criterion with a robustness margin, not a fit to a
paper number) is the one, among 0 and the swept values at least :attr:`Params.margin`
below the ``onset`` boundary, that minimises the worst seed's figure of merit relative to
the fixed gains' worst seed. The chosen ``γ_1, γ_2, γ_3`` of each rule are then run
together on every test, plant and seed (their gains logged on the first seed).

**The paper's A-NPID** (:func:`paper_anpid`, :mod:`magcarrier.analysis.paper_anpid`): the
three-gain set the optimiser found as the paper did, computed live (seconds).

The full sweep takes about a minute: ``magcarrier adapt --write
data/studies/adaptation.json`` (:mod:`magcarrier.cli.adapt`) saves its per-run outcomes as
a record (:func:`to_record`), and :func:`obtain` rebuilds the result from it when it is of
the parameters asked for (:func:`chosen_from_record`: the chosen γ and onsets from the
record's sweep alone). ``magcarrier adapt --write-gains data/gains`` writes the chosen sets
as ``anpid_adapted_<rule>.json`` (read by :mod:`magcarrier.experiments.ablation`), from the
saved record when it applies.
:mod:`magcarrier.reporting.sections.adaptation` presents the result.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis import adaptation_sweep, records
from magcarrier.analysis.adaptation_sweep import BOUNDARY_KINDS, Criterion, boundaries
from magcarrier.analysis.paper_anpid import PaperANPID, evaluate
from magcarrier.control import gain_sweep
from magcarrier.control.disturbances import Sampling
from magcarrier.control.gain_sweep import (
    GAIN_FILES,
    RAW,
    RAW_CHOSEN,
    RULES,
    PlantVariant,
    base_gains,
)
from magcarrier.control.metrics import M_TO_UM
from magcarrier.control.simulator import SimResult, System
from magcarrier.resources import source_root
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "BOUNDARY_KINDS",
    "CONFIDENCE",
    "GAIN_FILES",
    "MAX_GRID_STEP",
    "PLANTS",
    "RECORD_COMMAND",
    "RECORD_VERSION",
    "RULES",
    "STUDY_RECORD",
    "TESTS",
    "Params",
    "Result",
    "base_gains",
    "boundaries",
    "chosen_from_record",
    "fixed_spread",
    "from_record",
    "obtain",
    "paper_anpid",
    "plant_variants",
    "rerun_cell",
    "run",
    "tables",
    "to_record",
]

TESTS = ("wall", "fig8")
"""The two tests (see the module docstring)."""

MERIT = {"wall": "sse", "fig8": "ise"}
"""Test → its figure of merit."""

PLANTS = ("paper", "full", "force -30 %", "force +30 %", "rig-like")
"""Names of :func:`plant_variants`."""

MAX_GRID_STEP = 10**0.5
"""Largest ratio of neighbouring swept γ in the full study (half a decade)."""

RECORD_VERSION = 1
"""Layout of the saved sweep (:func:`to_record`)."""

STUDY_RECORD = records.checkout_path("data/studies/adaptation.json")
"""The saved full sweep in a source checkout (None in an installed package: the study runs)."""

RECORD_COMMAND = "magcarrier adapt --write data/studies/adaptation.json"
"""The command that regenerates :data:`STUDY_RECORD`."""

CONFIDENCE = 0.95
"""Confidence level of every interval (read at call time; the report's text says it)."""


def plant_variants(names: tuple[str, ...] = PLANTS) -> tuple[PlantVariant, ...]:
    """The variants named (of :data:`PLANTS`); rig-like = Fig 15's (physical core factor,
    8-bit PWM, 25 fps, two frames of latency, 3 µm noise, force -30 %, Brownian motion)."""
    from magcarrier.control.simulator import physical_core_factor

    rig = PlantVariant("rig-like", force_error=-0.3, core_factor=physical_core_factor(),
                       sampling=Sampling(fps=25.0, latency_frames=2), noise_std=3e-6,
                       brownian=True, current_levels=255)  # fmt: skip
    all_ = {
        "paper": PlantVariant("paper"),
        "full": PlantVariant("full", model="full"),
        "force -30 %": PlantVariant("force -30 %", force_error=-0.3),
        "force +30 %": PlantVariant("force +30 %", force_error=0.3),
        "rig-like": rig,
    }
    for n in names:
        require(n in all_, "plants", n, f"one of {PLANTS}")
    return tuple(all_[n] for n in names)


def _half_decades(lo: int, hi: int) -> tuple[float, ...]:
    """``10**lo … 10**hi`` in steps of half a decade."""
    return tuple(float(v) for v in np.logspace(lo, hi, 2 * (hi - lo) + 1))


@dataclass(frozen=True)
class Params:
    """Inputs of the study (SI; γ in loop units: per (m²·s) for the MIT rule, per s for the
    normalised one).

    Parameters
    ----------
    quick : bool
        Small sizes for tests (paper plant, three γ per rule, three seeds, short settling).
    gammas_mit, gammas_normalized : tuple of float
        Swept γ of each rule (> 0, increasing; neighbours at most :data:`MAX_GRID_STEP`
        apart unless ``quick``).
    plants : tuple of str
        Plant variants (:data:`PLANTS`).
    wall_speed, fig8_speed : float
        Average speeds of the two tests, m/s (> 0).
    settle_time : float
        Time held at the goal, s (> 0).
    seed : int
        First noise seed (>= 0); the seeds are ``seed, seed + 1, …, seed + n_seeds - 1``.
    n_seeds : int
        Noise seeds per cell (>= 20 for the full study, >= 1 when ``quick``).
    fail_factor : float
        Divergence: ISE (and SSE) above this multiple of the fixed-gain run's (> 1).
    sse_floor : float
        Divergence on the wall test: SSE above ``fail_factor`` x max(fixed-gain SSE,
        ``sse_floor``); the floor (m, > 0, about the noise level) keeps a tiny fixed-gain
        SSE from making noise count as divergence.
    margin : float
        Chosen γ: at least this factor below the ``onset`` boundary (>= 1).
    n_draws : int
        Plant draws of the paper's A-NPID comparison (>= 10; :class:`PlantPrior` defaults,
        drawn with ``seed``).
    """

    quick: bool = False
    gammas_mit: tuple[float, ...] = field(default_factory=lambda: _half_decades(3, 10))
    gammas_normalized: tuple[float, ...] = field(default_factory=lambda: _half_decades(-3, 3))
    plants: tuple[str, ...] = PLANTS
    wall_speed: float = 44e-6
    fig8_speed: float = 1e-3
    settle_time: float = 3.0
    seed: int = 0
    n_seeds: int = 20
    fail_factor: float = 2.0
    sse_floor: float = 1e-6
    margin: float = 10.0
    n_draws: int = 20

    def __post_init__(self) -> None:
        for name in ("gammas_mit", "gammas_normalized"):
            v = getattr(self, name)
            g = np.asarray(v, dtype=float)
            require(g.ndim == 1 and g.size >= 1 and np.all(g > 0) and np.all(np.diff(g) > 0),
                    name, v, "a non-empty increasing tuple of γ > 0")  # fmt: skip
            # 1e-9: logspace's half-decade steps differ from 10**0.5 by round-off
            require(self.quick or np.all(g[1:] / g[:-1] <= MAX_GRID_STEP * (1 + 1e-9)), name,
                    v, f"neighbours at most {MAX_GRID_STEP:.4g}x apart (half a decade)")  # fmt: skip
        require(len(self.plants) >= 1, "plants", self.plants, f"a non-empty subset of {PLANTS}")
        for n in self.plants:
            require(n in PLANTS, "plants", n, f"one of {PLANTS}")
        for name in ("wall_speed", "fig8_speed", "settle_time", "sse_floor"):
            require_positive(name, getattr(self, name))
        require_int("seed", self.seed, minimum=0)
        require_int("n_seeds", self.n_seeds, minimum=1 if self.quick else 20)
        require(self.fail_factor > 1, "fail_factor", self.fail_factor, "> 1")
        require(self.margin >= 1, "margin", self.margin, ">= 1")
        require_int("n_draws", self.n_draws, minimum=10, maximum=1000)

    @classmethod
    def quick_params(cls) -> Params:
        """The quick configuration (seconds): paper plant, three γ per rule, three seeds, 200 µm/s."""
        return cls(quick=True, gammas_mit=(1e5, 1e7, 1e9), gammas_normalized=(0.1, 1.0, 10.0),
                   plants=("paper",), wall_speed=200e-6, settle_time=1.0, n_seeds=3,
                   n_draws=10)  # fmt: skip

    @classmethod
    def of(cls, quick: bool) -> Params:
        """:meth:`quick_params` when ``quick``, else the full study ``Params()``."""
        return cls.quick_params() if quick else cls()

    def gammas(self, rule: str) -> tuple[float, ...]:
        """The swept γ of ``rule``."""
        return self.gammas_mit if rule == "mit" else self.gammas_normalized

    @property
    def seeds(self) -> NDArray[np.int64]:
        """The noise seeds, shape (n_seeds,)."""
        return self.seed + np.arange(self.n_seeds, dtype=np.int64)

    @property
    def criterion(self) -> Criterion:
        """How a run is judged against the fixed gains (at :data:`CONFIDENCE`)."""
        return Criterion(self.fail_factor, self.sse_floor, MERIT, CONFIDENCE)


@dataclass(frozen=True, eq=False)
class Result:
    """What the study computed.

    Attributes
    ----------
    params : Params
    sweep : dict of str to ndarray
        Flat columns, one entry per run and seed
        (:data:`~magcarrier.analysis.adaptation_sweep.SWEEP_COLUMNS`; ``gain`` ``"none"``
        for the fixed-gain run; ``change_pct`` the swept gain's largest change, %).
    cells : dict of str to ndarray
        One entry per cell (rule, test, plant, gain, γ) over the seeds
        (:func:`~magcarrier.analysis.adaptation_sweep.cell_summary`): failures and their
        Wilson interval, the paired counts and failure excess, the medians and their
        intervals, ``rel_worst``, ``rel_med_paired`` and ``change_pct_max``.
    boundary : dict of str to dict of (rule, gain) to float
        ``boundary[kind][rule, gain]`` for kind in :data:`BOUNDARY_KINDS` (inf: none in
        the swept range).
    chosen : dict of str to dict of str to float
        Per rule, the chosen ``gamma1..3``.
    chosen_runs : dict of (rule, test, plant) to SimResult
        The chosen sets' runs on the first seed (batch of one).
    chosen_metrics : dict of (rule, test, plant) to dict
        Over the seeds (:func:`~magcarrier.analysis.adaptation_sweep.chosen_summary`):
        medians and intervals of SSE and ISE, the fixed gains' medians, failures, paired
        failures, ``rel_worst``, ``rel_med_paired`` and ``change_pct_kp|ki|kd`` (%).
    scale : float
        Output scale of the paper system (A per loop unit).
    b_label : str
        The paper model's ``b`` (:func:`magcarrier.paper.b_label`).
    paper : PaperANPID or None
        The paper's three-gain A-NPID (:func:`paper_anpid`); None without its gain file.
    source : str
        Where the sweep came from: run here, or the saved record (:func:`obtain`).
    outcomes : dict
        The per-run outcomes the record saves: ``"sweep"`` (gain names, γ and
        :data:`~magcarrier.control.gain_sweep.RAW`, (G, S)) and ``"chosen"``
        (:data:`~magcarrier.control.gain_sweep.RAW_CHOSEN`, (S,)) per (rule, test, plant).
    """

    params: Params
    sweep: dict[str, NDArray]
    cells: dict[str, NDArray]
    boundary: dict[str, dict[tuple[str, str], float]]
    chosen: dict[str, dict[str, float]]
    chosen_runs: dict[tuple[str, str, str], SimResult]
    chosen_metrics: dict[tuple[str, str, str], dict[str, Any]]
    scale: float
    b_label: str
    paper: PaperANPID | None = None
    source: str = "run here"
    outcomes: dict[str, dict[tuple[str, str, str], dict[str, NDArray]]] = field(
        default_factory=dict, repr=False
    )


def fixed_spread(res: Result) -> tuple[str, str, str, float, float] | None:
    """Where the fixed gains' outcome depends most on the noise draw
    (:func:`~magcarrier.analysis.adaptation_sweep.fixed_spread`): ``(test, plant, column,
    min, max)``, or None."""
    # with every γ at 0 neither rule adapts and both start from the same gains: the first
    # rule's fixed-gain runs stand for both
    return adaptation_sweep.fixed_spread(res.sweep, res.params.plants, RULES[0], MERIT)


def _tests(p: Params) -> dict[str, tuple[Any, Any, bool]]:
    """test → (scene, trajectory, meniscus)."""
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    out = {}
    for test, name, speed, men in (("wall", "wall_goal", p.wall_speed, True),
                                   ("fig8", "paper", p.fig8_speed, False)):  # fmt: skip
        scene, path = planned(name)
        out[test] = (scene, Trajectory.from_path(path, speed=speed), men)
    return out


def _cases(p: Params) -> Iterator[tuple[str, str, tuple[Any, Any, bool], tuple]]:
    """``(rule, test, case, plant group)`` in the sweep's order: group, test, rule."""
    tests = _tests(p)
    for group in gain_sweep.group_variants(plant_variants(p.plants)):
        for test, case in tests.items():
            for rule in RULES:
                yield rule, test, case, group


def _sweep_blocks(p: Params) -> dict[tuple[str, str, str], dict[str, NDArray]]:
    """Run the sweep: per (rule, test, plant) the gain names and γ of its rows (row 0 the
    fixed gains) and the raw outcomes (G, S)."""
    blocks = {}
    for rule, test, case, group in _cases(p):
        base, grid = base_gains(rule), p.gammas(rule)
        out = gain_sweep.one_at_a_time(base, grid, case, group, p.settle_time, p.seeds)
        blocks.update({(rule, test, name): b for name, b in out.items()})
    return blocks


def _analyse(p: Params, raw: dict) -> tuple[dict, dict, dict, dict, dict]:
    grids = {rule: p.gammas(rule) for rule in RULES}
    return adaptation_sweep.analyse(raw, p.seeds, grids, p.margin, p.criterion)


def _run_chosen(
    p: Params, chosen: dict[str, dict[str, float]], seeds: NDArray
) -> tuple[dict[tuple[str, str, str], dict[str, NDArray]], dict[tuple[str, str, str], SimResult]]:
    """Run each rule's chosen set on every test, plant and seed: the raw outcomes (S,) each
    and the first seed's run."""
    raw: dict[tuple[str, str, str], dict[str, NDArray]] = {}
    runs: dict[tuple[str, str, str], SimResult] = {}
    for rule, test, case, group in _cases(p):
        gammas = {k: np.array([v]) for k, v in chosen[rule].items()}
        out, first = gain_sweep.over_seeds(
            base_gains(rule), gammas, case, group, p.settle_time, seeds, keep_first=True
        )
        for q, variant in enumerate(group):
            raw[rule, test, variant.name] = {k: out[k][q, 0] for k in RAW_CHOSEN}
            runs[rule, test, variant.name] = first[q]
    return raw, runs


def paper_anpid(p: Params) -> PaperANPID | None:
    """The paper's three-gain A-NPID at the study's speeds, settling, seeds and SSE floor,
    paired over :attr:`Params.n_draws` plant draws
    (:func:`magcarrier.analysis.paper_anpid.evaluate`); None when its gain file is not shipped."""
    return evaluate(
        p.seeds, wall_speed=p.wall_speed, fig8_speed=p.fig8_speed, settle_time=p.settle_time,
        sse_floor_um=p.sse_floor * M_TO_UM, n_draws=p.n_draws, draw_seed=p.seed,
        confidence=CONFIDENCE,
    )  # fmt: skip


def _result(
    p: Params, raw: dict, analysed: tuple, raw_chosen: dict, chosen_runs: dict, source: str
) -> Result:
    """The :class:`Result` of a sweep (run here or read back) and the paper's A-NPID."""
    from magcarrier.paper import b_label

    blocks, sweep_table, cells, boundary, chosen = analysed
    return Result(
        p, sweep_table, cells, boundary, chosen, chosen_runs,
        adaptation_sweep.chosen_summary(blocks, raw_chosen, p.criterion),
        System.build("paper").output_scale, b_label(), paper_anpid(p), source,
        {"sweep": raw, "chosen": raw_chosen},
    )  # fmt: skip


def run(params: Params | None = None) -> Result:
    """Run the sweep over the seeds, find the boundaries, choose γ, run the chosen sets and
    evaluate the paper's A-NPID (:func:`paper_anpid`); default ``Params()``, the full study."""
    p = params or Params()
    raw = _sweep_blocks(p)
    analysed = _analyse(p, raw)
    raw_chosen, chosen_runs = _run_chosen(p, analysed[4], p.seeds)
    return _result(p, raw, analysed, raw_chosen, chosen_runs, "run here")


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV tables: ``adaptation_sweep`` (one row per run and seed: γ in loop units, SSE µm,
    ISE mm²·s, failed, gain change %), ``adaptation_cells`` (one row per cell: failure
    fraction and its 95 % Wilson interval, medians and 95 % intervals) and
    ``adaptation_chosen`` (the chosen sets' metrics)."""
    keys = list(res.chosen_metrics)
    chosen = {
        **{c: np.array([k[i] for k in keys]) for i, c in enumerate(("rule", "test", "plant"))},
        **{f"chosen_{g}": np.array([res.chosen[k[0]][g] for k in keys])
           for g in ("gamma1", "gamma2", "gamma3")},
        **{c: np.array([res.chosen_metrics[k][c] for k in keys])
           for c in next(iter(res.chosen_metrics.values()))},
    }  # fmt: skip
    return {
        "adaptation_sweep": dict(res.sweep),
        "adaptation_cells": dict(res.cells),
        "adaptation_chosen": chosen,
    }


# ---------------------------------------------------------------- the saved sweep


def _params_record(p: Params) -> dict[str, Any]:
    """``p`` as JSON-able values (tuples as lists)."""
    return records.plain(asdict(p))


def _layout(p: Params) -> dict[str, Any]:
    return {"what": "adaptation record", "version": RECORD_VERSION, "params": _params_record(p)}


def to_record(res: Result, **extra: Any) -> dict[str, Any]:
    """The sweep's per-run outcomes as a record, with ``extra`` fields (e.g.
    ``wall_time_s``): ``version`` (:data:`RECORD_VERSION`), ``what``, ``command``,
    ``params`` (tuples as lists), ``seeds``, ``chosen`` (γ per rule), ``blocks`` (per rule,
    test, plant: ``gain``, ``gamma`` and the raw outcomes, a line of text per row) and
    ``chosen_blocks`` (the chosen sets' outcomes;
    :func:`~magcarrier.analysis.adaptation_sweep.block_rows`)."""
    return {
        "version": RECORD_VERSION,
        "what": "adaptation study: per-run outcomes of the γ sweep and of the chosen sets",
        "command": RECORD_COMMAND,
        "params": _params_record(res.params),
        "seeds": res.params.seeds.tolist(),
        "chosen": res.chosen,
        "blocks": adaptation_sweep.block_rows(res.outcomes["sweep"], ("gamma", *RAW)),
        "chosen_blocks": adaptation_sweep.block_rows(res.outcomes["chosen"], RAW_CHOSEN),
        **extra,
    }


def _read_record(p: Params, record: Any, path: str | Path | None) -> tuple[dict, dict, tuple]:
    """A saved record of ``p`` read back and analysed as :func:`run` does (nothing run):
    the raw sweep, the chosen sets' raw outcomes and :func:`_analyse`'s tuple."""
    records.check(record, path, **_layout(p))
    want = {(r, t, pl) for r in RULES for t in TESTS for pl in p.plants}
    raw, raw_chosen = adaptation_sweep.read_sweep(record, p.n_seeds, want, path)
    analysed = _analyse(p, raw)
    if analysed[4] != record.get("chosen"):
        raise ValueError(f"{path}: the record's chosen γ are not its sweep's ({analysed[4]})")
    return raw, raw_chosen, analysed


def chosen_from_record(
    params: Params, record: Any, path: str | Path | None = None
) -> tuple[dict[str, dict[str, float]], dict[tuple[str, str], float]]:
    """The chosen γ and the ``onset`` boundaries of a saved record of ``params``, from its
    sweep alone (analysed as :func:`run` does; nothing is simulated, so it takes a second).

    Parameters
    ----------
    params : Params
        The parameters the record must have been made with.
    record : object
        The record as read back from JSON (:func:`to_record`).
    path : path, optional
        The file it was read from, named in errors.

    Returns
    -------
    chosen : dict of str to dict of str to float
        Per rule, the chosen ``gamma1..3`` (loop units).
    onset : dict of (rule, gain) to float
        The failure onset of each rule and gain (loop units; inf: none in the swept range).

    Raises
    ------
    RecordError
        When the record is of another layout or parameters.
    ValueError
        When it lacks a block, has a malformed row, or its chosen γ differ from the
        analysis of its own sweep.
    """
    _, _, analysed = _read_record(params, record, path)
    return analysed[4], dict(analysed[3]["onset"])


def from_record(params: Params, record: Any, path: str | Path | None = None) -> Result:
    """The study's result from a saved record of ``params`` (read from ``path``, named in
    errors and in :attr:`Result.source`): the sweep read back, analysed as :func:`run` does,
    and the first seed of each chosen set run again as a check.

    Raises
    ------
    ValueError
        When the record is of another layout or parameters, lacks a block, its chosen γ
        differ from the analysis of its own sweep, or the re-run first seed does not
        reproduce its stored numbers (the code changed since it was written).
    """
    p = params
    raw, raw_chosen, analysed = _read_record(p, record, path)
    first, chosen_runs = _run_chosen(p, analysed[4], p.seeds[:1])
    adaptation_sweep.check_rerun(first, raw_chosen, p.seed, path, RECORD_COMMAND)
    root = source_root()
    shown = Path(path) if path is not None else None
    if shown is not None and root is not None and shown.resolve().is_relative_to(root):
        shown = shown.resolve().relative_to(root)
    n_runs = sum(b["sse"].size for b in raw.values())
    source = f"read from `{shown}` ({n_runs} runs; regenerate with `{RECORD_COMMAND}`)"
    return _result(p, raw, analysed, raw_chosen, chosen_runs, source)


def obtain(
    params: Params | None = None,
    *,
    recompute: bool = False,
    path: str | Path | None = STUDY_RECORD,
) -> Result:
    """The study's result (default ``Params()``): from the saved sweep (``path``, default
    :data:`STUDY_RECORD`; None: always run) when it is of ``params`` and the code still
    reproduces it, else run here (also with ``recompute``); :attr:`Result.source` says
    which, and why."""
    p = params or Params()
    return records.obtain(
        path,
        skip="asked to recompute" if recompute else None,
        problem=lambda rec: records.problem(rec, **_layout(p)),
        load=lambda rec: from_record(p, rec, path),
        run=lambda: run(p),
        stale=(ValueError,),  # a record the code no longer reproduces: run the study
    )


def rerun_cell(
    params: Params, rule: str, test: str, plant: str, gain: str, gamma: float
) -> dict[str, NDArray]:
    """One cell of the sweep run again on its own, beside the fixed gains (a check of a
    saved record; :func:`magcarrier.control.gain_sweep.rerun_cell`): the raw outcomes,
    each (2, S), row 0 the fixed gains, row 1 the cell."""
    require(gain in gain_sweep.ADAPTED, "gain", gain, f"one of {tuple(gain_sweep.ADAPTED)}")
    case, (variant,) = _tests(params)[test], plant_variants((plant,))
    return gain_sweep.rerun_cell(
        base_gains(rule), gain, gamma, case, variant, params.settle_time, params.seeds
    )
