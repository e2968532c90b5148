"""Report section of the rig calibration study: its rows, notes and figure.

Presents :class:`magcarrier.experiments.rig_calibration.Result`: whether the fit finds
unseen plants (each coil's factor within the tolerance and inside its 2σ interval, the
latency exact, the protocol's rig time) and the closed-loop comparison on a mismatched
plant (paired per-seed changes with their 95 % intervals; the oracle arm, the host given
the true plant, tells a change the calibration misses from one that knowing the plant
does not make either). The verdicts are
:func:`~magcarrier.analysis.statistics.change_verdict`'s; this module words them.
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

__all__ = ["ITEM", "NOT_RESOLVED", "figures", "section", "why_unresolved"]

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
        2σ coverage, latency, rig time) and, with closed-loop seeds, the paired ISE and
        SSE changes of the calibrated arm (and of the oracle, when it ran).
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
            f"Trials and closed-loop seeds: {result.source}, read from {where}; "
            f"trial 0 re-run here {'reproduces' if same else 'differs from'} "
            f"it (fitted factors agree to a relative {chk['max_rel_diff']:.1g}, latency "
            f"{'equal' if chk['latency_equal'] else 'different'}); the figure's residuals are "
            "that re-run's."
        )
    else:
        notes.append(f"Trials and closed-loop seeds: {result.source}.")
    if "ise_change_pct" in s:
        rows += _change_rows(s, "change", "calibrated vs not")
        notes.append(
            f"Closed loop on a mismatched plant ({s['closed_loop_seeds']} seeds per arm, A-NPID, "
            f"straight {closed_loop_path_length() * 1e3:.2f} mm reference at "
            f"{p.speed * 1e6:.0f} µm/s): mean ISE "
            f"{s['ise_uncalibrated_mean']:#.3g} → {s['ise_calibrated_mean']:#.3g} mm²·s "
            f"(mean per-seed change {_change(s, 'ise_change')}), mean SSE "
            f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_calibrated_mean']:#.3g} µm "
            f"({_change(s, 'sse_change')}): "
            f"the calibration {_verdict(s, 'ise')} ISE and {_verdict(s, 'sse')} SSE "
            f"(paired seeds; run outcomes {_outcomes(result)})."
            + "".join(
                why_unresolved(d, label)
                for name, label, d in (
                    ("ise", "ISE", result.ise_mm2s),
                    ("sse", "SSE", result.sse_um),
                )
                if _verdict(s, name) == NOT_RESOLVED
            )
        )
        if "ise_oracle_change_pct" in s:
            rows += _change_rows(
                s, "oracle_change", "oracle (true plant) vs not",
                "; the host given the true plant: a reference, not a target",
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


def _with_target(row: Row) -> str:
    """The row's note led by the target or expectation its paper cell was built with."""
    if row.paper is None:
        return row.note
    word = "expected" if str(row.paper).startswith("≈") else "target"
    unit = f" {row.unit}" if row.unit else ""
    return f"{word} {row.paper}{unit}" + (f"; {row.note}" if row.note else "")


def _change_rows(s: dict[str, Any], key: str, what: str, note: str = "") -> list[Row]:
    """One report row per metric (ISE, SSE) of the paired change ``s[metric_key_pct]``
    with its interval and the seed count, ``note`` appended."""
    rows = []
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        lo, hi = s[f"{name}_{key}_ci95_pct"]
        rows.append(
            Row(ITEM, f"closed loop {label}, {what}", None, f"{s[f'{name}_{key}_pct']:+.1f}",
                "%", f"95 % CI [{lo:+.1f}, {hi:+.1f}] %, {s['closed_loop_seeds']} seeds{note}")
        )  # fmt: skip
    return rows


def _change(s: dict[str, Any], key: str) -> str:
    """``"+1.0 %, 95 % CI -2.0 to +4.0 %"`` of ``s[key + "_pct"]`` and its interval."""
    lo, hi = s[f"{key}_ci95_pct"]
    return f"{s[f'{key}_pct']:+.1f} %, 95 % CI {lo:+.1f} to {hi:+.1f} %"


def _oracle_note(s: dict[str, Any]) -> str:
    """The oracle arm's paragraph (:func:`summary`'s oracle keys): what knowing the plant
    changes, how near the calibration comes, and, per metric the calibration does not
    resolve, whether knowing the plant resolves it (changes are mean per-seed relative
    changes, :func:`~magcarrier.analysis.statistics.paired_change`; the share is of
    the arms' means, :func:`~magcarrier.analysis.statistics.share_of_oracle`)."""
    n = s["closed_loop_seeds"]
    text = (
        "With the true plant itself as the host's calibration (the oracle arm: the "
        "calibration's target, the true coil factors and latency, over the same seeds): mean "
        f"ISE {s['ise_uncalibrated_mean']:#.3g} → {s['ise_oracle_mean']:#.3g} mm²·s (mean "
        f"per-seed change {_change(s, 'ise_oracle_change')}), mean SSE "
        f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_oracle_mean']:#.3g} µm "
        f"({_change(s, 'sse_oracle_change')})"
    )
    if n < 2:
        return text + f". With {n} seed there is no interval: nothing is resolved."
    text += (
        f": knowing the plant {_verdict(s, 'ise_oracle')} ISE and {_verdict(s, 'sse_oracle')} "
        "SSE. The calibrated arm against the oracle, mean per-seed change: ISE "
        f"{_change(s, 'ise_calibrated_vs_oracle')}, SSE {_change(s, 'sse_calibrated_vs_oracle')}."
    )
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        share, (lo, hi) = s[f"{name}_share_of_oracle"], s[f"{name}_share_of_oracle_ci95"]
        if share is not None:
            text += (
                f" The calibration makes {share * 100:.0f} % of the oracle's change of the "
                f"mean {label}"
                + (
                    f" (95 % bootstrap interval {lo * 100:.0f} to {hi * 100:.0f} %, seeds "
                    "resampled in pairs)."
                    if lo is not None and hi is not None
                    else " (no bootstrap interval could be formed)."
                )
            )
        if _verdict(s, name) != NOT_RESOLVED:
            continue
        oracle = _verdict(s, f"{name}_oracle")
        if oracle == NOT_RESOLVED:
            lo, hi = s[f"{name}_oracle_change_ci95_pct"]
            text += (
                f" Knowing the plant exactly does not resolve a change of {label} either at {n} "
                f"seeds (for the true plant, mean per-seed changes beyond {lo:+.1f} to "
                f"{hi:+.1f} % are excluded at 95 %; smaller ones are not resolved): the "
                f"calibration is not shown to miss a change of {label} that knowing the plant "
                "would make."
            )
            continue
        vs = _says(*s[f"{name}_calibrated_vs_oracle_ci95_pct"])
        text += (
            f" While knowing the plant {oracle} {label}, the calibration does not resolve a change"
            + (
                f", and its difference from the oracle is not resolved either "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): these seeds do not tell whether "
                "the calibration falls short of its target there."
                if vs == NOT_RESOLVED
                else f", and the calibrated arm's {label} differs from the oracle's "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): what the calibration leaves "
                f"different from the true plant shows in {label}."
            )
        )
    return text


NOT_RESOLVED = "does not change significantly"
"""The words of a paired change whose 95 % interval holds 0
(:data:`~magcarrier.analysis.statistics.UNRESOLVED`)."""

_VERDICT_WORDS = {"lowers": "lowers", "raises": "raises", UNRESOLVED: NOT_RESOLVED}


def _verdict(s: dict[str, Any], name: str) -> str:
    """What the 95 % interval ``s[name + "_change_ci95_pct"]`` of a paired change says."""
    return _says(*s[f"{name}_change_ci95_pct"])


def _says(lo: float, hi: float) -> str:
    """``"lowers"`` / ``"raises"`` / :data:`NOT_RESOLVED`: the words of
    :func:`~magcarrier.analysis.statistics.change_verdict` of [lo, hi]."""
    return _VERDICT_WORDS[change_verdict(lo, hi)]


def why_unresolved(d: dict[str, NDArray[np.float64]], label: str) -> str:
    """Why a paired change is not resolved, from the arms ``d`` (``uncalibrated``,
    ``calibrated``, per seed): the per-seed relative changes (the statistic of the verdict,
    :func:`~magcarrier.analysis.statistics.rel_change`, %) spread against their
    mean, and the seeds a 95 % interval that narrow would need.

    Parameters
    ----------
    d : dict
        ``{"uncalibrated", "calibrated"}``: one metric per seed, (n_seeds,) each.
    label : str
        The metric's name in the sentence (``"ISE"``).

    Returns
    -------
    str
        One or two sentences with a leading space; empty for fewer than two seeds.
    """
    rel = rel_change(d["uncalibrated"], d["calibrated"])
    n = rel.size
    if n < 2:
        return ""
    mean, sd = float(rel.mean()), float(rel.std(ddof=1))
    out = (
        f" Per seed, the {label} change ranges from {rel.min():+.3g} to {rel.max():+.3g} % "
        f"(standard deviation {sd:.3g} %, mean {mean:+.3g} %)"
    )
    if sd > 0 and abs(mean) > 1e-9 * sd:  # a mean at rounding level is 0
        # the normal approximation of the t interval: half-width z·sd/√n < |mean| when
        # n > (z·sd/|mean|)², for a change of the size measured
        need = int(np.ceil((stats.norm.ppf(0.975) * sd / abs(mean)) ** 2))
        out += (
            f": the seed-to-seed spread is {sd / abs(mean):.2g}× the mean change, and a 95 % "
            f"interval would exclude 0 for a change of that size only with about {need} "
            f"seeds (here {n})."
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
    errors, trial 0's residuals and the closed-loop change per seed of each arm.

    Parameters
    ----------
    result : Result

    Returns
    -------
    dict of str to Figure
    """
    from magcarrier.plotting.rig_calibration import plot_rig_calibration

    r = result
    return {
        "rig_calibration": plot_rig_calibration(
            r.true,
            r.fitted,
            r.se,
            r.example,
            r.params.tolerance,
            closed_loop={
                f"{label}, {arm}": (d["uncalibrated"], d[arm])
                for label, d in (("ISE", r.ise_mm2s), ("SSE", r.sse_um))
                for arm in ARMS[1:]
                if has_arm(r, arm)
            },
        )
    }
