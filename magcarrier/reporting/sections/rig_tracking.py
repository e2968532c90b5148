"""Report section of Fig 13: the rig runs' rows, notes and figures.

Presents :class:`magcarrier.experiments.rig_tracking.Result`: what the runs are evidence
of (a simulated-rig run is never hardware); per run, the ISE beside the paper's, the start
transient, the fitted first-order lag and the loop's timing; per group of runs, the
ISE's trend with the speed and its closed-loop rate beside the rate the paper's ISEs
imply; the paper's own trend; and the counterfactual loops of
:mod:`magcarrier.experiments.fig13_mechanism` (square-law against linear actuation on the
same path), with what their exponents and the paper's do and do not support. Every
sentence is built from the numbers, so a dataset never seen before gets its own text.
Also the one-run figure of ``magcarrier rig replay --plot`` (:func:`replay_figure`).

Every row that compares with the paper carries its claim
(:mod:`magcarrier.reporting.claims`), its evidence read from the run's ``meta.json``
(:func:`~magcarrier.reporting.claims.evidence_of`) and, for a run whose gains' provenance
says they were chosen to match the paper
(:func:`~magcarrier.rig.run.run_info.fitted_to_paper`), what was fitted. The
tolerances come from the paper's numbers and the counterfactual, not from a free choice:

* **ISE of one run and axis**: the paper's own run-to-run scatter about its power-law
  trend (:attr:`~magcarrier.experiments.fig13_mechanism.PaperTrend.scatter`): a single run
  of ours is not asked to agree with one of the paper's more closely than the paper's
  runs agree with their own trend;
* **closed-loop rate**: the spread of the rates the paper's ISEs imply on our references
  (over its runs and axes);
* **speed exponent of the ISE**: half the gap between the total-ISE exponents the two
  actuation laws predict, the resolution that tells them apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from magcarrier.analysis.lag import speed_exponent
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.experiments.fig13_mechanism import PaperTrend, paper_trend
from magcarrier.experiments.rig_tracking import (
    Result,
    RunAnalysis,
    dataset_scene,
    gain_motion_pct,
    run_metrics,
)
from magcarrier.reporting.claims import Claim, evidence_of, judge
from magcarrier.reporting.numbers import span_text
from magcarrier.reporting.report import Row
from magcarrier.reporting.sections.planning import condition_claim
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from magcarrier.experiments.fig13_mechanism import Result as Mechanism

__all__ = [
    "GROUP_LABELS",
    "STATIC_GAINS_PERCENT",
    "figures",
    "gain_sentence",
    "replay_figure",
    "section",
]

GROUP_LABELS = {
    "paper-anpid": "rig-like loop (A-NPID, data/gains/rig.json)",
    "paperlike-pid": "paper-like loop (P, data/gains/rig_paperlike.json)",
}
"""Report wording of the shipped run groups (others are named by their run-name stem)."""

_LETTERS = "DEFGHIJKLMNOPQRSTUVWXYZ"
"""Panel letters of a group's runs in the rows' first column, from the paper's Fig 13D."""

_LOOP_WORDS = {
    ("square", "total"): "square-law total",
    ("square", "fixed"): "square-law fixed-duration",
    ("linear", "total"): "linear total",
    ("linear", "fixed"): "linear fixed-duration",
}
"""Short names of the counterfactual exponents (loop, measure)."""


def _g(x: float, fmt: str = ".2g") -> str:
    """``x`` in ``fmt``, but whole numbers from 100 up (no ``1e+02``)."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:{fmt}}"


def _fmt_range(vals: Sequence[float], fmt: str = ".2g", unit: str = "") -> str:
    """``"a–b unit"`` of the finite ``vals`` (one number when both ends read the same)."""
    v = [x for x in vals if np.isfinite(x)]
    if not v:
        return "n/a"
    a, b = _g(min(v), fmt), _g(max(v), fmt)
    return (a if a == b else f"{a}–{b}") + (f" {unit}" if unit else "")


def _trend_words(n: float) -> str:
    """The direction of ``values ∝ v^n`` in words (|n| < 0.25 reads as flat)."""
    if abs(n) < 0.25:
        return "about the same at every speed"
    return "rising with the speed" if n > 0 else "falling with the speed"


def _interval(lo: float, hi: float) -> str:
    """``"lo to hi"`` with enough decimals (at least 3) that the two ends differ."""
    width = hi - lo
    dec = (
        3 if not (np.isfinite(width) and width > 0) else max(3, 1 - int(np.floor(np.log10(width))))
    )
    return f"{lo:.{dec}f} to {hi:.{dec}f}"


def _label(group: str) -> str:
    """The report's name of a run group (:data:`GROUP_LABELS`, else its run-name stem)."""
    return GROUP_LABELS.get(group, f"runs '{group}'")


def _marker(r: RunAnalysis) -> str:
    """``" [state]"`` after an incomplete run's quantities."""
    return "" if r.complete else f" [{r.state}]"


def _evidence(r: RunAnalysis) -> str:
    """What a run is evidence of, from its ``meta.json`` record of the rig."""
    return evidence_of({"rig": r.rig})


def _claim(r: RunAnalysis, paper_value: float, ours: float, **tol: float) -> Claim:
    """One run's number against the paper's: :func:`judge` with the run's evidence and
    what was fitted for it; an incomplete run is not comparable."""
    if not r.complete:
        return Claim("not reproduced", _evidence(r), f"run {r.state} ({r.outcome}): not comparable")
    return judge(paper_value, ours, fitted=r.fitted, evidence=_evidence(r), **tol)


def _run_rows(r: RunAnalysis, tag: str, band: float, ise_rtol: float) -> list[Row]:
    """The report rows of one run (:func:`section`), ``band`` the transient's factor,
    ``ise_rtol`` the ISE rows' tolerance."""
    m = _marker(r)
    v = f"{r.speed_um} µm/s, {r.group}{m}"
    state = "" if r.complete else f"Run {r.state} ({r.outcome}): not comparable. "
    ise_mm = r.ise * M2_TO_MM2
    imp = r.implied_tau
    imp_txt = (
        f"; the paper's ISE on this run's reference implies τ = {imp[0]:.2g} s (x) / {imp[1]:.2g} s (y)"
        if imp is not None and all(np.isfinite(imp))
        else ""
    )
    reached = r.outcome == "reached" and not r.collided
    ise_rows = []
    for k, axis in enumerate("xy"):
        pv = r.paper_ise[k] if r.paper_ise else None
        claim = None if pv is None else _claim(r, pv, float(ise_mm[k]), rtol=ise_rtol)
        note = (
            f"{state}Run {r.name}; measured (tracker) position vs reference over the whole run."
            if axis == "x"
            else state + "As above."
        )
        ise_rows.append(Row(tag, f"ISE {axis}, {v}", pv, float(ise_mm[k]), "mm²·s", note, claim))
    reach_claim = (
        Claim("not reproduced", _evidence(r), f"run {r.state} ({r.outcome}): not comparable")
        if not r.complete
        else condition_claim(
            reached,
            f"the paper's runs reach the goal without collision; ours: {r.outcome}, collided={r.collided}",
            _evidence(r),
        )
    )
    rows = [
        *ise_rows,
        Row(tag, f"start transient, {v}", None, r.transient, "s",
            f"{state}While the error at the start exceeds {band:g}x its late median (definition in the notes); it holds {r.ise_start_share * 100:.0f} % of the ISE."),
        Row(tag, f"ISE x + y after the start transient, {v}", None, float(np.sum(r.ise_after) * M2_TO_MM2), "mm²·s", state),
        Row(tag, f"RMS tracking error after the start transient, {v}", None, r.rms_after * M_TO_UM, "µm", state + "The paper gives no number."),
        Row(tag, f"first-order-lag τ, {v}", None, r.lag.tau, "s",
            f"{state}τ·dp/dt = r − p fitted to the measured position after the start transient (95 % interval {span_text(*r.lag.tau_ci)} s); "
            f"it explains {max(r.lag.explained, 0.0) * 100:.0f} % of the tracking error's energy (residual {r.lag.resid_rms * M_TO_UM:.2g} µm RMS){imp_txt}."),
        Row(tag, f"steady-state error, {v}", None, r.sse * M_TO_UM, "µm",
            state + "Mean distance to the goal over the last 1 s of the run. The paper gives none for its Fig 13 runs "
            "(its ≈ 4 µm for A-NPID is Fig 15's, a simulation at the wall)."),
        Row(tag, f"reached without collision, {v}", "yes",
            "yes" if reached else f"{r.outcome}, collided={r.collided}", "",
            state + "Collision: the measured centre closer than the particle radius to an obstacle or edge.", reach_claim),
        Row(tag, f"loop latency p99, {v}", None, None if r.latency_p99 is None else r.latency_p99 * 1e3, "ms",
            f"{state}Frame arrival to SET acknowledged; {r.dropped_frames} dropped frames of {r.frames}."
            + ("" if r.paced else " A lockstep run (each frame made when the loop asked for it, not paced in real time): "
               "the time to process a frame on a busy machine, not a real-time latency; that is "
               "measured in `make bench`.")),
    ]  # fmt: skip
    return rows


STATIC_GAINS_PERCENT = 5.0
"""Below this largest gain motion (% of its start) a run's adaptive controller is called
static: it acts as the fixed-gain controller it starts as."""


def gain_sentence(runs: Sequence[RunAnalysis]) -> str:
    """How far the recorded gains moved from their start over ``runs`` (% range per gain,
    :func:`~magcarrier.experiments.rig_tracking.gain_motion_pct`), and, when none moved by
    :data:`STATIC_GAINS_PERCENT`, that the adaptive controller acts as its fixed start.

    Parameters
    ----------
    runs : sequence of RunAnalysis
        Complete runs of one group (anything with ``gains``, ``controller``, ``rms_after``).

    Returns
    -------
    str
        A clause without its final full stop; empty when no gain moved.
    """
    motion = gain_motion_pct(runs)
    parts = [f"{g} {lo:+.2g} to {hi:+.2g} %" for g, (lo, hi) in motion.items()]
    widest = max((max(abs(lo), abs(hi)) for lo, hi in motion.values()), default=0.0)
    if not parts:
        return ""
    kinds = "/".join(sorted({r.controller for r in runs}))
    text = (
        f"The {kinds} gains move from their start by " + ", ".join(parts) + " (`fig13_gains.png`)"
    )
    if widest < STATIC_GAINS_PERCENT:
        rms = max(r.rms_after for r in runs) * M_TO_UM
        text += (
            f"; with every gain within {widest:.2g} % of its start this controller acts as the fixed-gain "
            f"PI it starts as: its error after the start transient (at most {rms:.2g} µm RMS) leaves the "
            "MIT rule, whose updates are proportional to the error, almost nothing to adapt to; the gains "
            "move where the error is larger (adaptation study, `fig15b`)"
        )
    return text


# -- the numbers the notes and the group rows share -------------------------------------------


def _complete_groups(res: Result) -> dict[str, list[RunAnalysis]]:
    """The groups' complete runs (groups without one left out)."""
    return {
        g: [r for r in rs if r.complete]
        for g, rs in res.groups().items()
        if any(r.complete for r in rs)
    }


def _paper_rates(res: Result) -> tuple[float, float, float, float] | None:
    """The closed-loop rates ``1/τ`` the paper's ISEs imply on the complete runs'
    references: ``(geometric mean, lowest, highest, tolerance)``, 1/s, the tolerance the
    largest relative distance of one of them from the mean; None without such a run."""
    taus = [x for r in res.runs if r.complete and r.implied_tau is not None for x in r.implied_tau]
    rates = np.array([1.0 / x for x in taus if np.isfinite(x) and x > 0])
    if rates.size == 0:
        return None
    mid = float(np.exp(np.mean(np.log(rates))))
    lo, hi = float(rates.min()), float(rates.max())
    return mid, lo, hi, max(hi / mid - 1.0, 1.0 - lo / mid)


def _group_rate(
    ok: Sequence[RunAnalysis], rates: tuple[float, float, float, float]
) -> tuple[float, Claim]:
    """A group's closed-loop rate (1/median of its runs' fitted τ, 1/s) and its claim
    against the paper's implied rates (:func:`_paper_rates`)."""
    rate = 1.0 / float(np.median([r.lag.tau for r in ok]))
    mid, _, _, rtol = rates
    return rate, judge(mid, rate, rtol=rtol, fitted=ok[0].fitted, evidence=_evidence(ok[0]))


def _group_exponents(
    rs: Sequence[RunAnalysis], fixed_duration: float | None
) -> tuple[float | None, float | None]:
    """Speed exponents of a group's total ISE x + y and of its fixed-duration ISE
    (``ISE·T0/T`` with the reference's duration ``T``; None without ``T0``)."""
    tot = [float(np.sum(r.ise)) for r in rs]
    n = speed_exponent([r.speed for r in rs], tot)
    if fixed_duration is None:
        return n, None
    fixed = [x * fixed_duration / r.duration for x, r in zip(tot, rs, strict=True)]
    return n, speed_exponent([r.speed for r in rs], fixed)


def _exponent_atol(mech: Mechanism | None) -> float | None:
    """Half the gap between the two loops' predicted total-ISE exponents (None without them)."""
    if mech is None:
        return None
    a, b = (mech.exponents[(k, "total")].predicted for k in ("square", "linear"))
    # two significant digits: the tolerance the note and the claim's basis both print
    return float(f"{abs(b - a) / 2:.2g}")


def _group_rows(res: Result, trend: PaperTrend) -> list[Row]:
    """Per group: its closed-loop rate beside the paper's implied rate, and its ISE's
    speed exponent beside the paper's, each with its claim."""
    rates = _paper_rates(res)
    atol = _exponent_atol(res.mechanism)
    t0 = res.mechanism.params.fixed_duration if res.mechanism is not None else None
    rows = []
    for g, ok in _complete_groups(res).items():
        r0 = ok[0]
        ev = _evidence(r0)
        if rates is not None:
            mid, lo, hi, rtol = rates
            rate, claim = _group_rate(ok, rates)
            rows.append(Row(
                "Fig 13D-F", f"closed-loop rate 1/τ, {g}", mid, rate, "1/s",
                f"Ours: 1/median of the runs' fitted τ. Paper: geometric mean of the rates its ISEs imply on our "
                f"references ({span_text(lo, hi)} /s); tolerance ±{rtol * 100:.0f} %, their spread.", claim))  # fmt: skip
        n, n_fixed = _group_exponents(ok, t0)
        if n is not None and atol is not None:
            fixed_txt = (
                "" if n_fixed is None else f" Over a fixed {t0:g} s (ISE·T0/T): v^{n_fixed:.2f}."
            )
            rows.append(Row(
                "Fig 13D-F", f"speed exponent n of ISE x + y ∝ v^n, {g}", trend.exponent, n, "",
                f"Log-log least squares over the group's runs and over the paper's three (its "
                f"{trend.confidence * 100:.0f} % interval {span_text(trend.lo, trend.hi, sep=' to ')}). Tolerance ±{atol:.2g}: half the gap "
                f"between the square-law and the linear loop's predicted exponents.{fixed_txt}",
                judge(trend.exponent, n, atol=atol, fitted=r0.fitted, evidence=ev)))  # fmt: skip
    return rows


def _mechanism_rows(mech: Mechanism) -> list[Row]:
    """The counterfactual exponents (model, beyond the paper), each with its interval and
    the loop equations' prediction."""
    rows = []
    for (loop, measure), e in mech.exponents.items():
        where = "inside" if e.contains_prediction else "outside"
        what = (
            "over the run"
            if measure == "total"
            else f"over a fixed {mech.params.fixed_duration:g} s"
        )
        rows.append(Row(
            "Fig 13 mechanism", f"speed exponent n of ISE ∝ v^n, {_LOOP_WORDS[(loop, measure)]} (model)", None,
            e.value, "",
            f"ISE x + y {what}; {mech.params.confidence * 100:.0f} % interval {_interval(e.lo, e.hi)} over "
            f"{len(e.per_seed)} noise seeds; the loop equations predict {e.predicted:.3f} ({where} the interval).",
            judge(None, e.value, evidence="model")))  # fmt: skip
    return rows


# -- the notes ---------------------------------------------------------------------------


def _evidence_para(res: Result) -> str:
    """What the runs are: counts by evidence and board."""
    kinds: dict[str, list[str | None]] = {}
    for r in res.runs:
        kinds.setdefault(_evidence(r), []).append(r.board)
    parts = []
    for ev, boards in kinds.items():
        k = len(boards)
        on = ", ".join(
            f"{boards.count(x)} on {x}" if x else f"{boards.count(x)} without a recorded board"
            for x in sorted(set(boards), key=str)
        )
        what = (
            f"simulated-rig run{'s' if k > 1 else ''}"
            if ev == "simulated rig"
            else f"run{'s' if k > 1 else ''} recording no simulated rig, so {ev}{'s' if k > 1 else ''}"
        )
        parts.append(f"{k} {what} ({on})")
    txt = "**What these runs are.** " + "; ".join(parts) + " (from each run's `meta.json`)."
    if "simulated rig" in kinds:
        txt += (
            " A simulated-rig run is the real firmware (simavr: the AVR simulator) driving a simulated plant "
            "and camera; its numbers are simulated-rig evidence, not hardware."
        )
    if "hardware dataset" not in kinds:
        txt += " No run here was recorded on hardware."
    return txt


def _group_para(g: str, ok: list[RunAnalysis], t0: float | None) -> str:
    """One group's paragraph: trend, transient, lag fit, gain motion, what was fitted."""
    tot = [float(np.sum(r.ise)) * M2_TO_MM2 for r in ok]
    taus = [r.lag.tau for r in ok]
    expl = [r.lag.explained for r in ok]
    speeds = " / ".join(f"{r.speed_um}" for r in ok)
    txt = (
        f"**{_label(g)}** ({len(ok)} complete run{'s' if len(ok) > 1 else ''} at {speeds} µm/s). "
        f"ISE x + y {' / '.join(f'{v:.2g}' for v in tot)} mm²·s"
    )
    n_ise, n_fixed = _group_exponents(ok, t0)
    if n_ise is not None:
        txt += f": {_trend_words(n_ise)} (ISE ∝ v^{n_ise:.2f}"
        txt += ")" if n_fixed is None else f"; over a fixed {t0:g} s, ISE·T0/T ∝ v^{n_fixed:.2f})"
    txt += (
        f". The start transient lasts {_fmt_range([r.transient for r in ok], '.2g', 's')} and holds "
        f"{_fmt_range([r.ise_start_share * 100 for r in ok], '.0f', '%')} of the ISE; after it the RMS error is "
        f"{_fmt_range([r.rms_after * M_TO_UM for r in ok], '.2g', 'µm')}. "
        f"A first-order lag fits with τ = {_fmt_range(taus, '.2g', 's')} (closed-loop rate "
        f"{_fmt_range([1 / x for x in taus], '.2g', '/s')}) and explains "
        f"{_fmt_range([max(e, 0.0) * 100 for e in expl], '.0f', '%')} of the tracking error's energy"
    )
    n_tau = speed_exponent([r.speed for r in ok], taus)
    if n_tau is not None and min(expl) >= 0.5:
        txt += (
            f"; τ ∝ v^{n_tau:.2f}, so the lag alone predicts ISE ∝ v^{1 + 2 * n_tau:.2f} "
            "(an error v·τ for a time ∝ 1/v)"
        )
    if min(expl) < 0.5:
        txt += (
            ": this loop's error is mostly not a lag on the reference (start transient, "
            "disturbances, noise), so its τ is only an upper bound of the loop's delay"
        )
    txt += "."
    gs = gain_sentence(ok)
    if gs:
        txt += " " + gs + "."
    fitted = sorted({r.fitted for r in ok if r.fitted})
    if fitted:
        txt += (
            f" Its gains were chosen to match the paper: {'; '.join(fitted)}; the claims of its rows "
            "name them."
        )
    else:
        src = sorted({r.gains_from for r in ok if r.gains_from})
        txt += f" Its gains ({', '.join(src) or 'source not recorded'}) were not fitted to a result of the paper."
    return txt


def _paper_para(trend: PaperTrend) -> str:
    """The paper's own trend: its values, exponent with interval, pairwise exponents, the
    axes' monotony and scatter."""
    sp = [f"{v * 1e6:.0f}" for v in trend.speeds]
    per_axis = []
    for k, axis in enumerate("xy"):
        vals = " / ".join(f"{x:.2g}" for x in trend.ise[:, k] * M2_TO_MM2)
        per_axis.append(
            f"its {axis}-axis ISE {'rises' if trend.rising[k] else 'is not monotonic'} ({vals})"
        )
    pairs = ", ".join(
        f"v^{n:.2g} from {sp[i]} to {sp[i + 1]} µm/s" for i, n in enumerate(trend.pairwise)
    )
    return (
        f"**The paper's runs.** Its ISE x + y at {' / '.join(sp)} µm/s is "
        f"{' / '.join(f'{x:.2g}' for x in trend.total * M2_TO_MM2)} mm²·s: a log-log fit gives ISE ∝ v^{trend.exponent:.2f}, "
        f"{trend.confidence * 100:.0f} % interval {span_text(trend.lo, trend.hi, sep=' to ')} ({len(trend.speeds)} single runs, "
        f"{len(trend.speeds) - 2} degree{'s' if len(trend.speeds) != 3 else ''} of freedom). Between neighbouring speeds it rises as "
        f"{pairs}; {per_axis[0]}, {per_axis[1]} mm²·s. Its per-axis ISEs scatter by ±{trend.scatter * 100:.0f} % "
        "(residual standard deviation) about their own power laws: the tolerance of the ISE rows."
    )


def _rate_para(res: Result) -> str:
    """The groups' closed-loop rates against the rate the paper's ISEs imply."""
    rates = _paper_rates(res)
    groups = _complete_groups(res)
    if rates is None or not groups:
        return "No complete run is at one of the paper's speeds, so no loop's rate is compared with it."
    mid, lo, hi, _ = rates
    txt = (
        f"On the same references a first-order lag gives the paper's ISEs with a closed-loop rate of "
        f"{span_text(lo, hi)} /s (τ = {span_text(1 / hi, 1 / lo)} s; geometric mean {mid:.2g} /s)."
    )
    for g, ok in groups.items():
        rate, claim = _group_rate(ok, rates)
        inside = "inside" if lo <= rate <= hi else "outside"
        factor = max(rate / mid, mid / rate)
        txt += (
            f" The {_label(g)} runs at {rate:.2g} /s (τ = {1 / rate:.2g} s), {inside} that range, {_g(factor, '.3g')}x "
            f"{'faster' if rate > mid else 'slower'} than its mean: {claim.status}"
        )
        txt += " (its gain was chosen for that rate)." if ok[0].fitted else "."
    return txt


def _mechanism_para(mech: Mechanism) -> str:
    """The counterfactual runs and what the loop equations predict for them."""
    p = mech.params
    e = mech.exponents
    sq_t, sq_f, li_t, li_f = (e[k] for k in (("square", "total"), ("square", "fixed"),
                                             ("linear", "total"), ("linear", "fixed")))  # fmt: skip
    j = int(np.argmin(np.abs(mech.speeds - p.match_speed)))
    conf = f"{p.confidence * 100:.0f} %"
    ends = (
        f"; {1 - li_t.predicted:.3f} below 1 by the error missing while the lag builds up and decays at the "
        "path's ends"
        if li_t.predicted < 1
        else ""
    )

    def n(x: Any) -> str:
        return f"v^{x.value:.3f} ({conf} interval {_interval(x.lo, x.hi)})"

    def where(x: Any) -> str:
        if x.contains_prediction:
            return "inside the noise interval"
        return f"outside the noise interval, by {abs(x.value - x.predicted):.4f}"

    return (
        f"**Why the paper-like loop's ISE is flat: counterfactual runs (model).** The same P gain "
        f"(k_p = {mech.kp:g} A/m, ±{mech.u_max:g} A) on the rig's model (four-coil field, physical core factor) along the path "
        f"of these runs (L = {mech.path_length * 1e3:.2f} mm), {len(mech.speeds)} speeds "
        f"{mech.speeds.min() * 1e6:.0f}–{mech.speeds.max() * 1e6:.0f} µm/s × {p.seeds} noise seeds, with two actuation laws. "
        f"*Square law* (the coils pull, force ∝ current², the loop's output is the current): the error needed "
        f"for a speed v grows as √v and the run lasts L/v, so e²·T does not depend on v; the total ISE goes as "
        f"{n(sq_t)}, over a fixed {p.fixed_duration:g} s as {n(sq_f)}. The quasi-static loop equations predict "
        f"{sq_t.predicted:.3f} and {sq_f.predicted:.3f} ({where(sq_t)}); they neglect terms of the "
        f"relative size of the error over the path, e/L = {mech.error_over_length:.3f} at {mech.speeds[j] * 1e6:.0f} µm/s. "
        "*Linear actuation* (force ∝ the output, a lag "
        f"τ = {mech.tau_linear:.2f} s, its gain chosen for the square law's ISE at {mech.speeds[j] * 1e6:.0f} µm/s): "
        f"total {n(li_t)}, fixed-duration {n(li_f)}; the lag on this path predicts {li_t.predicted:.3f} and "
        f"{li_f.predicted:.3f} ({where(li_t)}{ends}). The intervals are over noise seeds only: they "
        "say how repeatable each loop is, not how a plant's uncertainty would move its exponent."
    )


def _placement(x: float, marks: list[tuple[float, str]]) -> str:
    """Where ``x`` lies among the counterfactual exponents ``marks`` (value, name)."""
    marks = sorted(marks)
    if x > marks[-1][0]:
        return (
            f"above every counterfactual exponent (the largest, {marks[-1][1]}, {marks[-1][0]:.2f})"
        )
    if x < marks[0][0]:
        return (
            f"below every counterfactual exponent (the smallest, {marks[0][1]}, {marks[0][0]:.2f})"
        )
    k = next(i for i, (v, _) in enumerate(marks) if v >= x)
    (a, na), (b, nb) = marks[max(k - 1, 0)], marks[k]
    return f"between the {na} ({a:.2f}) and the {nb} ({b:.2f}) exponents"


def _support_para(res: Result, trend: PaperTrend) -> str:
    """What the counterfactual exponents and the paper's do and do not support."""
    mech = res.mechanism
    assert mech is not None
    marks = [(e.value, _LOOP_WORDS[k]) for k, e in mech.exponents.items()]
    sq, li = mech.exponents[("square", "total")], mech.exponents[("linear", "total")]
    t0 = mech.params.fixed_duration
    parts = []
    for g, ok in _complete_groups(res).items():
        nt, nf = _group_exponents(ok, t0)
        if nt is None:
            continue
        parts.append(
            f"the {_label(g)} (total v^{nt:.2f}, fixed-duration v^{nf:.2f}) lies {abs(nt - sq.value):.2g} from the "
            f"square-law loop's total exponent and {abs(nt - li.value):.2g} from the linear loop's"
        )
    txt = "**What the exponents support.** "
    if parts:
        txt += "On the simulated rig " + "; ".join(parts) + ". "
    inside = [name for v, name in marks if trend.lo <= v <= trend.hi]
    outside = [name for v, name in marks if not trend.lo <= v <= trend.hi]
    ci = f"{trend.confidence * 100:.0f} % interval {span_text(trend.lo, trend.hi, sep=' to ')}"
    if not outside:
        txt += (
            f"The paper's exponent v^{trend.exponent:.2f} ({ci}) contains all {len(marks)} counterfactual exponents: "
            f"its {len(trend.speeds)} runs cannot tell the square law from linear actuation, nor a run's total ISE "
            "from a fixed-duration one."
        )
    else:
        txt += (
            f"The paper's exponent v^{trend.exponent:.2f} ({ci}) contains the {', '.join(inside) or 'none'} and "
            f"excludes the {', '.join(outside)} exponent{'s' if len(outside) > 1 else ''}."
        )
    pw = "; ".join(
        f"v^{x:.2g} ({trend.speeds[i] * 1e6:.0f}–{trend.speeds[i + 1] * 1e6:.0f} µm/s) lies {_placement(x, marks)}"
        for i, x in enumerate(trend.pairwise)
    )
    txt += f" Its pairwise exponents differ by {np.ptp(trend.pairwise):.2g}: {pw}."
    return txt


def _notes(res: Result) -> str:
    """The section's Markdown: what the runs are, incomplete runs, one paragraph per group,
    the paper's trend, the rates, the counterfactual runs and what they support, the
    definitions."""
    trend = res.mechanism.paper if res.mechanism is not None else paper_trend()
    t0 = res.mechanism.params.fixed_duration if res.mechanism is not None else None
    paras = [_evidence_para(res)] if res.runs else []
    incomplete = [f"{r.name} ({r.state}, outcome {r.outcome})" for r in res.runs if not r.complete]
    incomplete += [f"{name} ({state}: not analysed)" for name, state, _ in res.unreadable]
    if incomplete:
        paras.append(
            "**Incomplete runs** (marked in every row, left out of the comparisons): "
            + "; ".join(incomplete)
            + "."
        )
    complete = _complete_groups(res)
    for g in res.groups():
        paras.append(
            _group_para(g, complete[g], t0)
            if g in complete
            else f"**{_label(g)}**: no complete run."
        )
    paras.append(_paper_para(trend) + " " + _rate_para(res))
    if res.mechanism is not None:
        paras.append(_mechanism_para(res.mechanism))
        paras.append(_support_para(res, trend))
    if res.runs:
        paras.append(
            "**Definitions.** ISE: Σ|r − p|²·Δt per axis on the frame grid; fixed-duration ISE: ISE·T0/T, the same "
            "mean squared error over a duration T0 the same at every speed (T the reference's duration). Start transient: from the start, "
            f"when the error averaged over {res.params.smooth_s:g} s exceeds {res.params.settle_factor:g}x its median over "
            "the second half of the reference's motion within the first quarter of it, until it first falls back below. τ: least-squares fit of τ·dp/dt = r − p to the measured "
            "position after the start transient, from the measured position there; the paper's implied τ solves ISE_lag(τ) = paper ISE per axis on "
            "the run's own reference. Each run's `meta.json` says what ran (board, simulated imperfections, gains)."
        )
    return "\n\n".join(paras)


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 13, every number from ``res``.

    Returns
    -------
    rows : list of Row
        Per run: ISE x, y (mm²·s, beside the paper's at its speed, with claims), start
        transient (s), ISE after it (mm²·s), RMS error after it (µm), lag τ (s), SSE (µm),
        reached (with its claim), latency p99 (ms); incomplete runs marked ``[state]``. Per
        group: the closed-loop rate and the ISE's speed exponent beside the paper's (with
        claims). With the counterfactual runs: their four exponents (model).
    notes : str
        Markdown: what the runs are; per group of runs, the trend, transient, fit, gain
        motion and what was fitted; the paper's trend; the rates; the counterfactual runs
        and what their exponents and the paper's support.

    Raises
    ------
    ParameterError
        When ``res`` holds no run.
    """
    require(len(res.runs) > 0, "res.runs", len(res.runs), "at least one analysed run")
    trend = res.mechanism.paper if res.mechanism is not None else paper_trend()
    rows = [
        Row("Fig 13", f"run {name} [{state}]", None, None, "", f"Not analysed: {reason}")
        for name, state, reason in res.unreadable
    ]
    for _g, rs in res.groups().items():
        for j, r in enumerate(rs[::-1]):
            tag = f"Fig 13{_LETTERS[j] if j < len(_LETTERS) else ''}"
            rows += _run_rows(r, tag, res.params.settle_factor, trend.scatter)
    rows += _group_rows(res, trend)
    if res.mechanism is not None:
        rows += _mechanism_rows(res.mechanism)
    return rows, _notes(res)


def figures(res: Result) -> dict[str, Figure]:
    """``fig13_rig_tracking`` per group of runs (path, x/y against time with the lag model),
    ``fig13_gains`` when any run recorded adaptive gains, and ``fig13_mechanism`` (the ISE
    against the speed: counterfactual loops, the paper's runs and ours) with the
    counterfactual runs."""
    from magcarrier.plotting.rig_tracking import (
        plot_fig13_gains,
        plot_fig13_mechanism,
        plot_fig13_rig_tracking,
    )

    out = {}
    groups = res.groups()
    for i, (g, rs) in enumerate(groups.items()):
        stem = "fig13_rig_tracking" if i == 0 else f"fig13_rig_tracking_{g}"
        out[stem] = plot_fig13_rig_tracking(rs[::-1], title=_label(g))
    adaptive = [r for r in res.runs if r.gains and r.controller == "ANPID"]
    if adaptive:
        out["fig13_gains"] = plot_fig13_gains(adaptive)
    if res.mechanism is not None:
        rig = [(_label(g), ok) for g, ok in _complete_groups(res).items()]
        out["fig13_mechanism"] = plot_fig13_mechanism(res.mechanism, rig)
    return out


def replay_figure(ds: Any, scene: Any = None) -> Figure:
    """One run's figure for ``magcarrier rig replay --plot``: path and x(t), y(t) vs reference.

    Parameters
    ----------
    ds : magcarrier.rig.RigDataset
        The run.
    scene : magcarrier.planning.scene.Scene, optional
        Drawn under the path (default: the scene in the metadata).

    Returns
    -------
    Figure
        Titled with the run's name and outcome, captioned with its ISE
        (:func:`~magcarrier.rig.run.run_info.run_metrics`).
    """
    from magcarrier.plotting.rig_tracking import plot_run

    scene = scene if scene is not None else dataset_scene(ds)
    m = run_metrics(ds, scene)
    return plot_run(
        ds["t_s"],
        ds.xy("ref"),
        ds.xy("est"),
        scene,
        f"{ds.meta.get('name', ds.path.name)}: {ds.outcome}",
        f"ISE x {m['ise_x_mm2s']:.3g}, y {m['ise_y_mm2s']:.3g} mm²·s",
    )
