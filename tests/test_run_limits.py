"""Bounded simulated work and runs stopped when they leave the reservoir,
turn non-finite or run away (magcarrier.control.run_limits and its hook in simulate)."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.control import run_limits
from magcarrier.control.controllers import PID
from magcarrier.control.run_limits import RunLimits, check_budget, log_bytes_per_tick
from magcarrier.control.simulator import System, simulate
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import ParameterError

SYSTEM = System.build("paper")
# a straight 2 mm reference along x at 1 mm/s; loop-unit gains times the system's scale
TRAJ = Trajectory.from_path(np.array([[-1e-3, 0.0], [1e-3, 0.0]]), speed=1e-3)
CTRL = PID(kp=5.0 * SYSTEM.output_scale, ki=1.0 * SYSTEM.output_scale, kd=0.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"max_duration_s": 0}, "max_duration_s"),
        ({"max_memory_bytes": -1}, "max_memory_bytes"),
        ({"half_width": float("nan")}, "half_width"),
        ({"runaway_factor": 0}, "runaway_factor"),
    ],
)
def test_limits_reject_bad_values(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        RunLimits(**kwargs)


def test_duration_over_the_limit_is_refused_before_allocating():
    with pytest.raises(ParameterError, match=r"max_duration_s = 3600 s.*RunLimits\(max_dur"):
        simulate(TRAJ, CTRL, SYSTEM, settle_time=1e9)  # 224 GiB of logs if it were allocated


def test_memory_over_the_limit_is_refused_with_how_to_raise_it():
    with pytest.raises(ParameterError, match=r"log memory = .* MiB.*max_memory_bytes"):
        simulate(TRAJ, CTRL, SYSTEM, settle_time=1.0, limits=RunLimits(max_memory_bytes=1e4))


def test_budget_estimate_covers_the_logged_arrays():
    res = simulate(TRAJ, CTRL, SYSTEM, settle_time=0.5)
    logged = [res.pos, res.vel, res.meas, res.ref, res.command, res.currents, *res.gains.values()]
    per_tick = sum(a.nbytes for a in logged) / res.t.size
    est = log_bytes_per_tick(res.batch, 4, brownian=False)
    assert per_tick <= est <= 2 * per_tick  # an upper bound, not a wild one


def test_check_budget_passes_inside_and_names_the_limit_outside():
    check_budget(10.0, 301, 1, 4, True, RunLimits())
    with pytest.raises(ParameterError, match="max_duration_s = 5 s"):
        check_budget(10.0, 301, 1, 4, True, RunLimits(max_duration_s=5))


def test_a_run_leaving_the_reservoir_is_stopped_and_frozen():
    lim = RunLimits(half_width=0.5e-3)  # the path to x = 1 mm leaves a 1 mm "reservoir"
    traj = Trajectory.from_path(np.array([[0.0, 0.0], [1e-3, 0.0]]), speed=1e-3)
    res = simulate(traj, CTRL, SYSTEM, settle_time=0.5, limits=lim)
    assert res.info["outcome"][0] == "left_reservoir"
    t_stop = res.info["stop_time"][0]
    assert 0 < t_stop < traj.duration
    assert "left the 1 x 1 mm reservoir" in res.info["stop_message"][0]
    after = res.t > t_stop + 1e-9
    assert np.all(np.abs(res.pos[after, 0]) <= 0.5e-3)  # frozen where it was last inside
    np.testing.assert_array_equal(res.pos[after][1:], res.pos[after][:-1])
    assert res.info["ticks_simulated"] < res.t.size  # the whole batch stopped: ended early
    assert res.t.size == np.floor((traj.duration + 0.5) * 30 + 1e-9) + 1  # shapes unchanged


def test_non_finite_state_and_runaway_controller_are_stopped():
    res = simulate(TRAJ, CTRL, SYSTEM, settle_time=0.2, start=(np.nan, 0.0))
    assert res.info["outcome"][0] == "non_finite" and res.info["stop_time"][0] == 0.0
    res = simulate(TRAJ, CTRL, SYSTEM, settle_time=0.2, limits=RunLimits(runaway_factor=1e-12))
    assert res.info["outcome"][0] == "runaway"


def test_a_stopped_run_leaves_the_other_runs_of_the_batch_unchanged():
    start = np.array([[-1e-3, 0.0], [np.nan, 0.0]])
    batch = simulate(TRAJ, CTRL, SYSTEM, settle_time=0.5, start=start)
    single = simulate(TRAJ, CTRL, SYSTEM, settle_time=0.5)
    assert list(batch.info["outcome"]) == ["ok", "non_finite"]
    np.testing.assert_array_equal(batch.pos[:, 0], single.pos[:, 0])
    assert batch.run(1).info["outcome"][0] == "non_finite"  # take() slices the outcomes
    assert single.info["outcome"][0] == "ok" and np.isnan(single.info["stop_time"][0])


def _cli(capsys, *argv):
    code = main(["simulate", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_refuses_an_unbounded_run_in_one_line(capsys):
    code, _, err = _cli(capsys, "--scene", "paper", "--speed", "1e-9")
    assert code == 2 and "max_duration_s" in err and "--max-duration" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    code, _, err = _cli(capsys, "--scene", "paper", "--speed", "1e-3", "--max-duration", "-1")
    assert code == 2 and "--max-duration" in err


def test_cli_reports_a_stopped_run_with_outcome_and_exit_3(capsys, monkeypatch):
    monkeypatch.setattr(
        run_limits, "RunLimits", functools.partial(run_limits.RunLimits, half_width=1e-3)
    )
    code, out, _ = _cli(
        capsys, "--scene", "straight", "--speed", "1e-3", "--settle", "0.5", "--json"
    )
    d = json.loads(out)
    assert code == 3 and d["outcome"] == "left_reservoir" and "stopped at t =" in d["message"]
    code, out, err = _cli(capsys, "--scene", "straight", "--speed", "1e-3", "--settle", "0.5")
    assert code == 3 and "outcome: left_reservoir" in out and "left the 2 x 2 mm" in err


# -- the sizes a command or a spec may ask for: one bound, checked everywhere ------------


@pytest.mark.parametrize(
    ("check", "value", "ok"),
    [
        (run_limits.check_speed, 2.5e-4, True),
        (run_limits.check_speed, run_limits.MAX_SPEED, False),
        (run_limits.check_speed, 0.0, False),
        (run_limits.check_speed, float("nan"), False),
        (run_limits.check_speed, "fast", False),
        (run_limits.check_duration, run_limits.MAX_DURATION_S, True),
        (run_limits.check_duration, 1e308, False),
        (run_limits.check_duration, 0.0, False),
        (run_limits.check_duration, float("inf"), False),
        (run_limits.check_seed, run_limits.MAX_SEED, True),
        (run_limits.check_seed, run_limits.MAX_SEED + 1, False),
        (run_limits.check_seed, -1, False),
        (run_limits.check_seed, 1.0, False),
        (run_limits.check_seed, True, False),
        (run_limits.check_replicates, run_limits.MAX_REPLICATES, True),
        (run_limits.check_replicates, 100_000_000, False),
        (run_limits.check_replicates, 0, False),
    ],
)
def test_size_checks_accept_inside_and_name_the_bound_outside(check, value, ok):
    if ok:
        check("x", value)
        return
    with pytest.raises(ParameterError, match=r"^x = "):
        check("x", value)


def test_a_settle_time_of_zero_is_a_duration_only_where_allowed():
    assert run_limits.check_duration("--settle", 0, allow_zero=True) == 0.0
    with pytest.raises(ParameterError, match=r"in \(0, 86400\] s"):
        run_limits.check_duration("--max-duration", 0)


SPEC = """[sweep]
model = "paper"
seeds = 2
settle_time = {settle}
[scenes]
names = ["straight"]
[speeds]
values = [{speed}]
[[controllers]]
kind = "pid"
"""


@pytest.mark.parametrize(
    ("speed", "settle", "entry", "flag"),
    [
        ("0.1", "0.5", "speeds.values", "--speed"),
        ("1e9", "0.5", "speeds.values", "--speed"),
        ("1e-3", "1e308", "sweep.settle_time", "--settle"),
    ],
)
def test_simulate_rig_run_and_a_sweep_spec_share_the_bounds(
    capsys, tmp_path, speed, settle, entry, flag
):
    """The same bound refuses the same value in the three places, before any work."""
    bound = "run_limits.MAX_SPEED" if flag == "--speed" else "run_limits.MAX_DURATION_S"
    code, _, err = _cli(capsys, "--scene", "straight", "--speed", speed, "--settle", settle)
    assert code == 2 and f"{flag} = " in err and bound in err
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(speed=speed, settle=settle))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "serial"]) == 2
    err = capsys.readouterr().err
    assert f"{entry} = " in err and bound in err and not (tmp_path / "o").exists()
    if flag == "--speed":
        code = main(["rig", "run", "--sim", "--scene", "straight", "--speed", speed])
        err = capsys.readouterr().err
        assert code == 2 and "--speed = " in err and bound in err


def test_cli_refuses_a_settle_time_that_would_overflow(capsys):
    code, _, err = _cli(capsys, "--scene", "paper", "--speed", "1e-3", "--settle", "1e308")
    assert code == 2 and "--settle = 1e+308" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
