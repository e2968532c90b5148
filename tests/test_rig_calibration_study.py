"""The calibration study: dask and serial runs agree, the saved record round-trips (and is
refused, naming the file, when it is of another version, other parameters or lacks an arm),
and the report's per-coil distribution and closed-loop verdicts come from the numbers."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from magcarrier.analysis import records
from magcarrier.analysis.statistics import UNRESOLVED, change_verdict
from magcarrier.experiments import rig_calibration as rc
from magcarrier.experiments import rig_calibration_record as rcr
from magcarrier.reporting.sections import rig_calibration as shown

TINY = rc.Params(n_trials=2, n_seeds=0, protocol=rc.QUICK_PROTOCOL, board="standin")


@pytest.fixture(scope="module")
def serial():
    return rc.run(TINY, scheduler="serial")


@pytest.mark.slow
def test_dask_run_equals_the_serial_run(serial):
    """Two threaded workers of an in-process scheduler (its address is passed, as for a
    remote one): each trial its own board and folder, so the results are bit-equal."""
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        seen = []
        par = rc.run(TINY, scheduler=cluster.scheduler_address, on_task=lambda *a: seen.append(a))
    assert sorted((kind, k) for kind, k, _ in seen) == [("trial", 0), ("trial", 1)]
    for _, k, value in seen:  # what each task reported is its trial's result
        np.testing.assert_array_equal(value["fitted"], serial.fitted[k])
    for name in ("true", "fitted", "se", "true_latency", "fitted_latency", "rig_time_s"):
        np.testing.assert_array_equal(getattr(par, name), getattr(serial, name), err_msg=name)
    assert par.verdicts == serial.verdicts
    np.testing.assert_array_equal(par.example.measured, serial.example.measured)
    # the two trials are different plants (independent seeds), not one result twice
    assert not np.array_equal(serial.true[0], serial.true[1])


@pytest.mark.slow
def test_record_round_trips_and_rechecks_trial_0(serial, tmp_path):
    rec = json.loads(json.dumps(rcr.to_record(serial, saved_by="test")))
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rec}}}))
    assert rcr.bench_record(path) == rec
    back = rc.obtain(TINY, record=path)  # reads the record, re-runs trial 0
    np.testing.assert_array_equal(back.fitted, serial.fitted)
    np.testing.assert_array_equal(back.fitted_latency, serial.fitted_latency)
    np.testing.assert_array_equal(back.example.measured, serial.example.measured)
    assert back.record_check == {"max_rel_diff": 0.0, "latency_equal": True}
    assert "saved record (test)" in back.source
    _, notes = shown.section(back)
    assert "trial 0 re-run here reproduces it" in notes
    assert rcr.bench_record(tmp_path / "missing.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert rcr.bench_record(tmp_path / "bad.json") is None


@pytest.mark.slow
def test_record_of_other_parameters_is_refused(serial):
    rec = rcr.to_record(serial)
    other = rc.Params(n_trials=2, n_seeds=0, protocol=rc.QUICK_PROTOCOL, seed=7, board="standin")
    with pytest.raises(ValueError, match="other parameters: seed"):
        rcr.from_record(other, rec)
    with pytest.raises(ValueError, match="version"):
        rcr.from_record(TINY, {**rec, "version": 0})


@pytest.mark.slow
def test_obtain_runs_here_when_the_record_does_not_apply(serial, tmp_path, monkeypatch):
    calls = []

    def fake_run(params, **kw):
        calls.append(params)
        return rc.Result(**{**serial.__dict__, "params": params})

    monkeypatch.setattr(rc, "run", fake_run)
    one = rc.Params(n_trials=1, n_seeds=0, protocol=rc.QUICK_PROTOCOL, board="standin")
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rcr.to_record(serial)}}}))
    res = rc.obtain(one, record=path)
    why = "calibration record was made with other parameters: n_trials"
    assert res.source == f"run here (the saved record does not apply: {why})"
    assert rc.obtain(one, record=None).source == "run here (asked to run here)"
    assert rc.obtain(one, record=tmp_path / "none.json").source == "run here (no saved record)"
    assert calls == [one, one, one]


def _fabricated() -> rc.Result:
    true = np.array([[5.0, 5.5, 4.5, 6.0], [4.8, 5.2, 5.9, 4.4]])
    fitted = true * np.array([[1.001, 0.999, 1.0, 1.002], [1.0, 1.08, 1.0, 1.0]])
    t = np.linspace(0, 1, 30)
    return rc.Result(
        params=rc.Params(n_trials=2, n_seeds=3),
        true=true,
        fitted=fitted,
        se=np.full_like(true, 0.01),
        true_latency=np.array([1, 2]),
        fitted_latency=np.array([1, 2]),
        rig_time_s=np.array([71.0, 72.0]),
        verdicts=["good", "fair"],
        example=SimpleNamespace(t=t, measured=np.zeros((30, 2)), predicted=np.zeros((30, 2))),
        ise_mm2s={
            "uncalibrated": np.array([2.0, 2.2, 1.8]),
            "calibrated": np.array([1.0, 1.1, 0.9]),
        },
        sse_um={"uncalibrated": np.array([3.0, 3.0, 3.0]), "calibrated": np.array([3.0, 2.7, 3.3])},
        outcomes={"uncalibrated": ["reached"] * 3, "calibrated": ["reached", "reached", "timeout"]},
    )


def test_per_coil_distribution_and_verdicts_are_computed():
    res = _fabricated()
    s = rc.summary(res)
    pc = s["per_coil"]
    assert pc["-x"]["max_abs_error_pct"] == pytest.approx(8.0)
    assert pc["-x"]["median_abs_error_pct"] == pytest.approx((0.1 + 8.0) / 2)
    assert pc["-x"]["within_tolerance_fraction"] == 0.5
    assert pc["+y"]["max_abs_error_pct"] == 0.0
    z = (res.fitted - res.true) / 0.01
    assert s["z_abs_max"] == pytest.approx(np.abs(z).max())
    assert s["z_std"] == pytest.approx(z.std(ddof=1))
    _, notes = shown.section(res)
    assert "7 of 8 coil factors are within 5%" in notes
    assert "σ are too small" in notes  # z spread ≫ 1 here
    assert "lowers ISE" in notes and "does not change significantly SSE" in notes
    # why not, from the verdict's own statistic: per-seed relative changes 0, -10, +10 %
    assert "Per seed, the SSE change ranges from -10 to +10 % (standard deviation 10 %" in notes
    assert "seeds (here" not in notes  # a zero mean change: no seed count to resolve it
    assert "the ISE change ranges" not in notes  # ISE is resolved: no excuse for it
    assert "calibrated 2 reached, 1 timeout" in notes
    coils = rc.tables(res)["rig_calibration_coils"]
    assert list(coils["coil"]) == ["+x", "-x", "+y", "-y"]
    np.testing.assert_allclose(coils["within_tolerance_fraction"], [1, 0.5, 1, 1])
    assert list(rc.tables(res)["rig_calibration_trials"]["verdict"]) == ["good", "fair"]


def test_verdict_raises_when_the_interval_is_above_zero():
    res = _fabricated()
    res.ise_mm2s = {
        "uncalibrated": np.array([1.0, 1.1, 0.9]),
        "calibrated": np.array([2, 2.2, 1.8]),
    }
    assert "raises ISE" in shown.section(res)[1]


def test_figure_shows_every_seed_and_every_coil():
    import matplotlib.pyplot as plt

    res = _fabricated()
    fig = shown.figures(res)["rig_calibration"]
    ax_err, ax_z, _, ax_cl = fig.axes
    assert sum(len(line.get_xdata()) for line in ax_cl.lines if line.get_marker() == "o") == 6
    heights = [p.get_height() * p.get_width() for p in ax_z.patches]
    assert sum(heights) == pytest.approx(1.0)  # a density over all 8 normalised errors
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
    res.params = rc.Params(n_trials=2, n_seeds=3, tolerance=0.02)
    rows, notes = shown.section(res)
    assert rows[0].quantity == "trials with the coil's factor within 2 % and inside 2σ (worst coil)"
    assert rows[1].quantity == "trials with all four coils within 2 % and inside 2σ"
    assert "5 %" not in " ".join(r.quantity for r in rows)
    length = np.hypot(1.6e-3, 0.8e-3)  # the straight reference's end points, ±(0.8, 0.4) mm
    assert rc.closed_loop_path_length() == pytest.approx(length, rel=1e-12)
    assert f"straight {length * 1e3:.2f} mm reference" in notes and "1.79 mm" in notes


def test_too_small_sigma_note_quotes_the_measured_coverage():
    res = _fabricated()  # 7 of the 8 normalised errors have |z| <= 2
    s = rc.summary(res)
    assert s["within_2se_fraction"] == pytest.approx(7 / 8)
    notes = shown.section(res)[1]
    assert "its 2σ intervals hold 88% of the true factors (exact ones 95%)" in notes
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
    params = rc.Params(n_trials=2, n_seeds=3, board="standin")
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
    # a record of the study before the oracle arm, or one that lost an arm, is refused
    with pytest.raises(ValueError, match=f"^{path}: calibration record version 1, expected 2$"):
        rcr.from_record(params, {**rec, "version": rcr.RECORD_VERSION - 1}, str(path))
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


def test_why_unresolved_uses_the_verdicts_relative_change_and_counts_seeds():
    """The explanation is on (b − a)/a per seed, as the verdict's interval; the seed count
    is where 1.96·sd/√n falls below |mean|."""
    from scipy import stats

    unc = np.array([2.0, 4.0, 1.0, 5.0])
    cal = np.array([2.1, 3.6, 1.05, 5.5])  # +5, -10, +5, +10 %: mean +2.5, absolute mean +0.0625
    text = shown.why_unresolved({"uncalibrated": unc, "calibrated": cal}, "SSE")
    rel = (cal - unc) / unc * 100
    sd = rel.std(ddof=1)
    need = int(np.ceil((stats.norm.ppf(0.975) * sd / rel.mean()) ** 2))
    assert "ranges from -10 to +10 %" in text and f"mean {rel.mean():+.3g} %" in text
    assert f"about {need} seeds (here 4)" in text and f"{sd / rel.mean():.2g}× the mean" in text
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
    """ISE: calibrated 2.0/2.2/1.8 → 1.0/1.1/0.9, oracle → 0.8/0.9/0.7: the calibration
    makes (2 − 1)/(2 − 0.8) = 83 % of the oracle's change. SSE: the oracle's change
    (0, +10, -10 %) is not resolved either, so the text says no calibration could."""
    res = _with_oracle([0.8, 0.9, 0.7], [3.0, 3.3, 2.7])
    s = rc.summary(res)
    unc, cal, ora = (res.ise_mm2s[a] for a in rc.ARMS)
    assert s["ise_oracle_change_pct"] == pytest.approx(np.mean((ora - unc) / unc) * 100)
    assert s["ise_oracle_mean"] == pytest.approx(0.8)
    assert s["ise_calibrated_vs_oracle_pct"] == pytest.approx(np.mean((cal - ora) / ora) * 100)
    assert s["ise_share_of_oracle"] == pytest.approx((2.0 - 1.0) / (2.0 - 0.8))
    assert s["sse_share_of_oracle"] is None and s["sse_share_of_oracle_ci95"] == [None, None]
    rows, notes = shown.section(res)
    row = next(r for r in rows if r.quantity == "closed loop ISE, oracle (true plant) vs not")
    assert (
        row.ours == f"{s['ise_oracle_change_pct']:+.1f}" and "reference, not a target" in row.note
    )
    assert "knowing the plant lowers ISE and does not change significantly SSE" in notes
    assert (
        "The calibration makes 83 % of the oracle's change of the mean ISE (95 % bootstrap" in notes
    )
    lo, hi = s["sse_oracle_change_ci95_pct"]
    assert (
        "does not resolve a change of SSE either at 3 seeds (for the true plant, mean per-seed "
        f"changes beyond {lo:+.1f} to {hi:+.1f} % are excluded at 95 %" in notes
    )
    assert "is not shown to miss a change of SSE" in notes
    assert "oracle 3 reached" in notes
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


def test_oracle_arm_says_when_the_seeds_cannot_tell_the_calibration_from_its_target():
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


def test_one_closed_loop_seed_gives_no_interval_and_no_verdict():
    res = _with_oracle([0.8], [3.0])
    for d in (res.ise_mm2s, res.sse_um):
        for arm in ("uncalibrated", "calibrated"):
            d[arm] = d[arm][:1]
    res.outcomes = {a: ["reached"] for a in rc.ARMS}
    s = rc.summary(res)
    assert s["closed_loop_seeds"] == 1 and s["ise_share_of_oracle"] is None
    notes = shown.section(res)[1]
    assert "With 1 seed there is no interval: nothing is resolved." in notes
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
    assert "of the oracle's change of the mean ISE (no bootstrap interval could be formed)" in notes


def test_no_share_when_the_means_and_the_per_seed_changes_disagree():
    """Per seed the oracle lowers SSE by 10 % on nine seeds and raises it by 10 % on one
    large seed: the mean per-seed change is resolved (about -8 %), but the arms' mean rises
    (1.90 → 1.91 µm), so a share of the change of the means would have the wrong sign and
    none is given; with the large seed removed it is."""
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
    assert rc.summary(res)["sse_share_of_oracle"] == pytest.approx(0.5)


@pytest.mark.parametrize("scheduler", ["serial", "dask"])
def test_each_arm_gives_the_host_its_own_calibration(scheduler, monkeypatch):
    """The uncalibrated arm runs with no calibration, the calibrated arm with the fitted
    one, the oracle with the true plant; every arm over the same seeds. (Each fake run
    returns which calibration and seed it was given as its ISE: a dask task's
    side effects happen on a copy.)"""
    from dask.distributed import LocalCluster

    fitted = rc.PlantCalibration(core_factors=(1.0, 1.0, 1.0, 1.0), model_core_factor=1.0)
    known = (None, fitted, rc.CLOSED_LOOP_TRUTH)

    def fake_loop(params, calibration, seed):
        which = next(k for k, c in enumerate(known) if c == calibration)
        return (10.0 * which + seed, 0.5, "reached")

    monkeypatch.setattr(rc, "_closed_loop", fake_loop)
    monkeypatch.setattr(rc, "_closed_loop_calibration", lambda params: fitted)
    monkeypatch.setattr(rc, "run_trial", lambda params, k: _fake_trial())
    params = rc.Params(n_trials=1, n_seeds=2, protocol=rc.QUICK_PROTOCOL, board="standin")
    if scheduler == "serial":
        res = rc.run(params, scheduler="serial")
    else:
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster:
            res = rc.run(params, scheduler=cluster.scheduler_address)
    assert list(res.ise_mm2s) == list(rc.ARMS)
    for k, arm in enumerate(rc.ARMS):
        np.testing.assert_array_equal(res.ise_mm2s[arm], [10.0 * k, 10.0 * k + 1], err_msg=arm)
        assert res.outcomes[arm] == ["reached", "reached"]


def _fake_trial() -> dict:
    t = np.linspace(0, 1, 5)
    return {
        "true": (5.0, 5.0, 5.0, 5.0), "fitted": (5.0, 5.0, 5.0, 5.0), "se": (0.1,) * 4,
        "true_latency": 1, "fitted_latency": 1, "rig_time_s": 70.0, "verdict": "good",
        "fit": SimpleNamespace(t=t, measured=np.zeros((5, 2)), predicted=np.zeros((5, 2))),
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
