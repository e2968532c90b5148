"""Ablation: the t interval, the separation rule, parameters, and the quick run's cells."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.disturbances import Disturbances
from magcarrier.control.simulator import System, simulate
from magcarrier.control.tuning import controller_from_gains
from magcarrier.experiments import ablation as ab
from magcarrier.validation import ParameterError

T_975_DF4 = 2.7764451051977987  # Student t 0.975 quantile, 4 degrees of freedom (tables)


def test_ci95_against_the_closed_form():
    s = ab.ci95([1.0, 2.0, 3.0, 4.0, 5.0])
    half = T_975_DF4 * np.sqrt(2.5) / np.sqrt(5)
    assert (s.mean, s.n) == (3.0, 5)
    assert s.lo == pytest.approx(3 - half, rel=1e-12) and s.hi == pytest.approx(3 + half, rel=1e-12)
    c = ab.ci95([2.0, 2.0, 2.0])
    assert (c.lo, c.mean, c.hi) == (2.0, 2.0, 2.0)
    assert np.isnan(ab.ci95([1.0, np.inf]).mean)
    with pytest.raises(ParameterError, match="values"):
        ab.ci95([1.0])


def test_separation_is_claimed_only_without_overlap():
    a, b, c = ab.Stat(1, 0.5, 1.5, 20), ab.Stat(3, 2.0, 4.0, 20), ab.Stat(1.8, 1.4, 2.2, 20)
    assert ab.separated(a, b) == -1 and ab.separated(b, a) == 1
    assert ab.separated(a, c) == 0 and ab.separated(c, b) == 0
    assert ab.separated(ab.Stat(np.nan, np.nan, np.nan, 2), a) == 0


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_seeds": 1}, "n_seeds"),
        ({"tests": ("Z",)}, "tests"),
        ({"tests": ()}, "tests"),
        ({"tau_arg": 0.0}, "tau_arg"),
        ({"tau_share": -1.0}, "tau_share"),
        ({"tau_shares": (0.5, 0.0)}, "tau_shares"),
        ({"gain_headroom": 0.9}, "gain_headroom"),
        ({"noise_std": -1e-6}, "noise_std"),
    ],
)
def test_bad_params_raise(kw, name):
    with pytest.raises(ParameterError, match=name):
        ab.Params(**kw)


def test_unknown_rule_raises():
    with pytest.raises(ParameterError, match="rule"):
        ab.adaptation_gains("fast")


@pytest.fixture(scope="module")
def quick():
    return ab.run(ab.Params.quick_params())


def test_pid_cell_is_the_plain_pid(quick):
    # the PID cell (A-NPID with γ = 0, v = 0) equals the PID class on the same seeds
    p = quick.params
    scene, traj, _, gain_set = ab._trajectory("A", p)
    system = System.build("paper")
    ctrl = controller_from_gains(
        "pid", {k: v for k, v in ab._initial(gain_set).items() if k != "tm"}, system
    )
    res = simulate(traj, ctrl, system, disturbances=Disturbances(noise_std=p.noise_std, brownian=True),
                   seed=list(range(p.n_seeds)), settle_time=p.settle_time)  # fmt: skip
    ise = res.metrics(scene).ise.sum(axis=1) * 1e6
    np.testing.assert_allclose(quick.values["A", "PID", "ise_mm2s"], ise, rtol=1e-12)


def test_tau_scaling_gives_the_stated_shares(quick):
    p = quick.params
    for test, d in quick.tau.items():
        w = d["w_per_m"]
        assert w * d["e95_um"] * 1e-6 == pytest.approx(p.tau_arg)
        lin = ab._initial(ab._TEST_SETUP[test][2])
        # τ1 at e95 over k_p is the share (Eq 24 closed form v·cosh(w e))
        v1 = d["v_loop"]["v1"]
        assert v1 * np.cosh(w * d["e95_um"] * 1e-6) / lin["kp"] == pytest.approx(p.tau_share)
        assert d["share_at_0"] == pytest.approx(p.tau_share / np.cosh(p.tau_arg))
        assert d["share_at_0"] < d["share_at_median"] < d["share_at_e95"]


def test_quick_cells_seeds_and_text(quick):
    p = quick.params
    for test in p.tests:
        for cell in ab.CELLS:
            for metric in ab.METRICS:
                assert quick.values[test, cell, metric].shape == (p.n_seeds,)
    rows, notes = ab.section(quick)
    assert len(rows) == len(p.tests) * len(ab.CELLS)
    # every comparison line carries a verdict computed from the intervals
    for test in p.tests:
        met = ab._MAIN_METRIC[test]
        s = ab.separated(quick.stats[test, "A-NPID (MIT)", met], quick.stats[test, "PID", met])
        verdict = {-1: "lower", 1: "higher", 0: "no difference resolved"}[s]
        assert "the paper's A-NPID against its PID: A-NPID (MIT)" in notes
        line = next(ln for ln in notes.splitlines() if "the paper's A-NPID against its PID" in ln and
                    quick.stats[test, "PID", met].text() in ln)  # fmt: skip
        assert verdict in line
    assert set(ab.tables(quick)) == {"ablation_stats", "ablation_tau", "ablation_npid_shares"}
    assert set(ab.figures(quick)) == {"ablation_ci", "ablation_gains"}
