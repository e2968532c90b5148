"""The real-time control loop of the rig, the same for the real and the simulated rig.

At each camera frame (paper §3.2, Fig 10)::

    frame → detector → tracker → reference at this time → controller (per axis)
          → allocation (command → four coil currents) → duties (coil calibration)
          → SET over the serial link → one dataset row

*Timing.* The controller's sample time is the frame's own timestamp (camera
clock), so a dropped frame simply gives a longer step. The loop latency is
measured on the host clock from the frame's arrival to the return of
``set_duties`` (the SET written and acknowledged by the firmware: an upper
bound of "frame arrival → SET written"); ``compute_s`` is the part up to the
SET handed to the link. Both, the arrival period
(its spread is the jitter) and the camera's dropped-frame count go into every
row and their summary (p50/p99 latency, jitter, drops) into ``meta.json``.

*Coasting and loss.* A frame without a detection is a predict-only tracker step
and the controller acts on the prediction; until the tracker holds a first
estimate the coils stay off; when no detection came for longer
than ``LoopConfig.lost_limit_s`` the loop switches the coils off and ends with
outcome ``"lost"``.

*Coils off on every way out.* The loop sends STOP on the normal end, on any
exception (the run is ``"aborted"`` and the exception propagates), on Ctrl-C
(``"interrupted"``) and on SIGTERM (``"terminated"``, via a handler installed
for the duration of the run when it runs in the main thread). If the link
itself failed, STOP cannot be sent: the firmware's host-silence watchdog
switches the coils off, and the metadata says so (``coils_off``).

Outcomes: ``"reached"`` (held within ``goal_tolerance`` of the goal for
``settle_s`` after the reference ended), ``"timeout"``, ``"lost"``,
``"diverged"`` (the estimate farther than ``max_error`` from the reference:
coils off),
``"camera_ended"``, ``"aborted"``, ``"interrupted"``, ``"terminated"``.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from magcarrier.rig.cameras import Camera, Frame
from magcarrier.rig.coil_calibration import CoilCalibration
from magcarrier.rig.dataset import Recorder
from magcarrier.validation import require_positive
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "OUTCOMES",
    "ControlLoop",
    "Estimate",
    "LoopConfig",
    "LoopResult",
    "Terminated",
    "latency_summary",
    "stop_on_signals",
]

OUTCOMES = (
    "reached",
    "timeout",
    "lost",
    "diverged",
    "camera_ended",
    "aborted",
    "interrupted",
    "terminated",
)


class Terminated(BaseException):
    """Raised in the main thread by the SIGTERM handler of :func:`stop_on_signals`."""


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` while the block runs (main thread only).

    Ctrl-C already raises :class:`KeyboardInterrupt`. Outside the main thread
    (where Python cannot install handlers) the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _handler(signum: int, frame: Any) -> None:
        raise Terminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, _handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass(frozen=True)
class LoopConfig:
    """Parameters of the control loop.

    Parameters
    ----------
    lost_limit_s : float
        Longest time without a detection before the coils go off, s.
    goal_tolerance : float
        Distance to the goal that counts as arrived, m.
    settle_s : float
        Time the estimate must stay within ``goal_tolerance`` after the
        reference has ended, s.
    timeout_after_end_s : float
        Give up (``"timeout"``) this long after the reference ended, s.
    max_duration_s : float or None
        Hard limit on the run's length (camera time), s.
    frame_timeout_s : float
        Longest wait for a frame before the camera counts as failed, s.
    max_error : float or None
        Tracking error that ends the run as ``"diverged"`` with the coils off, m.
    save_frames : bool
        Keep every frame in the dataset (large; off by default).
    """

    lost_limit_s: float = 1.0
    goal_tolerance: float = 30e-6
    settle_s: float = 1.0
    timeout_after_end_s: float = 15.0
    max_duration_s: float | None = None
    frame_timeout_s: float = 2.0
    max_error: float | None = 500e-6
    save_frames: bool = False

    def __post_init__(self) -> None:
        require_positive("lost_limit_s", self.lost_limit_s)
        require_positive("goal_tolerance", self.goal_tolerance)
        require_positive("settle_s", self.settle_s, allow_zero=True)
        require_positive("timeout_after_end_s", self.timeout_after_end_s, allow_zero=True)
        if self.max_duration_s is not None:
            require_positive("max_duration_s", self.max_duration_s)
        require_positive("frame_timeout_s", self.frame_timeout_s)
        if self.max_error is not None:
            require_positive("max_error", self.max_error)


@dataclass(frozen=True)
class Estimate:
    """What the loop needs from a tracker step: position (2,) m, velocity (2,) m/s, lost flag."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    lost: bool = False


class Link(Protocol):
    """The part of :class:`magcarrier.rig.link.FirmwareLink` the loop uses."""

    def set_duties(self, duties: Any) -> Any: ...

    def stop(self) -> Any: ...


@dataclass
class LoopResult:
    """How a run ended.

    Attributes
    ----------
    outcome : str
        One of :data:`OUTCOMES`.
    frames : int
        Rows recorded (frames processed).
    path : Path or None
        The dataset folder, if a recorder was given.
    summary : dict
        Latency (p50/p99/max, s), jitter (s), dropped frames, final error (m).
    error : str or None
        The error that ended the run, if any.
    exception : BaseException or None
        That error itself.
    """

    outcome: str
    frames: int
    path: Path | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    exception: BaseException | None = field(default=None, repr=False)


def latency_summary(latency_s: NDArray[np.float64], period_s: NDArray[np.float64]) -> dict:
    """Summary statistics of a run's timing.

    Parameters
    ----------
    latency_s : ndarray, shape (n,)
        Frame arrival → SET written, s.
    period_s : ndarray, shape (n,)
        Time between successive frame arrivals, s (NaN for the first).

    Returns
    -------
    dict
        ``latency_p50_s``, ``latency_p99_s``, ``latency_max_s``,
        ``period_mean_s``, ``jitter_s`` (standard deviation of the period).
    """
    lat = np.asarray(latency_s, dtype=float)
    lat = lat[np.isfinite(lat)]
    per = np.asarray(period_s, dtype=float)
    per = per[np.isfinite(per)]
    out: dict[str, float | None] = {
        "latency_p50_s": None,
        "latency_p99_s": None,
        "latency_max_s": None,
        "period_mean_s": None,
        "jitter_s": None,
    }
    if lat.size:
        p50, p99 = np.percentile(lat, [50, 99])
        out.update(
            latency_p50_s=float(p50), latency_p99_s=float(p99), latency_max_s=float(lat.max())
        )
    if per.size:
        out.update(period_mean_s=float(per.mean()), jitter_s=float(per.std()))
    return out


def _p99(values: list[float]) -> float | None:
    return float(np.percentile(values, 99)) if values else None


Detector = Callable[[NDArray[np.uint8], NDArray[np.float64] | None], Any]
"""``detector(image, prediction_px (2,) or None) -> Detection | None`` (``.x``, ``.y``, ``.radius``, ``.quality``)."""

Tracker = Callable[[float, NDArray[np.float64] | None], Estimate]
"""``tracker(t_s, measured xy (2,) m or None) -> Estimate``. A tracker that also has
``commanded(currents (4,) A, xy (2,) m)`` is told, after each SET, the currents the
loop sent (zeros after a STOP) and the estimate they were computed at, so that it
can drive its next prediction with the commanded force
(:class:`magcarrier.rig.session.TrackerAdapter`)."""

Allocator = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
"""``allocator(command (2,), position (2,) m) -> currents (4,) A``."""


class ControlLoop:
    """One run of the rig's closed loop (see the module docstring).

    Parameters
    ----------
    camera : Camera
        Frame source (live, replayed or simulated).
    link : Link
        Serial link to the firmware (``set_duties``, ``stop``).
    detector : callable
        See :data:`Detector`.
    to_world, to_pixels : callable
        Image ↔ reservoir mapping, ``(..., 2)`` px ↔ ``(..., 2)`` m (a
        :class:`magcarrier.vision.pixel_calibration.Calibration`'s methods).
    tracker : callable
        See :data:`Tracker`.
    reference : callable
        ``reference(t_s) -> (position (2,) m, velocity (2,) m/s)``
        (a :class:`magcarrier.planning.trajectory.Trajectory`'s ``at``).
    reference_duration : float
        End of the reference, s.
    goal : array_like, shape (2,)
        Target position, m.
    controller : Controller
        PID, NPID or A-NPID parameters; run with batch shape (2,) (x, y).
    allocator : callable
        See :data:`Allocator`.
    coils : CoilCalibration, optional
        Currents → duties (default :class:`CoilCalibration()`).
    config : LoopConfig, optional
        Limits and tolerances (default :class:`LoopConfig()`).
    recorder : Recorder, optional
        Where rows and the run's outcome go.
    on_status : callable, optional
        Called with each row (a dict) after it is recorded (live status line).
    """

    def __init__(
        self,
        *,
        camera: Camera,
        link: Link,
        detector: Detector,
        to_world: Callable[[Any], NDArray[np.float64]],
        to_pixels: Callable[[Any], NDArray[np.float64]],
        tracker: Tracker,
        reference: Callable[[float], tuple[Any, Any]],
        reference_duration: float,
        goal: Any,
        controller: Any,
        allocator: Allocator,
        coils: CoilCalibration | None = None,
        config: LoopConfig | None = None,
        recorder: Recorder | None = None,
        on_status: Callable[[Mapping[str, Any]], None] | None = None,
    ) -> None:
        self.camera = camera
        self.link = link
        self.detector = detector
        self.to_world = to_world
        self.to_pixels = to_pixels
        self.tracker = tracker
        self.reference = reference
        self.reference_duration = require_positive(
            "reference_duration", reference_duration, allow_zero=True
        )
        self.goal = require_point("goal", goal, "m")
        self.controller = controller
        self.allocator = allocator
        self.coils = coils if coils is not None else CoilCalibration()
        self.config = config if config is not None else LoopConfig()
        self.recorder = recorder
        self.on_status = on_status
        self._latency: list[float] = []
        self._compute: list[float] = []
        self._cpu: list[float] = []
        self._period: list[float] = []

    # -- one frame ---------------------------------------------------------------------
    def _step(self, frame: Frame, ctx: dict[str, Any]) -> dict[str, Any]:
        cpu0 = time.thread_time()
        if ctx["t0"] is None:
            ctx["t0"] = frame.t
        t = frame.t - ctx["t0"]
        prediction_px = None
        if ctx["estimate"] is not None and not ctx["estimate"].lost:
            prediction_px = np.asarray(self.to_pixels(ctx["estimate"].position), dtype=float)
        det = self.detector(frame.image, prediction_px)
        xy = None
        row: dict[str, Any] = {"t_s": t, "frame_index": frame.index, "found": det is not None}
        if det is not None:
            xy = np.asarray(self.to_world(np.array([det.x, det.y], dtype=float)), dtype=float)
            row.update(
                det_x_px=det.x,
                det_y_px=det.y,
                det_radius_px=det.radius,
                det_quality=getattr(det, "quality", None),
                det_x_m=xy[0],
                det_y_m=xy[1],
            )
            ctx["last_seen"] = t
        est = self.tracker(t, xy)
        ctx["estimate"] = est
        ref, _ = self.reference(t)
        ref = np.asarray(ref, dtype=float)
        pos = np.asarray(est.position, dtype=float)
        dt = t - ctx["t_prev"] if ctx["t_prev"] is not None else 1.0 / self.camera.fps
        ctx["t_prev"] = t
        if dt <= 0:
            dt = 1.0 / self.camera.fps
        if np.all(np.isfinite(pos)):
            ctx["state"], u = self.controller.step(ctx["state"], ref, pos, dt)
            u = np.asarray(u, dtype=float)
            currents = np.asarray(self.allocator(u, pos), dtype=float).reshape(4)
        else:  # no track yet: coils off (the SET of zeros keeps the watchdog fed)
            u, currents = np.zeros(2), np.zeros(4)
        duties = self.coils.duties(currents)
        ready = time.perf_counter()
        cpu = time.thread_time() - cpu0
        err = float(np.hypot(*(ref - pos)))
        limit = self.config.max_error
        if limit is not None and err > limit:  # NaN (no track yet) compares False
            ctx["diverged"] = True
        if ctx["diverged"] or t - ctx["last_seen"] > self.config.lost_limit_s:
            ctx["lost"] = not ctx["diverged"]
            currents = np.zeros(4)
            duties = np.zeros(4)
            self.link.stop()
        else:
            self.link.set_duties(duties)
        done = time.perf_counter()
        notify = getattr(self.tracker, "commanded", None)
        if notify is not None:  # after the SET: the force-driven tracker's next prediction
            notify(self.coils.currents(duties), pos)
        latency = done - frame.arrival
        period = (
            frame.arrival - ctx["arrival_prev"] if ctx["arrival_prev"] is not None else math.nan
        )
        ctx["arrival_prev"] = frame.arrival
        self._latency.append(latency)
        self._compute.append(ready - frame.arrival)
        self._cpu.append(cpu)
        self._period.append(period)
        st = ctx["state"]
        row.update(
            dropped_frames=self.camera.dropped,
            est_x_m=pos[0],
            est_y_m=pos[1],
            est_vx_m_s=float(np.asarray(est.velocity)[0]),
            est_vy_m_s=float(np.asarray(est.velocity)[1]),
            lost=bool(est.lost),
            ref_x_m=ref[0],
            ref_y_m=ref[1],
            err_x_m=ref[0] - pos[0],
            err_y_m=ref[1] - pos[1],
            u_x=u[0],
            u_y=u[1],
            i_px_A=currents[0],
            i_mx_A=currents[1],
            i_py_A=currents[2],
            i_my_A=currents[3],
            duty_px=duties[0],
            duty_mx=duties[1],
            duty_py=duties[2],
            duty_my=duties[3],
            kp_x=st.kp_eff[0],
            ki_x=st.ki_eff[0],
            kd_x=st.kd_eff[0],
            kp_y=st.kp_eff[1],
            ki_y=st.ki_eff[1],
            kd_y=st.kd_eff[1],
            compute_s=ready - frame.arrival,
            cpu_s=cpu,
            latency_s=latency,
            period_s=period,
        )
        if frame.truth is not None:
            truth = np.asarray(frame.truth, dtype=float)
            row.update(truth_x_m=truth[0], truth_y_m=truth[1])
        ctx["t"] = t
        return row

    def _finished(self, ctx: dict[str, Any]) -> str | None:
        cfg = self.config
        t = ctx["t"]
        if ctx["diverged"]:
            return "diverged"
        if ctx["lost"]:
            return "lost"
        if t >= self.reference_duration:
            dist = float(np.hypot(*(np.asarray(ctx["estimate"].position) - self.goal)))
            if dist <= cfg.goal_tolerance and not ctx["estimate"].lost:
                if ctx["settled_since"] is None:
                    ctx["settled_since"] = t
                if t - ctx["settled_since"] >= cfg.settle_s:
                    return "reached"
            else:
                ctx["settled_since"] = None
            if t - self.reference_duration > cfg.timeout_after_end_s:
                return "timeout"
        if cfg.max_duration_s is not None and t >= cfg.max_duration_s:
            return "timeout"
        return None

    # -- the run -----------------------------------------------------------------------
    def run(self, *, raise_errors: bool = False) -> LoopResult:
        """Run until an outcome (see the module docstring); coils off on every way out.

        Parameters
        ----------
        raise_errors : bool
            Re-raise the exception that aborted the run (after the coils were
            switched off and the dataset closed) instead of returning it in
            :attr:`LoopResult.exception`.

        Returns
        -------
        LoopResult
            Ctrl-C and SIGTERM end the run as ``"interrupted"``/``"terminated"``;
            a link, camera or detector error as ``"aborted"``.
        """
        ctx: dict[str, Any] = {
            "t0": None,
            "t": 0.0,
            "t_prev": None,
            "arrival_prev": None,
            "estimate": None,
            "last_seen": 0.0,
            "lost": False,
            "diverged": False,
            "settled_since": None,
            "state": self.controller.init_state((2,)),
        }
        outcome = "aborted"
        error: BaseException | None = None
        frames = 0
        try:
            with stop_on_signals():
                while True:
                    frame = self.camera.read(self.config.frame_timeout_s)
                    if frame is None:
                        outcome = "camera_ended"
                        break
                    row = self._step(frame, ctx)
                    if self.recorder is not None:
                        self.recorder.write(row, frame.image if self.config.save_frames else None)
                    frames += 1
                    if self.on_status is not None:
                        self.on_status(row)
                    done = self._finished(ctx)
                    if done is not None:
                        outcome = done
                        break
        except KeyboardInterrupt:
            outcome = "interrupted"
        except Terminated:
            outcome = "terminated"
        except BaseException as err:
            outcome, error = "aborted", err
        coils_off = self._coils_off()
        summary = {
            **latency_summary(np.array(self._latency), np.array(self._period)),
            "compute_p99_s": _p99(self._compute),
            "cpu_p99_s": _p99(self._cpu),
            "dropped_frames": int(self.camera.dropped),
            "frames": frames,
        }
        rejected = getattr(self.tracker, "rejected", None)
        if rejected is not None:  # detections the tracker's gate rejected
            summary["tracker_rejected"] = int(rejected)
        if ctx["estimate"] is not None:
            summary["final_error_m"] = float(
                np.hypot(*(np.asarray(ctx["estimate"].position) - self.goal))
            )
        err_text = None if error is None else f"{type(error).__name__}: {error}"
        path = None
        if self.recorder is not None:
            path = self.recorder.close(
                outcome, error=err_text, coils_off=coils_off, summary=summary
            )
        result = LoopResult(outcome, frames, path, summary, err_text, error)
        if error is not None and raise_errors:
            raise error
        return result

    def _coils_off(self) -> str:
        """Send STOP; return who switched the coils off (``"host"`` or ``"firmware watchdog"``)."""
        try:
            self.link.stop()
        except Exception:
            return "firmware watchdog"
        return "host"
