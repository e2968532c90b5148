"""The rig firmware on a simulated ATmega328P: a stand-in for the real Uno.

:class:`SimBoard` builds (if needed) and starts the simavr harness ``rig/simavr`` on the firmware
``.elf``; the harness bridges the simulated UART to a pseudo-terminal (:attr:`SimBoard.port`,
open it with pyserial or :meth:`SimBoard.open_link`) and reports every change of the coil driver
outputs with its simulated timestamp. The simulation is paced to wall-clock time, so a host
talking at real time sees the firmware's real timing (host-silence watchdog included).

Times are simulated seconds since the simulated power-up; duties are fractions in [0, 1].

Ordering guarantee: the firmware changes its outputs before it answers a command, and the harness
reports the change before the answer reaches the pty; every observer here first reads what the
harness has printed. So once a command's ACK has arrived, :meth:`SimBoard.pins` already shows its
effect (no waiting needed).
"""

from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.exceptions import SimBoardError
from magcarrier.resources import source_root
from magcarrier.rig.link.link import FirmwareLink
from magcarrier.rig.link.protocol import SPEC
from magcarrier.validation import require_int, require_positive

__all__ = ["PinState", "SimBoard", "SimBoardError"]

ROOT = source_root() or Path.cwd()
HARNESS = ROOT / "rig" / "simavr" / "build" / "magcarrier-simavr"
FIRMWARE = ROOT / "rig" / "firmware" / "build" / "magcarrier_rig.elf"
_PWM_FULL = SPEC.limits["pwm_full_scale"]
_CHANNELS = SPEC.limits["channels"]
_READER_BATCH_S = 0.002  # the reader thread collects the harness' lines for this long


@dataclass(frozen=True)
class PinState:
    """The coil driver outputs at one instant.

    Attributes
    ----------
    t : float
        Simulated time, s.
    pwm : tuple[int, ...]
        Effective PWM count (0..255) on each coil's enable pin, order (+x, -x, +y, -y).
    in_bits : int
        IN pin levels: bit 2k = in_a of coil k, bit 2k+1 = in_b.
    """

    t: float
    pwm: tuple[int, ...]
    in_bits: int

    @property
    def duties(self) -> NDArray[np.float64]:
        """Duty per coil in [0, 1], shape (4,)."""
        return np.asarray(self.pwm, dtype=float) / _PWM_FULL

    @property
    def directions(self) -> tuple[str, ...]:
        """Per coil ``"forward"`` (in_a high, in_b low), ``"reverse"`` or ``"brake"``."""
        names = {1: "forward", 2: "reverse", 0: "brake", 3: "brake"}
        return tuple(names[(self.in_bits >> (2 * k)) & 3] for k in range(_CHANNELS))

    @property
    def any_on(self) -> bool:
        """Whether any coil has a non-zero duty."""
        return any(self.pwm)


_IDLE = PinState(0.0, (0,) * _CHANNELS, 0)
"""The outputs before the harness logged any change: all off, at t = 0."""


def _have_toolchain() -> bool:
    tools = ("make", "avr-gcc", "cc")
    headers = Path("/usr/include/simavr/sim_avr.h").exists()
    return all(shutil.which(t) for t in tools) and headers


class SimBoard:
    """Context manager running the firmware in the simavr harness.

    Parameters
    ----------
    speed : float
        Pace of the simulation relative to wall-clock time (1 = real time; 0 = as fast as the
        machine allows, which breaks the host-silence watchdog's meaning for a host that talks
        at wall-clock pace).
    build : bool
        Run ``make`` for the firmware and the harness first (a no-op when up to date).
    start_timeout : float
        Longest wait for the harness to come up, s.
    harness, firmware : path, optional
        Override the built harness binary and firmware ``.elf``.

    Examples
    --------
    >>> with SimBoard() as board, board.open_link() as link:   # doctest: +SKIP
    ...     link.set_duties([0.5, 0, 0, 0])
    ...     board.pins().duties
    """

    def __init__(
        self,
        speed: float = 1.0,
        *,
        build: bool = True,
        start_timeout: float = 10.0,
        harness: Path | str | None = None,
        firmware: Path | str | None = None,
    ) -> None:
        self.speed = require_positive("speed", speed, allow_zero=True)
        self.start_timeout = require_positive("start_timeout", start_timeout)
        self.harness = Path(harness) if harness else HARNESS
        self.firmware = Path(firmware) if firmware else FIRMWARE
        self._build = build
        self._proc: subprocess.Popen[str] | None = None
        self._thread: threading.Thread | None = None
        self._cond = threading.Condition()
        self._log: list[PinState] = []
        self._rx: list[float] = []
        self._tx: list[float] = []
        self._resets: list[float] = []
        self._hangs: list[float] = []
        self._other: list[str] = []
        self._sim_t = 0.0
        self._wall_t = 0.0
        self._slip = 0.0
        self._port: str | None = None
        self._ready = False
        self._exit: str | None = None
        self._fd: int | None = None
        self._partial = b""

    # -- availability and build ----------------------------------------------------------
    @staticmethod
    def available() -> bool:
        """Whether the simulated board can run here (toolchain present, or already built)."""
        return _have_toolchain() or (HARNESS.exists() and FIRMWARE.exists())

    @staticmethod
    def build_all() -> None:
        """Build the firmware and the harness (``make -C rig/simavr``).

        Raises
        ------
        SimBoardError
            The toolchain is missing or the build failed (its output is in the message).
        """
        if not _have_toolchain():
            raise SimBoardError(
                "simavr toolchain missing: need make, cc, avr-gcc and libsimavr-dev "
                "(apt-get install gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev "
                "libsimavrparts1 libelf-dev)"
            )
        res = subprocess.run(
            ["make", "-s", "-C", str(ROOT / "rig" / "simavr")],
            capture_output=True,
            text=True,
            check=False,
        )
        if res.returncode != 0:
            raise SimBoardError(f"build failed:\n{res.stdout}\n{res.stderr}")

    # -- lifecycle -----------------------------------------------------------------------
    def start(self) -> SimBoard:
        """Start the harness and wait until its pty is ready; returns ``self``."""
        if self._proc is not None:
            raise SimBoardError("already started")
        if self._build and _have_toolchain():
            self.build_all()
        for p in (self.harness, self.firmware):
            if not p.exists():
                raise SimBoardError(f"{p} is missing; build with `make harness`")
        self._proc = subprocess.Popen(
            [str(self.harness), "--speed", repr(self.speed), str(self.firmware)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            bufsize=0,
            env={**os.environ, "SIMAVR_UART_XTERM": "0", "SIMAVR_UART_TAP": "0"},
        )
        assert self._proc.stdout is not None
        self._fd = self._proc.stdout.fileno()
        os.set_blocking(self._fd, False)
        self._thread = threading.Thread(target=self._reader, name="simboard-reader", daemon=True)
        self._thread.start()
        with self._cond:
            ok = self._cond.wait_for(
                lambda: (self._ready and self._port) or self._exit is not None,
                timeout=self.start_timeout,
            )
        if not ok or self._exit is not None or self._port is None:
            self.close()
            raise SimBoardError(f"harness did not start (exit: {self._exit})")
        return self

    # The harness prints an output change before the firmware's reply bytes reach the pty.
    # Every observer below first drains the pipe itself (under the lock the reader thread also
    # takes), so a reply seen by the host always comes with the pin changes that preceded it.
    def _drain(self) -> bool:
        """Parse everything now in the harness' stdout pipe; False once it is closed."""
        if self._fd is None:
            return False
        while True:
            try:
                data = os.read(self._fd, 1 << 16)
            except BlockingIOError:
                return True
            except OSError:
                data = b""
            if not data:
                self._fd = None
                if self._exit is None:
                    self._exit = "harness output closed"
                self._cond.notify_all()
                return False
            *lines, self._partial = (self._partial + data).split(b"\n")
            for line in lines:
                self._parse(line.decode(errors="replace"))
            self._cond.notify_all()

    def _parse(self, line: str) -> None:
        parts = line.split()
        if not parts:
            return
        tag = parts[0]
        if tag == "@PINS":
            t = int(parts[1]) * 1e-9
            self._log.append(PinState(t, tuple(int(v) for v in parts[2:6]), int(parts[6], 16)))
            self._sim_t = max(self._sim_t, t)
        elif tag == "@RX":
            self._rx.append(int(parts[1]) * 1e-9)
        elif tag == "@TX":
            self._tx.append(int(parts[1]) * 1e-9)
        elif tag == "@T":
            self._sim_t = int(parts[1]) * 1e-9
            self._wall_t = int(parts[2]) * 1e-9
            self._slip = int(parts[3]) * 1e-9 if len(parts) > 3 else 0.0
        elif tag == "@PTY":
            self._port = parts[1]
        elif tag == "@READY":
            self._ready = True
        elif tag == "@RESET":
            self._resets.append(int(parts[1]) * 1e-9)
        elif tag == "@HANG":
            self._hangs.append(int(parts[1]) * 1e-9)
        elif tag == "@EXIT":
            self._exit = " ".join(parts[1:])
        else:
            self._other.append(line.rstrip())

    def _reader(self) -> None:
        # Keeps the pipe drained and wakes wait_for(); observers drain it themselves, so this
        # thread need not react to every line. It takes what arrived in _READER_BATCH_S at once:
        # waking (and taking the GIL) on each @RX/@TX line, just when the reply reaches the
        # host, delayed the link's own read on a loaded machine.
        while True:
            fd = self._fd
            if fd is None:
                return
            try:
                select.select([fd], [], [], 0.1)
            except (OSError, ValueError):
                return
            with self._cond:
                if not self._drain():
                    return
            time.sleep(_READER_BATCH_S)

    def close(self) -> None:
        """Stop the harness (SIGTERM, then SIGKILL after 2 s) and its reader thread."""
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=2.0)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if proc is not None and proc.stdout is not None:
            proc.stdout.close()

    def __enter__(self) -> SimBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- observation ---------------------------------------------------------------------
    @property
    def port(self) -> str:
        """Path of the pseudo-terminal bridged to the simulated UART0."""
        if self._port is None:
            raise SimBoardError("not started")
        return self._port

    @property
    def running(self) -> bool:
        """Whether the harness process is alive."""
        return self._proc is not None and self._proc.poll() is None and self._exit is None

    def pins(self) -> PinState:
        """The latest output state."""
        with self._cond:
            self._drain()
            return self._log[-1] if self._log else _IDLE

    def log_length(self) -> int:
        """How many output changes have been logged.

        Returns
        -------
        int
            The length of :meth:`pin_log` now, >= 0: a mark for :meth:`wait_for`'s ``since``.
        """
        with self._cond:
            self._drain()
            return len(self._log)

    def pin_log(self) -> list[PinState]:
        """Every output change since start, in simulated-time order."""
        with self._cond:
            self._drain()
            return list(self._log)

    def rx_times(self) -> NDArray[np.float64]:
        """Simulated times (s) at which a frame delimiter from the host entered the UART."""
        with self._cond:
            self._drain()
            return np.asarray(self._rx, dtype=float)

    def tx_times(self) -> NDArray[np.float64]:
        """Simulated times (s) at which the firmware sent a frame delimiter."""
        with self._cond:
            self._drain()
            return np.asarray(self._tx, dtype=float)

    def hang(self, timeout: float = 2.0) -> float:
        """Make the firmware hang (the CPU spins in place, interrupts still run).

        For tests of the AVR hardware watchdog, which must then reset the board.

        Returns
        -------
        float
            Simulated time of the hang, s.
        """
        if self._proc is None:
            raise SimBoardError("not started")
        n = len(self._hangs)
        self._proc.send_signal(signal.SIGUSR1)
        with self._cond:
            if not self._cond.wait_for(lambda: len(self._hangs) > n, timeout=timeout):
                raise SimBoardError("the harness did not report the hang")
            return self._hangs[-1]

    def resets(self) -> list[float]:
        """Simulated times (s) of MCU resets seen by the harness."""
        with self._cond:
            self._drain()
            return list(self._resets)

    def sim_time(self) -> float:
        """Latest simulated time reported by the harness, s (10 ms heartbeat resolution)."""
        with self._cond:
            self._drain()
            return self._sim_t

    def slip(self) -> float:
        """Wall-clock time (s) the simulation fell behind real time and did not make up.

        Non-zero when the machine starved the harness of CPU; the simulation then runs slower
        than real time for a while but never faster.
        """
        with self._cond:
            self._drain()
            return self._slip

    def wait_for(
        self,
        predicate: Callable[[PinState], bool],
        timeout: float = 1.0,
        *,
        since: int | None = None,
    ) -> PinState | None:
        """Wait (wall-clock ``timeout`` s) until a :class:`PinState` satisfies ``predicate``.

        Every state from ``since`` on is tested, not only the newest, and the first that
        satisfies it is returned: with ``since`` taken before a command, a transient it
        caused (coils on, then off by the firmware's watchdog) is seen however late the
        waiting thread runs.

        Parameters
        ----------
        predicate : callable
            ``predicate(PinState) -> bool``.
        timeout : float
            Longest wait, wall-clock s.
        since : int, optional
            Index into :meth:`pin_log` of the first state to test, 0 to the log's length:
            :meth:`log_length` taken before the command whose effect is awaited. Default: the
            latest state at the call (the idle state if none was logged yet), and every one
            logged after it.

        Returns
        -------
        PinState or None
            The first state from ``since`` on that satisfies ``predicate``; ``None`` on
            timeout or when the harness has exited.

        Raises
        ------
        ValueError
            If ``since`` is not an integer in [0, :meth:`log_length`].
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            self._drain()
            if since is not None:
                since = require_int("since", since, minimum=0, maximum=len(self._log))
            if since is None and not self._log and predicate(_IDLE):
                return _IDLE
            i = max(len(self._log) - 1, 0) if since is None else since
            while True:
                for st in self._log[i:]:
                    if predicate(st):
                        return st
                i = len(self._log)
                left = deadline - time.monotonic()
                if left <= 0 or self._exit is not None:
                    return None
                self._cond.wait(timeout=left)
                self._drain()

    def wait_sim_time(self, t: float, timeout: float = 5.0) -> bool:
        """Wait until the simulated clock reaches ``t`` s; False on (wall-clock) timeout."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._sim_t >= t or self._exit is not None, timeout=timeout
            ) and (self._sim_t >= t)

    def open_link(self, **kwargs: Any) -> FirmwareLink:
        """Open a :class:`~magcarrier.rig.link.link.FirmwareLink` on :attr:`port`.

        Keyword arguments go to :meth:`FirmwareLink.open` (``timeout``, ``retries`` ...).
        """
        return FirmwareLink.open(self.port, **kwargs)
