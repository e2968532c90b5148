"""One rig run put together: scene → plan → reference, controller, devices, loop, dataset.

Shared by the real rig (serial port + camera) and the simulated one
(:mod:`magcarrier.rig.simrig`), so both run exactly the same host loop.

* :func:`plan_reference` plans the scene's path (APF, :mod:`magcarrier.planner`)
  and times it at the requested average speed (:class:`magcarrier.trajectory.Trajectory`).
* :func:`rig_controller` gives the rig's PID / NPID / A-NPID parameters (or
  reads them from a JSON file), in the paper's reading: the controller output
  is the signed axis current in A (allocation ``mode="paper"``).
* :func:`build_loop` wires detector, tracker, calibration, controller,
  allocation and coil calibration into a :class:`magcarrier.rig.loop.ControlLoop`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from magcarrier.rig.calibration import CoilCalibration
from magcarrier.rig.camera import Camera
from magcarrier.rig.dataset import Recorder
from magcarrier.rig.loop import ControlLoop, Estimate, Link, LoopConfig
from magcarrier.validation import ParameterError, require_positive

__all__ = [
    "CONTROLLERS",
    "RIG_GAINS",
    "TrackerAdapter",
    "build_loop",
    "controller_meta",
    "plan_reference",
    "rig_controller",
    "rig_tracker_params",
]

CONTROLLERS = ("pid", "npid", "anpid")

#: The rig's default gains, output = signed axis current (A), error in m.
#: Chosen on the simulated rig (full actuation-map plant, 8-bit PWM of the
#: firmware, one frame of latency) for the paper's speeds (35-58 µm/s): the
#: current that moves the particle at those speeds is a few mA, so the
#: proportional gain is a few hundred A/m; the integral removes the dead band
#: of the PWM's current steps. A-NPID adapts k_p and k_i by the MIT rule
#: against a 0.3 s reference model (γ = 1e10: the gains drift by a few percent
#: over a run; in the batch simulator γ up to 3e10 lowers the ISE by a few
#: percent, 1e11 starts to hurt one axis); NPID/A-NPID's cosh terms add about
#: 1 A/m to the gains (Eq 24 taken literally, see magcarrier.controllers).
#: The output is limited to ±100 mA (about 10 mm/s at the centre, far above
#: the paper's speeds), which keeps a large initial error from launching the
#: particle and keeps the anti-windup effective.
_PID_BASE = {"kp": 400.0, "ki": 600.0, "kd": 0.0, "tf": 0.05, "u_min": -0.1, "u_max": 0.1}
_NPID_WEIGHTS = {"w1": 2e3, "w2": 2e3, "w3": 0.0}
RIG_GAINS: dict[str, dict[str, float]] = {
    "pid": dict(_PID_BASE),
    "npid": {**_PID_BASE, **_NPID_WEIGHTS},
    "anpid": {
        **_PID_BASE,
        **_NPID_WEIGHTS,
        "gamma1": 1e10,
        "gamma2": 1e10,
        "gamma3": 0.0,
        "tm": 0.3,
        "gain_max": 5e3,
    },
}


def rig_tracker_params() -> Any:
    """Tracker settings for the rig's particle.

    The measurement noise is the detector's (≈0.3 µm RMS on the rendered
    frames) with margin, 1 µm. The white-acceleration level sets the
    filter's tracking index ``λ = σ_a·T²/σ_z``: 5e-3 m/s² gives λ ≈ 5.6 at
    30 frames/s, a filter that follows the particle's quick velocity changes
    (PWM steps, the meniscus) without the undamped velocity see-saw of a
    much larger ``σ_a`` (the α-β limit α → 1, β → 2), whose coasting
    prediction would be off by the see-saw's amplitude. The gate is widened to
    a 1 - 1e-9 χ² probability (6.4σ): real motion between frames is not
    rejected, a detection tens of µm off still is.
    """
    from magcarrier.tracker import TrackerParams

    return TrackerParams(accel_std=5e-3, measurement_std=1e-6, gate_probability=1 - 1e-9)


def rig_controller(
    kind: str, gains: str | Path | Mapping[str, Any] | None = None, *, i_max: float | None = None
) -> Any:
    """The controller parameters for the rig.

    Parameters
    ----------
    kind : {"pid", "npid", "anpid"}
        Controller type.
    gains : path or mapping, optional
        Parameters overriding :data:`RIG_GAINS` (a JSON object, or a file
        holding one, optionally under a ``"params"`` or ``kind`` key).
    i_max : float, optional
        Output limit ±i_max, A (default: :data:`RIG_GAINS`' ±0.1 A).

    Raises
    ------
    ParameterError
        Unknown kind, unreadable gains file, or unknown/invalid parameters.
    """
    from magcarrier.controllers import ANPID, NPID, PID

    classes = {"pid": PID, "npid": NPID, "anpid": ANPID}
    if kind not in classes:
        raise ParameterError("controller", kind, "one of 'pid', 'npid', 'anpid'")
    params: dict[str, Any] = dict(RIG_GAINS[kind])
    if gains is not None:
        if isinstance(gains, str | Path):
            try:
                data = json.loads(Path(gains).read_text())
            except (OSError, json.JSONDecodeError) as err:
                raise ParameterError("gains", str(gains), f"a readable JSON file ({err})") from None
        else:
            data = dict(gains)
        for key in (kind, "params", "gains"):
            if isinstance(data.get(key), Mapping):
                data = dict(data[key])
        params.update(data)
    cls = classes[kind]
    names = {f.name for f in fields(cls)}
    unknown = set(params) - names
    if unknown:
        raise ParameterError(
            "gains", sorted(unknown), f"parameters of {cls.__name__}: {sorted(names)}"
        )
    if i_max is not None:
        params.update(u_min=-require_positive("i_max", i_max), u_max=i_max)
    return cls(**params)


def controller_meta(controller: Any, mode: str) -> dict[str, Any]:
    """JSON-able description of a controller for ``meta.json``."""
    d = asdict(controller) if is_dataclass(controller) else {}
    return {
        "kind": type(controller).__name__,
        "params": {
            k: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist())
            for k, v in d.items()
            if not isinstance(v, str)
        }
        | {k: v for k, v in d.items() if isinstance(v, str)},
        "allocation_mode": mode,
        "output_unit": "A" if mode == "paper" else "N",
    }


def plan_reference(scene: Any, speed: float) -> tuple[Any, Any]:
    """Plan the scene's path and time it at ``speed`` (m/s).

    Returns
    -------
    plan : magcarrier.planner.PlanResult
    trajectory : magcarrier.trajectory.Trajectory

    Raises
    ------
    ParameterError
        When the speed is not positive or the planner does not reach the goal.
    """
    import warnings

    from magcarrier.planner import plan
    from magcarrier.trajectory import Trajectory

    require_positive("speed", speed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise ParameterError(
            "scene", scene.name, f"a scene the planner solves (got {result.status})"
        )
    return result, Trajectory.from_path(result.path, speed=speed)


class TrackerAdapter:
    """Calls :class:`magcarrier.tracker.Tracker` with the loop's ``(t, xy | None) -> Estimate``.

    The tracker's constant-velocity model cannot follow the rig's overdamped
    particle when the coil force changes abruptly: its velocity then jumps
    within a frame and the statistical gate rejects true detections, so the
    track coasts away from the particle. The adapter adds a physical gate: a
    detection the tracker rejected but that lies within ``max_jump`` of its
    prediction is taken as real motion and the track restarts there
    (:meth:`Tracker.reset`, counted in :attr:`restarts`); farther detections
    stay rejected (debris, a false detection).

    Parameters
    ----------
    tracker : object, optional
        A tracker with ``update(t_s, xy_m | None)`` returning an estimate with
        ``position`` (2,) m, ``velocity`` (2,) m/s, ``lost`` and ``accepted``;
        default ``magcarrier.tracker.Tracker(rig_tracker_params())``.
    max_jump : float
        Largest plausible distance between a detection and the prediction, m
        (default 500 µm: 15 mm/s at 30 frames/s, beyond what the rig's current
        limit lets the particle reach).
    """

    def __init__(self, tracker: Any = None, max_jump: float = 500e-6) -> None:
        if tracker is None:
            from magcarrier.tracker import Tracker

            tracker = Tracker(rig_tracker_params())
        self.tracker = tracker
        self.max_jump = require_positive("max_jump", max_jump)
        self.restarts = 0

    def __call__(self, t: float, xy: NDArray[np.float64] | None) -> Estimate:
        est = self.tracker.update(t, xy)
        if xy is not None and not getattr(est, "accepted", True) and hasattr(self.tracker, "reset"):
            jump = float(np.hypot(*(np.asarray(xy, dtype=float) - np.asarray(est.position))))
            if jump <= self.max_jump:
                self.tracker.reset()
                self.restarts += 1
                est = self.tracker.update(t, xy)
        lost = bool(getattr(est, "lost", getattr(self.tracker, "lost", False)))
        return Estimate(
            np.asarray(est.position, dtype=float).reshape(2),
            np.asarray(est.velocity, dtype=float).reshape(2),
            lost,
        )

    def info(self) -> dict[str, Any]:
        """Tracker parameters for the metadata."""
        p = getattr(self.tracker, "params", None)
        return {
            "kind": type(self.tracker).__name__,
            "params": asdict(p) if is_dataclass(p) else None,
            "max_jump_m": self.max_jump,
        }


def build_loop(
    *,
    camera: Camera,
    link: Link,
    trajectory: Any,
    controller: Any,
    calibration: Any,
    system: Any = None,
    coils: CoilCalibration | None = None,
    config: LoopConfig | None = None,
    recorder: Recorder | None = None,
    tracker: Callable[[float, Any], Estimate] | None = None,
    detector_params: Any = None,
    mode: Literal["force", "paper"] = "paper",
    on_status: Callable[[Mapping[str, Any]], None] | None = None,
) -> ControlLoop:
    """Wire the rig's parts into a :class:`~magcarrier.rig.loop.ControlLoop`.

    Parameters
    ----------
    camera : Camera
        Frame source.
    link : Link
        Firmware link.
    trajectory : magcarrier.trajectory.Trajectory
        Reference.
    controller : PID, NPID or ANPID
        Per-axis controller (output unit by ``mode``).
    calibration : magcarrier.vision.calibration.Calibration
        Pixels ↔ reservoir frame.
    system : magcarrier.simulate.System, optional
        The controller's model (actuation map and particle for ``"force"``
        allocation); default ``System.build("full", mode)``.
    coils : CoilCalibration, optional
        Currents → duties; default :meth:`CoilCalibration.from_spec`.
    config : LoopConfig, optional
        Loop limits.
    recorder : Recorder, optional
        Dataset recorder.
    tracker : callable, optional
        ``(t, xy | None) -> Estimate``; default :class:`TrackerAdapter`.
    detector_params : magcarrier.vision.detect.DetectorParams, optional
        Detector settings.
    mode : {"force", "paper"}
        Allocation mode (:func:`magcarrier.allocation.allocate`).
    on_status : callable, optional
        Called with each recorded row.
    """
    from magcarrier.allocation import allocate
    from magcarrier.simulate import System
    from magcarrier.vision.detect import detect

    if system is None:
        system = System.build("full", mode)
    coils = coils if coils is not None else CoilCalibration.from_spec()
    i_max = float(min(system.i_max, np.min(coils.max_current)))

    def detector(image: NDArray[np.uint8], prediction: NDArray[np.float64] | None) -> Any:
        return detect(image, detector_params, prediction=prediction)

    def allocator(u: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return allocate(u, xy, system.actuation, system.model_particle, mode, i_max, b=system.b)

    def reference(t: float) -> tuple[Any, Any]:
        return trajectory.at(t)

    return ControlLoop(
        camera=camera,
        link=link,
        detector=detector,
        to_world=calibration.to_world,
        to_pixels=calibration.to_pixels,
        tracker=tracker if tracker is not None else TrackerAdapter(),
        reference=reference,
        reference_duration=float(trajectory.t[-1]),
        goal=np.asarray(trajectory.pos[-1], dtype=float),
        controller=controller,
        allocator=allocator,
        coils=coils,
        config=config,
        recorder=recorder,
        on_status=on_status,
    )
