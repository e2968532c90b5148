"""Limits of a simulated run: a work budget checked before allocating, and a run monitor.

:func:`check_budget` refuses, before any array is allocated, a run whose simulated
duration or log memory exceeds :class:`RunLimits` (a
:class:`~magcarrier.validation.ParameterError` naming the limit and how to raise it).

:class:`RunMonitor` watches every run of a batch at each camera tick and stops a run
(its outcome becomes one of :data:`STOP_OUTCOMES`) when

* ``"non_finite"``: its position or velocity is no longer finite;
* ``"left_reservoir"``: its particle centre is outside the reservoir
  (``|x|`` or ``|y|`` > ``RunLimits.half_width``);
* ``"runaway"``: the controller output was not finite (the simulator commanded 0
  instead) or exceeded ``RunLimits.runaway_factor`` times the system's output limit.

A stopped run is frozen where it was last valid (zero velocity) for the rest of the
batch, and when every run of the batch has stopped the simulation ends: the logs of
the ticks not simulated repeat the last simulated tick. ``SimResult.info`` then holds
``outcome`` (B,) (``"ok"`` or a stop outcome), ``stop_time`` (B,) s (NaN if never
stopped), ``stop_message`` (B,) and ``ticks_simulated``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.validation import ParameterError, require_positive

__all__ = [
    "MAX_DURATION_S",
    "MAX_REPLICATES",
    "MAX_SEED",
    "MAX_SPEED",
    "MAX_SWEEP_RUNS",
    "STOP_OUTCOMES",
    "RunLimits",
    "RunMonitor",
    "check_budget",
    "check_duration",
    "check_replicates",
    "check_seed",
    "check_speed",
    "log_bytes_per_tick",
]

STOP_OUTCOMES = ("non_finite", "left_reservoir", "runaway")
"""Outcomes of a run stopped by :class:`RunMonitor` (``"ok"``: not stopped)."""

RESERVOIR_HALF_WIDTH = 5e-3
"""Half side of the paper's 10 × 10 mm reservoir, m."""

_FLOATS_PER_RUN_TICK = 34
"""float64 values logged per run and tick (position, velocity, measurement, frame,
reference, noise, command, model error: 2 each; currents: 4; six gains × 2 axes),
without the Brownian kicks (2 per plant sub-step)."""


class _Text(str):
    """A value shown as written (no quotes) in a :class:`ParameterError` message."""

    def __repr__(self) -> str:
        return str(self)


# -- sizes a command or a spec may ask for -----------------------------------------------

MAX_SPEED = 0.1
"""Average reference speed, m/s, exclusive upper bound. At 0.1 m/s the particle would cross
the 10 mm reservoir in 0.1 s, three camera frames at 30 frames/s: no closed loop follows
that (the paper's runs are at 35-58 µm/s)."""

MAX_DURATION_S = 86400.0
"""Longest duration any command or spec accepts, s (one day): settling time, ``--max-duration``,
``--lost-limit``. A simulated run is further held to :attr:`RunLimits.max_duration_s`; this
bound keeps every duration a finite number of camera ticks (``1e308 s`` overflows)."""

MAX_SEED = 2**63 - 1
"""Largest seed: the seeds are stored in int64 columns (sweep tables)."""

MAX_REPLICATES = 10_000
"""Most replicates (seeds) per sweep cell. A success rate from 10 000 runs has a 95 %
interval of about ±1 %; more would add time, not information."""

MAX_SWEEP_RUNS = 1_000_000
"""Most runs in one sweep (cells × scenes × speeds × seeds): hours on a workstation."""


def _as_number(name: str, value: Any) -> float:
    """``float(value)``, refusing booleans, text and non-finite numbers."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(name, value, "a number")
    x = float(value)
    if not np.isfinite(x):
        raise ParameterError(name, value, "a finite number")
    return x


def check_speed(name: str, value: Any) -> float:
    """Return the speed ``value`` (m/s) as float; raise unless in ``(0, MAX_SPEED)``.

    Parameters
    ----------
    name : str
        The parameter as the user spells it (``"--speed"``, ``"speeds.values"``).
    value : float
        Average reference speed, m/s.

    Examples
    --------
    >>> check_speed("--speed", 2.5e-4)
    0.00025
    """
    x = _as_number(name, value)
    if not 0 < x < MAX_SPEED:
        raise ParameterError(name, value, f"in (0, {MAX_SPEED:g}) m/s (run_limits.MAX_SPEED)")
    return x


def check_duration(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return the duration ``value`` (s) as float; raise unless in ``(0, MAX_DURATION_S]``.

    Parameters
    ----------
    name : str
        The parameter as the user spells it (``"--settle"``, ``"sweep.settle_time"``).
    value : float
        Duration, s.
    allow_zero : bool
        Accept 0 (a settling time may be zero).

    Examples
    --------
    >>> check_duration("--settle", 0, allow_zero=True)
    0.0
    """
    x = _as_number(name, value)
    low_ok = x >= 0 if allow_zero else x > 0
    if not (low_ok and x <= MAX_DURATION_S):
        left = "[0" if allow_zero else "(0"
        raise ParameterError(
            name, value, f"in {left}, {MAX_DURATION_S:g}] s (run_limits.MAX_DURATION_S)"
        )
    return x


def _integer_in(name: str, value: Any, lo: int, hi: int, shown: str, bound: str) -> int:
    """``int(value)``; raise unless an integer (not a bool) in ``[lo, hi]``, naming the
    constant ``bound`` (``hi`` written as ``shown``)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ParameterError(name, value, "an integer")
    if not lo <= value <= hi:
        raise ParameterError(name, value, f"an integer in [{lo}, {shown}] (run_limits.{bound})")
    return int(value)


def check_seed(name: str, value: Any) -> int:
    """Return the seed ``value`` as int; raise unless an integer in ``[0, MAX_SEED]``.

    Examples
    --------
    >>> check_seed("--seed", 7)
    7
    """
    return _integer_in(name, value, 0, MAX_SEED, "2**63 - 1", "MAX_SEED")


def check_replicates(name: str, value: Any) -> int:
    """Return the replicate count ``value``; raise unless an integer in ``[1, MAX_REPLICATES]``.

    Examples
    --------
    >>> check_replicates("sweep.seeds", 20)
    20
    """
    return _integer_in(name, value, 1, MAX_REPLICATES, f"{MAX_REPLICATES}", "MAX_REPLICATES")


@dataclass(frozen=True)
class RunLimits:
    """Budget and stop rules of a simulated run.

    Parameters
    ----------
    max_duration_s : float
        Longest simulated duration (reference + settling), s.
    max_memory_bytes : float
        Largest memory the run's logs may take, bytes (estimated by
        :func:`log_bytes_per_tick`).
    half_width : float
        Half side of the reservoir, m; a particle centre beyond it has left.
    runaway_factor : float
        A controller output larger than this times the system's output limit is a
        runaway.
    """

    max_duration_s: float = 3600.0
    max_memory_bytes: float = 2 * 1024**3
    half_width: float = RESERVOIR_HALF_WIDTH
    runaway_factor: float = 1e6

    def __post_init__(self) -> None:
        require_positive("max_duration_s", self.max_duration_s)
        require_positive("max_memory_bytes", self.max_memory_bytes)
        require_positive("half_width", self.half_width)
        require_positive("runaway_factor", self.runaway_factor)


def log_bytes_per_tick(batch: int, substeps: int, brownian: bool) -> int:
    """Approximate bytes of logs per camera tick of a batch.

    Parameters
    ----------
    batch : int
        Runs in the batch.
    substeps : int
        Plant sub-steps per tick.
    brownian : bool
        Whether Brownian kicks (2 values per sub-step) are drawn in advance.
    """
    floats = _FLOATS_PER_RUN_TICK + (2 * substeps if brownian else 0)
    return 8 * floats * int(batch)


def check_budget(
    duration_s: float,
    ticks: int,
    batch: int,
    substeps: int,
    brownian: bool,
    limits: RunLimits,
) -> None:
    """Refuse a run whose duration or log memory exceeds ``limits``, before allocating.

    Parameters
    ----------
    duration_s : float
        Simulated duration, s.
    ticks : int
        Camera ticks the run would log.
    batch, substeps, brownian
        See :func:`log_bytes_per_tick`.
    limits : RunLimits
        The budget.

    Raises
    ------
    ParameterError
        Naming the limit, the value asked for and how to raise the limit.
    """
    if not duration_s <= limits.max_duration_s:
        raise ParameterError(
            "simulated duration (reference + settle_time)",
            _Text(f"{duration_s:.6g} s"),
            f"<= max_duration_s = {limits.max_duration_s:g} s (a faster reference, a shorter "
            "settle time, or raise it: simulate(..., limits=RunLimits(max_duration_s=...)), "
            "CLI --max-duration)",
        )
    need = float(ticks) * log_bytes_per_tick(batch, substeps, brownian)
    if not need <= limits.max_memory_bytes:
        raise ParameterError(
            "log memory",
            _Text(f"{need / 2**20:.6g} MiB ({ticks} ticks x {batch} runs)"),
            f"<= max_memory_bytes = {limits.max_memory_bytes / 2**20:g} MiB (fewer runs, a "
            "shorter run, or raise it: simulate(..., limits=RunLimits(max_memory_bytes=...)), "
            "CLI --max-memory-mb)",
        )


class RunMonitor:
    """Per-tick watch over a batch of runs (see the module docstring).

    Parameters
    ----------
    batch : int
        Runs in the batch ``B``.
    dt : float
        Camera period, s.
    output_limit : float
        The system's largest useful controller output (``System.output_limit``).
    limits : RunLimits
        Stop rules.
    start : ndarray, shape (B, 2)
        Initial positions, m (the first "last valid" positions).
    """

    def __init__(
        self,
        batch: int,
        dt: float,
        output_limit: float,
        limits: RunLimits,
        start: NDArray[np.float64],
    ) -> None:
        self.limits = limits
        self.dt = float(dt)
        self.max_output = float(output_limit) * limits.runaway_factor
        self.outcome = np.full(batch, "ok", dtype=object)
        self.stop_time = np.full(batch, np.nan)
        self.message = np.full(batch, "", dtype=object)
        self.stopped = np.zeros(batch, dtype=bool)
        self._last = np.array(start, dtype=float, copy=True).reshape(batch, 2)
        self.ticks = 0

    def _stop(self, mask: NDArray[np.bool_], k: int, outcome: str, what: str) -> None:
        new = mask & ~self.stopped
        if not new.any():
            return
        t = k * self.dt
        self.outcome[new] = outcome
        self.stop_time[new] = t
        for j in np.flatnonzero(new):
            self.message[j] = f"run {j} stopped at t = {t:.3f} s: {what}"
        self.stopped |= new

    def check(
        self,
        k: int,
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        command: NDArray[np.float64],
        diverged: NDArray[np.bool_],
    ) -> bool:
        """Check the state after tick ``k``; freeze stopped runs in place.

        Parameters
        ----------
        k : int
            Tick index (0-based).
        pos, vel : ndarray, shape (B, 2)
            State after the tick's plant steps, m and m/s (modified in place for
            stopped runs).
        command : ndarray, shape (B, 2)
            Controller output of the tick (non-finite values already replaced).
        diverged : ndarray, shape (B,)
            Runs whose controller output was non-finite so far.

        Returns
        -------
        bool
            True when every run has stopped (end the simulation).
        """
        self.ticks = k + 1
        finite = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
        self._stop(~finite, k, "non_finite", "the particle's state became non-finite")
        hw = self.limits.half_width
        out = finite & (np.abs(pos) > hw).any(axis=1)
        self._stop(
            out,
            k,
            "left_reservoir",
            f"the particle left the {2 * hw * 1e3:g} x {2 * hw * 1e3:g} mm reservoir",
        )
        big = np.abs(command).max(axis=1) > self.max_output
        self._stop(
            np.asarray(diverged, dtype=bool) | big,
            k,
            "runaway",
            "the controller ran away (non-finite or "
            f"> {self.limits.runaway_factor:g}x its output limit)",
        )
        live = ~self.stopped
        self._last[live] = pos[live]
        if self.stopped.any():
            pos[self.stopped] = self._last[self.stopped]
            vel[self.stopped] = 0.0
        return bool(self.stopped.all())

    def fill(self, logs: Iterable[NDArray[Any] | None]) -> None:
        """Repeat the last simulated tick over the ticks not simulated (in place)."""
        m = self.ticks
        for a in logs:
            if a is not None and m and a.shape[0] > m:
                a[m:] = a[m - 1]

    def info(self) -> Mapping[str, Any]:
        """The ``SimResult.info`` entries (see the module docstring)."""
        return {
            "outcome": self.outcome,
            "stop_time": self.stop_time,
            "stop_message": self.message,
            "ticks_simulated": self.ticks,
        }
