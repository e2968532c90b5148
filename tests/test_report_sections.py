"""The notebooks' report modules (``magcarrier.experiments``): rows carry the paper's values,
units and ratios are right, notes quote the key numbers, bad input is rejected."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magcarrier.experiments import (
    steady_state,
    tracking_sim,
)
from magcarrier.experiments._common import gain_set
from magcarrier.experiments.steady_state import FIG15_SPEEDS, Fig15Row
from magcarrier.paper import FIG8_PAPER_ISE, FIG15_PAPER_SSE_UM
from magcarrier.reporting.sections import steady_state as fig15_section
from magcarrier.reporting.sections import tracking_sim as fig8_section
from magcarrier.validation import ParameterError
from tests._report_helpers import check_tables

# --- tracking_sim (Fig 8) -----------------------------------------------------------


@pytest.fixture(scope="module")
def fig8_res():
    return tracking_sim.run(tracking_sim.Params(quick=True))


def test_tracking_sim_rows_carry_the_papers_ise(fig8_res):
    rows, notes = fig8_section.section(fig8_res)
    # each label ends in its set-up in brackets (gain file, speed, plant): key by the rest
    q = {r.quantity.split(" (")[0]: r for r in rows}
    tests = fig8_res.tests
    for t in tests:
        s = t.metrics.summary()
        assert q[f"ISE x, test {t.label}"].paper == FIG8_PAPER_ISE[t.label][0]
        assert q[f"ISE y, test {t.label}"].paper == FIG8_PAPER_ISE[t.label][1]
        assert q[f"ISE x, test {t.label}"].ours == s["ise_x_mm2s"]
        assert q[f"ISE x, test {t.label}"].unit == "mm²·s"
    a, b, _ = tests
    # the duration ratio is an input of the figure: no row reports it as a result
    assert not any("duration" in r.quantity for r in rows)
    x = q["ISE x, test B / test A"].ours
    assert x == pytest.approx(b.metrics.ise[0, 0] / a.metrics.ise[0, 0], rel=1e-12)
    px = FIG8_PAPER_ISE["B"][0] / FIG8_PAPER_ISE["A"][0]
    assert q["ISE x, test B / test A"].paper == pytest.approx(px)
    assert "anpid_hand.json" in q["ISE x, test A"].quantity
    assert "its ISE ∝ v, i.e. 0.25 here" in notes
    assert f"{b.metrics.ise[0, 0] / a.metrics.ise[0, 0]:.2f} (x)" in notes


def test_tracking_sim_tables_figures_and_errors(fig8_res):
    t = tracking_sim.tables(fig8_res)
    assert sorted(t) == ["fig08_A", "fig08_B", "fig08_C"]
    check_tables(t)
    np.testing.assert_allclose(
        t["fig08_A"]["kp_x"] * fig8_res.scale, fig8_res.tests[0].result.gains["kp"][:, 0, 0]
    )
    figs = fig8_section.figures(fig8_res)
    assert sorted(figs) == ["fig08_gains_A", "fig08_gains_B", "fig08_gains_C", "fig08_tracking"]
    with pytest.raises(ParameterError, match="model"):
        tracking_sim.Params(model="exact")
    with pytest.raises(ParameterError, match="tests"):
        fig8_section.section(dataclasses.replace(fig8_res, tests=fig8_res.tests[:2]))


# --- steady_state (Fig 15) ----------------------------------------------------------


def _row(
    sse, gains="hand", controller="pid", meniscus=True, diverged=False, scenario="paper model"
):
    n = len(sse)
    return Fig15Row(scenario, gains, controller, meniscus, FIG15_SPEEDS[:n], tuple(sse), (1e-3,) * n,
                    (True,) * n, (diverged,) * n, (0.1,) * n)  # fmt: skip


def test_runaway_and_per_speed_notes():
    ok = _row((150.0, 160.0, 170.0))
    assert not steady_state.is_runaway(ok)
    assert fig15_section.per_speed_note(ok) == "per speed 150 / 160 / 170 µm"
    assert fig15_section.sse_range(ok) == "1.5e+02–1.7e+02 µm"
    big = _row((1.0, 2.0, steady_state.RUNAWAY_UM * 2))
    assert steady_state.is_runaway(big) and steady_state.is_runaway(_row((1.0,), diverged=True))
    assert fig15_section.sse_range(big) == "runaway"
    assert fig15_section.sse_range(None) == "n/a"
    assert steady_state.find_row([ok], "paper model", "hand", "pid") is ok
    assert steady_state.find_row([ok], "paper model", "hand", "pid", meniscus=False) is None
    # the normalised A-NPID below the hand PID at every speed: the direction of the claim
    anpid = _row((1.0, 2.0, 3.0), gains="hand_normalized", controller="anpid")
    assert steady_state.normalized_beats_pid([ok, anpid], "paper model")
    assert not steady_state.normalized_beats_pid([ok], "paper model")
    assert not steady_state.normalized_beats_pid([ok, _row((1.0, 2.0, 171.0), "hand_normalized", "anpid")], "paper model")  # fmt: skip


@pytest.fixture(scope="module")
def steady_res():
    return steady_state.run(steady_state.Params(quick=True))


def test_steady_state_rows_carry_the_papers_sse(steady_res):
    # add a meniscus-off PID row: its paper cell is "—" (the paper has no such case)
    extra = _row((20.0,), meniscus=False)
    res = dataclasses.replace(steady_res, rows=[*steady_res.rows, extra])
    rows, notes = fig15_section.section(res)
    assert rows[-1].quantity == (
        "PID SSE, linear part of anpid_hand.json, paper model, no meniscus, wall_goal scene, "
        "one noise seed (at 35 µm/s)"
    )
    assert rows[-1].ours == 20.0 and rows[-1].note == "per speed 20 µm"
    sse = [r for r in rows if "SSE" in r.quantity]
    on = [r for r in sse if "no meniscus" not in r.quantity]
    off = [r for r in sse if "no meniscus" in r.quantity]
    assert on
    assert {r.paper for r in on if r.quantity.startswith("A-NPID")} == {FIG15_PAPER_SSE_UM["anpid"]}
    assert {r.paper for r in on if r.quantity.startswith("PID")} == {FIG15_PAPER_SSE_UM["pid"]}
    assert {r.paper for r in off} == {"—"}
    # the meniscus rows: nN, 1/s, nN/mm, with the closed-form numbers of wall_meniscus
    wall, hand = steady_res.wall, gain_set("hand", "pid")
    assert rows[0].unit == "nN" and rows[0].ours == pytest.approx(np.linalg.norm(wall.force) * 1e9)
    assert rows[1].ours == wall.stiffness_rate
    assert f"{wall.stiffness_rate / hand['kp'] * 100:.0f} %" in rows[1].note
    lag = wall.ramp_lag(np.array(FIG15_SPEEDS), hand["ki"])
    assert " / ".join(f"{x * 1e6:.0f}" for x in lag) in rows[2].note
    # notes quote the meniscus force and the adapted k_i
    assert f"{np.linalg.norm(wall.force) * 1e9:.2f} nN" in notes
    assert "k_i rises from 0.2 to" in notes
    digest = steady_state.summary(steady_res).splitlines()
    assert digest[0].startswith("meniscus at the goal") and len(digest) == 1 + len(steady_res.rows)


def test_steady_state_tables_and_figures(steady_res):
    figs = fig15_section.figures(steady_res)
    assert sorted(figs) == ["fig15_gains", "fig15_gains_normalized", "fig15_sse", "fig15_tracks"]
    t = steady_state.tables(steady_res)
    assert sorted(t) == ["fig15_sse"]  # the side studies run only in the full run
    check_tables(t)
    n = sum(len(r.speeds) for r in steady_res.rows)
    assert len(t["fig15_sse"]["sse_um"]) == n
    np.testing.assert_allclose(np.unique(t["fig15_sse"]["speed_um_per_s"]), [58.0])


def test_steady_state_errors(steady_res):
    with pytest.raises(ParameterError, match="n_seeds"):
        steady_state.Params(n_seeds=0)
    empty = dataclasses.replace(steady_res, runs={})
    with pytest.raises(ParameterError, match="runs"):
        fig15_section.section(empty)
