"""The adaptation study's report section: rows, notes and figures of
:mod:`magcarrier.experiments.adaptation`.

:func:`section` states, per rule and adapted gain, the five boundaries over the seeds (the
paired failure excess is the study's boundary) and the chosen γ, the chosen sets' figures of
merit against the fixed gains, whether the shipped ``anpid_adapted_<rule>.json`` hold this
run's choice, and the paper's three-gain A-NPID: the γ and w the optimiser found, how far
each gain moves, where the set stands on Fig 8 and Fig 15 (with computed claims), and what
forcing a still gain to move costs over plant draws. :func:`figures` draws the failure
fractions, the figures of merit and the gains (:mod:`magcarrier.plotting.adaptation`). The
confidence level is read from :data:`magcarrier.experiments.adaptation.CONFIDENCE` at call
time, so the text always names the level the intervals were computed at.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.analysis.paper_anpid import (
    FORCED_NAMES,
    FORCED_PCT,
    PAPER_GAIN_FILE,
    STILL_PCT,
    PaperANPID,
)
from magcarrier.analysis.statistics import PairedDifference, failure_interval
from magcarrier.control.gains import load_gains
from magcarrier.control.tuning import NOMINAL_PLANT
from magcarrier.experiments import adaptation as study
from magcarrier.experiments.adaptation import (
    BOUNDARY_KINDS,
    GAIN_FILES,
    RULES,
    TESTS,
    Params,
    Result,
    fixed_spread,
)
from magcarrier.reporting.claims import judge
from magcarrier.reporting.labels import (
    Arm,
    draws_text,
    prior_name,
    prior_note,
    setup_label,
    where_text,
)
from magcarrier.reporting.numbers import span_text
from magcarrier.reporting.report import Row
from magcarrier.reporting.sections.ablation import interval_text
from magcarrier.reporting.sections.steady_state import ANPID_ATOL_UM
from magcarrier.reporting.sections.tracking_sim import ISE_RTOL
from magcarrier.resources import data_dir

__all__ = [
    "CELL_NAMES",
    "GAMMA_UNITS",
    "OTHER_PRIOR",
    "PAPER_REGENERATE",
    "REGENERATE",
    "RULE_LABELS",
    "RULE_TITLES",
    "TEST_LABELS",
    "TEST_PATHS",
    "figures",
    "gain_note",
    "section",
]

RULE_LABELS = {"mit": "paper's MIT rule", "normalized": "normalised MIT rule"}
"""Report wording of each rule of :data:`~magcarrier.experiments.adaptation.RULES`."""

RULE_TITLES = {"mit": "Paper's MIT rule", "normalized": "Normalised MIT rule"}
"""Heading of each rule's paragraph in the notes."""

GAMMA_UNITS = {"mit": "loop units per (m²·s)", "normalized": "loop units per s"}
"""Unit of γ of each rule, as the report prints it."""

REGENERATE = "`python -m magcarrier.cli.adapt --write-gains data/gains`"
"""The command that regenerates the shipped gain files, as the report quotes it."""

PAPER_REGENERATE = "`magcarrier tune --paper-anpid`"
"""The command that regenerates ``anpid_paper*.json``, as the report quotes it."""

TEST_LABELS = {"fig8": "Fig 8 path", "wall": "wall test"}
"""Report wording of each test of :data:`~magcarrier.experiments.adaptation.TESTS`."""

TEST_PATHS = {"wall": ("wall_goal", True), "fig8": ("paper", False)}
"""Each test's scene and meniscus, as :mod:`magcarrier.experiments.adaptation` runs them
(its speeds are :class:`~magcarrier.experiments.adaptation.Params`')."""

CELL_NAMES = {"mit": "A-NPID (MIT)", "normalized": "A-NPID (normalised)"}
"""The A-NPID of each rule in the labels (as the ablation names its cells)."""

OTHER_PRIOR = "adaptation prior"
"""The short name of the paired comparison's prior in the labels when it is not the default."""

_GAIN_LABELS = {"kp": "k_p", "ki": "k_i", "kd": "k_d"}
_GAMMA_GAIN = {"gamma1": "kp", "gamma2": "ki", "gamma3": "kd"}


def _level() -> str:
    """The confidence level as the report prints it, e.g. ``"95 %"``."""
    return f"{study.CONFIDENCE * 100:g} %"


def _where(p: Params, test: str) -> str:
    """The labels' place of ``test``: path, speed, meniscus."""
    scene, meniscus = TEST_PATHS[test]
    return where_text(scene, p.wall_speed if test == "wall" else p.fig8_speed, meniscus=meniscus)


def _seeded(plant: str, n: int) -> str:
    """The labels' plant: a plant variant of the sweep over ``n`` noise seeds."""
    what = f"{plant} model" if plant in ("paper", "full") else f"{plant} plant"
    return f"{what}, {n} noise seeds"


def _pct(lo: float, hi: float) -> str:
    """A failure fraction's interval as the report prints it."""
    return f"{_level()} CI {lo * 100:.0f}–{hi * 100:.0f} %"


def _sel(res: Result, rule: str, gname: str, gamma: float | None = None) -> NDArray:
    """Mask of the cells of ``rule`` and ``gname`` (at ``gamma`` if given)."""
    c = res.cells
    sel = (c["rule"] == rule) & (c["gain"] == gname)
    return sel if gamma is None else sel & (c["gamma"] == gamma)


def _at(res: Result, rule: str, gname: str, gamma: float, col: str = "n_failed") -> str:
    """Where cells fail at ``gamma`` (count column ``col``): how many cells, the worst one
    with its 95 % Wilson interval."""
    c = res.cells
    idx = np.flatnonzero(_sel(res, rule, gname, gamma))
    bad = idx[c[col][idx] > 0]
    n = int(c["n_seeds"][idx[0]])
    if bad.size == 0:
        hi = float(failure_interval(0, n, study.CONFIDENCE)[1])
        return f"0/{n} seeds fail in each of the {idx.size} test/plant cells ({_pct(0.0, hi)})"
    w = bad[np.argmax(c[col][bad])]
    k = int(c[col][w])
    lo, hi = (float(v) for v in failure_interval(k, n, study.CONFIDENCE))
    return (
        f"failures in {bad.size} of {idx.size} test/plant cells, most in {c['test'][w]}/{c['plant'][w]}: "
        f"{k}/{n} seeds ({_pct(lo, hi)})"
    )


def _below(res: Result, rule: str, gname: str, gamma: float) -> float | None:
    """The largest swept γ below ``gamma`` (None if ``gamma`` is the smallest)."""
    gs = np.asarray(res.params.gammas(rule))
    lower = gs[gs < gamma]
    return float(lower.max()) if lower.size else None


def _survives(res: Result, rule: str, gname: str) -> str:
    """Whether the single-seed boundary holds over the seeds, as a sentence."""
    b = {k: res.boundary[k][rule, gname] for k in BOUNDARY_KINDS}
    n, s0 = res.params.n_seeds, int(res.params.seed)
    every = (
        f"every seed fails from {b['all']:.3g}"
        if np.isfinite(b["all"])
        else "no swept γ fails on every seed"
    )
    if not np.isfinite(b["onset"]) and not np.isfinite(b["single"]):
        return f"no seed of {n} fails in the swept range, nor seed {s0} alone"
    if b["single"] == b["onset"] == b["all"]:
        return (
            f"the single-seed boundary (seed {s0}) survives: failures start and every one of the "
            f"{n} seeds fails at the same γ"
        )
    if b["single"] == b["onset"]:
        return (
            f"the single-seed boundary (seed {s0}) survives as the onset, but not every seed fails "
            f"there ({every})"
        )
    return (
        f"the single-seed boundary (seed {s0}: {_fmt_g(b['single'])}) does not survive: over {n} "
        f"seeds failures start at {_fmt_g(b['onset'])}, {every}"
    )


def _excess_at(res: Result, rule: str, gname: str, gamma: float, resolved: bool = True) -> str:
    """One cell at ``gamma``: with ``resolved``, the one with the largest resolved paired
    failure excess, else the one with the most paired failures. Its failures, its excess
    with the interval (and, unless ``resolved``, whether it is resolved), on how many seeds
    the fixed run was worse by the same margin, and how far the gain moved."""
    c = res.cells
    sel = _sel(res, rule, gname, gamma)
    idx = np.flatnonzero(sel & c["excess_resolved"].astype(bool) if resolved else sel)
    w = idx[np.argmax(c["excess"][idx] if resolved else c["n_failed_paired"][idx])]
    n, k, m = int(c["n_seeds"][w]), int(c["n_failed_paired"][w]), float(c["excess"][w])
    lo, hi = float(c["excess_lo"][w]), float(c["excess_hi"][w])
    ci = "on every seed" if lo == hi == m else f"{_level()} CI [{lo:+.2f}, {hi:+.2f}]"
    verdict = "" if resolved else (", resolved" if c["excess_resolved"][w] else ", not resolved")
    return (
        f"{c['test'][w]}/{c['plant'][w]}: {k}/{n} seeds fail where their fixed run does not count "
        f"as failed, excess {m:+.2f} of the seeds ({ci}{verdict}); on "
        f"{int(c['n_better_paired'][w])}/{n} the fixed run is worse by the same margin; the gain "
        f"moved by at most {c['change_pct_max'][w]:.2g} %"
    )


def _grid(res: Result, rule: str) -> str:
    """The swept range of ``rule`` and its step, as the report prints it."""
    g = np.asarray(res.params.gammas(rule))
    step = float(np.max(g[1:] / g[:-1])) if g.size > 1 else float("nan")
    return f"swept {g.min():.3g}–{g.max():.3g}, {g.size} values, neighbours ≤ {step:.3g}x apart"


def _worst_rel(res: Result, rule: str, gname: str, gamma: float) -> float:
    """The chosen γ's score: its worst seed relative to the fixed gains', over tests and plants."""
    if gamma == 0:
        return 1.0
    return float(res.cells["rel_worst"][_sel(res, rule, gname, gamma)].max())


def _fmt_g(g: float) -> str:
    """A boundary as the report prints it."""
    return "none in the swept range" if not np.isfinite(g) else f"{g:.3g}"


def _fixed_failing(res: Result) -> str:
    """Where the fixed gains themselves are not ok on some seed, as a sentence (empty when
    nowhere): there the paired criterion cannot see a γ's failure on those seeds."""
    c = res.cells
    sel = (c["gain"] == "none") & (c["rule"] == RULES[0]) & (c["n_fixed_failed"] > 0)
    if not sel.any():
        return ""
    where = ", ".join(
        f"{t}/{pl} {int(k)}/{int(n)}"
        for t, pl, k, n in zip(c["test"][sel], c["plant"][sel], c["n_fixed_failed"][sel],
                               c["n_seeds"][sel], strict=True)
    )  # fmt: skip
    return (
        "The fixed gains are themselves not ok (goal not reached, collided or stopped) on some "
        f"seeds of {where}: on such a seed a γ adds to the excess only when its run is worse than "
        "the fixed run by the margin, and takes from it when its run is ok. "
    )


def _fixed_spread(res: Result) -> str:
    """The widest spread over the seeds of the fixed gains' figure of merit, as a sentence
    (empty when no test and plant has one)."""
    spread = fixed_spread(res)
    if spread is None:
        return ""
    test, plant, col, lo, hi = spread
    what, unit = ("SSE", "µm") if col == "sse_um" else ("ISE", "mm²·s")
    return (
        f"The fixed gains' own outcome depends on the noise draw, most on {test}/{plant}: {what} "
        f"{lo:.3g}–{hi:.3g} {unit} over the {res.params.n_seeds} seeds (max/min {hi / lo:.3g})."
    )


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of the adaptation study.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Per rule and gain: the four boundaries (onset, every-seed and paired onset over
        the seeds, single seed) and the chosen γ; per rule and test: the chosen set's SSE / ISE
        (median over the seeds, 95 % interval) against the fixed gains (paper plant)
        and how far the gains moved (%).
    notes : str
        Markdown notes, every number formatted from ``res``.
    """
    p = res.params
    n = p.n_seeds
    rows: list[Row] = []
    for rule in RULES:
        swept = _grid(res, rule)
        for i, k in zip((1, 2, 3), ("k_p", "k_i", "k_d"), strict=True):
            g = f"gamma{i}"
            b = {kind: res.boundary[kind][rule, g] for kind in BOUNDARY_KINDS}

            def val(x: float) -> float | str:
                return x if np.isfinite(x) else "none in range"

            what = f"γ{i} ({k})"
            on = b["onset"]
            rows += [
                Row("Eq 26", f"{what} failure onset over {n} seeds, {RULE_LABELS[rule]}", "not given",
                    val(on), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} with the failure fraction's {_level()} Wilson lower bound > 0 (≥ 1 of {n} seeds "
                    f"fails) on any test/plant ({', '.join(p.plants)}); {swept}"
                    + (f"; there {_at(res, rule, g, on)}" if np.isfinite(on) else "")),
                Row("Eq 26", f"{what} every-seed failure, {RULE_LABELS[rule]}", "not given",
                    val(b["all"]), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} at which all {n} seeds fail on some test/plant; {swept}"),
                Row("Eq 26", f"{what} single-seed boundary (seed {p.seed}), {RULE_LABELS[rule]}", "not given",
                    val(b["single"]), GAMMA_UNITS[rule], _survives(res, rule, g)),
                Row("Eq 26", f"{what} paired failure onset over {n} seeds, {RULE_LABELS[rule]}", "not given",
                    val(b["paired"]), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} at which ≥ 1 seed fails against the fixed-gain run of its own seed "
                    "where that run does not count as failed"
                    + (f"; there {_excess_at(res, rule, g, b['paired'], resolved=False)}"
                       if np.isfinite(b["paired"]) else "")),
                Row("Eq 26", f"{what} boundary (paired failure excess over {n} seeds), {RULE_LABELS[rule]}",
                    "not given", val(b["excess"]), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} whose paired failure excess (γ run fails − its fixed run fails, "
                    f"mean over the {n} seeds, {_level()} bootstrap) is resolved above 0 on some test/plant"
                    + (f"; there {_excess_at(res, rule, g, b['excess'])}" if np.isfinite(b["excess"])
                       else "")),
                Row("Eq 26", f"{what} chosen, {RULE_LABELS[rule]}", "not given", res.chosen[rule][g],
                    GAMMA_UNITS[rule],
                    f"γ ≥ {p.margin:g}x below the onset minimising, over tests and plants, the worst seed's "
                    f"SSE (wall) / ISE (Fig 8) relative to the fixed gains' worst of the {n} seeds: "
                    f"{_worst_rel(res, rule, g, res.chosen[rule][g]):.3g}"),
            ]  # fmt: skip
    plant = "paper" if "paper" in p.plants else p.plants[0]
    for rule in RULES:
        for test, metric, unit in (("wall", "sse", "µm"), ("fig8", "ise", "mm²·s")):
            cm = res.chosen_metrics[rule, test, plant]
            col = {"sse": "sse_um", "ise": "ise_mm2s"}[metric]
            lo, hi = cm[col.replace("_", "_lo_", 1)], cm[col.replace("_", "_hi_", 1)]
            if not (np.isfinite(lo) and np.isfinite(hi)):
                ci = "n/a (too few seeds)"
            elif f"{lo:.3g}" == f"{hi:.3g}":
                # an interval of zero width (at the printed digits) says nothing of a spread
                ci = f"of zero width at 3 digits ({lo:.3g} {unit}: the seeds barely differ; no spread)"
            else:
                ci = f"[{span_text(lo, hi, 3, sep=', ')}] {unit}"
            arm = Arm(CELL_NAMES[rule], f"{GAIN_FILES[rule]}, this sweep's γ")
            rows.append(
                Row(
                    "Eq 26",
                    setup_label(
                        f"median {metric.upper()}",
                        arm,
                        _seeded(plant, cm["n_seeds"]),
                        _where(p, test),
                    ),
                    "—",
                    cm[col],
                    unit,
                    f"median over {cm['n_seeds']} seeds, {_level()} interval {ci}; fixed gains (all γ = 0) "
                    f"median {cm['fixed_' + col]:.3g} {unit}; fails on {cm['n_failed']}/{cm['n_seeds']} seeds; "
                    f"gains moved by at most k_p {cm['change_pct_kp']:.3g} %, k_i {cm['change_pct_ki']:.3g} %, "
                    f"k_d {cm['change_pct_kd']:.3g} %",
                )
            )
    rows += _shipped_rows(res)
    rows += _paper_rows(res.paper, p)
    notes = _notes(res, plant)
    return rows, notes + "\n\n" + _paper_notes(res.paper, p)


def _shipped_rows(res: Result) -> list[Row]:
    """Whether the shipped ``anpid_adapted_<rule>.json`` hold this run's chosen γ."""
    out = []
    for rule in RULES:
        path = data_dir("gains") / f"anpid_adapted_{rule}.json"
        chosen = " / ".join(f"{res.chosen[rule][g]:.3g}" for g in ("gamma1", "gamma2", "gamma3"))
        if not path.is_file():
            out.append(Row("Eq 26", f"shipped {path.name}", "—", "missing", "",
                           f"this run chose {chosen}; write it with {REGENERATE}"))  # fmt: skip
            continue
        _, g = load_gains(path)
        shipped = tuple(float(g.get(f"gamma{i}", 0.0)) for i in (1, 2, 3))
        same = np.allclose(shipped, [res.chosen[rule][f"gamma{i}"] for i in (1, 2, 3)], rtol=1e-9)
        out.append(
            Row(
                "Eq 26",
                f"shipped {path.name}: γ1 / γ2 / γ3",
                "—",
                " / ".join(f"{v:.3g}" for v in shipped),
                GAMMA_UNITS[rule],
                "equal to this run's choice"
                if same
                else f"differs from this run's choice ({chosen}){_margins(res, rule, shipped)}; "
                f"the ablation uses the shipped file; regenerate with {REGENERATE}",
            )
        )
    return out


def _margins(res: Result, rule: str, shipped: tuple[float, ...]) -> str:
    """How far below this run's onset each shipped γ that differs from the choice lies."""
    parts = []
    for i, v in enumerate(shipped, start=1):
        g = f"gamma{i}"
        on = res.boundary["onset"][rule, g]
        if v > 0 and v != res.chosen[rule][g] and np.isfinite(on):
            parts.append(
                f"shipped γ{i} = {v:.3g} is {on / v:.3g}x below this run's onset {on:.3g} "
                f"(the choice asks ≥ {res.params.margin:g}x)"
            )
    return ": " + "; ".join(parts) if parts else ""


def _notes(res: Result, plant: str) -> str:
    """The set-up paragraph and one paragraph per rule: where it fails, what it chose."""
    p = res.params
    n = p.n_seeds
    lines = [
        f"**Set-up.** Each γ_i swept alone from the hand gains (the other two at 0; "
        f"{RULE_LABELS['mit']}: {_grid(res, 'mit')}; {RULE_LABELS['normalized']}: "
        f"{_grid(res, 'normalized')}); paper model "
        f"{res.b_label}; wall test at {p.wall_speed * 1e6:.0f} µm/s with the meniscus, Fig 8 path at "
        f"{p.fig8_speed * 1e3:g} mm/s; plants: {', '.join(p.plants)}; every cell on {n} noise seeds "
        f"({p.seed}–{p.seed + n - 1}), the fixed gains on the same seeds. Sweep: {res.source}. "
        f"Against the worst seed, a run fails when its output becomes non-finite, its ISE exceeds "
        f"{p.fail_factor:g}x the fixed gains' worst ISE over the seeds, or (wall) its SSE exceeds "
        f"{p.fail_factor:g}x max(fixed gains' worst SSE, {p.sse_floor * 1e6:g} µm). **Paired**, a run "
        "fails when it is not ok (goal not reached, collided, stopped or diverged) or its ISE (wall: "
        f"also its SSE, floor {p.sse_floor * 1e6:g} µm) exceeds {p.fail_factor:g}x that of the fixed-gain "
        "run of its own seed; that fixed run counts as failed when it is not ok, unless the γ run is "
        "worse than it by the same margin. The **paired failure "
        "excess** of a cell is the mean over the seeds of (γ run fails) − (its fixed run fails), with "
        f"a {_level()} bootstrap interval; it is resolved when the interval lies above 0 (or every seed "
        "fails where its fixed run does not). Boundaries, each the smallest swept γ at which on some "
        f"test/plant: **onset** — the worst-seed failure fraction's {_level()} Wilson lower bound exceeds "
        f"0 (at least one seed fails); **every seed** — all {n} seeds fail; **single seed** — seed "
        f"{p.seed} fails paired (the one-draw boundary); **paired onset** — at least one seed fails "
        f"paired; **boundary** — the paired failure excess is resolved. {_fixed_failing(res)}"
        f"{_fixed_spread(res)} Chosen γ: among 0 and the swept values at "
        f"least {p.margin:g}x below the onset, the one minimising, over tests and plants, the worst "
        "seed's SSE (wall) / ISE (Fig 8) relative to the fixed gains' worst seed, 0 = fixed gains. "
        f"Figure `adaptation_failure.png`: failure fraction vs γ with its {_level()} Wilson interval per test "
        "and plant (lines: onset, every seed, the paired-excess boundary, the chosen γ).",
        "",
    ]
    for rule in RULES:
        parts = []
        for i in (1, 2, 3):
            g = f"gamma{i}"
            on = res.boundary["onset"][rule, g]
            if np.isfinite(on):
                s = f"γ{i}: failures start at {on:.3g} ({_at(res, rule, g, on)})"
                below = _below(res, rule, g, on)
                if below is not None:
                    s += f"; at {below:.3g} {_at(res, rule, g, below)}"
            else:
                top = max(p.gammas(rule))
                s = f"γ{i} does not fail up to {top:.3g} ({_at(res, rule, g, top)})"
            s += f"; {_survives(res, rule, g)}"
            pb = res.boundary["paired"][rule, g]
            if np.isfinite(pb) and pb < on:
                s += (
                    f"; paired, failures start already at {pb:.3g} "
                    f"({_excess_at(res, rule, g, pb, resolved=False)})"
                )
            ex = res.boundary["excess"][rule, g]
            s += (
                f"; the boundary (resolved paired failure excess) is {ex:.3g} ({_excess_at(res, rule, g, ex)})"
                if np.isfinite(ex)
                else "; no swept γ has a resolved paired failure excess"
            )
            parts.append(s)
        ch = res.chosen[rule]
        moved = []
        for test in TESTS:
            cm = res.chosen_metrics[rule, test, plant]
            moved.append(
                f"{test}: k_p {cm['change_pct_kp']:.2g} %, k_i {cm['change_pct_ki']:.2g} %, "
                f"k_d {cm['change_pct_kd']:.2g} %"
            )
        nd = [(k, v) for k, v in res.chosen_metrics.items() if k[0] == rule and v["failed"]]
        n_cases = len(p.plants) * len(TESTS)
        where = [f"{t}/{pl} on {v['n_failed']}/{n} seeds" for (_, t, pl), v in nd]
        lines.append(
            f"**{RULE_TITLES[rule]}** ({GAMMA_UNITS[rule]}). " + ". ".join(parts)
            + f". Chosen γ1, γ2, γ3 = {ch['gamma1']:.3g}, {ch['gamma2']:.3g}, {ch['gamma3']:.3g}; together, "
            f"on the {plant} plant, the gains move by at most ({'; '.join(moved)}) over {n} seeds. "
            + (f"The combined set fails in {len(nd)} of {n_cases} test/plant cases "
               f"({', '.join(where)})." if nd else
               f"The combined set fails on none of the {n} seeds in any of the {n_cases} test/plant cases.")
        )  # fmt: skip
        lines.append("")
    return "\n".join(lines).strip()


def _paired_text(d: PairedDifference, rel: PairedDifference) -> str:
    """A paired difference of the objective in words: its mean and interval, the same
    relative to the second set, and whether it is resolved."""
    if d.degenerate:
        return f"{interval_text(d)}: an interval of zero width, no claim made"
    word = "higher" if d.sign > 0 else "lower" if d.sign < 0 else "not resolved"
    return f"{word}: {interval_text(d, signed=True)} ({interval_text(rel, 3, 100.0, '%', signed=True)})"


def _median_range(x: NDArray, digits: int = 3) -> str:
    """Median and range over the seeds, as the report prints them."""
    x = np.asarray(x, dtype=float)
    return f"median {np.median(x):.{digits}g}, {x.min():.{digits}g}–{x.max():.{digits}g} over {x.size} seeds"


def _adapted(pa: PaperANPID, name: str = "paper") -> list[str]:
    """The gains of set ``name`` whose range reaches :data:`STILL_PCT` on every test (median
    over the seeds)."""
    return [
        k for k in _GAIN_LABELS
        if all(np.median(pa.motion[name][t][k]) >= STILL_PCT for t in pa.motion[name])
    ]  # fmt: skip


def _not_ok(pa: PaperANPID, *names: str) -> str:
    """On how many draws each set had a run that was not ok."""
    n = len(pa.draws)
    return "some run not ok (not reached, collided, stopped, diverged) on " + ", ".join(
        f"{int(pa.not_ok[m].sum())}/{n} draws ({m})" for m in names
    )


def _paper_arm(pa: PaperANPID, name: str) -> Arm:
    """Set ``name`` of :func:`~magcarrier.analysis.paper_anpid.evaluate` with its gain file
    (``"fixed"``: the hand gains with every γ = 0, the search's reference)."""
    gains = f"{GAIN_FILES['mit']}, every γ = 0" if name == "fixed" else pa.meta[name]["file"]
    return Arm(CELL_NAMES["mit"], gains)


def _paper_rows(pa: PaperANPID | None, p: Params) -> list[Row]:
    """The three-gain A-NPID's rows: its γ and w, how far each gain moves, Fig 8 and Fig 15,
    and the paired objective differences over the plant draws."""
    if pa is None:
        return [Row("§2.4", f"three-gain A-NPID ({PAPER_GAIN_FILE})", "—", "missing", "",
                    f"write it with {PAPER_REGENERATE}")]  # fmt: skip
    meta, gains = pa.meta["paper"], pa.sets["paper"]
    space = meta.get("space_log10", {})
    at = {h["name"]: h for h in meta.get("at_bound", [])}
    rows = []
    for name in ("gamma1", "gamma2", "gamma3", "w1", "w2", "w3"):
        lo, hi = space.get(name, (np.nan, np.nan))
        note = f"search bounds 1e{lo:g}–1e{hi:g} (log-uniform)"
        if name in at:
            h = at[name]
            note += (f"; at its {h['bound']} bound: the objective one point {h['cost']:.4g}, "
                     f"{h['cost_beyond']:.4g} two decades past the bound")  # fmt: skip
        unit = GAMMA_UNITS["mit"] if name.startswith("gamma") else "1/m"
        rows.append(Row("§2.4", f"{name} found by the optimiser, three-gain A-NPID", "not given",
                        float(gains[name]), unit, note))  # fmt: skip
    for test in pa.motion["paper"]:
        for k, label in _GAIN_LABELS.items():
            m = pa.motion["paper"][test][k]
            still = " (effectively fixed)" if np.max(m) < STILL_PCT else ""
            rows.append(Row("Eq 32–34", f"{label} range over the run, {TEST_LABELS[test]}, three-gain A-NPID",
                            "not given", float(np.median(m)), "% of its start",
                            f"{_median_range(m)}{still}"))  # fmt: skip
    n_adapted = len(_adapted(pa))
    rows.append(
        Row(
            "Eq 32–34",
            "gains the three-gain A-NPID adapts (range ≥ "
            f"{STILL_PCT:g} % on both tests, median over the seeds)",
            3,
            n_adapted,
            "gains",
            "the paper adapts k_p, k_i and k_d; ours adapts "
            + (", ".join(_GAIN_LABELS[k] for k in _adapted(pa)) or "none"),
            claim=judge(3, n_adapted, atol=0, evidence="model"),
        )
    )
    fig8 = pa.fig8_ise_axes
    three = _paper_arm(pa, "paper")
    seeded = _seeded("paper", pa.seeds.size)
    for j, axis in enumerate("xy"):
        ours = float(np.median(fig8["paper"][:, j]))
        pv = paper.FIG8_PAPER_ISE["C"][j]
        rows.append(Row("Fig 8C", setup_label(f"median ISE {axis}", three, seeded, _where(p, "fig8")),
                        pv, ours, "mm²·s",
                        f"{_median_range(fig8['paper'][:, j])}; fixed gains median "
                        f"{np.median(fig8['fixed'][:, j]):.3g}; the paper's Fig 8C gains were optimised "
                        "whole, ours start from the hand gains",
                        claim=judge(pv, ours, rtol=ISE_RTOL, evidence="model")))  # fmt: skip
    pv = paper.FIG15_PAPER_SSE_UM["anpid"]
    for v, sse in pa.fig15_sse["paper"].items():
        ours = float(np.median(sse))
        where = where_text(TEST_PATHS["wall"][0], v, meniscus=True)
        rows.append(Row("Fig 15", setup_label("median SSE", three, seeded, where), pv, ours, "µm",
                        f"{_median_range(sse)}; fixed gains median {np.median(pa.fig15_sse['fixed'][v]):.3g} µm; "
                        "meniscus on, paper model, 1 µm noise",
                        claim=judge(pv, ours, atol=ANPID_ATOL_UM, evidence="model")))  # fmt: skip
    plant = draws_text(prior_name(pa.prior, OTHER_PRIOR), len(pa.draws), p.seed)
    both = (f"{where_text(TEST_PATHS['fig8'][0], p.fig8_speed)} and "
            f"{where_text(TEST_PATHS['wall'][0], p.wall_speed)}")  # fmt: skip
    for (a, b), d in pa.compared.items():
        text = setup_label("paired tuning objective difference",
                           (_paper_arm(pa, a), _paper_arm(pa, b)), plant, both)  # fmt: skip
        rows.append(Row("§2.4", text, "not given", d.mean, "",
                        f"{_paired_text(d, pa.compared_rel[a, b])}; {_not_ok(pa, a, b)}"))  # fmt: skip
    for name in pa.missing:
        rows.append(Row("§2.4", f"{name} set", "—", "missing", "",
                        f"its gain is still in the optimum; write it with {PAPER_REGENERATE}"))  # fmt: skip
    return rows


def _paper_notes(pa: PaperANPID | None, p: Params) -> str:
    """The three-gain A-NPID paragraph: how it was found, how its gains move, what forcing
    costs, where it stands."""
    if pa is None:
        return f"**The paper's A-NPID.** `{PAPER_GAIN_FILE}` is missing; write it with {PAPER_REGENERATE}."
    meta = pa.meta["paper"]
    hits = meta.get("at_bound", [])
    bounds = (
        "no parameter ended within 0.1 decade of a bound"
        if not hits
        else "at a bound: " + ", ".join(
            f"{h['name']} ({h['bound']}; objective {h['cost']:.4g} there, {h['cost_beyond']:.4g} two "
            "decades past it)" for h in hits)
    )  # fmt: skip
    moves = "; ".join(
        f"{TEST_LABELS[t]}: " + ", ".join(
            f"{_GAIN_LABELS[k]} {np.median(m[k]):.3g} %" for k in _GAIN_LABELS)
        for t, m in pa.motion["paper"].items()
    )  # fmt: skip
    g = pa.sets["paper"]
    text = [
        f"**The paper's A-NPID (three MIT-rule gains, Eq 32–34).** §2.4 has the optimiser find γ1–γ3 "
        "and the Eq 24 weights w1–w3 while the adjustment mechanism estimates k_p, k_i, k_d; so our "
        "search frees exactly those six and holds the initial k_p, k_i, k_d (and t_f, T_m) at the hand "
        f"gains the sweep starts from (`{PAPER_GAIN_FILE}`, {meta.get('source', '')}; seed "
        f"{meta.get('seed')}, {meta.get('nfev')} evaluations over {meta.get('nit')} generations of "
        f"{meta.get('popsize')} x 6, {meta.get('wall_time_s')} s; regenerate with "
        f"`{meta.get('command')}`). Objective: {meta.get('objective')}; found "
        f"{meta.get('objective_value', float('nan')):.4g} (fixed gains: 1 per test before penalties). "
        f"Log-uniform bounds: {bounds}. Found: γ1 = {g['gamma1']:.3g}, γ2 = {g['gamma2']:.3g}, "
        f"γ3 = {g['gamma3']:.3g} {GAMMA_UNITS['mit']}; w1 = {g['w1']:.3g}, w2 = {g['w2']:.3g}, "
        f"w3 = {g['w3']:.3g} /m. Range of each gain over the run, % of its start (median over "
        f"{pa.seeds.size} seeds, nominal plant): {moves}. The paired comparisons below run on "
        f"{len(pa.draws)} plant draws (draw seed {p.seed}) from the "
        f"{prior_note(prior_name(pa.prior, OTHER_PRIOR), pa.prior)}; three noise seeds each."
    ]
    still = [gn for gn, v in pa.still.items() if v]
    if still:
        text.append(
            "The optimum leaves "
            + " and ".join(
                f"{_GAIN_LABELS[_GAMMA_GAIN[gn]]} (γ{gn[-1]} = {g[gn]:.3g})" for gn in still
            )
            + f" effectively fixed: its range stays below {STILL_PCT:g} % on every test and seed, "
            "so the set adapts "
            + (", ".join(_GAIN_LABELS[k] for k in _adapted(pa)) or "no gain")
            + " alone."
        )
    n = len(pa.draws)
    for gn, name in FORCED_NAMES.items():
        if name not in pa.sets:
            continue
        fm = "; ".join(
            f"{TEST_LABELS[t]} {np.median(m[_GAMMA_GAIN[gn]]):.3g} %"
            for t, m in pa.motion[name].items()
        )
        d, rel = pa.compared[name, "paper"], pa.compared_rel[name, "paper"]
        j0, j1 = meta.get("objective_value"), pa.meta[name].get("objective_value")
        nominal = (
            f"on the nominal plant it raises the objective from {j0:.4g} to {j1:.4g} "
            f"({(j1 / j0 - 1) * 100:+.3g} %); "
            if isinstance(j0, float) and isinstance(j1, float)
            else ""
        )
        text.append(
            f"Forcing {_GAIN_LABELS[_GAMMA_GAIN[gn]]} to move (the same search with its range ≥ "
            f"{FORCED_PCT:g} % on every test and seed, `{pa.meta[name]['file']}`: "
            f"γ{gn[-1]} = {pa.sets[name][gn]:.3g}, range {fm}): {nominal}over the {n} plant draws "
            f"the objective changes, paired: {_paired_text(d, rel)}; {_not_ok(pa, name, 'paper')}."
        )
    if pa.missing:
        text.append(
            f"Not computed for {', '.join(pa.missing)}: write the files with {PAPER_REGENERATE}."
        )
    d, rel = pa.compared["paper", "fixed"], pa.compared_rel["paper", "fixed"]
    d2, rel2 = pa.compared["paper", "k_i only"], pa.compared_rel["paper", "k_i only"]
    text.append(
        f"Over the same draws, the three-gain set against the fixed gains: {_paired_text(d, rel)}; "
        f"against the sweep's k_i-only set (`{pa.meta['k_i only']['file']}`): {_paired_text(d2, rel2)}; "
        f"{_not_ok(pa, 'paper', 'k_i only', 'fixed')}. {_by_latency(pa)}"
    )
    return " ".join(text)


def _by_latency(pa: PaperANPID) -> str:
    """How the three-gain set does on the draws of each latency (it was tuned at one frame)."""
    lat = np.array([d.latency_frames for d in pa.draws])
    parts = []
    for f in np.unique(lat):
        sel = lat == f
        j = pa.objective["paper"][sel]
        parts.append(
            f"{int(f)} frame{'s' if f != 1 else ''} ({int(sel.sum())} draws): objective median "
            f"{np.median(j):.3g} (k_i only {np.median(pa.objective['k_i only'][sel]):.3g}), some run "
            f"not ok on {int(pa.not_ok['paper'][sel].sum())}"
        )
    return (
        "By the draws' camera latency (the search ran at "
        f"{NOMINAL_PLANT.latency_frames} frame{'s' if NOMINAL_PLANT.latency_frames != 1 else ''}): "
        + "; ".join(parts)
        + "."
    )


def figures(res: Result) -> dict[str, Any]:
    """The failure fractions over the seeds, the figures of merit (median and 95 %
    interval: SSE on the wall test, ISE on the Fig 8 path) and the chosen sets' gain
    trajectories (first seed) (:mod:`magcarrier.plotting.adaptation`)."""
    from magcarrier.plotting import adaptation as pl

    level = study.CONFIDENCE
    b = res.boundary
    return {
        "adaptation_failure": pl.plot_adaptation_failure(
            res.cells, b["onset"], b["all"], res.chosen, res.params.n_seeds, level, b["excess"]
        ),
        "adaptation_sse": pl.plot_adaptation_map(
            res.cells,
            b["onset"],
            res.chosen,
            "wall",
            ("sse_med_um", "sse_lo_um", "sse_hi_um"),
            "SSE on the wall test (µm)",
            level,
        ),
        "adaptation_ise": pl.plot_adaptation_map(
            res.cells,
            b["onset"],
            res.chosen,
            "fig8",
            ("ise_med_mm2s", "ise_lo_mm2s", "ise_hi_mm2s"),
            "ISE on the Fig 8 path (mm²·s)",
            level,
        ),
        "adaptation_gains": pl.plot_adaptation_gains(
            {k: v for k, v in res.chosen_runs.items() if k[2] == "paper"}, res.scale
        ),
    }


def gain_note(rule: str, p: Params) -> str:
    """The ``note`` of a written ``anpid_adapted_<rule>.json``: how its γ were chosen.

    Parameters
    ----------
    rule : str
        One of :data:`~magcarrier.experiments.adaptation.RULES`.
    p : Params
        The study's parameters (margin, seeds, plants).

    Returns
    -------
    str
    """
    return (
        f"{GAIN_FILES[rule]}'s initial gains with the γ chosen by the adaptation study: γ at least "
        f"{p.margin:g}x below the failure onset (any of {p.n_seeds} seeds fails, against the fixed "
        "gains' worst seed) minimising, over the tests "
        f"{TESTS} and plants {p.plants}, the worst seed's SSE (wall) / ISE (fig8) relative to the "
        f"fixed gains' worst seed; regenerate with {REGENERATE}"
    )
