"""Calibration and closed-loop runs on a lockstep simulated rig with a known true plant.

The drivers of the rig calibration study (:mod:`magcarrier.experiments.rig_calibration`):

* :func:`calibrate_sim` — the calibration protocol through the ordinary loop on a
  simulated rig whose truth is given, and the plant fitted to its dataset;
* :func:`closed_loop_run` — one A-NPID run on :data:`CLOSED_LOOP_PATH` on a given true
  plant (the study's: a trial's drawn plant), with or without a calibration, scored on the
  true positions;
* :data:`LOCKSTEP` — the simulated-rig options that make these runs independent of the
  machine's load.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM, ise, steady_state_error
from magcarrier.exceptions import StudyRunError
from magcarrier.rig.boards.simulated_rig import SimRig
from magcarrier.rig.calibration.calibration_protocol import (
    KIND,
    CalibrationProtocol,
    DetectionTracker,
    ProtocolController,
    calibration_loop_config,
)
from magcarrier.rig.calibration.plant_calibration import PlantCalibration
from magcarrier.rig.calibration.plant_fit import PlantFit, fit_plant
from magcarrier.rig.run.dataset import Recorder, load

__all__ = [
    "CLOSED_LOOP_PATH",
    "LOCKSTEP",
    "calibrate_sim",
    "closed_loop_path_length",
    "closed_loop_run",
]

LOCKSTEP = {"realtime": False, "watchdog_timeout_s": 5.0, "link_timeout_s": 2.0}
"""Simulated-rig options of the study: lockstep, with the firmware's watchdog at its
protocol maximum (5 s) and the link's timeout long enough that a loaded machine's stalls
do not trip them (results independent of machine load;
:class:`~magcarrier.rig.boards.simulated_rig.SimRigOptions`). A *calibration* run that still
ends otherwise than ``"reached"`` raises :class:`StudyRunError` naming its outcome and
events (:func:`calibrate_sim`); a closed-loop run's outcome is returned and reported
(:func:`closed_loop_run`: ``timeout`` is a legitimate result of a mismatched plant)."""


def _event_place(event: dict[str, Any]) -> str:
    """Where an event of a dataset happened: ``at frame N``, or before the first frame
    (events recorded before the run, e.g. a failed first STATUS, have no frame)."""
    k = event.get("frame_index")
    if k is None or (isinstance(k, float) and not np.isfinite(k)):
        return "before the first frame"
    return f"at frame {int(k)}"


def _require_reached(res: Any, what: str) -> None:
    """Raise :class:`StudyRunError` unless the loop result ``res`` of ``what`` reached."""
    if res.outcome == "reached":
        return
    ds = load(res.path)
    tail = (
        "; ".join(f"{e['kind']} {_event_place(e)}: {e['detail']}" for e in ds.events[-5:]) or "none"
    )
    raise StudyRunError(
        f"{what} ended {res.outcome!r} after {res.frames} frames "
        f"(error: {res.error or 'none'}; last events: {tail}); dataset {res.path}"
    )


CLOSED_LOOP_PATH = ((-0.8e-3, -0.4e-3), (0.8e-3, 0.4e-3))
"""The closed-loop comparison's straight reference, (2, 2) points (x, y), m
(1.789 mm long; :func:`closed_loop_path_length`)."""


def calibrate_sim(
    truth: PlantCalibration, protocol: CalibrationProtocol, *, seed: int, board: str, root: str
) -> tuple[PlantFit, float]:
    """Run the protocol on a lockstep simulated rig with ``truth``; fit it.

    Returns the fit and the run's rig time, s.
    """
    traj = protocol.reference()
    with SimRig(traj, truth=truth, board=board, seed=seed, **LOCKSTEP) as rig:
        meta = {
            "kind": KIND,
            "protocol": protocol.to_dict(),
            **rig.meta(),
            "model": {"core_factor": rig.settings["core_factor"]},
        }
        rec = Recorder(root, f"calibration-{seed}", meta)
        res = rig.build_loop(
            traj,
            ProtocolController(protocol),
            recorder=rec,
            config=calibration_loop_config(protocol),
            tracker=DetectionTracker(),
        ).run()
    _require_reached(res, f"calibration run (seed {seed})")
    ds = load(res.path)
    return fit_plant(ds), float(ds["t_s"][-1])


def closed_loop_run(
    truth: PlantCalibration,
    calibration: PlantCalibration | None,
    *,
    seed: int,
    speed: float,
    board: str,
    root: str,
) -> tuple[float, float, str]:
    """One A-NPID run on a straight reference; ISE (mm²·s, both axes) and SSE (µm) of the truth."""
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import rig_controller

    path = np.array(CLOSED_LOOP_PATH)
    traj = Trajectory.from_path(path, speed=speed)
    config = LoopConfig(settle_s=1.0, timeout_after_end_s=3.0)
    with SimRig(traj, truth=truth, board=board, seed=seed, **LOCKSTEP) as rig:
        rec = Recorder(root, f"loop-{seed}", rig.meta())
        res = rig.build_loop(
            traj, rig_controller("anpid"), recorder=rec, config=config, calibration=calibration
        ).run()
    ds = load(res.path)
    t = ds["t_s"]
    pos = ds.xy("truth")[:, None]
    ref = ds.xy("ref")[:, None]
    e = float(ise(t, ref, pos)[0].sum() * M2_TO_MM2)
    s = float(steady_state_error(t, pos, ref[-1], np.array([t[-1]]))[0] * M_TO_UM)
    return e, s, res.outcome


def closed_loop_path_length() -> float:
    """Length of :data:`CLOSED_LOOP_PATH`, m."""
    return float(np.linalg.norm(np.diff(np.array(CLOSED_LOOP_PATH), axis=0), axis=1).sum())
