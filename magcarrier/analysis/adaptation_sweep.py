"""Where an adaptive gain fails: a γ sweep judged against the fixed gains, its boundaries and
the γ it allows.

The runs come from :mod:`magcarrier.control.gain_sweep`: per (rule, test, plant) a
**block** of ``G`` gain sets (row 0 the fixed gains, every γ = 0) × ``S`` noise seeds. Each
test has a figure of merit (:attr:`Criterion.merit`): the steady-state error (SSE, µm) on a
goal test, the ISE (mm²·s) on a tracking test.

**Failure against the worst seed** (:func:`failed_worst`): a run fails when its output
became non-finite, or its ISE exceeds :attr:`Criterion.fail_factor` times the reference
ISE, or (SSE tests) its SSE exceeds ``fail_factor`` times the larger of the reference SSE
and :attr:`Criterion.sse_floor` (≈ the noise level). The reference is the fixed gains'
**worst seed**: the fixed-gain loop can end in different states on different noise draws
(e.g. a bimodal SSE), so a run is only called worse than not adapting when it is worse
than the fixed gains on every draw.

**Paired failure** (:func:`failed_paired`, per run against the fixed-gain run of its own
seed): :func:`~magcarrier.analysis.statistics.failed_runs` — the run is not ok, or a metric
is non-finite or above ``fail_factor`` × the same seed's fixed-gain value (ISE; on SSE
tests also SSE, against ``max(fixed SSE, sse_floor)``). The fixed run of a seed counts as
failed when it is not ok — unless the γ run is worse than it by the margin (a γ that makes
an already failing loop markedly worse still shows). The **failure excess** of a cell
(:func:`excess`) is the mean over the seeds of (γ run failed) − (fixed run failed) with
its paired bootstrap interval; it is *resolved* when the interval lies above 0, or when
every seed fails where its fixed run does not (a zero-width interval because the outcome
is certain on these draws, not because the draws are alike). A seed whose fixed run fails
and whose γ run does not counts −1, so where the fixed gains' outcome is bimodal a γ that
barely moves the gains moves seeds between the two states both ways and the excess stays
near 0.

**Boundaries** of a rule and gain (:func:`boundaries`), each the smallest swept γ at which,
in any test and plant: ``onset`` — the failure fraction's Wilson lower bound exceeds 0
(against the worst seed); ``all`` — every seed fails (against the worst seed); ``single`` —
the first seed fails paired where its fixed run does not count as failed (the boundary one
noise draw would give); ``paired`` — some seed does; ``excess`` — the failure excess is
resolved (**the** boundary).

**The chosen γ** (:func:`choose`, a performance criterion with a robustness margin): among
``γ = 0`` and the swept values at least a margin below ``onset``, the one that minimises,
over tests and plants, the worst seed's figure of merit relative to the fixed gains'
worst seed (:func:`analyse`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis import records
from magcarrier.analysis.statistics import (
    CONFIDENCE,
    PairedDifference,
    check_confidence,
    failed_runs,
    failure_interval,
    median_interval,
    paired_difference,
)
from magcarrier.control.gain_sweep import ADAPTED, GAINS, RAW, RAW_CHOSEN
from magcarrier.control.metrics import M_TO_UM
from magcarrier.validation import require, require_positive

__all__ = [
    "BOUNDARY_KINDS",
    "SWEEP_COLUMNS",
    "Criterion",
    "analyse",
    "block_rows",
    "boundaries",
    "cell_summary",
    "check_rerun",
    "choose",
    "chosen_summary",
    "excess",
    "failed_paired",
    "failed_worst",
    "fixed_spread",
    "judge",
    "read_block_rows",
    "read_sweep",
    "sweep_tables",
    "worst",
]

BOUNDARY_KINDS = ("onset", "all", "single", "paired", "excess")
"""The five boundaries of :func:`boundaries`; ``excess`` is the study's boundary."""

SWEEP_COLUMNS = ("rule", "test", "plant", "gain", "gamma", "seed", "sse_um", "ise_mm2s",
                 "ok", "failed", "failed_paired", "fixed_failed_paired", "change_pct")  # fmt: skip
"""Columns of the flat per-run table of :func:`sweep_tables`."""

_COLUMN = {"sse": "sse_um", "ise": "ise_mm2s"}


@dataclass(frozen=True)
class Criterion:
    """How a sweep judges a run against the fixed gains.

    Parameters
    ----------
    fail_factor : float
        A metric above this multiple of the fixed gains' fails (> 1).
    sse_floor : float
        The fixed gains' SSE counts as at least this, m (> 0, about the noise level).
    merit : mapping of str to {"sse", "ise"}
        Test → its figure of merit; on an SSE test the SSE is judged beside the ISE.
    confidence : float
        Level of every interval, in (0, 1).
    """

    fail_factor: float = 2.0
    sse_floor: float = 1e-6
    merit: Mapping[str, str] = field(default_factory=lambda: {"wall": "sse", "fig8": "ise"})
    confidence: float = CONFIDENCE

    def __post_init__(self) -> None:
        require(self.fail_factor > 1, "fail_factor", self.fail_factor, "> 1")
        require_positive("sse_floor", self.sse_floor)
        for test, m in self.merit.items():
            require(m in _COLUMN, f"merit.{test}", m, "'sse' or 'ise'")
        check_confidence(self.confidence)

    @property
    def floor_um(self) -> float:
        """:attr:`sse_floor` in µm."""
        return self.sse_floor * M_TO_UM


def worst(x: NDArray) -> NDArray:
    """Largest finite value along the last axis, kept as a (..., 1) axis (inf if none).

    With no finite value (every fixed-gain seed diverged) the reference is ``+inf``: no
    run is then "markedly worse than not adapting", only a non-finite run fails, and a
    γ that stays finite there scores 0 relative to it (better than diverging).

    Parameters
    ----------
    x : ndarray, shape (..., S)

    Returns
    -------
    ndarray, shape (..., 1)
    """
    x = np.asarray(x, dtype=float)
    fin = np.isfinite(x)
    w = np.max(np.where(fin, x, -np.inf), axis=-1, keepdims=True)
    return np.where(fin.any(axis=-1, keepdims=True), w, np.inf)


def failed_worst(
    diverged: NDArray, sse: NDArray, ise: NDArray, test: str, criterion: Criterion
) -> NDArray:
    """Failure against the worst seed of arrays (G, S) whose row 0 is the fixed-gain runs
    on the same seeds.

    Parameters
    ----------
    diverged, sse, ise : ndarray, shape (G, S)
        Diverged, SSE (µm), ISE (mm²·s).
    test : str
        A test of :attr:`Criterion.merit`.
    criterion : Criterion

    Returns
    -------
    ndarray of bool, shape (G, S)
    """
    c = criterion
    ise0, sse0 = worst(ise[:1]), worst(sse[:1])
    with np.errstate(invalid="ignore"):
        bad = diverged | ~np.isfinite(ise) | (ise > c.fail_factor * ise0)
        if c.merit[test] == "sse":
            floor = np.maximum(sse0, c.floor_um)
            bad |= ~np.isfinite(sse) | (sse > c.fail_factor * floor)
    return bad


def failed_paired(
    ok: NDArray, sse: NDArray, ise: NDArray, test: str, criterion: Criterion
) -> tuple[NDArray, NDArray, NDArray]:
    """Paired failure of (G, S) runs whose row 0 is the fixed gains on the same seeds.

    Parameters
    ----------
    ok, sse, ise : ndarray, shape (G, S)
        :func:`~magcarrier.control.tuning.run_ok`, SSE (µm), ISE (mm²·s).
    test : str
        A test of :attr:`Criterion.merit`.
    criterion : Criterion

    Returns
    -------
    failed : ndarray of bool, shape (G, S)
        :func:`failed_runs` of each run against its own seed's fixed run (ISE, and on an
        SSE test SSE with the floor): not ok, or a metric above the margin.
    fixed_failed : ndarray of bool, shape (G, S)
        The same seed's fixed run counts as failed against this run: it is not ok and this
        run is not worse than it by the margin; row 0, against itself: not ok.
    better : ndarray of bool, shape (G, S)
        The run is ok and the fixed run of its seed is worse than it by the same margin
        (the rule the other way round).
    """
    c = criterion
    sse_too = c.merit[test] == "sse"
    raw = [ise, sse] if sse_too else [ise]
    floored = [ise, np.maximum(sse, c.floor_um)] if sse_too else [ise]
    run, ref = np.stack(raw, axis=-1), np.stack(floored, axis=-1)
    shape, k = ise.shape, len(raw)

    def flat(a: NDArray) -> NDArray:
        return np.broadcast_to(a, (*shape, k)).reshape(-1, k)

    every = np.ones(ok.size, bool)
    failed = failed_runs(ok.ravel(), flat(run), flat(ref[:1]), c.fail_factor).reshape(shape)
    # "worse than a fixed run" needs that run's metrics: with a non-finite one it is not
    worse = failed_runs(every, flat(run), flat(ref[:1]), c.fail_factor).reshape(shape)
    worse &= np.all(np.isfinite(ref[:1]), axis=-1)
    fixed_failed = ~ok[:1] & ~worse
    fixed_worse = failed_runs(every, flat(run[:1]), flat(ref), c.fail_factor).reshape(shape)
    return failed, fixed_failed, ok & fixed_worse


def judge(
    diverged: NDArray, ok: NDArray, sse: NDArray, ise: NDArray, test: str, criterion: Criterion
) -> dict[str, NDArray]:
    """``sse``, ``ise``, ``ok`` and both failure criteria of a (G, S) block.

    Parameters
    ----------
    diverged, ok, sse, ise : ndarray, shape (G, S)
    test : str
    criterion : Criterion

    Returns
    -------
    dict
        ``sse, ise, ok, failed`` (:func:`failed_worst`), ``failed_paired,
        fixed_failed_paired, better_paired`` (:func:`failed_paired`).
    """
    failed, fixed_failed, better = failed_paired(ok, sse, ise, test, criterion)
    return {
        "sse": sse,
        "ise": ise,
        "ok": ok,
        "failed": failed_worst(diverged, sse, ise, test, criterion),
        "failed_paired": failed,
        "fixed_failed_paired": fixed_failed,
        "better_paired": better,
    }


def excess(
    failed: NDArray, fixed: NDArray, confidence: float = CONFIDENCE
) -> tuple[float, float, float, bool]:
    """The paired failure excess over the seeds: mean of ``failed − fixed``, its interval
    and whether it is resolved (module docstring).

    Parameters
    ----------
    failed, fixed : ndarray of bool, shape (S,)
    confidence : float

    Returns
    -------
    tuple
        ``(mean, lo, hi, resolved)``.
    """
    d: PairedDifference = paired_difference(
        failed.astype(float), fixed.astype(float), confidence=confidence
    )
    # a zero-width interval with a positive mean is every seed failing where its fixed
    # run does not: certain on these draws, not an interval that measures nothing
    resolved = (d.resolved and d.lo > 0) or (d.degenerate and d.mean > 0)
    return d.mean, d.lo, d.hi, bool(resolved)


def _ratio(a: NDArray, b: NDArray) -> NDArray:
    """a / b with a non-finite ratio counted as +inf (worst)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.asarray(a, dtype=float) / np.asarray(b, dtype=float)
    return np.where(np.isfinite(r), r, np.inf)


def cell_summary(block: dict[str, NDArray], test: str, criterion: Criterion) -> dict[str, NDArray]:
    """Per gain row of a judged (G, S) block (:func:`judge`): the cell statistics over the
    seeds.

    Parameters
    ----------
    block : dict
        :func:`judge`'s arrays and ``change`` (%).
    test : str
    criterion : Criterion

    Returns
    -------
    dict of str to ndarray, shape (G,)
        ``n_seeds, n_failed, fail_frac, fail_lo, fail_hi`` (Wilson), ``failed_first``,
        ``n_failed_paired``, ``n_better_paired``, ``n_fixed_failed``, ``excess,
        excess_lo, excess_hi, excess_resolved``, ``sse_med_um, sse_lo_um, sse_hi_um,
        ise_med_mm2s, ise_lo_mm2s, ise_hi_mm2s`` (median and its interval),
        ``rel_worst``, ``rel_med_paired``, ``change_pct_max``.
    """
    level = criterion.confidence
    n = block["sse"].shape[1]
    k = block["failed"].sum(axis=1)
    lo, hi = failure_interval(k, np.full(k.shape, n), level)
    sse = median_interval(block["sse"], level)
    ise = median_interval(block["ise"], level)
    merit = block[criterion.merit[test]]
    failed, fixed = block["failed_paired"], block["fixed_failed_paired"]
    new = failed & ~fixed  # failing where the same seed's fixed run does not count as failed
    ex = np.array([excess(f, f0, level) for f, f0 in zip(failed, fixed, strict=True)], dtype=object)
    return {
        "n_seeds": np.full(k.shape, n), "n_failed": k, "fail_frac": k / n, "fail_lo": lo, "fail_hi": hi,
        "failed_first": new[:, 0],
        "n_failed_paired": new.sum(axis=1),
        "n_better_paired": block["better_paired"].sum(axis=1),
        "n_fixed_failed": np.full(k.shape, (~block["ok"][0]).sum()),
        "excess": ex[:, 0].astype(float), "excess_lo": ex[:, 1].astype(float),
        "excess_hi": ex[:, 2].astype(float), "excess_resolved": ex[:, 3].astype(bool),
        "sse_med_um": sse[0], "sse_lo_um": sse[1], "sse_hi_um": sse[2],
        "ise_med_mm2s": ise[0], "ise_lo_mm2s": ise[1], "ise_hi_mm2s": ise[2],
        # a non-finite seed counts as the worst: a γ that diverges on any draw scores inf
        "rel_worst": _ratio(np.where(np.isfinite(merit), merit, np.inf).max(axis=1), worst(merit[:1])[0]),
        "rel_med_paired": np.median(_ratio(merit, merit[:1]), axis=1),
        "change_pct_max": block["change"].max(axis=1),
    }  # fmt: skip


def boundaries(cells: dict[str, NDArray], rule: str, gain: str) -> dict[str, float]:
    """The five boundaries of ``rule`` and ``gain`` (module docstring).

    Parameters
    ----------
    cells : dict of str to ndarray
        Columns ``rule, gain, gamma, n_failed, n_seeds, fail_lo, failed_first,
        n_failed_paired, excess_resolved`` (one row per cell; every test and plant of the
        rule and gain pooled).
    rule : str
        The adaptation rule.
    gain : str
        The adapted rate, ``"gamma1"``, ``"gamma2"`` or ``"gamma3"`` (adapting ``k_p``,
        ``k_i``, ``k_d``); the other two rates are 0 in its cells.

    Returns
    -------
    dict
        :data:`BOUNDARY_KINDS` → γ (inf: no swept γ meets the criterion).
    """
    # every test and plant pooled: a γ is usable only if it is safe on all of them, so the
    # boundary is the smallest swept γ failing anywhere, not where a majority fails
    sel = (cells["rule"] == rule) & (cells["gain"] == gain)
    crit = {
        "onset": cells["fail_lo"] > 0,
        "all": cells["n_failed"] == cells["n_seeds"],
        "single": cells["failed_first"].astype(bool),
        "paired": cells["n_failed_paired"] > 0,
        "excess": cells["excess_resolved"].astype(bool),
    }
    out = {}
    for kind in BOUNDARY_KINDS:
        hit = sel & crit[kind]
        # the smallest hit, even if a larger γ passes again: failure need not be monotone
        # in γ over a few seeds, and the first failure is what bounds a safe choice
        out[kind] = float(cells["gamma"][hit].min()) if hit.any() else float("inf")
    return out


def _by_seed(sweep: dict[str, NDArray], sel: NDArray, col: str) -> tuple[NDArray, NDArray]:
    """The seeds and values of ``col`` of the selected runs, sorted by seed."""
    order = np.argsort(sweep["seed"][sel], kind="stable")
    return sweep["seed"][sel][order], np.asarray(sweep[col][sel], dtype=float)[order]


def choose(
    sweep: dict[str, NDArray],
    rule: str,
    gain: str,
    allowed: NDArray,
    merit: Mapping[str, str],
) -> float:
    """γ (0 or one of ``allowed``) minimising, over tests and plants, the figure of
    merit's worst seed relative to the fixed gains' worst seed (same seeds).

    Parameters
    ----------
    sweep : dict of str to ndarray
        The flat per-run table (:func:`sweep_tables`; at least ``rule, test, plant, gain,
        gamma, seed`` and the merit columns).
    rule, gain : str
    allowed : ndarray
        The γ that may be chosen.
    merit : mapping
        Test → ``"sse"`` or ``"ise"`` (:attr:`Criterion.merit`).

    Returns
    -------
    float
        0.0 when no allowed γ is better than the fixed gains on every test and plant.

    Raises
    ------
    ParameterError
        When a cell's seeds are not its fixed gains'.
    """
    best, best_score = 0.0, 1.0
    sel_r = sweep["rule"] == rule
    for g in allowed:
        score = -np.inf
        for test, m in merit.items():
            metric = _COLUMN[m]
            sel_t = sel_r & (sweep["test"] == test)
            for plant in np.unique(sweep["plant"][sel_t]):
                base = sel_t & (sweep["plant"] == plant)
                s_a, a = _by_seed(
                    sweep, base & (sweep["gain"] == gain) & (sweep["gamma"] == g), metric
                )
                s_b, b = _by_seed(sweep, base & (sweep["gain"] == "none"), metric)
                require(np.array_equal(s_a, s_b), "sweep", "seeds", "the same seeds per cell")
                if a.size:
                    top = np.where(np.isfinite(a), a, np.inf).max()
                    score = max(score, float(_ratio(top, worst(b)[0])))
        if score < best_score:
            best, best_score = float(g), score
    return best


def sweep_tables(
    blocks: dict[tuple[str, str, str], dict[str, NDArray]], seeds: NDArray, criterion: Criterion
) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """The flat per-seed sweep and the per-cell summary of judged (G, S) blocks.

    Parameters
    ----------
    blocks : dict of (rule, test, plant) to dict
        :func:`judge`'s arrays with ``gain``, ``gamma`` and ``change``.
    seeds : ndarray, shape (S,)
    criterion : Criterion

    Returns
    -------
    sweep : dict of str to ndarray
        :data:`SWEEP_COLUMNS`, one entry per run and seed.
    cells : dict of str to ndarray
        ``rule, test, plant, gain, gamma`` and :func:`cell_summary`'s, one entry per cell.
    """
    sweep: dict[str, list[NDArray]] = {k: [] for k in SWEEP_COLUMNS}
    cells: dict[str, list[NDArray]] = {}
    for (rule, test, plant), b in blocks.items():
        n_g, n_s = b["sse"].shape
        label = {"rule": rule, "test": test, "plant": plant}
        for k, v in label.items():
            sweep[k].append(np.full(n_g * n_s, v))
            cells.setdefault(k, []).append(np.full(n_g, v))
        sweep["gain"].append(np.repeat(b["gain"], n_s))
        sweep["gamma"].append(np.repeat(b["gamma"], n_s))
        sweep["seed"].append(np.tile(seeds, n_g))
        for col, k in (("sse_um", "sse"), ("ise_mm2s", "ise"), ("ok", "ok"), ("failed", "failed"),
                       ("failed_paired", "failed_paired"), ("fixed_failed_paired", "fixed_failed_paired"),
                       ("change_pct", "change")):  # fmt: skip
            sweep[col].append(b[k].ravel())
        cells.setdefault("gain", []).append(b["gain"])
        cells.setdefault("gamma", []).append(b["gamma"])
        for k, v in cell_summary(b, test, criterion).items():
            cells.setdefault(k, []).append(v)
    return (
        {k: np.concatenate(v) for k, v in sweep.items()},
        {k: np.concatenate(v) for k, v in cells.items()},
    )


def analyse(
    raw: dict[tuple[str, str, str], dict[str, NDArray]],
    seeds: NDArray,
    grids: Mapping[str, tuple[float, ...]],
    margin: float,
    criterion: Criterion,
) -> tuple[dict, dict, dict, dict, dict]:
    """From the raw sweep: the judged blocks, the sweep and cell tables, the boundaries and
    the chosen γ of each rule.

    Parameters
    ----------
    raw : dict of (rule, test, plant) to dict
        :func:`magcarrier.control.gain_sweep.one_at_a_time`'s blocks.
    seeds : ndarray, shape (S,)
    grids : mapping of str to tuple of float
        Rule → its swept γ.
    margin : float
        The chosen γ is at least this factor below the ``onset`` boundary.
    criterion : Criterion

    Returns
    -------
    tuple
        ``(blocks, sweep, cells, boundary, chosen)``: ``boundary[kind][rule, gain]``,
        ``chosen[rule][gain]``.
    """
    blocks = {
        key: {
            "gain": b["gain"],
            "gamma": b["gamma"],
            **judge(b["diverged"], b["ok"], b["sse"], b["ise"], key[1], criterion),
            "change": b["change"],
        }
        for key, b in raw.items()
    }
    sweep, cells = sweep_tables(blocks, seeds, criterion)
    boundary: dict[str, dict[tuple[str, str], float]] = {k: {} for k in BOUNDARY_KINDS}
    chosen: dict[str, dict[str, float]] = {}
    for rule, grid in grids.items():
        gs = np.asarray(grid)
        chosen[rule] = {}
        for gname in ADAPTED:
            b = boundaries(cells, rule, gname)
            for kind in BOUNDARY_KINDS:
                boundary[kind][rule, gname] = b[kind]
            # the margin keeps the chosen γ a decade (by default) clear of where failures
            # start; 1e-9 lets a swept value equal to onset/margin in exact arithmetic
            # (logspace vs division round-off) count as allowed
            ok = gs[gs <= b["onset"] / margin * (1 + 1e-9)]
            chosen[rule][gname] = choose(sweep, rule, gname, ok, criterion.merit)
    return blocks, sweep, cells, boundary, chosen


def chosen_summary(
    blocks: dict[tuple[str, str, str], dict[str, NDArray]],
    raw_chosen: dict[tuple[str, str, str], dict[str, NDArray]],
    criterion: Criterion,
) -> dict[tuple[str, str, str], dict[str, Any]]:
    """A chosen gain set's statistics over the seeds, beside the fixed gains of the sweep.

    Parameters
    ----------
    blocks : dict of (rule, test, plant) to dict
        The judged sweep (row 0: the fixed gains on the same seeds).
    raw_chosen : dict of (rule, test, plant) to dict
        :data:`~magcarrier.control.gain_sweep.RAW_CHOSEN` of the chosen set, (S,) each.
    criterion : Criterion

    Returns
    -------
    dict of (rule, test, plant) to dict
        ``sse_um, sse_lo_um, sse_hi_um, ise_mm2s, ise_lo_mm2s, ise_hi_mm2s`` (median and
        interval), ``fixed_sse_um, fixed_ise_mm2s`` (the fixed gains' medians),
        ``n_failed, n_seeds, fail_lo, fail_hi, failed``, ``n_failed_paired``,
        ``rel_worst``, ``rel_med_paired``, ``change_pct_kp|ki|kd`` (%).
    """
    out: dict[tuple[str, str, str], dict[str, Any]] = {}
    for key, c in raw_chosen.items():
        fixed = blocks[key]
        two = {k: np.vstack([fixed[k][0], c[k]]) for k in ("sse", "ise", "ok")}
        div = np.vstack([np.zeros(c["sse"].size, bool), c["diverged"]])
        block = {
            **judge(div, two["ok"], two["sse"], two["ise"], key[1], criterion),
            "change": np.zeros_like(two["sse"]),
        }
        s = {k: v[1] for k, v in cell_summary(block, key[1], criterion).items()}
        out[key] = {
            "sse_um": float(s["sse_med_um"]), "sse_lo_um": float(s["sse_lo_um"]),
            "sse_hi_um": float(s["sse_hi_um"]), "ise_mm2s": float(s["ise_med_mm2s"]),
            "ise_lo_mm2s": float(s["ise_lo_mm2s"]), "ise_hi_mm2s": float(s["ise_hi_mm2s"]),
            "fixed_sse_um": float(np.median(two["sse"][0])),
            "fixed_ise_mm2s": float(np.median(two["ise"][0])),
            "n_failed": int(s["n_failed"]), "n_seeds": int(s["n_seeds"]),
            "fail_lo": float(s["fail_lo"]), "fail_hi": float(s["fail_hi"]),
            "failed": bool(s["n_failed"] > 0), "n_failed_paired": int(s["n_failed_paired"]),
            "rel_worst": float(s["rel_worst"]), "rel_med_paired": float(s["rel_med_paired"]),
            **{f"change_pct_{k}": float(c[f"change_{k}"].max()) for k in GAINS},
        }  # fmt: skip
    return out


def fixed_spread(
    sweep: dict[str, NDArray], plants: tuple[str, ...], rule: str, merit: Mapping[str, str]
) -> tuple[str, str, str, float, float] | None:
    """Where the fixed gains' outcome depends most on the noise draw.

    Parameters
    ----------
    sweep : dict of str to ndarray
        The flat per-run table.
    plants : tuple of str
    rule : str
        The rule whose fixed-gain runs are read (with every γ at 0 no rule adapts).
    merit : mapping
        Test → ``"sse"`` or ``"ise"``.

    Returns
    -------
    tuple or None
        ``(test, plant, column, min, max)`` of the test and plant whose fixed-gain figure
        of merit (column ``"sse_um"``, µm, or ``"ise_mm2s"``, mm²·s) has the largest
        max/min over the seeds (finite values; the first on a tie); None when none has a
        finite positive value.
    """
    best = None
    fixed = (sweep["rule"] == rule) & (sweep["gain"] == "none")
    for test, m in merit.items():
        col = _COLUMN[m]
        for plant in plants:
            v = np.asarray(
                sweep[col][fixed & (sweep["test"] == test) & (sweep["plant"] == plant)],
                dtype=float,
            )
            v = v[np.isfinite(v)]
            if v.size and v.min() > 0 and (best is None or v.max() / v.min() > best[0]):
                best = (v.max() / v.min(), (test, plant, col, float(v.min()), float(v.max())))
    return None if best is None else best[1]


def block_rows(
    blocks: Mapping[tuple[str, str, str], Mapping[str, Any]], names: tuple[str, ...]
) -> list[dict[str, Any]]:
    """Blocks as a record's rows: ``rule, test, plant``, ``gain`` (one line, when the block
    has it) and each of ``names`` (:func:`magcarrier.analysis.records.encode_rows`).

    Parameters
    ----------
    blocks : mapping of (rule, test, plant) to mapping
    names : tuple of str
        The arrays written.

    Returns
    -------
    list of dict
    """
    label = ("rule", "test", "plant")
    return [
        {**dict(zip(label, key, strict=True)),
         **({"gain": " ".join(b["gain"])} if "gain" in b else {}),
         **{k: records.encode_rows(b[k]) for k in names}}
        for key, b in blocks.items()
    ]  # fmt: skip


def read_block_rows(
    rows: Any, n_seeds: int, names: tuple[str, ...], what: str, record: str = "adaptation record"
) -> dict:
    """A record's rows (:func:`block_rows`) as (rule, test, plant) → arrays (G, S) (or (S,)
    without ``gain``).

    Parameters
    ----------
    rows : object
        The list read back from JSON.
    n_seeds : int
        S.
    names : tuple of str
        The arrays to read (``diverged`` and ``ok`` as bool, the rest as float).
    what : str
        The list's name in the record (named in errors).
    record : str
        The record's name in errors.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        On a malformed row or a wrong shape.
    """
    if not isinstance(rows, list):
        raise ValueError(f"{record} has no list {what!r}")
    out = {}
    for r in rows:
        try:
            key = (r["rule"], r["test"], r["plant"])
            d = {
                k: records.decode_rows(r[k], bool if k in ("diverged", "ok") else float)
                for k in names
            }
            gain = np.asarray(r["gain"].split()) if "gain" in r else None
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ValueError(f"{record}'s {what} has a malformed row: {err!r}") from err
        shape = (n_seeds,) if gain is None else (gain.size, n_seeds)
        for k, v in d.items():
            want = shape[:1] if k == "gamma" else shape
            if v.shape != want:
                raise ValueError(
                    f"{record}'s {what} {key} {k!r} has shape {v.shape}, expected {want}"
                )
        out[key] = d if gain is None else {"gain": gain, **d}
    return out


def read_sweep(
    record: Mapping[str, Any], n_seeds: int, want: set[tuple[str, str, str]], path: Any = None
) -> tuple[dict, dict]:
    """A saved sweep's ``blocks`` (:data:`~magcarrier.control.gain_sweep.RAW` with ``gain``
    and ``gamma``) and ``chosen_blocks`` (:data:`~magcarrier.control.gain_sweep.RAW_CHOSEN`).

    Parameters
    ----------
    record : mapping
        The record as read back from JSON (:func:`block_rows` lists).
    n_seeds : int
    want : set of (rule, test, plant)
        The blocks both lists must have.
    path : path, optional
        The file, named in errors.

    Returns
    -------
    raw, raw_chosen : dict of (rule, test, plant) to dict

    Raises
    ------
    ValueError
        On a malformed row, a wrong shape or a missing block.
    """
    raw = read_block_rows(record.get("blocks"), n_seeds, ("gamma", *RAW), "blocks")
    chosen = read_block_rows(record.get("chosen_blocks"), n_seeds, RAW_CHOSEN, "chosen_blocks")
    for name, got in (("blocks", raw), ("chosen_blocks", chosen)):
        if set(got) != want:
            raise ValueError(f"{path}: adaptation record's {name} miss {sorted(want - set(got))}")
    return raw, chosen


def check_rerun(
    again: Mapping[tuple[str, str, str], Mapping[str, NDArray]],
    stored: Mapping[tuple[str, str, str], Mapping[str, NDArray]],
    seed: int,
    path: Any,
    command: str,
) -> None:
    """Raise unless the first seed of each chosen set on the paper plant, run again, gives
    its stored SSE and ISE (to a relative 1e-9): a record the code no longer reproduces is
    stale.

    Parameters
    ----------
    again : mapping
        (rule, test, plant) → the re-run's ``sse`` and ``ise``, shape (1,).
    stored : mapping
        (rule, test, plant) → the record's, shape (S,).
    seed : int
        The seed re-run (named in the error).
    path : path
        The record's file (named in the error).
    command : str
        The command that regenerates the record.

    Raises
    ------
    ValueError
    """
    for key, c in again.items():
        if key[2] != "paper":
            # the full-model cells' outcome is bimodal over seeds, and a re-run can flip with
            # the compiled kernel's round-off (seed 0 of the wall/full cell: 7.54 µm in one
            # build, 12.48 µm in another); only the paper-plant cells certify the record
            continue
        for k in ("sse", "ise"):
            if not np.allclose(c[k], stored[key][k][:1], rtol=1e-9, atol=0, equal_nan=True):
                raise ValueError(
                    f"{path}: {key} {k} of seed {seed} re-run gives {c[k][0]!r}, the record "
                    f"{stored[key][k][0]!r}: regenerate with {command}"
                )
