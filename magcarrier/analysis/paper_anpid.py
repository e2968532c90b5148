"""The paper's three-gain A-NPID, evaluated: how each gain moves, where it stands on Fig 8
and Fig 15, and what forcing a still gain to move costs.

The set is the one the optimiser found as the paper did (``data/gains/anpid_paper.json``,
``magcarrier tune --paper-anpid``, :func:`magcarrier.control.tuning.paper_anpid_problem`:
``γ_1..3`` and the Eq 24 weights tuned together from the hand gains). :func:`evaluate` runs
it beside the fixed gains (every γ = 0), the shipped set that adapts ``k_i`` alone
(:data:`KI_ONLY_FILE`) and the forced sets present (:data:`FORCED_GAIN_FILES`: the same
search with ``k_p`` or ``k_d`` made to move at least :data:`FORCED_PCT`):

* on the nominal plant over noise seeds, on the Fig 8 path and the wall test: how far each
  gain moves over a run (% of its initial value), the figure of merit, whether the run
  went as a run should;
* on the wall test at the paper's three experimental speeds (Fig 15);
* on plants drawn from :class:`~magcarrier.control.plant_draws.PlantPrior` (three noise
  seeds each): the tuning objective of every set, paired over the draws
  (:func:`~magcarrier.analysis.statistics.paired_difference`).

A gain whose range stays below :data:`STILL_PCT` on every test and seed is *still*: the
optimum left it effectively fixed, and the forced set then says what moving it costs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis.draws import objective_on_draws
from magcarrier.analysis.statistics import CONFIDENCE, PairedDifference, paired_difference
from magcarrier.control.gain_sweep import ADAPTED, GAINS
from magcarrier.control.gains import load_gains
from magcarrier.control.plant_draws import PlantDraw, PlantPrior, draw_plants
from magcarrier.control.tuning import MeritProblem, paper_anpid_problem, wall_case
from magcarrier.resources import data_dir
from magcarrier.validation import require

__all__ = [
    "FORCED_GAIN_FILES",
    "FORCED_NAMES",
    "FORCED_PCT",
    "KI_ONLY_FILE",
    "PAPER_GAIN_FILE",
    "PAPER_SETS",
    "STILL_PCT",
    "PaperANPID",
    "evaluate",
]

PAPER_GAIN_FILE = "anpid_paper.json"
"""The three-gain A-NPID found by the optimiser (``magcarrier tune --paper-anpid``)."""

FORCED_GAIN_FILES = {"gamma1": "anpid_paper_forced_kp.json", "gamma3": "anpid_paper_forced_kd.json"}
"""The same search with ``k_p`` (``k_d``) forced to move at least :data:`FORCED_PCT`."""

KI_ONLY_FILE = "anpid_adapted_mit.json"
"""The adaptation study's shipped MIT-rule set (adapts ``k_i`` alone), compared with."""

STILL_PCT = 1.0
"""A gain whose range over the run stays below this (%, on every test) is not adapted."""

FORCED_PCT = 10.0
"""The range (%, on every test and seed) a forced gain must reach."""

PAPER_SETS = {"paper": PAPER_GAIN_FILE, "k_i only": KI_ONLY_FILE}
"""Gain sets of :func:`evaluate` that are always compared (name → file); the forced ones
(:data:`FORCED_GAIN_FILES`, named ``"forced k_p"``, ``"forced k_d"``) when present."""

FORCED_NAMES = {"gamma1": "forced k_p", "gamma3": "forced k_d"}
"""Name of each forced set in :attr:`PaperANPID.sets`."""


@dataclass(frozen=True, eq=False)
class PaperANPID:
    """The paper's three-gain A-NPID: how its gains move, where it stands, what forcing costs.

    Attributes
    ----------
    sets : dict of str to dict
        Set name → loop-unit gains: ``"paper"`` (:data:`PAPER_GAIN_FILE`), ``"k_i only"``
        (:data:`KI_ONLY_FILE`) and the forced sets present (:data:`FORCED_NAMES`).
    meta : dict of str to dict
        Set name → its gain file's fields other than the gains, with ``file``.
    seeds : ndarray, shape (S,)
        Noise seeds of the nominal runs.
    motion : dict
        ``motion[set][test][k]``: range of ``k`` (``"kp"``, ``"ki"``, ``"kd"``) over each
        run on the nominal plant, % of its initial value, shape (S,).
    merit : dict
        ``merit[set][test]``: ISE (fig8, mm²·s) / SSE (wall, µm) per seed, shape (S,);
        set ``"fixed"``: the fixed gains (every γ = 0).
    ok : dict
        ``ok[set][test]``: :func:`~magcarrier.control.tuning.run_ok` per seed, (S,).
    fig8_ise_axes : dict of str to ndarray
        Set (and ``"fixed"``) → ``ISE_x, ISE_y`` on the Fig 8 path per seed, mm²·s, (S, 2).
    fig15_sse : dict
        ``fig15_sse[set][speed]``: SSE on the wall test at the paper's experimental speeds
        (m/s), µm, shape (S,) (``"fixed"`` included).
    still : dict of str to bool
        ``gamma1..3`` → the paper set's gain moves less than :data:`STILL_PCT` on every
        test and seed (the optimum left it effectively fixed).
    missing : tuple of str
        Forced sets needed (their gain is still) whose file is absent.
    draws : tuple of PlantDraw
        The plants of the paired comparison.
    objective : dict of str to ndarray
        Set (and ``"fixed"``) → the tuning objective on each draw, shape (n_draws,).
    not_ok : dict of str to ndarray
        Set (and ``"fixed"``) → on each draw, some run (test, seed) was not ok, shape
        (n_draws,) bool.
    compared : dict of (str, str) to PairedDifference
        ``(a, b)`` → the objective of ``a`` minus ``b`` over the draws.
    compared_rel : dict of (str, str) to PairedDifference
        The same, relative to ``b`` (a fraction).
    prior : str
        The draws' priors (:meth:`PlantPrior.describe`).
    """

    sets: dict[str, dict[str, Any]]
    meta: dict[str, dict[str, Any]]
    seeds: NDArray[np.int64]
    motion: dict[str, dict[str, dict[str, NDArray]]]
    merit: dict[str, dict[str, NDArray]]
    ok: dict[str, dict[str, NDArray]]
    fig8_ise_axes: dict[str, NDArray]
    fig15_sse: dict[str, dict[float, NDArray]]
    still: dict[str, bool]
    missing: tuple[str, ...]
    draws: tuple[PlantDraw, ...]
    objective: dict[str, NDArray]
    not_ok: dict[str, NDArray]
    compared: dict[tuple[str, str], PairedDifference]
    compared_rel: dict[tuple[str, str], PairedDifference]
    prior: str


def _stack(sets: list[dict[str, Any]]) -> dict[str, Any]:
    """Gain sets as one batch: a value shared by every set stays a scalar."""
    keys = set(sets[0])
    for g in sets:
        require(set(g) == keys, "gain set", sorted(g), f"the keys {sorted(keys)}")
    return {
        k: (
            sets[0][k]
            if all(g[k] == sets[0][k] for g in sets)
            else np.array([g[k] for g in sets], dtype=float)
        )
        for k in sorted(keys)
    }


def _file_meta(path: Path) -> dict[str, Any]:
    meta = json.loads(path.read_text(encoding="utf-8"))
    return {"file": path.name, **{k: v for k, v in meta.items() if k != "gains"}}


def evaluate(
    seeds: NDArray[np.int64],
    *,
    wall_speed: float,
    fig8_speed: float,
    settle_time: float,
    sse_floor_um: float,
    n_draws: int,
    draw_seed: int,
    confidence: float = CONFIDENCE,
) -> PaperANPID | None:
    """Evaluate the paper's three-gain A-NPID (module docstring).

    Runs, on the nominal plant over ``seeds``, every set of :attr:`PaperANPID.sets` beside
    the fixed gains on the Fig 8 and wall tests (:func:`magcarrier.control.tuning.
    paper_anpid_problem` at the given speeds and settling) and on the wall test at the
    paper's three experimental speeds (Fig 15); then, on ``n_draws`` plants drawn from
    :class:`PlantPrior` (seed ``draw_seed``, the first three noise seeds each), the tuning
    objective of every set, paired.

    Parameters
    ----------
    seeds : ndarray of int, shape (S,)
        Noise seeds of the nominal runs.
    wall_speed, fig8_speed : float
        Average speeds of the wall test and the Fig 8 path, m/s.
    settle_time : float
        Time held at the goal, s.
    sse_floor_um : float
        The fixed gains' SSE counts as at least this, µm.
    n_draws : int
        Plant draws of the paired comparison.
    draw_seed : int
        Seed of the draws.
    confidence : float
        Level of the paired intervals.

    Returns
    -------
    PaperANPID or None
        None when :data:`PAPER_GAIN_FILE` is not shipped.
    """
    from magcarrier.paper import EXPERIMENT_SPEEDS

    gdir = data_dir("gains")
    if not (gdir / PAPER_GAIN_FILE).is_file():
        return None
    files = dict(PAPER_SETS)
    files.update({FORCED_NAMES[g]: f for g, f in FORCED_GAIN_FILES.items() if (gdir / f).is_file()})
    sets = {name: dict(load_gains(gdir / f)[1]) for name, f in files.items()}
    meta = {name: _file_meta(gdir / f) for name, f in files.items()}
    names = list(sets)
    batch = _stack([sets[n] for n in names])
    kw: dict[str, Any] = dict(
        wall_speed=wall_speed, fig8_speed=fig8_speed, settle_time=settle_time,
        sse_floor_um=sse_floor_um,
    )  # fmt: skip
    seeds_t = tuple(int(s) for s in seeds)
    prob = paper_anpid_problem(seeds=seeds_t, **kw)
    nominal = prob.runs(batch)
    motion = {n: {t: {k: r.motion[k][j] for k in GAINS} for t, r in nominal.items()}
              for j, n in enumerate(names)}  # fmt: skip
    merit = {n: {t: r.merit[j] for t, r in nominal.items()} for j, n in enumerate(names)}
    ok = {n: {t: r.ok[j] for t, r in nominal.items()} for j, n in enumerate(names)}
    merit["fixed"] = {t: r.reference.merit[0] for t, r in nominal.items()}
    ok["fixed"] = {t: r.reference.ok[0] for t, r in nominal.items()}
    axes = {n: nominal["fig8"].ise_axes[j] for j, n in enumerate(names)}
    axes["fixed"] = nominal["fig8"].reference.ise_axes[0]
    fig15 = MeritProblem(
        [wall_case(v, sse_floor_um, name=f"{v!r}") for v in EXPERIMENT_SPEEDS],
        prob.fixed, prob.reference, seeds=seeds_t, settle_time=settle_time,
    ).runs(batch)  # fmt: skip
    fig15_sse: dict[str, dict[float, NDArray]] = {
        n: {float(v): fig15[repr(v)].sse[j] for v in EXPERIMENT_SPEEDS} for j, n in enumerate(names)
    }
    fig15_sse["fixed"] = {float(v): fig15[repr(v)].reference.sse[0] for v in EXPERIMENT_SPEEDS}
    still = {
        g: bool(max(np.max(m) for m in (motion["paper"][t][k] for t in nominal)) < STILL_PCT)
        for g, k in ADAPTED.items()
    }
    missing = tuple(
        FORCED_NAMES[g] for g in FORCED_GAIN_FILES if still[g] and FORCED_NAMES[g] not in sets
    )
    prior = PlantPrior()
    draws = draw_plants(prior, n_draws, seed=draw_seed)
    on_draws = paper_anpid_problem(seeds=seeds_t[:3], **kw)
    obj, not_ok = objective_on_draws(on_draws, batch, names, draws)
    pairs = [("paper", "fixed"), ("paper", "k_i only"),
             *((f, "paper") for f in FORCED_NAMES.values() if f in sets)]  # fmt: skip
    compared, compared_rel = (
        {(a, b): paired_difference(obj[a], obj[b], relative=rel, confidence=confidence)
         for a, b in pairs}
        for rel in (False, True)
    )  # fmt: skip
    return PaperANPID(
        sets, meta, seeds, motion, merit, ok, axes, fig15_sse, still, missing, draws, obj,
        not_ok, compared, compared_rel, prior.describe(),
    )  # fmt: skip
