"""Run a sweep: chunks of vectorised batches on dask.distributed, stored atomically, resumable.

The runs of a spec (:class:`magcarrier.sweep.spec.SweepSpec`) are cut into *chunks*:
runs of one cell (controller × disturbance values), one scene and one speed, up to
``chunk_size`` of them (seeds), simulated as one batch by
:func:`magcarrier.control.simulator.simulate`. A run's result does not depend on the
batch it is in, so the table is the same whatever the chunking, the worker or the
order chunks finish in, and equal bit for bit to a serial run (``scheduler="serial"``).

Storage in ``out_dir``: ``manifest.json`` (spec, fingerprint, chunk count),
``chunks/chunk-NNNNNN.parquet`` (each written to a temporary file and renamed, so a
chunk file is complete or absent), and when every chunk is there ``runs.parquet``
(one row per run, sorted by ``run``), ``runs.dictionary.json`` (column → unit and
meaning) and ``summary.csv``. Running again with the same spec skips the chunks on disk
(a killed client or worker loses at most the chunks in flight); a different spec in the
same folder is refused with :class:`SweepError`.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from magcarrier.artifacts import write_json_atomic
from magcarrier.sweep.spec import AXES, METRICS, Cell, SweepSpec

__all__ = [
    "Chunk",
    "SweepError",
    "SweepResult",
    "chunks",
    "data_dictionary",
    "run_chunk",
    "run_sweep",
]

MANIFEST = "manifest.json"
TABLE = "runs.parquet"


class SweepError(Exception):
    """A sweep that cannot proceed (e.g. a spec that changed since a partial run)."""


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
    from magcarrier.control.controllers import ANPID, NPID, PID
    from magcarrier.control.tuning import GAINS_DIR, load_gains

    path = Path(gains)
    if not path.is_file():
        path = GAINS_DIR / gains
    if not path.is_file():
        raise SweepError(f"gain file not found: {gains} (nor {GAINS_DIR / gains})")
    _, g = load_gains(path)
    cls = {"pid": PID, "npid": NPID, "anpid": ANPID}[kind]
    return {k: v for k, v in g.items() if k in cls.__dataclass_fields__}


def _system(spec_model: str, cell: Cell) -> Any:
    from magcarrier.control.disturbances import Mismatch
    from magcarrier.control.simulator import System

    mm = Mismatch(
        core_factor=float(cell.value("core_factor_mismatch")),
        susceptibility=float(cell.value("susceptibility_mismatch")),
        diameter=float(cell.value("diameter_mismatch")),
    )
    return System.build(spec_model, mismatch=mm)


def run_chunk(spec: SweepSpec, chunk: Chunk) -> pd.DataFrame:
    """Simulate one chunk as one batch; return its rows (see :func:`data_dictionary`)."""
    from magcarrier.control.disturbances import Disturbances, Meniscus, Sampling
    from magcarrier.control.simulator import simulate
    from magcarrier.control.tuning import controller_from_gains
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
        "current_levels": "coil current quantisation levels (0: continuous)",
        "brownian": "Brownian motion on (1) or off (0)",
    }
    for m in spec.metrics:
        d[m] = METRICS[m]
    return d


# -- storage ---------------------------------------------------------------------------
def _chunk_path(out: Path, index: int) -> Path:
    return out / "chunks" / f"chunk-{index:06d}.parquet"


def _write_chunk(out: Path, index: int, df: pd.DataFrame) -> Path:
    """Write a chunk atomically (temporary file in the same folder, then rename)."""
    path = _chunk_path(out, index)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    df.to_parquet(tmp, index=False)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def _prepare_out(out: Path, spec: SweepSpec, n_chunks: int) -> None:
    """Create ``out`` and its manifest, or check that it belongs to ``spec``."""
    man = out / MANIFEST
    if man.is_file():
        try:
            old = json.loads(man.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise SweepError(f"{man}: unreadable manifest ({err}); use a new --out") from None
        if old.get("fingerprint") != spec.fingerprint:
            changed = sorted(
                k
                for k in set(old.get("spec", {})) | set(spec.to_dict())
                if old.get("spec", {}).get(k) != spec.to_dict().get(k)
            )
            raise SweepError(
                f"{out} holds a sweep of a different spec (changed: {', '.join(changed) or '?'}); "
                "refusing to mix results: rerun with the original spec to resume, or use a new --out"
            )
        return
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        man,
        {"fingerprint": spec.fingerprint, "n_chunks": n_chunks, "spec": spec.to_dict()},
    )


def _done(out: Path, n_chunks: int) -> set[int]:
    return {i for i in range(n_chunks) if _chunk_path(out, i).is_file()}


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
        If ``out_dir`` holds a different spec, or a scene or gain file is unusable.
    """
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    out = Path(out_dir)
    todo_all = chunks(spec)
    _prepare_out(out, spec, len(todo_all))
    done = _done(out, len(todo_all))
    todo = [c for c in todo_all if c.index not in done]
    bar = tqdm(
        total=len(todo_all), initial=len(done), unit="chunk", disable=not progress,
        desc=f"sweep {spec.name}",
    )  # fmt: skip

    def store(index: int, df: pd.DataFrame) -> None:
        _write_chunk(out, index, df)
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
