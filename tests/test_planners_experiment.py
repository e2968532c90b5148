"""Planner and MPC comparison experiments: validation, report shape."""

import numpy as np
import pytest

from magcarrier.experiments import mpc_comparison, planner_comparison
from magcarrier.reporting.sections import mpc_comparison as mpc_shown
from magcarrier.validation import ParameterError


@pytest.mark.parametrize(
    "kw",
    [
        {"n_scenes": 0},
        {"closed_loop_scenes": 0},
        {"speed": 0.0},
        {"planners": ("apf", "rrt")},
        {"planners": ()},
    ],
)
def test_planner_params_are_validated(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        planner_comparison.Params(**kw)


@pytest.mark.parametrize(
    "kw",
    [
        {"n_draws": 1},
        {"noise_std": 0.0},
        {"wall_speeds": ()},
        {"wall_speeds": (-1.0,)},
        {"settle_time": 1.0},
        {"start_time": 0.0},
        {"draw_seed": -1},
        {"prior": "wide"},
    ],
)
def test_mpc_params_are_validated(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        mpc_comparison.Params(**kw)


def _synthetic(n=12, spread=0.1, seed=0):
    """A result over ``n`` draws: per draw the MPC's metrics lower than the A-NPID's,
    those lower than the PID's; the PID fails on draw 0 (not reached)."""
    rng = np.random.default_rng(seed)
    p = mpc_comparison.Params(n_draws=n, rig=False)
    base = {"pid": 3.0, "anpid": 2.0, "mpc": 1.0}
    metrics = {
        "Fig 15 wall 35 µm/s": {
            c: {
                **{
                    k: v * (1 + spread * rng.standard_normal(n)) * 1e-6
                    for k in mpc_comparison.METRICS
                },
                "success": np.arange(n) > 0 if c == "pid" else np.ones(n, bool),
            }
            for c, v in base.items()
        }
    }
    t = np.arange(45) / 30.0
    start = {a: np.outer(np.full(n, 1e-5 * (k + 1)), np.ones(t.size)) * (1 + 0.1 * rng.random((n, 1)))
             for k, a in enumerate(mpc_comparison.START_ARMS)}  # fmt: skip
    labels = list(metrics)
    return mpc_comparison.Result(
        p, p.draws(), labels, {lb: "test" for lb in labels}, metrics, t, start
    )


def test_mpc_ranking_needs_resolved_paired_intervals():
    res = _synthetic()
    rks = mpc_comparison.rankings(res)
    assert [rk.metric for rk in rks] == list(mpc_comparison.METRICS)
    assert all(rk.best == "mpc" for rk in rks)
    assert all(rk.beats("anpid", "pid") and not rk.beats("pid", "anpid") for rk in rks)
    # the same means with a spread that swamps them: no controller is lowest
    noisy = mpc_comparison.rankings(_synthetic(n=4, spread=3.0, seed=1))
    assert any(rk.best is None for rk in noisy)
    st = mpc_comparison.stats(res)["Fig 15 wall 35 µm/s"]
    assert st["pid"]["failed"] == 1 and st["mpc"]["failed"] == 0
    assert st["pid"]["failed_lo"] > 0 and st["mpc"]["failed_lo"] == 0


def test_mpc_section_reports_three_metrics_paired_and_the_wall_start():
    res = _synthetic()
    rows, notes = mpc_shown.section(res)
    # per controller 3 means + failures, per pair 3 differences; the wall start's arms and
    # their differences to the PID over every draw and over the 11 the PID did not fail
    arms = len(mpc_comparison.START_ARMS)
    assert len(rows) == 3 * 4 + 3 * 3 + arms + 2 * (arms - 1)
    assert "ISE: lowest **MPC**" in notes and "max deviation: lowest **MPC**" in notes
    assert "Failed: PID 1/12, A-NPID 0/12, MPC 0/12" in notes
    assert "On the 11 draws on which no controller failed: ISE lowest **MPC**" in notes
    assert "On the 11 draws on which the PID did not fail" in notes
    claims = [r for r in rows if r.claim is not None]
    assert {r.claim.status for r in claims} == {"beyond the paper"}
    assert {r.claim.evidence for r in claims} == {"model"}
    # MPC − PID at the wall per metric, and the wall start of the start-up the comparison
    # uses, on the draws the PID did not fail
    assert len(claims) == 3 + 1
    assert "the PID did not fail" in claims[-1].quantity
    assert not any("0.0–0.0" in r.note for r in rows)


def test_mpc_failures_count_errors_ten_times_the_pids():
    res = _synthetic()
    m = res.metrics["Fig 15 wall 35 µm/s"]
    m["anpid"]["ise_m2s"][3] = 11 * m["pid"]["ise_m2s"][3]
    assert mpc_comparison.stats(res)["Fig 15 wall 35 µm/s"]["anpid"]["failed"] == 1


def test_mpc_record_round_trips_through_json(tmp_path):
    res = _synthetic()
    path = mpc_comparison.save(res, tmp_path / "mpc.json")
    from magcarrier.analysis import records

    rec = records.read(path)
    p = res.params
    # the synthetic result has one test: check it against its own labels
    layout = mpc_comparison._layout(p, res.labels)
    assert records.problem(rec, **layout) is None
    assert "other parameters: n_draws" in records.problem(
        rec, **mpc_comparison._layout(mpc_comparison.Params(n_draws=13), res.labels)
    )
    rec["metrics"]["Fig 15 wall 35 µm/s: sse_m"]["mpc"].pop()
    assert "mpc" in records.problem(rec, **layout)


def test_planner_choice_is_computed_from_the_numbers():
    """Two planners on two scenes: each criterion picks the planner its numbers favour."""
    p = planner_comparison.Params(n_scenes=1, planners=("apf", "fmm"))
    two = np.ones((2, 2))
    res = planner_comparison.Result(
        p,
        [],
        {},
        reached=np.array([[True, True], [True, False]]),
        length=np.array([[1.2, 1.2], [1.0, np.nan]]) * 1e-3,
        shortest=np.array([1.0, 1.0]) * 1e-3,
        clearance=np.array([[10.0, 10.0], [30.0, np.nan]]) * 1e-6,
        time_s=np.array([[1.0, 1.0], [60.0, 60.0]]) * 1e-3,
        cpu_s=np.array([[1.0, 1.0], [60.0, 60.0]]) * 1e-3,
        turning=two,
        curvature_peak=np.array([[5.0, 5.0], [2.0, np.nan]]) * 1e3,
        loop={
            ("apf", "mpc"): {"reached": np.array([True]), "collided": np.array([False]),
                             "max_dev_m": np.array([5e-6]), "ise_m2s": np.array([1e-9])},
            ("fmm", "mpc"): {},
        },
    )  # fmt: skip
    rec = planner_comparison.recommend(res)
    assert (rec.fastest, rec.shortest, rec.clearest, rec.smoothest) == ("apf", "fmm", "fmm", "fmm")
    assert rec.most_reliable == "apf" and rec.tracked == {"mpc": "apf"}
    # fmm: 1 of 2 scenes and 60 ms; apf meets both targets
    assert planner_comparison.meeting_targets(res) == ["apf"]
