"""The kernel's machine code rounds the same whether this process compiled it or loaded
it from numba's on-disk cache, so runs split over processes (dask workers, a resumed
sweep) agree bit for bit with one serial run even on a checkout with no cache yet."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

_RUN = """
import sys, tempfile
import numpy as np
from magcarrier.control import kernel
from magcarrier.sweep import run_sweep, spec_from_mapping
spec = spec_from_mapping({
    "sweep": {"name": "cache", "model": "paper", "design": "one_at_a_time", "seeds": 2,
              "settle_time": 0.5, "chunk_size": 4},
    "scenes": {"names": ["straight"]},
    "speeds": {"values": [1e-3]},
    "controllers": [
        {"name": "pid", "kind": "pid", "gains": "pid_tuned.json"},
        {"name": "anpid", "kind": "anpid", "gains": "anpid_tuned.json"},
    ],
    "disturbances": {"meniscus_strength": [1.0, 0.0], "noise_std": [1e-6, 4e-6]},
})
res = run_sweep(spec, tempfile.mkdtemp(), scheduler="serial", progress=False)
np.save(sys.argv[1], res.table.select_dtypes("number").to_numpy(dtype=float))
print(kernel.machine_code_cached())
"""


@pytest.mark.slow
def test_compiled_and_cache_loaded_kernels_give_identical_runs(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    cached = []
    for name in ("compiled", "loaded"):
        out = subprocess.run(
            [sys.executable, "-c", _RUN, str(tmp_path / f"{name}.npy")],
            env=env, capture_output=True, text=True, timeout=600, check=True,
        )  # fmt: skip
        cached.append(out.stdout.strip())
    # the first process found no cache and compiled; the second loaded what it wrote
    assert cached == ["True", "True"]
    compiled = np.load(tmp_path / "compiled.npy")
    loaded = np.load(tmp_path / "loaded.npy")
    assert compiled.shape == loaded.shape and compiled.size > 0
    np.testing.assert_array_equal(compiled, loaded)
