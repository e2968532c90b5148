"""The calibration protocol: single-coil pulses at a few positions, run by the ordinary loop.

``magcarrier rig calibrate`` runs this protocol through the same
:class:`~magcarrier.rig.run.loop.ControlLoop`, link and :class:`~magcarrier.rig.run.dataset.Recorder`
as ``rig run``; the duty cap and the firmware's watchdog stay in force. The particle
is brought (closed loop, the rig's PID) to each of ``positions`` in turn; there each
coil is pulsed alone at each of ``currents`` for ``pulse_s`` (open loop: the
controller's output is replaced by the pulse's signed axis current, which the
``"paper"`` allocation hands to that coil), then the PID brings the particle back
during ``settle_s``. The camera tracks the particle throughout; the dataset's
``meta.json`` says ``kind: calibration`` and holds the protocol
(:meth:`CalibrationProtocol.to_dict`); :mod:`magcarrier.rig.calibration.plant_fit` fits the plant
from it.

Order of coils ``(+x, −x, +y, −y)``: coil 0 pulls toward +x, so its pulse is the axis
command ``u = (+I, 0)``, coil 1's ``(−I, 0)``, coil 2's ``(0, +I)``, coil 3's ``(0, −I)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import ParameterError, require, require_positive

__all__ = [
    "KIND",
    "CalibrationProtocol",
    "DetectionTracker",
    "ProtocolController",
    "ProtocolState",
    "calibration_loop_config",
]

KIND = "calibration"
"""``meta.json``'s ``kind`` of a calibration dataset."""

_AXIS_COMMAND = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
"""Signed axis command of a unit pulse of each coil (+x, −x, +y, −y)."""


def _positions(value: Any) -> tuple[tuple[float, float], ...]:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("positions", value, "points (n, 2) in m") from None
    require(
        p.ndim == 2 and p.shape[1] == 2 and p.shape[0] >= 1 and bool(np.all(np.isfinite(p))),
        "positions",
        value,
        "at least one finite point (n, 2), m",
    )
    require(bool(np.all(np.abs(p) <= 3e-3)), "positions", value, "within ±3 mm of the centre")
    return tuple((float(x), float(y)) for x, y in p)


@dataclass(frozen=True)
class CalibrationProtocol:
    """Positions, currents and timings of the calibration pulses (safe defaults).

    Parameters
    ----------
    positions : array_like, shape (n, 2)
        Where the particle is held for its pulses, m, each within ±3 mm of the centre.
    currents : sequence of float
        Pulse currents, A, each in (0, 0.6] (the rig's output limit).
    pulse_s : float
        Length of one pulse, s, in (0, 2].
    settle_s : float
        Closed-loop hold after each pulse (the particle brought back), s, > 0.
    move_speed : float
        Speed of the reference between positions, m/s, > 0.
    lead_s : float
        Hold at the first position before the first pulse, s, >= 0.
    """

    positions: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (1.2e-3, 0.0),
        (0.0, 1.2e-3),
        (-1.2e-3, 0.0),
        (0.0, -1.2e-3),
    )
    currents: tuple[float, ...] = (0.15, 0.25)
    pulse_s: float = 0.5
    settle_s: float = 1.0
    move_speed: float = 0.8e-3
    lead_s: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions", _positions(self.positions))
        try:
            cur = np.asarray(self.currents, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError("currents", self.currents, "currents in A") from None
        require(
            cur.size >= 1 and bool(np.all(np.isfinite(cur) & (cur > 0) & (cur <= 0.6))),
            "currents",
            self.currents,
            "at least one current in (0, 0.6] A",
        )
        object.__setattr__(self, "currents", tuple(float(c) for c in cur))
        require(0 < self.pulse_s <= 2.0, "pulse_s", self.pulse_s, "in (0, 2] s")
        require_positive("settle_s", self.settle_s)
        require_positive("move_speed", self.move_speed)
        require_positive("lead_s", self.lead_s, allow_zero=True)

    # -- schedule ---------------------------------------------------------------------
    def pulses(self) -> dict[str, NDArray[np.float64]]:
        """The pulse table: ``t_on_s``, ``t_off_s``, ``coil`` (0-3), ``current_A``, ``x_m``, ``y_m``.

        Each array has shape (n_pulses,); times from the start of the run, s.
        """
        return self._schedule()[1]

    def reference(self) -> Any:
        """The reference trajectory (:class:`magcarrier.planning.trajectory.Trajectory`):
        holds at each position during its pulses, straight moves between positions."""
        from magcarrier.planning.trajectory import Trajectory

        knots = self._schedule()[0]
        t = np.array([k[0] for k in knots])
        p = np.array([k[1] for k in knots])
        v = np.zeros_like(p)
        dt = np.diff(t)
        moving = dt > 0
        seg = np.where(moving[:, None], np.diff(p, axis=0) / np.where(moving, dt, 1.0)[:, None], 0)
        v[:-1] = seg  # velocity on the segment that starts at the knot
        return Trajectory(t, p, v)

    def _schedule(self) -> tuple[list[tuple[float, NDArray[np.float64]]], dict[str, Any]]:
        knots: list[tuple[float, NDArray[np.float64]]] = []
        rows: list[tuple[float, float, int, float, float, float]] = []
        t = 0.0
        prev: NDArray[np.float64] | None = None
        for pos in self.positions:
            p = np.asarray(pos)
            if prev is None:
                knots.append((t, p))
                t += self.lead_s
            else:
                t += float(np.hypot(*(p - prev))) / self.move_speed
            knots.append((t, p))
            for coil in range(4):
                for cur in self.currents:
                    rows.append((t, t + self.pulse_s, coil, cur, p[0], p[1]))
                    t += self.pulse_s + self.settle_s
            knots.append((t, p))
            prev = p
        # back to the first position at the end (the run's goal)
        p0 = np.asarray(self.positions[0])
        if prev is not None and np.any(prev != p0):
            t += float(np.hypot(*(p0 - prev))) / self.move_speed
            knots.append((t, p0))
        # drop repeated times (a zero lead), keeping the later knot
        clean: list[tuple[float, NDArray[np.float64]]] = []
        for k in knots:
            if clean and k[0] <= clean[-1][0]:
                clean[-1] = k
            else:
                clean.append(k)
        arr = np.array(rows, dtype=float).reshape(-1, 6)
        table = {
            "t_on_s": arr[:, 0],
            "t_off_s": arr[:, 1],
            "coil": arr[:, 2].astype(int),
            "current_A": arr[:, 3],
            "x_m": arr[:, 4],
            "y_m": arr[:, 5],
        }
        return clean, table

    @property
    def duration_s(self) -> float:
        """Length of the schedule (the reference), s."""
        return float(self._schedule()[0][-1][0])

    @property
    def n_pulses(self) -> int:
        """Number of pulses."""
        return len(self.positions) * 4 * len(self.currents)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description for ``meta.json`` (SI units in the keys)."""
        return {
            "positions_m": [list(p) for p in self.positions],
            "currents_A": list(self.currents),
            "pulse_s": self.pulse_s,
            "settle_s": self.settle_s,
            "move_speed_m_s": self.move_speed,
            "lead_s": self.lead_s,
            "duration_s": self.duration_s,
            "n_pulses": self.n_pulses,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CalibrationProtocol:
        """Inverse of :meth:`to_dict`."""
        return cls(
            positions=d["positions_m"],
            currents=d["currents_A"],
            pulse_s=d["pulse_s"],
            settle_s=d["settle_s"],
            move_speed=d["move_speed_m_s"],
            lead_s=d["lead_s"],
        )


class ProtocolState(NamedTuple):
    """State of :class:`ProtocolController`: the inner PID's state, time, pulse index.

    ``kp_eff``, ``ki_eff``, ``kd_eff`` (the loop records them) are the inner PID's;
    zero during a pulse (open loop).
    """

    inner: Any
    t: float
    pulse: int
    kp_eff: NDArray[np.float64]
    ki_eff: NDArray[np.float64]
    kd_eff: NDArray[np.float64]


class ProtocolController:
    """The rig's PID between pulses, the protocol's pulse during one (a loop controller).

    Parameters
    ----------
    protocol : CalibrationProtocol
        The schedule.
    inner : PID, optional
        The closed-loop controller for holding and moving (output: signed axis
        current, A); default ``rig_controller("pid")``.
    """

    def __init__(self, protocol: CalibrationProtocol, inner: Any = None) -> None:
        if inner is None:
            from magcarrier.rig.run.session import rig_controller

            inner = rig_controller("pid")
        self.protocol = protocol
        self.inner = inner
        table = protocol.pulses()
        self._on = table["t_on_s"]
        self._off = table["t_off_s"]
        self._command = _AXIS_COMMAND[table["coil"]] * table["current_A"][:, None]

    def init_state(self, batch_shape: int | tuple[int, ...] = (2,)) -> ProtocolState:
        """Initial state (``batch_shape`` must be (2,): x and y)."""
        inner = self.inner.init_state(batch_shape)
        return ProtocolState(inner, -np.inf, -1, inner.kp_eff, inner.ki_eff, inner.kd_eff)

    def pulse_at(self, t: float) -> int:
        """Index of the pulse on at time ``t`` s, or -1."""
        k = int(np.searchsorted(self._on, t, side="right")) - 1
        return k if k >= 0 and t < self._off[k] else -1

    def step(
        self, state: ProtocolState, reference: ArrayLike, measurement: ArrayLike, dt: float
    ) -> tuple[ProtocolState, NDArray[np.float64]]:
        """One frame: the pulse's axis current, or the inner PID's output (A, shape (2,))."""
        t = 0.0 if not np.isfinite(state.t) else state.t + dt
        k = self.pulse_at(t)
        if k >= 0:
            z = np.zeros(2)
            return ProtocolState(state.inner, t, k, z, z, z), self._command[k].copy()
        inner, u = self.inner.step(state.inner, reference, measurement, dt)
        return ProtocolState(inner, t, -1, inner.kp_eff, inner.ki_eff, inner.kd_eff), u


class DetectionTracker:
    """The calibration run's tracker: the latest detection, its finite-difference velocity.

    The rig's force-driven Kalman tracker predicts with the *model's* force; during a
    calibration pulse on an uncalibrated plant that prediction is off by the very
    mismatch being measured, its gate rejects the detections and the estimate drifts
    away from the particle (and with it the detector's search window). The protocol only
    needs the estimate to bring the particle back between pulses, and the fit uses the
    detections themselves, so this tracker follows the detections: the estimate is the
    last detection; lost after ``max_misses`` frames without one.

    Parameters
    ----------
    max_misses : int
        Frames without a detection before ``lost``, >= 1.
    """

    def __init__(self, max_misses: int = 5) -> None:
        from magcarrier.validation import require_int

        self.max_misses = require_int("max_misses", max_misses, minimum=1)
        self._last: NDArray[np.float64] | None = None
        self._t_last = 0.0
        self._vel = np.zeros(2)
        self._misses = 0

    def __call__(self, t: float, xy: NDArray[np.float64] | None) -> Any:
        from magcarrier.rig.run.loop import Estimate

        if xy is not None:
            p = np.asarray(xy, dtype=float).reshape(2)
            if self._last is not None and t > self._t_last:
                self._vel = (p - self._last) / (t - self._t_last)
            self._last, self._t_last, self._misses = p, t, 0
        else:
            self._misses += 1
        if self._last is None:
            return Estimate(np.full(2, np.nan), np.zeros(2), True)
        return Estimate(self._last.copy(), self._vel.copy(), self._misses > self.max_misses)

    def info(self) -> dict[str, Any]:
        """Tracker description for the metadata."""
        return {"kind": "DetectionTracker", "max_misses": self.max_misses}


def calibration_loop_config(protocol: CalibrationProtocol, **changes: Any) -> Any:
    """The loop limits of a calibration run (:class:`~magcarrier.rig.run.loop.LoopConfig`).

    The pulses move the particle away from the held reference on purpose, so the
    divergence limit is 2 mm (not the tracking runs' 0.5 mm); the run ends when the
    particle is back at the first position after the last pulse (``"reached"``) and
    at the latest 10 s after the schedule.
    """
    from magcarrier.rig.run.loop import LoopConfig

    params: dict[str, Any] = {
        "max_error": 2e-3,
        "settle_s": 0.3,
        "goal_tolerance": 50e-6,
        "timeout_after_end_s": 10.0,
        "max_duration_s": protocol.duration_s + 15.0,
    }
    params.update(changes)
    return LoopConfig(**params)
