"""Robustness study: the MPC among the controllers, its paired comparison, seed counts.

The report's numbers are checked on synthetic run tables (known differences) against
an independent reference, :func:`scipy.stats.ttest_rel`'s confidence interval of the
mean paired difference; the shipped default spec is checked for what the standards ask
(the MPC included, >= 20 seeds per cell).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from magcarrier.experiments import robustness
from magcarrier.reporting.sections import robustness as shown
from magcarrier.sweep import load_spec, summarize
from magcarrier.sweep.spec import AXES, find_spec, spec_from_mapping

SPEC = {
    "sweep": {"name": "t", "model": "paper", "design": "one_at_a_time", "seeds": 20},
    "scenes": {"names": ["straight"]},
    "speeds": {"values": [1e-3, 2e-3]},
    "controllers": [
        {"name": "pid", "kind": "pid", "gains": "pid_tuned.json"},
        {"name": "anpid", "kind": "anpid", "gains": "anpid_tuned.json"},
        {"name": "mpc", "kind": "mpc"},
    ],
    "disturbances": {"noise_std": [1e-6, 5e-6]},
}


def _table(spec, ise: dict[str, float], seed: int = 0, sd: float = 0.1) -> pd.DataFrame:
    """One row per run of ``spec``: ISE x = ``ise[controller]`` + a noise shared by the
    replicate (the same seed in every cell, as the sweep does) + a small own noise."""
    rng = np.random.default_rng(seed)
    shared = rng.normal(0, 1.0, spec.seeds)
    rows = []
    for cell in spec.cells():
        for speed in spec.speeds:
            for r in range(spec.seeds):
                row = {
                    "controller": cell.controller.name,
                    "scene": "straight",
                    "speed_m_s": speed,
                    "replicate": r,
                    "seed": r,
                    "reached": True,
                    "collided": False,
                    "outcome": "ok",
                    "ise_x_mm2s": ise[cell.controller.name] + shared[r] + rng.normal(0, sd),
                    "ise_y_mm2s": 0.0,
                    "sse_um": 1.0,
                    "max_dev_um": 1.0,
                }
                row.update({axis: cell.value(axis) for axis in AXES})
                rows.append(row)
    return pd.DataFrame(rows)


def _result(spec, table) -> robustness.Result:
    return robustness.Result(spec, table, summarize(table, spec), 1.0, None, "serial")


def test_the_default_spec_runs_the_mpc_with_at_least_20_seeds():
    spec = load_spec(find_spec(robustness.Params().spec))
    kinds = [c.kind for c in spec.controllers]
    assert {"pid", "anpid", "mpc"} <= set(kinds)
    assert spec.seeds >= robustness.MIN_SEEDS == 20
    assert "mpc" in [c.kind for c in load_spec(find_spec("quick")).controllers]


def test_paired_difference_matches_scipy_ttest_rel():
    spec = spec_from_mapping(SPEC)
    t = _table(spec, {"pid": 5.0, "anpid": 4.0, "mpc": 4.5})
    t["ise_mm2s"] = t["ise_x_mm2s"] + t["ise_y_mm2s"]
    nom = t[t["noise_std"] == 1e-6]
    n, m, lo, hi = robustness.paired_difference(nom, "mpc", "pid")
    a = nom[nom["controller"] == "mpc"].sort_values(["speed_m_s", "replicate"])["ise_mm2s"]
    b = nom[nom["controller"] == "pid"].sort_values(["speed_m_s", "replicate"])["ise_mm2s"]
    ref = stats.ttest_rel(a.to_numpy(), b.to_numpy()).confidence_interval(0.95)
    assert n == 2 * spec.seeds
    assert m == pytest.approx(float(np.mean(a.to_numpy() - b.to_numpy())), rel=1e-12)
    assert (lo, hi) == pytest.approx((ref.low, ref.high), rel=1e-10)
    # pairing removes the shared replicate noise: the interval is far narrower than unpaired
    assert hi - lo < 0.25 * (a.std() + b.std())


def test_pairs_skip_stopped_runs_and_unmatched_seeds():
    spec = spec_from_mapping(SPEC)
    t = _table(spec, {"pid": 5.0, "anpid": 4.0, "mpc": 4.5})
    t["ise_mm2s"] = t["ise_x_mm2s"]
    nom = t[t["noise_std"] == 1e-6].copy()
    stop = nom.index[(nom["controller"] == "mpc") & (nom["replicate"] < 3)]
    nom.loc[stop, "outcome"] = "escaped"
    n, *_ = robustness.paired_difference(nom, "mpc", "pid")
    assert n == 2 * spec.seeds - 2 * 3


@pytest.mark.parametrize(
    ("ise", "verdicts"),
    [
        ({"pid": 5.0, "anpid": 4.0, "mpc": 3.0}, ["MPC lower on this plant"] * 2),
        (
            {"pid": 2.0, "anpid": 4.0, "mpc": 3.0},
            ["PID lower on this plant", "MPC lower on this plant"],
        ),
        ({"pid": 3.0, "anpid": 3.0, "mpc": 3.0}, ["no difference resolved"] * 2),
    ],
)
def test_section_reports_the_mpc_comparison_from_the_table(ise, verdicts):
    spec = spec_from_mapping(SPEC)
    rows, notes = shown.section(_result(spec, _table(spec, ise, sd=0.05)))
    pairs = [r for r in rows if r.quantity.startswith("paired ")]
    setup = "paper model, sweep t, 20 seeds; nominal, straight path at 1000/2000 µm/s"
    mpc, pid, anpid = "MPC [defaults]", "PID [pid_tuned.json]", "A-NPID [anpid_tuned.json]"
    assert [r.quantity for r in pairs] == [
        f"paired ISE x+y difference, {mpc} − {pid}; {setup}",
        f"paired ISE x+y difference, {mpc} − {anpid}; {setup}",
        f"paired SSE difference, {mpc} − {pid}; {setup}",
        f"paired SSE difference, {mpc} − {anpid}; {setup}",
    ]
    assert [r.ours for r in pairs[2:]] == [0.0, 0.0]  # the synthetic SSE is 1 µm for all
    assert "Nominal SSE, paired differences: MPC − PID: 0 µm" in notes
    pairs = pairs[:2]
    for r, other in zip(pairs, ["pid", "anpid"], strict=True):
        assert r.ours == pytest.approx(ise["mpc"] - ise[other], abs=0.1)
    for v, other in zip(verdicts, ["PID", "A-NPID"], strict=True):
        assert f"MPC − {other}: " in notes and f"({v})" in notes
    # noise seeds on one plant: the ranking is said to hold on that plant only
    assert "not plant draws" in notes and "on this plant only" in notes
    assert {r.quantity for r in rows} >= {
        f"success rate, {arm}; {setup}" for arm in (mpc, pid, anpid)
    }
    assert "horizon 15 frames" in notes and "20 seeds per cell as the others" in notes
    assert "do not rank the controllers" not in notes


def test_pairs_alike_in_every_seed_claim_no_difference():
    """Without noise of their own (every pair differs by the same amount, as in a sweep
    without noise) the interval has zero width: it measures nothing, and no controller is
    called lower."""
    spec = spec_from_mapping(SPEC)
    _, notes = shown.section(
        _result(spec, _table(spec, {"pid": 5.0, "anpid": 4.0, "mpc": 3.0}, sd=0.0))
    )
    said = "(the same on every pair: an interval of zero width, no difference claimed)"
    assert notes.count(said) == 4  # ISE and SSE, against the PID and the A-NPID
    assert "lower on this plant" not in notes


def test_few_seeds_are_flagged_and_no_mpc_means_no_mpc_notes():
    few = spec_from_mapping({**SPEC, "sweep": {**SPEC["sweep"], "seeds": 3}})
    _, notes = shown.section(_result(few, _table(few, {"pid": 1, "anpid": 1, "mpc": 1})))
    assert "Only 3 seeds per cell (fewer than the 20" in notes
    plain = spec_from_mapping({**SPEC, "controllers": SPEC["controllers"][:2]})
    rows, notes = shown.section(_result(plain, _table(plain, {"pid": 1, "anpid": 2})))
    assert not [r for r in rows if r.quantity.startswith("paired ")] and "MPC" not in notes


def test_failures_name_every_controller_where_one_fails():
    spec = spec_from_mapping(
        {**SPEC, "disturbances": {"noise_std": [1e-6, 5e-6], "latency_frames": [1, 3]}}
    )
    t = _table(spec, {"pid": 1.0, "anpid": 1.0, "mpc": 1.0})
    _, notes = shown.section(_result(spec, t))
    assert "Every controller succeeded in every run" in notes
    bad = (t["latency_frames"] == 3) & (t["controller"] != "mpc") & (t["replicate"] < 15)
    t.loc[bad, "reached"] = False
    _, notes = shown.section(_result(spec, t))
    assert "latency_frames = 3: PID 10/40, A-NPID 10/40, MPC 40/40" in notes
    assert "noise_std = " not in notes.split("successes per controller")[1].split(".")[0]


def test_nominal_ise_counts_only_the_runs_not_stopped():
    spec = spec_from_mapping(SPEC)
    t = _table(spec, {"pid": 5.0, "anpid": 4.0, "mpc": 4.5})
    nominal_pid = (t["controller"] == "pid") & (t["noise_std"] == 1e-6)
    stop = t.index[nominal_pid & (t["replicate"] < 3)]  # 3 replicates x 2 speeds stopped
    t.loc[stop, "outcome"] = "escaped"
    t.loc[stop, "ise_x_mm2s"] = 1e6  # a stopped run's error must not enter the mean
    rows, _ = shown.section(_result(spec, t))
    (row,) = [r for r in rows if r.quantity.startswith("mean ISE x+y, PID [pid_tuned.json]; ")]
    n = 2 * spec.seeds
    assert f"mean of the {n - 6} of {n} runs not stopped" in row.note
    kept = t[nominal_pid & (t["outcome"] == "ok")]
    assert row.ours == pytest.approx(float(kept["ise_x_mm2s"].mean()), rel=5e-3)


@pytest.mark.parametrize(
    ("design", "says"),
    [("one_at_a_time", "the other axes at their nominal"),
     ("grid", "pooled over the other axes' values")],
)  # fmt: skip
def test_failure_note_says_how_the_other_axes_enter(design, says):
    spec = spec_from_mapping(
        {
            **SPEC,
            "sweep": {**SPEC["sweep"], "design": design},
            "disturbances": {"noise_std": [1e-6, 5e-6], "latency_frames": [1, 3]},
        }
    )
    t = _table(spec, {"pid": 1.0, "anpid": 1.0, "mpc": 1.0})
    t.loc[(t["latency_frames"] == 3) & (t["controller"] == "pid"), "reached"] = False
    _, notes = shown.section(_result(spec, t))
    (para,) = [p for p in notes.split("\n\n") if p.startswith("Where a controller fails")]
    assert f"(success rate below 1; {says})" in para
    assert "latency_frames = 3: PID 0/" in para
    assert ("nominal" in para) == (design == "one_at_a_time")
