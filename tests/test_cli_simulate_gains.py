"""``magcarrier simulate --json`` gains summary and ``--trace`` CSV."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.control.gains import GAINS_DIR, load_gains
from magcarrier.planning.scene import scene_path


def _run(capsys, *extra):
    argv = [
        "simulate",
        "--scene",
        str(scene_path("straight")),
        "--speed",
        "1e-3",
        "--settle",
        "0.5",
    ]
    code = main([*argv, *extra])
    return code, capsys.readouterr().out


def test_json_gains_and_trace_agree(capsys, tmp_path):
    gains_file = GAINS_DIR / "anpid_adapted_mit.json"
    trace = tmp_path / "run.csv"
    code, out = _run(capsys, "--controller", "anpid", "--gains", str(gains_file), "--json",
                     "--trace", str(trace))  # fmt: skip
    assert code in (0, 1)  # reached or not: the summary is printed either way
    d = json.loads(out)
    _, g = load_gains(gains_file)
    assert set(d["gains"]) == {"x", "y"}
    with trace.open() as fh:
        rows = list(csv.DictReader(fh))
    for axis in "xy":
        s = d["gains"][axis]
        # initial gains are the file's (loop units); non-adapted gains never move
        assert s["kp"]["initial"] == pytest.approx(g["kp"]) and s["ki"]["initial"] == pytest.approx(
            g["ki"]
        )
        assert s["kp"]["min"] == s["kp"]["max"] == pytest.approx(g["kp"])  # γ1 = 0
        assert s["ki"]["min"] <= s["ki"]["final"] <= s["ki"]["max"]
        col = np.array([float(r[f"ki_{axis}_loop"]) for r in rows])
        assert col[0] == pytest.approx(s["ki"]["initial"]) and col[-1] == pytest.approx(
            s["ki"]["final"]
        )
        assert col.min() == pytest.approx(s["ki"]["min"]) and col.max() == pytest.approx(
            s["ki"]["max"]
        )
        # applied gains include the Eq 24 τ terms (v > 0): above the linear ones
        assert s["kp_eff"]["min"] > s["kp"]["max"]
    assert {"t_s", "x_m", "y_ref_m", "i1_A", "i4_A", "kd_eff_y_loop"} <= set(rows[0])
    t = np.array([float(r["t_s"]) for r in rows])
    np.testing.assert_allclose(np.diff(t), 1 / 30, rtol=1e-6)


def test_pid_gains_are_constant(capsys):
    _, out = _run(capsys, "--controller", "pid", "--json")
    s = json.loads(out)["gains"]["x"]
    for name in ("kp", "ki", "kd"):
        assert s[name]["initial"] == s[name]["final"] == s[name]["min"] == s[name]["max"]
