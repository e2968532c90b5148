"""Report section of the rig calibration study: its rows, notes and figure.

Presents :class:`magcarrier.experiments.rig_calibration.Result`: whether the fit finds
unseen plants (each coil's factor within the tolerance and inside its 2σ interval, the
latency exact, the protocol's rig time) and the closed-loop comparison paired over the
plant draws (run ``s`` on trial ``s``'s unseen plant with its own noise seed; the mean
per-draw relative change with its 95 % Student-t interval over the draws; the oracle arm,
the host given the draw's true plant, tells a change the calibration misses from one that
knowing the plant does not make either). The verdicts are
:func:`~magcarrier.analysis.statistics.change_verdict`'s, and no change is claimed from an
interval that holds 0 or has zero width; this module words them, and prints no interval
of zero width (:func:`ci_words`, :func:`range_words`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from magcarrier.analysis.statistics import UNRESOLVED, change_verdict, rel_change
from magcarrier.control.simulator import physical_core_factor
from magcarrier.experiments.rig_calibration import (
    ALL_FOUR_2SE_COVERAGE,
    ARMS,
    COIL_TARGET_FRACTION,
    TWO_SE_COVERAGE,
    Result,
    closed_loop_path_length,
    has_arm,
    summary,
    worst_coil_pass_probability,
)
from magcarrier.reporting.claims import evidence_of, judge
from magcarrier.reporting.report import Row

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "ITEM",
    "NOT_RESOLVED",
    "ci_words",
    "figures",
    "range_words",
    "section",
    "why_unresolved",
]

ITEM = "calibration"
"""The report rows' first column (what the numbers are of)."""


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows and notes of the calibration study, every number from ``result``.

    Parameters
    ----------
    result : Result

    Returns
    -------
    rows : list of Row
        The calibration's targets (per-coil and all-coil pass fractions, largest error,
        2σ coverage, latency, rig time) and, with closed-loop draws, the ISE and SSE
        changes of the calibrated arm paired over the plant draws (and of the oracle, when
        it ran).
    notes : str
        Markdown: the trials, the factor errors and their normalised spread, where the
        trials come from, and the closed-loop comparison with its verdicts.
    """
    s = summary(result)
    p = result.params
    tol = f"{p.tolerance * 100:g} %"
    rows = [
        Row(ITEM, f"trials with the coil's factor within {tol} and inside 2σ (worst coil)",
            f"≥ {COIL_TARGET_FRACTION:.0%}", f"{s['coil_ok_fraction_min']:.0%}", "",
            f"{s['trials']} unseen plants; exact 2σ intervals, the coils independent, pass "
            f"this with probability {worst_coil_pass_probability(s['trials']):.0%} at "
            f"{s['trials']} trials"),
        Row(ITEM, f"trials with all four coils within {tol} and inside 2σ", None,
            f"{s['trials_ok_fraction']:.0%}", "",
            f"≈ {ALL_FOUR_2SE_COVERAGE:.0%} expected from exact 2σ intervals alone "
            f"((2Φ(2) − 1)⁴; the {tol} condition can only lower it)"),
        Row(ITEM, "largest |fitted − true| / true", None,
            f"{s['max_abs_rel_error'] * 100:.2f}", "%", ""),
        Row(ITEM, "coil factors inside their 2σ interval",
            f"≈ {TWO_SE_COVERAGE * 100:.0f} %", f"{s['within_2se_fraction']:.0%}", "",
            "all coils of all trials"),
        Row(ITEM, "latency exact", "100 %", f"{s['latency_exact_fraction']:.0%}", "",
            f"true latency 0-{p.max_latency} frames"),
        Row(ITEM, "calibration run, rig time", "≤ 90", f"{s['rig_time_max_s']:.1f}", "s",
            f"{p.protocol.n_pulses} pulses"),
    ]  # fmt: skip
    notes = [
        f"{s['trials']} simulated rigs with unseen true plants (coil factors "
        f"{p.factor_range[0]:.2f}-{p.factor_range[1]:.2f} × the model's {physical_core_factor():.3g}, "
        f"latency 0-{p.max_latency} frames, drift σ {p.drift_speed * 1e6:.1f} µm/s, meniscus and "
        f"Brownian motion on), lockstep: for the worst coil {s['coil_ok_fraction_min']:.0%} of the "
        f"trials have its factor within {p.tolerance:.0%} and inside its 2σ interval "
        f"({s['trials_ok_fraction']:.0%} of the trials for all four at once); the largest error is "
        f"{s['max_abs_rel_error'] * 100:.2f} %; the latency is exact in "
        f"{s['latency_exact_fraction']:.0%}; a calibration run takes {s['rig_time_max_s']:.1f} s "
        "of rig time."
    ]
    pc = s["per_coil"]
    coils = "; ".join(
        f"{lab} {v['median_abs_error_pct']:.2g} / {v['max_abs_error_pct']:.2g} % "
        f"({v['within_2se_fraction']:.0%} inside 2σ)"
        for lab, v in pc.items()
    )
    n_in = int(result.within_tolerance.sum())
    notes.append(
        f"Factor errors over the {s['trials']} trials, per coil, median / largest |fitted − true| "
        f"/ true: {coils}; {n_in} of {result.within_tolerance.size} coil factors are within "
        f"{p.tolerance:.0%} (median of all {s['median_abs_error_pct']:.2g} %, 90th percentile "
        f"{s['p90_abs_error_pct']:.2g} %). The normalised errors (fitted − true)/σ have mean "
        f"{s['z_mean']:+.2f} and standard deviation {s['z_std']:.2f} (largest |z| "
        f"{s['z_abs_max']:.2f}); honest standard errors give 0 and 1"
        + (
            ", so the fit's σ are too small by about that factor: its 2σ intervals hold "
            f"{s['within_2se_fraction']:.0%} of the true factors (exact ones "
            f"{TWO_SE_COVERAGE:.0%})."
            if s["z_std"] > 1.5
            else "."
        )
    )
    if result.record_check is not None:
        chk = result.record_check
        same = result.reproduced
        where = f"`{result.record_path}`" if result.record_path else "a saved record"
        notes.append(
            f"Trials and closed-loop draws: {result.source}, read from {where}; "
            f"trial 0 re-run here {'reproduces' if same else 'differs from'} "
            f"it (fitted factors agree to a relative {chk['max_rel_diff']:.1g}, latency "
            f"{'equal' if chk['latency_equal'] else 'different'}); the figure's residuals are "
            "that re-run's."
        )
    else:
        notes.append(f"Trials and closed-loop draws: {result.source}.")
    if "ise_change_pct" in s:
        rows += _change_rows(s, "change", "calibrated vs not")
        notes.append(_closed_loop_note(result, s))
        if "ise_oracle_change_pct" in s:
            rows += _change_rows(
                s, "oracle_change", "oracle (true plant) vs not",
                "; the host given the draw's true plant: a reference, not a target",
            )  # fmt: skip
            notes.append(_oracle_note(s))
    else:
        notes.append("Closed-loop comparison not run in this mode (n_seeds = 0).")
    # the paper calibrates nothing: every row is a finding of ours, made on lockstep
    # simulated rigs, whose datasets' meta.json say so (SimRig.meta) with the board of the
    # study's parameters; a row's target is ours, so it goes to the note, not the paper cell
    evidence = evidence_of({"rig": "simulated", "board": p.board})
    rows = [
        dataclasses.replace(
            r, paper=None, note=_with_target(r), claim=judge(None, r.ours, evidence=evidence)
        )
        for r in rows
    ]
    return rows, "\n\n".join(notes)


def _closed_loop_note(result: Result, s: dict[str, Any]) -> str:
    """The closed-loop paragraph: the design (paired over the trials' plant draws), the
    arms' means, the mean per-draw changes with their intervals and what they say."""
    p, n = result.params, s["closed_loop_draws"]
    oracle = ", and with trial s's true plant (oracle)" if has_arm(result, "oracle") else ""
    text = (
        f"Closed loop, paired over {_draws(n)}: run s is on trial s's unseen true plant "
        "(its own coil factors, latency and drift) with its own noise seed s, in each arm "
        "the same plant and seed: the host with the model's constants (uncalibrated), with "
        f"trial s's own fitted calibration (calibrated){oracle}; A-NPID on a straight "
        f"{closed_loop_path_length() * 1e3:.2f} mm reference at "
        f"{p.speed * 1e6:.0f} µm/s, scored on the true positions. Mean ISE "
        f"{s['ise_uncalibrated_mean']:#.3g} → {s['ise_calibrated_mean']:#.3g} mm²·s "
        f"(mean per-draw change {_change(s, 'ise_change')}), mean SSE "
        f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_calibrated_mean']:#.3g} µm "
        f"({_change(s, 'sse_change')}; Student-t intervals of the mean per-draw relative "
        f"change over the plant draws): the calibration {_verdict(s, 'ise')} ISE and "
        f"{_verdict(s, 'sse')} SSE (run outcomes {_outcomes(result)})."
    )
    for name, label, d in (("ise", "ISE", result.ise_mm2s), ("sse", "SSE", result.sse_um)):
        if _verdict(s, name) != NOT_RESOLVED:
            continue
        if s[f"{name}_change_degenerate"]:
            text += (
                f" The {label} change is the same on every draw "
                f"({s[f'{name}_change_pct']:+.3g} %): an interval of zero width says nothing "
                "about the spread over plants, so no change is claimed."
            )
        else:
            text += why_unresolved(d, label)
    return text


def _draws(n: int) -> str:
    """``"20 plant draws"`` / ``"1 plant draw"``."""
    return f"{n} plant draw{'s' if n != 1 else ''}"


def _with_target(row: Row) -> str:
    """The row's note led by the target or expectation its paper cell was built with."""
    if row.paper is None:
        return row.note
    word = "expected" if str(row.paper).startswith("≈") else "target"
    unit = f" {row.unit}" if row.unit else ""
    return f"{word} {row.paper}{unit}" + (f"; {row.note}" if row.note else "")


def _change_rows(s: dict[str, Any], key: str, what: str, note: str = "") -> list[Row]:
    """One report row per metric (ISE, SSE) of the paired change ``s[metric_key_pct]``
    with its interval and the draw count, ``note`` appended."""
    rows = []
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        k = f"{name}_{key}"
        ci = ci_words(*s[f"{k}_ci95_pct"], degenerate=s[f"{k}_degenerate"])
        rows.append(
            Row(ITEM, f"closed loop {label}, {what}", None, f"{s[f'{k}_pct']:+.1f}", "%",
                f"{ci}; paired over {_draws(s['closed_loop_draws'])}, the trials' plants{note}")
        )  # fmt: skip
    return rows


def range_words(lo: float, hi: float, digits: int = 1, signed: bool = True) -> str | None:
    """``"lo to hi"`` with the fewest decimals (at least ``digits``) at which the two ends
    print differently, so no printed interval has zero width.

    Parameters
    ----------
    lo, hi : float
        The interval's ends.
    digits : int
        Decimals at least.
    signed : bool
        Print a ``+`` on positive ends.

    Returns
    -------
    str or None
        None when an end is not finite, or the ends print alike even at 12 decimals (an
        interval of zero width, to round-off).
    """
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    sign = "+" if signed else ""
    for dec in range(digits, 13):
        a, b = f"{lo:{sign}.{dec}f}", f"{hi:{sign}.{dec}f}"
        if a != b:
            return f"{a} to {b}"
    return None


def ci_words(lo: float, hi: float, *, degenerate: bool = False, digits: int = 1) -> str:
    """The 95 % interval of a mean per-draw change, %, in words.

    Parameters
    ----------
    lo, hi : float
        The interval, % (NaN: fewer than two draws).
    degenerate : bool
        Every draw gives the same change
        (:func:`~magcarrier.experiments.rig_calibration.degenerate_change`).
    digits : int
        Decimals at least (:func:`range_words`).

    Returns
    -------
    str
        ``"95 % CI -2.0 to +4.0 %"``; for an interval that cannot be formed or has zero
        width, words that say so instead of an interval.
    """
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "no interval (fewer than two plant draws)"
    ends = None if degenerate else range_words(lo, hi, digits)
    if ends is None:
        return "no interval: every plant draw gives the same change (zero width)"
    return f"95 % CI {ends} %"


def _change(s: dict[str, Any], key: str) -> str:
    """``"+1.0 %, 95 % CI -2.0 to +4.0 %"`` of ``s[key + "_pct"]`` and its interval."""
    ci = ci_words(*s[f"{key}_ci95_pct"], degenerate=s[f"{key}_degenerate"])
    return f"{s[f'{key}_pct']:+.1f} %, {ci}"


def _oracle_note(s: dict[str, Any]) -> str:
    """The oracle arm's paragraph (:func:`summary`'s oracle keys): what knowing the plant
    changes, how near the calibration comes, and, per metric the calibration does not
    resolve, whether knowing the plant resolves it (changes are mean per-draw relative
    changes, :func:`~magcarrier.analysis.statistics.paired_change`; the share is of
    the arms' means, :func:`~magcarrier.analysis.statistics.share_of_oracle`)."""
    n = s["closed_loop_draws"]
    text = (
        "With each draw's true plant itself as the host's calibration (the oracle arm: the "
        "calibration's target, the true coil factors and latency, on the same draws and "
        f"seeds): mean ISE {s['ise_uncalibrated_mean']:#.3g} → {s['ise_oracle_mean']:#.3g} "
        f"mm²·s (mean per-draw change {_change(s, 'ise_oracle_change')}), mean SSE "
        f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_oracle_mean']:#.3g} µm "
        f"({_change(s, 'sse_oracle_change')})"
    )
    if n < 2:
        return text + f". With {_draws(n)} there is no interval: nothing is resolved."
    text += (
        f": knowing the plant {_verdict(s, 'ise_oracle')} ISE and {_verdict(s, 'sse_oracle')} "
        "SSE. The calibrated arm against the oracle, mean per-draw change: ISE "
        f"{_change(s, 'ise_calibrated_vs_oracle')}, SSE {_change(s, 'sse_calibrated_vs_oracle')}."
    )
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        share, (lo, hi) = s[f"{name}_share_of_oracle"], s[f"{name}_share_of_oracle_ci95"]
        if share is not None:
            ends = (
                range_words(lo * 100, hi * 100, digits=0, signed=False)
                if lo is not None and hi is not None
                else None
            )
            text += (
                f" The calibration makes {share * 100:.0f} % of the oracle's change of the "
                f"mean {label}"
                + (
                    f" (95 % bootstrap interval {ends} %, plant draws resampled in pairs)."
                    if ends is not None
                    else " (no bootstrap interval of non-zero width could be formed)."
                )
            )
        if _verdict(s, name) != NOT_RESOLVED:
            continue
        oracle = _verdict(s, f"{name}_oracle")
        if oracle == NOT_RESOLVED:
            ends = range_words(*s[f"{name}_oracle_change_ci95_pct"])
            if s[f"{name}_oracle_change_degenerate"] or ends is None:
                text += (
                    f" Knowing the plant exactly gives the same change of {label} on every draw "
                    f"({s[f'{name}_oracle_change_pct']:+.3g} %): no interval of non-zero width, "
                    f"so the calibration is not shown to miss a change of {label} that knowing "
                    "the plant would make."
                )
                continue
            text += (
                f" Knowing the plant exactly does not resolve a change of {label} either over "
                f"{_draws(n)} (for the true plants, mean per-draw changes beyond {ends} % are "
                "excluded at 95 %; smaller ones are not resolved): the calibration is not "
                f"shown to miss a change of {label} that knowing the plant would make."
            )
            continue
        vs = _verdict_of(s, f"{name}_calibrated_vs_oracle")
        text += (
            f" While knowing the plant {oracle} {label}, the calibration does not resolve a change"
            + (
                f", and its difference from the oracle is not resolved either "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): these draws do not tell "
                "whether the calibration falls short of its target there."
                if vs == NOT_RESOLVED
                else f", and the calibrated arm's {label} differs from the oracle's "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): what the calibration leaves "
                f"different from the true plant shows in {label}."
            )
        )
    return text


NOT_RESOLVED = "does not change significantly"
"""The words of a paired change whose 95 % interval holds 0, or has zero width
(:data:`~magcarrier.analysis.statistics.UNRESOLVED`)."""

_VERDICT_WORDS = {"lowers": "lowers", "raises": "raises", UNRESOLVED: NOT_RESOLVED}


def _verdict(s: dict[str, Any], name: str) -> str:
    """What the 95 % interval ``s[name + "_change_ci95_pct"]`` of a paired change says."""
    return _verdict_of(s, f"{name}_change")


def _verdict_of(s: dict[str, Any], key: str) -> str:
    """What ``s[key + "_ci95_pct"]`` says: :data:`NOT_RESOLVED` when it holds 0 or has zero
    width (``s[key + "_degenerate"]``), else ``"lowers"`` / ``"raises"``."""
    if s[f"{key}_degenerate"]:
        return NOT_RESOLVED
    return _says(*s[f"{key}_ci95_pct"])


def _says(lo: float, hi: float) -> str:
    """``"lowers"`` / ``"raises"`` / :data:`NOT_RESOLVED`: the words of
    :func:`~magcarrier.analysis.statistics.change_verdict` of [lo, hi]."""
    return _VERDICT_WORDS[change_verdict(lo, hi)]


def why_unresolved(d: dict[str, NDArray[np.float64]], label: str) -> str:
    """Why a paired change is not resolved, from the arms ``d`` (``uncalibrated``,
    ``calibrated``, per plant draw): the per-draw relative changes (the statistic of the
    verdict, :func:`~magcarrier.analysis.statistics.rel_change`, %) spread against their
    mean, and the draws a 95 % interval that narrow would need.

    Parameters
    ----------
    d : dict
        ``{"uncalibrated", "calibrated"}``: one metric per plant draw, (n_seeds,) each.
    label : str
        The metric's name in the sentence (``"ISE"``).

    Returns
    -------
    str
        One or two sentences with a leading space; empty for fewer than two draws.
    """
    rel = rel_change(d["uncalibrated"], d["calibrated"])
    n = rel.size
    if n < 2:
        return ""
    mean, sd = float(rel.mean()), float(rel.std(ddof=1))
    out = (
        f" Per plant draw, the {label} change ranges from {rel.min():+.3g} to {rel.max():+.3g} % "
        f"(standard deviation {sd:.3g} %, mean {mean:+.3g} %)"
    )
    if sd > 0 and abs(mean) > 1e-9 * sd:  # a mean at rounding level is 0
        # the normal approximation of the t interval: half-width z·sd/√n < |mean| when
        # n > (z·sd/|mean|)², for a change of the size measured
        need = int(np.ceil((stats.norm.ppf(0.975) * sd / abs(mean)) ** 2))
        out += (
            f": the draw-to-draw spread is {sd / abs(mean):.2g}× the mean change, and a 95 % "
            f"interval would exclude 0 for a change of that size only with about {need} "
            f"plant draws (here {n})."
        )
    else:
        out += "."
    return out


def _outcomes(result: Result) -> str:
    """``"uncalibrated 20 completed, calibrated 20 completed"``-like counts."""
    parts = []
    for arm, out in result.outcomes.items():
        vals, counts = np.unique(np.asarray(out, dtype=str), return_counts=True)
        parts.append(f"{arm} " + ", ".join(f"{c} {v}" for v, c in zip(vals, counts, strict=True)))
    return "; ".join(parts)


def figures(result: Result) -> dict[str, Figure]:
    """``rig_calibration``: fitted vs true factors over the trials, their normalised
    errors, trial 0's residuals and the closed-loop change per plant draw of each arm.

    Parameters
    ----------
    result : Result

    Returns
    -------
    dict of str to Figure
    """
    from magcarrier.plotting.rig_calibration import plot_rig_calibration

    r = result
    closed_loop = {
        f"{label}, {arm}": (d["uncalibrated"], d[arm])
        for label, d in (("ISE", r.ise_mm2s), ("SSE", r.sse_um))
        for arm in ARMS[1:]
        if has_arm(r, arm)
    }
    fig = plot_rig_calibration(
        r.true, r.fitted, r.se, r.example, r.params.tolerance, closed_loop=closed_loop
    )
    if closed_loop:
        # one point per plant draw (trial s's plant, noise seed s), not per seed on one plant
        ax = fig.axes[3]
        n = next(iter(closed_loop.values()))[0].size
        ax.set_title(f"closed loop over {_draws(n)}, the trials' plants (A-NPID)")
        ax.set_ylabel("change vs uncalibrated, per plant draw (%)")
    return {"rig_calibration": fig}
