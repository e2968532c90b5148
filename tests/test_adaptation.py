"""Adaptation study: parameters, the batched plant variants, the γ choice, the quick run."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.disturbances import Disturbances, Mismatch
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
    ],
)
def test_bad_params_raise(kw, name):
    with pytest.raises(ParameterError, match=name):
        ad.Params(**kw)


def test_unknown_plant_variant_raises():
    with pytest.raises(ParameterError, match="plants"):
        ad.plant_variants(("paper", "venus"))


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
        system = System.build(
            "paper", mismatch=Mismatch(core_factor=np.sqrt(1 + v.force_error) - 1)
        )
        ctrl = controller_from_gains("anpid", gains, system)
        one = simulate(
            traj, ctrl, system, disturbances=Disturbances(noise_std=1e-6), seed=0, settle_time=0.5
        )
        np.testing.assert_allclose(res.pos[:, 2 * q : 2 * q + 2], one.pos, rtol=1e-12, atol=1e-15)


def _sweep(rows):
    cols = ("rule", "test", "plant", "gain", "gamma", "sse_um", "ise_mm2s")
    return {c: np.array([r[i] for r in rows]) for i, c in enumerate(cols)}


def test_choice_minimises_the_worst_relative_merit_and_may_be_zero():
    rows = []
    for plant, f in (("a", 1.0), ("b", 3.0)):
        rows += [
            ("mit", "wall", plant, "none", 0.0, 10.0 * f, 1.0),
            ("mit", "fig8", plant, "none", 0.0, 1.0, 2.0 * f),
        ]
        for g, rel_sse, rel_ise in ((1.0, 0.5, 0.9), (10.0, 0.2, 1.5), (100.0, 0.1, 0.95)):
            rows += [("mit", "wall", plant, "gamma2", g, 10.0 * f * rel_sse, 1.0),
                     ("mit", "fig8", plant, "gamma2", g, 1.0, 2.0 * f * rel_ise)]  # fmt: skip
    sw = _sweep(rows)
    # worst cases: γ=1 → 0.9, γ=10 → 1.5, γ=100 → 0.95
    assert ad._choose(sw, "mit", "gamma2", np.array([1.0, 10.0, 100.0])) == 1.0
    assert ad._choose(sw, "mit", "gamma2", np.array([10.0, 100.0])) == 100.0
    assert ad._choose(sw, "mit", "gamma2", np.array([10.0])) == 0.0  # worse than fixed
    assert ad._choose(sw, "mit", "gamma2", np.array([])) == 0.0


@pytest.fixture(scope="module")
def quick():
    return ad.run(ad.Params.quick_params())


def test_quick_study_is_consistent(quick):
    p = quick.params
    sw = quick.sweep
    n_per = 1 + 3 * len(p.gammas_mit)
    assert sw["rule"].size == len(ad.RULES) * len(ad.TESTS) * len(p.plants) * n_per
    fixed = sw["gain"] == "none"
    assert np.all(sw["change_pct"][fixed] == 0) and not sw["failed"][fixed].any()
    for rule in ad.RULES:
        for g, ch in quick.chosen[rule].items():
            assert ch == 0.0 or ch <= quick.boundary[rule, g] / p.margin * (1 + 1e-9)
        for test in ad.TESTS:
            cm = quick.chosen_metrics[rule, test, "paper"]
            run = quick.chosen_runs[rule, test, "paper"]
            for i, k in ((1, "kp"), (2, "ki"), (3, "kd")):
                if quick.chosen[rule][f"gamma{i}"] == 0.0:  # not adapted: the gain stays put
                    assert cm[f"change_pct_{k}"] == 0.0
                    assert np.all(run.gains[k] == run.gains[k][0])
    # the adapted gain moves more with a larger γ (monotone over the swept decades)
    sel = (sw["rule"] == "mit") & (sw["gain"] == "gamma2") & (sw["test"] == "fig8")
    assert np.all(np.diff(sw["change_pct"][sel]) > 0)


def test_quick_section_tables_figures(quick):
    rows, notes = ad.section(quick)
    assert len(rows) == 2 * 3 * 2 + 2 * 2 + 2  # boundaries, chosen, merits, shipped files
    assert "Chosen γ1, γ2, γ3" in notes and quick.b_label in notes
    t = ad.tables(quick)
    assert set(t) == {"adaptation_sweep", "adaptation_chosen"}
    figs = ad.figures(quick)
    assert set(figs) == {"adaptation_sse", "adaptation_ise", "adaptation_gains"}
