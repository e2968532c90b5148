"""Ablation over plant draws: the pairing, the failure rule, the printed intervals, the
saved record and the quick run's cells and text."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.analysis import records
from magcarrier.analysis.statistics import PairedDifference
from magcarrier.control.gains import controller_from_gains
from magcarrier.control.plant_draws import draw_plants
from magcarrier.control.simulator import System, simulate
from magcarrier.experiments import ablation as ab
from magcarrier.reporting.claims import judge
from magcarrier.reporting.sections import ablation as shown
from magcarrier.validation import ParameterError

# --- parameters ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_draws": 1}, "n_draws"),
        ({"draw_seed": -1}, "draw_seed"),
        ({"prior": (0.3, 0.3)}, "prior"),
        ({"tests": ("Z",)}, "tests"),
        ({"tests": ()}, "tests"),
        ({"goal_tests": ("Z",)}, "goal_tests"),
        ({"tau_arg": 0.0}, "tau_arg"),
        ({"tau_share": -1.0}, "tau_share"),
        ({"tau_shares": (0.5, 0.0)}, "tau_shares"),
        ({"gain_headroom": 0.9}, "gain_headroom"),
        ({"noise_std": -1e-6}, "noise_std"),
        ({"n_resamples": 10}, "n_resamples"),
    ],
)
def test_bad_params_raise(kw, name):
    with pytest.raises(ParameterError, match=name):
        ab.Params(**kw)


def test_unknown_rule_raises():
    with pytest.raises(ParameterError, match="rule"):
        ab.adaptation_gains("fast")


# --- the pairing ---------------------------------------------------------------------------

TINY = ab.Params(
    quick=True,
    n_draws=3,
    tests=("wall",),
    wall_speed=200e-6,
    settle_time=0.5,
    tau_shares=(0.5,),
    n_resamples=200,
)


def test_every_cell_runs_on_the_same_draws(monkeypatch):
    """Each simulation of draw j is on draw j's plant, latency, meniscus and noise seed,
    and together they cover every cell; the plant differs between draws."""
    calls = []

    def spy(traj, ctrl, system, *, seed, sampling=None, disturbances=None, **kw):
        calls.append(
            {
                "seed": set(seed),
                "runs": len(seed),
                "drag": system.plant.drag,
                "force_scale": system.plant.force_scale,
                "latency": None if sampling is None else sampling.latency_frames,
                "meniscus": disturbances.meniscus.strength,
            }
        )
        return simulate(traj, ctrl, system, seed=seed, sampling=sampling,
                        disturbances=disturbances, **kw)  # fmt: skip

    res_nominal = ab._setup("wall", TINY, {r: ab.adaptation_gains(r) for r in ab.RULES})
    # every batch goes through simulate_configs, which looks the simulator up on each call
    monkeypatch.setattr("magcarrier.control.simulator.simulate", spy)
    res = ab.run(TINY)
    draws = draw_plants(TINY.prior, TINY.n_draws, TINY.draw_seed)
    per_draw = [c for c in calls if c["seed"] != set(range(TINY.n_draws))]
    assert len(per_draw) == 2 * TINY.n_draws  # the MIT and the normalised batch
    for d in draws:
        mine = [c for c in per_draw if c["seed"] == {d.index}]
        truth = d.system()
        assert len(mine) == 2
        assert sum(c["runs"] for c in mine) == len(TINY.cells) - 1  # NPID is the main share
        for c in mine:
            assert c["drag"] == truth.plant.drag and c["force_scale"] == truth.plant.force_scale
            assert c["latency"] == d.latency_frames and c["meniscus"] == d.meniscus
    assert len({c["drag"] for c in per_draw}) == TINY.n_draws
    assert res.tau["wall"] == res_nominal.tau
    # one draw re-run on its own gives the batch's numbers
    again = ab.run_draw(TINY, "wall", 2)
    for cell in TINY.cells:
        for k in ab.METRICS:
            assert again[cell][k] == pytest.approx(res.runs["wall", cell][k][2], rel=1e-12)


@pytest.fixture(scope="module")
def quick():
    return ab.run(ab.Params.quick_params())


def test_pid_cell_is_the_plain_pid(quick):
    # the PID cell (A-NPID with γ = 0, v = 0) equals the PID class on each draw
    p = quick.params
    scene, traj, _, gain_set = ab._trajectory("A", p)
    gains = {k: v for k, v in ab._initial(gain_set).items() if k != "tm"}
    ctrl = controller_from_gains("pid", gains, System.build("paper"))
    for d in quick.draws:
        res = simulate(traj, ctrl, d.system(), sampling=d.sampling(),
                       disturbances=d.disturbances(meniscus=False, noise_std=p.noise_std,
                                                   brownian=True),
                       seed=d.index, settle_time=p.settle_time)  # fmt: skip
        ise = res.metrics(scene).ise.sum() * 1e6
        assert quick.runs["A", "PID"]["ise_mm2s"][d.index] == pytest.approx(ise, rel=1e-12)


def test_tau_scaling_gives_the_stated_shares(quick):
    p = quick.params
    for test, d in quick.tau.items():
        w = d["w_per_m"]
        assert w * d["e95_um"] * 1e-6 == pytest.approx(p.tau_arg)
        lin = ab._initial(ab.TEST_SETUP[test][2])
        # τ1 at e95 over k_p is the share (Eq 24 closed form v·cosh(w e))
        v1 = d["v_loop"]["v1"]
        assert v1 * np.cosh(w * d["e95_um"] * 1e-6) / lin["kp"] == pytest.approx(p.tau_share)
        assert d["share_at_0"] == pytest.approx(p.tau_share / np.cosh(p.tau_arg))
        assert d["share_at_0"] < d["share_at_median"] < d["share_at_e95"]


# --- the failure rule and degenerate differences -------------------------------------------

RULE = ab.Params(tests=("C", "wall"), n_draws=6, tau_shares=(0.5,), n_resamples=500)


def _synthetic(overrides):
    """Runs of every cell of RULE: the PID's ISE / SSE per draw, others the PID's × 0.8
    (with small noise), then ``overrides[(test, cell)]`` = dict of changed lists."""
    rng = np.random.default_rng(1)
    n = RULE.n_draws
    pid = {"ise_mm2s": 0.0016 * (1 + rng.random(n)), "sse_um": 10 * (1 + rng.random(n))}
    runs = {}
    for test in RULE.tests:
        for cell in RULE.cells:
            f = 1.0 if cell == "PID" else 0.8 * (1 + 0.01 * rng.standard_normal(n))
            r = {k: v * f for k, v in pid.items()}
            r["max_dev_um"] = 30.0 * np.ones(n) * (1 + 0.01 * rng.standard_normal(n))
            r["reached"] = np.ones(n, dtype=bool)
            r["collided"] = np.zeros(n, dtype=bool)
            r["status"] = np.array(["ok"] * n)
            r.update({k: np.asarray(v) for k, v in overrides.get((test, cell), {}).items()})
            runs[test, cell] = r
    draws = draw_plants(RULE.prior, n, 0)
    gamma = {r: {"gamma1": 0.0, "gamma2": 0.0, "gamma3": 0.0, "file": "x.json"} for r in ab.RULES}
    tau = {t: {"e95_um": 1.0, "median_um": 0.5, "w_per_m": 1.0, "v_loop": {"v1": 0.1, "v2": 0.1, "v3": 0.1}, "share_at_0": 0.1,
               "share_at_median": 0.2, "share_at_e95": 0.5} for t in RULE.tests}  # fmt: skip
    return ab._assemble(RULE, draws, runs, tau, {}, gamma, "synthetic")


def test_a_cell_13000_times_the_pid_has_failed():
    n = RULE.n_draws
    base = _synthetic({})
    pid_ise = base.runs["C", "PID"]["ise_mm2s"]
    status = ["ok"] * n
    status[0] = "left_reservoir"
    res = _synthetic(
        {
            ("C", "A-NPID (MIT)"): {"ise_mm2s": 13_000 * pid_ise},  # finite, "0 diverged" before
            ("C", "NPID"): {"ise_mm2s": np.r_[11 * pid_ise[:2], 9 * pid_ise[2:]]},
            ("C", "A-PID (MIT)"): {"status": status, "reached": [False] * n},
            ("wall", "A-PID (MIT)"): {"reached": [False, True, True, True, True, True]},
            ("wall", "NPID"): {"collided": [True] + [False] * (n - 1)},
        }
    )
    assert res.failed["C", "A-NPID (MIT)"].all()
    assert res.failed["C", "NPID"].tolist() == [True, True] + [False] * (n - 2)
    # stopped counts everywhere; not reaching the goal only on the goal (wall) test
    assert res.failed["C", "A-PID (MIT)"].tolist() == [True] + [False] * (n - 1)
    assert res.failed["wall", "A-PID (MIT)"].tolist() == [True] + [False] * (n - 1)
    assert res.failed["wall", "NPID"].tolist() == [True] + [False] * (n - 1)
    assert not res.failed["C", "PID"].any()
    s = res.summaries["C", "A-NPID (MIT)", "ise_mm2s"]
    assert (s.failed, s.mean.n) == (n, 0) and s.failed_lo > 0.5 and s.failed_hi == 1.0
    s = res.summaries["C", "NPID", "ise_mm2s"]
    assert s.mean.n == n - 2
    assert s.mean.mean == pytest.approx(np.mean(res.runs["C", "NPID"]["ise_mm2s"][2:]))
    c = res.comparisons["C", "A-NPID (MIT)", "PID"]
    assert (c.diff.n, c.failed_a, c.failed_b) == (0, n, 0)
    assert c.diff.n == 0
    rows, notes = shown.section(res)
    row = next(r for r in rows if r.item == "Fig 8C" and ", A-NPID (MIT) [" in r.quantity)
    assert row.ours == "failed on every draw" and f"failed on {n}/{n} draws" in row.note
    row = next(r for r in rows if r.item == "Fig 8C" and ", NPID [" in r.quantity)
    assert f"mean over the {n - 2} non-failed draws" in row.note and f"2/{n}" in row.note
    assert "no draw on which neither failed (A-NPID (MIT) failed on 6/6, PID on 0/6)" in notes


def test_a_difference_the_same_on_every_draw_is_not_evidence():
    pid = _synthetic({}).runs
    res = _synthetic(
        {
            ("C", "A-PID (MIT)"): {"ise_mm2s": 1.5 * pid["C", "PID"]["ise_mm2s"]},
            ("C", "A-PID (normalised)"): {"max_dev_um": np.full(RULE.n_draws, 30.0)},
        }
    )
    c = res.comparisons["C", "A-PID (MIT)", "PID"]
    assert c.diff.degenerate and not c.diff.resolved and c.diff.mean == pytest.approx(0.5)
    text = shown.verdict(c)
    assert (
        text == "+50 %, the same on every draw (6 draws): an interval of zero width, no claim made"
    )
    assert "higher" not in text and "lower" not in text
    s = res.summaries["C", "A-PID (normalised)", "max_dev_um"]
    assert s.mean.degenerate
    assert shown.interval_text(s.mean) == "30, the same on every draw"
    t = ab.tables(res)["ablation_stats"]
    j = [i for i, k in enumerate(zip(t["test"], t["cell"], t["metric"], strict=True))
         if k == ("C", "A-PID (normalised)", "max_dev_um")]  # fmt: skip
    assert len(j) == 1 and all(np.isnan(t["ci95_lo"][i]) and t["same_on_every_draw"][i] for i in j)


# --- printed intervals ----------------------------------------------------------------------

_INTERVAL = re.compile(r"\[([-+−]?[\d.e+-]+)( %)?, ([-+−]?[\d.e+-]+)( %)?\]")


def _intervals(text):
    return [(m.group(1), m.group(3)) for m in _INTERVAL.finditer(text)]


def test_no_printed_interval_has_zero_width(quick):
    rows, notes = shown.section(quick)
    found = _intervals(notes) + [iv for r in rows for iv in _intervals(r.note)]
    assert found, "the text prints intervals"
    same = [iv for iv in found if iv[0] == iv[1]]
    assert not same, f"zero-width intervals printed: {same}"


def test_interval_text_widens_its_digits_until_the_bounds_differ():
    d = PairedDifference(0.5212, 0.52120, 0.52121, 20, 0.95, False)
    assert shown.interval_text(d) == "0.5212 [0.5212, 0.52121]"
    assert shown.percent_text(PairedDifference(-0.467, -0.494, -0.439, 30, 0.95, False)) == (
        "-46.7 [-49.4, -43.9] %"
    )
    assert shown.interval_text(PairedDifference(2.0, 2.0, 2.0, 5, 0.95, True)) == (
        "2, the same on every draw"
    )
    assert shown.interval_text(PairedDifference(2.0, np.nan, np.nan, 1, 0.95, False)) == (
        "2 (one draw: no interval)"
    )


@settings(max_examples=200, deadline=None)
@given(
    m=st.floats(-1e6, 1e6, allow_nan=False),
    lo=st.floats(-1e6, 1e6, allow_nan=False),
    width=st.floats(1e-9, 1e3, allow_nan=False),
)
def test_a_non_degenerate_interval_never_prints_with_zero_width(m, lo, width):
    hi = lo + max(width, abs(lo) * 1e-9)
    if hi == lo:
        return
    d = PairedDifference(m, lo, hi, 10, 0.95, False)
    for text in (shown.interval_text(d), shown.percent_text(d)):
        ivs = _intervals(text)
        assert len(ivs) == 1 and ivs[0][0] != ivs[0][1], text


# --- the saved record ------------------------------------------------------------------------


def test_record_round_trip_and_stale_records(quick, tmp_path):
    path = ab.write_cache(quick, tmp_path)
    rec = records.read(path)
    assert ab.record_problem(quick.params, rec) is None
    back = ab.from_record(quick.params, rec, str(path))
    assert "reproduces its metrics to a relative 0" in back.source
    for k, c in quick.comparisons.items():
        assert back.comparisons[k].diff == c.diff
    for k, s in quick.summaries.items():
        assert back.summaries[k] == s
    assert shown.section(back)[0] == shown.section(quick)[0]
    got = ab.obtain(quick.params, path=path)
    assert "saved record" in got.source
    other = ab.Params(**{**quick.params.__dict__, "n_draws": 5})
    assert "other parameters: n_draws" in ab.record_problem(other, rec)
    stale = json.loads(path.read_text())
    stale["params"]["gains"]["adaptation"]["mit"]["gamma2"] = 1.0
    assert "other parameters: gains" in ab.record_problem(quick.params, stale)
    with pytest.raises(ValueError, match="ablation record"):
        ab.from_record(quick.params, stale, str(path))
    assert (
        ab.obtain(quick.params, recompute=True, path=path).source == "run here (asked to recompute)"
    )


def test_the_saved_record_is_of_the_default_study():
    """data/studies/ablation.json: made with Params() and today's gain files (else run
    the command it names), and a draw re-run here gives its stored numbers."""
    path = ab.cache_path()
    rec = records.read(path)
    assert rec is not None, f"no {ab.CACHE}: run `{ab.REGENERATE}`"
    p = ab.Params()
    assert rec["params"] == ab.params_record(p), f"stale {ab.CACHE}: run `{ab.REGENERATE}`"
    assert ab.record_problem(p, rec) is None
    j = p.n_draws - 1
    for test in ("C", "wall"):
        again = ab.run_draw(p, test, j)
        for cell in p.cells:
            stored = rec[f"test_{test}"]
            assert again[cell]["status"] == stored["status"][cell][j]
            for k in ab.METRICS:
                assert again[cell][k] == pytest.approx(stored[k][cell][j], rel=1e-9), (
                    test,
                    cell,
                    k,
                )


# --- the quick run's cells and text ------------------------------------------------------------


def test_quick_cells_draws_and_text(quick):
    p = quick.params
    for test in p.tests:
        for cell in p.cells:
            for key in ("ise_mm2s", "sse_um", "max_dev_um", "reached", "status"):
                assert quick.runs[test, cell][key].shape == (p.n_draws,)
    rows, notes = shown.section(quick)
    assert len(rows) == len(p.tests) * len(ab.CELLS) + 1  # and the wall ratio
    # every comparison line carries the verdict its paired interval allows
    for test in p.tests:
        c = quick.comparisons[test, "A-NPID (MIT)", "PID"]
        line = f"the paper's A-NPID against its PID: A-NPID (MIT) vs PID: {shown.verdict(c)}"
        assert line in notes
        assert ("lower" in line or "higher" in line) == c.diff.resolved
    # the paper's wall numbers carry a computed claim, evidence "model"
    claimed = [r for r in rows if r.claim is not None]
    assert len(claimed) == 3
    for r in claimed:
        assert r.claim == judge(r.paper, r.ours, rtol=shown.PAPER_TOLERANCE, evidence="model")
    assert {r.paper for r in claimed} == {150.0, 4.0, 4.0 / 150.0}
    assert f"{p.n_draws} plant draws" in notes and p.prior.describe() in notes
    assert set(ab.tables(quick)) == {"ablation_stats", "ablation_paired", "ablation_tau",
                                     "ablation_draws"}  # fmt: skip
    assert set(shown.figures(quick)) == {"ablation_paired", "ablation_gains"}
    assert set(quick.traces) == {(t, c) for t in p.tests for c in ab.CELLS if c.startswith("A-")}


def test_the_command_writes_the_record(tmp_path, capsys):
    from magcarrier.cli import ablate, build_parser

    args = build_parser().parse_args(["ablate", "--quick", "--write", str(tmp_path)])
    assert args.func is ablate.handler
    assert ablate.main(["--quick", "--write", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "A: A-NPID (MIT) vs PID:" in out and "ablation.json" in out
    rec = records.read(tmp_path / "ablation.json")
    assert ab.record_problem(ab.Params.quick_params(), rec) is None


# --- priors of another kind ------------------------------------------------------------------

TEST_A = ab.Params(quick=True, n_draws=3, tests=("A",), settle_time=1.0, tau_shares=(0.5,),
                   n_resamples=200)  # fmt: skip
"""Fig 8 test A alone (1 mm/s on the paper scene), which every cell reaches."""


def test_a_prior_of_the_full_model_builds_the_controllers_on_the_full_model():
    """The controllers' output scale is the nominal model's of the prior's level: on the
    full coil model (whose output is a force) every cell runs and the PID reaches as on
    the paper's plant, instead of every run leaving the reservoir on a current read as a
    force."""
    from magcarrier.control.plant_draws import PlantPrior

    p = ab.Params(**{**TEST_A.__dict__, "n_draws": 2, "prior": PlantPrior(model="full")})
    res = ab.run(p)
    assert res.scale == System.build("full").output_scale != System.build("paper").output_scale
    for cell in ("PID", "A-NPID (MIT)"):
        assert list(res.runs["A", cell]["status"]) == ["ok", "ok"], cell
        assert not res.failed["A", cell].any()
    assert shown.verdict(res.comparisons["A", "A-NPID (MIT)", "PID"]).startswith("lower")


def test_a_prior_without_spread_is_called_noise_seeds_on_one_plant():
    """Every draw of a prior with no width is one plant: a resolved difference over them is
    over noise seeds, and the verdict says so instead of 'over N draws'."""
    from magcarrier.control.plant_draws import PlantPrior

    flat = PlantPrior(force_error=(0.0, 0.0), drag_error=(0.0, 0.0), meniscus=(1.0, 1.0),
                      latency_frames=(1,))  # fmt: skip
    assert not flat.varies and PlantPrior().varies
    assert PlantPrior(force_error=(0.0, 0.0), drag_error=(0.0, 0.0), meniscus=(1.0, 1.0),
                      latency_frames=(1, 2)).varies  # fmt: skip
    res = ab.run(ab.Params(**{**TEST_A.__dict__, "prior": flat}))
    c = res.comparisons["A", "A-NPID (MIT)", "PID"]
    assert c.diff.resolved  # three noise seeds on one plant resolve it, narrowly
    said = shown.verdict(c, one_plant=True)
    assert (
        said.startswith("lower")
        and "over 3 noise seeds on one plant (the prior has no spread)" in said
    )
    assert "over 3 draws" in shown.verdict(c)
    _, notes = shown.section(res)
    assert "noise seeds on one plant (the prior has no spread)" in notes
    assert " over 3 draws" not in notes
