"""Controllers compared on the same plant draws: the failure rule per draw, the summaries,
the paired comparisons and rankings, the record check of a re-run draw, the tables."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.analysis import draws as dr
from magcarrier.analysis.statistics import PairedDifference
from magcarrier.control.plant_draws import PlantPrior, draw_plants

KEYS = ("ise_mm2s", "sse_um")

_RUN = st.integers(2, 12).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(1e-6, 1e3), min_size=n, max_size=n),  # PID ISE
        st.lists(st.floats(1e-6, 1e3), min_size=n, max_size=n),  # PID SSE
        st.lists(st.floats(1e-3, 1e3), min_size=n, max_size=n),  # cell ISE / PID ISE
        st.lists(st.floats(1e-3, 1e3), min_size=n, max_size=n),  # cell SSE / PID SSE
        st.lists(st.booleans(), min_size=n, max_size=n),  # stopped
        st.lists(st.booleans(), min_size=n, max_size=n),  # reached
        st.booleans(),  # goal test
    )
)


def _run(ise, sse, stopped=None, reached=None):
    n = len(ise)
    return {
        "ise_mm2s": np.asarray(ise, dtype=float),
        "sse_um": np.asarray(sse, dtype=float),
        "reached": np.ones(n, bool) if reached is None else np.asarray(reached),
        "collided": np.zeros(n, bool),
        "status": np.where(
            np.zeros(n, bool) if stopped is None else stopped, "left_reservoir", "ok"
        ),
    }


@settings(max_examples=200, deadline=None)
@given(case=_RUN)
def test_the_failure_rule_per_draw(case):
    pi, ps, ri, rs, stopped, reached, goal = case
    pid = _run(pi, ps)
    cell = _run(np.multiply(pi, ri), np.multiply(ps, rs), stopped, reached)
    got = dr.failed_draws(cell, pid, keys=KEYS, goal=goal)
    want = [
        s or (goal and not r) or a > 10 * (1 + 1e-9) or b > 10 * (1 + 1e-9)
        for s, r, a, b in zip(stopped, reached, ri, rs, strict=True)
    ]
    # ratios within round-off of 10 may go either way
    edge = np.isclose(ri, 10, rtol=1e-6) | np.isclose(rs, 10, rtol=1e-6)
    assert (got == np.asarray(want))[~edge].all()
    assert not dr.failed_draws(pid, pid, keys=KEYS, goal=False).any()  # the PID against itself


def test_an_explicit_ok_replaces_the_status_rule():
    pid = _run([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], stopped=[True, True, True])
    ok = np.array([True, False, True])
    assert dr.failed_draws(pid, pid, keys=KEYS, ok=ok).tolist() == [False, True, False]
    assert dr.ended_ok(_run([1.0], [1.0], reached=[False])).tolist() == [False]
    assert dr.ended_ok(_run([1.0], [1.0], reached=[False]), goal=False).tolist() == [True]


def test_a_summary_leaves_out_the_failed_draws_and_counts_them():
    run = _run([1.0, 2.0, 3.0, 100.0], [1.0] * 4)
    failed = np.array([False, False, False, True])
    s = dr.summarise(run["ise_mm2s"], failed, run, n_resamples=200)
    assert s.mean.mean == pytest.approx(2.0) and s.mean.n == 3
    assert (s.n_draws, s.failed, s.reached, s.collided) == (4, 1, 4, 0)
    assert 0 < s.failed_lo < 0.25 < s.failed_hi < 1
    assert dr.mean_interval(np.full(5, 3.0)).degenerate  # every draw the same: no interval


def test_a_comparison_pairs_the_draws_neither_failed():
    runs = {"a": {"m": np.array([2.0, 2.2, 1.8, 50.0])}, "b": {"m": np.array([1.0, 1.1, 1.0, 1.0])}}
    failed = {"a": np.array([False, False, False, True]), "b": np.zeros(4, bool)}
    c = dr.compare("a", "b", runs, failed, "m", relative=True, n_resamples=200)
    assert (c.a, c.b, c.metric, c.diff.n, c.failed_a, c.failed_b, c.n_draws) == (
        "a", "b", "m", 3, 1, 0, 4)  # fmt: skip
    assert c.diff.mean == pytest.approx(np.mean([1.0, 1.0, 0.8]))


def test_a_ranking_names_the_lowest_only_when_every_interval_excludes_zero():
    rng = np.random.default_rng(0)
    base = rng.random(12)
    runs = {c: {"m": base + v + 0.01 * rng.standard_normal(12)} for c, v in
            (("pid", 3.0), ("anpid", 2.0), ("mpc", 1.0))}  # fmt: skip
    pairs = (("anpid", "pid"), ("mpc", "pid"), ("mpc", "anpid"))
    rk = dr.Ranking.of("test", "m", runs, pairs, np.ones(12, bool))
    assert rk.best == "mpc" and rk.beats("anpid", "pid") and not rk.beats("pid", "anpid")
    same = dr.Ranking(
        "t", "m", {p: PairedDifference(0.0, -1.0, 1.0, 5, 0.95, False) for p in pairs}
    )
    assert same.best is None


def test_a_rerun_draw_is_measured_against_its_stored_values():
    stored = {"x": {"m": np.array([1.0, 5.0]), "status": np.array(["ok", "ok"])}}
    assert dr.rerun_difference(stored, {"x": {"m": 1.0, "status": "ok"}}, ("m",)) == (0.0, True)
    worst, same = dr.rerun_difference(stored, {"x": {"m": 1.1, "status": "left"}}, ("m",))
    assert worst == pytest.approx(0.1) and not same
    # a metric non-finite in both is no difference
    nan = {"x": {"m": np.array([np.nan]), "status": np.array(["ok"])}}
    assert dr.rerun_difference(nan, {"x": {"m": np.nan, "status": "ok"}}, ("m",)) == (0.0, True)


def test_stacking_and_the_tables():
    per_draw = [{"a": {"k": 1.0}, "b": {"k": 2.0}}, {"a": {"k": 3.0}, "b": {"k": 4.0}}]
    assert dr.stack(per_draw, ["a"], ["k"])["a"]["k"].tolist() == [1.0, 3.0]
    draws = draw_plants(PlantPrior(), 3, seed=1)
    cols = dr.draw_columns(draws)
    assert cols["draw"].tolist() == cols["noise_seed"].tolist() == [0, 1, 2]
    assert cols["meniscus_factor"].tolist() == [d.meniscus for d in draws]
    failed = np.array([True, False, False])
    lat = [d.latency_frames for d in draws]
    by = dr.by_latency(draws, failed)
    assert sum(n for _, n in by.values()) == 3 and by[lat[0]][0] >= 1
    d = PairedDifference(1.0, 1.0, 1.0, 3, 0.95, True)
    s = dr.CellSummary(d, 3, 0, 0.0, 0.5, 3, 0)
    t = dr.summary_columns([s])
    assert np.isnan(t["ci95_lo"][0]) and t["same_on_every_draw"][0]  # no interval printed
    c = dr.comparison_columns([dr.Comparison("a", "b", "m", d, 0, 0, 3)], mean="mean_rel_diff")
    assert list(c)[:4] == ["a", "b", "metric", "mean_rel_diff"] and np.isnan(c["ci95_hi"][0])


def test_mean_stats_scales_and_counts_failures():
    runs = {"pid": {"m": np.array([1e-6, 2e-6, 3e-6])}}
    s = dr.mean_stats(runs, {"pid": np.array([False, True, False])}, {"m": 1e6})["pid"]
    assert s["m"] == pytest.approx(2.0) and s["m_lo"] < 2.0 < s["m_hi"]
    assert (s["failed"], s["n"]) == (1.0, 3.0) and 0 < s["failed_lo"] < s["failed_hi"] < 1
