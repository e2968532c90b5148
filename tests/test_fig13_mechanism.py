"""Fig 13's mechanism: the counterfactual loops' exponents against the loop equations, the
paper's own trend from paper.py, and the claims and wording of the Fig 13 section."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from magcarrier import paper
from magcarrier.control.gains import GAINS_DIR
from magcarrier.experiments import fig13_mechanism as fm
from magcarrier.experiments import rig_tracking as rt
from magcarrier.rig.run import run_info as ri
from magcarrier.validation import ParameterError


@pytest.fixture(scope="module")
def mech():
    return fm.run()


@pytest.fixture(scope="module")
def shipped(mech):
    """The shipped Fig 13 runs with the default counterfactual runs, and their section."""
    from magcarrier.reporting.sections import rig_tracking as shown

    res = rt.run(rt.Params(mechanism=None))
    res = rt.Result(res.params, res.runs, res.unreadable, mech)
    rows, notes = shown.section(res)
    return res, rows, notes


def test_square_law_total_ise_does_not_change_with_speed(mech):
    sq_t, sq_f = mech.exponents[("square", "total")], mech.exponents[("square", "fixed")]
    # the loop equations: e ∝ √v for a run of duration L/v, so the total ISE is flat
    assert sq_t.predicted == 0.0 and sq_f.predicted == pytest.approx(1.0, abs=1e-9)
    # what the quasi-static limit neglects is of the order e/L (a few %): the exponent is
    # that close to 0, far from the linear loop's
    assert abs(sq_t.value) < mech.error_over_length < 0.05
    assert abs(sq_f.value - 1.0) < mech.error_over_length
    # the interval measures something: not degenerate, and it holds the seeds' mean
    assert not sq_t.degenerate and sq_t.lo < sq_t.value < sq_t.hi
    assert len(sq_t.per_seed) == mech.params.seeds
    assert np.ptp(sq_t.per_seed) > 0


def test_linear_actuation_gives_the_lag_s_exponent_on_this_path(mech):
    li_t, li_f = mech.exponents[("linear", "total")], mech.exponents[("linear", "fixed")]
    # a first-order lag on the path: ISE ∝ v^(1 − O(vτ/L)) over the run, one more over T0
    assert 0.9 < li_t.predicted < 1.0
    assert li_f.predicted == pytest.approx(li_t.predicted + 1.0, abs=1e-9)
    assert li_t.value == pytest.approx(0.94, abs=0.01)
    assert li_f.value == pytest.approx(1.94, abs=0.01)
    # the simulated loop agrees with the lag's prediction to a few thousandths (its noise
    # interval is narrower: it says how repeatable the loop is, not how exact the model)
    assert abs(li_t.value - li_t.predicted) < 0.005
    assert not li_t.degenerate and li_t.lo < li_t.value < li_t.hi
    # the two laws are told apart by far more than either interval's width
    gap = li_t.value - mech.exponents[("square", "total")].value
    assert gap > 0.9 and gap > 100 * (li_t.hi - li_t.lo)
    # the linear loop's gain makes its ISE equal the square law's at the matching speed
    j = int(np.argmin(np.abs(mech.speeds - mech.params.match_speed)))
    lin = mech.ise["linear"][j].sum(axis=-1).mean()
    sq = mech.ise["square"][j].sum(axis=-1).mean()
    assert lin == pytest.approx(sq, rel=0.05)


def test_fixed_duration_is_the_mean_squared_error_over_t0(mech):
    tot = mech.ise["square"].sum(axis=-1)
    np.testing.assert_allclose(
        mech.fixed("square"), tot * mech.params.fixed_duration / mech.durations[:, None]
    )
    # the runs last L/v
    np.testing.assert_allclose(mech.durations * mech.speeds, mech.path_length, rtol=1e-9)
    tab = fm.tables(mech)["fig13_mechanism"]
    assert list(tab["speed_um_s"]) == pytest.approx([25, 35, 44, 58, 75, 100])


def test_the_paper_s_trend_is_computed_from_paper_py():
    tr = fm.paper_trend()
    items = sorted(paper.FIG13_PAPER_ISE.items())
    v = np.array([s for s, _ in items])
    tot = np.array([x + y for _, (x, y) in items])
    pair = np.log(tot[1:] / tot[:-1]) / np.log(v[1:] / v[:-1])
    np.testing.assert_allclose(tr.pairwise, pair)
    assert tr.pairwise[0] == pytest.approx(4.4, abs=0.05)
    assert tr.pairwise[1] == pytest.approx(0.23, abs=0.01)
    assert tr.exponent == pytest.approx(np.polyfit(np.log(v), np.log(tot), 1)[0])
    # x: 0.15 → 0.53 → 0.43 mm²·s is not monotonic; y rises
    assert list(tr.rising) == [False, True]
    np.testing.assert_allclose(tr.total * 1e6, tot)
    # three single runs, one degree of freedom: an interval that holds 0, 1 and 2
    assert tr.lo < 0 < 2 < tr.hi
    # another set of numbers gives other results: nothing is typed
    other = fm.paper_trend({1e-6: (1.0, 1.0), 2e-6: (2.0, 2.0), 4e-6: (4.0, 4.0)})
    assert other.exponent == pytest.approx(1.0) and list(other.rising) == [True, True]
    assert other.scatter == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ParameterError, match="values"):
        fm.paper_trend({1e-6: (1.0, 1.0), 2e-6: (2.0, 2.0)})


def test_params_are_checked():
    with pytest.raises(ParameterError, match="match_speed"):
        fm.Params(match_speed=50e-6)
    with pytest.raises(ParameterError, match="speeds"):
        fm.Params(speeds=(35e-6, 44e-6), match_speed=44e-6)
    with pytest.raises(ParameterError, match="seeds"):
        fm.Params(seeds=2)
    # the loop equations are a P loop's: a gain file with integral action is refused
    with pytest.raises(ParameterError, match="proportional-only"):
        fm.run(fm.Params(gains="rig.json"))


def test_paper_like_rows_are_matched_by_fitting_from_the_gain_file(shipped):
    res, rows, _ = shipped
    source = json.loads((GAINS_DIR / "rig_paperlike.json").read_text(encoding="utf-8"))["source"]
    q = {r.quantity: r for r in rows}
    rate = q["closed-loop rate 1/τ, paperlike-pid"]
    assert rate.claim.status == "matched by fitting"
    assert source in rate.claim.basis and "kp = 2000 A/m" in rate.claim.basis
    assert rate.claim.evidence == "simulated rig"
    # the rig-like A-NPID loop was not fitted to the paper, and is 150x faster
    anpid = q["closed-loop rate 1/τ, paper-anpid"]
    assert anpid.claim.status == "not reproduced" and "fitted" not in anpid.claim.basis
    for r in res.runs:
        assert r.rig == "simulated" and r.board == "simavr"
        assert (r.fitted is not None) == (r.group == "paperlike-pid")
    # every row that compares with the paper carries a claim, and no run here is hardware
    compared = [r for r in rows if r.paper is not None]
    assert compared and all(r.claim is not None for r in compared)
    assert {r.claim.evidence for r in compared} == {"simulated rig"}
    # a paper-like ISE row: matched by fitting when within the paper's own scatter
    ise58 = q["ISE x, 58 µm/s, paperlike-pid"]
    assert ise58.claim.status == "matched by fitting"
    assert f"±{res.mechanism.paper.scatter * 100:.3g} %" in ise58.claim.basis
    assert q["ISE x, 35 µm/s, paperlike-pid"].claim.status == "not reproduced"
    # the counterfactual rows are model evidence, beyond the paper
    mech_rows = [r for r in rows if r.item == "Fig 13 mechanism"]
    assert len(mech_rows) == 4
    assert {(r.claim.status, r.claim.evidence) for r in mech_rows} == {
        ("beyond the paper", "model")
    }


def test_the_section_draws_no_conclusion_from_a_loose_threshold(shipped):
    res, _, notes = shipped
    for sentence in re.split(r"(?<=[.:;])\s+", notes):
        assert "most likely" not in sentence and "within a factor 1" not in sentence
    assert "simulated-rig run" in notes and "not hardware" in notes
    # the paper's trend and the counterfactual exponents, as computed
    tr = res.mechanism.paper
    assert f"v^{tr.pairwise[0]:.2g} from 35 to 44 µm/s" in notes
    assert "x-axis ISE is not monotonic (0.15 / 0.53 / 0.43)" in notes
    e = res.mechanism.exponents[("linear", "total")]
    assert f"total v^{e.value:.3f}" in notes
    # what the paper's trend supports is read from its interval
    assert "contains all 4 counterfactual exponents" in notes
    # the paper-like loop on the simulated rig follows the square-law counterfactual
    sq = res.mechanism.exponents[("square", "total")].value
    pl = [r for r in res.runs if r.group == "paperlike-pid"]
    n = np.polyfit(np.log([r.speed for r in pl]), np.log([np.sum(r.ise) for r in pl]), 1)[0]
    assert abs(n - sq) < 0.05


def test_the_counterfactual_figure_is_drawn(shipped):
    import matplotlib.pyplot as plt

    from magcarrier.reporting.sections import rig_tracking as shown

    res, _, _ = shipped
    figs = shown.figures(res)
    assert "fig13_mechanism" in figs
    assert len(figs["fig13_mechanism"].axes) == 2
    for f in figs.values():
        plt.close(f)


def test_provenance_decides_what_was_fitted():
    meta = {"controller": {"gains_from": "data/gains/rig_paperlike.json", "output_unit": "A",
                           "params": {"kp": 2000.0, "ki": 0.0, "kd": 0.0}}}  # fmt: skip
    assert ri.fitted_to_paper(meta).startswith("kp = 2000 A/m (data/gains/rig_paperlike.json: ")
    # a gain choice that only names the paper's scene was not fitted to a result of it
    meta = {"controller": {"gains_from": "RIG_GAINS", "gains_choice": "sweep on the paper scene"}}
    assert ri.fitted_to_paper(meta) is None
    assert ri.fitted_to_paper({}) is None
    assert ri.gain_provenance("no/such/file.json") is None
