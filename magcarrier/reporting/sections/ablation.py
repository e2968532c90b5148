"""The ablation's report section: rows, notes and figures of :mod:`magcarrier.experiments.ablation`.

:func:`section` gives one row per test and cell (the test's main metric, mean over the
plant draws on which the cell did not fail, its interval and failure count in the note)
and notes that call a cell lower or higher than another only where the paired interval
over the draws excludes 0 (:class:`~magcarrier.experiments.ablation.Comparison`). No
interval of zero width is printed: a difference the same on every draw is said to be so.
The rows the paper makes a claim about (its PID and A-NPID at the wall) carry a computed
:class:`~magcarrier.reporting.claims.Claim`. :func:`figures` draws the paired differences
and the adaptive cells' gains (:mod:`magcarrier.plotting.ablation`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from magcarrier.analysis.draws import Comparison
from magcarrier.analysis.statistics import FAILURE_FACTOR, PairedDifference
from magcarrier.control.gain_sweep import RULES
from magcarrier.experiments.ablation import (
    CELLS,
    EQUIVALENT_PID,
    MAIN_METRIC,
    METRICS,
    PAIRS,
    TEST_SETUP,
    Result,
    failures_by_latency,
    share_cell,
)
from magcarrier.reporting.claims import judge
from magcarrier.reporting.labels import (
    RATIO,
    Arm,
    draws_text,
    gain_file,
    prior_name,
    prior_note,
    setup_label,
    where_text,
)
from magcarrier.reporting.numbers import distinct_digits
from magcarrier.reporting.report import Row

__all__ = [
    "CELL_PARTS",
    "ISOLATES",
    "OTHER_PRIOR",
    "PAPER_SSE_UM",
    "PAPER_TOLERANCE",
    "cell_label",
    "figures",
    "interval_text",
    "percent_text",
    "section",
    "verdict",
]

PAPER_SSE_UM = {"PID": 150.0, "A-NPID (MIT)": 4.0}
"""The paper's wall-test SSE (§3.2, Fig 15): the A-NPID "as small as 4 µm" at all speeds,
the PID "in the best case about 150 µm"."""

PAPER_TOLERANCE = 0.5
"""Relative tolerance of the wall-test claims: the paper gives its SSE in words ("about",
"as small as"), read off Fig 15, so agreement within ±50 % counts as reproduced."""

ISOLATES = {
    ("NPID", "PID"): "the τ terms alone",
    ("NPID", EQUIVALENT_PID): "the τ terms against a PID with the gain they add at the median |e|",
    ("A-PID (MIT)", "PID"): "the paper's MIT adaptation alone",
    ("A-NPID (MIT)", "PID"): "the paper's A-NPID against its PID",
    ("A-NPID (MIT)", "A-PID (MIT)"): "the τ terms on top of the MIT adaptation",
    ("A-NPID (MIT)", "NPID"): "the MIT adaptation on top of the τ terms",
    ("A-PID (normalised)", "PID"): "the normalised adaptation alone",
    ("A-NPID (normalised)", "PID"): "the normalised A-NPID against the PID",
    (
        "A-NPID (normalised)",
        "A-PID (normalised)",
    ): "the τ terms on top of the normalised adaptation",
    ("A-NPID (normalised)", "NPID"): "the normalised adaptation on top of the τ terms",
}
"""What each compared pair of :data:`~magcarrier.experiments.ablation.PAIRS` isolates."""

CELL_PARTS = {
    "PID": (False, None),
    "NPID": (True, None),
    "A-PID (MIT)": (False, RULES[0]),
    "A-NPID (MIT)": (True, RULES[0]),
    "A-PID (normalised)": (False, RULES[1]),
    "A-NPID (normalised)": (True, RULES[1]),
}
"""Cell of :data:`~magcarrier.experiments.ablation.CELLS` → (has the Eq 24 τ terms, its
adaptation rule or None): what its gain set holds beside the initial gains."""

OTHER_PRIOR = "ablation prior"
"""The short name of the study's prior in the labels when it is not the default."""


def interval_text(
    d: PairedDifference,
    digits: int = 3,
    scale: float = 1.0,
    unit: str = "",
    *,
    signed: bool = False,
) -> str:
    """``"mean [lo, hi] unit"``, never an interval of zero width.

    The digits grow until the bounds print apart; a degenerate difference (every draw the
    same) prints as ``"mean unit, the same on every draw"``; fewer than two values print
    the mean alone.

    Parameters
    ----------
    d : PairedDifference
        A mean with its interval (e.g. a cell's :class:`~magcarrier.experiments.ablation.CellSummary`'s).
    digits : int
        Significant digits at least.
    scale : float
        Multiplies every value (100 for percent).
    unit : str
        Appended after the numbers (with a space).
    signed : bool
        Print the sign of every number (a difference).

    Returns
    -------
    str
    """
    u = f" {unit}" if unit else ""
    sg = "+" if signed else ""
    m, lo, hi = (scale * v for v in (d.mean, d.lo, d.hi))
    if not np.isfinite(m):
        return "—"
    if d.degenerate:
        return f"{m:{sg}.{digits}g}{u}, the same on every draw"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{m:{sg}.{digits}g}{u} (one draw: no interval)"
    k = distinct_digits([lo, hi], digits)
    return f"{m:{sg}.{k}g} [{lo:{sg}.{k}g}, {hi:{sg}.{k}g}]{u}"


def percent_text(d: PairedDifference, digits: int = 3) -> str:
    """A relative difference (a fraction) in signed percent: :func:`interval_text`.

    Parameters
    ----------
    d : PairedDifference
    digits : int
        Significant digits at least.

    Returns
    -------
    str
        E.g. ``"-46.7 [-49.4, -43.9] %"``.
    """
    return interval_text(d, digits, 100.0, "%", signed=True)


def verdict(c: Comparison, *, one_plant: bool = False) -> str:
    """What a paired comparison supports, in words: lower / higher only when resolved.

    Parameters
    ----------
    c : Comparison
    one_plant : bool
        The draws are one plant (a prior without spread, :attr:`PlantPrior.varies`): the
        draws are then called noise seeds on that plant, not plant draws.

    Returns
    -------
    str
        E.g. ``"lower: -46.7 [-49.4, -43.9] % over 30 draws"``, ``"not resolved at 11
        draws: …"``, ``"+50 %, the same on every draw (30 draws): an interval of zero width,
        no claim made"``, or, when no draw had both running, who failed where.
    """
    d, n = c.diff, c.n_draws
    over = "noise seeds on one plant (the prior has no spread)" if one_plant else "draws"
    fails = (
        f"; failed: {c.a} on {c.failed_a}/{n} draws, {c.b} on {c.failed_b}/{n}"
        if c.failed_a or c.failed_b
        else ""
    )
    if d.n == 0:
        return f"no draw on which neither failed ({c.a} failed on {c.failed_a}/{n}, {c.b} on {c.failed_b}/{n})"
    if d.degenerate:
        return f"{percent_text(d)} ({d.n} draws): an interval of zero width, no claim made{fails}"
    if not (np.isfinite(d.lo) and np.isfinite(d.hi)):
        return f"{d.mean * 100:+.3g} % on the one draw on which neither failed: no interval{fails}"
    rng = percent_text(d)
    if d.resolved:
        return f"{'lower' if d.sign < 0 else 'higher'}: {rng} over {d.n} {over}{fails}"
    return f"not resolved at {d.n} {over}: {rng}{fails}"


def _test_name(test: str) -> str:
    return "wall test" if test == "wall" else f"Fig 8 test {test}"


def figures(res: Result) -> dict[str, Any]:
    """Each cell's paired difference from the PID per test, and the adaptive cells' gains."""
    from magcarrier.plotting import ablation as pl

    tests = list(res.tau)
    cells = [c for c in CELLS if c != "PID"]
    n = res.params.n_draws
    return {
        "ablation_paired": pl.plot_ablation_paired(
            {(t, c): res.comparisons[t, c, "PID"].diff for t in tests for c in cells},
            {(t, c): (int(res.failed[t, c].sum()), n) for t in tests for c in cells},
            tests,
            cells,
            {t: f"{_test_name(t)}: {MAIN_METRIC[t].split('_')[0].upper()}" for t in tests},
        ),
        "ablation_gains": pl.plot_ablation_gains(res.traces),
    }


def _cell_note(res: Result, test: str, cell: str, metric: str) -> str:
    s = res.summaries[test, cell, metric]
    n = s.n_draws
    fail = f"failed on {s.failed}/{n} draws (95 % Wilson {s.failed_lo:.0%}–{s.failed_hi:.0%})"
    if s.mean.n == 0:
        return fail
    over = f"mean over the {s.mean.n} non-failed draws" if s.failed else f"mean over the {n} draws"
    return f"{over}, 95 % CI {interval_text(s.mean)}; {fail}"


def _plant(res: Result) -> str:
    """The labels' plant: the prior's short name and the number of draws."""
    p = res.params
    return draws_text(prior_name(p.prior, OTHER_PRIOR), p.n_draws, p.draw_seed)


def _where(res: Result, test: str) -> str:
    """The labels' place of ``test``: path, speed, meniscus."""
    scene, speed, _, meniscus = TEST_SETUP[test]
    return where_text(scene, res.params.wall_speed if speed is None else speed, meniscus=meniscus)


def _arm(res: Result, test: str, cell: str) -> Arm:
    """``cell`` on ``test`` with its gain set: the initial gains' file, the τ share, the γ file."""
    tau, rule = CELL_PARTS[cell]
    parts = [gain_file(TEST_SETUP[test][2], "pid")]
    if tau:
        parts.append(f"τ share {res.params.tau_share:g}")
    if rule is not None:
        parts.append(f"γ of {res.gamma[rule]['file']}")
    return Arm(cell, ", ".join(parts))


def cell_label(res: Result, test: str, cell: str, metric: str) -> str:
    """The label of ``cell``'s mean ``metric`` on ``test`` (:func:`~magcarrier.reporting.labels.setup_label`).

    Parameters
    ----------
    res : Result
    test : str
        One of the result's tests.
    cell : str
        One of :data:`~magcarrier.experiments.ablation.CELLS`.
    metric : str
        One of :data:`~magcarrier.experiments.ablation.METRICS`.

    Returns
    -------
    str
        E.g. ``"mean ISE, A-NPID (MIT) [linear part of anpid_hand.json, τ share 0.5, γ of
        anpid_adapted_mit.json]; default prior, 30 draws; paper path at 1000 µm/s, no
        meniscus"``.
    """
    what = f"mean {metric.split('_')[0].upper()}"
    return setup_label(what, _arm(res, test, cell), _plant(res), _where(res, test))


def _wall_claims(res: Result) -> list[Row]:
    """The paper's wall-test numbers against ours: the PID, the A-NPID, and their ratio."""
    rows = []
    for cell, paper in PAPER_SSE_UM.items():
        s = res.summaries["wall", cell, "sse_um"]
        ours: float | str = s.mean.mean if s.mean.n else "failed on every draw"
        said = "as small as 4 µm" if cell != "PID" else "about 150 µm in the best case"
        rows.append(
            Row(
                "§3.2",
                cell_label(res, "wall", cell, "sse_um"),
                paper,
                ours,
                "µm",
                f"paper: {said}; {_cell_note(res, 'wall', cell, 'sse_um')}",
                claim=judge(paper, ours, rtol=PAPER_TOLERANCE, evidence="model"),
            )
        )
    c = res.comparisons["wall", "A-NPID (MIT)", "PID"]
    ratio: float | str = 1.0 + c.diff.mean if c.diff.n else "no draw on which neither failed"
    paper = PAPER_SSE_UM["A-NPID (MIT)"] / PAPER_SSE_UM["PID"]
    arms = (_arm(res, "wall", "A-NPID (MIT)"), _arm(res, "wall", "PID"))
    rows.append(
        Row(
            "§3.2",
            setup_label("mean SSE ratio", arms, _plant(res), _where(res, "wall"), op=RATIO),
            paper,
            ratio,
            "",
            "paper: 4 / 150; paired over the draws on which neither failed: A-NPID (MIT) vs "
            f"PID {verdict(c, one_plant=not res.params.prior.varies)}",
            claim=judge(paper, ratio, rtol=PAPER_TOLERANCE, evidence="model"),
        )
    )
    return rows


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows (per test and cell, main metric over the plant draws) and generated notes.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Per test and cell, the mean over the non-failed draws (interval and failures in
        the note); on the wall test the PID and A-NPID (MIT) rows and their ratio carry
        the claim against the paper's value.
    notes : str
        Set-up, statistics, Eq 24 scaling, and per test the paired comparisons, the NPID
        share sweep, the failures by latency and (tracking tests) reaching and collisions;
        every number formatted from ``res``.
    """
    rows: list[Row] = []
    for test in res.tau:
        met = MAIN_METRIC[test]
        for cell in CELLS:
            if test == "wall" and cell in PAPER_SSE_UM:
                continue
            s = res.summaries[test, cell, met]
            rows.append(
                Row(
                    "§3.2" if test == "wall" else f"Fig 8{test}",
                    cell_label(res, test, cell, met),
                    "—",
                    s.mean.mean if s.mean.n else "failed on every draw",
                    METRICS[met],
                    _cell_note(res, test, cell, met),
                )
            )
        if test == "wall":
            rows.extend(_wall_claims(res))
    return rows, _notes(res)


def _tracking_reason(res: Result) -> str:
    """Why reaching and collisions are not failures on the tracking tests, from the PID's runs."""
    tracking = [t for t in res.tau if t not in res.params.goal_tests]
    if not tracking:
        return ""
    n = res.params.n_draws
    counts = ", ".join(
        f"test {t} {res.summaries[t, 'PID', 'sse_um'].reached}/{n} and "
        f"{res.summaries[t, 'PID', 'sse_um'].collided}/{n}"
        for t in tracking
    )
    return (
        " On Fig 8's tracking tests, measured by the ISE along the path, reaching the goal and "
        "collisions are counted beside, not as failures: there the PID, the reference of every "
        f"comparison, reaches the goal and touches an obstacle on {counts} draws."
    )


def _setup_notes(res: Result) -> list[str]:
    p = res.params
    g = res.gamma
    goal = ", ".join(_test_name(t) for t in p.goal_tests if t in res.tau) or "no test"
    return [
        f"**Set-up.** Paper model ({res.b_label}), {p.n_draws} plant draws (seed {p.draw_seed}) from the "
        f"{prior_note(prior_name(p.prior, OTHER_PRIOR), p.prior)}; draw j has noise seed j ({p.noise_std * 1e6:g} µm measurement noise and "
        f"Brownian motion). Every cell runs on the same draws; the controllers know only the nominal model. "
        f"Wall test at {p.wall_speed * 1e6:.0f} µm/s. Adaptation: paper's MIT rule γ = {g['mit']['gamma1']:.3g} / "
        f"{g['mit']['gamma2']:.3g} / {g['mit']['gamma3']:.3g}, normalised γ = {g['normalized']['gamma1']:.3g} / "
        f"{g['normalized']['gamma2']:.3g} / {g['normalized']['gamma3']:.3g} (k_p / k_i / k_d; from "
        f"`{g['mit']['file']}`, `{g['normalized']['file']}`). A row's label names the cell's gain set in "
        "brackets: the linear part of the initial gains' file, the τ share of its Eq 24 terms (below) and the "
        f"file of its γ; then the plant and the path. Numbers: {res.source}.",
        "",
        "**Statistics.** A cell's value is its mean over the draws on which it did not fail, with a 95 % BCa "
        f"bootstrap interval ({p.n_resamples} resamples). A run fails when it is stopped (left the reservoir, ran "
        f"away, non-finite output), when its ISE or SSE exceeds {FAILURE_FACTOR:g}× the PID's on the same draw, "
        f"and, on the {goal}, when it does not reach the goal within 50 µm or touches an edge; failure fractions "
        f"carry 95 % Wilson intervals.{_tracking_reason(res)} Two cells are compared by the mean per-draw relative difference "
        "(a − b)/b over the draws on which neither failed (95 % BCa bootstrap); a cell is called lower or "
        "higher only when that interval excludes 0, and a difference the same on every draw is said to be "
        "so, not taken as evidence.",
        "",
        f"**Eq 24 scaling** (from the PID on the nominal plant, over the draws' noise seeds). w_i = {p.tau_arg:g}/e95 "
        f"and v_i = {p.tau_share:g}·k_i/cosh({p.tau_arg:g}), e95 = the 95th percentile of |e|: "
        + "; ".join(
            f"test {t}: e95 = {d['e95_um']:.3g} µm (median |e| {d['median_um']:.3g} µm), w = {d['w_per_m']:.3g} /m; "
            f"τ adds {d['share_at_0']:.0%} of each gain at e = 0, {d['share_at_median']:.0%} at the median |e|, "
            f"{d['share_at_e95']:.0%} at e95"
            for t, d in res.tau.items()
        ) + ".",
        "",
    ]  # fmt: skip


def _test_lines(res: Result, test: str) -> list[str]:
    """The comparisons, share sweep, failures and (tracking tests) reaching of one test."""
    p = res.params
    met = MAIN_METRIC[test]
    one = not p.prior.varies
    lines = [
        f"- {ISOLATES[a, b]}: {a} vs {b}: {verdict(res.comparisons[test, a, b], one_plant=one)}"
        for a, b in PAIRS
    ]
    sweep = "; ".join(
        f"share {s:g}: {verdict(res.comparisons[test, share_cell(s), 'PID'], one_plant=one)}"
        for s in p.tau_shares
    )
    lines.append(f"- NPID at other τ shares, against the PID: {sweep}")
    cells = [*CELLS, EQUIVALENT_PID]
    failing = [c for c in cells if res.failed[test, c].any()]
    if failing:
        parts = []
        for c in failing:
            by = failures_by_latency(res, test, c)
            lat = ", ".join(
                f"{v} frame{'s' if v != 1 else ''}: {k}/{m}" for v, (k, m) in by.items()
            )
            parts.append(f"{c} {int(res.failed[test, c].sum())}/{p.n_draws} ({lat})")
        lines.append("- Failed draws, by latency: " + "; ".join(parts))
    if test not in p.goal_tests:
        reach = "; ".join(
            f"{c}: reached {res.summaries[test, c, met].reached}, touched "
            f"{res.summaries[test, c, met].collided}"
            for c in cells
        )
        lines.append(
            f"- Of {p.n_draws} draws, reached the goal within 50 µm and touched an obstacle "
            f"(counted, not failures, on this tracking test): {reach}"
        )
    return lines


def _notes(res: Result) -> str:
    """Set-up, statistics, Eq 24 scaling, and per test its paired comparisons."""
    out = _setup_notes(res)
    for test in res.tau:
        met = MAIN_METRIC[test]
        head = (
            f"**{_test_name(test)}** ({met.split('_')[0].upper()}, per-draw relative difference):"
        )
        out.append(head + "\n" + "\n".join(_test_lines(res, test)))
        out.append("")
    return "\n".join(out).strip()
