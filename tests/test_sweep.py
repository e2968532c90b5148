"""Sweeps: spec validation, chunking, serial == dask bit for bit, resume, kill and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from magcarrier.sweep import SweepError, load_spec, run_sweep, spec_from_mapping, summarize
from magcarrier.sweep.runner import chunks, data_dictionary
from magcarrier.sweep.summary import mean_ci, wilson
from magcarrier.validation import ParameterError

SPEC = {
    "sweep": {"name": "t", "model": "paper", "design": "one_at_a_time", "seeds": 3,
              "settle_time": 0.5, "chunk_size": 2},
    "scenes": {"names": ["straight"]},
    "speeds": {"values": [1e-3, 2e-3]},
    "controllers": [
        {"name": "pid", "kind": "pid", "gains": "pid_tuned.json"},
        {"name": "anpid", "kind": "anpid", "gains": "anpid_tuned.json"},
    ],
    "disturbances": {"meniscus_strength": [1.0, 0.0], "noise_std": [1e-6, 4e-6]},
}  # fmt: skip

SPEC_TOML = """
[sweep]
name = "kill"
model = "paper"
seeds = 6
settle_time = 1.0
chunk_size = 3
[scenes]
names = ["straight"]
[speeds]
values = [5e-4, 1e-3]
[[controllers]]
name = "pid"
kind = "pid"
gains = "pid_tuned.json"
[disturbances]
meniscus_strength = [1.0, 0.0, 2.0]
noise_std = [1e-6, 3e-6]
"""


def test_spec_expands_to_consecutive_runs_in_bounded_chunks():
    spec = spec_from_mapping(SPEC)
    # one at a time: nominal + 1 meniscus + 1 noise value = 3 combos, x 2 controllers
    assert len(spec.cells()) == 6
    assert spec.n_runs == 6 * 1 * 2 * 3
    cs = chunks(spec)
    assert all(1 <= len(c.items) <= 2 for c in cs)
    runs = np.concatenate([np.arange(c.first_run, c.first_run + len(c.items)) for c in cs])
    np.testing.assert_array_equal(runs, np.arange(spec.n_runs))
    grid = spec_from_mapping({**SPEC, "sweep": {**SPEC["sweep"], "design": "grid"}})
    assert len(grid.cells()) == 2 * 2 * 2
    assert grid.fingerprint != spec.fingerprint
    assert spec_from_mapping(SPEC).fingerprint == spec.fingerprint


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"extra": {}}, "spec table"),
        ({"disturbances": {"wind": [1.0]}}, "disturbances"),
        ({"disturbances": {"latency_frames": [1.5]}}, "latency_frames"),
        ({"speeds": {"values": [0.5]}}, "speeds.values"),
        ({"speeds": {"values": []}}, "speeds.values"),
        ({"controllers": []}, "controllers"),
        ({"controllers": [{"name": "a", "kind": "lqr"}]}, "kind"),
        ({"controllers": [{"name": "a", "kind": "pid"}, {"name": "a", "kind": "pid"}]}, "name"),
        ({"sweep": {"seeds": 0}}, "sweep.seeds"),
        ({"sweep": {"design": "latin"}}, "sweep.design"),
        ({"sweep": {"metrics": ["speed"]}}, "sweep.metrics"),
        ({"scenes": {"names": []}}, "scenes"),
    ],
)
def test_invalid_specs_name_the_entry(change, name):
    with pytest.raises(ParameterError, match=name):
        spec_from_mapping({**SPEC, **change})


def test_unreadable_spec_files_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match=r"missing\.toml"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\n")
    with pytest.raises(ParameterError, match=r"bad\.toml"):
        load_spec(bad)


def test_wilson_and_t_intervals_against_closed_forms():
    lo, hi = wilson(0, 20)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.16113, abs=1e-4)
    lo, hi = wilson(10, 20)
    # published value for 10/20 (e.g. Newcombe 1998, method 3): 0.2993 to 0.7007
    assert lo == pytest.approx(0.2993, abs=1e-4) and hi == pytest.approx(0.7007, abs=1e-4)
    m, lo, hi = mean_ci(np.array([1.0, 2.0, 3.0]))
    # t(0.975, 2) = 4.302653, s = 1
    assert m == 2.0 and hi - m == pytest.approx(4.302653 / np.sqrt(3), rel=1e-6)


def test_serial_run_resume_after_a_crash_and_refusal_of_a_changed_spec(tmp_path):
    spec = spec_from_mapping(SPEC)
    whole = run_sweep(spec, tmp_path / "whole", scheduler="serial", progress=False)
    table = whole.table
    assert len(table) == spec.n_runs and list(table["run"]) == list(range(spec.n_runs))
    assert set(data_dictionary(spec)) == set(table.columns)
    assert (tmp_path / "whole" / "runs.dictionary.json").is_file()
    assert (tmp_path / "whole" / "summary.csv").is_file()
    # a crash after 3 chunks: the rerun computes only the missing ones, same table
    done = []

    def crash(i):
        done.append(i)
        if len(done) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "part", scheduler="serial", progress=False, on_chunk=crash)
    again = run_sweep(spec, tmp_path / "part", scheduler="serial", progress=False)
    assert again.reused_chunks == 3 and again.computed_chunks == len(chunks(spec)) - 3
    pd.testing.assert_frame_equal(again.table, table, check_exact=True)
    # a changed spec is refused, naming what changed
    other = spec_from_mapping({**SPEC, "sweep": {**SPEC["sweep"], "seeds": 4}})
    with pytest.raises(SweepError, match="seeds"):
        run_sweep(other, tmp_path / "part", scheduler="serial", progress=False)
    # the summary: one row per controller x varied axis value, rates in [0, 1]
    s = summarize(table, spec)
    assert set(s["axis"]) == {"speed_m_s", "meniscus_strength", "noise_std"}
    assert ((s["success_lo"] <= s["success_rate"]) & (s["success_rate"] <= s["success_hi"])).all()
    # common random numbers: the same replicate has the same seed in every cell
    assert table.groupby("replicate")["seed"].nunique().max() == 1


@pytest.mark.slow
def test_dask_local_cluster_equals_the_serial_run_bit_for_bit(tmp_path):
    spec = spec_from_mapping(SPEC)
    serial = run_sweep(spec, tmp_path / "serial", scheduler="serial", progress=False)
    dask = run_sweep(spec, tmp_path / "dask", n_workers=2, progress=False)
    pd.testing.assert_frame_equal(dask.table, serial.table, check_exact=True)


def _cli(args, **kw):
    code = "import sys; from magcarrier.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, "sweep", *args], **kw)


@pytest.mark.slow
def test_sigkill_of_the_client_then_resume_gives_the_uninterrupted_table(tmp_path):
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(SPEC_TOML)
    n_chunks = len(chunks(load_spec(spec_file)))
    ref = run_sweep(load_spec(spec_file), tmp_path / "ref", scheduler="serial", progress=False)
    out = tmp_path / "killed"
    proc = _cli([str(spec_file), "--out", str(out), "--scheduler", "serial", "--quiet",
                 "--no-figures"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        files = list((out / "chunks").glob("chunk-*.parquet")) if out.exists() else []
        if len(files) >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    have = len(list((out / "chunks").glob("chunk-*.parquet")))
    assert 2 <= have < n_chunks
    # rerun with the same spec: only the missing chunks, the same table
    proc = _cli([str(spec_file), "--out", str(out), "--scheduler", "serial", "--quiet"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert f"{n_chunks - have} chunks computed, {have} reused" in stdout
    pd.testing.assert_frame_equal(
        pd.read_parquet(out / "runs.parquet"), ref.table, check_exact=True
    )
    assert (out / "robustness_success.png").is_file()
    # a changed spec in the same folder: refused with exit code 2 and a clear message
    spec_file.write_text(SPEC_TOML.replace("seeds = 6", "seeds = 5"))
    proc = _cli([str(spec_file), "--out", str(out), "--quiet"], stderr=subprocess.PIPE, text=True)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2 and "different spec" in stderr and "seeds" in stderr


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    from magcarrier.cli import main

    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "none.toml" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("")
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["sweep", "x.toml", "--out", str(tmp_path), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_cli_runs_the_quick_spec_and_writes_table_dictionary_summary_figures(tmp_path, capsys):
    from magcarrier.cli import main
    from magcarrier.experiments.robustness import find_spec

    out = tmp_path / "quick"
    assert main(["sweep", str(find_spec("quick")), "--out", str(out), "--scheduler", "serial",
                 "--quiet"]) == 0  # fmt: skip
    assert "chunks computed, 0 reused" in capsys.readouterr().out
    for name in ("runs.parquet", "runs.dictionary.json", "summary.csv", "manifest.json",
                 "robustness_success.png", "robustness_error.png"):  # fmt: skip
        assert (out / name).is_file(), name
    table = pd.read_parquet(out / "runs.parquet")
    assert len(table) == load_spec(find_spec("quick")).n_runs


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_nothing(tmp_path):
    """SIGKILL of a dask worker process after the first chunk: its tasks are rerun
    elsewhere and the table equals the serial run."""
    from dask.distributed import Client, LocalCluster

    spec = spec_from_mapping(SPEC)
    serial = run_sweep(spec, tmp_path / "serial", scheduler="serial", progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one(_index):
            if not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])

        res = run_sweep(
            spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False,
            on_chunk=kill_one,
        )  # fmt: skip
    assert killed and res.computed_chunks == len(chunks(spec))
    pd.testing.assert_frame_equal(res.table, serial.table, check_exact=True)


def test_mpc_runs_in_a_sweep_without_a_gain_file(tmp_path):
    """Issue 16: the sweep takes ``kind = "mpc"`` (its documented defaults, no gain file);
    every MPC run of the straight scene reaches the goal."""
    spec = spec_from_mapping(
        {
            **SPEC,
            "speeds": {"values": [1e-3]},
            "disturbances": {"noise_std": [1e-6]},
            "controllers": [{"name": "mpc", "kind": "mpc"}],
        }
    )
    res = run_sweep(spec, tmp_path / "mpc", scheduler="serial", progress=False)
    assert set(res.table["controller"]) == {"mpc"}
    assert len(res.table) == spec.n_runs and res.table["reached"].all()
    with pytest.raises(ParameterError, match="kind"):
        spec_from_mapping({**SPEC, "controllers": [{"name": "x", "kind": "lqr"}]})
