"""Under pytest-xdist, each test process keeps OpenBLAS and numba to one thread
(``tests/conftest.py``'s ``ONE_THREAD_EACH``); a value the caller set is kept."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import os


def test_probe():
    import numba

    assert os.environ["PYTEST_XDIST_WORKER"]
    assert os.environ["NUMBA_NUM_THREADS"] == "1" and numba.get_num_threads() == 1
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"  # the caller's
"""


def test_workers_run_one_thread_each_unless_the_caller_said_otherwise(tmp_path):
    (tmp_path / "test_probe.py").write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS", "PYTEST_ADDOPTS")}
    env["OPENBLAS_NUM_THREADS"] = "3"
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest"]
    cmd += ["-n", "2", "--rootdir", str(tmp_path), str(tmp_path / "test_probe.py")]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 passed" in res.stdout
