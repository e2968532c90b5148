"""Seeded, lockstep runs of the simulated rig, recorded as datasets a study compares.

A comparison of rig controllers wants runs that depend on their seed and on nothing else:
:func:`record_run` runs one of the rig's controllers (:func:`magcarrier.rig.run.session.
rig_controller`, its shipped gains; the MPC without its real-time limit) on a scene's
planned path with the simulated rig (:class:`~magcarrier.rig.boards.simulated_rig.SimRig`:
the unchanged host loop, the real firmware in simavr when the harness is built, else the
stand-in board, rendered frames and the real detector) in lockstep — the next frame is
rendered when the loop asks for it — and writes the run as a dataset folder
``<UTC>-<name>`` (archived as ``data.csv.gz``). The seed drives the rendered scene, the
sensor noise and the Brownian kicks, so two controllers on one seed are paired.
:func:`recorded` finds the recorded runs of a study again, and :func:`pair_by_seed` loads
them and pairs them by seed (:class:`PairedRuns`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.exceptions import ParameterError

__all__ = ["PairedRuns", "pair_by_seed", "record_run", "recorded"]


def record_run(
    kind: str,
    seed: int,
    out: str | Path,
    *,
    scene_name: str,
    speed: float,
    name: str,
    study: Mapping[str, Any],
    board: str = "auto",
) -> Path:
    """Run rig controller ``kind`` on the simulated rig with ``seed`` and write its dataset.

    Parameters
    ----------
    kind : str
        The rig's controller (:func:`~magcarrier.rig.run.session.rig_controller`).
    seed : int
        The rig's seed (rendered scene, sensor noise, Brownian motion).
    out : path
        Folder the run folder ``<UTC>-<name>`` is created in.
    scene_name : str
        A shipped scene; its planned path is the reference.
    speed : float
        Average reference speed, m/s.
    name : str
        The dataset's name (after the UTC stamp).
    study : mapping
        JSON-able description of the study the run is for, stored as ``meta["study"]``
        (e.g. its kind, seed and the command that records it).
    board : {"auto", "simavr", "standin"}
        The simulated board (:func:`magcarrier.rig.boards.simulated_rig.open_board`).

    Returns
    -------
    Path
        The run folder.
    """
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.boards.simulated_rig import SimRig
    from magcarrier.rig.run.dataset import Recorder, archive
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import controller_meta, plan_reference, rig_controller

    scene = Scene.load(scene_path(scene_name))
    plan, trajectory = plan_reference(scene, speed)
    # offline: a time-limited solve would make the run depend on the machine's load
    controller = rig_controller(kind, {"time_limit": math.inf} if kind == "mpc" else None)
    config = LoopConfig()
    described = controller_meta(controller, "paper")
    if described["params"].get("actuation") is not None:
        # the map's coefficients are tens of MB of JSON: name where they come from instead
        described["params"]["actuation"] = "magcarrier.rig.run.session.rig_system('paper')"
    meta = {
        "scene": scene.to_dict(),
        "reference": {"speed_m_s": speed, "duration_s": trajectory.duration},
        "plan": {"status": plan.status, "length_m": plan.length},
        "controller": described,
        "study": dict(study),
    }
    # lockstep with a long link timeout and watchdog: a stalled simulator on a busy machine
    # must not end a run the simulated physics never waited for
    with SimRig(
        trajectory,
        board=board,
        realtime=False,
        seed=seed,
        link_timeout_s=1.0,
        watchdog_timeout_s=2.0,
    ) as rig:
        tracker = rig.tracker()
        rec = Recorder(out, name, {**meta, **rig.meta(), "tracker": tracker.info()})
        result = rig.build_loop(
            trajectory, controller, recorder=rec, config=config, tracker=tracker
        ).run()
    archive(result.path)
    return Path(result.path)


_NAME = re.compile(r"^\d{8}T\d{6}Z-(?P<scene>[a-z_]+)-(?P<kind>[a-z]+)-seed(?P<seed>\d+)$")


def recorded(
    root: str | Path, scene_name: str, kinds: Sequence[str]
) -> dict[tuple[str, int], Path]:
    """The runs named ``<UTC>-<scene>-<kind>-seedNN`` under ``root``, newest per name.

    Parameters
    ----------
    root : path
        The folder of the runs (e.g. the checkout's ``data/rig``).
    scene_name : str
    kinds : sequence of str
        The controllers looked for.

    Returns
    -------
    dict
        ``(kind, seed) -> folder``.
    """
    out: dict[tuple[str, int], Path] = {}
    for p in sorted(Path(root).glob(f"*-{scene_name}-*-seed*")):
        m = _NAME.match(p.name)
        if m and m["scene"] == scene_name and m["kind"] in kinds:
            out[m["kind"], int(m["seed"])] = p
    return out


@dataclass(frozen=True, eq=False)
class PairedRuns:
    """Seeded runs of several controllers, paired by seed.

    Parameters
    ----------
    seeds : tuple of int
        Seeds with a run of every controller, sorted.
    metrics : dict
        ``metrics[kind][metric]``: arrays of shape (len(seeds),).
    reached : dict
        ``reached[kind]``: bool array, the run's outcome was ``"reached"``.
    meta : dict
        ``meta[kind]``: the runs' ``meta.json``, by seed.
    names : dict
        ``names[kind]``: the run folders' names, by seed.
    """

    seeds: tuple[int, ...]
    metrics: dict[str, dict[str, NDArray[np.float64]]]
    reached: dict[str, NDArray[np.bool_]]
    meta: dict[str, list[dict[str, Any]]]
    names: dict[str, list[str]]

    @property
    def boards(self) -> list[str]:
        """The boards that ran, sorted (``"simavr"``, ``"standin"``)."""
        return sorted({m["board"]["kind"] for ms in self.meta.values() for m in ms})


def pair_by_seed(
    paths: Mapping[tuple[str, int], str | Path],
    kinds: Sequence[str],
    metric_names: Sequence[str],
    metrics_of: Callable[[Any], Sequence[float]],
) -> PairedRuns:
    """Load the runs and pair them by seed.

    Parameters
    ----------
    paths : mapping
        ``(kind, seed) -> run folder`` (:func:`recorded`).
    kinds : sequence of str
        The controllers paired.
    metric_names : sequence of str
        Names of the values ``metrics_of`` gives.
    metrics_of : callable
        ``RigDataset -> values`` of one run, in the order of ``metric_names``.

    Returns
    -------
    PairedRuns
        Over the seeds that have a run of every controller.

    Raises
    ------
    ParameterError
        When no seed has a run of every controller.
    """
    from magcarrier.rig.run.dataset import load

    seeds = sorted(set.intersection(*({s for k, s in paths if k == c} for c in kinds)))
    if not seeds:
        raise ParameterError("paths", sorted(paths), f"a run of each of {kinds} on a seed")
    metrics: dict[str, dict[str, NDArray[np.float64]]] = {}
    reached, meta, names = {}, {}, {}
    for kind in kinds:
        runs = [load(paths[kind, seed]) for seed in seeds]
        arr = np.asarray([metrics_of(ds) for ds in runs], dtype=float)
        metrics[kind] = {k: arr[:, j] for j, k in enumerate(metric_names)}
        reached[kind] = np.asarray([ds.outcome == "reached" for ds in runs], dtype=bool)
        meta[kind] = [ds.meta for ds in runs]
        names[kind] = [ds.path.name for ds in runs]
    return PairedRuns(tuple(seeds), metrics, reached, meta, names)
