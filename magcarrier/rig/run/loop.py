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

*Every event on record.* After each frame the loop takes the link's own events
(retries, timeouts, NAKs, stale or bad replies, BOOT frames of a reset board:
:meth:`magcarrier.rig.link.link.FirmwareLink.drain_events`). Before each frame's SET
it notes a host stall (two commands that started further apart than the firmware's
watchdog timeout; judged before the SET, so that a run the stall aborts keeps it on
record), and every
``LoopConfig.status_period_s`` polls the firmware's STATUS: a rise of its
watchdog-trip or bad-frame counters, or a drop of its uptime (a reset), is an event.
The poll runs in a thread of its own (:class:`StatusPoller`), asked for at the end of
a frame (its SET sent, its row recorded), when the board and the serial line are idle
until the next frame; its answer is taken at a later frame. The control thread never
waits for a STATUS reply (at worst a SET queues behind a poll still in flight, on the
link's lock, for one reply timeout). STOP does not queue behind a poll: the frame that
ends the run asks for none, and the poller is closed before STOP is sent (a poll still
in flight from an earlier frame is waited for, at most the link's reply timeout + 0.5 s,
as STOP would wait for the link's lock anyway; Ctrl-C during that wait sends STOP at
once); its answer and one last poll are recorded after STOP.
Events go to the dataset's events table (:data:`magcarrier.rig.run.dataset.EVENT_COLUMNS`)
with the frame's time, and their counts per kind into the summary.

Outcomes: ``"reached"`` (held within ``goal_tolerance`` of the goal for
``settle_s`` after the reference ended, the coils never off unexpectedly),
``"reached_with_faults"`` (the same, but a watchdog trip or a firmware reset switched
the coils off during the run), ``"timeout"``, ``"lost"``,
``"diverged"`` (the estimate farther than ``max_error`` from the reference:
coils off),
``"camera_ended"``, ``"aborted"``, ``"interrupted"``, ``"terminated"``.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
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

from magcarrier.exceptions import Terminated
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.rig.link.link import LinkError
from magcarrier.rig.run.cameras import Camera, Frame
from magcarrier.rig.run.dataset import Recorder
from magcarrier.validation import require_positive
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "COILS_OFF_EVENTS",
    "OUTCOMES",
    "ControlLoop",
    "Estimate",
    "LoopConfig",
    "LoopResult",
    "StatusPoller",
    "Terminated",
    "latency_summary",
    "stop_on_signals",
]

OUTCOMES = (
    "reached",
    "reached_with_faults",
    "timeout",
    "lost",
    "diverged",
    "camera_ended",
    "aborted",
    "interrupted",
    "terminated",
)


COILS_OFF_EVENTS = frozenset({"watchdog_trip", "firmware_reset", "boot"})
"""Event kinds that mean the coils went off without the loop asking."""

_COIL_KEYS = ("px", "mx", "py", "my")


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
    status_period_s : float
        Host time between STATUS polls of the firmware during the run, s (a link
        without ``status()`` is not polled).
    """

    lost_limit_s: float = 1.0
    goal_tolerance: float = 30e-6
    settle_s: float = 1.0
    timeout_after_end_s: float = 15.0
    max_duration_s: float | None = None
    frame_timeout_s: float = 2.0
    max_error: float | None = 500e-6
    save_frames: bool = False
    status_period_s: float = 0.25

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
        require_positive("status_period_s", self.status_period_s)


@dataclass
class _RunState:
    """What the loop carries from one frame to the next."""

    state: Any
    t0: float | None = None
    t: float = 0.0
    t_prev: float | None = None
    arrival_prev: float | None = None
    last_period: float = math.nan
    last_command: float | None = None
    frame_index: int | None = None
    estimate: Estimate | None = None
    last_seen: float = 0.0
    lost: bool = False
    diverged: bool = False
    settled_since: float | None = None
    status: Any = None
    polled: float = -math.inf
    polls: int = 0
    events: dict[str, int] = field(default_factory=dict)
    coils_went_off: bool = False


def _poller(link: Any) -> Callable[[], Any] | None:
    """The link's ``status`` as a single-attempt poll (``retries=0`` where it takes it)."""
    status = getattr(link, "status", None)
    if not callable(status):
        return None
    try:
        takes_retries = "retries" in inspect.signature(status).parameters
    except (TypeError, ValueError):
        takes_retries = False
    return functools.partial(status, retries=0) if takes_retries else status


class StatusPoller:
    """Firmware STATUS polls in a thread of their own, off the control path.

    The control thread calls :meth:`request` (returns at once; ignored while a poll is in
    flight) and, at later frames, :meth:`take` (the finished poll's answer, or ``None``);
    :meth:`close` at the end. Only one thread (the control thread) may call these three.

    Parameters
    ----------
    poll : callable
        ``poll() -> Status``; may raise (the exception is handed back by :meth:`take`).
    """

    def __init__(self, poll: Callable[[], Any]) -> None:
        self._poll = poll
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        self._result: tuple[Any, BaseException | None] | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="status-poll", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                closed = self._closed
            if closed:  # a poll asked for but not started yet is never started
                self._idle.set()
                return
            try:
                out: tuple[Any, BaseException | None] = (self._poll(), None)
            except Exception as err:
                out = (None, err)
            with self._lock:
                self._result = out
            self._idle.set()

    def request(self) -> bool:
        """Start a poll in the poller's thread; returns at once.

        Returns
        -------
        bool
            True if a poll was started; False (nothing started) while a poll is in
            flight, while the answer of the last one has not been taken, or after
            :meth:`close`.
        """
        with self._lock:
            if not self._idle.is_set() or self._result is not None or self._closed:
                return False
            self._idle.clear()
        self._wake.set()
        return True

    def take(self) -> tuple[Any, BaseException | None] | None:
        """The answer of the finished poll, once (a second call returns None).

        Returns
        -------
        tuple or None
            ``(status, None)`` if the poll answered, ``(None, error)`` if it raised
            ``error`` (an :class:`Exception`); None if no poll finished since the last
            call (none started, or one still in flight).
        """
        with self._lock:
            out, self._result = self._result, None
        return out

    @property
    def in_flight(self) -> bool:
        """Whether a poll was started and has not answered yet."""
        return not self._idle.is_set()

    def close(self, timeout_s: float = 1.0) -> tuple[Any, BaseException | None] | None:
        """Start no more polls, wait for the one in flight, stop the thread.

        A poll asked for whose thread has not started it yet is not started. When
        :meth:`close` returns, no poll is running unless one was still in flight after
        ``timeout_s`` (then :attr:`in_flight` stays True and the thread, a daemon, is
        left to it).

        Parameters
        ----------
        timeout_s : float
            Longest wait for a poll in flight, s.

        Returns
        -------
        tuple or None
            The answer not taken yet, as :meth:`take` returns it.
        """
        with self._lock:
            self._closed = True
        self._wake.set()
        if self._idle.wait(timeout_s):  # a hung poll's thread cannot end: do not wait twice
            self._thread.join(timeout_s)
        return self.take()


def _status_dict(st: Any) -> dict[str, Any]:
    """A firmware :class:`~magcarrier.rig.link.link.Status` as JSON-ready numbers."""
    return {
        "uptime_s": float(st.uptime_s),
        "watchdog_trips": int(st.watchdog_trips),
        "bad_frames": int(st.bad_frames),
        "flags": int(st.flags),
        "reset_cause": int(st.reset_cause),
        "watchdog_timeout_s": float(st.watchdog_timeout_s),
    }


@dataclass(frozen=True)
class Estimate:
    """What the loop needs from a tracker step: position (2,) m, velocity (2,) m/s, lost flag."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    lost: bool = False


class Link(Protocol):
    """The part of :class:`magcarrier.rig.link.link.FirmwareLink` the loop uses."""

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
        Latency (p50/p99/max, s), jitter (s), dropped frames, final error (m); the
        control thread's CPU time per frame up to the SET (``cpu_p99_s``) and for the
        whole frame (``cpu_frame_p50_s``, ``cpu_frame_p99_s``: the SET, the row, the
        events and ``on_status`` too), s.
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
(:class:`magcarrier.rig.run.session.TrackerAdapter`)."""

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
        See :data:`Detector`. One with a ``warm_up()`` method (e.g.
        :class:`magcarrier.vision.tracker.ParticleFollower`) is warmed up before the run.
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
        self._cpu_frame: list[float] = []  # the whole frame's work, the SET and the row too
        self._period: list[float] = []
        self._status = _poller(link)
        self._poller: StatusPoller | None = None

    # -- one frame, in stages -------------------------------------------------------------
    def _step(self, frame: Frame, run: _RunState) -> dict[str, Any]:
        """One frame: clock → sense → track → control → guard → actuate → row."""
        cpu0 = time.thread_time()
        t, dt = self._clock(frame, run)
        run.t, run.frame_index = t, frame.index  # the frame its events are stamped with
        row: dict[str, Any] = {"t_s": t, "frame_index": frame.index}
        xy = self._sense(frame, run, t, row)
        est = self.tracker(t, xy)
        run.estimate = est
        ref, pos, u, currents = self._control(t, dt, est, run)
        duties = self.coils.duties(currents)
        ready = time.perf_counter()
        cpu = time.thread_time() - cpu0
        safe = self._guard(t, ref, pos, run)
        self._judge_silence(run, time.perf_counter())
        currents, duties = self._actuate(safe, currents, duties)
        done = time.perf_counter()
        notify = getattr(self.tracker, "commanded", None)
        if notify is not None:  # after the SET: the force-driven tracker's next prediction
            notify(self.coils.currents(duties), pos)
        row.update(self._timing(frame, run, ready, done, cpu))
        row.update(self._state_columns(run, est, ref, pos, u, currents, duties))
        if frame.truth is not None:
            truth = np.asarray(frame.truth, dtype=float)
            row.update(truth_x_m=truth[0], truth_y_m=truth[1])
        return row

    def _clock(self, frame: Frame, run: _RunState) -> tuple[float, float]:
        """Run time of the frame (camera clock, s) and the controller's step since the last."""
        if run.t0 is None:
            run.t0 = frame.t
        t = frame.t - run.t0
        dt = t - run.t_prev if run.t_prev is not None else 1.0 / self.camera.fps
        run.t_prev = t
        return t, (dt if dt > 0 else 1.0 / self.camera.fps)

    def _sense(
        self, frame: Frame, run: _RunState, t: float, row: dict[str, Any]
    ) -> NDArray[np.float64] | None:
        """Detect the particle (near the tracker's prediction); its position in m, or None."""
        prediction_px = None
        if run.estimate is not None and not run.estimate.lost:
            prediction_px = np.asarray(self.to_pixels(run.estimate.position), dtype=float)
        det = self.detector(frame.image, prediction_px)
        row["found"] = det is not None
        if det is None:
            return None
        xy = np.asarray(self.to_world(np.array([det.x, det.y], dtype=float)), dtype=float)
        row.update(
            det_x_px=det.x,
            det_y_px=det.y,
            det_radius_px=det.radius,
            det_quality=getattr(det, "quality", None),
            det_x_m=xy[0],
            det_y_m=xy[1],
        )
        run.last_seen = t
        return xy

    def _control(
        self, t: float, dt: float, est: Estimate, run: _RunState
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Reference, estimate, controller output and coil currents (zeros without a track)."""
        ref, _ = self.reference(t)
        ref = np.asarray(ref, dtype=float)
        pos = np.asarray(est.position, dtype=float)
        if np.all(np.isfinite(pos)):
            run.state, u = self.controller.step(run.state, ref, pos, dt)
            u = np.asarray(u, dtype=float)
            currents = np.asarray(self.allocator(u, pos), dtype=float).reshape(4)
        else:  # no track yet: coils off (the SET of zeros keeps the watchdog fed)
            u, currents = np.zeros(2), np.zeros(4)
        return ref, pos, u, currents

    def _guard(
        self, t: float, ref: NDArray[np.float64], pos: NDArray[np.float64], run: _RunState
    ) -> bool:
        """False when the coils must go off: diverged, or no detection for too long."""
        err = float(np.hypot(*(ref - pos)))
        limit = self.config.max_error
        if limit is not None and err > limit:  # NaN (no track yet) compares False
            run.diverged = True
        if run.diverged or t - run.last_seen > self.config.lost_limit_s:
            run.lost = not run.diverged
            return False
        return True

    def _actuate(
        self, safe: bool, currents: NDArray[np.float64], duties: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """SET the duties, or STOP when not ``safe``; the currents and duties really sent."""
        if not safe:
            self.link.stop()
            return np.zeros(4), np.zeros(4)
        self.link.set_duties(duties)
        return currents, duties

    def _timing(
        self, frame: Frame, run: _RunState, ready: float, done: float, cpu: float
    ) -> dict[str, float]:
        """Timing columns of the row (and their running lists for the summary)."""
        latency = done - frame.arrival
        period = frame.arrival - run.arrival_prev if run.arrival_prev is not None else math.nan
        run.arrival_prev = frame.arrival
        self._latency.append(latency)
        self._compute.append(ready - frame.arrival)
        self._cpu.append(cpu)
        self._period.append(period)
        run.last_period = period
        return {
            "compute_s": ready - frame.arrival,
            "cpu_s": cpu,
            "latency_s": latency,
            "period_s": period,
        }

    def _state_columns(
        self,
        run: _RunState,
        est: Estimate,
        ref: NDArray[np.float64],
        pos: NDArray[np.float64],
        u: NDArray[np.float64],
        currents: NDArray[np.float64],
        duties: NDArray[np.float64],
    ) -> dict[str, Any]:
        """Estimate, reference, error, command, currents, duties and gains of the row."""
        st = run.state
        vel = np.asarray(est.velocity, dtype=float)
        return {
            "dropped_frames": self.camera.dropped,
            "est_x_m": pos[0],
            "est_y_m": pos[1],
            "est_vx_m_s": float(vel[0]),
            "est_vy_m_s": float(vel[1]),
            "lost": bool(est.lost),
            "ref_x_m": ref[0],
            "ref_y_m": ref[1],
            "err_x_m": ref[0] - pos[0],
            "err_y_m": ref[1] - pos[1],
            "u_x": u[0],
            "u_y": u[1],
            **{f"i_{k}_A": currents[n] for n, k in enumerate(_COIL_KEYS)},
            **{f"duty_{k}": duties[n] for n, k in enumerate(_COIL_KEYS)},
            **{
                f"{g}_{a}": getattr(st, f"{g}_eff")[n]
                for n, a in enumerate("xy")
                for g in ("kp", "ki", "kd")
            },
        }

    # -- events: the firmware's status and the link's faults --------------------------------
    def _event(self, run: _RunState, kind: str, detail: str, count: int = 1) -> None:
        run.events[kind] = run.events.get(kind, 0) + count
        if kind in COILS_OFF_EVENTS:
            run.coils_went_off = True
        if self.recorder is not None:
            t = None if run.t0 is None else run.t
            self.recorder.write_event(kind, detail, t_s=t, frame_index=run.frame_index, count=count)

    def _judge_silence(self, run: _RunState, now: float) -> None:
        """Just before a frame's command (``now``, ``time.perf_counter`` s): a host stall if
        the previous command started longer ago than the board's watchdog timeout.

        Consecutive starts bound every moment of the run, so a stall anywhere (waiting for
        the previous reply, for the frame, or in the frame's work) is in one interval; it is
        judged before the command, so that a run the command then aborts keeps it on record.
        """
        previous, run.last_command = run.last_command, now
        wd = None if run.status is None else run.status.watchdog_timeout_s
        if wd is None or previous is None:
            return
        gap = now - previous
        if gap > wd:
            self._event(
                run,
                "host_stall",
                f"{gap:.3f} s between the starts of two commands to the board, longer than "
                f"its watchdog's {wd:.3f} s (the watchdog_trip events say whether it tripped)",
            )

    def _watch(self, run: _RunState) -> None:
        """After a frame: record the link's faults and the answer of a STATUS poll that
        finished since the last frame."""
        self._drain(run)
        poller = self._poller
        if poller is None:
            return
        answer = poller.take()
        if answer is not None:
            self._polled(run, *answer)

    def _request_status(self, run: _RunState) -> None:
        """At the end of a frame that does not end the run: ask for a STATUS poll if one is
        due (``LoopConfig.status_period_s`` since the last)."""
        poller = self._poller
        now = time.monotonic()
        if (
            poller is not None
            and now - run.polled >= self.config.status_period_s
            and poller.request()
        ):
            run.polled = now  # the poll runs while the loop waits for the next frame

    def _polled(self, run: _RunState, st: Any, err: BaseException | None) -> None:
        """Record the answer of a STATUS poll (its events, or its failure)."""
        self._drain(run)
        if err is not None:  # the next SET reports a dead link; here, only note it
            self._event(run, "link_error", f"STATUS poll failed: {' '.join(str(err).split())}")
            return
        run.polls += 1
        self._compare_status(run, st)
        run.status = st

    def _drain(self, run: _RunState) -> None:
        """Record the link's own events (retries, timeouts, NAKs …) since the last call."""
        drain = getattr(self.link, "drain_events", None)
        if drain is not None:
            for kind, count, detail in drain():
                self._event(run, kind, detail, count)

    def _compare_status(self, run: _RunState, st: Any) -> None:
        """Events from the change between the previous status and ``st``."""
        prev = run.status
        if prev is None:
            return
        if st.uptime_s < prev.uptime_s:
            self._event(
                run,
                "firmware_reset",
                f"firmware uptime went from {prev.uptime_s:.3f} s to {st.uptime_s:.3f} s "
                f"(reset cause {st.reset_cause}): the coils were off",
            )
            return  # counters restarted from zero
        trips = st.watchdog_trips - prev.watchdog_trips
        if trips > 0:
            self._event(
                run,
                "watchdog_trip",
                f"the host-silence watchdog ({st.watchdog_timeout_s:.3f} s) switched the coils "
                f"off {trips} time(s) since the last poll (total {st.watchdog_trips})",
                trips,
            )
        bad = st.bad_frames - prev.bad_frames
        if bad > 0:
            self._event(run, "bad_frames", f"the board rejected {bad} frame(s)", bad)

    # -- the run -----------------------------------------------------------------------
    def _finished(self, run: _RunState) -> str | None:
        cfg = self.config
        t = run.t
        if run.diverged:
            return "diverged"
        if run.lost:
            return "lost"
        if t >= self.reference_duration:
            dist = float(np.hypot(*(np.asarray(run.estimate.position) - self.goal)))
            if dist <= cfg.goal_tolerance and not run.estimate.lost:
                if run.settled_since is None:
                    run.settled_since = t
                if t - run.settled_since >= cfg.settle_s:
                    return "reached"
            else:
                run.settled_since = None
            if t - self.reference_duration > cfg.timeout_after_end_s:
                return "timeout"
        if cfg.max_duration_s is not None and t >= cfg.max_duration_s:
            return "timeout"
        return None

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
            a link, camera or detector error as ``"aborted"``; a run that would
            have been ``"reached"`` but during which the coils went off unexpectedly
            (watchdog trip, firmware reset) as ``"reached_with_faults"``.
        """
        run = _RunState(state=self.controller.init_state((2,)))
        warm_up = getattr(self.detector, "warm_up", None)
        if callable(warm_up):  # one-time costs before the first frame, not during it
            warm_up()
        drain = getattr(self.link, "drain_events", None)
        if drain is not None:
            drain()  # events of opening the link (boot-time pings) are not the run's
        if self._status is not None:
            try:
                run.status = self._status()
                run.polled = time.monotonic()
            except Exception as err:
                self._event(run, "link_error", f"STATUS before the run failed: {err}")
        outcome = "aborted"
        error: BaseException | None = None
        frames = 0
        if self._status is not None:
            self._poller = StatusPoller(self._status)
        try:
            with stop_on_signals():
                while True:
                    frame = self.camera.read(self.config.frame_timeout_s)
                    if frame is None:
                        outcome = "camera_ended"
                        break
                    cpu0 = time.thread_time()
                    row = self._step(frame, run)
                    if self.recorder is not None:
                        self.recorder.write(row, frame.image if self.config.save_frames else None)
                    frames += 1
                    self._watch(run)
                    if self.on_status is not None:
                        self.on_status(row)
                    done = self._finished(run)
                    if done is None:  # the last frame asks for no poll: STOP comes next
                        self._request_status(run)
                    self._cpu_frame.append(time.thread_time() - cpu0)
                    if done is not None:
                        outcome = done
                        break
        except KeyboardInterrupt:
            outcome = "interrupted"
        except Terminated:
            outcome = "terminated"
        except BaseException as err:
            outcome, error = "aborted", err
            if isinstance(err, LinkError):  # the link died (NakError included): on record too
                self._event(run, "link_error", " ".join(f"run aborted: {err}".split()))
        answer, hung = self._close_poller()  # STOP must not queue behind a poll
        coils_off = self._coils_off()
        self._final_status(run, answer, hung)
        if outcome == "reached" and run.coils_went_off:
            outcome = "reached_with_faults"
        summary = {
            **latency_summary(np.array(self._latency), np.array(self._period)),
            "compute_p99_s": _p99(self._compute),
            "cpu_p99_s": _p99(self._cpu),
            "cpu_frame_p50_s": float(np.median(self._cpu_frame)) if self._cpu_frame else None,
            "cpu_frame_p99_s": _p99(self._cpu_frame),
            "dropped_frames": int(self.camera.dropped),
            "frames": frames,
            "events": dict(run.events),
            "status_polls": run.polls,
        }
        rejected = getattr(self.tracker, "rejected", None)
        if rejected is not None:  # detections the tracker's gate rejected
            summary["tracker_rejected"] = int(rejected)
        if run.estimate is not None:
            summary["final_error_m"] = float(
                np.hypot(*(np.asarray(run.estimate.position) - self.goal))
            )
        err_text = None if error is None else f"{type(error).__name__}: {error}"
        path = None
        if self.recorder is not None:
            extra = {} if run.status is None else {"firmware_status_end": _status_dict(run.status)}
            path = self.recorder.close(
                outcome, error=err_text, coils_off=coils_off, summary=summary, **extra
            )
        result = LoopResult(outcome, frames, path, summary, err_text, error)
        if error is not None and raise_errors:
            raise error
        return result

    def _close_poller(self) -> tuple[tuple[Any, BaseException | None] | None, bool]:
        """Close the poller (before STOP): the answer not taken yet, and whether a poll
        was still in flight after the link's timeout (the board did not answer)."""
        if self._poller is None:
            return None, False
        poller, self._poller = self._poller, None
        try:
            answer = poller.close(self._link_timeout_s())
        except KeyboardInterrupt:  # Ctrl-C again while waiting: STOP now, no last poll
            return None, True
        return answer, poller.in_flight

    def _final_status(
        self, run: _RunState, answer: tuple[Any, BaseException | None] | None, hung: bool
    ) -> None:
        """After STOP: the last poll's ``answer`` (see :meth:`_close_poller`), then one last
        poll, so that trips since the last poll are on record (none if a poll ``hung``)."""
        if answer is not None:
            self._polled(run, *answer)
        self._drain(run)
        if hung or self._status is None or run.status is None:
            return
        try:
            st = self._status()
        except Exception:  # a dead link: the abort already says so
            self._drain(run)
            return
        self._drain(run)
        run.polls += 1
        self._compare_status(run, st)
        run.status = st

    def _link_timeout_s(self) -> float:
        """Longest a STATUS poll in flight may take: the link's reply timeout (else 1 s) + 0.5 s."""
        timeout = getattr(self.link, "timeout", None)
        return (float(timeout) if isinstance(timeout, int | float) else 1.0) + 0.5

    def _coils_off(self) -> str:
        """Send STOP; return who switched the coils off (``"host"`` or ``"firmware watchdog"``)."""
        try:
            self.link.stop()
        except Exception:
            return "firmware watchdog"
        return "host"
