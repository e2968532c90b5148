"""Tuning: seeded DE on the batch simulator, executors (local, threads, dask), gain files."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from magcarrier.control.controllers import ANPID, PID
from magcarrier.control.simulator import System
from magcarrier.control.tuning import (
    GAINS_DIR,
    Problem,
    controller_from_gains,
    dask_map,
    load_gains,
    save_gains,
    sweep,
    tune,
)
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError

PATH = np.array([[-0.5e-3, -0.2e-3], [0.3e-3, 0.1e-3]])
TRAJ = Trajectory.from_path(PATH, speed=1e-3)
SYSTEM = System.build("paper")


def _problem(kind="pid", **kw):
    space = {"kp": (-0.5, 1.5), "ki": (-1.0, 1.5)} if kind == "pid" else None
    return Problem(kind, [TRAJ], SYSTEM, space=space, fixed={"tf": 0.03}, settle_time=0.5, **kw)


def test_batch_cost_equals_single_costs():
    prob = _problem()
    xs = np.array([[0.0, 0.5, 1.2], [-0.5, 0.3, 1.0]])
    batch = prob.cost(xs)
    singles = [prob.cost(xs[:, j])[0] for j in range(3)]
    np.testing.assert_allclose(batch, singles, rtol=1e-12)
    # a faster loop tracks better on this short path
    assert batch[2] < batch[0]


def test_de_is_seeded_and_executor_gives_the_same_result():
    prob = _problem()
    a = tune(prob, maxiter=4, popsize=5, seed=3, progress=False)
    b = tune(prob, maxiter=4, popsize=5, seed=3, progress=False)
    assert a.cost == b.cost and np.array_equal(a.x, b.x)
    with ThreadPoolExecutor(2) as pool:
        c = tune(prob, maxiter=4, popsize=5, seed=3, executor=pool.map, progress=False)
    np.testing.assert_allclose(c.x, a.x, rtol=1e-12)
    assert c.cost == pytest.approx(a.cost, rel=1e-12)
    assert a.nfev >= 10 and a.sim_rate > 0
    # the optimum improves on the middle of the box
    mid = prob.cost(np.array([0.5, 0.25]))[0]
    assert a.cost <= mid


def test_sweep_on_a_dask_local_cluster_matches_the_local_run():
    distributed = pytest.importorskip("distributed")
    prob = _problem()
    chunks = [np.array([[0.1, 0.2]]), np.array([[0.8, -0.3], [1.2, 0.9]])]
    local = sweep(prob.cost_chunk, chunks)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = sweep(prob.cost_chunk, chunks, executor=dask_map(client))
    assert len(remote) == 2
    for x, y in zip(local, remote, strict=True):
        np.testing.assert_array_equal(x, y)


def test_gain_file_roundtrip_and_scaling(tmp_path):
    gains = {"kp": 3.0, "ki": 0.5, "kd": 0.01, "tf": 0.03}
    path = save_gains(tmp_path / "g.json", "pid", gains, source="test")
    kind, back = load_gains(path)
    assert kind == "pid" and back == gains
    ctrl = controller_from_gains(kind, back, SYSTEM)
    assert isinstance(ctrl, PID)
    assert ctrl.kp == pytest.approx(3.0 * SYSTEM.output_scale)
    assert ctrl.tf == 0.03 and ctrl.u_max == SYSTEM.i_max
    full = System.build("full")
    assert controller_from_gains(kind, back, full).kp == pytest.approx(
        3.0 * full.particle.drag_coefficient
    )


def test_shipped_gain_files_load():
    for name in ("pid_hand", "anpid_hand", "pid_tuned", "anpid_tuned", "anpid_hand_normalized"):
        kind, gains = load_gains(GAINS_DIR / f"{name}.json")
        ctrl = controller_from_gains(kind, gains, SYSTEM)
        assert isinstance(ctrl, ANPID if kind == "anpid" else PID)


def test_normalised_gain_file_keeps_rule_and_scales_only_the_gains(tmp_path):
    kind, gains = load_gains(GAINS_DIR / "anpid_hand_normalized.json")
    ctrl = controller_from_gains(kind, gains, SYSTEM)
    assert ctrl.adaptation == "normalized"
    assert ctrl.alpha == gains["alpha"]  # σ² units: not scaled
    assert ctrl.gain_max == pytest.approx(gains["gain_max"] * SYSTEM.output_scale)
    assert ctrl.gamma1 == pytest.approx(gains["gamma1"] * SYSTEM.output_scale)
    _, hand = load_gains(GAINS_DIR / "anpid_hand.json")
    for name in ("kp", "ki", "kd", "tf", "w1", "w2", "w3"):  # same initial gains as Fig 8's
        assert gains[name] == hand[name]
    # strings and flags survive a save/load round trip
    path = save_gains(tmp_path / "n.json", kind, {**gains, "flag": True})
    assert load_gains(path)[1] == {**gains, "flag": True}


def test_bad_gain_files_and_parameters(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a gain file"):
        load_gains(bad)
    bad.write_text(json.dumps({"controller": "lqr", "gains": {}}))
    with pytest.raises(ValueError, match="lqr"):
        load_gains(bad)
    with pytest.raises(ParameterError, match=r"gains\.kq"):
        controller_from_gains("pid", {"kq": 1.0}, SYSTEM)
    with pytest.raises(ParameterError, match="controller"):
        controller_from_gains("mpc", {}, SYSTEM)
    with pytest.raises(ParameterError, match="kp"):
        controller_from_gains("pid", {"kp": -1.0}, SYSTEM)
    with pytest.raises(ParameterError, match=r"space\.kp"):
        Problem("pid", [TRAJ], SYSTEM, space={"kp": (1.0, 0.0)})
    with pytest.raises(ParameterError, match="kind"):
        Problem("lqr", [TRAJ], SYSTEM)
    with pytest.raises(ParameterError, match="maxiter"):
        tune(_problem(), maxiter=0, progress=False)
    with pytest.raises(ParameterError, match="popsize"):
        tune(_problem(), popsize=1, progress=False)
    with pytest.raises(ParameterError, match="trajectories"):
        Problem("pid", [], SYSTEM)


def test_make_tune_entry_point_writes_gain_files(tmp_path, capsys):
    from magcarrier.control.tuning import main

    assert main(["--out", str(tmp_path), "--quick", "--kinds", "pid"]) == 0
    kind, gains = load_gains(tmp_path / "pid_tuned.json")
    assert kind == "pid" and {"kp", "ki", "kd"} <= set(gains)
    assert "pid_tuned.json" in capsys.readouterr().out
