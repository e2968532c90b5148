"""``magcarrier rig``: arguments, device errors (one line, non-zero exit, coils off), replay."""

from __future__ import annotations

import fcntl
import os
import time

import cv2
import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.rig.dataset import load
from magcarrier.rig.simulated_rig import open_board
from magcarrier.rig.standin import StandInBoard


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
    from magcarrier.rig.link import FirmwareLink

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
    import magcarrier.rig.simulated_rig as simrig

    monkeypatch.setattr(simrig, "simavr_available", lambda: False)
    code, _, err = _run(["rig", "check", "--sim", "--board", "simavr"], capsys)
    assert code != 0 and "not available" in _one_line_error(err)
    monkeypatch.setenv("CI", "true")
    code, _, err = _run(["rig", "check", "--sim"], capsys)  # CI refuses the stand-in
    assert code != 0 and "not available" in _one_line_error(err)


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
    assert sim["mismatch"] == {"core_factor": -0.1, "susceptibility": -0.1, "diameter": 0.0}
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
    from magcarrier.cli.rig import _sim_options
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
