"""The calibration study: dask and serial runs agree, closed-loop run s is on trial s's
plant with trial s's own fit (paired over plant draws, no extra calibration), the saved
record round-trips (and is refused, naming the file, when it is of another version, other
parameters, lacks an arm or its runs are not on the trials' plants), and the report's
per-coil distribution and closed-loop verdicts come from the numbers, with no interval of
zero width printed."""

from __future__ import annotations

import dataclasses
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest

from magcarrier.analysis import records
from magcarrier.analysis.statistics import UNRESOLVED, change_verdict
from magcarrier.experiments import rig_calibration as rc
from magcarrier.experiments import rig_calibration_record as rcr
from magcarrier.reporting.sections import rig_calibration as shown
from magcarrier.validation import ParameterError

TINY = rc.Params(n_trials=2, n_seeds=2, protocol=rc.QUICK_PROTOCOL, board="standin", speed=600e-6)
"""Two trials, a closed loop on each of their two plants (3 arms): 8 tasks; the closed loop
at 10x the study's speed, so each run is a tenth as long (all reach their goal)."""


@pytest.fixture(scope="module")
def serial():
    return rc.run(TINY, scheduler="serial")


@pytest.mark.slow
def test_dask_run_equals_the_serial_run(serial):
    """Two threaded workers of an in-process scheduler (its address is passed, as for a
    remote one): each trial and closed-loop run its own board and folder, so the results
    are bit-equal, the closed loop included."""
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        seen = []
        par = rc.run(TINY, scheduler=cluster.scheduler_address, on_task=lambda *a: seen.append(a))
    expected = [("trial", 0), ("trial", 1)] + [(a, s) for a in rc.ARMS for s in (0, 1)]
    assert sorted((kind, k) for kind, k, _ in seen) == sorted(expected)
    for kind, k, value in seen:  # what each task reported is its own result
        if kind == "trial":
            np.testing.assert_array_equal(value["fitted"], serial.fitted[k])
        else:
            assert value == (serial.ise_mm2s[kind][k], serial.sse_um[kind][k],
                             serial.outcomes[kind][k])  # fmt: skip
    for name in ("true", "fitted", "se", "true_latency", "fitted_latency", "rig_time_s"):
        np.testing.assert_array_equal(getattr(par, name), getattr(serial, name), err_msg=name)
    assert par.verdicts == serial.verdicts
    np.testing.assert_array_equal(par.example.measured, serial.example.measured)
    for arm in rc.ARMS:
        np.testing.assert_array_equal(par.ise_mm2s[arm], serial.ise_mm2s[arm], err_msg=arm)
        np.testing.assert_array_equal(par.sse_um[arm], serial.sse_um[arm], err_msg=arm)
        assert par.outcomes[arm] == serial.outcomes[arm]
    assert par.closed_loop_truth == serial.closed_loop_truth
    np.testing.assert_array_equal(par.closed_loop_trial, serial.closed_loop_trial)
    # the two trials are different plants (independent seeds), not one result twice
    assert not np.array_equal(serial.true[0], serial.true[1])


@pytest.mark.slow
def test_closed_loop_run_s_is_on_trial_s_plant_with_its_own_fit(serial, tmp_path):
    """Run s's plant is trial s's drawn plant (the factors the trial reports as true), and
    its calibrated arm reproduces a run made here, independently of the study's plumbing,
    on draw_truth(s) with trial s's fitted calibration and noise seed s."""
    assert serial.closed_loop_truth == [rc.draw_truth(TINY, s) for s in (0, 1)]
    np.testing.assert_array_equal(serial.closed_loop_trial, [0, 1])
    for s, truth in enumerate(serial.closed_loop_truth):
        np.testing.assert_array_equal(truth.core_factors, serial.true[s])
        assert truth.latency_frames == serial.true_latency[s]
    assert serial.closed_loop_truth[0] != serial.closed_loop_truth[1]  # two plants
    truth1, cal1 = rc.draw_truth(TINY, 1), rc.run_trial(TINY, 1)["fit"].calibration
    here = rc.closed_loop_run(truth1, cal1, seed=1, speed=TINY.speed, board="standin",
                              root=str(tmp_path))  # fmt: skip
    assert here == (serial.ise_mm2s["calibrated"][1], serial.sse_um["calibrated"][1],
                    serial.outcomes["calibrated"][1])  # fmt: skip
    table = rc.tables(serial)["rig_calibration_closed_loop"]
    np.testing.assert_array_equal(table["trial"], [0, 1])
    np.testing.assert_array_equal(table["noise_seed"], [0, 1])
    rec = rcr.to_record(serial)
    assert rec["version"] == 3 and rec["closed_loop_plants"] == {"trial": [0, 1], "seed": [0, 1]}


@pytest.mark.slow
def test_record_round_trips_and_rechecks_trial_0(serial, tmp_path):
    rec = json.loads(json.dumps(rcr.to_record(serial, saved_by="test")))
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rec}}}))
    assert rcr.bench_record(path) == rec
    back = rc.obtain(TINY, record=path)  # reads the record, re-runs trial 0
    assert back.closed_loop_truth == serial.closed_loop_truth  # the trials' plants again
    np.testing.assert_array_equal(back.closed_loop_trial, [0, 1])
    for arm in rc.ARMS:
        np.testing.assert_array_equal(back.ise_mm2s[arm], serial.ise_mm2s[arm])
    np.testing.assert_array_equal(back.fitted, serial.fitted)
    np.testing.assert_array_equal(back.fitted_latency, serial.fitted_latency)
    np.testing.assert_array_equal(back.example.measured, serial.example.measured)
    assert back.record_check == {"max_rel_diff": 0.0, "latency_equal": True}
    assert "saved record (test)" in back.source
    _, notes = shown.section(back)
    assert "trial 0 re-run here reproduces it" in notes
    assert "Closed loop, paired over 2 plant draws: run s is on trial s's unseen" in notes
    assert rcr.bench_record(tmp_path / "missing.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert rcr.bench_record(tmp_path / "bad.json") is None


@pytest.mark.slow
def test_record_of_other_parameters_is_refused(serial):
    rec = rcr.to_record(serial)
    other = rc.Params(n_trials=2, n_seeds=2, protocol=rc.QUICK_PROTOCOL, seed=7, board="standin")
    with pytest.raises(ValueError, match="other parameters: seed"):
        rcr.from_record(other, rec)
    with pytest.raises(ValueError, match="version"):
        rcr.from_record(TINY, {**rec, "version": 0})


def test_more_closed_loop_draws_than_trials_is_refused():
    """Run s needs trial s's plant and fit: n_seeds <= n_trials."""
    with pytest.raises(ParameterError, match=r"n_seeds = 3 .* <= n_trials = 2"):
        rc.Params(n_trials=2, n_seeds=3)
    with pytest.raises(ParameterError, match="n_seeds"):
        rc.Params.for_mode(False, n_trials=5, n_seeds=6)
    assert rc.Params(n_trials=2, n_seeds=2).n_seeds == 2  # as many as trials: allowed


@pytest.mark.slow
def test_obtain_runs_here_when_the_record_does_not_apply(serial, tmp_path, monkeypatch):
    calls = []

    def fake_run(params, **kw):
        calls.append(params)
        return rc.Result(**{**serial.__dict__, "params": params})

    monkeypatch.setattr(rc, "run", fake_run)
    one = dataclasses.replace(TINY, n_trials=1, n_seeds=0)
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rcr.to_record(serial)}}}))
    res = rc.obtain(one, record=path)
    why = "calibration record was made with other parameters: n_seeds, n_trials"
    assert res.source == f"run here (the saved record does not apply: {why})"
    assert rc.obtain(one, record=None).source == "run here (asked to run here)"
    assert rc.obtain(one, record=tmp_path / "none.json").source == "run here (no saved record)"
    assert calls == [one, one, one]


def _fabricated() -> rc.Result:
    """Three trials (the third fitted exactly) and a closed loop on each of their plants."""
    true = np.array([[5.0, 5.5, 4.5, 6.0], [4.8, 5.2, 5.9, 4.4], [5.1, 4.9, 5.3, 5.0]])
    fitted = true * np.array([[1.001, 0.999, 1.0, 1.002], [1.0, 1.08, 1.0, 1.0], [1.0] * 4])
    t = np.linspace(0, 1, 30)
    return rc.Result(
        params=rc.Params(n_trials=3, n_seeds=3),
        true=true,
        fitted=fitted,
        se=np.full_like(true, 0.01),
        true_latency=np.array([1, 2, 0]),
        fitted_latency=np.array([1, 2, 0]),
        rig_time_s=np.array([71.0, 72.0, 71.5]),
        verdicts=["good", "fair", "good"],
        example=SimpleNamespace(t=t, measured=np.zeros((30, 2)), predicted=np.zeros((30, 2))),
        ise_mm2s={  # per draw -50, -45.5, -50 %
            "uncalibrated": np.array([2.0, 2.2, 1.8]),
            "calibrated": np.array([1.0, 1.2, 0.9]),
        },
        sse_um={"uncalibrated": np.array([3.0, 3.0, 3.0]), "calibrated": np.array([3.0, 2.7, 3.3])},
        outcomes={"uncalibrated": ["reached"] * 3, "calibrated": ["reached", "reached", "timeout"]},
        closed_loop_trial=np.arange(3),
    )


def test_per_coil_distribution_and_verdicts_are_computed():
    res = _fabricated()
    s = rc.summary(res)
    pc = s["per_coil"]
    assert pc["-x"]["max_abs_error_pct"] == pytest.approx(8.0)
    assert pc["-x"]["median_abs_error_pct"] == pytest.approx(0.1)  # of 0.1, 8 and 0 %
    assert pc["-x"]["within_tolerance_fraction"] == pytest.approx(2 / 3)
    assert pc["+y"]["max_abs_error_pct"] == 0.0
    z = (res.fitted - res.true) / 0.01
    assert s["z_abs_max"] == pytest.approx(np.abs(z).max())
    assert s["z_std"] == pytest.approx(z.std(ddof=1))
    _, notes = shown.section(res)
    assert "11 of 12 coil factors are within 5%" in notes
    assert "σ are too small" in notes  # z spread ≫ 1 here
    assert "lowers ISE" in notes and "does not change significantly SSE" in notes
    # why not, from the verdict's own statistic: per-draw relative changes 0, -10, +10 %
    assert (
        "Per plant draw, the SSE change ranges from -10 to +10 % (standard deviation 10 %" in notes
    )
    assert "draws (here" not in notes  # a zero mean change: no draw count to resolve it
    assert (
        "Closed loop, paired over 3 plant draws: run s is on trial s's unseen true plant" in notes
    )
    assert "seeds per arm" not in notes and "mismatched plant" not in notes
    assert "the ISE change ranges" not in notes  # ISE is resolved: no excuse for it
    assert "calibrated 2 reached, 1 timeout" in notes
    coils = rc.tables(res)["rig_calibration_coils"]
    assert list(coils["coil"]) == ["+x", "-x", "+y", "-y"]
    np.testing.assert_allclose(coils["within_tolerance_fraction"], [1, 2 / 3, 1, 1])
    assert list(rc.tables(res)["rig_calibration_trials"]["verdict"]) == ["good", "fair", "good"]


def test_verdict_raises_when_the_interval_is_above_zero():
    res = _fabricated()
    res.ise_mm2s = {
        "uncalibrated": np.array([1.0, 1.1, 0.9]),
        "calibrated": np.array([2, 2.0, 1.8]),  # +100, +82, +100 % per draw
    }
    assert "raises ISE" in shown.section(res)[1]


def test_figure_shows_every_draw_and_every_coil():
    import matplotlib.pyplot as plt

    res = _fabricated()
    fig = shown.figures(res)["rig_calibration"]
    ax_err, ax_z, _, ax_cl = fig.axes
    assert sum(len(line.get_xdata()) for line in ax_cl.lines if line.get_marker() == "o") == 6
    heights = [p.get_height() * p.get_width() for p in ax_z.patches]
    assert sum(heights) == pytest.approx(1.0)  # a density over all 12 normalised errors
    assert ax_cl.get_ylabel() == "change vs uncalibrated, per plant draw (%)"
    assert ax_cl.get_title() == "closed loop over 3 plant draws, the trials' plants (A-NPID)"
    assert len(ax_err.containers) == 4  # one errorbar set per coil
    plt.close(fig)
    res.ise_mm2s, res.sse_um = {}, {}
    fig = shown.figures(res)["rig_calibration"]
    assert not fig.axes[3].axison
    plt.close(fig)


def test_expected_coverages_are_the_normal_ones():
    """Independent of Φ: P(|Z| <= 2) is the χ²(1) distribution's P(Z² <= 4)."""
    from scipy import stats

    assert rc.TWO_SE_COVERAGE == pytest.approx(stats.chi2.cdf(4.0, 1), rel=1e-12)
    assert rc.ALL_FOUR_2SE_COVERAGE == pytest.approx(stats.chi2.cdf(4.0, 1) ** 4, rel=1e-12)
    assert round(rc.ALL_FOUR_2SE_COVERAGE, 3) == 0.830
    rows, _ = shown.section(_fabricated())
    row = next(r for r in rows if r.quantity.startswith("trials with all four"))
    assert row.note.startswith("≈ 83% expected from exact 2σ intervals alone")


def test_tolerance_and_path_length_in_the_text_come_from_the_parameters():
    res = _fabricated()
    res.params = rc.Params(n_trials=3, n_seeds=3, tolerance=0.02)
    rows, notes = shown.section(res)
    assert rows[0].quantity == "trials with the coil's factor within 2 % and inside 2σ (worst coil)"
    assert rows[1].quantity == "trials with all four coils within 2 % and inside 2σ"
    assert "5 %" not in " ".join(r.quantity for r in rows)
    length = np.hypot(1.6e-3, 0.8e-3)  # the straight reference's end points, ±(0.8, 0.4) mm
    assert rc.closed_loop_path_length() == pytest.approx(length, rel=1e-12)
    assert f"straight {length * 1e3:.2f} mm reference" in notes and "1.79 mm" in notes


def test_too_small_sigma_note_quotes_the_measured_coverage():
    res = _fabricated()  # 11 of the 12 normalised errors have |z| <= 2
    s = rc.summary(res)
    assert s["within_2se_fraction"] == pytest.approx(11 / 12)
    notes = shown.section(res)[1]
    assert "its 2σ intervals hold 92% of the true factors (exact ones 95%)" in notes
    assert "less than 95" not in notes


@pytest.mark.parametrize(
    ("check", "word"),
    [
        ({"max_rel_diff": 0.0, "latency_equal": True}, "reproduces"),
        ({"max_rel_diff": 1e-3, "latency_equal": True}, "differs from"),
        ({"max_rel_diff": 0.0, "latency_equal": False}, "differs from"),
    ],
)
def test_record_check_verdict_needs_equal_factors_and_latency(check, word):
    res = _fabricated()
    res.record_check, res.record_path = check, "some/results.json"
    notes = shown.section(res)[1]
    assert f"trial 0 re-run here {word} it" in notes
    assert "read from `some/results.json`" in notes
    res.record_path = None
    assert "read from a saved record;" in shown.section(res)[1]


def test_obtain_names_the_record_file_it_read(tmp_path, monkeypatch):
    """The report names the given results.json, not the default one (trial 0's re-run is
    replaced by the record's own trial 0: no simulation here)."""
    res = _with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7])
    params = rc.Params(n_trials=3, n_seeds=3, board="standin")
    res.params = params
    rec = json.loads(json.dumps(rcr.to_record(res, saved_by="test")))
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rec}}}))

    def fake_trial(params, k):
        return {"fitted": res.fitted[k], "fitted_latency": res.fitted_latency[k], "fit": None}

    monkeypatch.setattr(rc, "run_trial", fake_trial)
    back = rc.obtain(params, record=path)
    assert back.record_path == str(path)
    assert back.record_check == {"max_rel_diff": 0.0, "latency_equal": True}
    notes = shown.section(back)[1]
    assert f"read from `{path}`" in notes and rcr.BENCH_RESULTS not in notes
    for arm in rc.ARMS:  # all three arms come back
        np.testing.assert_array_equal(back.ise_mm2s[arm], res.ise_mm2s[arm])
        np.testing.assert_array_equal(back.sse_um[arm], res.sse_um[arm])
        assert back.outcomes[arm] == res.outcomes[arm]
    assert back.closed_loop_truth == [rc.draw_truth(params, s) for s in range(3)]
    # a record of the study on one fixed plant (version 2), or one that lost an arm, is refused
    with pytest.raises(ValueError, match=f"^{path}: calibration record version 2, expected 3$"):
        rcr.from_record(params, {**rec, "version": rcr.RECORD_VERSION - 1}, str(path))
    plants = {"trial": [0, 2, 1], "seed": [0, 1, 2]}  # run 1 on trial 2's plant: refused
    with pytest.raises(ValueError, match=r"closed-loop runs are not on the trials' plants"):
        rcr.from_record(params, {**rec, "closed_loop_plants": plants}, str(path))
    old = {k: v for k, v in rec.items() if k != "closed_loop_plants"}
    with pytest.raises(ValueError, match="calibration record has no 'closed_loop_plants'"):
        rcr.from_record(params, old)
    cl = {k: {a: v for a, v in d.items() if a != "oracle"} for k, d in rec["closed_loop"].items()}
    with pytest.raises(
        ValueError, match="arm 'oracle' has 0 ise_mm2s values, expected n_seeds = 3"
    ):
        rcr.from_record(params, {**rec, "closed_loop": cl})


def test_a_calibration_run_that_does_not_reach_names_its_outcome(monkeypatch, tmp_path):
    """A run ended by the link (here: its result rewritten to 'aborted' after recording)
    is not fitted as if it were a trial: the error names the outcome, the frames and the
    dataset, instead of a fit's 'too few frames'."""
    import dataclasses

    from magcarrier.rig.run import loop

    real_run = loop.ControlLoop.run

    def aborted(self, *a, **k):
        res = real_run(self, *a, **k)
        return dataclasses.replace(res, outcome="aborted", error="LinkError: no reply")

    monkeypatch.setattr(loop.ControlLoop, "run", aborted)
    truth = rc.draw_truth(TINY, 0)
    with pytest.raises(rc.StudyRunError, match=r"ended 'aborted' after \d+ frames.*no reply"):
        rc.calibrate_sim(truth, TINY.protocol, seed=0, board="standin", root=str(tmp_path))


def test_worst_coil_pass_probability_against_a_direct_count():
    """P(all 4 coils hold their truth in >= 90 % of n trials) for exact 2σ intervals,
    against the binomial sum written out, and by Monte Carlo."""
    from math import ceil, comb

    p = rc.TWO_SE_COVERAGE
    for n in (1, 10, 20, 50):
        need = ceil(0.9 * n)
        one = sum(comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(need, n + 1))
        assert rc.worst_coil_pass_probability(n) == pytest.approx(one**4, rel=1e-12)
    rng = np.random.default_rng(0)
    inside = rng.random((20_000, 20, 4)) < p  # 20,000 studies of 20 trials × 4 coils
    mc = np.mean(np.all(inside.sum(axis=1) >= 18, axis=1))
    assert mc == pytest.approx(rc.worst_coil_pass_probability(20), abs=0.01)
    assert rc.worst_coil_pass_probability(20) == pytest.approx(0.78, abs=0.005)
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="n_trials"):
            rc.worst_coil_pass_probability(bad)
    with pytest.raises(ValueError, match="coils"):
        rc.worst_coil_pass_probability(20, coils=0)


def test_why_unresolved_uses_the_verdicts_relative_change_and_counts_draws():
    """The explanation is on (b − a)/a per plant draw, as the verdict's interval; the draw
    count is where 1.96·sd/√n falls below |mean|."""
    from scipy import stats

    unc = np.array([2.0, 4.0, 1.0, 5.0])
    cal = np.array([2.1, 3.6, 1.05, 5.5])  # +5, -10, +5, +10 %: mean +2.5, absolute mean +0.0625
    text = shown.why_unresolved({"uncalibrated": unc, "calibrated": cal}, "SSE")
    rel = (cal - unc) / unc * 100
    sd = rel.std(ddof=1)
    need = int(np.ceil((stats.norm.ppf(0.975) * sd / rel.mean()) ** 2))
    assert "ranges from -10 to +10 %" in text and f"mean {rel.mean():+.3g} %" in text
    assert (
        f"about {need} plant draws (here 4)" in text and f"{sd / rel.mean():.2g}× the mean" in text
    )
    assert shown.why_unresolved({"uncalibrated": unc[:1], "calibrated": cal[:1]}, "SSE") == ""


def test_a_study_run_error_places_events_before_the_first_frame(monkeypatch):
    """Events recorded before the run (a failed first STATUS) have no frame: the message
    says so instead of failing on int(None)."""
    ds = SimpleNamespace(
        events=[
            {"kind": "link_error", "frame_index": None, "detail": "STATUS before the run failed"},
            {"kind": "retry", "frame_index": 4.0, "detail": "SET: attempt 2 of 3"},
        ]
    )
    from magcarrier.rig.boards import calibration_trials as ct

    monkeypatch.setattr(ct, "load", lambda path: ds)
    res = SimpleNamespace(outcome="aborted", frames=5, error=None, path="/nowhere")
    with pytest.raises(rc.StudyRunError) as err:
        ct._require_reached(res, "calibration run (seed 1)")
    msg = str(err.value)
    assert "link_error before the first frame: STATUS before the run failed" in msg
    assert "retry at frame 4: SET: attempt 2 of 3" in msg and "ended 'aborted' after 5" in msg
    assert ct._event_place({"frame_index": float("nan")}) == "before the first frame"
    ct._require_reached(SimpleNamespace(outcome="reached"), "x")  # reached: nothing raised


def _with_oracle(ise_oracle, sse_oracle) -> rc.Result:
    res = _fabricated()
    res.ise_mm2s["oracle"] = np.asarray(ise_oracle, dtype=float)
    res.sse_um["oracle"] = np.asarray(sse_oracle, dtype=float)
    res.outcomes["oracle"] = ["reached"] * 3
    return res


def test_oracle_arm_explains_an_unresolved_change_no_calibration_could_make():
    """ISE: calibrated 2.0/2.2/1.8 → 1.0/1.2/0.9, oracle → 0.8/0.9/0.7: the calibration
    makes (2 − 31/30)/(2 − 0.8) = 81 % of the oracle's change. SSE: the oracle's change
    (0, +10, -10 %) is not resolved either, so the text says no calibration could."""
    res = _with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7])
    s = rc.summary(res)
    unc, cal, ora = (res.ise_mm2s[a] for a in rc.ARMS)
    assert s["ise_oracle_change_pct"] == pytest.approx(np.mean((ora - unc) / unc) * 100)
    assert s["ise_oracle_mean"] == pytest.approx(0.8)
    assert s["ise_calibrated_vs_oracle_pct"] == pytest.approx(np.mean((cal - ora) / ora) * 100)
    assert s["ise_share_of_oracle"] == pytest.approx((2.0 - 3.1 / 3) / (2.0 - 0.8))
    assert s["sse_share_of_oracle"] is None and s["sse_share_of_oracle_ci95"] == [None, None]
    rows, notes = shown.section(res)
    row = next(r for r in rows if r.quantity == "closed loop ISE, oracle (true plant) vs not")
    assert (
        row.ours == f"{s['ise_oracle_change_pct']:+.1f}" and "reference, not a target" in row.note
    )
    assert "knowing the plant lowers ISE and does not change significantly SSE" in notes
    assert (
        "The calibration makes 81 % of the oracle's change of the mean ISE (95 % bootstrap" in notes
    )
    lo, hi = s["sse_oracle_change_ci95_pct"]
    assert (
        "does not resolve a change of SSE either over 3 plant draws (for the true plants, mean "
        f"per-draw changes beyond {lo:+.1f} to {hi:+.1f} % are excluded at 95 %" in notes
    )
    assert "is not shown to miss a change of SSE" in notes
    assert "oracle 3 reached" in notes
    assert "on the same draws and seeds" in notes
    table = rc.tables(res)["rig_calibration_closed_loop"]
    np.testing.assert_array_equal(table["sse_oracle_um"], [3.0, 3.3, 2.7])


def test_oracle_arm_names_what_the_calibration_leaves_wrong():
    res = _with_oracle([0.8, 0.88, 0.72], [1.5, 1.6, 1.4])  # the oracle halves SSE
    notes = shown.section(res)[1]
    assert "While knowing the plant lowers SSE, the calibration does not resolve a change" in notes
    cal, ora = res.sse_um["calibrated"], res.sse_um["oracle"]
    vs = np.mean((cal - ora) / ora) * 100
    assert f"the calibrated arm's SSE differs from the oracle's ({vs:+.1f} %, 95 % CI" in notes
    assert "shows in SSE" in notes and "of SSE either" not in notes


def test_oracle_arm_says_when_the_draws_cannot_tell_the_calibration_from_its_target():
    """The oracle lowers SSE, but the calibrated arm's difference from it is not resolved:
    the text does not claim a shortfall."""
    res = _with_oracle([0.8, 0.88, 0.72], [1.5, 1.6, 1.4])
    res.sse_um["calibrated"] = np.array([3.0, 1.0, 2.0])  # vs oracle: +100, -37.5, +43 %
    s = rc.summary(res)
    assert change_verdict(*s["sse_change_ci95_pct"]) == UNRESOLVED
    assert change_verdict(*s["sse_oracle_change_ci95_pct"]) == "lowers"
    lo, hi = s["sse_calibrated_vs_oracle_ci95_pct"]
    assert lo < 0 < hi
    notes = shown.section(res)[1]
    assert "its difference from the oracle is not resolved either" in notes
    assert (
        "do not tell whether the calibration falls short" in notes and "shows in SSE" not in notes
    )


def test_one_closed_loop_draw_gives_no_interval_and_no_verdict():
    res = _with_oracle([0.8], [3.0])
    for d in (res.ise_mm2s, res.sse_um):
        for arm in ("uncalibrated", "calibrated"):
            d[arm] = d[arm][:1]
    res.outcomes = {a: ["reached"] for a in rc.ARMS}
    s = rc.summary(res)
    assert s["closed_loop_draws"] == 1 and s["ise_share_of_oracle"] is None
    notes = shown.section(res)[1]
    assert "With 1 plant draw there is no interval: nothing is resolved." in notes
    assert "no interval (fewer than two plant draws)" in notes
    assert "Knowing the plant" not in notes and "interval holds 0" not in notes


def test_a_record_without_the_oracle_arm_is_reported_without_it():
    """Results of two arms (an older study's, or an oracle not run) give no oracle keys,
    rows or paragraph, and the figure's two columns."""
    import matplotlib.pyplot as plt

    res = _fabricated()
    s = rc.summary(res)
    assert not any("oracle" in k for k in s)
    rows, notes = shown.section(res)
    assert "oracle" not in notes and not any("oracle" in r.quantity for r in rows)
    fig = shown.figures(res)["rig_calibration"]
    assert [t.get_text() for t in fig.axes[3].get_xticklabels()] == [
        "ISE, calibrated", "SSE, calibrated"
    ]  # fmt: skip
    plt.close(fig)
    fig = shown.figures(_with_oracle([0.8, 0.88, 0.72], [3.0, 3.3, 2.7]))["rig_calibration"]
    ticks = [t.get_text() for t in fig.axes[3].get_xticklabels()]
    assert ticks == ["ISE, calibrated", "ISE, oracle", "SSE, calibrated", "SSE, oracle"]
    plt.close(fig)


def test_no_bootstrap_interval_is_said(monkeypatch):
    monkeypatch.setattr(rc, "share_of_oracle", lambda d: (0.83, float("nan"), float("nan")))
    s = rc.summary(_with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7]))
    assert s["ise_share_of_oracle"] == 0.83 and s["ise_share_of_oracle_ci95"] == [None, None]
    notes = shown.section(_with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7]))[1]
    assert (
        "of the oracle's change of the mean ISE (no bootstrap interval of non-zero width could be formed)"
        in notes
    )


def test_no_share_when_the_means_and_the_per_seed_changes_disagree():
    """Per seed the oracle lowers SSE by 10 % on nine seeds and raises it by 10 % on one
    large seed: the mean per-seed change is resolved (about -8 %), but the arms' mean rises
    (1.90 → 1.91 µm), so a share of the change of the means would have the wrong sign and
    none is given; with the large seed removed (and the oracle's change varying from draw
    to draw: a change the same on every draw is no evidence) it is."""
    res = _with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7])
    unc = np.r_[np.ones(9), 10.0]
    res.sse_um = {
        "uncalibrated": unc,
        "calibrated": unc * 0.95,
        "oracle": np.r_[0.9 * np.ones(9), 11.0],
    }
    res.ise_mm2s = {arm: np.r_[v, v, v, v[:1]] for arm, v in res.ise_mm2s.items()}
    res.outcomes = {arm: ["reached"] * 10 for arm in rc.ARMS}
    s = rc.summary(res)
    assert change_verdict(*s["sse_oracle_change_ci95_pct"]) == "lowers"
    assert res.sse_um["oracle"].mean() > unc.mean()
    assert s["sse_share_of_oracle"] is None and s["ise_share_of_oracle"] is not None
    res.sse_um = {arm: v[:9] for arm, v in res.sse_um.items()}
    res.ise_mm2s = {arm: v[:9] for arm, v in res.ise_mm2s.items()}
    assert rc.summary(res)["sse_share_of_oracle"] is None  # -10 % on every draw: degenerate
    res.sse_um["oracle"] = np.r_[[0.89, 0.91] * 4, 0.9]  # mean 0.9 still
    assert rc.summary(res)["sse_share_of_oracle"] == pytest.approx((1 - 0.95) / (1 - 0.9))


@pytest.mark.parametrize("scheduler", ["serial", "dask"])
def test_each_arm_gives_the_host_its_own_calibration(scheduler, monkeypatch):
    """Run s is on trial s's plant in every arm, with noise seed s: the uncalibrated arm
    with no calibration, the calibrated arm with trial s's own fit (not another trial's),
    the oracle with trial s's true plant. Each trial is calibrated once, and nothing else
    is (the closed loop reuses the trials' fits). (Each fake run returns, as its ISE, which
    plant, calibration and seed it was given: a dask task's side effects happen on a copy.)"""
    from dask.distributed import LocalCluster

    n = 3
    truths = [_plant(1.0 + 0.1 * k) for k in range(n)]
    fits = [_plant(2.0 + 0.1 * k) for k in range(n)]
    calls = []  # seen in the serial run only (a dask task may run on a copy)

    def fake_trial(params, k):
        calls.append(k)
        return _fake_trial(truths[k], fits[k])

    def fake_loop(params, truth, calibration, seed):
        plant = truths.index(truth)
        arm = 0 if calibration is None else 1 if calibration in fits else 2
        own = {0: True, 1: calibration == fits[plant], 2: calibration == truth}[arm]
        return (100.0 * plant + 10.0 * arm + seed, float(own), "reached")

    def no_calibration(*a, **k):
        raise AssertionError("a closed-loop run calibrated again")

    monkeypatch.setattr(rc, "_closed_loop", fake_loop)
    monkeypatch.setattr(rc, "run_trial", fake_trial)
    monkeypatch.setattr(rc, "calibrate_sim", no_calibration)
    params = rc.Params(n_trials=n, n_seeds=2, protocol=rc.QUICK_PROTOCOL, board="standin")
    seen = []  # every task, as the client reports it
    if scheduler == "serial":
        res = rc.run(params, scheduler="serial", on_task=lambda *a: seen.append(a[:2]))
        assert calls == [0, 1, 2]
    else:
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster:
            res = rc.run(params, scheduler=cluster.scheduler_address,
                         on_task=lambda *a: seen.append(a[:2]))  # fmt: skip
    # one task per trial and per arm and draw: no calibration task for the closed loop
    expected = [("trial", k) for k in range(n)] + [(a, s) for a in rc.ARMS for s in (0, 1)]
    assert sorted(seen) == sorted(expected)
    assert list(res.ise_mm2s) == list(rc.ARMS)
    for k, arm in enumerate(rc.ARMS):
        # draw s: trial s's plant (100 s), this arm's calibration (10 k), noise seed s
        np.testing.assert_array_equal(res.ise_mm2s[arm], [10.0 * k, 100 + 10.0 * k + 1], arm)
        np.testing.assert_array_equal(res.sse_um[arm], [1.0, 1.0], arm)  # trial s's own
        assert res.outcomes[arm] == ["reached", "reached"]
    assert res.closed_loop_truth == truths[:2]
    np.testing.assert_array_equal(res.closed_loop_trial, [0, 1])


def _plant(factor: float) -> rc.PlantCalibration:
    return rc.PlantCalibration(core_factors=(factor,) * 4, model_core_factor=1.0)


def _fake_trial(truth: rc.PlantCalibration, fitted: rc.PlantCalibration) -> dict:
    t = np.linspace(0, 1, 5)
    return {
        "true": truth.core_factors, "fitted": fitted.core_factors, "se": (0.1,) * 4,
        "true_latency": 1, "fitted_latency": 1, "rig_time_s": 70.0, "verdict": "good",
        "fit": SimpleNamespace(t=t, measured=np.zeros((5, 2)), predicted=np.zeros((5, 2)),
                               calibration=fitted),
        "truth": truth,
    }  # fmt: skip


def test_the_saved_bench_record_loads_unchanged(monkeypatch):
    """The record ``make bench`` saved (read by notebook 11) is of the default parameters
    and maps back to the same JSON: the layout on disk has not changed. (Trial 0's re-run
    is replaced by the record's own trial 0: no simulation here.)"""
    from magcarrier.resources import source_root

    root = source_root()
    if root is None or not (root / rcr.BENCH_RESULTS).is_file():
        pytest.skip("no saved bench results in this checkout")
    raw = json.loads((root / rcr.BENCH_RESULTS).read_text(encoding="utf-8"))
    saved = raw["benchmarks"]["calibration"]["record"]
    assert rcr.bench_record() == saved
    params = rc.Params.for_mode(False)
    assert rcr.record_problem(params, saved) is None
    tr = saved["trials"]

    def fake_trial(params, k):
        return {"fitted": tr["fitted"][k], "fitted_latency": tr["fitted_latency"][k], "fit": None}

    monkeypatch.setattr(rc, "run_trial", fake_trial)
    back = rc.obtain(params)
    assert back.source == "saved record (make bench)" and back.record_path == rcr.BENCH_RESULTS
    extra = {
        k: saved[k]
        for k in saved
        if k not in ("version", "params", "board", "trials", "closed_loop")
    }
    again = json.loads(json.dumps(rcr.to_record(_with_board(back, saved["board"]), **extra)))
    assert again == saved


def _with_board(res: rc.Result, board: str) -> rc.Result:
    """``res`` with its parameters' board set to ``board`` (a record does not check it)."""
    import dataclasses

    return dataclasses.replace(res, params=dataclasses.replace(res.params, board=board))


def test_records_write_read_and_refuse_naming_the_file(tmp_path):
    rec = {"version": 3, "params": {"n": 2, "k": 1.5}, "data": {"x": [1.0, 2.0]}}
    path = records.write(tmp_path / "rec.json", {**rec, "nan": float("nan")})
    assert json.loads(path.read_text(encoding="utf-8"))["nan"] is None  # strict JSON
    assert records.read(path) == {**rec, "nan": None}
    nested = tmp_path / "results.json"
    records.write(nested, {"version": 1, "benchmarks": {"study": {"record": rec}}})
    assert records.read(nested, at=("benchmarks", "study", "record")) == rec
    assert records.read(nested, at=("benchmarks", "other", "record")) is None
    assert records.read(tmp_path / "missing.json") is None
    (tmp_path / "latin1.json").write_bytes(b'{"a": "\xe9"}')  # not UTF-8: no record
    assert records.read(tmp_path / "latin1.json") is None
    (tmp_path / "list.json").write_text("[1, 2]")
    assert records.read(tmp_path / "list.json") is None
    with pytest.raises(ValueError, match="needs a 'version'"):
        records.write(tmp_path / "x.json", {"params": {}})

    series = (records.Series("data", ("x",), 2, "n"),)
    layout = {"what": "test record", "version": 3, "params": {"n": 2, "k": 1.5}, "series": series}
    records.check(rec, path, **layout)  # of the layout: nothing raised
    cases = [
        ({**rec, "version": 2}, "test record version 2, expected 3"),
        ({**rec, "params": {"n": 2, "k": 1.5, "new": 0}}, "other parameters: new"),
        ({**rec, "params": {"n": 3, "k": 1.5}}, "other parameters: n"),
        ({k: v for k, v in rec.items() if k != "data"}, "test record has no 'data'"),
        ({**rec, "data": {"x": [1.0]}}, "test record's data 'x' has 1 values, expected n = 2"),
        ([rec], "test record is not a JSON object"),
    ]
    for bad, why in cases:
        assert why in records.problem(bad, **layout)
        with pytest.raises(ValueError) as err:
            records.check(bad, path, **layout)
        msg = str(err.value)
        assert msg.startswith(f"{path}: ") and why in msg and "\n" not in msg


@pytest.mark.slow
def test_a_calibration_record_without_a_trial_field_is_refused(serial, tmp_path):
    rec = json.loads(json.dumps(rcr.to_record(serial)))
    del rec["trials"]["se"]
    why = "calibration record's trials 'se' has 0 values, expected n_trials = 2"
    assert rcr.record_problem(TINY, rec) == why
    with pytest.raises(ValueError, match=f"^results.json: {why}$"):
        rcr.from_record(TINY, rec, "results.json")
    path = tmp_path / "results.json"
    records.write(path, {"version": 1, "benchmarks": {"calibration": {"record": rec}}})
    assert rcr.bench_record(path) == rec


_INTERVAL = re.compile(r"([+-]?\d+(?:\.\d+)?) to ([+-]?\d+(?:\.\d+)?) %")


def _printed_intervals(text: str) -> list[tuple[str, str]]:
    return _INTERVAL.findall(text)


def test_a_change_the_same_on_every_draw_is_no_evidence():
    """Every draw halves ISE exactly (and the oracle takes 60 % off on every draw): the
    t intervals have zero width, so no interval is printed and no change is claimed, and
    no share of the oracle's change is taken."""
    res = _with_oracle([0.8, 0.88, 0.72], [3.0, 3.3, 2.7])
    res.ise_mm2s["calibrated"] = res.ise_mm2s["uncalibrated"] * 0.5
    s = rc.summary(res)
    assert s["ise_change_degenerate"] and s["ise_oracle_change_degenerate"]
    assert not s["sse_change_degenerate"]
    assert s["ise_change_pct"] == pytest.approx(-50.0)
    assert s["ise_share_of_oracle"] is None
    rows, notes = shown.section(res)
    assert "the calibration does not change significantly ISE" in notes
    assert "lowers ISE" not in notes
    assert "The ISE change is the same on every draw (-50 %): an interval of zero width" in notes
    assert "no interval: every plant draw gives the same change (zero width)" in notes
    assert "Knowing the plant exactly gives the same change of ISE on every draw (-60 %)" in notes
    row = next(r for r in rows if r.quantity == "closed loop ISE, calibrated vs not")
    assert row.note.startswith("no interval: every plant draw gives the same change")
    for a, b in _printed_intervals(notes + " ".join(r.note for r in rows)):
        assert a != b


def test_no_printed_interval_has_zero_width():
    """An interval whose ends round alike at one decimal gets more decimals; one of zero
    width (to 12 decimals) or not formed is said in words."""
    assert shown.range_words(-3.21, -3.19) == "-3.21 to -3.19"
    assert shown.range_words(-3.24, -3.16) == "-3.24 to -3.16"
    assert shown.range_words(-3.3, -3.1) == "-3.3 to -3.1"
    assert shown.range_words(80.2, 80.4, digits=0, signed=False) == "80.2 to 80.4"
    assert shown.range_words(1.0, 1.0) is None
    assert shown.range_words(float("nan"), 1.0) is None
    assert shown.ci_words(-4.0, -2.0) == "95 % CI -4.0 to -2.0 %"
    assert shown.ci_words(-4.0, -2.0, degenerate=True).startswith("no interval: every plant")
    assert shown.ci_words(2.0, 2.0).startswith("no interval: every plant draw")
    assert shown.ci_words(float("nan"), float("nan")) == "no interval (fewer than two plant draws)"
    res = _with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7])
    rows, notes = shown.section(res)
    found = _printed_intervals(notes + " ".join(r.note for r in rows))
    assert len(found) >= 6  # the changes' intervals, the share's, the oracle's bound
    assert all(a != b for a, b in found)


def test_degenerate_change_is_judged_on_the_per_draw_changes():
    """Zero spread of (b − a)/a, not equal arms: a constant factor is degenerate, equal
    arms too (0 % on every draw); a varying change or a single draw is not."""
    a = np.array([1.0, 2.0, 4.0])
    assert rc.degenerate_change(a, 0.7 * a) and rc.degenerate_change(a, a)
    assert not rc.degenerate_change(a, a + 0.1)
    assert not rc.degenerate_change(a[:1], a[:1])  # no interval at all, not a degenerate one


def test_an_aborted_closed_loop_run_is_run_again_once(monkeypatch):
    """An abort (a link, camera or detector error, not the controller's outcome) is retried
    with the same plant, calibration and seed; one still aborted is scored as it ended."""
    calls = []

    def fake(truth, calibration, *, seed, speed, board, root):
        calls.append((truth, calibration, seed))
        return (1.0, 2.0, outcomes.pop(0))

    monkeypatch.setattr(rc, "closed_loop_run", fake)
    params = rc.Params.for_mode(True)
    truth = rc.draw_truth(params, 0)
    outcomes = ["aborted", "reached"]
    assert rc._closed_loop(params, truth, None, 7) == (1.0, 2.0, "reached")
    assert calls == [(truth, None, 7)] * 2
    calls.clear()
    outcomes = ["aborted"] * (rc.ABORT_RETRIES + 1)
    assert rc._closed_loop(params, truth, None, 7)[2] == "aborted"
    assert len(calls) == rc.ABORT_RETRIES + 1
    outcomes = ["stopped"]  # any other outcome is the run's own: scored, never retried
    calls.clear()
    assert rc._closed_loop(params, truth, None, 7)[2] == "stopped" and len(calls) == 1
