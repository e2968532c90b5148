"""The simulated rig end to end: the host loop, the firmware (simavr, or the stand-in), plant, camera.

In CI (``CI=true``) the board is the real firmware in the AVR simulator; the
stand-in is refused there (see :func:`magcarrier.rig.boards.simulated_rig.open_board`).
Runs use a faster reference (300 µm/s instead of the paper's 35-58) to keep
the suite short; the paper's speeds are the shipped datasets.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from functools import cache

import numpy as np
import pytest

from magcarrier.physics.particle import Particle
from magcarrier.planning.scene import Scene
from magcarrier.rig.boards.calibration_trials import LOCKSTEP
from magcarrier.rig.boards.simulated_rig import SimRig, open_board, simavr_available
from magcarrier.rig.run.dataset import RUN_COLUMNS, Recorder, load
from magcarrier.rig.run.loop import LoopConfig
from magcarrier.rig.run.session import plan_reference, rig_controller

pytestmark = pytest.mark.e2e

SPEED = 300e-6  # m/s
STALL_PROOF = {k: v for k, v in LOCKSTEP.items() if k != "realtime"}
"""For tests of something else than the watchdog: a loaded machine can stall the lockstep
host past the firmware's 200 ms, which trips it and spoils a clean 'reached'."""
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


@cache
def _paper():
    scene = Scene.load("data/scenes/paper.toml")
    _, traj = plan_reference(scene, SPEED)
    return scene, traj


def _run(tmp_path, name, *, rig_kw=None, config=None, link=None, after=None):
    scene, traj = _paper()
    with SimRig(traj, **(rig_kw or {})) as rig:
        rec = Recorder(tmp_path, name, {"scene": scene.to_dict(), **rig.meta()})
        loop = rig.build_loop(
            traj,
            rig_controller("anpid"),
            recorder=rec,
            config=config or LoopConfig(timeout_after_end_s=5.0),
            link=link(rig) if link else None,
        )
        res = loop.run()
        extra = after(rig, res) if after else None
    return res, load(res.path), extra


def test_board_choice_follows_the_environment():
    board = open_board("auto")
    try:
        assert board.kind == ("simavr" if simavr_available() else "standin")
        if IN_CI:
            assert board.kind == "simavr"
    finally:
        board.close()


def test_paper_scene_reaches_the_goal_without_collision(tmp_path):
    scene, _ = _paper()
    res, ds, _ = _run(tmp_path, "e2e")
    # coils off unexpectedly is not a clean "reached"; on a loaded machine the
    # host can stall past the firmware's watchdog, and then the events must say so
    stalled = res.summary["latency_max_s"] > ds.meta["firmware_status_end"]["watchdog_timeout_s"]
    faults = (
        res.outcome == "reached_with_faults" and stalled and "watchdog_trip" in ds.meta["events"]
    )
    assert res.outcome == "reached" or faults, (res.error, res.summary)
    assert set(ds.columns) == {c.name for c in RUN_COLUMNS}
    assert ds.n_rows == res.frames and ds.complete
    truth = ds.xy("truth")
    assert not scene.collides(truth, scene.particle_radius)
    assert np.all(scene.clearance(truth) > scene.particle_radius)
    assert np.hypot(*(truth[-1] - scene.goal)) < 30e-6
    # detection accuracy against the simulated truth (rendered frames, real detector)
    det_err = np.hypot(*(ds.xy("det") - truth).T)
    assert np.nanpercentile(det_err, 99) < 5e-6
    assert ds.meta["board"]["kind"] in ("simavr", "standin")
    assert ds.meta["firmware_version"] == "1.0"
    assert ds.meta["coils_off"] == "host"
    assert ds["dropped_frames"][-1] == 0  # lockstep camera: nothing dropped
    # rig-like by default; the force-driven tracker takes every real detection
    sim = ds.meta["simulation"]
    assert sim["meniscus"] and sim["brownian"] and sim["latency_frames"] == 1
    assert 5.0 < sim["core_factor"] < 6.5
    a0, a1 = (Particle(**sim[k]).magnetic_coefficient for k in ("model_particle", "true_particle"))
    assert sim["true_to_model_force"] == pytest.approx(0.9**2 * a1 / a0, rel=1e-9)
    assert ds.meta["summary"]["tracker_rejected"] == 0


def _cutter(after_sets):
    """Link wrapper: after ``after_sets`` SETs it turns a coil on, then the port goes away."""

    class Cut:
        def __init__(self, rig):
            self.rig, self.inner, self.sets = rig, rig.link, 0

        def set_duties(self, duties):
            if self.sets == after_sets:
                self.inner.set_duties(np.maximum(duties, [0.2, 0, 0, 0]))
                self.rig.cut_at = time.monotonic()
                self.inner.close()  # the cable is pulled
            self.sets += 1
            return self.inner.set_duties(duties)

        def stop(self):
            return self.inner.stop()

    return Cut


def _wait_off(rig, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not np.any(rig.board.applied_duties()):
            return time.monotonic()
        time.sleep(0.005)
    return None


def test_link_cut_mid_run_aborts_rows_kept_firmware_switches_off(tmp_path):
    def after(rig, res):
        on_at_cut = rig.cut_at
        return on_at_cut, _wait_off(rig)

    res, ds, (cut_at, off_at) = _run(tmp_path, "cut", link=_cutter(40), after=after)
    assert res.outcome == "aborted" and "LinkError" in res.error
    assert ds.outcome == "aborted" and ds.n_rows == 40
    assert ds.meta["coils_off"] == "firmware watchdog"
    assert off_at is not None, "the firmware's watchdog did not switch the coils off"
    assert off_at - cut_at >= 0.1  # off by the 200 ms watchdog, not by a host STOP


def test_standin_pty_closed_mid_run(tmp_path):
    if IN_CI:
        pytest.skip("CI runs the real firmware only")

    class Cut:
        def __init__(self, rig):
            self.rig, self.inner, self.n = rig, rig.link, 0

        def set_duties(self, duties):
            self.n += 1
            if self.n == 30:
                self.rig.board.cut()  # the board's side of the pseudo-terminal closes
            return self.inner.set_duties(duties)

        def stop(self):
            return self.inner.stop()

    _res, ds, trips = _run(
        tmp_path,
        "ptycut",
        rig_kw={"board": "standin"},
        link=Cut,
        after=lambda rig, res: (_wait_off(rig), rig.board.watchdog_trips)[1],
    )
    assert ds.outcome == "aborted" and ds.n_rows == 29 and trips >= 1
    assert ds.meta["board"]["kind"] == "standin"


def test_dropped_frames_are_coasted(tmp_path):
    res, ds, _ = _run(tmp_path, "drop", rig_kw={"drop": lambda i: 60 <= i < 66, **STALL_PROOF})
    assert res.outcome == "reached"
    gap = np.flatnonzero(np.diff(ds["frame_index"]) > 1)
    assert gap.size == 1 and ds["frame_index"][gap[0] + 1] - ds["frame_index"][gap[0]] == 7
    assert ds["dropped_frames"][-1] == 6


def test_hidden_particle_is_coasted_then_reacquired(tmp_path):
    res, ds, _ = _run(tmp_path, "hide", rig_kw={"hide": lambda i: 60 <= i < 70, **STALL_PROOF})
    assert res.outcome == "reached"
    hidden = (ds["frame_index"] >= 60) & (ds["frame_index"] < 70)
    assert np.all(ds["found"][hidden] == 0) and np.all(ds["found"][~hidden][:100] == 1)
    err = np.hypot(*(ds.xy("est") - ds.xy("truth")).T)
    assert np.all(err[hidden] < 10e-6)  # the force-driven prediction stays on the particle
    assert np.all(np.isfinite(ds["est_x_m"][hidden]))


def test_particle_lost_too_long_switches_coils_off(tmp_path):
    res, ds, off = _run(
        tmp_path,
        "lost",
        rig_kw={"hide": lambda i: i >= 60},
        config=LoopConfig(lost_limit_s=0.5),
        after=lambda rig, res: _wait_off(rig, timeout=0.15),
    )
    assert res.outcome == "lost"
    assert off is not None  # host STOP: off well before the 200 ms watchdog
    last_seen = ds["t_s"][ds["found"] == 1][-1]
    assert ds["t_s"][-1] - last_seen == pytest.approx(0.5, abs=2 / 30 + 1e-9)
    assert np.all(ds["duty_px"][-1:] == 0) and ds.meta["coils_off"] == "host"


def test_recorder_killed_with_sigkill_leaves_a_readable_dataset(tmp_path):
    """``magcarrier rig run --sim`` killed with SIGKILL (with its simulator, one process group)."""
    cmd = [
        sys.executable, "-m", "magcarrier", "rig", "run", "--sim", "--lockstep", "--quiet",
        "--scene", "data/scenes/paper.toml", "--controller", "anpid", "--speed", "3e-4",
        "--out", str(tmp_path), "--name", "killed",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 60
        rows = 0
        while time.monotonic() < deadline and proc.poll() is None:
            runs = list(tmp_path.glob("*-killed/data.csv"))
            if runs:
                rows = runs[0].read_text().count("\n") - 1
                if rows >= 60:
                    break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    (folder,) = list(tmp_path.glob("*-killed"))
    ds = load(folder)
    assert ds.outcome == "running" and not ds.complete
    assert ds.n_rows >= rows >= 60
    assert set(ds.columns) == {c.name for c in RUN_COLUMNS}
    np.testing.assert_array_equal(ds["frame_index"], np.arange(ds.n_rows))


def _protocol_script(board):
    """The same command sequence against a board; what it answered."""
    from magcarrier.rig.link.link import FirmwareLink, NakError

    out = {}
    with FirmwareLink.open(board.port) as link:
        s0 = link.status()
        out["version"] = s0.version
        link.set_duties([1.0, 0.5, 0.0, 0.25])  # above the cap on channel 0
        s1 = link.status()
        out["clamped"] = tuple(np.round(s1.duties, 4))
        out["max_duty"] = round(s1.max_duty, 4)
        try:
            link.config(watchdog_timeout_s=0.001)
            out["config"] = "accepted"
        except NakError as err:
            out["config"] = err.error
        link.port.write(b"\x01\x02garbage\x00")
        time.sleep(0.05)
        link.ping()
        out["bad_frames"] = link.status().bad_frames - s1.bad_frames
        link.stop()
        out["after_stop"] = tuple(link.status().duties)
        link.set_duties([0.3, 0, 0, 0])
        time.sleep(0.5)  # host silent longer than the 200 ms watchdog
        s2 = link.status()
        out["watchdog"] = (tuple(s2.duties), s2.watchdog_trips, s2.flag("watchdog_tripped"))
    return out


def test_standin_answers_like_the_firmware():
    from magcarrier.rig.boards.standin import StandInBoard

    with StandInBoard() as stand_in:
        got = _protocol_script(stand_in)
    assert got["clamped"] == (0.8, 0.5, 0.0, 0.25) and got["config"] == "range"
    assert got["bad_frames"] == 1 and got["after_stop"] == (0.0,) * 4
    assert got["watchdog"] == ((0.0,) * 4, 1, True)
    if simavr_available():
        board = open_board("simavr")
        try:
            assert _protocol_script(board) == got
        finally:
            board.close()
