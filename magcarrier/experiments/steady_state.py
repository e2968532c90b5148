"""Fig 15: steady-state error near the wall, PID vs A-NPID — experiment, tables, report rows.

:func:`run` runs :func:`magcarrier.experiments.control_runs.fig15` with the sensitivity
and gap-condition studies (or their quick versions); :func:`tables` gives the CSV
columns, :func:`summary` a printable digest, and :func:`section` the report rows
(beside :data:`magcarrier.experiments.control_runs.FIG15_PAPER_SSE_UM`) and the notes of
the ``08_steady_state`` notebook.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.control.simulator import SimResult, System
from magcarrier.experiments.control_runs import (
    FIG15_PAPER_SSE_UM,
    FIG15_SPEEDS,
    Fig15Row,
    WallMeniscus,
    default_scenarios,
    fig15,
    gain_set,
    gap_conditions,
    normalized_sensitivity,
    wall_meniscus,
)
from magcarrier.plotting.control import RUNAWAY_UM
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int

__all__ = [
    "GAIN_LABELS",
    "RUNAWAY_UM",
    "SteadyStateResult",
    "find_row",
    "is_runaway",
    "per_speed_note",
    "run",
    "section",
    "sse_range",
    "summary",
    "tables",
]

GAIN_LABELS = {
    "hand": "hand gains, paper's MIT rule",
    "hand_normalized": "hand gains, normalised MIT rule",
    "tuned": "tuned gains",
}
"""Report wording of each gain set of :data:`~magcarrier.experiments.control_runs.FIG15_GAIN_SETS`."""

TUNED_KP_LOOP = 24.0
"""The tuned gain set's k_p in loop units, 1/s (rounded, as quoted in the notes)."""

PAPER_GAP_SSE_UM = "150 / 4"
"""The paper's PID / A-NPID SSE (µm), as a report cell."""

SENSITIVITY_RANGE = "γ x0.2–5 and α = 1e-14–1e-10 m²"
"""The γ and α ranges of :func:`~magcarrier.experiments.control_runs.normalized_sensitivity`."""

GAP_STRENGTHS = (1.0, 3.0)
"""Meniscus strengths of the full run's gap-condition study."""

GAP_KIS = (0.2, 0.05)
"""Initial k_i (loop units, 1/s²) of the full run's gap-condition study."""

Sensitivity = list[tuple[float, float, tuple[float, ...]]]
Gap = list[tuple[float, float, tuple[float, ...], tuple[float, ...]]]


@dataclass(frozen=True, eq=False)
class SteadyStateResult:
    """Everything the ``08_steady_state`` notebook reports.

    Parameters
    ----------
    scene : Scene
        The wall-goal scene.
    path : ndarray, shape (n, 2)
        Its planned path, m.
    rows : list of Fig15Row
        SSE per configuration (µm).
    runs : dict of str to SimResult
        The runs, keyed ``"<scenario>/<gains>/<controller>/<on|off>"``.
    sensitivity : list of (float, float, tuple of float)
        ``(γ scale, α m², SSE µm per speed)`` (empty in quick mode).
    gap : list of (float, float, tuple of float, tuple of float)
        ``(meniscus strength, k_i 1/s², PID SSE µm, A-NPID SSE µm per speed)`` (empty in quick mode).
    wall : WallMeniscus
        The meniscus at the goal in closed-form terms.
    scale : float
        The paper system's output scale (A per loop unit).
    speeds : tuple of float
        The speeds of the SSE rows, m/s.
    """

    scene: Any
    path: NDArray[np.float64]
    rows: list[Fig15Row]
    runs: dict[str, SimResult]
    sensitivity: Sensitivity
    gap: Gap
    wall: WallMeniscus
    scale: float
    speeds: tuple[float, ...] = FIG15_SPEEDS

    @property
    def hand(self) -> dict[str, Any]:
        """The hand gain set's linear part (loop units)."""
        return gain_set("hand", "pid")

    @property
    def ramp_lag(self) -> NDArray[np.float64]:
        """Lag of the hand-gain PI loop behind the ramping meniscus load at each of
        :data:`FIG15_SPEEDS`, m, shape (3,)."""
        return self.wall.ramp_lag(np.array(FIG15_SPEEDS), self.hand["ki"])


def run(*, quick: bool = False, n_seeds: int = 5) -> SteadyStateResult:
    """Run Fig 15 (and, unless ``quick``, the sensitivity and gap-condition studies).

    Parameters
    ----------
    quick : bool
        Small run for tests: 58 µm/s only, the two hand gain sets, 1 s at the goal,
        the quick scenarios, one seed, no side studies.
    n_seeds : int
        Noise seeds per speed of the full run (≥ 1; the SSE is their mean).

    Returns
    -------
    SteadyStateResult

    Raises
    ------
    ParameterError
        When ``n_seeds`` < 1.
    """
    require_int("n_seeds", n_seeds, minimum=1)
    if quick:
        speeds: tuple[float, ...] = (58e-6,)
        scene, path, rows, runs = fig15(
            speeds=speeds,
            gain_sets=("hand", "hand_normalized"),
            settle_time=1.0,
            scenarios=default_scenarios(quick=True),
        )
        sens: Sensitivity = []
        gap: Gap = []
    else:
        speeds = FIG15_SPEEDS
        scene, path, rows, runs = fig15(n_seeds=n_seeds)
        sens = normalized_sensitivity()
        gap = gap_conditions(strengths=GAP_STRENGTHS, kis=GAP_KIS)
    scale = System.build("paper").output_scale
    return SteadyStateResult(scene, path, rows, runs, sens, gap, wall_meniscus(), scale, speeds)


def find_row(
    rows: Sequence[Fig15Row], scenario: str, gains: str, controller: str, meniscus: bool = True
) -> Fig15Row | None:
    """The row of one configuration.

    Parameters
    ----------
    rows : sequence of Fig15Row
    scenario, gains, controller : str
        Scenario label, gain set (``"hand"``, ``"hand_normalized"``, ``"tuned"``) and
        controller (``"pid"`` or ``"anpid"``).
    meniscus : bool
        Meniscus on or off.

    Returns
    -------
    Fig15Row or None
        ``None`` when that configuration was not run.
    """
    for r in rows:
        if (r.scenario, r.gains, r.controller, r.meniscus) == (
            scenario,
            gains,
            controller,
            meniscus,
        ):
            return r
    return None


def is_runaway(row: Fig15Row) -> bool:
    """Whether the loop ran away.

    Parameters
    ----------
    row : Fig15Row

    Returns
    -------
    bool
        ``True`` when any run diverged or any SSE exceeds :data:`RUNAWAY_UM` (µm).
    """
    return any(row.diverged) or max(row.sse_um) > RUNAWAY_UM


def _fmt(row: Fig15Row, agg: Callable[[Sequence[float]], float]) -> float | str:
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
    for a, b, sp, _ in gap:
        if (a, b) == (strength, ki):
            return "–".join(f"{x:.0f}" for x in (min(sp), max(sp))) + " µm"
    return "n/a"


def tables(res: SteadyStateResult) -> dict[str, dict[str, NDArray]]:
    """CSV columns: SSE per configuration and speed, and (full run) the side studies.

    Parameters
    ----------
    res : SteadyStateResult

    Returns
    -------
    dict
        ``fig15_sse`` (µm/s, µm, mm²·s) and, when present,
        ``fig15_normalized_sensitivity`` and ``fig15_gap_conditions`` (µm).
    """
    cols: dict[str, list] = {k: [] for k in ("speed_um_per_s", "scenario", "gains", "controller", "meniscus",
                                              "sse_um", "sse_sd_um", "ise_mm2s", "reached", "diverged")}  # fmt: skip
    for r in res.rows:
        for v, s, sd, i, ok, d in zip(
            r.speeds, r.sse_um, r.sse_sd_um, r.ise_mm2s, r.reached, r.diverged, strict=True
        ):
            for k, val in zip(
                cols,
                (v * 1e6, r.scenario, r.gains, r.controller, r.meniscus, s, sd, i, ok, d),
                strict=True,
            ):
                cols[k].append(val)  # fmt: skip
    out: dict[str, dict[str, NDArray]] = {"fig15_sse": {k: np.array(v) for k, v in cols.items()}}
    sens, gap = res.sensitivity, res.gap
    if sens:
        out["fig15_normalized_sensitivity"] = {
            "gamma_scale": np.array([g for g, _, _ in sens]),
            "alpha_m2": np.array([a for _, a, _ in sens]),
            **{f"sse_um_{v * 1e6:.0f}um_per_s": np.array([s[i] for _, _, s in sens]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    if gap:
        out["fig15_gap_conditions"] = {
            "meniscus_strength": np.array([r[0] for r in gap]),
            "ki_loop_per_s2": np.array([r[1] for r in gap]),
            **{f"pid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[2][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
            **{f"anpid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[3][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    return out


def summary(res: SteadyStateResult) -> str:
    """A printable digest of the run.

    Parameters
    ----------
    res : SteadyStateResult

    Returns
    -------
    str
        One line on the meniscus at the goal (nN, mm/s, 1/s, nN/mm, µm), one per SSE row
        (µm ± standard deviation over the seeds), one per side-study point.
    """
    wall = res.wall
    lines = [
        f"meniscus at the goal: |F| = {np.linalg.norm(wall.force) * 1e9:.2f} nN, drift {wall.drift_speed * 1e3:.2f} mm/s, "
        f"K_xx/c = {wall.stiffness_rate:.3f} 1/s, dF/ds = {wall.force_gradient_along_path * 1e3:.3g} nN/mm, "
        f"ramp lag {np.round(res.ramp_lag * 1e6, 1)} µm"
    ]  # fmt: skip
    for r in res.rows:
        lines.append(f"{r.scenario[:46]:46s} {r.gains:16s} {r.controller:6s} {'on ' if r.meniscus else 'off'} "
                     f"{np.round(r.sse_um, 2)} ± {np.round(r.sse_sd_um, 2)}")  # fmt: skip
    for g, a, s in res.sensitivity:
        lines.append(f"normalised A-NPID, gamma x {g} alpha {a} {np.round(s, 2)}")
    for st, ki, sp, sa in res.gap:
        lines.append(
            f"meniscus x{st:g}, k_i {ki:g}: PID {np.round(sp, 1)}  normalised A-NPID {np.round(sa, 2)}"
        )
    return "\n".join(lines)


def _meniscus_rows(res: SteadyStateResult) -> list[Row]:
    wall, hand, lag = res.wall, res.hand, res.ramp_lag
    return [
        Row("Fig 14", "meniscus force at the goal (0.6 mm from the wall)", "not given", float(np.linalg.norm(wall.force) * 1e9), "nN",
            f"down-slope apparent weight on the capillary profile; uncompensated it would drift the particle at {wall.drift_speed * 1e3:.2f} mm/s, "
            f"15–25x the paper's speeds"),
        Row("Fig 14", "meniscus stiffness at the goal, K_xx/c", "not given", wall.stiffness_rate, "1/s",
            f"position dependence: adds to the loop's proportional rate k_p = {hand['kp']:g}/s (hand) or {TUNED_KP_LOOP:g}/s (tuned), i.e. "
            f"{wall.stiffness_rate / hand['kp'] * 100:.0f} % / {wall.stiffness_rate / TUNED_KP_LOOP * 100:.0f} %: a small change of the effective plant"),
        Row("Fig 14", "meniscus force gradient along the last 1 mm of the path", "not given", wall.force_gradient_along_path * 1e6, "nN/mm",
            "a fixed-gain PI loop lags a ramping load by v·(dF/ds)/(c·k_i): with the hand k_i = "
            f"{hand['ki']:g}/s² that is " + " / ".join(f"{x * 1e6:.0f}" for x in lag) + " µm at 35 / 44 / 58 µm/s during the approach: the scale of the PID's error at arrival, which then decays slowly"),
    ]  # fmt: skip


def _sse_rows(res: SteadyStateResult) -> list[Row]:
    rows, paper = res.rows, FIG15_PAPER_SSE_UM
    out = []
    for sc in dict.fromkeys(r.scenario for r in rows):
        for men, tag, agg_a, agg_p in (
            (True, "", "max over speeds", "min over speeds"),
            (False, ", no meniscus", "max", "min"),
        ):
            for gains in ("hand", "hand_normalized", "tuned"):
                a = find_row(rows, sc, gains, "anpid", men)
                if a is not None:
                    out.append(Row("Fig 15", f"A-NPID SSE, {GAIN_LABELS[gains]}, {sc}{tag} ({agg_a})",
                                   paper["anpid"] if men else "—", _fmt(a, max), "µm", per_speed_note(a)))  # fmt: skip
            for gains in ("hand", "tuned"):
                p = find_row(rows, sc, gains, "pid", men)
                if p is not None:
                    out.append(Row("Fig 15", f"PID SSE, linear part of the {gains} gains, {sc}{tag} ({agg_p})",
                                   paper["pid"] if men else "—", _fmt(p, min), "µm", per_speed_note(p)))  # fmt: skip
    return out


def _study_rows(res: SteadyStateResult) -> list[Row]:
    out = []
    for st, ki, sp, sa in res.gap:
        if (st, ki) == (1.0, res.hand["ki"]):
            continue
        out.append(Row("Fig 15", f"PID / normalised A-NPID SSE with meniscus x{st:g}, initial k_i = {ki:g}/s² (max over speeds)", PAPER_GAP_SSE_UM,
                       f"{max(sp):.3g} / {max(sa):.2g}", "µm", "paper model; per speed PID " + " / ".join(f"{x:.3g}" for x in sp)
                       + ", A-NPID " + " / ".join(f"{x:.2g}" for x in sa) + " µm (fig15_gap_conditions.csv)"))  # fmt: skip
    if res.sensitivity:
        sens = res.sensitivity
        lo, hi = min(min(s) for _, _, s in sens), max(max(s) for _, _, s in sens)
        out.append(Row("Fig 15", f"A-NPID SSE, normalised MIT rule: range over {SENSITIVITY_RANGE}", "—", f"{lo:.2g}–{hi:.2g}", "µm",
                       "paper model, meniscus on, the three speeds (fig15_normalized_sensitivity.csv): the result does not hinge on the chosen γ, α"))  # fmt: skip
    return out


def _notes(res: SteadyStateResult) -> str:
    rows, wall, hand, gap_rows = res.rows, res.wall, res.hand, res.gap

    def pick(*key: Any, men: bool = True) -> Fig15Row | None:
        return find_row(rows, "paper model", *key, men)

    pm = {k: pick(*k) for k in (("hand", "pid"), ("hand", "anpid"), ("hand_normalized", "anpid"), ("tuned", "pid"), ("tuned", "anpid"))}  # fmt: skip
    pm_off = {k: pick(*k, men=False) for k in (("hand", "pid"), ("hand_normalized", "anpid"))}
    _p, _a = pm[("hand", "pid")], pm[("hand_normalized", "anpid")]
    g = res.runs["paper model/hand_normalized/anpid/on"].gains
    scale = res.scale
    ki_end = float(g["ki"][-1, 0, 0] / scale)
    kp_lo, kp_hi = 0.0, gain_set("hand_normalized")["gain_max"]
    kp_bound = float(
        np.mean((g["kp"][:, 0] / scale <= kp_lo + 1e-9) | (g["kp"][:, 0] / scale >= kp_hi - 1e-9))
    )
    gap = ("n/a" if _p is None or _a is None else
           " / ".join(f"{x / y:.0f}x" for x, y in zip(_p.sse_um, _a.sse_um, strict=True)) + " at "
           + " / ".join(f"{v * 1e6:.0f}" for v in _p.speeds) + " µm/s")  # fmt: skip
    rng = sse_range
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
and near the wall the integral sensitivity σ_i is large: after ≈ 50 s k_i starts to swing between 0 and over 10x its
initial value, the loop goes into a growing oscillation (`fig15_gains.png`) and the goal is not held. A-NPID with the **normalised MIT rule** (`ANPID(adaptation="normalized")`, `data/gains/anpid_hand_normalized.json`;
not in the paper), same initial gains: {rng(pm[("hand_normalized", "anpid")])} (no meniscus: {rng(pm_off[("hand_normalized", "anpid")])}).
What the adaptation does (`fig15_gains_normalized.png`, 35 µm/s): k_i rises from {hand["ki"]:g} to {ki_end:.2g}/s² ({ki_end / hand["ki"]:.0f}x) and the
loop ends as a much faster PI loop; k_p does *not* settle but chatters between 0 and its bound during the approach (at a
bound {kp_bound:.0%} of the time: the sign of e_m·σ_p keeps flipping, and the normalised step is large); on a rig that chatter
would be visible as jerky motion. The SSE is robust to γ and α (row below). So with a *working* adaptation the
direction of the paper's claim is reproduced (PID/A-NPID ratio {gap}, the PID's SSE growing with the speed), and it
survives the full four-coil model, the physical core factor with 8-bit PWM, ±30 % force mismatch and the rig-like
combination (25 fps, two frames of latency, 3 µm noise), see the rows. But the gap is {gap}, not the
paper's 150/4 ≈ 40x, and it is *mostly not a meniscus effect*: without the meniscus the same PID still sits at {rng(pm_off[("hand", "pid")])}, because
its slow integrator (slow root ≈ 0.1/s) has not settled in the 3 s at the goal. A PID tuned for the loop (Fig 8C's tuned
linear part): {rng(pm[("tuned", "pid")])}, as good as any A-NPID; the tuned A-NPID (paper's rule): {rng(pm[("tuned", "anpid")])}.
The tuned gains sit close to the stability limit of the 30 fps, one-frame-latency loop (k_p·dt ≈ 0.8): with the true force
30 % above the model both tuned controllers go unstable, and in the rig-like case (two frames of latency) both limit-cycle
with ≈ 0.5 mm, while the hand PID and the normalised A-NPID stay fine.

**Actuator quantisation.** With the paper's μr = 100 the plant gain is ≈ 1.8 m/s per A, so one 8-bit PWM step (7.8 mA) is
≈ 14 mm/s: every controller hunts between levels with an SSE of hundreds of µm (the adaptive one no better). At the
physically estimated core factor (≈ 5.7x, `magcarrier.physics.iron_core`) a step is ≈ 46 µm/s and harmless.

**What the paper's gap (PID ≈ 150 µm, A-NPID ≈ 4 µm) would need.** In our model a fixed-gain PID with working integral
action cannot keep 150 µm at a static load; it can lag that much behind a load that keeps growing as it arrives. The rows
"meniscus x…" (`gap_conditions`) show the two ways to get there while the normalised A-NPID, started from the same gains,
stays at ≈ 1 µm: (i) a PID integrator ≈ 4x slower than our hand gains (k_i = 0.05/s² with k_p = 2/s: PID
{_gap_txt(gap_rows, 1.0, 0.05)}), i.e. initial gains that are poor for the wall, or an observation window shorter than the PID's settling
time; (ii) a meniscus load ≈ 3x ours near the goal (PID {_gap_txt(gap_rows, 3.0, hand["ki"])}), e.g. a lower contact angle, a goal
closer to the contact line, or a steeper ("sudden") inclination than the capillary profile; (iii) a non-smooth force the integrator cannot follow, e.g. pinning/stick–slip of the floating
particle at the contact line; or (iv) actuation so coarse that the PID limit-cycles (μr = 100 with 8-bit PWM) while the
A-NPID, unlike ours, does not. None of these is described in the paper. Meniscus physics and magnitude:
`magcarrier.control.disturbances`. Full model: force from the four-coil actuation map, allocation with cross terms."""


def section(res: SteadyStateResult) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 15.

    Parameters
    ----------
    res : SteadyStateResult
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
    key = "paper model/hand_normalized/anpid/on"
    require(key in res.runs, "res.runs", sorted(res.runs), f"must contain {key!r}")
    out = _meniscus_rows(res) + _sse_rows(res) + _study_rows(res)
    return out, _notes(res)
