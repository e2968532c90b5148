"""Under pytest-xdist, each test process keeps OpenBLAS and numba to its share of the cores
(``tests/conftest.py``'s ``pytest_configure``: one thread each with ``-n 2`` on two cores);
a value the caller set is kept."""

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

    from magcarrier.cores import threads_each

    share = threads_each(2)  # two workers on this machine's cores
    assert os.environ["PYTEST_XDIST_WORKER"]
    assert os.environ["NUMBA_NUM_THREADS"] == str(share) and numba.get_num_threads() == share
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"  # the caller's
"""


def test_workers_run_their_share_of_the_cores_unless_the_caller_said_otherwise(tmp_path):
    (tmp_path / "test_probe.py").write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS", "PYTEST_ADDOPTS")}
    env["OPENBLAS_NUM_THREADS"] = "3"
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest"]
    cmd += ["-n", "2", "--rootdir", str(tmp_path), str(tmp_path / "test_probe.py")]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 passed" in res.stdout
