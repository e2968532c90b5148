"""SimBoard's error paths and pin-state decoding (no simulator needed)."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.rig.simboard import PinState, SimBoard, SimBoardError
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
    import magcarrier.rig.simboard as sb

    monkeypatch.setattr(sb, "_have_toolchain", lambda: False)
    with pytest.raises(SimBoardError, match="toolchain missing"):
        SimBoard.build_all()


def test_build_failure_is_reported(monkeypatch):
    import subprocess

    import magcarrier.rig.simboard as sb

    monkeypatch.setattr(sb, "_have_toolchain", lambda: True)
    monkeypatch.setattr(
        sb.subprocess,
        "run",
        lambda *a, **k: subprocess.CompletedProcess(a, 2, stdout="", stderr="harness.c: error"),
    )
    with pytest.raises(SimBoardError, match=r"harness\.c: error"):
        SimBoard.build_all()
