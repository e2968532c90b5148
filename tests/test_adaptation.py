"""Adaptation study: parameters, the batched plant variants and seeds, the statistics over
seeds (against scipy), the boundary criteria, the γ choice, the quick run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from magcarrier.control.disturbances import Disturbances, Mismatch
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import System, simulate
from magcarrier.control.tuning import controller_from_gains
from magcarrier.experiments import adaptation as ad
from magcarrier.experiments._common import planned
from magcarrier.planning.trajectory import Trajectory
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
    ],
)
def test_bad_params_raise(kw, name):
    with pytest.raises(ParameterError, match=name):
        ad.Params(**kw)


def test_seeds_are_consecutive_from_seed():
    p = ad.Params(seed=7, n_seeds=3, quick=True)
    assert p.seeds.tolist() == [7, 8, 9]
    assert ad.Params().n_seeds >= 20


def test_unknown_plant_variant_raises():
    with pytest.raises(ParameterError, match="plants"):
        ad.plant_variants(("paper", "venus"))


def _own_system(v):
    return System.build("paper", mismatch=Mismatch(core_factor=np.sqrt(1 + v.force_error) - 1))


def test_grouped_force_variants_equal_their_own_systems():
    # the three paper-model variants run as one batch with a (B,) force scale; each slice
    # must equal the run on the variant's own System.build(mismatch=...) bit for bit
    _, path = planned("paper")
    traj = Trajectory.from_path(path[:40], speed=1e-3)
    variants = ad.plant_variants(("paper", "force -30 %", "force +30 %"))
    (group,) = ad._groups(variants)
    gains = {**ad._base_gains("mit"), "gamma2": np.array([0.0, 1e7])}
    p = ad.Params(settle_time=0.5)
    res, _ = ad._simulate(gains, traj, group, False, p, 2)
    for q, v in enumerate(variants):
        system = _own_system(v)
        ctrl = controller_from_gains("anpid", gains, system)
        one = simulate(
            traj, ctrl, system, disturbances=Disturbances(noise_std=1e-6), seed=0, settle_time=0.5
        )
        np.testing.assert_allclose(res.pos[:, 2 * q : 2 * q + 2], one.pos, rtol=1e-12, atol=1e-15)


def test_seed_batch_equals_the_seeds_one_by_one(monkeypatch):
    # γ × seeds × plants in batches split over the seeds (MAX_RUNS small so the split
    # happens) must equal one simulate() per (plant, γ, seed) on the plant's own system
    monkeypatch.setattr(ad, "MAX_RUNS", 5)  # 2 plants x 2 γ: one seed per batch
    scene, path = planned("paper")
    traj = Trajectory.from_path(path[:40], speed=1e-3)
    group = ad.plant_variants(("paper", "force +30 %"))
    seeds = np.array([3, 4, 5])
    gam = np.array([0.0, 1e7])
    gammas = {"gamma1": np.zeros(2), "gamma2": gam, "gamma3": np.zeros(2)}
    p = ad.Params(settle_time=0.5)
    out, first = ad._over_seeds(gammas, "mit", (scene, traj, False), group, p, seeds, True)
    assert out["sse"].shape == (2, 2, 3)
    for q, v in enumerate(group):
        system = _own_system(v)
        for i, g in enumerate(gam):
            for j, s in enumerate(seeds):
                gains = {**ad._base_gains("mit"), "gamma2": float(g)}
                ctrl = controller_from_gains("anpid", gains, system)
                one = simulate(traj, ctrl, system, disturbances=Disturbances(noise_std=1e-6),
                               seed=int(s), settle_time=0.5)  # fmt: skip
                m = one.metrics(scene)
                assert out["sse"][q, i, j] == pytest.approx(m.sse[0] * M_TO_UM, rel=1e-10)
                assert out["ise"][q, i, j] == pytest.approx(m.ise[0].sum() * M2_TO_MM2, rel=1e-10)
                if i == 0 and j == 0:  # the kept run: plant q, gain set 0, first seed
                    np.testing.assert_allclose(first[q].pos, one.pos, rtol=1e-12, atol=1e-15)
    # the seeds matter (the noise is per seed), so the test above can fail
    assert np.ptp(out["ise"][0, 0]) > 0


@pytest.mark.parametrize("n", [1, 3, 20, 37])
def test_failure_interval_is_scipys_wilson(n):
    k = np.arange(n + 1)
    lo, hi = ad.failure_interval(k, np.full(k.shape, n))
    for kk in k:
        ci = stats.binomtest(int(kk), n).proportion_ci(confidence_level=0.95, method="wilson")
        assert lo[kk] == pytest.approx(ci.low, abs=1e-12)
        assert hi[kk] == pytest.approx(ci.high, abs=1e-12)
    assert lo[0] == 0.0 and hi[-1] == 1.0  # exactly: the onset criterion tests lo > 0
    assert np.all(lo[1:] > 0)


@pytest.mark.parametrize("n", [*range(1, 12), 20, 21, 40])
def test_median_interval_is_scipys_quantile_test(n):
    x = np.random.default_rng(n).lognormal(size=(3, n))
    med, lo, hi = ad.median_interval(x)
    np.testing.assert_allclose(med, np.median(x, axis=1))
    for r in range(3):
        ci = stats.quantile_test(x[r], q=float(med[r]), p=0.5).confidence_interval(0.95)
        np.testing.assert_equal([lo[r], hi[r]], [ci.low, ci.high])  # NaN where scipy has none


def test_median_interval_counts_non_finite_as_worst():
    x = np.array([1.0, 2.0, np.nan, 4.0, np.inf, 3.0])
    med, _, hi = ad.median_interval(x)
    assert med == pytest.approx(3.5) and hi == np.inf


def _cells(rows):
    """rows: (rule, gain, gamma, n_failed, first_failed[, n_failed_paired]) with 20 seeds."""
    k = np.array([r[3] for r in rows])
    lo, _ = ad.failure_interval(k, np.full(k.shape, 20))
    return {
        "rule": np.array([r[0] for r in rows]),
        "gain": np.array([r[1] for r in rows]),
        "gamma": np.array([r[2] for r in rows], dtype=float),
        "n_failed": k,
        "n_seeds": np.full(k.shape, 20),
        "fail_lo": lo,
        "failed_first": np.array([r[4] for r in rows]),
        "n_failed_paired": np.array([r[5] if len(r) > 5 else r[3] for r in rows]),
    }


def test_boundaries_on_a_synthetic_table():
    rows = []
    # two test/plant cells per γ; the boundary pools them (any cell meeting the criterion)
    for g, (ka, fa), (kb, fb) in (
        (1.0, (0, False), (0, False)),
        (3.0, (0, False), (0, False)),
        (10.0, (1, False), (0, False)),  # one seed of 20 fails: the onset
        (100.0, (7, True), (2, False)),  # the first seed fails: the single-seed boundary
        (1000.0, (19, True), (20, True)),  # every seed fails (second cell)
    ):
        rows += [("mit", "gamma2", g, ka, fa), ("mit", "gamma2", g, kb, fb)]
    rows[2] = ("mit", "gamma2", 3.0, 0, False, 2)  # paired: 2 seeds fail against their own run
    rows += [("mit", "gamma1", 1.0, 20, True), ("normalized", "gamma2", 0.1, 20, True)]  # others
    rows += [("mit", "gamma3", 1.0, 0, False), ("mit", "gamma3", 10.0, 0, False)]
    cells = _cells(rows)
    assert ad.boundaries(cells, "mit", "gamma2") == {
        "onset": 10.0,
        "all": 1000.0,
        "single": 100.0,
        "paired": 3.0,
    }
    assert ad.boundaries(cells, "mit", "gamma1") == dict.fromkeys(ad.BOUNDARY_KINDS, 1.0)
    b3 = ad.boundaries(cells, "mit", "gamma3")
    assert all(np.isinf(v) for v in b3.values())


def _sweep(rows):
    cols = ("rule", "test", "plant", "gain", "gamma", "seed", "sse_um", "ise_mm2s")
    return {c: np.array([r[i] for r in rows]) for i, c in enumerate(cols)}


def test_choice_minimises_the_worst_relative_merit_and_may_be_zero():
    rows = []
    for plant, f in (("a", 1.0), ("b", 3.0)):
        for seed in (0, 1):
            rows += [
                ("mit", "wall", plant, "none", 0.0, seed, 10.0 * f, 1.0),
                ("mit", "fig8", plant, "none", 0.0, seed, 1.0, 2.0 * f),
            ]
            for g, rel_sse, rel_ise in ((1.0, 0.5, 0.9), (10.0, 0.2, 1.5), (100.0, 0.1, 0.95)):
                rows += [("mit", "wall", plant, "gamma2", g, seed, 10.0 * f * rel_sse, 1.0),
                         ("mit", "fig8", plant, "gamma2", g, seed, 1.0, 2.0 * f * rel_ise)]  # fmt: skip
    sw = _sweep(rows)
    # worst cases: γ=1 → 0.9, γ=10 → 1.5, γ=100 → 0.95
    assert ad._choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0])) == 1.0
    assert ad._choose(sw, "mit", "gamma2", np.array([10.0, 100.0])) == 100.0
    assert ad._choose(sw, "mit", "gamma2", np.array([10.0])) == 0.0  # worse than fixed
    assert ad._choose(sw, "mit", "gamma2", np.array([])) == 0.0
    # one seed of plant b makes γ=1 worse than the fixed gains' worst seed: excluded
    bad = (sw["plant"] == "b") & (sw["seed"] == 1) & (sw["test"] == "fig8") & (sw["gamma"] == 1.0)
    sw["ise_mm2s"] = np.where(bad, 2.0 * 3.0 * 1.2, sw["ise_mm2s"])
    assert ad._choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0])) == 100.0
    # the reference is the fixed gains' worst seed: a worse fixed-gain seed allows it again
    sw["ise_mm2s"] = np.where(
        (sw["plant"] == "b") & (sw["seed"] == 1) & (sw["test"] == "fig8") & (sw["gain"] == "none"),
        2.0 * 3.0 * 2.0, sw["ise_mm2s"])  # fmt: skip
    assert ad._choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0])) == 1.0


def test_failure_against_the_worst_fixed_seed_or_paired():
    p = ad.Params()
    # row 0: fixed gains on seeds 0, 1; row 1: an adapted run on the same seeds
    sse = np.array([[10.0, 40.0], [30.0, 30.0]])
    ise = np.array([[1.0, 1.0], [1.5, np.nan]])
    div = np.zeros((2, 2), bool)
    worst = ad._failed(div, sse, ise, "wall", p)
    paired = ad._failed(div, sse, ise, "wall", p, paired=True)
    # 30 µm < 2 x 40 µm (worst fixed seed) but > 2 x 10 µm (its own seed's); NaN ISE fails
    assert worst.tolist() == [[False, False], [False, True]]
    assert paired.tolist() == [[False, False], [True, True]]
    # the SSE floor: 1.5 µm is not "2x worse" than a fixed 0.1 µm (floor 1 µm) ...
    small = np.array([[0.1, 0.1], [1.5, 2.5]])
    assert ad._failed(div, small, np.ones((2, 2)), "wall", p).tolist()[1] == [False, True]
    # ... and the Fig 8 test has no SSE criterion; a diverged run always fails
    assert not ad._failed(div, small, np.ones((2, 2)), "fig8", p).any()
    div[1, 0] = True
    assert ad._failed(div, small, np.ones((2, 2)), "fig8", p).tolist()[1] == [True, False]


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
        assert c["n_failed_paired"][j] == sw["failed_paired"][sel].sum()
        first = sel & (sw["seed"] == p.seed)
        assert c["failed_first"][j] == sw["failed_paired"][first][0]
    for rule in ad.RULES:
        for g, ch in quick.chosen[rule].items():
            b = quick.boundary
            assert b["onset"][rule, g] <= b["all"][rule, g]
            assert b["paired"][rule, g] <= b["single"][rule, g]
            assert (
                b["paired"][rule, g] <= b["onset"][rule, g]
            )  # worse than the worst seed: worse than its own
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


def test_quick_section_tables_figures(quick):
    rows, notes = ad.section(quick)
    assert len(rows) == 2 * 3 * 5 + 2 * 2 + 2  # boundaries x4 + chosen, merits, shipped files
    assert "Chosen γ1, γ2, γ3" in notes and quick.b_label in notes
    assert f"{quick.params.n_seeds} noise seeds" in notes
    t = ad.tables(quick)
    assert set(t) == {"adaptation_sweep", "adaptation_cells", "adaptation_chosen"}
    for tab in t.values():
        assert len({len(v) for v in tab.values()}) == 1  # rectangular
    figs = ad.figures(quick)
    assert set(figs) == {
        "adaptation_failure",
        "adaptation_sse",
        "adaptation_ise",
        "adaptation_gains",
    }


def test_worst_fixed_seed_is_inf_when_every_fixed_seed_diverged():
    np.testing.assert_equal(
        ad._worst(np.array([[np.nan, np.inf], [1.0, np.nan]])), [[np.inf], [1.0]]
    )
    p = ad.Params()
    # row 0: the fixed gains, non-finite on every seed; rows 1-2: adapted runs
    ise = np.array([[np.nan, np.inf], [1.0, 3.0], [2.0, np.nan]])
    sse = np.array([[np.nan, np.nan], [5.0, 8.0], [5.0, np.nan]])
    div = np.array([[True, True], [False, False], [False, True]])
    for test in ("wall", "fig8"):
        failed = ad._failed(div, sse, ise, test, p)
        # no finite reference: only the non-finite runs fail (the fixed ones included)
        assert failed.tolist() == [[True, True], [False, False], [False, True]]
    # _choose: on plant b every fixed seed diverges; a γ that stays finite there is not
    # worse than that (scores 0), one that diverges there too is excluded, and plant a
    # decides between the finite ones
    rows = []
    for seed in (0, 1):
        for plant, fixed in (("a", 1.0), ("b", np.nan)):
            rows += [("mit", t, plant, "none", 0.0, seed, fixed, fixed) for t in ad.TESTS]
        for g, rel, b_val in ((1.0, 0.9, 5.0), (10.0, 0.5, 7.0), (100.0, 0.2, np.nan)):
            rows += [("mit", t, "a", "gamma1", g, seed, rel, rel) for t in ad.TESTS]
            rows += [("mit", t, "b", "gamma1", g, seed, b_val, b_val) for t in ad.TESTS]
    sw = _sweep(rows)
    assert ad._choose(sw, "mit", "gamma1", np.array([1.0, 10.0, 100.0])) == 10.0
    assert ad._choose(sw, "mit", "gamma1", np.array([100.0])) == 0.0


def test_choose_requires_the_same_seeds_per_cell():
    rows = [("mit", "wall", "a", "none", 0.0, s, 1.0, 1.0) for s in (0, 1)]
    rows += [("mit", "wall", "a", "gamma1", 1.0, s, 1.0, 1.0) for s in (0, 2)]  # seed 2, not 1
    with pytest.raises(ParameterError, match="the same seeds per cell"):
        ad._choose(_sweep(rows), "mit", "gamma1", np.array([1.0]))


@pytest.mark.parametrize("level", [0.8, 0.9, 0.99])
def test_intervals_follow_the_confidence_level(level):
    n = 20
    k = np.arange(n + 1)
    lo, hi = ad.failure_interval(k, np.full(k.shape, n), confidence=level)
    for kk in k:
        ci = stats.binomtest(int(kk), n).proportion_ci(confidence_level=level, method="wilson")
        assert (lo[kk], hi[kk]) == pytest.approx((ci.low, ci.high), abs=1e-12)
    x = np.random.default_rng(1).lognormal(size=n)
    med, mlo, mhi = ad.median_interval(x, confidence=level)
    ci = stats.quantile_test(x, q=float(med), p=0.5).confidence_interval(level)
    assert (mlo, mhi) == (ci.low, ci.high)


@pytest.mark.parametrize("level", [0.0, 1.0, 1.5, -0.1])
def test_bad_confidence_raises(level):
    with pytest.raises(ParameterError, match="confidence"):
        ad.failure_interval(1, 5, confidence=level)
    with pytest.raises(ParameterError, match="confidence"):
        ad.median_interval(np.arange(10.0), confidence=level)


def test_report_states_the_confidence_level_it_uses(quick, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setattr(ad, "CONFIDENCE", 0.9)
    rows, notes = ad.section(quick)
    text = notes + " ".join(str(r.note) for r in rows)
    assert "90 % Wilson" in notes and "90 % interval" in text and "90 % CI" in text
    assert "95 %" not in text
    figs = ad.figures(quick)
    try:
        for stem in ("adaptation_failure", "adaptation_sse", "adaptation_ise"):
            title = figs[stem]._suptitle.get_text()
            assert "90 %" in title and "95 %" not in title
    finally:
        for f in figs.values():
            plt.close(f)
