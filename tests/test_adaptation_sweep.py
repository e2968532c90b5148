"""Where an adaptive gain fails: the failure criteria (worst seed, paired, the paired failure
excess), the boundary criteria and the γ choice, on synthetic sweeps."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.analysis import adaptation_sweep as asw
from magcarrier.analysis.statistics import failure_interval
from magcarrier.validation import ParameterError

CRIT = asw.Criterion()  # the adaptation study's defaults: 2x, 1 µm floor, wall SSE, fig8 ISE
MERIT = CRIT.merit
TESTS = tuple(MERIT)


def _cells(rows):
    """rows: (rule, gain, gamma, n_failed, first_failed[, n_failed_paired[, excess]]) with
    20 seeds."""
    k = np.array([r[3] for r in rows])
    lo, _ = failure_interval(k, np.full(k.shape, 20))
    return {
        "rule": np.array([r[0] for r in rows]),
        "gain": np.array([r[1] for r in rows]),
        "gamma": np.array([r[2] for r in rows], dtype=float),
        "n_failed": k,
        "n_seeds": np.full(k.shape, 20),
        "fail_lo": lo,
        "failed_first": np.array([r[4] for r in rows]),
        "n_failed_paired": np.array([r[5] if len(r) > 5 else r[3] for r in rows]),
        "excess_resolved": np.array([r[6] if len(r) > 6 else r[3] >= 4 for r in rows]),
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
    assert asw.boundaries(cells, "mit", "gamma2") == {
        "onset": 10.0,
        "all": 1000.0,
        "single": 100.0,
        "paired": 3.0,
        "excess": 100.0,  # the first γ with a resolved excess (7 of 20 here)
    }
    assert asw.boundaries(cells, "mit", "gamma1") == dict.fromkeys(asw.BOUNDARY_KINDS, 1.0)
    b3 = asw.boundaries(cells, "mit", "gamma3")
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
    assert asw.choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0]), MERIT) == 1.0
    assert asw.choose(sw, "mit", "gamma2", np.array([10.0, 100.0]), MERIT) == 100.0
    assert asw.choose(sw, "mit", "gamma2", np.array([10.0]), MERIT) == 0.0  # worse than fixed
    assert asw.choose(sw, "mit", "gamma2", np.array([]), MERIT) == 0.0
    # one seed of plant b makes γ=1 worse than the fixed gains' worst seed: excluded
    bad = (sw["plant"] == "b") & (sw["seed"] == 1) & (sw["test"] == "fig8") & (sw["gamma"] == 1.0)
    sw["ise_mm2s"] = np.where(bad, 2.0 * 3.0 * 1.2, sw["ise_mm2s"])
    assert asw.choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0]), MERIT) == 100.0
    # the reference is the fixed gains' worst seed: a worse fixed-gain seed allows it again
    sw["ise_mm2s"] = np.where(
        (sw["plant"] == "b") & (sw["seed"] == 1) & (sw["test"] == "fig8") & (sw["gain"] == "none"),
        2.0 * 3.0 * 2.0, sw["ise_mm2s"])  # fmt: skip
    assert asw.choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0]), MERIT) == 1.0


def test_failure_against_the_worst_fixed_seed_or_paired():
    p = CRIT
    # row 0: fixed gains on seeds 0, 1; row 1: an adapted run on the same seeds
    sse = np.array([[10.0, 40.0], [30.0, 30.0]])
    ise = np.array([[1.0, 1.0], [1.5, np.nan]])
    div = np.zeros((2, 2), bool)
    ok = np.ones((2, 2), bool)
    worst = asw.failed_worst(div, sse, ise, "wall", p)
    paired, fixed_failed, better = asw.failed_paired(ok, sse, ise, "wall", p)
    # 30 µm < 2 x 40 µm (worst fixed seed) but > 2 x 10 µm (its own seed's); NaN ISE fails
    assert worst.tolist() == [[False, False], [False, True]]
    assert paired.tolist() == [[False, False], [True, True]]
    assert not better.any() and not fixed_failed.any()
    # a run that is not ok fails paired, and so does a fixed run that is not ok ...
    ok[1, 0] = ok[0, 1] = False
    paired, fixed_failed, _ = asw.failed_paired(
        ok, np.full((2, 2), 5.0), np.ones((2, 2)), "wall", p
    )
    assert paired.tolist() == [[False, True], [True, False]]
    assert fixed_failed.tolist() == [[False, True], [False, True]]
    # ... unless the run is worse than it by the margin: failing markedly worse shows
    ise3 = np.array([[1.0, 1.0], [1.0, 3.0]])
    _, fixed_failed, _ = asw.failed_paired(ok, np.full((2, 2), 5.0), ise3, "wall", p)
    assert fixed_failed.tolist() == [[False, True], [False, False]]
    # the rule the other way round: the fixed run 2x worse than an ok run
    sse2 = np.array([[50.0, 10.0], [10.0, 10.0]])
    _, _, better = asw.failed_paired(np.ones((2, 2), bool), sse2, np.ones((2, 2)), "wall", p)
    assert better.tolist() == [[False, False], [True, False]]
    # the SSE floor: 1.5 µm is not "2x worse" than a fixed 0.1 µm (floor 1 µm) ...
    small = np.array([[0.1, 0.1], [1.5, 2.5]])
    assert asw.failed_worst(div, small, np.ones((2, 2)), "wall", p).tolist()[1] == [False, True]
    # ... and the Fig 8 test has no SSE criterion; a diverged run always fails
    assert not asw.failed_worst(div, small, np.ones((2, 2)), "fig8", p).any()
    div[1, 0] = True
    assert asw.failed_worst(div, small, np.ones((2, 2)), "fig8", p).tolist()[1] == [True, False]


def test_failure_excess_is_paired_and_resolved_only_above_zero():
    fixed = np.zeros(20, bool)
    four = np.r_[np.ones(4, bool), np.zeros(16, bool)]
    m, lo, hi, res = asw.excess(four, fixed)
    assert m == pytest.approx(0.2) and lo > 0 and res
    assert not asw.excess(np.r_[True, np.zeros(19, bool)], fixed)[3]  # one seed: not resolved
    # every seed fails where its fixed run does not: a zero-width interval, but certain
    m, lo, hi, res = asw.excess(np.ones(20, bool), fixed)
    assert (m, lo, hi, res) == (1.0, 1.0, 1.0, True)
    # failing where the fixed run fails too is no excess; fixing its failures is negative
    assert asw.excess(np.ones(20, bool), np.ones(20, bool))[3] is False
    m, _, hi, res = asw.excess(fixed, np.r_[np.ones(10, bool), np.zeros(10, bool)])
    assert m == pytest.approx(-0.5) and hi < 0 and not res


def test_worst_fixed_seed_is_inf_when_every_fixed_seed_diverged():
    np.testing.assert_equal(
        asw.worst(np.array([[np.nan, np.inf], [1.0, np.nan]])), [[np.inf], [1.0]]
    )
    p = CRIT
    # row 0: the fixed gains, non-finite on every seed; rows 1-2: adapted runs
    ise = np.array([[np.nan, np.inf], [1.0, 3.0], [2.0, np.nan]])
    sse = np.array([[np.nan, np.nan], [5.0, 8.0], [5.0, np.nan]])
    div = np.array([[True, True], [False, False], [False, True]])
    for test in ("wall", "fig8"):
        failed = asw.failed_worst(div, sse, ise, test, p)
        # no finite reference: only the non-finite runs fail (the fixed ones included)
        assert failed.tolist() == [[True, True], [False, False], [False, True]]
    # _choose: on plant b every fixed seed diverges; a γ that stays finite there is not
    # worse than that (scores 0), one that diverges there too is excluded, and plant a
    # decides between the finite ones
    rows = []
    for seed in (0, 1):
        for plant, fixed in (("a", 1.0), ("b", np.nan)):
            rows += [("mit", t, plant, "none", 0.0, seed, fixed, fixed) for t in TESTS]
        for g, rel, b_val in ((1.0, 0.9, 5.0), (10.0, 0.5, 7.0), (100.0, 0.2, np.nan)):
            rows += [("mit", t, "a", "gamma1", g, seed, rel, rel) for t in TESTS]
            rows += [("mit", t, "b", "gamma1", g, seed, b_val, b_val) for t in TESTS]
    sw = _sweep(rows)
    assert asw.choose(sw, "mit", "gamma1", np.array([1.0, 10.0, 100.0]), MERIT) == 10.0
    assert asw.choose(sw, "mit", "gamma1", np.array([100.0]), MERIT) == 0.0


def test_choose_requires_the_same_seeds_per_cell():
    rows = [("mit", "wall", "a", "none", 0.0, s, 1.0, 1.0) for s in (0, 1)]
    rows += [("mit", "wall", "a", "gamma1", 1.0, s, 1.0, 1.0) for s in (0, 2)]  # seed 2, not 1
    with pytest.raises(ParameterError, match="the same seeds per cell"):
        asw.choose(_sweep(rows), "mit", "gamma1", np.array([1.0]), MERIT)


@pytest.mark.parametrize(
    "kw, name",
    [({"fail_factor": 1.0}, "fail_factor"), ({"sse_floor": 0.0}, "sse_floor"),
     ({"merit": {"wall": "max"}}, "merit"), ({"confidence": 1.0}, "confidence")],
)  # fmt: skip
def test_bad_criterion_raises(kw, name):
    with pytest.raises(ParameterError, match=name):
        asw.Criterion(**kw)
