"""Report section of the MPC comparison: rows per test, controller and metric, paired
differences over plant draws, the wall start, the simulated-rig runs; the rankings.

Presents :class:`magcarrier.experiments.mpc_comparison.Result`; which controller is lower
is decided in the experiment (:func:`~magcarrier.experiments.mpc_comparison.rankings`:
a resolved paired interval), the sentences saying it here. The paper's MPC is future
work, so no row has a paper value; the rows that make a claim (the MPC against the PID
at the wall, the wall start, the rig runs) carry it as *beyond the paper*, with the
evidence they rest on: the model, or the simulated rig as the datasets' ``meta.json``
says (:func:`magcarrier.reporting.claims.evidence_of`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from magcarrier.experiments import mpc_comparison as mc
from magcarrier.reporting.claims import evidence_of, judge
from magcarrier.reporting.labels import (
    Arm,
    display_name,
    draws_text,
    gain_file,
    merge_same,
    prior_name,
    prior_note,
    setup_label,
    where_text,
)
from magcarrier.reporting.numbers import span_text
from magcarrier.reporting.report import Row
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from magcarrier.analysis.statistics import PairedDifference

__all__ = [
    "NAMES",
    "OTHER_PRIOR",
    "arm_name",
    "figures",
    "ranking_lines",
    "rig_lines",
    "section",
    "start_lines",
]

NAMES = {"ise_m2s": "ISE", "sse_m": "SSE", "max_dev_m": "max deviation"}
"""Metric → its name in the rows and on the figure's axes (SSE: the steady-state error)."""

OTHER_PRIOR = "MPC prior"
"""The short name of the study's prior in the labels when it is not the default."""


def arm_name(arm: str) -> str:
    """A controller or wall-start arm as the report names it.

    Parameters
    ----------
    arm : str
        One of :data:`~magcarrier.experiments.mpc_comparison.CONTROLLERS` or
        :data:`~magcarrier.experiments.mpc_comparison.START_ARMS`.

    Returns
    -------
    str
        E.g. ``"A-NPID"``, ``"MPC (start-up zero)"``.
    """
    kind, _, startup = arm.partition(" ")
    return display_name(kind) + (f" (start-up {startup})" if startup else "")


def _arm(arm: str, gains: str, meniscus: bool) -> Arm:
    """An arm with its gain set, as the study builds it (``mpc_comparison._maker``): PID
    the gain file's linear part, A-NPID the whole file, the MPC its defaults and the
    start-up of its disturbance estimate (the wall tests' or ``"frames"``)."""
    kind, _, startup = arm.partition(" ")
    if kind == "mpc":
        startup = startup or (mc.WALL_STARTUP if meniscus else "frames")
        return Arm(display_name(kind), f"defaults, start-up {startup}")
    return Arm(display_name(kind), gain_file(gains, "pid" if kind == "pid" else "anpid"))


def _plant(result: mc.Result, used: int | None = None, which: str = "") -> str:
    """The labels' plant: the prior's short name and the draws (``used`` of them)."""
    p = result.params
    name = prior_name(p.prior, OTHER_PRIOR)
    n = len(result.draws)
    return draws_text(name, n, p.draw_seed, used=None if used == n else used, which=which)


def _setups(result: mc.Result) -> dict[str, tuple[str, float, str, bool]]:
    """Test label → (scene, speed m/s, gain set, meniscus), as the study ran it."""
    return {lb: (scene, v, g, men) for lb, scene, v, g, men in mc.setups(result.params)}


def _diff(d: PairedDifference, metric: str) -> str:
    """``+1.2 µm [0.4, 2.0]``, with ``not resolved`` when the interval holds 0."""
    scale, unit = mc.SCALES[metric]
    if d.degenerate:
        return f"{d.mean * scale:+.3g} {unit} (the same on every draw: no interval)"
    txt = f"{d.mean * scale:+.3g} {unit} [{span_text(d.lo * scale, d.hi * scale, 3, sep=', ')}]"
    return txt if d.resolved else f"{txt}, not resolved"


def _diff_note(
    d: PairedDifference, a: str, b: str, scale: float, *, one_plant: bool = False
) -> str:
    """The interval and its verdict; ``one_plant``: the pairs are noise seeds on one plant,
    so a verdict holds on that plant only."""
    if d.degenerate:
        return "the same difference on every draw: no interval, no claim"
    ci = f"95 % BCa CI {span_text(d.lo * scale, d.hi * scale, 3)}"
    a, b = arm_name(a), arm_name(b)
    if not d.resolved:
        return f"{ci} (holds 0: {a} and {b} not resolved)"
    where = " on this plant (noise seeds, not plant draws)" if one_plant else ""
    return f"{ci}: {a} {'lower' if d.sign < 0 else 'higher'}{where}"


def _by_label(rankings: list[mc.Ranking]) -> dict[str, list[mc.Ranking]]:
    out: dict[str, list[mc.Ranking]] = {}
    for rk in rankings:
        out.setdefault(rk.label, []).append(rk)
    return out


def _head(rk: mc.Ranking) -> str:
    return f"lowest **{arm_name(rk.best)}**" if rk.best else "no controller lower than both others"


def ranking_lines(result: mc.Result) -> list[str]:
    """Per test, a sentence: for each metric the lowest controller (resolved against both
    others) or that none is, with every pair's paired difference; the failed runs; the
    same over the draws on which no controller failed."""
    st = mc.stats(result)
    held = _by_label(mc.rankings(result, held_only=True))
    lines = []
    for label, rks in _by_label(mc.rankings(result)).items():
        parts = []
        for rk in rks:
            pairs = "; ".join(
                f"{arm_name(a)} − {arm_name(b)} {_diff(d, rk.metric)}"
                for (a, b), d in rk.diffs.items()
            )
            parts.append(f"{NAMES[rk.metric]}: {_head(rk)} ({pairs})")
        n = int(st[label]["pid"]["n"])
        failed = ", ".join(
            f"{arm_name(c)} {int(st[label][c]['failed'])}/{n}" for c in mc.CONTROLLERS
        )
        line = f"**{label}** ({result.descriptions[label]}): " + ". ".join(parts)
        line += f". Failed: {failed}."
        if label in held:
            k = held[label][0].diffs["mpc", "pid"].n
            sub = "; ".join(
                f"{NAMES[rk.metric]} {_head(rk)} (MPC − PID {_diff(rk.diffs['mpc', 'pid'], rk.metric)})"
                for rk in held[label]
            )
            line += f" On the {k} draws on which no controller failed: {sub}."
        else:
            line += " Fewer than 2 draws on which no controller failed."
        lines.append(line)
    return lines


def start_lines(result: mc.Result) -> list[str]:
    """The wall start: each arm's mean deviation, its paired difference to the PID over
    every draw and over the draws the PID did not fail, and whether the MPC as compared
    is no worse than the PID there."""
    dev = mc.start_deviation(result)
    p = result.params
    arm = f"mpc {mc.WALL_STARTUP}"

    def paired(diffs: dict[str, PairedDifference]) -> str:
        return "; ".join(f"{arm_name(a)} − PID {_diff(d, 'max_dev_m')}" for a, d in diffs.items())

    means = ", ".join(f"{arm_name(a)} {dev[a].mean() * 1e6:.1f} µm" for a in mc.START_ARMS)
    text = (
        f"Wall start (wall_goal path at {p.wall_speeds[0] * 1e6:.0f} µm/s, largest distance "
        f"to the reference in the first {p.start_time:g} s, {len(result.draws)} plant draws): "
        f"means {means}. Paired against the PID: {paired(mc.start_differences(result))}."
    )
    held = mc.pid_held(result)
    where = held if held is not None and held.sum() >= 2 else None
    diffs = mc.start_differences(result, where)
    if where is not None:
        text += (
            f" On the {int(where.sum())} draws on which the PID did not fail in the wall test "
            f"at that speed (PID {dev['pid'][where].mean() * 1e6:.1f} µm): {paired(diffs)}."
        )
    sub = slice(None) if where is None else where
    pid, zero, used = (float(dev[a][sub].mean()) * 1e6 for a in ("pid", "mpc zero", arm))
    verdict = {-1: "lower than the PID's (resolved)", 1: "higher than the PID's (resolved)"}.get(
        diffs[arm].sign, "not resolved from the PID's"
    )
    text += (
        f" There, with its disturbance estimate started from zero the MPC deviates "
        f"{zero:.1f} µm, {zero / pid:.1f}× the PID's {pid:.1f} µm; with the start-up the "
        f"comparison uses ({mc.WALL_STARTUP}) {used:.1f} µm, {verdict}."
    )
    return [text]


def rig_lines(result: mc.Result) -> list[str]:
    """The simulated-rig runs: what they are, the paired differences by seed, the outcomes."""
    from magcarrier.experiments import mpc_rig

    rig = result.rig
    if rig is None:
        return []
    diffs = mpc_rig.differences(rig)
    n = len(rig.seeds)
    reached = ", ".join(f"{k} {int(v.sum())}/{n}" for k, v in rig.reached.items())
    paired = "; ".join(f"{NAMES[k]} {_diff(d, k)}" for k, d in diffs.items())
    return [
        f"Simulated rig ({', '.join(rig.boards)} board, {mpc_rig.SCENE} scene at "
        f"{mpc_rig.SPEED * 1e6:.0f} µm/s, lockstep, seeds {rig.seeds[0]}–{rig.seeds[-1]}, "
        f"datasets `data/rig/*-{mpc_rig.SCENE}-<controller>-seedNN`): MPC − A-NPID paired by "
        f"seed (noise seeds on one simulated plant, not plant draws: a difference resolved here "
        f"holds on that plant): {paired}. Reached: {reached}."
    ]


def _rows_of_test(result: mc.Result, label: str, st: dict, rks: list[mc.Ranking]) -> list[Row]:
    setups = _setups(result)
    require(label in setups, "label", label, f"a test the study runs, one of {tuple(setups)}")
    scene, speed, gains, men = setups[label]
    where = where_text(scene, speed, meniscus=men)
    plant = _plant(result)
    rows: list[Row] = []
    for c, s in st.items():
        arm = _arm(c, gains, men)
        for k in mc.METRICS:
            _, unit = mc.SCALES[k]
            rows.append(
                Row(label, setup_label(f"mean {NAMES[k]}", arm, plant, where), "—", s[k], unit,
                    f"95 % CI over the draws {span_text(s[k + '_lo'], s[k + '_hi'], 3)}")
            )  # fmt: skip
        rows.append(
            Row(label, setup_label("failed runs", arm, plant, where), "—", s["failed"],
                f"of {int(s['n'])}",
                f"95 % CI {s['failed_lo'] * 100:.0f}–{s['failed_hi'] * 100:.0f} %")
        )  # fmt: skip
    wall = label.startswith("Fig 15")
    for rk in rks:
        scale, unit = mc.SCALES[rk.metric]
        for (a, b), d in rk.diffs.items():
            claim = None
            if wall and (a, b) == ("mpc", "pid") and not d.degenerate:
                claim = judge(None, d.mean * scale)
            text = setup_label(
                f"paired {NAMES[rk.metric]} difference",
                (_arm(a, gains, men), _arm(b, gains, men)),
                _plant(result, d.n),
                where,
            )
            rows.append(
                Row(label, text, "—", d.mean * scale, unit, _diff_note(d, a, b, scale), claim=claim)
            )  # fmt: skip
    return rows


def _start_rows(result: mc.Result) -> list[Row]:
    dev = mc.start_deviation(result)
    p = result.params
    item = f"Fig 15 wall start, first {p.start_time:g} s"
    # the wall start runs the wall test's path at its first speed, tuned gains, meniscus on
    where = where_text("wall_goal", p.wall_speeds[0], meniscus=True)
    within = f"over the first {p.start_time:g} s"
    arms = {a: _arm(a, "tuned", True) for a in mc.START_ARMS}
    mean, paired = f"mean max deviation {within}", f"paired max deviation difference {within}"
    rows = [
        Row(item, setup_label(mean, arms[a], _plant(result), where), "—", dev[a].mean() * 1e6, "µm")
        for a in mc.START_ARMS
    ]
    held = mc.pid_held(result)
    subsets = [(None, "")]
    if held is not None and held.sum() >= 2:
        subsets.append((held, "the PID did not fail"))
    for on, which in subsets:
        # the claim rests on the narrowest fair comparison: the draws the PID holds on
        claimed = on is subsets[-1][0]
        for a, d in mc.start_differences(result, on).items():
            claim = judge(None, d.mean * 1e6) if claimed and a == f"mpc {mc.WALL_STARTUP}" else None
            text = setup_label(paired, (arms[a], arms["pid"]), _plant(result, d.n, which), where)
            rows.append(
                Row(item, text, "—", d.mean * 1e6, "µm", _diff_note(d, a, "pid", 1e6), claim=claim)
            )
    return rows


def _rig_rows(result: mc.Result) -> list[Row]:
    from magcarrier.experiments import mpc_rig
    from magcarrier.sweep.summary import mean_ci

    rig = result.rig
    if rig is None:
        return []
    evidence = {evidence_of(m) for ms in rig.meta.values() for m in ms}
    # one evidence per claim: a mix of hardware and simulated runs rests on the weaker
    ev = "simulated rig" if "simulated rig" in evidence else evidence.pop()
    item = f"simulated rig, {mpc_rig.SCENE} at {mpc_rig.SPEED * 1e6:.0f} µm/s"
    # the rig's controllers: the A-NPID with the rig's gain file, the MPC with the rig's
    # settings (magcarrier.rig.run.session.rig_controller)
    arms = {"anpid": Arm(display_name("anpid"), mpc_rig.ANPID_GAINS),
            "mpc": Arm(display_name("mpc"), "rig defaults")}  # fmt: skip
    plant = f"simulated rig, {len(rig.seeds)} seeds"
    where = where_text(mpc_rig.SCENE, mpc_rig.SPEED)
    rows = []
    for kind in mpc_rig.CONTROLLERS:
        for k in mpc_rig.METRICS:
            scale, unit = mc.SCALES[k]
            m, lo, hi = mean_ci(rig.metrics[kind][k] * scale)
            rows.append(
                Row(item, setup_label(f"mean {NAMES[k]}", arms[kind], plant, where), "—", m, unit,
                    f"95 % CI over the seeds {span_text(lo, hi, 3)}")
            )  # fmt: skip
    for k, d in mpc_rig.differences(rig).items():
        scale, unit = mc.SCALES[k]
        text = setup_label(f"paired {NAMES[k]} difference", (arms["mpc"], arms["anpid"]), plant,
                           where)  # fmt: skip
        rows.append(
            Row(item, text, "—", d.mean * scale, unit,
                _diff_note(d, "mpc", "anpid", scale, one_plant=True),
                claim=judge(None, d.mean * scale, evidence=ev))
        )  # fmt: skip
    return rows


def section(result: mc.Result) -> tuple[list[Row], str]:
    """Rows per test, controller and metric, paired differences, the wall start and the rig
    runs; notes with the set-up and the computed rankings."""
    st = mc.stats(result)
    by_label = _by_label(mc.rankings(result))
    rows: list[Row] = []
    for label in result.labels:
        rows += _rows_of_test(result, label, st[label], by_label[label])
    # the MPC takes no gain set: on tests that differ only in the gains its runs are the
    # same, one row under both tests' items
    rows = merge_same([*rows, *_start_rows(result), *_rig_rows(result)])
    p = result.params
    notes = [
        f"{len(result.draws)} plant draws from the {prior_note(prior_name(p.prior, OTHER_PRIOR), p.prior)} "
        f"(draw seed {p.draw_seed}), draw j with noise seed j for every controller, {p.noise_std * 1e6:g} µm measurement "
        "noise; every controller is designed for the nominal model (PID and A-NPID from their "
        "gain sets, the MPC with its defaults and one frame of latency in its model), the "
        "draw is the truth. In the wall tests the MPC's disturbance estimate starts from its "
        f"model's meniscus at the nominal strength and is refitted from the first frames "
        f"(start-up {mc.WALL_STARTUP}); elsewhere from the frames alone. A run *failed* when it "
        "did not reach the goal, touched a wall or obstacle, was stopped, or its ISE or "
        "steady-state error (SSE) exceeded 10× the PID's on the same draw. A controller is *lowest* "
        "only when its paired 95 % intervals against both others exclude 0. A row's label names "
        "each controller's gain set in brackets (the MPC: its defaults and the start-up of its "
        "disturbance estimate), then the plant and the path. The paper's MPC "
        f"is future work: these rows have no paper value. ({result.source})",
        *[f"- {line}" for line in ranking_lines(result)],
        *[f"- {line}" for line in start_lines(result)],
        *[f"- {line}" for line in rig_lines(result)],
    ]
    return rows, "\n".join(notes)


def figures(result: mc.Result) -> dict[str, Figure]:
    """Bars with 95 % intervals over the draws per test; the error at the wall start."""
    from magcarrier.plotting import mpc_comparison as pl

    st = mc.stats(result)
    return {
        "mpc_comparison": pl.plot_mpc_comparison(
            result.labels,
            list(mc.CONTROLLERS),
            st,
            {k: f"{NAMES[k]} ({u})" for k, (_, u) in mc.SCALES.items()},
        ),
        "mpc_wall_start": pl.plot_wall_start(
            result.start_t, result.start, result.params.start_time
        ),
    }
