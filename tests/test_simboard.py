"""SimBoard's error paths and pin-state decoding (no simulator needed)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from magcarrier.rig.boards.simboard import PinState, SimBoard, SimBoardError
from magcarrier.validation import ParameterError


def test_pin_state_decoding():
    # in_bits: coil 0 forward (in_a), coil 1 reverse (in_b), coil 2 both low, coil 3 both high
    st = PinState(0.5, (0, 255, 51, 128), 0b11_00_10_01)
    np.testing.assert_allclose(st.duties, [0, 1, 0.2, 128 / 255])
    assert st.directions == ("forward", "reverse", "brake", "brake")
    assert st.any_on
    assert not PinState(0.0, (0, 0, 0, 0), 0).any_on


def test_bad_parameters():
    with pytest.raises(ParameterError, match="speed"):
        SimBoard(speed=-1)
    with pytest.raises(ParameterError, match="start_timeout"):
        SimBoard(start_timeout=0)


def test_missing_binaries(tmp_path):
    board = SimBoard(build=False, harness=tmp_path / "nope", firmware=tmp_path / "nope.elf")
    with pytest.raises(SimBoardError, match="missing"):
        board.start()


def test_not_started():
    board = SimBoard(build=False)
    with pytest.raises(SimBoardError, match="not started"):
        _ = board.port
    with pytest.raises(SimBoardError, match="not started"):
        board.hang()
    assert not board.running
    board.close()  # closing a board that never started is harmless


def test_harness_that_exits_at_once(tmp_path):
    fake = tmp_path / "fake-harness"
    fake.write_text("#!/bin/sh\necho '@EXIT 0 crashed'\n")
    fake.chmod(0o755)
    elf = tmp_path / "fw.elf"
    elf.write_bytes(b"")
    with pytest.raises(SimBoardError, match="did not start"):
        SimBoard(build=False, harness=fake, firmware=elf, start_timeout=2.0).start()


def test_build_without_toolchain(monkeypatch):
    import magcarrier.rig.boards.simboard as sb

    monkeypatch.setattr(sb, "_have_toolchain", lambda: False)
    with pytest.raises(SimBoardError, match="toolchain missing"):
        SimBoard.build_all()


def test_build_failure_is_reported(monkeypatch):
    import subprocess

    import magcarrier.rig.boards.simboard as sb

    monkeypatch.setattr(sb, "_have_toolchain", lambda: True)
    monkeypatch.setattr(
        sb.subprocess,
        "run",
        lambda *a, **k: subprocess.CompletedProcess(a, 2, stdout="", stderr="harness.c: error"),
    )
    with pytest.raises(SimBoardError, match=r"harness\.c: error"):
        SimBoard.build_all()


def _fed(lines: bytes) -> tuple[SimBoard, int]:
    """A board whose harness output is a pipe fed here (no harness process): the pipe's
    write end is returned."""
    import os

    board = SimBoard(build=False)
    r, w = os.pipe()
    os.set_blocking(r, False)
    board._fd = r
    os.write(w, lines)
    return board, w


def test_wait_for_sees_a_transient_logged_before_it_looked():
    """Coils on at 1 ms, off again (a watchdog) at 201 ms, both logged before the waiter
    looks: from a mark taken before, the on state is found (the first matching one, not the
    latest); without a mark only the latest state at the call and later ones count."""
    import os

    board, w = _fed(b"@PINS 1000 0 0 0 0 55\n")
    try:
        mark = board.log_length()
        assert mark == 1
        os.write(w, b"@PINS 1000000 76 76 76 76 55\n@PINS 201000000 0 0 0 0 55\n")
        st = board.wait_for(lambda s: s.pwm == (76,) * 4, timeout=0.05, since=mark)
        assert st is not None and st.t == pytest.approx(1e-3)
        assert board.wait_for(lambda s: s.pwm == (76,) * 4, timeout=0.05) is None
        off = board.wait_for(lambda s: not s.any_on, timeout=0.05, since=mark)
        assert off is not None and off.t == pytest.approx(0.201)  # the first off from the mark
        # a change written while the waiter waits is seen too: the writer notifies the
        # condition as the reader thread would, and the waiter drains the pipe on waking
        mark = board.log_length()

        def write_later() -> None:
            os.write(w, b"@PINS 400000000 1 2 3 4 55\n")
            with board._cond:
                board._cond.notify_all()

        later = threading.Timer(0.02, write_later)
        later.start()
        st = board.wait_for(lambda s: s.pwm == (1, 2, 3, 4), timeout=5.0, since=mark)
        later.join()
        assert st is not None and st.t == pytest.approx(0.4)
        for bad in (-1, board.log_length() + 1, 1.5):
            with pytest.raises(ValueError, match="since"):
                board.wait_for(lambda s: True, since=bad)
    finally:
        os.close(w)
        os.close(board._fd)


def test_wait_for_on_an_empty_log_tests_the_idle_state():
    import os

    board, w = _fed(b"")
    try:
        idle = board.wait_for(lambda s: not s.any_on, timeout=0.05)
        assert idle is not None and idle.t == 0.0 and idle.pwm == (0, 0, 0, 0)
        os.write(w, b"@PINS 5000000 9 0 0 0 55\n")
        st = board.wait_for(lambda s: s.any_on, timeout=0.05)
        assert st is not None and st.pwm == (9, 0, 0, 0)
    finally:
        os.close(w)
        os.close(board._fd)
