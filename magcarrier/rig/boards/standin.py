"""A pure-Python stand-in for the rig firmware, speaking the same protocol on a pseudo-terminal.

Used by the simulated rig only where the AVR simulator (simavr) or the built
firmware is missing; CI runs the real firmware (:mod:`magcarrier.rig.boards.simulated_rig`).
It follows ``rig/firmware/magcarrier_rig.cpp`` command by command, using the
host codec :mod:`magcarrier.rig.link.protocol` (so the frame layout is the one shared
spec): BOOT at start, ACK/NAK with the request's sequence number, duties capped
by ``max_duty``, coils off until the first SET, the host-silence watchdog
(``watchdog_timeout_ms``, default from the spec), counters of bad frames and
watchdog trips. The applied duty of each channel is what the Uno's 8-bit PWM
gives, ``round(duty/257)/255``.

What it does not model: UART timing at the configured baud rate (replies are
immediate), the AVR hardware watchdog and reset, and Uno timer details.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.rig.link.protocol import SPEC, Frame, FrameDecoder, ProtocolError, encode

__all__ = ["StandInBoard"]


class StandInBoard:
    """The firmware's behaviour in a thread, on a pty that pyserial opens like a port.

    Parameters
    ----------
    watchdog_timeout_s : float, optional
        Initial host-silence timeout, s (default: the spec's).
    version : tuple of int, optional
        Firmware version it reports (default: the spec's; tests use others).

    Attributes
    ----------
    kind : str
        ``"standin"``.
    port : str
        Path of the pseudo-terminal's slave side (give it to ``FirmwareLink.open``).
    """

    kind = "standin"

    def __init__(
        self, watchdog_timeout_s: float | None = None, version: tuple[int, int] | None = None
    ) -> None:
        lim = SPEC.limits
        self._n = int(lim["channels"])
        self._full = int(lim["duty_full_scale"])
        self._pwm = int(lim["pwm_full_scale"])
        self._hard_max = int(SPEC.hard_max_duty)
        self.version = tuple(version if version is not None else SPEC.protocol["version"])
        self._lock = threading.Lock()
        self._duty = [0] * self._n
        self._reverse = 0
        self._timeout_ms = int(
            lim["watchdog_timeout_ms_default"]
            if watchdog_timeout_s is None
            else round(watchdog_timeout_s * 1e3)
        )
        self._max_duty = self._hard_max
        self._bad = 0
        self._trips = 0
        self._last_seq = 0
        self._flags = 0
        self._t0 = time.monotonic()
        self._last_valid = self._t0
        self._log: list[tuple[float, tuple[float, ...]]] = [(0.0, (0.0,) * self._n)]
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._decoder = FrameDecoder(direction="host")
        self._stop = threading.Event()
        self._cut = False
        self._write(
            encode(
                "BOOT",
                0,
                version_major=self.version[0],
                version_minor=self.version[1],
                reset_cause=1,
            )
        )
        self._thread = threading.Thread(target=self._serve, name="standin-board", daemon=True)
        self._thread.start()

    # -- what the plant and the tests read --------------------------------------------
    def applied_duties(self) -> NDArray[np.float64]:
        """Duties on the enable pins now (8-bit PWM), (4,) in [0, 1]."""
        with self._lock:
            return np.array(self._applied())

    def pins(self) -> list[tuple[float, tuple[float, ...]]]:
        """Log of applied-duty changes: ``(time since start s, duties (4,))``."""
        with self._lock:
            return list(self._log)

    @property
    def watchdog_trips(self) -> int:
        """Host-silence watchdog trips so far."""
        return self._trips

    def cut(self) -> None:
        """Close the pseudo-terminal (the cable pulled); the board keeps running."""
        self._cut = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def close(self) -> None:
        """Stop the board and close the pseudo-terminal."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if not self._cut:
            self.cut()

    def __enter__(self) -> StandInBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def info(self) -> dict[str, Any]:
        """Description for a dataset's metadata."""
        return {"kind": self.kind, "port": self.port, "firmware": "python stand-in"}

    # -- the firmware ------------------------------------------------------------------
    def _applied(self) -> tuple[float, ...]:
        # the Uno's 8-bit PWM: the nearest of pwm_full_scale levels (half up, as the firmware)
        step = self._full // self._pwm  # 257 wire units per PWM level
        return tuple((d + step // 2) // step / self._pwm for d in self._duty)

    def _ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1e3)

    def _logged(self) -> None:
        self._log.append((time.monotonic() - self._t0, self._applied()))

    def _write(self, data: bytes) -> None:
        if self._cut:
            return
        with contextlib.suppress(OSError):
            os.write(self._master, data)

    def _serve(self) -> None:
        while not self._stop.is_set():
            if self._cut:
                self._watchdog()
                time.sleep(0.001)
                continue
            try:
                ready, _, _ = select.select([self._master], [], [], 0.001)
            except (OSError, ValueError):
                ready = []
                if self._cut:
                    continue
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""
                for item in self._decoder.feed(data):
                    self._handle(item)
            self._watchdog()

    def _watchdog(self) -> None:
        with self._lock:
            on = any(self._duty)
            if on and (time.monotonic() - self._last_valid) * 1e3 >= self._timeout_ms:
                self._duty = [0] * self._n
                self._trips += 1
                self._flags |= 1 << SPEC.flags["watchdog_tripped"]
                self._logged()

    def _handle(self, item: Frame | ProtocolError) -> None:
        if isinstance(item, ProtocolError):
            with self._lock:
                self._bad += 1
            self._write(encode("NAK", item.seq, command=item.type_code, error=item.code))
            return
        f = item
        with self._lock:
            self._last_valid = time.monotonic()
            self._last_seq = f.seq
            reply = self._command(f)
        self._write(reply)

    def _command(self, f: Frame) -> bytes:
        code = SPEC.messages[f.name].code
        if f.name == "SET":
            self._duty = [min(int(d), self._max_duty) for d in f.fields["duty"]]
            self._flags = (self._flags | (1 << SPEC.flags["armed"])) & ~(
                1 << SPEC.flags["watchdog_tripped"]
            )
            self._logged()
        elif f.name == "STOP":
            self._duty = [0] * self._n
            self._logged()
        elif f.name == "STATUS":
            on = 1 << SPEC.flags["outputs_on"] if any(self._duty) else 0
            return encode(
                "STATUS_REPLY",
                f.seq,
                version_major=self.version[0],
                version_minor=self.version[1],
                uptime_ms=self._ms() & 0xFFFFFFFF,
                last_seq=self._last_seq,
                bad_frames=self._bad,
                watchdog_trips=self._trips,
                duty=tuple(self._duty),
                reverse_mask=self._reverse,
                flags=self._flags | on,
                watchdog_timeout_ms=self._timeout_ms,
                max_duty=self._max_duty,
                reset_cause=1,
            )
        elif f.name == "CONFIG":
            t, m = int(f.fields["watchdog_timeout_ms"]), int(f.fields["max_duty"])
            lim = SPEC.limits
            if not (lim["watchdog_timeout_ms_min"] <= t <= lim["watchdog_timeout_ms_max"]) or (
                m > self._hard_max
            ):
                return encode("NAK", f.seq, command=code, error=SPEC.errors["range"])
            self._timeout_ms, self._max_duty = t, m
            self._duty = [min(d, m) for d in self._duty]
            self._logged()
        elif f.name == "SET_DIRECTIONS":
            mask = int(f.fields["reverse_mask"])
            if mask & ~((1 << self._n) - 1):
                return encode("NAK", f.seq, command=code, error=SPEC.errors["range"])
            self._reverse = mask
        return encode("ACK", f.seq, command=code)
