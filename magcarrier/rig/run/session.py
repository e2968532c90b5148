"""One rig run put together: scene → plan → reference, controller, devices, loop, dataset.

Shared by the real rig (serial port + camera) and the simulated one
(:mod:`magcarrier.rig.boards.simulated_rig`), so both run exactly the same host loop.

* :func:`plan_reference` plans the scene's path (APF, :mod:`magcarrier.planning.apf`)
  and times it at the requested average speed (:class:`magcarrier.planning.trajectory.Trajectory`).
* :func:`rig_controller` gives the rig's PID / NPID / A-NPID parameters (or
  reads them from a rig gain file, :func:`read_rig_gains`), in the paper's reading: the
  controller output is the signed axis current in A (allocation ``mode="paper"``).
* :func:`rig_system` is the controller's model of the rig (full four-coil
  model at the physically consistent core factor); :func:`rig_tracker` the
  Kalman tracker whose prediction the commanded force drives
  (:class:`TrackerAdapter`, :func:`model_force`, :func:`rig_tracker_params`).
* :func:`build_loop` wires detector, tracker, calibration, controller,
  allocation and coil calibration into a :class:`magcarrier.rig.run.loop.ControlLoop`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from magcarrier.resources import RIG_GAINS_FILE
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.rig.run.cameras import Camera
from magcarrier.rig.run.dataset import Recorder
from magcarrier.rig.run.loop import ControlLoop, Estimate, Link, LoopConfig
from magcarrier.validation import ParameterError, require_int, require_positive
from magcarrier.vision.pixel_calibration import DEFAULT_PIXEL_SIZE

if TYPE_CHECKING:  # annotations only: the layers below are imported where they are used
    from magcarrier.control.controllers import Controller
    from magcarrier.control.mpc import MPC
    from magcarrier.control.simulator import System
    from magcarrier.planning.apf import PlanResult
    from magcarrier.planning.scene import Scene
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.vision.detect import Detection, DetectorParams
    from magcarrier.vision.pixel_calibration import Calibration
    from magcarrier.vision.tracker import Tracker, TrackerParams

__all__ = [
    "CONTROLLERS",
    "DETECTOR_RMS_PX",
    "RIG_GAINS",
    "RIG_GAINS_NOTE",
    "ForceModel",
    "TrackerAdapter",
    "build_loop",
    "controller_meta",
    "model_force",
    "plan_reference",
    "read_rig_gains",
    "rig_controller",
    "rig_system",
    "rig_tracker",
    "rig_tracker_params",
]

CONTROLLERS = ("pid", "npid", "anpid")


def _load_rig_gains(path: Path = RIG_GAINS_FILE) -> tuple[dict[str, dict[str, float]], str]:
    """``({kind: params}, note)`` of a rig gain file (SI, output = signed axis current, A)."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    return {k: {n: float(v) for n, v in data[k].items()} for k in CONTROLLERS}, str(data["note"])


_RIG_FILE_NOTES = frozenset({"controller", "units", "source", "note"})
"""Keys of a rig gain file that describe it rather than set a parameter."""


def read_rig_gains(path: str | Path, kind: str) -> dict[str, Any]:
    """The parameters a rig gain file sets for controller ``kind``, checked like a gain file.

    A rig gain file is JSON in SI units (output = signed axis current, A): one block per
    controller kind (``data/gains/rig.json``), a ``"params"`` block
    (``data/gains/rig_paperlike.json``) or a bare object of parameters; ``controller``,
    ``units``, ``source`` and ``note`` describe it. The parameters override
    :data:`RIG_GAINS` and are checked, with those defaults, against the gain-file schema
    (:func:`magcarrier.control.gains.check_gains`): an unknown name is refused with the
    nearest valid one, a bad value quoted as written.

    Parameters
    ----------
    path : str or Path
        The file.
    kind : {"pid", "npid", "anpid"}
        The controller the parameters are for.

    Returns
    -------
    dict
        Parameter → value as written.

    Raises
    ------
    GainFileError
        On an unreadable file, a file that is not a JSON object, a loop-unit gain file
        (those are for ``simulate`` and sweeps), a file without parameters for ``kind``,
        or a parameter that fails the schema; the message names the file and the field.
    """
    from magcarrier.control.gains import check_gains
    from magcarrier.exceptions import GainFileError

    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise GainFileError(
            path, f"cannot read the rig gain file ({err.strerror or err})"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise GainFileError(path, f"not a rig gain file: not valid JSON ({err})") from None
    if not isinstance(d, dict):
        raise GainFileError(path, f"not a rig gain file: a JSON {type(d).__name__}, not an object")
    if isinstance(d.get("gains"), dict):
        # the loop-unit files are per unit of commanded velocity: read as A/m they would be
        # ~300x too weak, so they are refused rather than converted silently
        raise GainFileError(
            path,
            "a loop-unit gain file (simulate, sweeps); rig run --gains takes a rig gain file "
            "in SI units, like data/gains/rig.json or rig_paperlike.json",
            "gains",
        )
    block = next((b for b in (kind, "params") if b in d), None)
    if block is None:
        others = [k for k in CONTROLLERS if k in d]
        if others:
            raise GainFileError(path, f"has no {kind!r} block (only {', '.join(others)})", kind)
        params, prefix = {k: v for k, v in d.items() if k not in _RIG_FILE_NOTES}, ""
    elif not isinstance(d[block], dict):
        raise GainFileError(path, f"{block} = {d[block]!r} is not an object", block)
    else:
        params, prefix = dict(d[block]), f"{block}."
    if not params:
        raise GainFileError(
            path, f"sets no parameter for {kind} (an empty file would run on the defaults)"
        )
    try:
        check_gains(path, kind, {**RIG_GAINS[kind], **params})
    except GainFileError as err:
        what = str(err).removeprefix(f"{path}: ").replace("gains.", prefix)
        raise GainFileError(path, what, err.field and prefix + err.field.split(".")[-1]) from None
    return params


#: ``RIG_GAINS``: the rig's default gains per controller kind (output = signed axis
#: current, A; error in m); ``RIG_GAINS_NOTE``: one-line account of how they were chosen,
#: for the dataset metadata. Both read from :data:`~magcarrier.resources.RIG_GAINS_FILE`.
RIG_GAINS, RIG_GAINS_NOTE = _load_rig_gains()

#: Detector's RMS centre error on the simulated rig's frames, px: measured
#: 0.03-0.06 px with :func:`magcarrier.vision.accuracy.detection_errors` on the
#: default rendering (``tests/test_rig_loop.py`` checks it), taken with margin.
DETECTOR_RMS_PX = 0.1

#: Relative uncertainty of the tracker's force model (the controller's model of
#: the coils and the particle against the truth: core factor and χm are each
#: known to about 10-20 %), used for the process noise.
FORCE_MODEL_UNCERTAINTY = 0.3

#: Largest particle speed the rig's runs command, m/s (the meniscus hold near
#: the start, about 0.2 mm/s, dominates the paper's 35-58 µm/s).
RIG_SPEED_SCALE = 2e-4


def rig_tracker_params(
    *,
    drag_coefficient: float | None = None,
    pixel_size: float = DEFAULT_PIXEL_SIZE,
    rms_px: float = DETECTOR_RMS_PX,
    fps: float = 30.0,
) -> TrackerParams:
    """Tracker settings for the rig's particle, from the physics and the detector's noise.

    The tracker's prediction is driven by the commanded magnetic force
    (:class:`TrackerAdapter`): the overdamped particle (``m/c`` < 1 ms) moves
    at ``F/c`` within a fraction of a frame, so what is left to the
    white-acceleration model is what the force model does not explain: its
    error, :data:`FORCE_MODEL_UNCERTAINTY` of the commanded velocity, whose
    scale :data:`RIG_SPEED_SCALE` can change within a frame, plus the slowly
    varying meniscus drift. Hence ``σ_a = 0.3 · 2e-4 m/s · fps`` (1.8e-3 m/s²
    at 30 frames/s). Brownian motion (``√(2DT)`` ≈ 0.02 µm per frame for the
    100 µm particle) is negligible beside it. ``R`` is the detector's measured
    error (:meth:`TrackerParams.from_detector`, ``rms_px`` × ``pixel_size``).
    The χ² gate stays at its default 0.9999 probability: a detection several
    µm off the force-driven prediction is an outlier.

    Parameters
    ----------
    drag_coefficient : float, optional
        Stokes drag of the particle, N·s/m (default the paper particle's
        ``Particle().drag_coefficient``).
    pixel_size : float
        Camera scale, m/px (default the simulated camera's 7 µm).
    rms_px : float
        Detector's RMS centre error, px.
    fps : float
        Camera frame rate, frames/s.

    Returns
    -------
    magcarrier.vision.tracker.TrackerParams
    """
    from magcarrier.physics.particle import Particle
    from magcarrier.vision.tracker import TrackerParams

    fps = require_positive("fps", fps)
    c = Particle().drag_coefficient if drag_coefficient is None else drag_coefficient
    return TrackerParams.from_detector(
        rms_px,
        pixel_size,
        accel_std=FORCE_MODEL_UNCERTAINTY * RIG_SPEED_SCALE * fps,
        drag_coefficient=c,
    )


def rig_controller(
    kind: str, gains: str | Path | Mapping[str, Any] | None = None, *, i_max: float | None = None
) -> Controller | MPC:
    """The controller parameters for the rig.

    Parameters
    ----------
    kind : {"pid", "npid", "anpid", "mpc"}
        Controller type (``"mpc"``: :class:`magcarrier.control.mpc.MPC` on
        :func:`rig_system`'s paper-mode model, output ±i_max A, OSQP time limit 3 ms;
        ``gains`` may then be a mapping of MPC fields).
    gains : path or mapping, optional
        Parameters overriding :data:`RIG_GAINS`: a rig gain file (:func:`read_rig_gains`)
        or a mapping (optionally under a ``"params"`` or ``kind`` key).
    i_max : float, optional
        Output limit ±i_max, A (default: :data:`RIG_GAINS`' ±0.6 A).

    Raises
    ------
    ParameterError
        Unknown kind, or unknown/invalid parameters in a mapping.
    GainFileError
        A gain file that cannot be read or fails :func:`read_rig_gains`.
    """
    from magcarrier.control.controllers import ANPID, NPID, PID

    if kind == "mpc":  # model-predictive control on the rig's model (paper mode, A)
        from magcarrier.control.mpc import MPC

        # observer 0.15 s: on the simulated rig (straight scene, 200 µm/s, one run each)
        # the final error was 7.8 µm against 20 µm with the default 0.3 s
        extra = {"observer_time": 0.15, **(dict(gains) if isinstance(gains, Mapping) else {})}
        cap = RIG_GAINS["pid"]["u_max"] if i_max is None else require_positive("i_max", i_max)
        return MPC.for_system(rig_system("paper"), i_max=cap, **extra)
    classes = {"pid": PID, "npid": NPID, "anpid": ANPID}
    if kind not in classes:
        raise ParameterError("controller", kind, "one of 'pid', 'npid', 'anpid', 'mpc'")
    params: dict[str, Any] = dict(RIG_GAINS[kind])
    if gains is not None:
        if isinstance(gains, str | Path):
            data = read_rig_gains(gains, kind)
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


META_ARRAY_MAX = 64
"""Largest array :func:`controller_meta` writes out in full; a larger one (an MPC's
actuation map) is recorded by its shape and SHA-256."""


def controller_meta(controller: Controller | MPC, mode: str) -> dict[str, Any]:
    """JSON-able description of a controller for ``meta.json``.

    Parameters
    ----------
    controller : Controller or MPC
        A dataclass controller; its fields are written as numbers, lists (arrays of at
        most :data:`META_ARRAY_MAX` values) or ``{"shape", "sha256"}`` (larger arrays).
    mode : str
        The allocation mode (``"paper"``: output in A, else N).

    Returns
    -------
    dict
    """
    d = asdict(controller) if is_dataclass(controller) else {}

    def plain(v: Any) -> Any:  # numbers, arrays, strings and nested parameter dataclasses (MPC)
        if isinstance(v, str) or v is None:
            return v
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if np.ndim(v) == 0:
            return float(v)
        a = np.ascontiguousarray(v, dtype=float)
        if a.size > META_ARRAY_MAX:
            # a model's whole actuation map would make meta.json tens of MB: record what
            # identifies it (shape and content hash) instead of its values
            return {"shape": list(a.shape), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}
        return a.tolist()

    return {
        "kind": type(controller).__name__,
        "params": {k: plain(v) for k, v in d.items()},
        "allocation_mode": mode,
        "output_unit": "A" if mode == "paper" else "N",
    }


def plan_reference(scene: Scene, speed: float) -> tuple[PlanResult, Trajectory]:
    """Plan the scene's path and time it at ``speed`` (m/s).

    Returns
    -------
    plan : magcarrier.planning.apf.PlanResult
    trajectory : magcarrier.planning.trajectory.Trajectory

    Raises
    ------
    ParameterError
        When the speed is not positive or the planner does not reach the goal.
    """
    import warnings

    from magcarrier.planning.apf import plan
    from magcarrier.planning.trajectory import Trajectory

    require_positive("speed", speed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise ParameterError(
            "scene", scene.name, f"a scene the planner solves (got {result.status})"
        )
    return result, Trajectory.from_path(result.path, speed=speed)


ForceModel = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
"""``force(currents (4,) A, position (2,) m) -> (2,) N``: the modelled magnetic force."""


def model_force(system: System) -> ForceModel:
    """The controller's model of the magnetic force, for the tracker's prediction.

    Parameters
    ----------
    system : magcarrier.control.simulator.System
        Its *model* (not the truth): ``system.actuation`` (the four-coil map,
        :meth:`magcarrier.physics.actuation.ActuationMap.force`) with
        ``system.model_particle``, or without a map the paper's linear law
        ``F = a·b·(I₊ - I₋)`` per axis (:class:`magcarrier.control.plant.PaperPlant`
        of the model particle).

    Returns
    -------
    callable
        See :data:`ForceModel`.
    """
    if system.actuation is not None:
        act, particle = system.actuation, system.model_particle

        def force(currents: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
            return act.force(xy, currents, particle)

        return force
    from magcarrier.control.plant import PaperPlant
    from magcarrier.paper import b_constant

    b = system.b if system.b is not None else b_constant("paper")
    paper = PaperPlant.from_particle(system.model_particle, b)

    def linear(currents: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return paper.force(xy, currents)

    return linear


class TrackerAdapter:
    """Calls :class:`magcarrier.vision.tracker.Tracker` with the loop's ``(t, xy | None) -> Estimate``.

    The rig's particle is overdamped (``m/c`` < 1 ms): its velocity follows the
    coil force within a fraction of a frame, so a constant-velocity model
    alone sees every change of the command as a velocity jump. The adapter
    therefore drives the tracker's prediction with the force the loop
    commanded (``Tracker.update(t, xy, force=F)``: the particle moves at
    ``F/c``), computed by ``force`` from the currents the loop sent
    (:meth:`commanded`, called by :class:`~magcarrier.rig.run.loop.ControlLoop`
    after each SET). The tracker's velocity state then only holds the drift
    the model does not explain (its force error, the meniscus), its χ² gate
    rejects real outliers (debris, a false detection), and a track is
    re-acquired only after a real loss (``max_misses`` frames without an
    accepted detection).

    Parameters
    ----------
    tracker : object, optional
        A tracker with ``update(t_s, xy_m | None, force=None)`` returning an
        estimate with ``position`` (2,) m, ``velocity`` (2,) m/s and ``lost``;
        default ``Tracker(rig_tracker_params(), keep_history=False)``. The
        force drive needs its ``params.drag_coefficient``.
    force : callable, optional
        See :data:`ForceModel` (e.g. :func:`model_force`); ``None``: an
        undriven constant-velocity tracker.
    delay_frames : int
        Camera latency in frames: the frame at ``t_k`` shows the motion under
        the command sent ``1 + delay_frames`` frames earlier (0: the frame
        is exposed when it arrives).

    Attributes
    ----------
    rejected : int
        Detections the tracker's gate rejected so far.
    """

    def __init__(
        self, tracker: Tracker | None = None, force: ForceModel | None = None, delay_frames: int = 0
    ) -> None:
        from collections import deque

        if tracker is None:
            from magcarrier.vision.tracker import Tracker

            tracker = Tracker(rig_tracker_params(), keep_history=False)
        self.tracker = tracker
        self.force = force
        self.delay_frames = require_int("delay_frames", delay_frames, minimum=0, maximum=10)
        self._forces: deque[NDArray[np.float64]] = deque(maxlen=self.delay_frames + 1)
        params = getattr(tracker, "params", None)
        self.driven = force is not None and getattr(params, "drag_coefficient", None) is not None
        self.rejected = 0

    def commanded(self, currents: NDArray[np.float64], xy: NDArray[np.float64]) -> None:
        """Record the coil currents (4,) A the loop sent at the estimate ``xy`` (2,) m."""
        if not self.driven:
            return
        p = np.asarray(xy, dtype=float).reshape(2)
        i = np.asarray(currents, dtype=float).reshape(4)
        f = np.zeros(2)
        if np.all(np.isfinite(p)) and np.any(i != 0):
            f = np.asarray(self.force(i, p), dtype=float).reshape(2)  # type: ignore[misc]
        self._forces.append(f)

    def pending_force(self) -> NDArray[np.float64]:
        """The force that moved the particle into the next frame, (2,) N (0 before any command)."""
        if len(self._forces) < self.delay_frames + 1:
            return np.zeros(2)
        return self._forces[0].copy()

    def __call__(self, t: float, xy: NDArray[np.float64] | None) -> Estimate:
        if self.driven:
            est = self.tracker.update(t, xy, force=self.pending_force())
        else:
            est = self.tracker.update(t, xy)
        if xy is not None and not getattr(est, "accepted", True):
            self.rejected += 1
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
            "force_driven": self.driven,
            "delay_frames": self.delay_frames,
        }


def rig_system(
    mode: Literal["force", "paper"] = "paper", core_factor: float | None = None
) -> System:
    """The controller's model of the rig: the full four-coil model at the physical core factor.

    Parameters
    ----------
    mode : {"paper", "force"}
        Allocation mode.
    core_factor : float, optional
        Coil core factor (default :func:`magcarrier.control.simulator.physical_core_factor`,
        ≈ 5.7; the paper's bare μr is 100).
    """
    from magcarrier.control.simulator import System, physical_core_factor

    cf = physical_core_factor() if core_factor is None else core_factor
    return System.build("full", mode, core_factor=cf)


def rig_tracker(
    system: System,
    *,
    delay_frames: int = 0,
    fps: float = 30.0,
    pixel_size: float = DEFAULT_PIXEL_SIZE,
) -> TrackerAdapter:
    """The rig's tracker: :func:`rig_tracker_params` driven by ``system``'s force model.

    Parameters
    ----------
    system : magcarrier.control.simulator.System
        The controller's model (:func:`model_force`; its model particle's drag).
    delay_frames : int
        Camera latency, frames (:class:`TrackerAdapter`).
    fps : float
        Camera frame rate, frames/s.
    pixel_size : float
        Camera scale, m/px.
    """
    from magcarrier.vision.tracker import Tracker

    params = rig_tracker_params(
        drag_coefficient=system.model_particle.drag_coefficient, pixel_size=pixel_size, fps=fps
    )
    return TrackerAdapter(
        Tracker(params, keep_history=False), model_force(system), delay_frames=delay_frames
    )


def build_loop(
    *,
    camera: Camera,
    link: Link,
    trajectory: Trajectory,
    controller: Controller | MPC,
    calibration: Calibration,
    system: System | None = None,
    coils: CoilCalibration | None = None,
    config: LoopConfig | None = None,
    recorder: Recorder | None = None,
    tracker: Callable[[float, NDArray[np.float64] | None], Estimate] | None = None,
    detector_params: DetectorParams | None = None,
    mode: Literal["force", "paper"] = "paper",
    on_status: Callable[[Mapping[str, Any]], None] | None = None,
) -> ControlLoop:
    """Wire the rig's parts into a :class:`~magcarrier.rig.run.loop.ControlLoop`.

    Parameters
    ----------
    camera : Camera
        Frame source.
    link : Link
        Firmware link.
    trajectory : magcarrier.planning.trajectory.Trajectory
        Reference.
    controller : PID, NPID or ANPID
        Per-axis controller (output unit by ``mode``).
    calibration : magcarrier.vision.pixel_calibration.Calibration
        Pixels ↔ reservoir frame.
    system : magcarrier.control.simulator.System, optional
        The controller's model (actuation map and particle for ``"force"``
        allocation and the tracker's force drive); default :func:`rig_system`.
    coils : CoilCalibration, optional
        Currents → duties; default :meth:`CoilCalibration.from_spec`.
    config : LoopConfig, optional
        Loop limits.
    recorder : Recorder, optional
        Dataset recorder.
    tracker : callable, optional
        ``(t, xy | None) -> Estimate``; default :func:`rig_tracker` on ``system``.
    detector_params : magcarrier.vision.detect.DetectorParams, optional
        Detector settings.
    mode : {"force", "paper"}
        Allocation mode (:func:`magcarrier.control.allocation.allocate`).
    on_status : callable, optional
        Called with each recorded row.
    """
    from magcarrier.control.allocation import allocate
    from magcarrier.vision.tracker import ParticleFollower

    if system is None:
        system = rig_system(mode)
    coils = coils if coils is not None else CoilCalibration.from_spec()
    i_max = float(min(system.i_max, np.min(coils.max_current)))

    # keeps to the particle it acquired: a second bead entering the view cannot take the
    # track (detect_all in the predicted window, size and appearance matched)
    follower = ParticleFollower(detector_params)

    def detector(
        image: NDArray[np.uint8], prediction: NDArray[np.float64] | None
    ) -> Detection | None:
        return follower(image, prediction)

    detector.warm_up = follower.warm_up  # type: ignore[attr-defined]  # the loop calls it first

    def allocator(u: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return allocate(u, xy, system.actuation, system.model_particle, mode, i_max, b=system.b)

    def reference(t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return trajectory.at(t)

    return ControlLoop(
        camera=camera,
        link=link,
        detector=detector,
        to_world=calibration.to_world,
        to_pixels=calibration.to_pixels,
        tracker=tracker if tracker is not None else rig_tracker(system, fps=camera.fps),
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
