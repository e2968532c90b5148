"""Sweeps: spec validation, chunking, serial == dask bit for bit, resume, kill and resume."""

from __future__ import annotations

import os
import re
import shutil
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


@pytest.fixture(scope="module")
def serial_table(tmp_path_factory) -> pd.DataFrame:
    """The serial run of :data:`SPEC`: what every dask run of it must equal bit for bit."""
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(spec_from_mapping(SPEC), out, scheduler="serial", progress=False).table


@pytest.fixture(scope="module")
def process_cluster():
    """A local cluster of two worker processes of one thread each, as ``dask_client`` starts
    for ``magcarrier sweep`` (its arguments are checked by
    :func:`test_the_local_cluster_is_of_processes_of_one_thread_and_is_closed`),
    shared by the tests that run on one: each start costs about 5 CPU-s."""
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster


@pytest.mark.slow
def test_dask_local_cluster_equals_the_serial_run_bit_for_bit(
    tmp_path, serial_table, process_cluster
):
    spec = spec_from_mapping(SPEC)
    dask = run_sweep(
        spec, tmp_path / "dask", scheduler=process_cluster.scheduler_address, progress=False
    )
    pd.testing.assert_frame_equal(dask.table, serial_table, check_exact=True)


def test_the_local_cluster_is_of_processes_of_one_thread_and_is_closed(monkeypatch):
    """``dask_client(None, n)`` starts a local cluster of ``n`` single-threaded worker
    processes (the module's contract; the tests above run on such a cluster) and closes the
    client and the cluster on the way out, after an error too; with an address it connects
    and starts no cluster."""
    import dask.distributed

    from magcarrier.sweep.cluster import dask_client

    made = []

    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs, self.closed = args, kwargs, False
            made.append(self)

        def close(self):
            self.closed = True

    monkeypatch.setattr(dask.distributed, "LocalCluster", Recorder)
    monkeypatch.setattr(dask.distributed, "Client", Recorder)
    with pytest.raises(RuntimeError, match="inside"):
        with dask_client(None, 2) as client:
            raise RuntimeError("inside")
    cluster, client = made
    assert cluster.kwargs == {
        "n_workers": 2, "threads_per_worker": 1, "processes": True, "dashboard_address": None
    }  # fmt: skip
    assert client.args == (cluster,) and client.closed and cluster.closed
    made.clear()
    with dask_client("tcp://127.0.0.1:8786") as client:
        pass
    assert [m.args for m in made] == [("tcp://127.0.0.1:8786",)] and client.closed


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


@pytest.mark.slow
def test_cli_runs_the_quick_spec_and_writes_table_dictionary_summary_figures(tmp_path, capsys):
    from magcarrier.cli import main
    from magcarrier.sweep.spec import find_spec

    out = tmp_path / "quick"
    assert (
        main(["sweep", "quick", "--out", str(out), "--scheduler", "serial", "--quiet"]) == 0
    )  # fmt: skip  (a shipped spec, by name)
    assert "chunks computed, 0 reused" in capsys.readouterr().out
    for name in ("runs.parquet", "runs.dictionary.json", "summary.csv", "manifest.json",
                 "robustness_success.png", "robustness_error.png"):  # fmt: skip
        assert (out / name).is_file(), name
    table = pd.read_parquet(out / "runs.parquet")
    assert len(table) == load_spec(find_spec("quick")).n_runs


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_nothing(tmp_path, serial_table, process_cluster):
    """SIGKILL of a dask worker process after the first chunk: its tasks are rerun
    elsewhere and the table equals the serial run. (The cluster's nanny then starts a new
    worker in its place.)"""
    from dask.distributed import Client

    spec = spec_from_mapping(SPEC)
    with Client(process_cluster) as client:
        client.wait_for_workers(2, timeout=120)
        pids = list(client.run(os.getpid).values())
    killed = []

    def kill_one(_index):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    res = run_sweep(
        spec, tmp_path / "dask", scheduler=process_cluster.scheduler_address, progress=False,
        on_chunk=kill_one,
    )  # fmt: skip
    assert killed and res.computed_chunks == len(chunks(spec))
    pd.testing.assert_frame_equal(res.table, serial_table, check_exact=True)


def test_mpc_runs_in_a_sweep_without_a_gain_file(tmp_path):
    """The sweep takes ``kind = "mpc"`` (its documented defaults, no gain file);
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
    # the run table's dictionary says what the MPC knows that the PID family does not
    assert "given each run's latency_frames" in data_dictionary(spec)["controller"]
    assert "latency" not in data_dictionary(spec_from_mapping(SPEC))["controller"]
    with pytest.raises(ParameterError, match="kind"):
        spec_from_mapping({**SPEC, "controllers": [{"name": "x", "kind": "lqr"}]})


def test_a_viscosity_axis_changes_the_drag_alone(tmp_path):
    """``viscosity_mismatch`` = 1: the fluid twice as viscous as the model's, so the PID's
    currents move the particle at half the speed it expects and it tracks worse; the
    column holds the axis' value of each run."""
    spec = spec_from_mapping({**SPEC, "speeds": {"values": [1e-3]},
                              "controllers": SPEC["controllers"][:1],
                              "disturbances": {"viscosity_mismatch": [0.0, 1.0], "noise_std": [1e-6]}})  # fmt: skip
    table = run_sweep(spec, tmp_path / "eta", scheduler="serial", progress=False).table
    assert sorted(set(table["viscosity_mismatch"])) == [0.0, 1.0]
    by = table.groupby("viscosity_mismatch")["ise_x_mm2s"].mean()
    assert by[1.0] > 1.5 * by[0.0]
    # Re = 2ρvr/η: tracking the same reference at about the same speed, half the Re
    re = table.groupby("viscosity_mismatch")["reynolds_max"].mean()
    assert 0.3 * re[0.0] < re[1.0] < 0.75 * re[0.0] and re[0.0] < 1.0
    assert "viscosity_mismatch" in data_dictionary(spec)
    with pytest.raises(ParameterError, match=r"disturbances\.viscosity_mismatch"):
        spec_from_mapping({**SPEC, "disturbances": {"viscosity_mismatch": [-1.0]}})


def test_the_recorded_reynolds_column_leaves_older_sweeps_resumable(tmp_path):
    """``reynolds_max`` is in every run table but not in the spec: a sweep whose chunks
    were written before it (here: a chunk with the column dropped, its fingerprint kept)
    resumes from them, and only the rows that record it are counted."""
    import pyarrow.parquet as pq

    from magcarrier.sweep.runner import _chunk_path
    from magcarrier.sweep.spec import METRICS, RECORDED
    from magcarrier.sweep.summary import stokes_range

    spec = spec_from_mapping({**SPEC, "speeds": {"values": [1e-3]},
                              "controllers": SPEC["controllers"][:1],
                              "disturbances": {"noise_std": [1e-6]}})  # fmt: skip
    assert "reynolds_max" in RECORDED and "reynolds_max" not in METRICS
    assert "reynolds_max" not in spec.to_dict()["metrics"]
    first = run_sweep(spec, tmp_path / "s", scheduler="serial", progress=False)
    assert first.table["reynolds_max"].between(0, 1).all()
    path = _chunk_path(tmp_path / "s", 0)
    old = pq.read_table(path)
    pq.write_table(old.drop(["reynolds_max"]).replace_schema_metadata(old.schema.metadata), path)
    again = run_sweep(spec, tmp_path / "s", scheduler="serial", progress=False)
    assert again.computed_chunks == 0 and again.reused_chunks == len(chunks(spec))
    n0 = old.num_rows
    assert again.table["reynolds_max"].isna().sum() == n0
    assert stokes_range(again.table).runs == len(again.table) - n0


# -- bounds, types and inputs, checked before any chunk ----------------------------------


@pytest.mark.parametrize(
    ("change", "text"),
    [
        ({"sweep": {**SPEC["sweep"], "seeds": 100_000_000}}, "sweep.seeds = 100000000"),
        ({"sweep": {**SPEC["sweep"], "seeds": [3, 4]}}, "not a list"),
        ({"sweep": {**SPEC["sweep"], "base_seed": 2**63 - 2}}, "sweep.base_seed"),
        ({"sweep": {**SPEC["sweep"], "settle_time": 1e308}}, "sweep.settle_time"),
        ({"sweep": {**SPEC["sweep"], "metrics": "reached"}}, "sweep.metrics"),
        ({"sweep": 5}, "sweep = 5"),
        ({"controllers": {"name": "p"}}, "controllers"),
        ({"controllers": [{"name": "m", "kind": "mpc", "gains": "pid_tuned.json"}]}, "MPC"),
        ({"disturbances": {"fps": [1e308]}}, "disturbances.fps"),
        ({"disturbances": {"latency_frames": [11]}}, "disturbances.latency_frames"),
        ({"disturbances": {"brownian": [2]}}, "disturbances.brownian"),
        ({"disturbances": {"noise_std": [float("inf")]}}, "disturbances.noise_std"),
        ({"scenes": {"names": ["straight"], "random": {"count": 2, "sed": 1}}}, "scenes.random"),
        ({"sweep": {**SPEC["sweep"], "name": 5}}, "sweep.name = 5"),
        ({"sweep": {**SPEC["sweep"], "chunk_size": 0.5}}, "sweep.chunk_size = 0.5"),
        # 10^9 cells on a grid: refused from the counts, without expanding them
        ({"sweep": {**SPEC["sweep"], "design": "grid"},
          "disturbances": {a: [0.0 + k * 1e-7 for k in range(20)]
                           for a in ("noise_std", "meniscus_strength", "core_factor_mismatch",
                                     "susceptibility_mismatch", "diameter_mismatch")}},
         "number of runs"),
    ],
)  # fmt: skip
def test_specs_out_of_bounds_or_of_the_wrong_type_are_refused_at_once(change, text):
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=re.escape(text)):
        spec_from_mapping({**SPEC, **change})
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    ("controllers", "scenes", "speeds", "text"),
    [
        ([{"name": "pid", "kind": "pid", "gains": "{bad}"}], ["straight"], [1e-3], "gains.kpp"),
        ([{"name": "pid", "kind": "pid", "gains": "none.json"}], ["straight"], [1e-3], "not found"),
        ([{"name": "pid", "kind": "pid"}], ["nowhere"], [1e-3], "scene 'nowhere'"),
        ([{"name": "pid", "kind": "pid"}], ["straight"], [1e-9], "max_duration_s"),
    ],
)
def test_the_files_a_spec_names_and_its_run_sizes_are_checked_before_the_first_chunk(
    tmp_path, controllers, scenes, speeds, text
):
    bad = tmp_path / "bad.json"
    bad.write_text('{"controller": "pid", "gains": {"kpp": 25, "ki": 1, "kd": 0}}')
    for c in controllers:
        c["gains"] = c.get("gains", "pid_tuned.json").format(bad=bad)
    spec = spec_from_mapping(
        {
            **SPEC,
            "controllers": controllers,
            "scenes": {"names": scenes},
            "speeds": {"values": speeds},
        }
    )
    with pytest.raises(SweepError, match=re.escape(text)):
        run_sweep(spec, tmp_path / "out", scheduler="serial", progress=False)
    assert not (tmp_path / "out").exists()


TINY = {
    **SPEC,
    "speeds": {"values": [2e-3]},
    "disturbances": {},
    "controllers": SPEC["controllers"][:1],
}


def test_a_changed_spec_is_refused_naming_only_what_differs(tmp_path):
    spec = spec_from_mapping(TINY)
    run_sweep(spec, tmp_path / "o", scheduler="serial", progress=False)
    other = spec_from_mapping({**TINY, "sweep": {**TINY["sweep"], "base_seed": 7}})
    with pytest.raises(SweepError, match=r"\(changed: base_seed\);"):
        run_sweep(other, tmp_path / "o", scheduler="serial", progress=False)
    noisier = spec_from_mapping({**TINY, "disturbances": {"noise_std": [2e-6]}})
    with pytest.raises(SweepError, match=r"\(changed: axes\.noise_std\);"):
        run_sweep(noisier, tmp_path / "o", scheduler="serial", progress=False)


def test_a_chunk_from_another_sweep_is_refused(tmp_path):
    """A chunk copied in from another sweep (another fingerprint, or an index beyond the
    sweep's chunks) is refused; one written before chunks carried the fingerprint is
    judged by its run ids."""
    import pyarrow.parquet as pq

    spec = spec_from_mapping(TINY)  # 3 seeds, chunks of 2: 2 chunks of the one cell
    other = spec_from_mapping({**TINY, "sweep": {**TINY["sweep"], "seeds": 2}})
    a, b = tmp_path / "a", tmp_path / "b"
    ref = run_sweep(spec, a, scheduler="serial", progress=False)
    run_sweep(other, b, scheduler="serial", progress=False)
    chunk0 = a / "chunks" / "chunk-000000.parquet"
    assert (
        pq.read_schema(chunk0).metadata[b"magcarrier.sweep.fingerprint"]
        == spec.fingerprint.encode()
    )
    shutil.copy(b / "chunks" / "chunk-000000.parquet", chunk0)
    with pytest.raises(SweepError, match=r"chunk-000000\.parquet is not a chunk of this sweep"):
        run_sweep(spec, a, scheduler="serial", progress=False)
    chunk0.unlink()
    extra = a / "chunks" / "chunk-000007.parquet"
    shutil.copy(a / "chunks" / "chunk-000001.parquet", extra)
    with pytest.raises(SweepError, match="the sweep has chunks 0 to 1"):
        run_sweep(spec, a, scheduler="serial", progress=False)
    extra.unlink()
    # without the fingerprint (an older chunk): accepted when its runs are the chunk's ...
    ref.table[ref.table["chunk"] == 0].to_parquet(chunk0, index=False)
    again = run_sweep(spec, a, scheduler="serial", progress=False)
    assert again.reused_chunks == 2 and len(again.table) == spec.n_runs
    # ... and refused when they are not
    ref.table[ref.table["chunk"] == 1].to_parquet(chunk0, index=False)
    with pytest.raises(SweepError, match="its runs are not runs 0-1 of chunk 0"):
        run_sweep(spec, a, scheduler="serial", progress=False)
    chunk0.write_bytes(b"not parquet")  # a damaged file
    with pytest.raises(SweepError, match=r"chunk-000000\.parquet: unreadable chunk"):
        run_sweep(spec, a, scheduler="serial", progress=False)


def test_a_folder_holding_other_files_or_a_broken_manifest_is_refused(tmp_path):
    spec = spec_from_mapping(TINY)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(SweepError, match="holds no sweep"):
        run_sweep(spec, tmp_path / "mine", scheduler="serial", progress=False)
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "manifest.json").write_text("[1]")
    with pytest.raises(SweepError, match="not a sweep manifest"):
        run_sweep(spec, tmp_path / "m", scheduler="serial", progress=False)


_HOLD = """
import sys, time
from pathlib import Path
from magcarrier.sweep.runner import _locked
out = Path(sys.argv[1]); out.mkdir(parents=True, exist_ok=True)
with _locked(out):
    print("locked", flush=True)
    time.sleep(600)
"""


def test_a_second_sweep_on_a_folder_in_use_is_refused_naming_the_holder(tmp_path):
    import socket

    spec = spec_from_mapping(TINY)
    out = tmp_path / "o"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        with pytest.raises(SweepError, match=rf"in use by another sweep \(pid {holder.pid} on "
                           rf"{re.escape(socket.gethostname())}, started 20"):  # fmt: skip
            run_sweep(spec, out, scheduler="serial", progress=False)
        assert time.perf_counter() - t0 < 5  # at once, not after the chunks
        assert not list(out.glob("chunks/chunk-*"))
    finally:
        os.kill(holder.pid, signal.SIGKILL)  # the lock dies with its holder ...
        holder.wait()
    res = run_sweep(spec, out, scheduler="serial", progress=False)  # ... and blocks nothing
    assert res.computed_chunks == len(chunks(spec))


def test_worker_counts_are_bounded_by_the_machine(capsys, tmp_path):
    from magcarrier.cli import main
    from magcarrier.sweep.cluster import MAX_WORKERS_PER_CPU, check_workers, max_workers

    assert max_workers() == MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)
    assert check_workers("n", max_workers()) == max_workers()
    for bad in (0, max_workers() + 1, 1000, 2.0):
        with pytest.raises(ParameterError, match=r"per CPU|an integer"):
            check_workers("n", bad)
    with pytest.raises(ParameterError, match="n_workers"):
        run_sweep(spec_from_mapping(TINY), tmp_path / "o", n_workers=1000, progress=False)
    t0 = time.perf_counter()
    assert main(["sweep", "quick", "--out", str(tmp_path / "w"), "--workers", "1000"]) == 2
    err = capsys.readouterr().err
    assert "--workers = 1000" in err and "per CPU" in err and time.perf_counter() - t0 < 5
    assert main(["sweep", "quick", "--out", str(tmp_path / "w"), "--workers", "2",
                 "--scheduler", "serial"]) == 2  # fmt: skip
    assert "sizes the local cluster" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_a_path_to_a_spec_is_never_taken_for_a_shipped_name(capsys, tmp_path):
    from magcarrier.cli import main

    assert main(["sweep", str(tmp_path / "sub" / "quick.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "sub/quick.toml" in err and "readable TOML file" in err
    assert main(["sweep", "no_such_spec", "--out", str(tmp_path / "o")]) == 2
    assert "shipped sweep name" in capsys.readouterr().err
