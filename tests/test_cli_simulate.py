"""``magcarrier simulate``: JSON keys, exit codes, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.planning.scene import scene_path

KEYS = {
    "gains",
    "ise_x_mm2s",
    "ise_y_mm2s",
    "sse_um",
    "max_dev_um",
    "reached",
    "collided",
    "duration_s",
    "reynolds_max",
    "outcome",
    "message",
}


def _run(capsys, *argv):
    code = main(["simulate", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_output_has_the_documented_keys(capsys):
    code, out, _ = _run(
        capsys,
        "--scene", str(scene_path("paper")), "--controller", "anpid", "--speed", "1e-3",
        "--settle", "1", "--json",
    )  # fmt: skip
    d = json.loads(out)
    assert set(d) == KEYS
    assert code == 0 and d["reached"] and not d["collided"] and d["outcome"] == "reached"
    assert d["duration_s"] > 3 and d["ise_x_mm2s"] > 0


def test_text_output_and_model_switches(capsys):
    code, out, _ = _run(
        capsys,
        "--scene", str(scene_path("wall_goal")), "--controller", "pid", "--speed", "2e-4",
        "--model", "full", "--no-meniscus", "--seed", "3", "--settle", "1",
    )  # fmt: skip
    assert "sse_um" in out and "full model" in out
    assert code in (0, 1)


def test_gains_from_another_kind_are_accepted(capsys, tmp_path):
    from magcarrier.control.gains import GAINS_DIR

    code, out, _ = _run(
        capsys,
        "--scene", str(scene_path("paper")), "--controller", "pid", "--speed", "5e-4",
        "--gains", str(GAINS_DIR / "anpid_hand.json"), "--settle", "1", "--json",
    )  # fmt: skip
    assert set(json.loads(out)) == KEYS
    assert code in (0, 1)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speed", "-1"], "--speed"),
        (["--speed", "0"], "--speed"),
        (["--speed", "1e-3", "--noise-um", "-2"], "--noise-um"),
        (["--speed", "1e-3", "--gains", "missing.json"], "gain file not found"),
        *[  # the flag, the value and the valid range, in one line
            (["--speed", "1e-3", flag, value], f"{flag} = {float(value)!r}: must be in {valid}")
            for flag, valid, values in [
                ("--diameter-um", "(0, 2000] µm", ["0", "-5", "nan", "inf", "2001"]),
                ("--fps", "[1, 1000] frames/s", ["0.5", "1001", "nan"]),
                ("--i-max", "(0, 10] A", ["0", "-1", "inf", "10.5"]),
            ]
            for value in values
        ],
    ],
)
def test_invalid_arguments_give_one_line_errors(capsys, argv, message):
    code, _, err = _run(capsys, "--scene", str(scene_path("paper")), *argv)
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_missing_scene_and_scene_without_path(capsys, tmp_path):
    code, _, err = _run(capsys, "--scene", str(tmp_path / "none.toml"), "--speed", "1e-3")
    assert code == 2 and "scene file not found" in err
    code, _, err = _run(capsys, "--scene", "no_such_scene", "--speed", "1e-3")
    assert code == 2 and "'no_such_scene' not found" in err
    # a goal enclosed by obstacles: the planner cannot reach it
    walled = tmp_path / "walled.toml"
    obstacles = "".join(
        f"[[obstacle]]\ncenter = [{1e-3 + 0.4e-3 * c:.6e}, {0.4e-3 * s:.6e}]\nradius = 0.2e-3\n"
        for c, s in [(1, 0), (-1, 0), (0, 1), (0, -1), (0.75, 0.75), (-0.75, 0.75),
                     (0.75, -0.75), (-0.75, -0.75)]
    )  # fmt: skip
    walled.write_text(f'name = "walled"\nstart = [-2e-3, 0.0]\ngoal = [1e-3, 0.0]\n{obstacles}')
    code, _, err = _run(capsys, "--scene", str(walled), "--speed", "1e-3")
    assert code == 1 and "has no path" in err


def test_a_scene_whose_start_is_its_goal_has_nothing_to_track(capsys, tmp_path):
    """Planned as reached at once (one point); the simulation says why it cannot run,
    naming the scene, instead of the trajectory's internal bound."""
    same = tmp_path / "same.toml"
    same.write_text('name = "same"\nstart = [1e-3, 0.0]\ngoal = [1e-3, 0.0]\n')
    code, _, err = _run(capsys, "--scene", str(same), "--speed", "1e-3")
    assert code == 2 and "'same': its start and goal coincide" in err


def _json(capsys, *argv):
    code, out, err = _run(
        capsys, "--scene", str(scene_path("straight")), "--controller", "pid", "--settle", "1",
        "--json", *argv,
    )  # fmt: skip
    return code, json.loads(out), err


def test_the_plant_options_default_to_the_librarys_run(capsys):
    """Without the plant options the command runs what the library runs by default: the
    default particle, 30 frames/s, 1 frame of latency and the drivers' limit I_MAX."""
    from magcarrier import System, Trajectory, simulate
    from magcarrier.control.allocation import I_MAX
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.control.gains import GAINS_DIR, controller_from_gains, load_gains
    from magcarrier.planning.planners import plan
    from magcarrier.planning.scene import Scene

    base = _json(capsys, "--speed", "1e-3")
    explicit = _json(capsys, "--speed", "1e-3", "--diameter-um", "100", "--fps", "30",
                     "--latency-frames", "1", "--i-max", str(I_MAX))  # fmt: skip
    assert base == explicit and base[0] == 0
    scene = Scene.load(scene_path("straight"))
    system = System.build("paper")
    ctrl = controller_from_gains("pid", load_gains(GAINS_DIR / "pid_tuned.json")[1], system)
    traj = Trajectory.from_path(plan(scene, "apf").path, speed=1e-3)
    res = simulate(traj, ctrl, system, disturbances=Disturbances(meniscus=Meniscus(),
                   noise_std=1e-6), seed=0, settle_time=1.0)  # fmt: skip
    lib = res.metrics(scene).summary(0)
    assert {k: base[1][k] for k in lib} == lib


def test_the_plant_options_reach_the_run(capsys, tmp_path):
    """Each option changes what it should: more latency tracks worse; the frame rate sets
    the trace's time step; a current limit below what the reference needs caps the speed
    (the Reynolds number stays under that of the limit's speed on both axes); a bigger
    particle moves faster per ampere, and the gains, in loop units, follow it."""
    from magcarrier import System
    from magcarrier.physics.particle import Particle

    _, lag1, _ = _json(capsys, "--speed", "1e-3")
    _, lag4, _ = _json(capsys, "--speed", "1e-3", "--latency-frames", "4")
    assert lag4["ise_x_mm2s"] > 1.5 * lag1["ise_x_mm2s"]
    trace = tmp_path / "t.csv"
    _json(capsys, "--speed", "1e-3", "--fps", "15", "--trace", str(trace))
    t = np.loadtxt(trace, delimiter=",", skiprows=1, usecols=0)
    np.testing.assert_allclose(np.diff(t), 1 / 15, rtol=0, atol=1e-8)  # written to 1 ns
    i_max = 2e-4  # A: the paper plant moves the bead about 1.8 m/s per ampere
    # (no meniscus: its pull would add to the speed the currents give)
    code, capped, _ = _json(capsys, "--speed", "1e-3", "--i-max", str(i_max), "--no-meniscus")
    assert code == 1  # not reached
    per_ampere = 1.0 / System.build("paper").output_scale  # m/s per A
    assert i_max * per_ampere < 1e-3  # the limit cannot keep up with the reference
    assert capped["ise_x_mm2s"] > 10 * lag1["ise_x_mm2s"]
    v_cap = np.sqrt(2) * i_max * per_ampere
    assert capped["reynolds_max"] <= float(Particle().reynolds(v_cap)) * (1 + 1e-9)
    code, big, _ = _json(capsys, "--speed", "1e-3", "--diameter-um", "200")
    assert code == 0 and big["reached"]
    # Re = 2ρvr/η: the same reference at twice the radius, twice the peak and more (the
    # larger bead overshoots more: 2.44 here)
    assert 1.5 < big["reynolds_max"] / lag1["reynolds_max"] < 3.0
