"""FirmwareLink against a scripted fake port: replies, sequence checks, retries, every error."""

from __future__ import annotations

import os
import select
import threading
import time

import numpy as np
import pytest
import serial

from magcarrier.rig.link.link import FirmwareLink, LinkError, NakError, Status, duty_to_wire
from magcarrier.rig.link.protocol import SPEC, FrameDecoder, encode
from magcarrier.validation import ParameterError

FULL = SPEC.limits["duty_full_scale"]


class FakeBoard:
    """A pyserial-like port whose replies come from a Python model of the firmware.

    ``script`` is a list of behaviours used one per received command (the last one repeats):
    ``"ok"``, ``"silent"``, ``"stale"`` (a wrong-seq reply first), ``"nak_crc"``, ``"nak_range"``,
    ``"garbage"`` (bytes that are no frame, then the reply), ``"wrong_command"`` (first an ACK
    with the right seq for another command).
    """

    def __init__(self, script=("ok",)) -> None:
        self.port = "fake"
        self.timeout = 0.01
        self.script = list(script)
        self.received = []
        self._out = bytearray()
        self._dec = FrameDecoder("host")
        self.closed = False
        self.status_fields = {
            f.name: (0,) * f.count if f.count > 1 else 0
            for f in SPEC.messages["STATUS_REPLY"].fields
        } | {"version_major": 1, "watchdog_timeout_ms": 200, "max_duty": 40000}

    def write(self, data: bytes) -> int:
        for fr in self._dec.feed(data):
            self.received.append(fr)
            mode = self.script.pop(0) if len(self.script) > 1 else self.script[0]
            code = SPEC.messages[fr.name].code
            if mode == "silent":
                continue
            if mode == "boot":  # resetting: no answer, then the firmware announces itself
                self._out += encode("BOOT", 0, version_major=1, version_minor=0, reset_cause=2)
                continue
            if mode == "garbage":
                self._out += b"\x01\x02\x03\x00\x00"
            if mode == "stale":
                self._out += encode("ACK", (fr.seq + 7) % 256, command=code)
            if mode == "wrong_command":
                self._out += encode("ACK", fr.seq, command=(code + 1) % 256)
            if mode == "nak_crc":
                self._out += encode("NAK", fr.seq, command=code, error=SPEC.errors["crc"])
            elif mode == "nak_range":
                self._out += encode("NAK", fr.seq, command=code, error=SPEC.errors["range"])
            elif fr.name == "STATUS":
                self._out += encode("STATUS_REPLY", fr.seq, **self.status_fields)
            else:
                self._out += encode("ACK", fr.seq, command=code)
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self._out)

    def read(self, n: int = 1) -> bytes:
        if not self._out:
            time.sleep(min(self.timeout, 0.005))
            return b""
        data, self._out = bytes(self._out[:n]), self._out[n:]
        return data

    def reset_input_buffer(self) -> None:
        self._out.clear()

    def close(self) -> None:
        self.closed = True


def _link(script=("ok",), retries=2) -> tuple[FirmwareLink, FakeBoard]:
    fake = FakeBoard(script)
    return FirmwareLink(fake, timeout=0.03, retries=retries), fake


def test_commands_and_sequence_numbers():
    link, fake = _link()
    link.ping()
    link.set_duties([0.0, 0.5, 1.0, 0.25])
    link.stop()
    link.set_directions([True, False, False, True])
    link.set_directions(0)
    st = link.status()
    assert isinstance(st, Status) and st.version == (1, 0)
    assert st.max_duty == pytest.approx(40000 / FULL)
    names = [f.name for f in fake.received]
    assert names == ["PING", "SET", "STOP", "SET_DIRECTIONS", "SET_DIRECTIONS", "STATUS"]
    seqs = [f.seq for f in fake.received]
    assert len(set(seqs)) == len(seqs) and 0 not in seqs
    assert fake.received[1].fields["duty"] == (0, round(0.5 * FULL), FULL, round(0.25 * FULL))
    assert fake.received[3].fields["reverse_mask"] == 0b1001
    assert link.stats.commands == 6 and link.stats.retries == 0


def test_sequence_wraps_and_skips_zero():
    link, fake = _link()
    for _ in range(300):
        link.ping()
    assert 0 not in {f.seq for f in fake.received}
    assert {f.seq for f in fake.received} == set(range(1, 256))


def test_config_fills_missing_values_from_status():
    link, fake = _link()
    link.config(max_duty=0.5)
    cfg = fake.received[-1]
    assert [f.name for f in fake.received] == ["STATUS", "CONFIG"]
    assert cfg.fields == {"watchdog_timeout_ms": 200, "max_duty": round(0.5 * FULL)}
    link.config(watchdog_timeout_s=0.05, max_duty=0.1)
    assert fake.received[-1].fields["watchdog_timeout_ms"] == 50


def test_timeout_after_bounded_retries():
    link, fake = _link(["silent"], retries=2)
    with pytest.raises(LinkError, match="after 3 attempt"):
        link.ping()
    assert len(fake.received) == 3
    assert link.stats.timeouts == 3 and link.stats.retries == 2


def test_stale_replies_are_dropped():
    link, _ = _link(["stale", "ok"])
    link.ping()
    assert link.stats.stale_replies == 1


@pytest.mark.parametrize("command", ["PING", "STATUS"])
def test_a_reply_for_another_command_is_stale(command):
    link, _ = _link(["wrong_command", "ok"])
    reply = link.request(command)
    assert reply.name == SPEC.messages[command].reply
    assert link.stats.stale_replies == 1 and link.stats.retries == 0


def test_garbage_is_counted_not_fatal():
    link, _ = _link(["garbage", "ok"])
    link.ping()
    assert link.stats.bad_replies >= 1


def test_corrupted_frame_nak_is_retried():
    link, fake = _link(["nak_crc", "ok"])
    link.set_duties([0.1, 0.1, 0.1, 0.1])
    assert link.stats.retries == 1 and len(fake.received) == 2


def test_range_nak_raises_without_retry():
    link, fake = _link(["nak_range"])
    with pytest.raises(NakError) as exc:
        link.config(watchdog_timeout_s=1.0, max_duty=0.5)
    assert exc.value.error == "range" and exc.value.command == "CONFIG"
    assert isinstance(exc.value, LinkError)
    assert len(fake.received) == 1


@pytest.mark.parametrize(
    "duties",
    [[0.1, 0.2, 0.3], [0.1, 0.2, 0.3, 1.1], [0.1, -0.01, 0, 0], [np.nan, 0, 0, 0], [[0] * 4]],
)
def test_bad_duties_are_rejected_before_sending(duties):
    link, fake = _link()
    with pytest.raises(ParameterError, match="duties"):
        link.set_duties(duties)
    assert fake.received == []


def test_duty_to_wire_rounds():
    assert duty_to_wire([0, 1, 0.5, 1e-6]) == (0, FULL, round(0.5 * FULL), 0)


@pytest.mark.parametrize("reverse", [[True, False], 256, -1])
def test_bad_directions(reverse):
    link, _ = _link()
    with pytest.raises(ParameterError, match="reverse"):
        link.set_directions(reverse)


def test_bad_config_values():
    link, _ = _link()
    with pytest.raises(ParameterError, match="watchdog_timeout_s"):
        link.config(watchdog_timeout_s=100.0, max_duty=0.5)
    with pytest.raises(ParameterError, match="watchdog_timeout_s"):
        link.config(watchdog_timeout_s=float("nan"), max_duty=0.5)
    with pytest.raises(ParameterError, match="max_duty"):
        link.config(watchdog_timeout_s=0.1, max_duty=1.5)
    with pytest.raises(ParameterError, match="max_duty"):
        link.config(watchdog_timeout_s=0.1, max_duty=-0.1)


def test_bad_link_parameters():
    with pytest.raises(ParameterError, match="timeout"):
        FirmwareLink(FakeBoard(), timeout=0)
    with pytest.raises(ParameterError, match="retries"):
        FirmwareLink(FakeBoard(), retries=-1)


class _Broken(FakeBoard):
    def __init__(self, where: str) -> None:
        super().__init__()
        self.where = where

    def write(self, data: bytes) -> int:
        if self.where == "write":
            raise serial.SerialTimeoutException("Write timeout")
        return super().write(data)

    def read(self, n: int = 1) -> bytes:
        if self.where == "read":
            raise serial.SerialException("device reports readiness to read but returned no data")
        return super().read(n)


@pytest.mark.parametrize("where", ["write", "read"])
def test_io_errors_become_link_errors(where):
    link = FirmwareLink(_Broken(where), timeout=0.03)
    with pytest.raises(LinkError, match=f"{where} failed"):
        link.ping()


def test_open_missing_port(tmp_path):
    with pytest.raises(LinkError, match="cannot open"):
        FirmwareLink.open(str(tmp_path / "no-such-port"), boot_timeout=0.1)


def test_open_without_a_board_times_out():
    # loop:// echoes our own frames: commands, never replies -> no board
    with pytest.raises(LinkError, match="no answer"):
        FirmwareLink.open("loop://", timeout=0.02, boot_timeout=0.1)


def test_wait_for_board_listens_for_boot():
    link, fake = _link(["boot", "ok"])
    link._wait_for_board(boot_timeout=1.0)
    assert link.stats.boots == [{"version_major": 1, "version_minor": 0, "reset_cause": 2}]
    assert [f.name for f in fake.received] == ["PING", "PING"]


def test_wait_for_board_gives_up():
    link, fake = _link(["silent"])
    with pytest.raises(LinkError, match="no answer"):
        link._wait_for_board(boot_timeout=0.3)
    assert 1 <= len(fake.received) <= 4  # pings spaced out, not flooding a bootloader


def test_context_manager_closes():
    fake = FakeBoard()
    with FirmwareLink(fake) as link:
        link.ping()
    assert fake.closed


def test_real_pty_uses_select_and_reads_whole_replies():
    """On a port with a file descriptor the link waits in select and reads each reply at once."""
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), SPEC.protocol["baud"], timeout=0.05)
    model, stop = FakeBoard(), threading.Event()

    def board() -> None:  # the FakeBoard's replies, written back in one piece per command
        while not stop.is_set():
            if select.select([master], [], [], 0.01)[0]:
                model.write(os.read(master, 4096))
                if model._out:
                    os.write(master, bytes(model._out))
                    model._out.clear()

    thread = threading.Thread(target=board, daemon=True)
    thread.start()
    try:
        link = FirmwareLink(port, timeout=0.5, retries=0)
        assert link._fd == port.fileno()
        reads: list[int] = []
        real = port.read
        port.read = lambda n=1: reads.append(len(b := real(n))) or b  # type: ignore[method-assign]
        st = link.status()
        assert st.version == (1, 0) and st.max_duty == pytest.approx(40000 / FULL)
        # all that is waiting in one read, not byte by byte (the pty normally hands it over at once)
        assert sum(reads) == len(encode("STATUS_REPLY", 1, **model.status_fields))
        assert max(reads) > 1 and len(reads) <= 2
        link.set_duties([0.1, 0.2, 0.3, 0.4])
        assert [f.name for f in model.received] == ["STATUS", "SET"]
        assert link.stats.timeouts == link.stats.retries == 0
    finally:
        stop.set()
        thread.join()
        os.close(master)
    with pytest.raises(LinkError, match="failed"):  # the other end is gone (hang-up)
        link.ping()
    port.close()
    os.close(slave)


def _pty_port(write_timeout: float) -> tuple[int, int, serial.Serial]:
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), SPEC.protocol["baud"], write_timeout=write_timeout)
    return master, slave, port


def _read_all(fd: int, n: int, timeout: float = 5.0) -> bytes:
    got, deadline = bytearray(), time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            got += os.read(fd, 1 << 16)
    return bytes(got)


def test_a_write_that_went_out_is_not_a_timeout_after_the_host_stalled(monkeypatch):
    """The host is suspended (SIGSTOP, a busy machine) during a write that went out whole:
    pyserial's own write calls that a 'Write timeout'; the link sends it and goes on."""
    master, slave, port = _pty_port(write_timeout=0.05)
    real_write = os.write

    def stalled_write(fd: int, data) -> int:  # the bytes go out, then the host is away 0.2 s
        n = real_write(fd, data)
        time.sleep(0.2)
        return n

    try:
        frame = encode("PING", 7)
        monkeypatch.setattr(os, "write", stalled_write)
        with pytest.raises(serial.SerialTimeoutException):
            port.write(frame)  # the reference: every byte went out, and still a timeout
        link = FirmwareLink(port, timeout=0.05, retries=0)
        link._write(frame)
        monkeypatch.setattr(os, "write", real_write)
        assert _read_all(master, 2 * len(frame)) == frame + frame  # both copies arrived whole
    finally:
        port.close()
        os.close(master)
        os.close(slave)


def test_a_port_that_takes_no_byte_times_out_naming_what_was_not_sent():
    master, slave, port = _pty_port(write_timeout=0.1)
    try:
        link = FirmwareLink(port, timeout=0.05, retries=0)
        data = bytes(1 << 21)  # far more than a pty holds; nobody reads the other end
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=r"took no byte for 0\.1 s \(\d+ of 2097152 byte"):
            link._write(data)
        assert time.monotonic() - t0 >= 0.1
    finally:
        port.close()
        os.close(master)
        os.close(slave)


def test_a_slow_reader_gets_every_byte_although_the_whole_write_outlasts_the_timeout():
    """The timeout bounds the time the port takes no byte, not the whole write."""
    master, slave, port = _pty_port(write_timeout=0.2)
    data = np.random.default_rng(3).integers(0, 256, 1 << 18, dtype=np.uint8).tobytes()
    got = bytearray()

    def slow_reader() -> None:
        while len(got) < len(data):
            time.sleep(0.01)  # the pty hands over about 4 KiB per read
            if select.select([master], [], [], 1.0)[0]:
                got.extend(os.read(master, 1 << 15))

    thread = threading.Thread(target=slow_reader, daemon=True)
    thread.start()
    try:
        t0 = time.monotonic()
        FirmwareLink(port, timeout=0.05, retries=0)._write(data)
        thread.join(timeout=30)
        assert time.monotonic() - t0 > 0.2  # longer than the timeout, and no error
        assert bytes(got) == data
    finally:
        port.close()
        os.close(master)
        os.close(slave)


def test_a_port_that_fails_while_the_write_waits_is_a_link_error(monkeypatch):
    master, slave, port = _pty_port(write_timeout=5.0)

    def closed(*args):
        raise OSError(9, "Bad file descriptor")

    try:
        link = FirmwareLink(port, timeout=0.05, retries=0)
        monkeypatch.setattr(select, "select", closed)
        with pytest.raises(LinkError, match=r"write failed: .*Bad file descriptor"):
            link._write(bytes(1 << 21))  # the pty fills up; the wait for room fails
    finally:
        monkeypatch.undo()
        port.close()
        os.close(master)
        os.close(slave)
