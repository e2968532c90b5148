"""Tuning: seeded DE on the batch simulator, executors (local, threads, dask), gain files,
the ``make tune`` command."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from magcarrier.control.controllers import ANPID, PID
from magcarrier.control.gains import (
    GAINS_DIR,
    KINDS,
    controller_from_gains,
    load_gains,
    save_gains,
)
from magcarrier.control.simulator import System
from magcarrier.control.tuning import Problem, dask_map, sweep, tune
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


@pytest.mark.slow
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
    # the rule's name (a string) survives a save/load round trip
    path = save_gains(tmp_path / "n.json", kind, gains)
    assert load_gains(path)[1] == gains and gains["adaptation"] == "normalized"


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
    from magcarrier.cli.tune import main

    assert main(["--out", str(tmp_path), "--quick", "--kinds", "pid"]) == 0
    kind, gains = load_gains(tmp_path / "pid_tuned.json")
    assert kind == "pid" and {"kp", "ki", "kd"} <= set(gains)
    assert "pid_tuned.json" in capsys.readouterr().out


def test_tune_is_also_a_magcarrier_sub_command_with_the_gain_file_kinds():
    from magcarrier.cli import build_parser
    from magcarrier.cli.tune import _KINDS, handler

    assert _KINDS == tuple(sorted(KINDS))
    args = build_parser().parse_args(["tune", "--quick", "--kinds", "anpid", "--seed", "2"])
    assert args.func is handler and args.kinds == ["anpid"] and args.seed == 2
    assert args.out == GAINS_DIR and args.maxiter is None


# ---------------------------------------------------------------- the paper's A-NPID problem


@pytest.fixture(scope="module")
def paper_problem():
    from magcarrier.control.tuning import paper_anpid_problem

    return paper_anpid_problem(seeds=(0, 1))


def test_gain_motion_is_range_or_deviation_of_the_log():
    from magcarrier.control.tuning import gain_motion_pct

    # (n=3 ticks, B=2 runs, 2 axes): run 0 goes 2 → 3 → 1 on x, run 1 stays, then NaN
    g = np.array([[[2.0, 2.0], [1.0, 1.0]], [[3.0, 2.0], [1.0, 1.0]], [[1.0, 2.0], [1.0, np.nan]]])
    np.testing.assert_allclose(gain_motion_pct({"kp": g}, "kp"), [100.0, np.inf])
    np.testing.assert_allclose(gain_motion_pct({"kp": g}, "kp", "deviation"), [50.0, np.inf])


def test_paper_problem_frees_gammas_and_weights_from_the_hand_gains(paper_problem):
    _, hand = load_gains(GAINS_DIR / "anpid_hand.json")
    assert paper_problem.names == ["gamma1", "gamma2", "gamma3", "w1", "w2", "w3"]
    assert {k: paper_problem.fixed[k] for k in ("kp", "ki", "kd", "tf", "tm")} == {
        k: hand[k] for k in ("kp", "ki", "kd", "tf", "tm")
    }
    ref = paper_problem.reference
    assert (ref["gamma1"], ref["gamma2"], ref["gamma3"]) == (0.0, 0.0, 0.0)
    assert [c.name for c in paper_problem.cases] == ["fig8", "wall"]
    assert "noise seeds [0, 1]" in paper_problem.describe()


def test_paper_problem_scores_against_the_fixed_gains_on_the_same_seed(paper_problem):
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.control.simulator import simulate
    from magcarrier.control.tuning import run_ok

    x = np.array([[0.0, 7.0, 0.0, 3.0, 3.0, 2.0], [5.0, 5.0, 3.0, 4.0, 4.0, 4.0]]).T
    runs = paper_problem.runs(paper_problem.gains(x))
    wall = runs["wall"]
    case = paper_problem.cases[1]
    for gains, row in ((paper_problem.reference, None), (paper_problem.gains(x[:, 1]), 1)):
        ctrl = controller_from_gains("anpid", gains, SYSTEM)
        for j, seed in enumerate(paper_problem.seeds):
            one = simulate(case.trajectory, ctrl, SYSTEM, disturbances=Disturbances(
                meniscus=Meniscus(), noise_std=1e-6), seed=seed, settle_time=3.0)  # fmt: skip
            m = one.metrics(case.scene)
            r = wall.reference if row is None else wall
            i = 0 if row is None else row
            assert r.sse[i, j] == pytest.approx(m.sse[0] * 1e6, rel=1e-9)
            assert r.ok[i, j] == run_ok(one, m)[0]
    # the score is the SSE over the same seed's fixed SSE, plus penalties (none here)
    np.testing.assert_allclose(wall.score[1], wall.sse[1] / wall.reference.sse[0], rtol=1e-12)
    # one batch or one candidate at a time: the same objective
    both = paper_problem.cost(x)
    np.testing.assert_allclose(both, [paper_problem.cost(x[:, j])[0] for j in range(2)], rtol=1e-12)


def test_motion_constraint_adds_its_penalty(paper_problem):
    from dataclasses import replace

    x = np.array([0.0, 7.0, 0.0, 3.0, 3.0, 2.0])  # γ1 = 1: k_p does not move
    runs = paper_problem.runs(paper_problem.gains(x))
    free = paper_problem.objective(runs)
    forced = replace(paper_problem, min_motion={"kp": 10.0})
    short = np.mean([np.clip(1 - r.motion["kp"][0] / 10.0, 0, None).mean() for r in runs.values()])
    assert short > 0.99
    assert forced.objective(runs)[0] == pytest.approx(free[0] + 10.0 * short, rel=1e-12)


def test_bounds_hit_reports_the_objective_past_the_bound(paper_problem):
    from magcarrier.control.tuning import bounds_hit

    lo = paper_problem.bounds_map["gamma1"][0]
    x = np.array([lo, 7.0, 0.0, 3.0, 3.0, 2.0])
    (hit,) = bounds_hit(paper_problem, x)
    assert hit["name"] == "gamma1" and hit["bound"] == "low"
    # γ1 = 1e-2 and 1e-4 do not move k_p: the objective is flat past the bound
    assert hit["cost_beyond"] == pytest.approx(hit["cost"], rel=1e-6)
    assert bounds_hit(paper_problem, np.array([4.0, 7.0, 2.0, 3.0, 3.0, 2.0])) == []


def test_shipped_paper_anpid_file_reproduces_its_objective():
    from magcarrier.control.tuning import paper_anpid_problem

    for name, constraint in (
        ("anpid_paper.json", {}),
        ("anpid_paper_forced_kp.json", {"kp": 10.0}),
        ("anpid_paper_forced_kd.json", {"kd": 10.0}),
    ):
        path = GAINS_DIR / name
        if name != "anpid_paper.json" and not path.is_file():
            continue
        meta = json.loads(path.read_text())
        _, gains = load_gains(path)
        prob = paper_anpid_problem(min_motion=constraint)
        assert meta["objective"] == prob.describe()
        assert {k: tuple(v) for k, v in meta["space_log10"].items()} == prob.bounds_map
        j = prob.objective(prob.runs(gains))[0]
        assert j == pytest.approx(meta["objective_value"], rel=1e-9), name
        assert meta["command"].startswith("magcarrier tune --paper-anpid")


@pytest.mark.slow
def test_paper_anpid_command_writes_the_set_and_its_provenance(tmp_path, capsys):
    from magcarrier.cli.tune import main

    assert main(["--paper-anpid", "--out", str(tmp_path), "--maxiter", "1", "--seed", "3"]) == 0
    meta = json.loads((tmp_path / "anpid_paper.json").read_text())
    for key in ("objective", "objective_value", "space_log10", "at_bound", "motion_pct", "seed",
                "nfev", "command"):  # fmt: skip
        assert key in meta
    assert meta["seed"] == 3 and meta["command"].endswith(f"--out {tmp_path}")
    kind, gains = load_gains(tmp_path / "anpid_paper.json")
    assert kind == "anpid" and gains["kp"] == 2.0 and gains["adaptation"] == "mit"
    out = capsys.readouterr().out
    # a forced set exactly when the optimum left its gain still
    for k, name in (("kp", "anpid_paper_forced_kp.json"), ("kd", "anpid_paper_forced_kd.json")):
        still = max(m[k] for m in meta["motion_pct"].values()) < 1.0
        assert (tmp_path / name).is_file() == still
        assert (name in out) == still
