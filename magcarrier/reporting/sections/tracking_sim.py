"""Report section of Fig 8 (:mod:`magcarrier.experiments.tracking_sim`): rows, notes, figures."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from magcarrier import paper
from magcarrier.control.gains import GAINS_DIR
from magcarrier.experiments.tracking_sim import Fig8Test, Result
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row
from magcarrier.reporting.sections import gain_figures
from magcarrier.reporting.sections.planning import condition_claim
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["FITTED_ISE", "ISE_RTOL", "figures", "section"]

ISE_RTOL = 0.15
"""Agreement of an ISE: the paper prints each to one or two digits ("about 4e-04" is
±12.5 %) from one run, over an integration window it does not state."""

FITTED_ISE = ("A", 0)
"""The test and axis (0 = x) whose ISE the hand gains were chosen to give: the paper does
not publish its hand gains, so ours were set by hand until test A's ISE x matched."""

_NOTE = {
    "A": "hand gains chosen by us (the paper's are not given); x matches by construction of the gains, not a prediction",
    "B": "same gains, slower reference: a fixed-gain loop's ISE scales as speed² x duration",
    "C": "DE-tuned (paper: COVID-19 optimiser, not implemented); limited by the 30 fps / 1-frame-latency loop",
}
_PAPER_SSE = {"A": "not satisfying (A)", "B": "less than A", "C": "small (C)"}
_PAPER_DEV = {
    "A": "large (tracking not satisfying)",
    "B": "smaller than A",
    "C": "no significant deviation",
}
_BELOW_A = frozenset("B")
"""The tests whose SSE and deviation the paper puts below test A's (the rest it words
without a comparison)."""


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 8.

    Returns
    -------
    rows : list of Row
        ISE x and y (mm²·s) beside the paper's, SSE and maximum deviation (µm) per test,
        and the ISE ratio B/A beside the paper's.
    notes : str
        Markdown notes, every number from ``res``.

    Raises
    ------
    ParameterError
        When the tests are not A, B, C.
    """
    _check(res)
    rows = []
    settle = res.params.settle_time
    model = res.params.model
    summaries = {t.label: t.metrics.summary() for t in res.tests}
    for t in res.tests:
        s = summaries[t.label]
        d = "DEF"["ABC".index(t.label)]
        setup = _setup(t, model)
        for k, axis in enumerate("xy"):
            pv, ov = paper.FIG8_PAPER_ISE[t.label][k], s[f"ise_{axis}_mm2s"]
            fitted = _fitted(t) if (t.label, k) == FITTED_ISE else None
            rows.append(Row(f"Fig 8{d}", f"ISE {axis}, test {t.label} ({setup})", pv, ov, "mm²·s",
                            _NOTE[t.label] if axis == "x" else "", judge(pv, ov, rtol=ISE_RTOL, fitted=fitted)))  # fmt: skip
        rows += [
            Row(f"Fig 8{t.label}", f"steady-state error, test {t.label} ({setup})", _PAPER_SSE[t.label],
                s["sse_um"], "µm", f"mean distance to the goal over the last 1 s of {settle:g} s held at the goal",
                _against_a(t.label, _PAPER_SSE[t.label], s["sse_um"], summaries["A"]["sse_um"])),
            Row(f"Fig 8{t.label}", f"max deviation from the reference, test {t.label} ({setup})", _PAPER_DEV[t.label],
                s["max_dev_um"], "µm", "largest distance between particle and reference over the run",
                _against_a(t.label, _PAPER_DEV[t.label], s["max_dev_um"], summaries["A"]["max_dev_um"])),
        ]  # fmt: skip
    a, b, _ = res.tests
    pa, pb = (np.array(paper.FIG8_PAPER_ISE[k]) for k in "AB")
    p_ratio = pb / pa
    ratio = b.metrics.ise[0] / a.metrics.ise[0]
    # a ratio of two ISEs, each within ISE_RTOL of the paper's: within twice that, to first order
    for k, axis in enumerate("xy"):
        rows.append(
            Row("Fig 8E", f"ISE {axis}, test B / test A ({model} plant, anpid_{a.gains}.json, noise-free)",
                float(p_ratio[k]), float(ratio[k]), "",
                f"a fixed-gain linear loop: ISE ∝ speed, i.e. {b.speed / a.speed:.2f}" if axis == "x" else "",
                judge(float(p_ratio[k]), float(ratio[k]), rtol=2 * ISE_RTOL))
        )  # fmt: skip
    return rows, _notes(res)


def _setup(t: Fig8Test, model: str) -> str:
    """What one test's numbers come from, for its rows' labels: controller, gain file,
    speed, plant, and no noise (one deterministic run)."""
    return f"A-NPID, anpid_{t.gains}.json, {t.speed * 1e6:g} µm/s, {model} plant, noise-free"


def _fitted(t: Fig8Test) -> str:
    """What was fitted for :data:`FITTED_ISE`, with the gain file's own provenance."""
    path = GAINS_DIR / f"anpid_{t.gains}.json"
    source = json.loads(path.read_text(encoding="utf-8")).get("source", "not stated")
    axis = "xy"[FITTED_ISE[1]]
    return f"the {t.gains} gains ({path.name}, source: {source}), to the paper's test-{t.label} ISE {axis}"


def _against_a(label: str, paper_words: str, ours: float, ours_a: float) -> Claim:
    """The paper's qualitative SSE / deviation of one test: for a test of :data:`_BELOW_A`
    ours against our test A (the paper says "less" / "smaller than A"); else the paper
    gives no number."""
    if label not in _BELOW_A:
        return judge(paper_words, ours)
    below = ours < ours_a
    where = "below" if below else "not below"
    basis = f"ours / ours at test A = {ours / ours_a:.3g}: {where} A, the paper: {paper_words}"
    return condition_claim(below, basis)


def _check(res: Result) -> None:
    """Raise unless ``res`` holds the three tests A, B, C of ``run()``, in that order."""
    labels = tuple(t.label for t in res.tests)
    require(labels == ("A", "B", "C"), "tests", labels, "the three tests ('A', 'B', 'C') of run()")


def _notes(res: Result) -> str:
    """Markdown notes, every number from ``res``."""
    a, b, c = res.tests
    ia, ib, ic = (t.metrics.ise[0] * 1e6 for t in res.tests)
    pa, pb, pc = (np.array(paper.FIG8_PAPER_ISE[k]) for k in "ABC")
    speed_ratio = a.speed / b.speed
    ratio = ib / ia
    p_ratio = pb / pa
    dev = {t.label: t.metrics.summary()["max_dev_um"] for t in res.tests}
    order = (
        "A > B > C"
        if dev["A"] > dev["B"] > dev["C"]
        else " / ".join(f"{k} {v:.3g} µm" for k, v in dev.items())
    )
    return f"""Plant: Eq 28 with K = a·b/c (b = the paper's 0.28×10⁵ read as mT²/mm = 28 T²/m), T = m/c, integrated exactly per
1/120 s sub-step; controller output = current (the paper's reading), at 30 frames/s with one frame of latency. Gains are
in loop units (k_p in 1/s) × 1/K. Eq 24's τ terms are scaled by v = 0.01 loop units (see `magcarrier.control.controllers`).
The paper's hand gains are not published: our A/B ISEs depend on our choice; C is the honest comparison (tuned by DE on
the same objective): ISE x, y = {ic[0]:.2g}, {ic[1]:.2g} mm²·s against the paper's {pc[0]:g}, {pc[1]:g}.

Test B plays the path {speed_ratio:g}x slower than A ({a.ref_duration:.1f} s and {b.ref_duration:.1f} s of reference, an input of the
figure). The largest deviation from the reference orders {order} (the paper: A large, B smaller, C none). ISE B/A
is {ratio[0]:.2f} (x) and {ratio[1]:.2f} (y); a fixed-gain linear loop lags a reference moving at v by ∝ v for a time ∝ 1/v,
so its ISE ∝ v, i.e. {1 / speed_ratio:.2f} here; the paper's B/A is {p_ratio[0]:.2f} / {p_ratio[1]:.2f}, which a loop whose error shrinks
with the speed does not give. Over test A the A-NPID's gains (paper's MIT rule, `fig08_gains_A.png`) move by
{_gain_motion(a)} of their start; over C by {_gain_motion(c)} (`fig08_gains_C.png`). {_reynolds(res)}"""


def _reynolds(res: Result) -> str:
    """Whether the tests stay where the plant's Stokes drag holds, from their peak Reynolds
    numbers (Eq 11, true speed), beside the paper's bound."""
    from magcarrier.physics.particle import STOKES_RE_MAX

    peaks = {
        t.label: float(t.metrics.reynolds[0]) for t in res.tests if t.metrics.reynolds is not None
    }
    if not peaks:
        return ""
    lo, hi = min(peaks.values()), max(peaks.values())
    span = f"{lo:.2g}" if f"{lo:.2g}" == f"{hi:.2g}" else f"{lo:.2g}-{hi:.2g}"
    where = (
        f"within Stokes drag's range (≤ {STOKES_RE_MAX:g})"
        if hi <= STOKES_RE_MAX
        else f"beyond Stokes drag's range (≤ {STOKES_RE_MAX:g}) in "
        + ", ".join(k for k, v in peaks.items() if v > STOKES_RE_MAX)
        + ", whose numbers rest on a drag model outside its range"
    )
    paper_side = "under" if hi < paper.REYNOLDS_BOUND else "not under"
    return (
        f"The particle's peak Reynolds number (Eq 11, from its true speed) is {span} over the "
        f"three tests: {where}, and {paper_side} the paper's Re < {paper.REYNOLDS_BOUND:g}."
    )


def _gain_motion(t: Fig8Test) -> str:
    """``"kp +a to +b %, ki …"``: the gains' range over the run relative to their start."""
    return ", ".join(f"{g} {_pct(lo)} to {_pct(hi)} %" for g, (lo, hi) in t.gain_change.items())


def _pct(x: float) -> str:
    """A signed percentage: 2 significant digits, whole from 100 up, ``+0`` below 0.01."""
    if abs(x) < 0.01:
        return "+0"
    return f"{x:+.0f}" if abs(x) >= 100 else f"{x:+.2g}"


def figures(res: Result) -> dict[str, Figure]:
    """``fig08_tracking`` (tracking and x/y against time) and ``fig08_gains_<label>`` (the
    A-NPID's gains over each test)."""
    from magcarrier.plotting.tracking_sim import plot_fig08_tracking

    gains = {
        f"fig08_gains_{t.label}": (
            t.result,
            f"A-NPID gains, test {t.label} ({t.gains} gains, {t.speed * 1e6:.0f} µm/s)",
        )
        for t in res.tests
    }
    return {
        "fig08_tracking": plot_fig08_tracking(res.scene, res.tests, paper.FIG8_PAPER_ISE),
        **gain_figures(gains, res.scale),
    }
