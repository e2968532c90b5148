"""The MPC comparison's shipped data: the cached study matches its spec and the code, the
seeded simulated-rig runs load, are complete and are of the seeds and controllers recorded."""

from pathlib import Path

import numpy as np
import pytest

from magcarrier.analysis import records
from magcarrier.experiments import mpc_comparison, mpc_rig
from magcarrier.reporting.claims import evidence_of

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / mpc_comparison.CACHE


@pytest.fixture(scope="module")
def cached():
    rec = records.read(CACHE)
    assert rec is not None, f"{CACHE} missing: regenerate it with `magcarrier mpc study`"
    return rec


def test_the_cache_is_a_record_of_the_default_study(cached):
    params = mpc_comparison.Params(rig=False)
    res = mpc_comparison.from_record(params, cached, str(CACHE))  # raises when it is not
    assert len(res.draws) == params.n_draws >= 10
    assert res.labels == [*(f"Fig 8 {x}" for x in "ABC"), *(
        f"Fig 15 wall {v * 1e6:.0f} µm/s" for v in params.wall_speeds)]  # fmt: skip
    for label in res.labels:
        for c in mpc_comparison.CONTROLLERS:
            assert all(res.metrics[label][c][k].shape == (params.n_draws,)
                       for k in (*mpc_comparison.METRICS, "success"))  # fmt: skip
    assert res.start["pid"].shape == (params.n_draws, res.start_t.size)
    assert mpc_comparison.obtain(params).source.startswith("saved record")


def test_the_cache_matches_the_code_on_its_first_draw(cached):
    """The wall start of draw 0 re-run now equals the cached one (a stale cache, of an
    older controller or gain set, fails here: regenerate it)."""
    params = mpc_comparison.Params(rig=False)
    res = mpc_comparison.from_record(params, cached, str(CACHE))
    for arm in ("pid", f"mpc {mpc_comparison.WALL_STARTUP}"):
        t, dist = mpc_comparison.start_run(params, res.draws[0], arm)
        np.testing.assert_allclose(t, res.start_t)
        np.testing.assert_allclose(dist, res.start[arm][0], rtol=1e-6, atol=1e-12)


@pytest.fixture(scope="module")
def runs():
    found = mpc_rig.shipped()
    assert found, "no shipped runs: record them with `magcarrier mpc rig`"
    return found


def test_every_seed_of_both_controllers_is_shipped(runs):
    assert set(runs) == {(k, s) for k in mpc_rig.CONTROLLERS for s in mpc_rig.SEEDS}


def test_the_shipped_runs_load_complete_and_match_their_seed_and_controller(runs):
    from magcarrier.rig.run.dataset import load

    for (kind, seed), path in sorted(runs.items()):
        ds = load(path)
        assert ds.state == "complete" and ds.outcome == "reached", path.name
        assert path.name.endswith(mpc_rig.run_name(kind, seed))
        assert ds.meta["simulation"]["seed"] == seed == ds.meta["study"]["seed"]
        assert ds.meta["study"]["kind"] == kind
        assert ds.meta["controller"]["kind"] == {"anpid": "ANPID", "mpc": "MPC"}[kind]
        assert evidence_of(ds.meta) == "simulated rig"
        assert ds.meta["scene"]["name"] == mpc_rig.SCENE
        assert ds.meta["reference"]["speed_m_s"] == mpc_rig.SPEED
        assert (path / "data.csv.gz").stat().st_size < 200_000  # kept small


def test_the_rig_comparison_is_paired_over_every_seed(runs):
    comp = mpc_rig.compare(runs)
    assert comp.seeds == mpc_rig.SEEDS
    diffs = mpc_rig.differences(comp)
    assert set(diffs) == set(mpc_rig.METRICS)
    assert all(d.n == len(mpc_rig.SEEDS) and not d.degenerate for d in diffs.values())
