"""Adaptation study: parameters (a grid of at most half a decade), the statistics over seeds
(against scipy), the quick run, its report section, the saved sweep (its record matches its
spec and one cell re-run reproduces it), the paper's three-gain A-NPID and the ``adapt``
command. The sweep's engines are tested in ``test_gain_sweep`` and ``test_adaptation_sweep``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from magcarrier.analysis import paper_anpid as pan
from magcarrier.analysis import records
from magcarrier.analysis.statistics import failure_interval, median_interval
from magcarrier.control.disturbances import Disturbances
from magcarrier.control.gain_sweep import RAW
from magcarrier.control.gains import controller_from_gains, load_gains
from magcarrier.control.simulator import System, simulate
from magcarrier.experiments import adaptation as ad
from magcarrier.reporting.sections import adaptation as shown
from magcarrier.resources import data_dir
from magcarrier.validation import ParameterError


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"gammas_mit": (1e5, 1e4)}, "gammas_mit"),
        ({"gammas_normalized": ()}, "gammas_normalized"),
        ({"gammas_mit": (-1.0, 1.0)}, "gammas_mit"),
        ({"plants": ("moon",)}, "plants"),
        ({"plants": ()}, "plants"),
        ({"fail_factor": 1.0}, "fail_factor"),
        ({"margin": 0.5}, "margin"),
        ({"wall_speed": 0.0}, "wall_speed"),
        ({"sse_floor": -1e-6}, "sse_floor"),
        ({"n_seeds": 19}, "n_seeds"),  # the full study: >= 20 seeds
        ({"n_seeds": 0, "quick": True}, "n_seeds"),
        ({"n_seeds": 2.5, "quick": True}, "n_seeds"),
        ({"seed": -1}, "seed"),
        ({"gammas_mit": (1e3, 1e4, 1e5)}, "gammas_mit"),  # a decade apart: too coarse
        ({"gammas_normalized": (0.1, 0.5)}, "gammas_normalized"),  # 5x apart
        ({"n_draws": 9}, "n_draws"),
    ],
)
def test_bad_params_raise(kw, name):
    with pytest.raises(ParameterError, match=name):
        ad.Params(**kw)


def test_full_grid_is_at_most_half_a_decade_and_quick_may_be_coarser():
    p = ad.Params()
    for rule in ad.RULES:
        g = np.asarray(p.gammas(rule))
        assert np.all(g[1:] / g[:-1] <= np.sqrt(10) * (1 + 1e-9))
    # the decades are on the grid (the shipped choices are decades)
    assert {1e7, 1e8} <= {float(f"{v:.6g}") for v in p.gammas_mit}
    assert ad.Params.quick_params().gammas_mit == (1e5, 1e7, 1e9)


def test_seeds_are_consecutive_from_seed():
    p = ad.Params(seed=7, n_seeds=3, quick=True)
    assert p.seeds.tolist() == [7, 8, 9]
    assert ad.Params().n_seeds >= 20


def test_unknown_plant_variant_raises():
    with pytest.raises(ParameterError, match="plants"):
        ad.plant_variants(("paper", "venus"))


def test_the_study_judges_with_its_parameters():
    p = ad.Params(fail_factor=3.0, sse_floor=2e-6)
    c = p.criterion
    assert (c.fail_factor, c.sse_floor, c.confidence) == (3.0, 2e-6, ad.CONFIDENCE)
    assert dict(c.merit) == {"wall": "sse", "fig8": "ise"} and set(c.merit) == set(ad.TESTS)


@pytest.mark.parametrize("n", [1, 3, 20, 37])
def test_failure_interval_is_scipys_wilson(n):
    k = np.arange(n + 1)
    lo, hi = failure_interval(k, np.full(k.shape, n))
    for kk in k:
        ci = stats.binomtest(int(kk), n).proportion_ci(confidence_level=0.95, method="wilson")
        assert lo[kk] == pytest.approx(ci.low, abs=1e-12)
        assert hi[kk] == pytest.approx(ci.high, abs=1e-12)
    assert lo[0] == 0.0 and hi[-1] == 1.0  # exactly: the onset criterion tests lo > 0
    assert np.all(lo[1:] > 0)


@pytest.mark.parametrize("n", [*range(1, 12), 20, 21, 40])
def test_median_interval_is_scipys_quantile_test(n):
    x = np.random.default_rng(n).lognormal(size=(3, n))
    med, lo, hi = median_interval(x)
    np.testing.assert_allclose(med, np.median(x, axis=1))
    for r in range(3):
        ci = stats.quantile_test(x[r], q=float(med[r]), p=0.5).confidence_interval(0.95)
        np.testing.assert_equal([lo[r], hi[r]], [ci.low, ci.high])  # NaN where scipy has none


def test_median_interval_counts_non_finite_as_worst():
    x = np.array([1.0, 2.0, np.nan, 4.0, np.inf, 3.0])
    med, _, hi = median_interval(x)
    assert med == pytest.approx(3.5) and hi == np.inf


@pytest.fixture(scope="module")
def quick():
    return ad.run(ad.Params.quick_params())


def test_quick_study_is_consistent(quick):
    p = quick.params
    sw, c = quick.sweep, quick.cells
    n_per = 1 + 3 * len(p.gammas_mit)
    n_cells = len(ad.RULES) * len(ad.TESTS) * len(p.plants) * n_per
    assert c["rule"].size == n_cells and sw["rule"].size == n_cells * p.n_seeds
    fixed = sw["gain"] == "none"
    assert np.all(sw["change_pct"][fixed] == 0) and not sw["failed"][fixed].any()
    # the cell table summarises the per-seed table
    for j in range(n_cells):
        sel = (
            (sw["rule"] == c["rule"][j])
            & (sw["test"] == c["test"][j])
            & (sw["plant"] == c["plant"][j])
            & (sw["gain"] == c["gain"][j])
            & (sw["gamma"] == c["gamma"][j])
        )
        assert sorted(sw["seed"][sel].tolist()) == p.seeds.tolist()
        assert c["n_failed"][j] == sw["failed"][sel].sum()
        assert c["sse_med_um"][j] == pytest.approx(np.median(sw["sse_um"][sel]))
        fixed = (
            (sw["rule"] == c["rule"][j])
            & (sw["test"] == c["test"][j])
            & (sw["plant"] == c["plant"][j])
            & (sw["gain"] == "none")
        )
        failed, fixed_failed = sw["failed_paired"][sel], sw["fixed_failed_paired"][sel]
        new = failed & ~fixed_failed
        assert c["n_failed_paired"][j] == new.sum()
        assert c["n_fixed_failed"][j] == (~sw["ok"][fixed]).sum()
        assert c["excess"][j] == pytest.approx(failed.mean() - fixed_failed.mean())
        assert c["failed_first"][j] == new[0]
        # the fixed run counts as failed exactly when it is not ok and this run is not worse
        assert np.all(fixed_failed <= ~sw["ok"][fixed])
    for rule in ad.RULES:
        for g, ch in quick.chosen[rule].items():
            b = quick.boundary
            assert b["onset"][rule, g] <= b["all"][rule, g]
            assert b["paired"][rule, g] <= b["single"][rule, g]
            assert b["paired"][rule, g] <= b["excess"][rule, g]  # an excess needs a failure
            assert ch == 0.0 or ch <= b["onset"][rule, g] / p.margin * (1 + 1e-9)
        for test in ad.TESTS:
            cm = quick.chosen_metrics[rule, test, "paper"]
            run = quick.chosen_runs[rule, test, "paper"]
            assert cm["n_seeds"] == p.n_seeds and run.batch == 1
            for i, k in ((1, "kp"), (2, "ki"), (3, "kd")):
                if quick.chosen[rule][f"gamma{i}"] == 0.0:  # not adapted: the gain stays put
                    assert cm[f"change_pct_{k}"] == 0.0
                    assert np.all(run.gains[k] == run.gains[k][0])
    # the adapted gain moves more with a larger γ (monotone over the swept decades)
    sel = (c["rule"] == "mit") & (c["gain"] == "gamma2") & (c["test"] == "fig8")
    assert np.all(np.diff(c["change_pct_max"][sel]) > 0)


@pytest.mark.slow
def test_quick_section_tables_figures(quick):
    rows, notes = shown.section(quick)
    sweep_rows = 2 * 3 * 6 + 2 * 2 + 2  # boundaries x5 + chosen, merits, shipped files
    assert [r.item for r in rows[:sweep_rows]].count("Eq 26") == sweep_rows
    assert "Chosen γ1, γ2, γ3" in notes and quick.b_label in notes
    assert "**boundary**" in notes and "Sweep: run here" in notes
    assert f"{quick.params.n_seeds} noise seeds" in notes
    t = ad.tables(quick)
    assert set(t) == {"adaptation_sweep", "adaptation_cells", "adaptation_chosen"}
    for tab in t.values():
        assert len({len(v) for v in tab.values()}) == 1  # rectangular
    figs = shown.figures(quick)
    assert set(figs) == {
        "adaptation_failure",
        "adaptation_sse",
        "adaptation_ise",
        "adaptation_gains",
    }


@pytest.mark.parametrize("level", [0.8, 0.9, 0.99])
def test_intervals_follow_the_confidence_level(level):
    n = 20
    k = np.arange(n + 1)
    lo, hi = failure_interval(k, np.full(k.shape, n), confidence=level)
    for kk in k:
        ci = stats.binomtest(int(kk), n).proportion_ci(confidence_level=level, method="wilson")
        assert (lo[kk], hi[kk]) == pytest.approx((ci.low, ci.high), abs=1e-12)
    x = np.random.default_rng(1).lognormal(size=n)
    med, mlo, mhi = median_interval(x, confidence=level)
    ci = stats.quantile_test(x, q=float(med), p=0.5).confidence_interval(level)
    assert (mlo, mhi) == (ci.low, ci.high)


@pytest.mark.parametrize("level", [0.0, 1.0, 1.5, -0.1])
def test_bad_confidence_raises(level):
    with pytest.raises(ParameterError, match="confidence"):
        failure_interval(1, 5, confidence=level)
    with pytest.raises(ParameterError, match="confidence"):
        median_interval(np.arange(10.0), confidence=level)


@pytest.mark.slow
def test_report_states_the_confidence_level_it_uses(quick, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setattr(ad, "CONFIDENCE", 0.9)
    rows, notes = shown.section(quick)
    text = notes + " ".join(str(r.note) for r in rows)
    assert "90 % Wilson" in notes and "90 % interval" in text and "90 % CI" in text
    assert "95 %" not in text
    figs = shown.figures(quick)
    try:
        for stem in ("adaptation_failure", "adaptation_sse", "adaptation_ise"):
            title = figs[stem]._suptitle.get_text()
            assert "90 %" in title and "95 %" not in title
    finally:
        for f in figs.values():
            plt.close(f)


def test_fixed_spread_is_the_widest_fixed_gain_spread_over_the_seeds(quick):
    test, plant, col, lo, hi = ad.fixed_spread(quick)
    sw = quick.sweep
    fixed = (sw["rule"] == "mit") & (sw["gain"] == "none")

    def values(t, pl, c):
        v = sw[c][fixed & (sw["test"] == t) & (sw["plant"] == pl)]
        return v[np.isfinite(v)]

    v = values(test, plant, col)
    assert (lo, hi) == (v.min(), v.max())
    for t, c in (("wall", "sse_um"), ("fig8", "ise_mm2s")):
        for pl in quick.params.plants:
            w = values(t, pl, c)
            assert w.max() / w.min() <= hi / lo
    _, notes = shown.section(quick)
    assert f"most on {test}/{plant}" in notes and f"(max/min {hi / lo:.3g})" in notes


def test_adapt_command_writes_the_chosen_gains(tmp_path, capsys):
    from magcarrier.cli import adapt

    record = tmp_path / "studies" / "adaptation.json"
    assert adapt.main(["--quick", "--write-gains", str(tmp_path), "--write", str(record)]) == 0
    out = capsys.readouterr().out
    res = ad.run(ad.Params.quick_params())
    assert str(record) in out
    back = ad.from_record(res.params, json.loads(record.read_text()), record)
    _assert_same_result(res, back)
    for rule in ad.RULES:
        assert rule in out
        path = tmp_path / f"anpid_adapted_{rule}.json"
        kind, g = load_gains(path)
        assert kind == "anpid" and g["adaptation"] == rule
        assert {k: g[k] for k in ("gamma1", "gamma2", "gamma3")} == res.chosen[rule]
        meta = json.loads(path.read_text())
        assert meta["note"] == shown.gain_note(rule, res.params)
        assert "python -m magcarrier.cli.adapt --write-gains data/gains" in meta["note"]
        onset = {k: res.boundary["onset"][rule, k] for k in ("gamma1", "gamma2", "gamma3")}
        assert meta["boundary"] == {k: (b if np.isfinite(b) else None) for k, b in onset.items()}


def test_shipped_gain_notes_are_the_notes_the_command_writes():
    for rule in ad.RULES:
        meta = json.loads((data_dir("gains") / f"anpid_adapted_{rule}.json").read_text())
        assert meta["note"] == shown.gain_note(rule, ad.Params())


def _assert_same_result(a, b):
    for k, v in a.cells.items():
        if np.asarray(v).dtype.kind == "f":
            np.testing.assert_allclose(b.cells[k], v, rtol=0, atol=0, equal_nan=True, err_msg=k)
        else:
            np.testing.assert_array_equal(b.cells[k], v, err_msg=k)
    assert b.boundary == a.boundary and b.chosen == a.chosen
    assert set(b.chosen_metrics) == set(a.chosen_metrics)
    for key, m in a.chosen_metrics.items():
        np.testing.assert_equal(b.chosen_metrics[key], m)


def test_record_round_trip_gives_the_same_result(quick, tmp_path):

    path = records.write(tmp_path / "adaptation.json", ad.to_record(quick, wall_time_s=1.0))
    back = ad.obtain(quick.params, path=path)
    assert back.source.startswith("read from") and ad.RECORD_COMMAND in back.source
    _assert_same_result(quick, back)
    # the first seed of every chosen set was run again, not read
    for key, run in back.chosen_runs.items():
        np.testing.assert_allclose(run.pos, quick.chosen_runs[key].pos, rtol=1e-12, atol=1e-15)


def test_a_record_of_other_parameters_or_other_code_is_refused(quick, tmp_path, monkeypatch):
    from dataclasses import replace

    rec = json.loads(json.dumps(ad.to_record(quick)))
    with pytest.raises(ValueError, match="fail_factor"):
        ad.from_record(replace(quick.params, fail_factor=3.0), rec)
    # a stored number the re-run first seed does not reproduce: the code changed since
    bad = json.loads(json.dumps(rec))
    first = bad["chosen_blocks"][0]["sse"].split()
    bad["chosen_blocks"][0]["sse"] = " ".join([repr(float(first[0]) * 1.01), *first[1:]])
    with pytest.raises(ValueError, match="re-run"):
        ad.from_record(quick.params, bad)
    short = json.loads(json.dumps(rec))
    short["blocks"][0]["sse"] = short["blocks"][0]["sse"][:1]
    with pytest.raises(ValueError, match="shape"):
        ad.from_record(quick.params, short)
    # obtain() then runs the study, and says why
    path = records.write(tmp_path / "bad.json", bad)
    monkeypatch.setattr(ad, "run", lambda p: quick)
    res = ad.obtain(quick.params, path=path)
    assert res.source.startswith("run here (the saved record does not apply:")
    assert (
        ad.obtain(quick.params, recompute=True, path=path).source == "run here (asked to recompute)"
    )


def test_shipped_record_is_the_full_study_and_one_cell_reproduces_it():

    rec = records.read(ad.STUDY_RECORD)
    assert rec is not None, f"no {ad.STUDY_RECORD}: regenerate with {ad.RECORD_COMMAND}"
    p = ad.Params()
    assert rec["version"] == ad.RECORD_VERSION and rec["command"] == ad.RECORD_COMMAND
    assert rec["params"] == ad._params_record(p)
    assert rec["seeds"] == p.seeds.tolist()
    keys = {(b["rule"], b["test"], b["plant"]) for b in rec["blocks"]}
    assert keys == {(r, t, pl) for r in ad.RULES for t in ad.TESTS for pl in p.plants}
    # one cell, run on its own (not in the batch of the force variants it was swept in)
    rule, test, plant, gain = "mit", "fig8", "force +30 %", "gamma2"
    block = next(
        b for b in rec["blocks"] if (b["rule"], b["test"], b["plant"]) == (rule, test, plant)
    )
    gains, gammas = block["gain"].split(), records.decode_rows(block["gamma"])
    row = next(i for i, (g, v) in enumerate(zip(gains, gammas, strict=True))
               if g == gain and np.isclose(v, 1e7))  # fmt: skip
    got = ad.rerun_cell(p, rule, test, plant, gain, float(gammas[row]))
    for k in RAW:
        stored = records.decode_rows(block[k], bool if k in ("diverged", "ok") else float)[[0, row]]
        if stored.dtype == bool:
            np.testing.assert_array_equal(got[k], stored, err_msg=k)
        else:
            np.testing.assert_allclose(got[k], stored, rtol=1e-9, atol=0, err_msg=k)


@pytest.mark.slow
def test_shipped_record_rebuilds_the_full_study():
    res = ad.obtain(ad.Params())
    assert res.source.startswith("read from"), res.source
    assert res.params == ad.Params() and res.paper is not None
    for kind in ad.BOUNDARY_KINDS:
        assert set(res.boundary[kind]) == {
            (r, g) for r in ad.RULES for g in ("gamma1", "gamma2", "gamma3")
        }


def test_the_paper_anpid_is_evaluated(quick):
    pa = quick.paper
    assert pa is not None, "data/gains/anpid_paper.json is shipped"
    assert {"paper", "k_i only"} <= set(pa.sets)
    n = quick.params.n_seeds
    for name in pa.sets:
        for test in ad.TESTS:
            assert all(pa.motion[name][test][k].shape == (n,) for k in ("kp", "ki", "kd"))
        assert pa.fig8_ise_axes[name].shape == (n, 2)
    assert len(pa.draws) == quick.params.n_draws
    assert all(v.shape == (len(pa.draws),) for v in pa.objective.values())
    for gname, k in (("gamma1", "kp"), ("gamma2", "ki"), ("gamma3", "kd")):
        moved = max(pa.motion["paper"][t][k].max() for t in ad.TESTS)
        assert pa.still[gname] == (moved < pan.STILL_PCT)
    assert pa.missing == tuple(
        pan.FORCED_NAMES[g] for g in pan.FORCED_GAIN_FILES
        if pa.still[g] and pan.FORCED_NAMES[g] not in pa.sets
    )  # fmt: skip
    d = pa.compared["paper", "fixed"]
    assert d.mean == pytest.approx(np.mean(pa.objective["paper"] - pa.objective["fixed"]))
    # the motion is the simulator's gain log: the paper set run directly on the Fig 8 path
    from magcarrier.control.tuning import fig8_case, gain_motion_pct

    case = fig8_case(quick.params.fig8_speed)
    system = System.build("paper")
    ctrl = controller_from_gains("anpid", pa.sets["paper"], system)
    one = simulate(case.trajectory, ctrl, system, disturbances=Disturbances(noise_std=1e-6),
                   seed=int(quick.params.seed), settle_time=quick.params.settle_time)  # fmt: skip
    for k in ("kp", "ki", "kd"):
        assert pa.motion["paper"]["fig8"][k][0] == pytest.approx(gain_motion_pct(one.gains, k)[0])


@pytest.mark.slow
def test_the_report_judges_the_paper_anpid(quick):
    rows, notes = shown.section(quick)
    pa = quick.paper
    (three,) = [r for r in rows if r.quantity.startswith("gains the three-gain A-NPID adapts")]
    adapted = [k for k in ("kp", "ki", "kd")
               if all(np.median(pa.motion["paper"][t][k]) >= pan.STILL_PCT for t in ad.TESTS)]  # fmt: skip
    assert three.ours == len(adapted) and three.paper == 3
    assert three.claim.status == ("reproduced" if len(adapted) == 3 else "not reproduced")
    claims = [r for r in rows if r.claim is not None]
    assert {r.item for r in claims} == {"Eq 32–34", "Fig 8C", "Fig 15"}
    assert all(r.claim.evidence == "model" for r in claims)
    assert "The paper's A-NPID (three MIT-rule gains" in notes
    if any(pa.still.values()):
        assert "effectively fixed" in notes
    for name in pan.FORCED_NAMES.values():
        if name in pa.sets:
            forced = f"[{pa.meta[name]['file']}] − A-NPID (MIT) [{pan.PAPER_GAIN_FILE}]"
            assert any(r.quantity.startswith("paired tuning objective difference, ")
                       and forced in r.quantity for r in rows)  # fmt: skip
