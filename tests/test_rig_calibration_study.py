"""The calibration study (issue 14): dask and serial runs agree, the saved record round-trips,
and the report's per-coil distribution and closed-loop verdicts come from the numbers."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from magcarrier.experiments import rig_calibration as rc

TINY = rc.Params(n_trials=2, n_seeds=0, protocol=rc.QUICK_PROTOCOL, board="standin")


@pytest.fixture(scope="module")
def serial():
    return rc.run(TINY, scheduler="serial")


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


def test_record_round_trips_and_rechecks_trial_0(serial, tmp_path):
    rec = json.loads(json.dumps(rc.to_record(serial, saved_by="test")))
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rec}}}))
    assert rc.bench_record(path) == rec
    back = rc.obtain(TINY, record=path)  # reads the record, re-runs trial 0
    np.testing.assert_array_equal(back.fitted, serial.fitted)
    np.testing.assert_array_equal(back.fitted_latency, serial.fitted_latency)
    np.testing.assert_array_equal(back.example.measured, serial.example.measured)
    assert back.record_check == {"max_rel_diff": 0.0, "latency_equal": True}
    assert "saved record (test)" in back.source
    _, notes = rc.section(back)
    assert "trial 0 re-run here reproduces it" in notes
    assert rc.bench_record(tmp_path / "missing.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert rc.bench_record(tmp_path / "bad.json") is None


def test_record_of_other_parameters_is_refused(serial):
    rec = rc.to_record(serial)
    other = rc.Params(n_trials=2, n_seeds=0, protocol=rc.QUICK_PROTOCOL, seed=7, board="standin")
    with pytest.raises(ValueError, match="other parameters: seed"):
        rc.from_record(other, rec)
    with pytest.raises(ValueError, match="version"):
        rc.from_record(TINY, {**rec, "version": 0})


def test_obtain_runs_here_when_the_record_does_not_apply(serial, tmp_path, monkeypatch):
    calls = []

    def fake_run(params, **kw):
        calls.append(params)
        return rc.Result(**{**serial.__dict__, "params": params})

    monkeypatch.setattr(rc, "run", fake_run)
    one = rc.Params(n_trials=1, n_seeds=0, protocol=rc.QUICK_PROTOCOL, board="standin")
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rc.to_record(serial)}}}))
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
    _, notes = rc.section(res)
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
    assert "raises ISE" in rc.section(res)[1]


def test_figure_shows_every_seed_and_every_coil():
    import matplotlib.pyplot as plt

    res = _fabricated()
    fig = rc.figures(res)["rig_calibration"]
    ax_err, ax_z, _, ax_cl = fig.axes
    assert sum(len(line.get_xdata()) for line in ax_cl.lines if line.get_marker() == "o") == 6
    heights = [p.get_height() * p.get_width() for p in ax_z.patches]
    assert sum(heights) == pytest.approx(1.0)  # a density over all 8 normalised errors
    assert len(ax_err.containers) == 4  # one errorbar set per coil
    plt.close(fig)
    res.ise_mm2s, res.sse_um = {}, {}
    fig = rc.figures(res)["rig_calibration"]
    assert not fig.axes[3].axison
    plt.close(fig)


def test_expected_coverages_are_the_normal_ones():
    """Independent of Φ: P(|Z| <= 2) is the χ²(1) distribution's P(Z² <= 4)."""
    from scipy import stats

    assert rc.TWO_SE_COVERAGE == pytest.approx(stats.chi2.cdf(4.0, 1), rel=1e-12)
    assert rc.ALL_FOUR_2SE_COVERAGE == pytest.approx(stats.chi2.cdf(4.0, 1) ** 4, rel=1e-12)
    assert round(rc.ALL_FOUR_2SE_COVERAGE, 3) == 0.830
    rows, _ = rc.section(_fabricated())
    row = next(r for r in rows if r.quantity.startswith("trials with all four"))
    assert row.note.startswith("≈ 83% expected from exact 2σ intervals alone")


def test_tolerance_and_path_length_in_the_text_come_from_the_parameters():
    res = _fabricated()
    res.params = rc.Params(n_trials=2, n_seeds=3, tolerance=0.02)
    rows, notes = rc.section(res)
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
    notes = rc.section(res)[1]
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
    notes = rc.section(res)[1]
    assert f"trial 0 re-run here {word} it" in notes
    assert "read from `some/results.json`" in notes
    res.record_path = None
    assert "read from a saved record;" in rc.section(res)[1]


def test_obtain_names_the_record_file_it_read(tmp_path, monkeypatch):
    """The report names the given results.json, not the default one (trial 0's re-run is
    replaced by the record's own trial 0: no simulation here)."""
    res = _fabricated()
    params = rc.Params(n_trials=2, n_seeds=3, board="standin")
    res.params = params
    rec = json.loads(json.dumps(rc.to_record(res, saved_by="test")))
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"benchmarks": {"calibration": {"record": rec}}}))

    def fake_trial(params, k):
        return {"fitted": res.fitted[k], "fitted_latency": res.fitted_latency[k], "fit": None}

    monkeypatch.setattr(rc, "_trial", fake_trial)
    back = rc.obtain(params, record=path)
    assert back.record_path == str(path)
    assert back.record_check == {"max_rel_diff": 0.0, "latency_equal": True}
    notes = rc.section(back)[1]
    assert f"read from `{path}`" in notes and rc.BENCH_RESULTS not in notes


def test_paired_change_matches_scipy_paired_t_interval():
    from scipy import stats

    rng = np.random.default_rng(3)
    a = rng.uniform(1.0, 2.0, 12)
    b = a * rng.normal(0.9, 0.05, 12)
    d = (b - a) / a * 100
    ci = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
    m, lo, hi = rc._paired(a, b)
    assert (
        m == pytest.approx(d.mean())
        and lo == pytest.approx(ci.low)
        and hi == pytest.approx(ci.high)
    )
    m1, lo1, hi1 = rc._paired(a[:1], b[:1])
    assert m1 == pytest.approx(d[0]) and np.isnan(lo1) and np.isnan(hi1)


def test_a_calibration_run_that_does_not_reach_names_its_outcome(monkeypatch, tmp_path):
    """A run ended by the link (here: its result rewritten to 'aborted' after recording)
    is not fitted as if it were a trial: the error names the outcome, the frames and the
    dataset, instead of a fit's 'too few frames'."""
    import dataclasses

    from magcarrier.rig import loop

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
    text = rc._why_unresolved({"uncalibrated": unc, "calibrated": cal}, "SSE")
    rel = (cal - unc) / unc * 100
    sd = rel.std(ddof=1)
    need = int(np.ceil((stats.norm.ppf(0.975) * sd / rel.mean()) ** 2))
    assert "ranges from -10 to +10 %" in text and f"mean {rel.mean():+.3g} %" in text
    assert f"about {need} seeds (here 4)" in text and f"{sd / rel.mean():.2g}× the mean" in text
    assert rc._why_unresolved({"uncalibrated": unc[:1], "calibrated": cal[:1]}, "SSE") == ""


def test_a_study_run_error_places_events_before_the_first_frame(monkeypatch):
    """Events recorded before the run (a failed first STATUS) have no frame: the message
    says so instead of failing on int(None)."""
    ds = SimpleNamespace(
        events=[
            {"kind": "link_error", "frame_index": None, "detail": "STATUS before the run failed"},
            {"kind": "retry", "frame_index": 4.0, "detail": "SET: attempt 2 of 3"},
        ]
    )
    monkeypatch.setattr(rc, "load", lambda path: ds)
    res = SimpleNamespace(outcome="aborted", frames=5, error=None, path="/nowhere")
    with pytest.raises(rc.StudyRunError) as err:
        rc._require_reached(res, "calibration run (seed 1)")
    msg = str(err.value)
    assert "link_error before the first frame: STATUS before the run failed" in msg
    assert "retry at frame 4: SET: attempt 2 of 3" in msg and "ended 'aborted' after 5" in msg
    assert rc._event_place({"frame_index": float("nan")}) == "before the first frame"
    rc._require_reached(SimpleNamespace(outcome="reached"), "x")  # reached: nothing raised
