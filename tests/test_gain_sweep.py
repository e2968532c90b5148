"""Adaptation rates swept over noise seeds and plant variants: the batched plant variants
and seeds equal their runs one by one, the one-at-a-time grid, a cell re-run on its own, the
rules' starting and chosen gains."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control import gain_sweep as gs
from magcarrier.control.disturbances import Disturbances, Mismatch
from magcarrier.control.gains import controller_from_gains
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import System, simulate
from magcarrier.experiments import adaptation as ad
from magcarrier.experiments._common import planned
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError


def _own_system(v):
    return System.build("paper", mismatch=Mismatch(core_factor=np.sqrt(1 + v.force_error) - 1))


def test_grouped_force_variants_equal_their_own_systems():
    # the three paper-model variants run as one batch with a (B,) force scale; each slice
    # must equal the run on the variant's own System.build(mismatch=...) bit for bit
    _, path = planned("paper")
    traj = Trajectory.from_path(path[:40], speed=1e-3)
    variants = ad.plant_variants(("paper", "force -30 %", "force +30 %"))
    (group,) = gs.group_variants(variants)
    gains = {**gs.base_gains("mit"), "gamma2": np.array([0.0, 1e7])}
    res, _ = gs.run_group(gains, traj, group, False, 0.5, 2)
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
    monkeypatch.setattr(gs, "MAX_RUNS", 5)  # 2 plants x 2 γ: one seed per batch
    scene, path = planned("paper")
    traj = Trajectory.from_path(path[:40], speed=1e-3)
    group = ad.plant_variants(("paper", "force +30 %"))
    seeds = np.array([3, 4, 5])
    gam = np.array([0.0, 1e7])
    gammas = {"gamma1": np.zeros(2), "gamma2": gam, "gamma3": np.zeros(2)}
    base = gs.base_gains("mit")
    out, first = gs.over_seeds(base, gammas, (scene, traj, False), group, 0.5, seeds, True)
    assert out["sse"].shape == (2, 2, 3)
    for q, v in enumerate(group):
        system = _own_system(v)
        for i, g in enumerate(gam):
            for j, s in enumerate(seeds):
                gains = {**gs.base_gains("mit"), "gamma2": float(g)}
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


def test_one_at_a_time_sets_one_rate_per_row_and_its_rerun_matches():
    scene, path = planned("paper")
    case = (scene, Trajectory.from_path(path[:40], speed=1e-3), False)
    (variant,) = ad.plant_variants(("paper",))
    base, seeds = gs.base_gains("mit"), np.array([0, 1])
    blocks = gs.one_at_a_time(base, (1e5, 1e7), case, (variant,), 0.5, seeds)
    b = blocks["paper"]
    assert b["gain"].tolist() == [
        "none",
        "gamma1",
        "gamma1",
        "gamma2",
        "gamma2",
        "gamma3",
        "gamma3",
    ]
    assert b["gamma"].tolist() == [0.0, 1e5, 1e7, 1e5, 1e7, 1e5, 1e7]
    assert all(b[k].shape == (7, 2) for k in gs.RAW)
    assert np.all(b["change"][0] == 0)  # the fixed gains do not move
    again = gs.rerun_cell(base, "gamma2", 1e7, case, variant, 0.5, seeds)
    for k in gs.RAW:
        np.testing.assert_allclose(again[k].astype(float), b[k][[0, 4]].astype(float), rtol=1e-12)


def test_the_rules_start_from_their_hand_gains_and_read_the_chosen_sets():
    for rule in gs.RULES:
        g = gs.base_gains(rule)
        assert g["adaptation"] == rule and all(g[f"gamma{i}"] == 0.0 for i in (1, 2, 3))
        part, name = gs.chosen_gains(rule)
        assert part["adaptation"] == rule and name in (f"anpid_adapted_{rule}.json",
                                                        gs.GAIN_FILES[rule])  # fmt: skip
        assert set(part) >= {"gamma1", "gamma2", "gamma3"}
    with pytest.raises(ParameterError, match="rule"):
        gs.chosen_gains("fast")
