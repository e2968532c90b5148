"""Seeded simulated-rig runs of the MPC and the A-NPID, and their comparison paired by seed.

The MPC comparison (:mod:`magcarrier.experiments.mpc_comparison`) ranks the controllers in
the batch simulator; this module asks the same question of the simulated rig
(:class:`magcarrier.rig.SimRig`: the unchanged host loop, the real firmware in simavr when
the harness is built, else the stand-in board, rendered frames and the real detector).
:func:`record` runs one controller on one seed and writes the dataset under ``data/rig``
(:func:`magcarrier.rig.boards.seeded_runs.record_run`; ``magcarrier mpc rig`` records all
of :data:`SEEDS` for both :data:`CONTROLLERS`);
:func:`compare` reads the datasets back and pairs them by seed: both controllers of a seed
see the same rendered scene, sensor noise and Brownian kicks (the rig's seed drives all
three), so the per-seed differences of ISE, steady-state error and largest deviation are
paired differences (:func:`magcarrier.analysis.statistics.paired_difference`).

The runs are short (the ``straight`` scene at 200 µm/s, 12 s and about 400 frames, some
60 kB compressed each) and lockstep: the next frame is rendered when the loop asks for it,
and the MPC solves without its real-time limit, so a run depends on its seed and not on
the machine's load.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from magcarrier.analysis import records
from magcarrier.resources import RIG_GAINS_FILE
from magcarrier.rig.boards.seeded_runs import PairedRuns as RigComparison
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.analysis.statistics import PairedDifference

__all__ = [
    "ANPID_GAINS",
    "CONTROLLERS",
    "METRICS",
    "SCENE",
    "SEEDS",
    "SPEED",
    "RigComparison",
    "compare",
    "differences",
    "record",
    "run_name",
    "shipped",
]

CONTROLLERS = ("anpid", "mpc")
"""The rig's controllers compared (:func:`magcarrier.rig.run.session.rig_controller`)."""

SEEDS = tuple(range(10))
"""The shipped seeds (one dataset per controller and seed)."""

SCENE = "straight"
"""Scene of every run (its planned path is the reference)."""

SPEED = 200e-6
"""Average reference speed, m/s."""

METRICS = ("ise_m2s", "sse_m", "max_dev_m")
"""Per-run metrics, SI: ISE (x + y, m²·s), steady-state error (m), largest deviation (m)."""

COMMAND = "magcarrier mpc rig"
"""The command that records the shipped runs."""

ANPID_GAINS = RIG_GAINS_FILE.name
"""The gain file of the rig's A-NPID (the MPC runs with the rig's defaults)."""


def run_name(kind: str, seed: int) -> str:
    """The dataset name of ``kind`` (``"anpid"`` or ``"mpc"``) on ``seed``, e.g.
    ``"straight-mpc-seed03"``."""
    return f"{SCENE}-{kind}-seed{seed:02d}"


def record(kind: str, seed: int, out: str | Path, *, board: str = "auto") -> Path:
    """Run ``kind`` (``"anpid"`` or ``"mpc"``: the rig's controller with its shipped gains,
    the MPC without a solver time limit) on the simulated rig with ``seed`` (rendered scene,
    sensor noise, Brownian motion) and write its dataset as ``<UTC>-<run_name>`` into
    ``out``, on ``board`` (``"auto"``, ``"simavr"`` or ``"standin"``); the run folder."""
    from magcarrier.rig.boards.seeded_runs import record_run

    require(kind in CONTROLLERS, "kind", kind, f"one of {CONTROLLERS}")
    study = {"kind": kind, "seed": seed, "command": f"{COMMAND} --seeds {seed}"}
    return record_run(kind, seed, out, scene_name=SCENE, speed=SPEED, name=run_name(kind, seed),
                      study=study, board=board)  # fmt: skip


def shipped(root: str | Path | None = None) -> dict[tuple[str, int], Path]:
    """The recorded runs under ``root`` (default the checkout's ``data/rig``), newest per
    name: ``(kind, seed) -> folder``; empty without a source checkout."""
    from magcarrier.rig.boards.seeded_runs import recorded

    root = records.checkout_path("data/rig") if root is None else root
    return {} if root is None else recorded(root, SCENE, CONTROLLERS)


def _metrics(ds: Any) -> tuple[float, float, float]:
    """:data:`METRICS` of one run (µm and mm²·s from the digest, back to SI)."""
    from magcarrier.rig.run.run_info import run_metrics

    m = run_metrics(ds)
    return (m["ise_x_mm2s"] + m["ise_y_mm2s"]) * 1e-6, m["sse_um"] * 1e-6, m["max_dev_um"] * 1e-6


def compare(paths: Mapping[tuple[str, int], str | Path]) -> RigComparison:
    """Load the runs ``(kind, seed) -> folder`` (:func:`shipped`) and pair them by seed over
    the seeds with a run of every controller (:func:`magcarrier.rig.boards.seeded_runs.
    pair_by_seed`; a ParameterError when there is none)."""
    from magcarrier.rig.boards.seeded_runs import pair_by_seed

    return pair_by_seed(paths, CONTROLLERS, METRICS, _metrics)


def differences(comparison: RigComparison) -> dict[str, PairedDifference]:
    """Per metric (:data:`METRICS`): MPC − A-NPID, paired by seed (SI)."""
    from magcarrier.analysis.statistics import paired_difference

    m = comparison.metrics
    return {k: paired_difference(m["mpc"][k], m["anpid"][k]) for k in METRICS}
