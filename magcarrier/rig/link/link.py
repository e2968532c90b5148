"""Serial link to the rig firmware (pyserial): commands, replies, sequence numbers, retries.

:class:`FirmwareLink` talks the protocol of :mod:`magcarrier.rig.link.protocol` to the Arduino Uno (or to
the simulated board of :mod:`magcarrier.rig.boards.simboard`). Every read and write has a timeout;
every command carries a fresh sequence number and only the reply with that number is accepted
(stale replies are dropped and counted); a command is sent at most ``1 + retries`` times.
Failures raise :class:`LinkError` (:class:`NakError` when the board refused the command).
Every retry, timeout, NAK, stale or bad reply and BOOT frame is also kept as an event
for the control loop's record (:meth:`FirmwareLink.drain_events`).

Duties on this API are fractions of full PWM in [0, 1]; time is in seconds.
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import serial
from numpy.typing import ArrayLike, NDArray

from magcarrier.exceptions import LinkError, NakError
from magcarrier.rig.link.protocol import (
    SPEC,
    Frame,
    FrameDecoder,
    ProtocolError,
    encode,
    error_name,
)
from magcarrier.validation import ParameterError, require_in_range, require_int, require_positive

__all__ = ["FirmwareLink", "LinkError", "LinkStats", "NakError", "Status"]

_FULL = SPEC.limits["duty_full_scale"]
_CHANNELS = SPEC.limits["channels"]
_RETRYABLE = {SPEC.errors["framing"], SPEC.errors["crc"]}
_MAX_EVENTS = 10_000


@dataclass(frozen=True)
class Status:
    """The board's STATUS reply, in SI units.

    Attributes
    ----------
    version : tuple[int, int]
        Firmware/protocol version (major, minor).
    uptime_s : float
        Time since the board's last reset, s (millisecond resolution).
    last_seq : int
        Sequence number of the last valid frame the board received.
    bad_frames : int
        Frames the board rejected since reset.
    watchdog_trips : int
        Times the host-silence watchdog switched the coils off since reset.
    duties : numpy.ndarray, shape (4,)
        Applied (clamped) duties in [0, 1], coil order (+x, -x, +y, -y).
    reverse_mask : int
        Bit k set = coil k driven in reverse.
    flags : int
        Bits from the spec's ``[flags]`` table.
    watchdog_timeout_s : float
        Host-silence watchdog timeout, s.
    max_duty : float
        Duty cap in [0, 1].
    reset_cause : int
        MCUSR at boot (1 power-on, 2 external, 4 brown-out, 8 watchdog).
    """

    version: tuple[int, int]
    uptime_s: float
    last_seq: int
    bad_frames: int
    watchdog_trips: int
    duties: NDArray[np.float64]
    reverse_mask: int
    flags: int
    watchdog_timeout_s: float
    max_duty: float
    reset_cause: int

    @classmethod
    def from_frame(cls, frame: Frame) -> Status:
        """Build from a decoded ``STATUS_REPLY`` frame."""
        f = frame.fields
        return cls(
            version=(f["version_major"], f["version_minor"]),
            uptime_s=f["uptime_ms"] / 1000.0,
            last_seq=f["last_seq"],
            bad_frames=f["bad_frames"],
            watchdog_trips=f["watchdog_trips"],
            duties=np.asarray(f["duty"], dtype=float) / _FULL,
            reverse_mask=f["reverse_mask"],
            flags=f["flags"],
            watchdog_timeout_s=f["watchdog_timeout_ms"] / 1000.0,
            max_duty=f["max_duty"] / _FULL,
            reset_cause=f["reset_cause"],
        )

    def flag(self, name: str) -> bool:
        """Whether flag ``name`` (``"outputs_on"``, ``"watchdog_tripped"``, ``"armed"``) is set."""
        return bool(self.flags >> SPEC.flags[name] & 1)


@dataclass
class LinkStats:
    """Counters of one link: commands sent, retries, timeouts, stale and bad replies."""

    commands: int = 0
    retries: int = 0
    timeouts: int = 0
    stale_replies: int = 0
    bad_replies: int = 0
    boots: list[dict[str, Any]] = field(default_factory=list)


def duty_to_wire(duties: ArrayLike) -> tuple[int, ...]:
    """Convert duties in [0, 1], shape (4,), to wire units (0..65535); raise if out of range."""
    d = np.asarray(duties, dtype=float)
    if d.shape != (_CHANNELS,) or not np.all(np.isfinite(d)) or np.any((d < 0) | (d > 1)):
        raise ParameterError("duties", d, f"a finite array of shape ({_CHANNELS},) in [0, 1]")
    return tuple(int(v) for v in np.rint(d * _FULL))


def _fileno(port: object) -> int | None:
    """The port's file descriptor if it has one that ``select`` can wait on, else ``None``."""
    try:
        fd = port.fileno()  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError, serial.SerialException):
        return None
    return fd if isinstance(fd, int) and fd >= 0 else None


class FirmwareLink:
    """Command link to the rig firmware over a pyserial port.

    Parameters
    ----------
    port : serial.Serial
        An open port (use :meth:`open` to open one and wait for the board).
    timeout : float
        Reply timeout per attempt, s.
    retries : int
        Extra attempts after a timeout or a NAK for a corrupted frame (0 = send once).

    Notes
    -----
    Thread-safe: one command at a time. The board's host-silence watchdog switches the coils
    off when no valid frame arrives within its timeout (default 0.2 s): a control loop must send
    a command at least that often.
    """

    def __init__(self, port: serial.Serial, *, timeout: float = 0.05, retries: int = 2) -> None:
        self.port = port
        self.timeout = require_positive("timeout", timeout)
        self.retries = require_int("retries", retries, minimum=0, maximum=10)
        self.stats = LinkStats()
        self._decoder = FrameDecoder(direction="board")
        self._pending: list[Frame] = []
        self._seq = 0
        self._lock = threading.Lock()
        self._fd = _fileno(port)
        self._events: list[tuple[str, int, str]] = []

    @classmethod
    def open(
        cls,
        port: str,
        baud: int = SPEC.protocol["baud"],
        timeout: float = 0.05,
        *,
        retries: int = 2,
        boot_timeout: float = 3.0,
        write_timeout: float = 0.5,
    ) -> FirmwareLink:
        """Open ``port`` and wait until the board answers.

        The Uno resets when its port opens (DTR), and its bootloader waits before starting the
        firmware. This sends one PING; if the board does not answer, it listens for the
        firmware's BOOT frame (pinging again every 0.25 s, not flooding the bootloader) until
        the board answers or ``boot_timeout`` s have passed. A board that does not reset on
        open (the simulated one) answers the first PING at once.

        Parameters
        ----------
        port : str
            Serial device (``/dev/ttyACM0``, a pty path, or a pyserial URL).
        baud : int
            Baud rate; the spec's by default.
        timeout : float
            Reply timeout per attempt, s.
        retries : int
            Extra attempts per command.
        boot_timeout : float
            Longest wait for the board after opening, s.
        write_timeout : float
            Longest a write waits while the port takes no byte (its buffer is full), s.

        Raises
        ------
        LinkError
            The port cannot be opened or the board does not answer in time.
        """
        require_positive("boot_timeout", boot_timeout)
        try:
            ser = serial.serial_for_url(
                port, baudrate=baud, timeout=timeout, write_timeout=write_timeout
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {port}: {exc}") from exc
        link = cls(ser, timeout=timeout, retries=retries)
        try:
            link._wait_for_board(boot_timeout)
        except BaseException:
            ser.close()
            raise
        return link

    def _wait_for_board(self, boot_timeout: float) -> None:
        deadline = time.monotonic() + boot_timeout
        self.port.reset_input_buffer()
        self._write(b"\x00")  # end whatever partial frame the board may hold
        while True:
            try:
                self._transact("PING", {}, retries=0)
                return
            except NakError:
                raise
            except LinkError:
                if time.monotonic() > deadline:
                    raise LinkError(
                        f"no answer from the board on {self.port.port} within {boot_timeout} s"
                    ) from None
            # Not answering yet: most likely resetting (bootloader). Listen for its BOOT frame
            # for a while instead of flooding the bootloader with pings.
            boots = len(self.stats.boots)
            listen_until = min(deadline, time.monotonic() + 0.25)
            while len(self.stats.boots) == boots and time.monotonic() < listen_until:
                self._read_frames(listen_until)

    # -- transport -----------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq = self._seq % 255 + 1  # 1..255; 0 is the board's own (BOOT, framing NAK)
        return self._seq

    def _write(self, data: bytes) -> None:
        """Send ``data`` whole, or raise :class:`LinkError`.

        On a port with a file descriptor the bytes go out with ``os.write``, and the
        port's ``write_timeout`` (s) bounds only the time the port refuses bytes (its
        buffer is full). pyserial's own ``write`` also raises "Write timeout" when its
        clock has passed the timeout after every byte went out, which a host that was
        suspended (or descheduled) during the call turns into a lost link.
        """
        if self._fd is None:
            try:
                self.port.write(data)
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"write failed: {exc}") from exc
            return
        timeout = getattr(self.port, "write_timeout", None)
        view = memoryview(data)
        refused_since: float | None = None
        while view:
            try:
                sent = os.write(self._fd, view)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                raise LinkError(f"write failed: {exc}") from exc
            if sent:
                view, refused_since = view[sent:], None
                continue
            now = time.monotonic()
            refused_since = now if refused_since is None else refused_since
            wait = None if timeout is None else refused_since + float(timeout) - now
            if wait is not None and wait <= 0:
                raise LinkError(
                    f"write failed: the port took no byte for {timeout} s "
                    f"({len(view)} of {len(data)} byte(s) not sent)"
                )
            try:
                select.select([], [self._fd], [], wait)
            except (OSError, ValueError) as exc:
                raise LinkError(f"write failed: {exc}") from exc

    def _read_some(self, timeout: float) -> bytes:
        """Bytes that arrive within ``timeout`` s (all that are waiting once one is there).

        On a port with a file descriptor (a real serial device or a pty) this waits in
        ``select`` and then reads everything waiting in one call: no per-read change of the
        pyserial timeout (each one is a ``tcsetattr``) and no byte-by-byte first read. Other
        ports (pyserial URLs, test doubles) use pyserial's own timeout.
        """
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], timeout)
            if not ready:
                return b""
            # readable with nothing waiting = hang-up: pyserial's read(1) then raises
            return self.port.read(self.port.in_waiting or 1)
        self.port.timeout = timeout
        return self.port.read(max(1, self.port.in_waiting))

    def _read_frames(self, deadline: float) -> bool:
        """Read what arrives before ``deadline`` into the pending list; False on timeout."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        try:
            data = self._read_some(remaining)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"read failed: {exc}") from exc
        for item in self._decoder.feed(data):
            if isinstance(item, ProtocolError):
                self.stats.bad_replies += 1
                self._note("bad_reply", f"undecodable reply from the board: {item}")
            elif item.name == "BOOT":
                self.stats.boots.append(dict(item.fields))
                self._note("boot", f"BOOT frame from the board (it reset): {dict(item.fields)}")
            else:
                self._pending.append(item)
        return bool(data)

    def _match(self, name: str, seq: int) -> Frame | None:
        """Pop and return the reply to command ``name`` with ``seq``; drop stale replies."""
        msg = SPEC.messages[name]
        while self._pending:
            fr = self._pending.pop(0)
            if fr.seq != seq:
                self.stats.stale_replies += 1
                self._note(
                    "stale_reply", f"{fr.name} seq {fr.seq} while waiting for {name} seq {seq}"
                )
                continue
            # ACK and NAK name the command they answer; the other replies answer one command
            if fr.name in ("NAK", msg.reply) and fr.fields.get("command", msg.code) == msg.code:
                return fr
            self.stats.stale_replies += 1
            self._note("stale_reply", f"{fr.name} seq {fr.seq} does not answer {name}")
        return None

    def _transact(self, name: str, fields: dict[str, Any], retries: int | None = None) -> Frame:
        tries = 1 + (self.retries if retries is None else retries)
        last = "no reply"
        for attempt in range(tries):
            if attempt:
                self.stats.retries += 1
                self._note("retry", f"{name}: attempt {attempt + 1} of {tries} after {last}")
            seq = self._next_seq()
            self._write(encode(name, seq, **fields))
            self.stats.commands += 1
            deadline = time.monotonic() + self.timeout
            reply = self._match(name, seq)
            while reply is None and self._read_frames(deadline):
                reply = self._match(name, seq)
            if reply is None:
                self.stats.timeouts += 1
                last = f"no reply within {self.timeout} s"
                self._note("timeout", f"{name} seq {seq}: {last}")
                continue
            if reply.name == "NAK":
                self._note("nak", f"{name} seq {seq}: NAK {error_name(reply.fields['error'])}")
                if reply.fields["error"] in _RETRYABLE:
                    last = f"NAK {error_name(reply.fields['error'])}"
                    continue
                code = reply.fields["error"]
                raise NakError(name, code, error_name(code))
            return reply
        raise LinkError(f"{name} failed after {tries} attempt(s): {last}")

    def _note(self, kind: str, detail: str) -> None:
        self._events.append((kind, 1, detail))
        if len(self._events) > _MAX_EVENTS:  # nobody drains: keep the newest, count the rest
            del self._events[: len(self._events) - _MAX_EVENTS]

    def drain_events(self) -> list[tuple[str, int, str]]:
        """The link's events since the last call, oldest first, and forget them.

        Returns
        -------
        list of (kind, count, detail)
            ``kind`` one of ``retry``, ``timeout``, ``nak``, ``stale_reply``,
            ``bad_reply``, ``boot`` (a BOOT frame: the board reset); ``detail`` one line.
            At most the newest 10,000 are kept between calls.
        """
        with self._lock:
            out, self._events = self._events, []
        return out

    def request(self, name: str, **fields: Any) -> Frame:
        """Send command ``name`` with ``fields`` and return its reply frame (ACK/STATUS_REPLY).

        Raises
        ------
        LinkError
            No valid reply after all attempts.
        NakError
            The board refused the command.
        """
        with self._lock:
            return self._transact(name, fields)

    # -- commands ------------------------------------------------------------------------
    def ping(self) -> float:
        """Round trip of one PING, s."""
        t0 = time.perf_counter()
        self.request("PING")
        return time.perf_counter() - t0

    def status(self, *, retries: int | None = None) -> Status:
        """Query the board's :class:`Status`.

        Parameters
        ----------
        retries : int, optional
            Extra attempts (default: the link's); the control loop polls with 0, so
            that a lost reply never holds the loop longer than one reply timeout.
        """
        if retries is None:
            return Status.from_frame(self.request("STATUS"))
        n = require_int("retries", retries, minimum=0, maximum=10)
        with self._lock:
            return Status.from_frame(self._transact("STATUS", {}, retries=n))

    def set_duties(self, duties: ArrayLike) -> None:
        """Set the four coil duties (fractions in [0, 1], order (+x, -x, +y, -y)).

        The board clamps each to its ``max_duty``; read :meth:`status` for the applied values.
        """
        self.request("SET", duty=duty_to_wire(duties))

    def stop(self) -> None:
        """Switch every coil off."""
        self.request("STOP")

    def config(
        self, watchdog_timeout_s: float | None = None, max_duty: float | None = None
    ) -> None:
        """Set the host-silence watchdog timeout (s) and/or the duty cap (fraction).

        Values not given keep the board's current ones. The board refuses values outside its
        ranges (timeout 10 ms .. 5 s, cap <= the hardware cap) with :class:`NakError`
        (error ``"range"``).

        Parameters
        ----------
        watchdog_timeout_s : float, optional
            Host-silence timeout, s, in [0, 65.535] (what the wire field holds).
        max_duty : float, optional
            Duty cap, fraction of full PWM, in [0, 1].

        Raises
        ------
        magcarrier.validation.ParameterError
            A value outside the range above, or not finite.
        NakError
            The board refused a value outside its own range.
        """
        if watchdog_timeout_s is None or max_duty is None:
            st = self.status()
            if watchdog_timeout_s is None:
                watchdog_timeout_s = st.watchdog_timeout_s
            if max_duty is None:
                max_duty = st.max_duty
        # what the u16 wire fields hold; the board checks its own, narrower ranges
        t_s = require_in_range("watchdog_timeout_s", watchdog_timeout_s, 0.0, 0xFFFF / 1000.0)
        duty = require_in_range("max_duty", max_duty, 0.0, 1.0)
        self.request(
            "CONFIG", watchdog_timeout_ms=round(t_s * 1000.0), max_duty=round(duty * _FULL)
        )

    def set_directions(self, reverse: Sequence[bool] | int) -> None:
        """Set each coil's current direction.

        Parameters
        ----------
        reverse : sequence of 4 bool, or int bit mask
            True (bit k set) drives coil k in reverse; all False is the paper's "same current
            direction in all coils" (the power-up default).
        """
        if isinstance(reverse, int | np.integer):
            mask = int(reverse)
        else:
            flags = list(reverse)
            if len(flags) != _CHANNELS:
                raise ParameterError("reverse", flags, f"{_CHANNELS} booleans or a bit mask")
            mask = sum(1 << k for k, r in enumerate(flags) if r)
        if not 0 <= mask <= 0xFF:
            raise ParameterError("reverse", mask, "a bit mask in [0, 255]")
        self.request("SET_DIRECTIONS", reverse_mask=mask)

    def close(self) -> None:
        """Close the port (the board's watchdog then switches the coils off)."""
        self.port.close()

    def __enter__(self) -> FirmwareLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
