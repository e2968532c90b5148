"""Fig 15's report section: rows, notes and figures of :mod:`magcarrier.experiments.steady_state`.

:func:`section` puts the meniscus at the goal, the SSE of every configuration and the side
studies beside :data:`magcarrier.paper.FIG15_PAPER_SSE_UM` and explains them in the notes;
:func:`figures` draws them (:mod:`magcarrier.plotting.steady_state`). Every number comes
from the :class:`~magcarrier.experiments.steady_state.Result`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from magcarrier import paper
from magcarrier.control.disturbances import Sampling
from magcarrier.control.simulator import physical_core_factor
from magcarrier.experiments.steady_state import (
    GAP_KIS,
    GAP_STRENGTHS,
    NORMALIZED_RUN,
    RUNAWAY_UM,
    Fig15Row,
    Gap,
    Result,
    find_row,
    is_runaway,
    normalized_beats_pid,
)
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "ANPID_ATOL_UM",
    "GAIN_LABELS",
    "PID_RTOL",
    "SENSITIVITY_RANGE",
    "figures",
    "per_speed_note",
    "section",
    "sse_range",
]

GAIN_LABELS = {
    "hand": "hand gains, paper's MIT rule (anpid_hand.json)",
    "hand_normalized": "hand gains, normalised MIT rule (anpid_hand_normalized.json)",
    "tuned": "tuned gains (anpid_tuned.json)",
}
"""Report wording of each gain set of
:data:`~magcarrier.experiments.steady_state.FIG15_GAIN_SETS`, with its gain file."""

ANPID_ATOL_UM = 3.0
"""Agreement with the paper's A-NPID SSE of 4 µm, µm: the paper says it "changes slightly
within the range of 2 or 3 µm when the average velocity increases"."""

PID_RTOL = 0.10
"""Agreement with the paper's PID SSE: "about 150 µm" in its best case, read off its Fig 15
bars (±10 %)."""

SENSITIVITY_RANGE = "γ x0.2–5 and α = 1e-14–1e-10 m²"
"""The γ and α ranges of :func:`~magcarrier.experiments.steady_state.normalized_sensitivity`."""


def _fmt(row: Fig15Row, agg: Callable[[Sequence[float]], float]) -> float | str:
    """The row's SSE aggregated over the speeds by ``agg``, or ``"runaway"``."""
    return "runaway" if is_runaway(row) else agg(row.sse_um)


def per_speed_note(row: Fig15Row) -> str:
    """Report note listing the SSE per speed.

    Parameters
    ----------
    row : Fig15Row

    Returns
    -------
    str
        ``"per speed a / b / c µm"`` (three significant digits), with a warning when the
        goal was not reached, or a statement that the loop ran away.
    """
    if is_runaway(row):
        return "particle leaves the goal (unstable loop)"
    return (
        "per speed "
        + " / ".join(f"{s:.3g}" for s in row.sse_um)
        + " µm"
        + ("" if all(row.reached) else "; goal not reached within 50 µm")
    )


def sse_range(row: Fig15Row | None) -> str:
    """The SSE range over the speeds, as quoted in the notes.

    Parameters
    ----------
    row : Fig15Row or None

    Returns
    -------
    str
        ``"lo–hi µm"`` (two significant digits), ``"runaway"``, or ``"n/a"`` for ``None``.
    """
    if row is None:
        return "n/a"
    return "runaway" if is_runaway(row) else f"{min(row.sse_um):.2g}–{max(row.sse_um):.2g} µm"


def _gap_txt(gap: Gap, strength: float, ki: float) -> str:
    """The PID's SSE range over the speeds at one gap-condition point, as the notes quote it."""
    for a, b, sp, _ in gap:
        if (a, b) == (strength, ki):
            return "–".join(f"{x:.0f}" for x in (min(sp), max(sp))) + " µm"
    return "n/a"


def _meniscus_rows(res: Result) -> list[Row]:
    wall, hand, lag = res.wall, res.hand, res.ramp_lag
    tuned_kp = float(res.tuned["kp"])
    return [
        Row("Fig 14", "meniscus force at the goal (0.6 mm from the wall)", "not given", float(np.linalg.norm(wall.force) * 1e9), "nN",
            f"down-slope apparent weight on the capillary profile; uncompensated it would drift the particle at {wall.drift_speed * 1e3:.2f} mm/s, "
            f"{wall.drift_speed / max(res.speeds):.0f}–{wall.drift_speed / min(res.speeds):.0f}x the paper's speeds"),
        Row("Fig 14", "meniscus stiffness at the goal, K_xx/c", "not given", wall.stiffness_rate, "1/s",
            f"position dependence: adds to the loop's proportional rate k_p = {hand['kp']:g}/s (hand) or {tuned_kp:g}/s (tuned), i.e. "
            f"{wall.stiffness_rate / hand['kp'] * 100:.0f} % / {wall.stiffness_rate / tuned_kp * 100:.0f} %: a small change of the effective plant"),
        Row("Fig 14", "meniscus force gradient along the last 1 mm of the path", "not given", wall.force_gradient_along_path * 1e6, "nN/mm",
            "a fixed-gain PI loop lags a ramping load by v·(dF/ds)/(c·k_i): with the hand k_i = "
            f"{hand['ki']:g}/s² that is " + " / ".join(f"{x * 1e6:.0f}" for x in lag) + " µm at 35 / 44 / 58 µm/s during the approach: the scale of the PID's error at arrival, which then decays slowly"),
    ]  # fmt: skip


def _claim(controller: str, sse: float | str, fitted: str | None = None) -> Claim:
    """One SSE against the paper's for that controller (its stated tolerance)."""
    p = paper.FIG15_PAPER_SSE_UM[controller]
    if controller == "anpid":
        return judge(p, sse, atol=ANPID_ATOL_UM, fitted=fitted)
    return judge(p, sse, rtol=PID_RTOL, fitted=fitted)


def _speeds(speeds: Sequence[float], agg: str = "max") -> str:
    """``"max over 35–58 µm/s"`` (``"at 58 µm/s"`` for one speed) for a label."""
    lo, hi = (v * 1e6 for v in (min(speeds), max(speeds)))
    return f"at {lo:.0f} µm/s" if lo == hi else f"{agg} over {lo:.0f}–{hi:.0f} µm/s"


def _seeds(res: Result) -> int:
    """Noise seeds per speed of the Fig 15 runs (every run's batch is speeds × seeds)."""
    return res.runs[NORMALIZED_RUN].batch // len(res.speeds)


_SSE_KINDS = (
    ("anpid", ("hand", "hand_normalized", "tuned"), max),
    ("pid", ("hand", "tuned"), min),
)
"""Per controller of the SSE rows: its gain sets and how its SSE over the speeds is
compared (the paper: the A-NPID's at every speed, the PID's in its best case)."""


def _sse_label(controller: str, gains: str) -> str:
    """The start of an SSE row's label: controller and gain file."""
    if controller == "anpid":
        return f"A-NPID SSE, {GAIN_LABELS[gains]}"
    return f"PID SSE, linear part of anpid_{gains}.json"


def _sse_rows(res: Result) -> list[Row]:
    rows, psse = res.rows, paper.FIG15_PAPER_SSE_UM
    n = _seeds(res)
    # the set-up every SSE row shares: scene, speeds and noise seeds (mean over them)
    where = f"{res.scene.name} scene, " + (
        "one noise seed" if n == 1 else f"mean of {n} noise seeds"
    )
    out = []
    for sc in dict.fromkeys(r.scenario for r in rows):
        for men, tag in ((True, ""), (False, ", no meniscus")):
            for kind, gain_sets, agg in _SSE_KINDS:
                for gains in gain_sets:
                    r = find_row(rows, sc, gains, kind, men)
                    if r is None:
                        continue
                    v = _fmt(r, agg)
                    out.append(Row("Fig 15", f"{_sse_label(kind, gains)}, {sc}{tag}, {where} ({_speeds(r.speeds, agg.__name__)})",
                                   psse[kind] if men else "—", v, "µm", per_speed_note(r),
                                   _claim(kind, v) if men else judge(None, v)))  # fmt: skip
    return out


def _study_rows(res: Result) -> list[Row]:
    # both side studies run the paper model on one noise seed (their default, seed 0)
    out = []
    psse = paper.FIG15_PAPER_SSE_UM
    sp_txt = _speeds(res.speeds)
    for st, ki, sp, sa in res.gap:
        if (st, ki) == (1.0, res.hand["ki"]):
            continue
        cond = f"meniscus x{st:g}, initial k_i = {ki:g}/s²"
        # the counterfactual was picked to bring the PID to the paper's level: a fit of the
        # PID's SSE, under which the A-NPID's is a prediction
        fitted = f"the {cond} of this counterfactual, to the paper's PID SSE"
        note = ("per speed PID " + " / ".join(f"{x:.3g}" for x in sp) + ", A-NPID "
                + " / ".join(f"{x:.2g}" for x in sa) + " µm (fig15_gap_conditions.csv)")  # fmt: skip
        for name, key, v, why in (
            ("PID", "pid", max(sp), fitted),
            ("normalised A-NPID", "anpid", max(sa), None),
        ):
            out.append(Row("Fig 15", f"{name} SSE, {cond}, paper model, {res.scene.name} scene, one noise seed ({sp_txt})",
                           psse[key], float(v), "µm", note, _claim(key, float(v), why)))  # fmt: skip
    if res.sensitivity:
        sens = res.sensitivity
        lo, hi = min(min(s) for _, _, s in sens), max(max(s) for _, _, s in sens)
        rng = f"{lo:.2g}–{hi:.2g}"
        out.append(Row("Fig 15", f"A-NPID SSE, normalised MIT rule: range over {SENSITIVITY_RANGE}, paper model, {res.scene.name} scene, one noise seed", "—", rng, "µm",
                       "meniscus on, the three speeds (fig15_normalized_sensitivity.csv): the result does not hinge on the chosen γ, α",
                       judge(None, rng)))  # fmt: skip
    return out


def _notes(res: Result) -> str:
    rows, wall, hand, gap_rows = res.rows, res.wall, res.hand, res.gap

    def pick(*key: Any, men: bool = True) -> Fig15Row | None:
        return find_row(rows, "paper model", *key, men)

    pm = {k: pick(*k) for k in (("hand", "pid"), ("hand", "anpid"), ("hand_normalized", "anpid"), ("tuned", "pid"), ("tuned", "anpid"))}  # fmt: skip
    pm_off = {k: pick(*k, men=False) for k in (("hand", "pid"), ("hand_normalized", "anpid"))}
    _p, _a = pm[("hand", "pid")], pm[("hand_normalized", "anpid")]
    scale = res.scale
    ki_end, kp_bound = res.normalized_adaptation
    gap = ("n/a" if _p is None or _a is None else
           " / ".join(f"{x / y:.0f}x" for x, y in zip(_p.sse_um, _a.sse_um, strict=True)) + " at "
           + " / ".join(f"{v * 1e6:.0f}" for v in _p.speeds) + " µm/s")  # fmt: skip
    rng = sse_range
    psse = paper.FIG15_PAPER_SSE_UM
    tuned_kp = float(res.tuned["kp"])
    fps = Sampling().fps
    k_paper = 1.0 / scale  # m/s per A of the paper's plant (loop unit = 1/scale A)
    step = paper.MAX_CURRENT / 255
    cf = physical_core_factor()
    scenarios = list(dict.fromkeys(r.scenario for r in rows if r.meniscus))

    good = [sc for sc in scenarios if normalized_beats_pid(rows, sc)]
    holds = f"{len(good)} of {len(scenarios)} plant variants" + (
        "" if len(good) == len(scenarios) else
        " (not in: " + "; ".join(sc for sc in scenarios if sc not in good) + ")"
    )  # fmt: skip

    def runaway(g1: str, k1: str, g2: str, k2: str) -> str:
        bad = []
        for sc in scenarios:
            kinds = [n for g, k, n in ((g1, k1, "PID"), (g2, k2, "A-NPID"))
                     if (r := find_row(rows, sc, g, k)) is not None and is_runaway(r)]  # fmt: skip
            if kinds:
                bad.append(f"{sc} ({' and '.join(kinds)})")
        return "; ".join(bad) if bad else "no variant"

    def worst(g1: str, k1: str, g2: str, k2: str) -> str:
        cand = [(max(r.sse_um), sc) for sc in scenarios for g, k in ((g1, k1), (g2, k2))
                if (r := find_row(rows, sc, g, k)) is not None and not is_runaway(r)]  # fmt: skip
        return f"{max(cand)[0]:.3g} µm ({max(cand)[1]})" if cand else "n/a"

    ki_swing: tuple[str, float] = ("n/a", float("nan"))
    if (excursion := res.mit_ki_excursion) is not None:
        t_far, peak = excursion
        ki_swing = (f"{t_far:.0f} s" if np.isfinite(t_far) else "never (within the run)", peak)
    return f"""**A fair test of the paper's claim.** The paper's PID is its A-NPID with "only the PID gains left", so the PID here
uses the *same* k_p, k_i, k_d (and derivative filter) as the A-NPID starts from; both run on the same noise. The hand gains
are those of Fig 8 (chosen there to give the paper's test-A ISE), not chosen for this figure.

**What the meniscus does in our model.** At the goal it is a force of {np.linalg.norm(wall.force) * 1e9:.2f} nN toward the
centre (a {wall.drift_speed * 1e3:.2f} mm/s drift if uncompensated). Its position dependence is a spring of K/c =
{wall.stiffness_rate:.2f}/s, small against the loop's k_p, so a fixed-gain loop sees nearly the same plant at the wall as in
the middle; what matters is the *load*, which grows by {wall.force_gradient_along_path * 1e6:.2f} nN per mm along the
approach. Integral action rejects a constant load exactly, and a ramping load leaves the lag v·(dF/ds)/(c·k_i) (grows with
the speed), which decays only with the loop's slow root ≈ k_i/k_p after the particle stops.

**Result (paper model, meniscus on, 35–58 µm/s).** PID with the A-NPID's initial (hand) gains: {rng(pm[("hand", "pid")])}
(no meniscus: {rng(pm_off[("hand", "pid")])}). A-NPID with the paper's MIT rule, same gains: {rng(pm[("hand", "anpid")])}:
*worse* than the PID, because the un-normalised rule's adaptation speed grows with the signal level (Åström & Wittenmark §5.3)
and near the wall the integral sensitivity σ_i is large: k_i leaves ±50 % of its start after {ki_swing[0]}
and reaches {ki_swing[1]:.2g}x its initial value, the loop goes into a growing oscillation (`fig15_gains.png`) and the goal is not held. A-NPID with the **normalised MIT rule** (`ANPID(adaptation="normalized")`, `data/gains/anpid_hand_normalized.json`;
not in the paper), same initial gains: {rng(pm[("hand_normalized", "anpid")])} (no meniscus: {rng(pm_off[("hand_normalized", "anpid")])}).
What the adaptation does (`fig15_gains_normalized.png`, 35 µm/s): k_i rises from {hand["ki"]:g} to {ki_end:.2g}/s² ({ki_end / hand["ki"]:.0f}x) and the
loop ends as a much faster PI loop; k_p does *not* settle but chatters between 0 and its bound during the approach (at a
bound {kp_bound:.0%} of the time: the sign of e_m·σ_p keeps flipping, and the normalised step is large); on a rig that chatter
would be visible as jerky motion. Its SSE against γ and α is in the rows below. So with a *working* adaptation the
direction of the paper's claim is reproduced (PID/A-NPID ratio {gap}, the PID's SSE growing with the speed); the
normalised A-NPID's SSE is below the hand PID's at every speed in {holds}. But the gap is {gap}, not the
paper's {psse["pid"]:g}/{psse["anpid"]:g} ≈ {psse["pid"] / psse["anpid"]:.0f}x, and it is *mostly not a meniscus effect*: without the meniscus the same PID still sits at {rng(pm_off[("hand", "pid")])}, because
its slow integrator (slow root ≈ {hand["ki"] / hand["kp"]:.2g}/s) has not settled in the 3 s at the goal. A PID tuned for the loop (Fig 8C's tuned
linear part): {rng(pm[("tuned", "pid")])}, as good as any A-NPID; the tuned A-NPID (paper's rule): {rng(pm[("tuned", "anpid")])}.
The tuned gains sit close to the stability limit of the 30 fps, one-frame-latency loop (k_p·dt ≈ {tuned_kp / fps:.2g}): the
tuned controllers run away (or sit above {RUNAWAY_UM:g} µm) in {runaway("tuned", "pid", "tuned", "anpid")}; the hand PID and the
normalised A-NPID in {runaway("hand", "pid", "hand_normalized", "anpid")}. Otherwise the largest SSE of the tuned controllers is
{worst("tuned", "pid", "tuned", "anpid")}, of the hand PID and normalised A-NPID {worst("hand", "pid", "hand_normalized", "anpid")}.

**Actuator quantisation.** With the paper's μr = 100 the plant gain is ≈ {k_paper:.2g} m/s per A, so one 8-bit PWM step ({step * 1e3:.2g} mA) is
≈ {k_paper * step * 1e3:.2g} mm/s: every controller hunts between levels (the SSE of the 8-bit PWM rows; the adaptive one no better). At the
physically estimated core factor (≈ {cf:.2g}x, `magcarrier.physics.iron_core`) a step is ≈ {k_paper * step * (cf / 100) ** 2 * 1e6:.2g} µm/s and harmless.

**What the paper's gap (PID ≈ 150 µm, A-NPID ≈ 4 µm) would need.** In our model a fixed-gain PID with working integral
action cannot keep 150 µm at a static load; it can lag that much behind a load that keeps growing as it arrives. The rows
"meniscus x…" (`gap_conditions`) show the two ways to get there while the normalised A-NPID, started from the same gains,
stays at {rng(pm[("hand_normalized", "anpid")])} with the meniscus on: (i) a PID integrator ≈ {hand["ki"] / min(GAP_KIS):.0f}x slower than our hand gains (k_i = {min(GAP_KIS):g}/s² with k_p = {hand["kp"]:g}/s: PID
{_gap_txt(gap_rows, 1.0, min(GAP_KIS))}), i.e. initial gains that are poor for the wall, or an observation window shorter than the PID's settling
time; (ii) a meniscus load ≈ {max(GAP_STRENGTHS):g}x ours near the goal (PID {_gap_txt(gap_rows, max(GAP_STRENGTHS), hand["ki"])}), e.g. a lower contact angle, a goal
closer to the contact line, or a steeper ("sudden") inclination than the capillary profile; (iii) a non-smooth force the integrator cannot follow, e.g. pinning/stick–slip of the floating
particle at the contact line; or (iv) actuation so coarse that the PID limit-cycles (μr = 100 with 8-bit PWM) while the
A-NPID, unlike ours, does not. None of these is described in the paper. Meniscus physics and magnitude:
`magcarrier.control.disturbances`. Full model: force from the four-coil actuation map, allocation with cross terms."""


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 15.

    Parameters
    ----------
    res : Result
        Must hold the ``"paper model"`` scenario's ``hand_normalized`` A-NPID run with
        the meniscus on (the notes quote its adapted gains).

    Returns
    -------
    rows : list of Row
        The meniscus at the goal (nN, 1/s, nN/mm), SSE per scenario, gain set and
        controller (µm, beside the paper's 4 µm A-NPID / 150 µm PID; ``"runaway"``
        where the loop is unstable), and the side studies.
    notes : str
        Markdown notes quoting the key numbers.

    Raises
    ------
    ParameterError
        When the run the notes need is missing.
    """
    key = NORMALIZED_RUN
    require(key in res.runs, "res.runs", sorted(res.runs), f"must contain {key!r}")
    out = _meniscus_rows(res) + _sse_rows(res) + _study_rows(res)
    return out, _notes(res)


def figures(res: Result) -> dict[str, Figure]:
    """``fig15_sse`` (SSE vs speed per scenario), ``fig15_tracks`` (the three hand-gain
    controllers at the slowest speed) and the A-NPID gains of both rules (``fig15_gains``,
    ``fig15_gains_normalized``)."""
    from magcarrier.plotting.gains import plot_gains
    from magcarrier.plotting.steady_state import plot_fig15_sse, plot_fig15_tracks

    v = f"{res.speeds[0] * 1e6:.0f} µm/s"
    out = {"fig15_sse": plot_fig15_sse(res.rows, paper.FIG15_PAPER_SSE_UM, RUNAWAY_UM)}
    panels = [
        (res.runs[f"paper model/{g}/{k}/on"], f"{name}, {v}, meniscus on")
        for g, k, name in (
            ("hand", "pid", "PID (A-NPID's initial gains)"),
            ("hand", "anpid", "A-NPID, paper's MIT rule"),
            ("hand_normalized", "anpid", "A-NPID, normalised MIT rule"),
        )
        if f"paper model/{g}/{k}/on" in res.runs
    ]
    if panels:
        out["fig15_tracks"] = plot_fig15_tracks(res.scene, panels)
    for g, rule, stem in (
        ("hand", "paper's MIT rule", "fig15_gains"),
        ("hand_normalized", "normalised MIT rule", "fig15_gains_normalized"),
    ):
        key = f"paper model/{g}/anpid/on"
        if key in res.runs:
            title = f"A-NPID gains, hand, {rule} (paper model, meniscus on, {v})"
            out[stem] = plot_gains(res.runs[key], res.scale, title=title)
    return out
