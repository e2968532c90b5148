"""Run a sweep: chunks of vectorised batches on dask.distributed, stored atomically, resumable.

The runs of a spec (:class:`magcarrier.sweep.spec.SweepSpec`) are cut into *chunks*:
runs of one cell (controller × disturbance values), one scene and one speed, up to
``chunk_size`` of them (seeds), simulated as one batch by
:func:`magcarrier.control.simulator.simulate`. A run's result does not depend on the
batch it is in, so the table is the same whatever the chunking, the worker or the
order chunks finish in, and equal bit for bit to a serial run (``scheduler="serial"``).

Storage in ``out_dir``: ``manifest.json`` (spec, fingerprint, chunk count),
``chunks/chunk-NNNNNN.parquet`` (each written to a temporary file and renamed, so a
chunk file is complete or absent; each carries the spec's fingerprint in its Parquet
metadata), and when every chunk is there ``runs.parquet`` (one row per run, sorted by
``run``), ``runs.dictionary.json`` (column → unit and meaning) and ``summary.csv``.
Running again with the same spec skips the chunks on disk (a killed client or worker
loses at most the chunks in flight); a different spec in the same folder is refused with
:class:`SweepError` naming the entries that differ, and so is a chunk that is not this
sweep's (another fingerprint, other run ids, or an index beyond the sweep's chunks: one
copied in from another sweep).

One sweep at a time per folder: the runner holds an OS lock (``fcntl.flock``) on
``out_dir/.lock`` while it runs, and the file names the holder (pid, host, start time). A
second sweep on the same folder is refused at once, naming the holder; the lock dies with
its process, so a killed sweep never blocks the re-run that resumes it. (``flock`` is
local to a machine: two hosts sharing the folder over NFS are not kept apart.)

Before the first chunk, :func:`check_inputs` reads every gain file and scene the spec
names and checks each chunk's simulated duration and log memory against
:class:`~magcarrier.control.run_limits.RunLimits`, so a bad input is refused before any
work starts rather than on a worker.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import json
import math
import os
import re
import socket
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from magcarrier.artifacts import write_json_atomic
from magcarrier.exceptions import StokesWarning, SweepError
from magcarrier.sweep.spec import AXES, METRICS, RECORDED, Cell, SweepSpec

__all__ = [
    "Chunk",
    "SweepError",
    "SweepResult",
    "check_inputs",
    "chunks",
    "data_dictionary",
    "run_chunk",
    "run_sweep",
]

MANIFEST = "manifest.json"
TABLE = "runs.parquet"
LOCK = ".lock"
"""The lock file of a sweep folder (see the module docstring)."""

_FINGERPRINT_KEY = b"magcarrier.sweep.fingerprint"
"""Parquet metadata key of a chunk file: the fingerprint of the spec that wrote it."""

_CHUNK_NAME = re.compile(r"^chunk-(\d{6,})\.parquet$")


@dataclass(frozen=True)
class Chunk:
    """Runs ``first_run ..`` of one cell, one scene and one speed (some replicates).

    One speed per chunk: every run of a batch then has the same length, so the metrics
    logged over the whole batch (collisions, saturation) are those of the run alone."""

    index: int
    cell_index: int
    scene: str
    first_run: int
    items: tuple[tuple[float, int, int], ...]  # (speed, replicate, seed) per run


def chunks(spec: SweepSpec) -> list[Chunk]:
    """Every chunk of ``spec``, in run order (run ids are consecutive across chunks)."""
    out: list[Chunk] = []
    run = 0
    for ci, _cell in enumerate(spec.cells()):
        for scene in spec.scene_keys:
            for v in spec.speeds:
                # replicate r: seed base_seed + r in every cell (common random numbers)
                items = [(v, r, spec.base_seed + r) for r in range(spec.seeds)]
                for i in range(0, len(items), spec.chunk_size):
                    part = tuple(items[i : i + spec.chunk_size])
                    out.append(Chunk(len(out), ci, scene, run, part))
                    run += len(part)
    return out


# -- one chunk -------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _scene_and_path(key: str) -> tuple[Any, np.ndarray]:
    """The scene of a label and its APF path (cached per process)."""
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, find_scene, random_scene

    if key.startswith("random-") and key[7:].lstrip("-").isdigit():
        scene = random_scene(int(key[7:]))
    else:
        scene = Scene.load(find_scene(key))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planned = plan(scene)
    if planned.status != "reached":
        raise SweepError(f"scene {key!r} has no path: the planner stopped with {planned.status!r}")
    return scene, planned.path


@functools.lru_cache(maxsize=16)
def _gains(kind: str, gains: str) -> dict[str, Any]:
    from magcarrier.control.gains import GAINS_DIR, KINDS, load_gains
    from magcarrier.exceptions import GainFileError

    path = Path(gains)
    if not path.is_file():
        path = GAINS_DIR / gains
    if not path.is_file():
        raise SweepError(f"gain file not found: {gains} (nor {GAINS_DIR / gains})")
    try:
        _, g = load_gains(path)
    except GainFileError as err:
        raise SweepError(f"gain file of a {kind} controller: {err}") from None
    return {k: v for k, v in g.items() if k in KINDS[kind].__dataclass_fields__}


def check_inputs(spec: SweepSpec) -> None:
    """Check what the spec names before any chunk runs: every gain file (the gain-file
    schema, :func:`magcarrier.control.gains.load_gains`), every scene (found, loaded and
    solved by the planner), and every chunk's duration and log memory against the default
    :class:`~magcarrier.control.run_limits.RunLimits` (what the simulator would refuse).

    Parameters
    ----------
    spec : SweepSpec

    Raises
    ------
    SweepError
        Naming the controller, scene or limit.
    """
    from magcarrier.control.disturbances import Sampling
    from magcarrier.control.run_limits import RunLimits, check_budget
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.validation import ParameterError

    for c in spec.controllers:
        if c.kind != "mpc":
            try:
                _gains(c.kind, c.gains)
            except SweepError as err:
                raise SweepError(f"controller {c.name!r}: {err}") from None
    values = spec.axis_values()
    fps = max(values["fps"])
    substeps = Sampling(fps=fps).substeps
    brownian = any(values["brownian"])
    batch = min(spec.seeds, spec.chunk_size)
    for key in spec.scene_keys:
        try:
            _, path = _scene_and_path(key)
        except (OSError, ValueError) as err:  # not found, not a scene
            raise SweepError(f"scene {key!r}: {' '.join(str(err).split())}") from None
        for v in spec.speeds:
            duration = Trajectory.from_path(path, speed=v).duration + spec.settle_time
            ticks = math.floor(duration * fps + 1e-9) + 1
            try:
                check_budget(duration, ticks, batch, substeps, brownian, RunLimits())
            except ParameterError as err:
                raise SweepError(
                    f"scene {key!r} at {v:g} m/s: {' '.join(str(err).split())}"
                ) from None


def _system(spec_model: str, cell: Cell) -> Any:
    from magcarrier.control.disturbances import Mismatch
    from magcarrier.control.simulator import System

    mm = Mismatch(
        core_factor=float(cell.value("core_factor_mismatch")),
        susceptibility=float(cell.value("susceptibility_mismatch")),
        diameter=float(cell.value("diameter_mismatch")),
        viscosity=float(cell.value("viscosity_mismatch")),
    )
    return System.build(spec_model, mismatch=mm)


def run_chunk(spec: SweepSpec, chunk: Chunk) -> pd.DataFrame:
    """Simulate one chunk as one batch; return its rows (see :func:`data_dictionary`)."""
    from magcarrier.control.disturbances import Disturbances, Meniscus, Sampling
    from magcarrier.control.gains import controller_from_gains
    from magcarrier.control.simulator import simulate
    from magcarrier.planning.trajectory import Trajectory

    cell = spec.cells()[chunk.cell_index]
    scene, path = _scene_and_path(chunk.scene)
    system = _system(spec.model, cell)
    strength = float(cell.value("meniscus_strength"))
    dist = Disturbances(
        meniscus=Meniscus(strength=strength) if strength != 0 else None,
        noise_std=float(cell.value("noise_std")),
        brownian=bool(cell.value("brownian")),
        current_levels=int(cell.value("current_levels")),
    )
    sampling = Sampling(
        fps=float(cell.value("fps")), latency_frames=int(cell.value("latency_frames"))
    )
    if cell.controller.kind == "mpc":  # defaults of MPC, no time limit offline (deterministic)
        from magcarrier.control.mpc import MPC

        ctrl = MPC.for_system(system, sampling, time_limit=math.inf)
    else:
        ctrl = controller_from_gains(
            cell.controller.kind, _gains(cell.controller.kind, cell.controller.gains), system
        )
    trajs_by_speed = {
        v: Trajectory.from_path(path, speed=v) for v in {s for s, _, _ in chunk.items}
    }
    trajs = [trajs_by_speed[v] for v, _, _ in chunk.items]
    seeds = [s for _, _, s in chunk.items]
    with warnings.catch_warnings():  # the run table's reynolds_max column records it
        warnings.simplefilter("ignore", StokesWarning)
        res = simulate(
            trajs, ctrl, system, sampling=sampling, disturbances=dist, seed=seeds,
            settle_time=spec.settle_time,
        )  # fmt: skip
    m = res.metrics(scene)
    cols: dict[str, Any] = {
        "run": np.arange(chunk.first_run, chunk.first_run + len(chunk.items), dtype=np.int64),
        "chunk": np.full(len(chunk.items), chunk.index, dtype=np.int64),
        "controller": [cell.controller.name] * len(chunk.items),
        "scene": [chunk.scene] * len(chunk.items),
        "speed_m_s": np.array([v for v, _, _ in chunk.items]),
        "replicate": np.array([r for _, r, _ in chunk.items], dtype=np.int64),
        "seed": np.array(seeds, dtype=np.int64),
    }
    for axis, (kind, _) in AXES.items():
        cols[axis] = np.full(
            len(chunk.items), cell.value(axis), dtype=float if kind is float else np.int64
        )
    metrics = {
        "reached": m.reached.astype(bool),
        "collided": m.collided.astype(bool),
        "ise_x_mm2s": m.ise[:, 0] * 1e6,
        "ise_y_mm2s": m.ise[:, 1] * 1e6,
        "sse_um": m.sse * 1e6,
        "max_dev_um": m.max_dev * 1e6,
        "time_to_goal_s": m.time_to_goal,
        "saturation_s": m.saturation * (res.t.size / sampling.fps),
        "duration_s": m.duration,
        "outcome": [str(o) for o in res.info.get("outcome", ["ok"] * len(chunk.items))],
    }
    for name in spec.metrics:
        cols[name] = metrics[name]
    cols["reynolds_max"] = m.reynolds  # RECORDED: in every table
    return pd.DataFrame(cols)


# -- the data dictionary -----------------------------------------------------------------
def data_dictionary(spec: SweepSpec) -> dict[str, str]:
    """Column → meaning and unit of the run table of ``spec``."""
    d = {
        "run": "run id, 0-based, consecutive in spec order",
        "chunk": "chunk the run was simulated in (one batch)",
        "controller": "controller label ([[controllers]] name)",
        "scene": "scene name, or random-<seed> for a generated scene",
        "speed_m_s": "average reference speed, m/s",
        "replicate": "replicate index within its cell, 0-based",
        "seed": "random seed of the run's noise streams (base_seed + replicate)",
        "meniscus_strength": "meniscus force factor (0: no meniscus)",
        "noise_std": "measurement noise standard deviation per axis, m",
        "latency_frames": "camera latency, frames",
        "fps": "camera / controller rate, frames/s",
        "core_factor_mismatch": "true core factor = model × (1 + this); force × (1 + this)²",
        "susceptibility_mismatch": "true χ = model × (1 + this)",
        "diameter_mismatch": "true diameter = model × (1 + this)",
        "viscosity_mismatch": "true fluid viscosity = model × (1 + this): the drag alone",
        "current_levels": "coil current quantisation levels (0: continuous)",
        "brownian": "Brownian motion on (1) or off (0)",
    }
    if any(c.kind == "mpc" for c in spec.controllers):
        d["controller"] += (
            "; an mpc controller's prediction model is given each run's latency_frames "
            "(the true latency, a knowledge the PID-family controllers do not use)"
        )
    for m in spec.metrics:
        d[m] = METRICS[m]
    return {**d, **RECORDED}


# -- storage ---------------------------------------------------------------------------
def _chunk_path(out: Path, index: int) -> Path:
    return out / "chunks" / f"chunk-{index:06d}.parquet"


def _write_chunk(out: Path, index: int, df: pd.DataFrame, fingerprint: str) -> Path:
    """Write a chunk atomically (temporary file in the same folder, then rename), with the
    spec's fingerprint in its metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = _chunk_path(out, index)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {**(table.schema.metadata or {}), _FINGERPRINT_KEY: fingerprint.encode()}
    pq.write_table(table.replace_schema_metadata(meta), tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold the folder's lock (module docstring) for the block, or refuse at once."""
    path = out / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise SweepError(
                f"{out} is in use by another sweep ({_holder(path)}): wait for it to end, "
                "or use another --out"
            ) from None
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "start_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock; the OS releases it too if this process dies


def _holder(path: Path) -> str:
    """The holder a lock file names, in words."""
    try:
        h = json.loads(path.read_text(encoding="utf-8"))
        return f"pid {h['pid']} on {h['host']}, started {h['start_utc']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "holder not recorded yet"


def _check_folder(out: Path) -> None:
    """Refuse a file, or a folder holding other things than a sweep (no manifest)."""
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: exists and is not a folder")
    if out.is_dir() and not (out / MANIFEST).is_file():
        others = sorted(p.name for p in out.iterdir() if p.name not in (LOCK, "chunks"))
        if others:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise SweepError(
                f"{out} is not empty and holds no sweep (no {MANIFEST}; it has {shown}): "
                "use a new or empty folder"
            )


def _prepare_out(out: Path, spec: SweepSpec, n_chunks: int) -> None:
    """Create ``out``'s manifest, or check that it belongs to ``spec``."""
    man = out / MANIFEST
    if man.is_file():
        try:
            old = json.loads(man.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise SweepError(f"{man}: unreadable manifest ({err}); use a new --out") from None
        if not isinstance(old, dict) or not isinstance(old.get("spec", {}), dict):
            raise SweepError(f"{man}: not a sweep manifest; use a new --out")
        if old.get("fingerprint") != spec.fingerprint:
            changed = spec.differences(old.get("spec", {}))
            raise SweepError(
                f"{out} holds a sweep of a different spec (changed: {', '.join(changed) or '?'}); "
                "refusing to mix results: rerun with the original spec to resume, or use a new --out"
            )
        (out / "chunks").mkdir(exist_ok=True)
        return
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        man,
        {"fingerprint": spec.fingerprint, "n_chunks": n_chunks, "spec": spec.to_dict()},
    )


def _foreign(path: Path, why: str) -> SweepError:
    return SweepError(
        f"{path} is not a chunk of this sweep ({why}): it was copied in from another sweep "
        "or altered; remove it (it is recomputed) or use a new --out"
    )


def _done(out: Path, todo: list[Chunk], fingerprint: str) -> set[int]:
    """The chunks already on disk, each checked to be this sweep's (module docstring)."""
    import pyarrow.parquet as pq

    for f in (out / "chunks").iterdir():
        m = _CHUNK_NAME.match(f.name)
        if m and int(m.group(1)) >= len(todo):
            raise _foreign(f, f"the sweep has chunks 0 to {len(todo) - 1}")
    done = set()
    for c in todo:
        path = _chunk_path(out, c.index)
        if not path.is_file():
            continue
        try:
            meta = pq.read_schema(path).metadata or {}
            cols = pq.read_table(path, columns=["run", "chunk"]).to_pydict()
        except (OSError, ValueError, KeyError) as err:  # pyarrow's errors derive from these
            raise SweepError(
                f"{path}: unreadable chunk ({' '.join(str(err).split())}); remove it "
                "(it is recomputed)"
            ) from None
        mark = meta.get(_FINGERPRINT_KEY)
        mark = None if mark is None else mark.decode(errors="replace")
        # chunks written before they carried the fingerprint are judged by their rows
        if mark is not None and mark != fingerprint:
            raise _foreign(
                path,
                f"spec fingerprint {mark[:12]}…, not this sweep's {fingerprint[:12]}…",
            )
        runs = list(range(c.first_run, c.first_run + len(c.items)))
        if cols["run"] != runs or set(cols["chunk"]) != {c.index}:
            raise _foreign(path, f"its runs are not runs {runs[0]}-{runs[-1]} of chunk {c.index}")
        done.add(c.index)
    return done


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: the run table and where it is stored."""

    spec: SweepSpec
    table: pd.DataFrame
    out_dir: Path
    computed_chunks: int
    reused_chunks: int
    wall_s: float


def _worker_chunk(spec: SweepSpec, chunk: Chunk) -> pd.DataFrame:
    """:func:`run_chunk` on a dask worker: one numba thread (the workers share the cores)."""
    import numba

    numba.set_num_threads(1)
    return run_chunk(spec, chunk)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    progress: bool = True,
    on_chunk: Callable[[int], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its table, dictionary and summary.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        Output folder (created; an existing one must hold the same spec).
    scheduler : str, optional
        ``None``: a ``dask.distributed.LocalCluster`` with ``n_workers`` processes
        (default: the machine's cores); an address (``tcp://host:8786``): that running
        scheduler; ``"serial"``: in this process, no dask.
    n_workers : int, optional
        Workers of the local cluster.
    progress : bool
        Show a progress bar (chunks done, ETA) on stderr.
    on_chunk : callable, optional
        Called with each chunk index after it is stored (tests).

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepError
        If ``out_dir`` holds a different spec or a foreign chunk, is in use by another
        sweep, or a scene or gain file is unusable (all before the first chunk runs).
    """
    from tqdm.auto import tqdm

    from magcarrier.sweep.cluster import check_workers

    t0 = time.perf_counter()
    out = Path(out_dir)
    if n_workers is not None:
        check_workers("n_workers", n_workers)
    _check_folder(out)
    with contextlib.ExitStack() as held:
        if out.is_dir():  # a sweep may be running here: refuse before checking anything else
            held.enter_context(_locked(out))
        check_inputs(spec)
        todo_all = chunks(spec)
        if not out.is_dir():  # made only once the inputs are good
            out.mkdir(parents=True, exist_ok=True)  # (or by a sweep started meanwhile)
            held.enter_context(_locked(out))
        _prepare_out(out, spec, len(todo_all))
        done = _done(out, todo_all, spec.fingerprint)
        todo = [c for c in todo_all if c.index not in done]
        bar = tqdm(
            total=len(todo_all), initial=len(done), unit="chunk", disable=not progress,
            desc=f"sweep {spec.name}",
        )  # fmt: skip

        def store(index: int, df: pd.DataFrame) -> None:
            _write_chunk(out, index, df, spec.fingerprint)
            bar.update(1)
            if on_chunk is not None:
                on_chunk(index)

        try:
            if todo and scheduler == "serial":
                for c in todo:
                    store(c.index, run_chunk(spec, c))
            elif todo:
                _run_dask(spec, todo, store, scheduler, n_workers)
        finally:
            bar.close()
        table = _assemble(out, len(todo_all))
        if len(table) != spec.n_runs:  # every chunk was checked: this is a bug, not input
            raise SweepError(f"{out}: {len(table)} runs assembled, the spec has {spec.n_runs}")
        _write_outputs(out, spec, table)
    return SweepResult(spec, table, out, len(todo), len(done), time.perf_counter() - t0)


def _run_dask(
    spec: SweepSpec,
    todo: list[Chunk],
    store: Callable[[int, pd.DataFrame], None],
    scheduler: str | None,
    n_workers: int | None,
) -> None:
    from dask.distributed import as_completed

    from magcarrier.sweep.cluster import dask_client

    with dask_client(scheduler, n_workers) as client:
        spec_f = client.scatter(spec, broadcast=True)
        futures = {client.submit(_worker_chunk, spec_f, c, pure=False): c for c in todo}
        for fut in as_completed(futures):
            store(futures[fut].index, fut.result())


def _assemble(out: Path, n_chunks: int) -> pd.DataFrame:
    parts = [pd.read_parquet(_chunk_path(out, i)) for i in range(n_chunks)]
    return (
        pd.concat(parts, ignore_index=True).sort_values("run", kind="stable").reset_index(drop=True)
    )


def _write_outputs(out: Path, spec: SweepSpec, table: pd.DataFrame) -> None:
    from magcarrier.sweep.summary import summarize

    tmp = out / f".{TABLE}.{os.getpid()}.tmp"
    table.to_parquet(tmp, index=False)
    os.replace(tmp, out / TABLE)
    write_json_atomic(out / "runs.dictionary.json", data_dictionary(spec))
    summ = summarize(table, spec)
    tmp = out / f".summary.csv.{os.getpid()}.tmp"
    summ.to_csv(tmp, index=False)
    os.replace(tmp, out / "summary.csv")


def load_table(out_dir: str | Path) -> pd.DataFrame:
    """The run table of a finished sweep (``runs.parquet``)."""
    return pd.read_parquet(Path(out_dir) / TABLE)
