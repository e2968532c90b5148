"""Claims of the report sections of Figs 3–15 and the studies beside them: every row that
compares with the paper carries a status computed from the numbers (it flips when a number
crosses the stated tolerance), the Eq 9 scale fit recovers what it should, and no two
different numbers share a label."""

from __future__ import annotations

import dataclasses
import numbers
from collections import Counter

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from magcarrier import paper
from magcarrier.control.metrics import M2_TO_MM2
from magcarrier.experiments import (
    coil_field,
    curve_fit,
    force_maps,
    planner_comparison,
    planning,
    rig_calibration,
    robustness,
    steady_state,
    tracking_sim,
    vision,
)
from magcarrier.physics.coil import Coil
from magcarrier.reporting.claims import EVIDENCE, STATUSES
from magcarrier.reporting.sections import coil_field as coil_shown
from magcarrier.reporting.sections import curve_fit as fit_shown
from magcarrier.reporting.sections import force_maps as maps_shown
from magcarrier.reporting.sections import planner_comparison as planners_shown
from magcarrier.reporting.sections import planning as plan_shown
from magcarrier.reporting.sections import rig_calibration as calib_shown
from magcarrier.reporting.sections import robustness as robust_shown
from magcarrier.reporting.sections import steady_state as fig15_shown
from magcarrier.reporting.sections import tracking_sim as fig8_shown
from magcarrier.reporting.sections import vision as vision_shown
from magcarrier.validation import ParameterError

# --- every section from a small run --------------------------------------------------

_RUNS = {
    "coil_field": (coil_shown, lambda: coil_field.run(coil_field.Params(current=0.8, n_axis=41, n_grid=7))),
    "curve_fit": (fit_shown, curve_fit.run),
    "force_maps": (maps_shown, lambda: force_maps.run(force_maps.Params(n=9, n_core=5))),
    "planning": (plan_shown, lambda: planning.run(planning.Params(repeats=2, n_grid=5, n_samples=11))),
    "tracking_sim": (fig8_shown, lambda: tracking_sim.run(tracking_sim.Params(quick=True))),
    "steady_state": (fig15_shown, lambda: steady_state.run(steady_state.Params(quick=True))),
    "planner_comparison": (planners_shown, lambda: planner_comparison.run(planner_comparison.Params(quick=True))),
    "robustness": (robust_shown, lambda: robustness.run(robustness.Params(quick=True))),
    "rig_calibration": (calib_shown, lambda: rig_calibration.run(rig_calibration.Params.for_mode(True))),
    "vision": (vision_shown, lambda: vision.run(vision.Params(quick=True))),
}  # fmt: skip

# rows that state a set-up or a parameter, not a result: no claim (section, label start)
_SET_UP = {
    ("force_maps", "T = m/c"),
    ("planning", "trajectory duration at"),
    ("steady_state", "meniscus "),
    ("vision", "pipeline"),
    ("vision", "detection time"),
    ("vision", "detection + tracker"),
    ("vision", "detect_all per frame"),
    ("vision", "particles tracked"),
}


@pytest.fixture(scope="module")
def results():
    return {name: run() for name, (_, run) in _RUNS.items()}


@pytest.fixture(scope="module")
def rows(results):
    return {name: _RUNS[name][0].section(res)[0] for name, res in results.items()}


def _by_start(rows, start):
    """The one row whose label starts with ``start``."""
    (row,) = [r for r in rows if r.quantity.startswith(start)]
    return row


def test_rows_that_compare_with_the_paper_carry_a_claim(rows):
    for name, section_rows in rows.items():
        for r in section_rows:
            numeric = isinstance(r.paper, numbers.Real)
            if numeric:
                assert r.claim is not None, (name, r.quantity)
            if r.claim is None:
                assert any(name == n and r.quantity.startswith(s) for n, s in _SET_UP), (
                    name,
                    r.quantity,
                )
                continue
            assert r.claim.status in STATUSES and r.claim.evidence in EVIDENCE
            # a number of the paper's is compared, never waved through as beyond it
            if numeric:
                assert r.claim.status != "beyond the paper", (name, r.quantity)


def test_evidence_follows_what_the_numbers_come_from(rows):
    for name, section_rows in rows.items():
        for r in section_rows:
            if r.claim is None:
                continue
            if name == "rig_calibration":
                assert r.claim.evidence == "simulated rig"
            elif name == "vision" and r.item == "real frames":
                assert r.claim.evidence == "hardware dataset"
            else:
                assert r.claim.evidence == "model", (name, r.quantity)
    # the study's targets are ours, not the paper's: they are in the note
    calib = rows["rig_calibration"]
    assert all(r.paper is None for r in calib)
    assert _by_start(calib, "calibration run, rig time").note.startswith("target ≤ 90 s")


def test_labels_are_unique_across_the_sections(rows):
    labels = Counter(r.quantity for section_rows in rows.values() for r in section_rows)
    assert [q for q, n in labels.items() if n > 1] == []


def test_fig8_and_fig15_labels_carry_their_set_up(rows):
    a_x = _by_start(rows["tracking_sim"], "ISE x, test A ")
    assert "anpid_hand.json" in a_x.quantity and "1000 µm/s" in a_x.quantity
    assert "paper plant" in a_x.quantity and "noise-free" in a_x.quantity
    assert "anpid_tuned.json" in _by_start(rows["tracking_sim"], "ISE x, test C ").quantity
    for r in rows["steady_state"]:
        if "SSE" in r.quantity and "range over" not in r.quantity:
            assert "wall_goal scene" in r.quantity and "seed" in r.quantity, r.quantity
            assert ".json" in r.quantity or "initial k_i" in r.quantity, r.quantity


# --- statuses are computed from the numbers ----------------------------------------


def test_fig8_status_flips_across_the_ise_tolerance(results):
    res = results["tracking_sim"]
    tol, px = fig8_shown.ISE_RTOL, paper.FIG8_PAPER_ISE["A"][0]

    def a_x(ours_mm2s):
        a = res.tests[0]
        ise = a.metrics.ise.copy()
        ise[0, 0] = ours_mm2s / M2_TO_MM2
        a = dataclasses.replace(a, metrics=dataclasses.replace(a.metrics, ise=ise))
        moved = dataclasses.replace(res, tests=[a, *res.tests[1:]])
        return _by_start(fig8_shown.section(moved)[0], "ISE x, test A ").claim

    inside, outside = a_x(px * (1 + 0.99 * tol)), a_x(px * (1 + 1.01 * tol))
    # the hand gains were set to give this ISE: inside the tolerance it is a fit, not a
    # prediction, and the claim names the gain file
    assert inside.status == "matched by fitting" and "anpid_hand.json" in inside.basis
    assert outside.status == "not reproduced"
    # test B's deviation is "smaller than A": ours is compared with our test A
    dev_b = _by_start(fig8_shown.section(res)[0], "max deviation from the reference, test B")
    assert dev_b.claim.status == "reproduced" and "ours / ours at test A" in dev_b.claim.basis


def test_fig15_status_flips_across_the_stated_tolerances(results):
    res = results["steady_state"]
    atol, rtol = fig15_shown.ANPID_ATOL_UM, fig15_shown.PID_RTOL
    psse = paper.FIG15_PAPER_SSE_UM

    def claim(controller, gains, sse):
        rows = [
            dataclasses.replace(r, sse_um=(sse,) * len(r.speeds))
            if (r.controller, r.gains, r.meniscus) == (controller, gains, True)
            else r
            for r in res.rows
        ]
        out = fig15_shown.section(dataclasses.replace(res, rows=rows))[0]
        start = "A-NPID SSE, hand gains, paper's MIT rule" if controller == "anpid" else "PID SSE, linear part of anpid_hand.json, paper model, wall"  # fmt: skip
        return _by_start(out, start).claim

    assert claim("anpid", "hand", psse["anpid"] + 0.99 * atol).status == "reproduced"
    assert claim("anpid", "hand", psse["anpid"] + 1.01 * atol).status == "not reproduced"
    assert claim("pid", "hand", psse["pid"] * (1 - 0.99 * rtol)).status == "reproduced"
    assert claim("pid", "hand", psse["pid"] * (1 - 1.01 * rtol)).status == "not reproduced"


def test_curve_fit_b_claim_and_its_sentence_follow_the_rounding_of_b(results):
    res = results["curve_fit"]
    b, tol = paper.b_constant("paper"), fit_shown.B_RTOL
    assert tol == pytest.approx(0.005 / 0.28)  # half a unit in the last of the two digits
    for k, status, words in ((0.99, "reproduced", "it is that average"),
                             (1.01, "not reproduced", "not exactly it")):  # fmt: skip
        moved = dataclasses.replace(res, eq9_mean=b * (1 - k * tol))
        out, notes = fit_shown.section(moved)
        assert _by_start(out, "b vs the mean of Eq 9").claim.status == status
        assert words in notes


def test_force_map_statuses_flip_at_the_bound_and_the_tolerance(results):
    res = results["force_maps"]
    bound = paper.SPEED_BOUND
    first = res.core_rows[0]
    label = f"terminal speed, one coil at {first.current:g} A, {first.core}"
    for speed, status in ((0.99 * bound, "reproduced"), (1.01 * bound, "not reproduced")):
        moved = dataclasses.replace(
            res, core_rows=[dataclasses.replace(first, speed=speed), *res.core_rows[1:]]
        )
        assert _by_start(maps_shown.section(moved)[0], label).claim.status == status
    tol = fit_shown.CORE_RTOL
    for k, status in ((0.99, "reproduced"), (1.01, "not reproduced")):
        moved = dataclasses.replace(res, core_factor_15=Coil().core_factor * (1 - k * tol))
        assert _by_start(maps_shown.section(moved)[0], "core factor B/B_air").claim.status == status
    key = next(iter(res.departure))
    for dev, status in ((0.99, "reproduced"), (1.01, "not reproduced")):
        moved = dataclasses.replace(
            res, departure={**res.departure, key: (dev * maps_shown.DEPARTURE_ATOL, 0.0)}
        )
        row = _by_start(maps_shown.section(moved)[0], f"max |F − F_paper| / max|F_paper|, {key[1]}, {key[0]}")  # fmt: skip
        assert row.claim.status == status


def test_coil_and_planning_statuses_follow_their_results(results):
    res = results["coil_field"]
    for dev, status in ((0.5, "reproduced"), (2.0, "not reproduced")):
        moved = dataclasses.replace(res, axis_dev=dev * coil_shown.EQ8_ATOL)
        assert _by_start(coil_shown.section(moved)[0], "max |Coil.field").claim.status == status
    plan = results["planning"]
    assert _by_start(plan_shown.section(plan)[0], "status").claim.status == "reproduced"
    stalled = dataclasses.replace(plan, result=dataclasses.replace(plan.result, status="stalled"))
    assert _by_start(plan_shown.section(stalled)[0], "status").claim.status == "not reproduced"


# --- Eq 9: one scale and one shift ---------------------------------------------------


def test_scale_and_shift_recovers_a_known_scale_and_shift():
    x = np.linspace(0.0, 30e-3, 61)
    base = np.polyval([-1.4e7, 1.0e6, -2.5e4, 211.0], x)
    fit = curve_fit.scale_and_shift(1.3 * base - 0.7, base)
    assert fit.scale == pytest.approx(1.3, rel=1e-12)
    assert fit.shift == pytest.approx(-0.7, abs=1e-9)
    assert fit.rms_rel == pytest.approx(0.0, abs=1e-12)
    # a curve of another shape is not a scale of this one: the residual says so
    other = curve_fit.scale_and_shift(np.polyval([5e8, 0.0, 0.0, 0.0], x), base)
    assert other.rms_rel > 0.1
    with pytest.raises(ParameterError, match="base"):
        curve_fit.scale_and_shift(x, np.ones_like(x))


def test_eq9_is_one_scale_of_ours_and_the_equivalent_core_factor_reproduces_it(results):
    res = results["curve_fit"]
    sc = res.eq9_scale
    assert sc.scale == pytest.approx(np.median(res.ratio_paper_ours), rel=0.01)
    assert abs(sc.shift) < 1e-3 * paper.eq9_paper(0.0)
    assert sc.rms_rel < res.fit_rms_rel  # within what a cubic resolves
    assert res.db2_core_exponent == pytest.approx(2.0, rel=1e-12)  # Eq 8 is linear in μr
    assert res.field_factor == pytest.approx(np.sqrt(sc.scale), rel=1e-12)
    # with the equivalent core factor the paper's Eq 9 is our cubic, scale 1
    again = curve_fit.run(curve_fit.Params(coil=Coil(core_factor=res.core_factor_equivalent)))
    assert again.eq9_scale.scale == pytest.approx(1.0, rel=1e-9)
    rows, notes = fit_shown.section(res)
    row = _by_start(rows, "core factor at which Eq 8 gives the paper's Eq 9")
    assert row.ours == res.core_factor_equivalent and row.claim.status == "matched by fitting"
    assert f"μr = {res.core_factor_equivalent:.4g}" in notes and f"s = {sc.scale:.4g}" in notes
    assert "cannot tell" not in notes and "indexing" not in notes


def test_fig15_counterfactuals_name_what_was_fitted(results):
    res = results["steady_state"]
    hand_ki = res.hand["ki"]
    gap = [(1.0, hand_ki, (20.0,), (1.0,)), (1.0, 0.05, (158.0,), (1.3,)), (3.0, hand_ki, (120.0,), (0.66,))]  # fmt: skip
    rows = fig15_shown._study_rows(dataclasses.replace(res, gap=gap))
    # the hand gains at the shipped meniscus are the main rows, not a counterfactual
    assert len(rows) == 4 and not any(
        "meniscus x1, initial k_i = 0.2/s²" in r.quantity for r in rows
    )
    pid = _by_start(rows, "PID SSE, meniscus x1, initial k_i = 0.05/s²")
    assert pid.claim.status == "matched by fitting" and "to the paper's PID SSE" in pid.claim.basis
    assert _by_start(rows, "PID SSE, meniscus x3").claim.status == "not reproduced"
    anpid = _by_start(rows, "normalised A-NPID SSE, meniscus x1, initial k_i = 0.05/s²")
    assert anpid.claim.status == "reproduced" and "fitted" not in anpid.claim.basis
    assert len({r.quantity for r in rows}) == len(rows)
