"""``magcarrier rig``: arguments, device errors (one line, non-zero exit, coils off), replay."""

from __future__ import annotations

import fcntl
import os
import time

import cv2
import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.rig.boards.simulated_rig import open_board
from magcarrier.rig.boards.standin import StandInBoard
from magcarrier.rig.run.dataset import load


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(err):
    lines = [x for x in err.splitlines() if x.strip()]
    assert lines and "Traceback" not in err, err
    assert lines[-1].startswith("magcarrier rig: error: "), err
    return lines[-1]


@pytest.fixture
def board():
    """The "Arduino" of the hardware path: the firmware in simavr where available."""
    b = open_board("auto")
    yield b
    b.close()


@pytest.fixture
def frames(tmp_path):
    """A folder of rendered frames with the particle at the reservoir centre."""
    from magcarrier.vision.render import render_frame

    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(3):
        img, _ = render_frame(np.zeros(2), seed=1, frame=k)
        cv2.imwrite(str(folder / f"{k:03d}.png"), img)
    return folder


@pytest.fixture
def blank(tmp_path):
    from magcarrier.vision.render import render_frame

    folder = tmp_path / "blank"
    folder.mkdir()
    img, _ = render_frame(None, seed=1)
    cv2.imwrite(str(folder / "000.png"), img)
    return folder


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["rig", "run", "--scene", "paper", "--speed", "5e-5"], "needs --port and --camera"),
        (["rig", "run", "--scene", "paper", "--speed", "5e-5", "--port", "x"], "needs --camera"),
        (["rig", "check", "--sim", "--port", "/dev/ttyACM0"], "either --sim or --port"),
        (["rig", "run", "--sim", "--scene", "nowhere.toml", "--speed", "5e-5"], "no scene file"),
    ],
)
def test_argument_errors_are_one_line(argv, needle, capsys):
    code, _, err = _run(argv, capsys)
    assert code != 0 and needle in _one_line_error(err)


@pytest.mark.parametrize("speed", ["-1", "0", "abc", "nan"])
def test_bad_speed_is_rejected_by_the_parser(speed, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["rig", "run", "--sim", "--scene", "paper", "--speed", speed])
    assert exc.value.code == 2
    assert "--speed must be" in capsys.readouterr().err


def test_bad_gains_file(tmp_path, capsys):
    bad = tmp_path / "g.json"
    bad.write_text('{"kp": 1, "bogus": 2}')
    code, _, err = _run(
        ["rig", "run", "--sim", "--scene", "paper", "--speed", "5e-5", "--gains", str(bad)], capsys
    )
    assert code != 0 and "bogus" in _one_line_error(err)


def test_missing_port(capsys):
    code, _, err = _run(["rig", "check", "--port", "/dev/ttyACM-absent", "--camera", "0"], capsys)
    assert code != 0 and "no such device" in _one_line_error(err)


def test_busy_port(board, frames, capsys):
    fd = os.open(board.port, os.O_RDWR | os.O_NOCTTY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another program holds the port
    try:
        code, _, err = _run(["rig", "check", "--port", board.port, "--camera", str(frames)], capsys)
    finally:
        os.close(fd)
    assert code != 0 and "busy" in _one_line_error(err)


@pytest.mark.slow
def test_silent_port(capsys):
    master, slave = os.openpty()  # a serial port with no board behind it
    try:
        code, _, err = _run(["rig", "check", "--port", os.ttyname(slave), "--camera", "0"], capsys)
    finally:
        os.close(master)
        os.close(slave)
    assert code != 0 and "no answer from the board" in _one_line_error(err)


def _coils_on(board):
    """Leave the board driving a coil, with a 5 s watchdog (so only a STOP turns it off)."""
    from magcarrier.rig.link.link import FirmwareLink

    with FirmwareLink.open(board.port) as link:
        link.config(watchdog_timeout_s=5.0)
        link.set_duties([0.3, 0, 0, 0])
    assert _eventually(lambda: board.applied_duties()[0] > 0)


def _eventually(cond, timeout=1.0):
    """Poll ``cond`` (the simulator reports its pins asynchronously); far below the 5 s watchdog."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


def test_no_camera_coils_off(board, capsys):
    _coils_on(board)
    code, _, err = _run(
        ["rig", "check", "--port", board.port, "--camera", "/dev/video-absent-9"], capsys
    )
    assert code != 0 and "no camera" in _one_line_error(err)
    assert _eventually(lambda: not np.any(board.applied_duties()), 0.5)


def test_no_particle_in_view(board, blank, capsys):
    _coils_on(board)
    code, _, err = _run(["rig", "check", "--port", board.port, "--camera", str(blank)], capsys)
    assert code != 0 and "no particle in view" in _one_line_error(err)
    assert _eventually(lambda: not np.any(board.applied_duties()), 0.5)


def test_firmware_version_mismatch(frames, capsys):
    with StandInBoard(version=(0, 9)) as old:
        code, _, err = _run(["rig", "check", "--port", old.port, "--camera", str(frames)], capsys)
    assert code != 0 and "firmware version 0.9" in _one_line_error(err)


def test_check_on_hardware_path_finds_the_particle(board, frames, capsys):
    code, out, _ = _run(["rig", "check", "--port", board.port, "--camera", str(frames)], capsys)
    assert code == 0
    assert "firmware 1.0" in out and "particle at" in out
    assert not np.any(board.applied_duties())


def test_check_sim(capsys):
    code, out, _ = _run(["rig", "check", "--sim"], capsys)
    assert code == 0 and "particle at" in out and "simulated rig" in out


def test_sim_board_unavailable(monkeypatch, capsys):
    import magcarrier.rig.boards.simulated_rig as simrig

    monkeypatch.setattr(simrig, "simavr_available", lambda: False)
    code, _, err = _run(["rig", "check", "--sim", "--board", "simavr"], capsys)
    assert code != 0 and "not available" in _one_line_error(err)
    monkeypatch.setenv("CI", "true")
    code, _, err = _run(["rig", "check", "--sim"], capsys)  # CI refuses the stand-in
    assert code != 0 and "not available" in _one_line_error(err)


@pytest.mark.e2e
def test_run_sim_then_replay(tmp_path, capsys):
    out_dir = tmp_path / "runs"
    code, out, err = _run(
        [
            "rig", "run", "--sim", "--lockstep", "--scene", "paper", "--controller", "pid",
            "--speed", "6e-4", "--out", str(out_dir), "--name", "cli", "--max-duration", "3",
        ],
        capsys,
    )  # fmt: skip
    assert code == 3  # stopped by --max-duration before the goal: "timeout"
    path = out.strip().splitlines()[-1]
    ds = load(path)
    assert ds.outcome == "timeout" and ds.meta["controller"]["kind"] == "PID"
    assert "frame" in err and "outcome timeout" in err
    png = tmp_path / "fig.png"
    sim = ds.meta["simulation"]  # rig-like by default, each imperfection recorded
    assert sim["meniscus"] and sim["brownian"] and sim["latency_frames"] == 1
    mismatch = {k: sim["mismatch"][k] for k in ("core_factor", "susceptibility", "diameter")}
    assert mismatch == {"core_factor": -0.1, "susceptibility": -0.1, "diameter": 0.0}
    assert 5.0 < sim["core_factor"] < 6.5 and sim["supply_voltage_v"] == 15.0
    assert ds.meta["tracker"]["force_driven"] and ds.meta["tracker"]["delay_frames"] == 1
    code, out, _ = _run(["rig", "replay", path, "--plot", str(png)], capsys)
    assert code == 0 and "ISE x" in out and png.stat().st_size > 10_000
    assert "(lockstep run: not a real-time latency)" in out  # --lockstep: said so
    code, _, err = _run(["rig", "replay", str(tmp_path / "nothing")], capsys)
    assert code != 0 and "no dataset" in _one_line_error(err)


def _parsed(argv):
    import argparse

    from magcarrier.cli.rig import register

    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="command"))
    return ap.parse_args(["rig", "run", "--sim", "--scene", "paper", "--speed", "5e-5", *argv])


def test_imperfection_switches_map_to_the_simulated_rig():
    from magcarrier.cli.common import sim_options as _sim_options
    from magcarrier.physics.coil import Coil

    default = _sim_options(_parsed([]))
    assert default == {"core_factor": None, "meniscus": True, "brownian": True, "latency_frames": 1}
    ideal = _sim_options(_parsed(["--ideal", "--core-factor", "paper"]))
    assert ideal == {
        "core_factor": Coil().core_factor,
        "meniscus": False,
        "brownian": False,
        "latency_frames": 0,
        "mismatch": None,
    }
    some = _sim_options(_parsed(["--no-brownian", "--latency-frames", "2", "--core-factor", "7"]))
    assert some["core_factor"] == 7.0 and not some["brownian"] and some["meniscus"]
    assert some["latency_frames"] == 2 and "mismatch" not in some
    assert _sim_options(_parsed(["--no-mismatch"]))["mismatch"] is None
    with pytest.raises(SystemExit):
        _parsed(["--latency-frames", "11"])


def test_bad_core_factor_is_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["rig", "run", "--sim", "--scene", "paper", "--speed", "5e-5", "--core-factor", "-3"])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err
    assert "--core-factor must be > 0" in err and "Traceback" not in err


def test_named_scenes_are_found_with_scene_path(tmp_path, monkeypatch, capsys):
    from magcarrier.cli.rig import _scene
    from magcarrier.planning.scene import SCENES_ENV, scene_path

    (tmp_path / "elsewhere.toml").write_text(scene_path("paper").read_text())
    monkeypatch.setenv(SCENES_ENV, str(tmp_path))
    assert _scene("elsewhere").name == _scene("paper").name
    code, _, err = _run(["rig", "run", "--sim", "--scene", "nowhere", "--speed", "5e-5"], capsys)
    assert code != 0 and "no scene file nowhere" in _one_line_error(err)
    assert str(tmp_path) in err  # the folders searched are named


# -- rig gain files, sizes, options of the other rig -------------------------------------

RUN = ["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", "--controller", "pid"]


def _gain_file(tmp_path, doc):
    import json

    f = tmp_path / "rig_gains.json"
    f.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(f)


@pytest.mark.parametrize(
    ("doc", "text"),
    [
        ({"controller": "pid", "gains": {"kp": 25, "ki": 5, "kd": 0}}, "a loop-unit gain file"),
        ({"params": {"kpp": 2000}}, "params.kpp is not a parameter of a pid gain file (did you mean 'kp'?)"),
        ({"params": {"kp": -2000}}, "params.kp = -2000 must be >= 0"),
        ({"pid": {"ki": "fast"}}, "pid.ki = 'fast' is not a number"),
        ({"anpid": {"kp": 1.0}}, "has no 'pid' block (only anpid)"),
        ({}, "sets no parameter for pid"),
        ({"note": "only words"}, "sets no parameter for pid"),
        ("[1, 2]", "not a rig gain file: a JSON list"),
        ({"params": 5}, "params = 5 is not an object"),
        ("{oops", "not a rig gain file: not valid JSON"),
    ],
)  # fmt: skip
def test_rig_gain_files_are_checked_like_gain_files(tmp_path, capsys, doc, text):
    f = _gain_file(tmp_path, doc)
    code, _, err = _run([*RUN, "--gains", f, "--out", str(tmp_path / "runs")], capsys)
    assert code == 2 and f"--gains {f}: {text}" in _one_line_error(err)
    assert not (tmp_path / "runs").exists()


def test_the_shipped_rig_gain_files_are_read_with_their_values():
    from magcarrier.resources import data_dir
    from magcarrier.rig.run.session import RIG_GAINS, read_rig_gains, rig_controller

    paperlike = data_dir("gains") / "rig_paperlike.json"
    assert read_rig_gains(paperlike, "pid")["kp"] == 2000.0
    assert rig_controller("pid", paperlike).kp == 2000.0
    for kind in ("pid", "npid", "anpid"):
        assert read_rig_gains(data_dir("gains") / "rig.json", kind) == RIG_GAINS[kind]


@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--speed", "1e9"], "--speed = 1000000000.0 is out of range: must be in (0, 0.1) m/s"),
        (["--max-duration", "1e308"], "--max-duration = 1e+308 is out of range"),
        (["--lost-limit", "1e308"], "--lost-limit = 1e+308 is out of range"),
        (["--pixel-size", "1e-6"], "--pixel-size applies to the real rig's camera"),
        (["--seed", str(2**64)], "--seed must be an integer <= 9223372036854775807"),
        (["--controller", "mpc", "--gains", "g.json"], "the MPC takes no rig gain file"),
    ],
)
def test_rig_run_sizes_and_options_are_bounded_before_the_run(tmp_path, capsys, extra, text):
    try:
        code, _, err = _run([*RUN, *extra, "--out", str(tmp_path / "runs")], capsys)
    except SystemExit as e:  # a usage error
        code, err = e.code, capsys.readouterr().err
    assert code == 2 and text in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()


def test_options_of_the_simulated_rig_are_refused_for_the_real_one(capsys):
    base = ["rig", "run", "--port", "/dev/null", "--camera", "0", "--scene", "straight",
            "--speed", "5e-4"]  # fmt: skip
    for extra, flag in ((["--truth", "t.json"], "--truth"), (["--lockstep"], "--lockstep")):
        code, _, err = _run([*base, *extra], capsys)
        assert code == 2 and f"{flag} applies to the simulated rig (--sim) only" in err
    code, _, err = _run(["rig", "calibrate", "--dataset", "x", "--sim"], capsys)
    assert code == 2 and "give one of --dataset, --field or a rig" in err


def test_board_auto_falls_back_to_the_stand_in_with_one_notice(monkeypatch, capsys):
    import magcarrier.rig.boards.simulated_rig as simrig

    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setattr(simrig, "simavr_available", lambda: False)
    code, out, err = _run(["rig", "check", "--sim"], capsys)
    assert code == 0 and "standin board" in out
    assert [line for line in err.splitlines() if "stand-in board" in line] != []
    assert len([line for line in err.splitlines() if line.startswith("notice:")]) == 1
    code, _, err = _run(["rig", "check", "--sim", "--board", "standin"], capsys)
    assert code == 0 and "notice" not in err  # chosen, not a fallback


def test_simavr_is_not_available_without_its_sources_or_a_built_harness(monkeypatch, tmp_path):
    """What an installed wheel sees: the toolchain may be there, the rig/simavr tree is not."""
    import magcarrier.rig.boards.simboard as simboard
    from magcarrier.rig.boards.simulated_rig import simavr_available

    monkeypatch.setattr(simboard, "ROOT", tmp_path)
    monkeypatch.setattr(simboard, "HARNESS", tmp_path / "rig/simavr/build/magcarrier-simavr")
    monkeypatch.setattr(simboard, "FIRMWARE", tmp_path / "rig/firmware/build/magcarrier_rig.elf")
    assert not simavr_available()


def test_rig_files_that_cannot_be_read_are_one_line(tmp_path, capsys):
    folder = tmp_path / "d"
    folder.mkdir()
    cases = [
        (["--gains", str(tmp_path / "none.json")], "cannot read the rig gain file"),
        (["--gains", str(folder)], "is a folder, expected a rig gain file"),
        (["--calibration", str(folder)], "is a folder, expected a calibration JSON file"),
        (["--truth", str(tmp_path / "none.json")], "--truth " + str(tmp_path / "none.json")),
    ]
    (tmp_path / "cal.json").write_text('{"format": "x"}')
    cases.append((["--calibration", str(tmp_path / "cal.json")], "not a valid calibration file"))
    for extra, text in cases:
        code, _, err = _run([*RUN, *extra, "--out", str(tmp_path / "runs")], capsys)
        assert code == 2 and text in _one_line_error(err), err


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["--dataset", "x", "--field", "f.csv"], "not --dataset and --field"),
        (["--dataset", "x", "--truth", "t.json"], "--truth and --lockstep apply to a run on --sim"),
        (["--dataset", "x", "--pulse", "1e308"], "--pulse = 1e+308 is out of range"),
        (["--sim", "--pixel-size", "1e-6"], "--pixel-size applies to the real rig's camera"),
        (["--port", "/dev/null", "--camera", "0", "--lockstep"], "apply to the simulated rig"),
        (["--sim", "--truth", "{tmp}/none.json"], "--truth {tmp}/none.json"),
    ],
)
def test_calibrate_refuses_mixed_or_misplaced_options_before_recording(
    tmp_path, capsys, argv, text
):
    argv = [a.format(tmp=tmp_path) for a in argv]
    code, _, err = _run(["rig", "calibrate", *argv, "--out", str(tmp_path / "runs")], capsys)
    assert code == 2 and text.format(tmp=tmp_path) in _one_line_error(err)
    assert not (tmp_path / "runs").exists()
