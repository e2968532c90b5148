"""Fault cases with real processes: the host frozen (SIGSTOP/SIGCONT) during
``magcarrier rig run --sim``, the AVR simulator killed under it, and the real-rig path
(a simavr pty plus a folder of frames) recording every frame."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from magcarrier.rig.boards.simulated_rig import open_board, simavr_available
from magcarrier.rig.run.dataset import load

ROOT = Path(__file__).resolve().parents[1]
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
pytestmark = pytest.mark.skipif(
    not simavr_available() and not IN_CI, reason="needs simavr and the firmware (make firmware)"
)


def _rig_run(tmp_path, name, *extra):
    cmd = [
        sys.executable, "-m", "magcarrier", "rig", "run", "--quiet", "--scene", "straight",
        "--speed", "5e-4", "--out", str(tmp_path), "--name", name, *extra,
    ]  # fmt: skip
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_rows(proc, tmp_path, name, rows, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        for f in tmp_path.glob(f"*-{name}/data.csv"):
            if f.read_text().count("\n") - 1 >= rows:
                return
        time.sleep(0.05)
    raise AssertionError(f"{rows} rows not written (exit {proc.poll()})")


def _finish(proc, timeout=180.0):
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    return proc.returncode, out, err


@pytest.mark.e2e
def test_host_frozen_mid_run_is_on_record_and_not_a_clean_reached(tmp_path):
    proc = _rig_run(tmp_path, "frozen", "--sim", "--board", "simavr", "--lockstep")
    try:
        _wait_rows(proc, tmp_path, "frozen", 30)
        os.kill(proc.pid, signal.SIGSTOP)  # the host only: the simulator keeps running
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGCONT)
    finally:
        code, _, err = _finish(proc)
    (folder,) = tmp_path.glob("*-frozen")
    ds = load(folder)
    counts = ds.event_counts()
    assert counts.get("watchdog_trip", 0) >= 1, (counts, err)
    assert counts.get("host_stall", 0) >= 1
    assert ds.meta["summary"]["events"] == ds.meta["events"] == counts
    assert ds.meta["summary"]["status_polls"] >= 2
    trip = next(e for e in ds.events if e["kind"] == "watchdog_trip")
    assert 0 <= trip["t_s"] <= ds["t_s"][-1] and "switched the coils off" in trip["detail"]
    assert ds.outcome != "reached" and ds.state == "complete"
    if ds.outcome == "reached_with_faults":
        assert code == 4 and "coils went off unexpectedly" in err
    else:
        assert code == 3


@pytest.mark.e2e
def test_simulator_killed_mid_run_aborts_with_the_link_events(tmp_path):
    proc = _rig_run(tmp_path, "nosim", "--sim", "--board", "simavr", "--lockstep")
    try:
        _wait_rows(proc, tmp_path, "nosim", 30)
        children = subprocess.run(
            ["pgrep", "-P", str(proc.pid)], capture_output=True, text=True, check=False
        ).stdout.split()
        assert children, "no simulator process under the host"
        for pid in children:
            os.kill(int(pid), signal.SIGKILL)
    finally:
        code, _, err = _finish(proc)
    (folder,) = tmp_path.glob("*-nosim")
    ds = load(folder)
    assert code == 1 and "run aborted" in err
    assert ds.outcome == "aborted" and ds.state == "interrupted"
    assert ds.meta["coils_off"] == "firmware watchdog"
    counts = ds.event_counts()
    assert counts.get("timeout", 0) + counts.get("link_error", 0) >= 1, counts


@pytest.mark.e2e
def test_real_rig_path_records_the_first_frame_and_says_the_pixel_size_is_a_default(tmp_path):
    from magcarrier.vision.render import render_frame

    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(40):
        img, _ = render_frame(np.array([-1.5e-3, 0.0]), frame=k)
        cv2.imwrite(str(frames / f"{k:04d}.png"), img)
    board = open_board("simavr")
    try:
        proc = _rig_run(tmp_path, "hw", "--port", board.port, "--camera", str(frames))
        code, _, err = _finish(proc)
    finally:
        board.close()
    (folder,) = tmp_path.glob("*-hw")
    ds = load(folder)
    # the frame the calibration used is the run's first row: indices 0, 1, 2 … (the run
    # may end before the 40th frame: the static particle falls behind the reference)
    assert ds.n_rows >= 10, err
    np.testing.assert_array_equal(ds["frame_index"], np.arange(ds.n_rows))
    assert ds.n_rows == 40 or ds.outcome != "camera_ended"
    assert ds.meta["pixel_size_source"].startswith("default")
    assert "warning: no --pixel-size given" in err
    assert code == 3 and ds.outcome in ("camera_ended", "diverged", "lost")
