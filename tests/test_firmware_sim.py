"""The compiled firmware on a simulated ATmega328P (simavr), driven through pyserial.

These tests need the AVR toolchain and simavr (``make firmware harness``). Outside CI they are
skipped when the toolchain is missing; with ``CI`` set they fail instead.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from magcarrier.rig.boards.simboard import PinState, SimBoard, SimBoardError
from magcarrier.rig.link.link import NakError, Status
from magcarrier.rig.link.protocol import SPEC, Frame, FrameDecoder, ProtocolError, crc16, encode

pytestmark = [pytest.mark.simavr, pytest.mark.e2e]

ROOT = Path(__file__).resolve().parents[1]
VECTORS = json.loads((ROOT / "rig" / "protocol" / "vectors.json").read_text())
FULL = SPEC.limits["duty_full_scale"]
HARD = SPEC.hard_max_duty / FULL
MAX_ENC = SPEC.protocol["max_encoded"]
FWD = ("forward",) * 4


def _pwm(duty_wire: int) -> int:
    return (duty_wire + 128) // 257


@pytest.fixture(scope="module")
def board():
    if not SimBoard.available():
        msg = "AVR toolchain / simavr missing (apt-get install gcc-avr avr-libc simavr ...)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    try:
        SimBoard.build_all()
    except SimBoardError as exc:
        pytest.fail(str(exc))
    with SimBoard() as b:
        yield b


@pytest.fixture
def link(board):
    with board.open_link(timeout=0.2) as ln:
        ln.stop()
        ln.config(watchdog_timeout_s=0.2, max_duty=HARD)
        ln.set_directions(0)
        yield ln
        ln.stop()


def _wait_pins(board: SimBoard, pwm, timeout: float = 1.0, since: int | None = None) -> PinState:
    """The first state with these PWM values (from ``since``, a :meth:`SimBoard.log_length`
    taken before the command, so a state the firmware left again is still seen)."""
    st = board.wait_for(lambda s: s.pwm == tuple(pwm), timeout, since=since)
    assert st is not None, f"pins never became {pwm}; changes {board.pin_log()[since or 0 :]}"
    return st


def test_power_up_outputs_off_until_first_set():
    with SimBoard(build=False) as b, b.open_link(timeout=0.2) as ln:
        st = ln.status()
        time.sleep(0.05)
        assert all(not s.any_on for s in b.pin_log())
        assert b.pins().directions == FWD
        assert not st.flag("armed") and not st.flag("outputs_on")
        assert st.reset_cause & 1  # power-on reset
        assert st.watchdog_timeout_s == SPEC.limits["watchdog_timeout_ms_default"] / 1000
        assert st.max_duty == pytest.approx(HARD)
        mark = b.log_length()
        ln.set_duties([0.25, 0, 0, 0])
        _wait_pins(b, (_pwm(round(0.25 * FULL)), 0, 0, 0), since=mark)
        assert ln.status().flag("armed")


def test_ping_and_status(link):
    assert link.ping() > 0
    s1 = link.status()
    assert s1.version == tuple(SPEC.protocol["version"])
    assert s1.last_seq == link._seq
    time.sleep(0.02)
    s2 = link.status()
    assert s2.uptime_s > s1.uptime_s
    assert s2.last_seq == link._seq != s1.last_seq


def test_set_shows_on_pins_within_one_frame(board, link):
    duties = np.array([0.1, 0.5, 0.0, 0.75])
    n_rx, n_tx = len(board.rx_times()), len(board.tx_times())
    link.set_duties(duties)
    want = tuple(_pwm(round(d * FULL)) for d in duties)
    assert board.pins().pwm == want  # no waiting: the ACK implies the pins are already set
    st = _wait_pins(board, want)
    t_rx = board.rx_times()[n_rx]  # the SET's delimiter entered the UART receive FIFO
    t_ack = board.tx_times()[n_tx]  # delimiter of its ACK
    assert t_rx <= st.t <= t_ack  # applied before the board answers
    # The FIFO delivers bytes at the baud rate: the frame still needs its own wire time to
    # reach the firmware; the outputs change before another frame could follow it.
    frame_s = len(encode("SET", 1, duty=(0, 0, 0, 0))) * 10 / SPEC.protocol["baud"]
    assert st.t - t_rx < 2 * frame_s
    assert st.directions == FWD
    np.testing.assert_allclose(link.status().duties, duties, atol=1 / FULL)


def test_stop_switches_all_off(board, link):
    link.config(watchdog_timeout_s=2.0)  # only STOP may switch them off here
    trips = link.status().watchdog_trips
    mark = board.log_length()
    link.set_duties([0.3, 0.3, 0.3, 0.3])
    _wait_pins(board, (_pwm(round(0.3 * FULL)),) * 4, since=mark)
    assert board.pins().pwm == (_pwm(round(0.3 * FULL)),) * 4  # still on before the STOP
    link.stop()
    assert board.pins().pwm == (0, 0, 0, 0)
    st = link.status()
    assert not st.flag("outputs_on") and st.watchdog_trips == trips


@pytest.mark.parametrize("timeout_s", [0.2, 0.05])
def test_host_silence_watchdog(board, link, timeout_s):
    link.config(watchdog_timeout_s=timeout_s)
    trips = link.status().watchdog_trips
    mark = board.log_length()
    link.set_duties([0.5, 0.5, 0.5, 0.5])
    on = _wait_pins(board, (_pwm(round(0.5 * FULL)),) * 4, since=mark)
    off = board.wait_for(
        lambda s: not s.any_on and s.t > on.t, timeout=timeout_s * 5 + 1.0, since=mark
    )
    assert off is not None, "watchdog never switched the coils off"
    rx = board.rx_times()
    t_last = rx[rx < off.t].max()  # the last frame the board received before going off
    silence = off.t - t_last
    assert timeout_s - 0.002 <= silence <= timeout_s + 0.010
    st = link.status()
    assert st.watchdog_trips == trips + 1
    assert st.flag("watchdog_tripped")
    mark = board.log_length()
    link.set_duties([0.2, 0, 0, 0])
    _wait_pins(board, (_pwm(round(0.2 * FULL)), 0, 0, 0), since=mark)
    assert not link.status().flag("watchdog_tripped")


def test_valid_frames_keep_the_watchdog_fed(board, link):
    trips = link.status().watchdog_trips
    link.config(watchdog_timeout_s=0.25)  # 5x the ping period: robust to a loaded machine
    mark = board.log_length()
    link.set_duties([0, 0.4, 0, 0])
    want = (0, _pwm(round(0.4 * FULL)), 0, 0)
    _wait_pins(board, want, since=mark)
    n_events = len(board.pin_log())
    for _ in range(12):  # 0.6 s of 50 ms pings
        time.sleep(0.05)
        link.ping()
    assert board.pins().pwm == want
    assert len(board.pin_log()) == n_events
    assert link.status().watchdog_trips == trips


def test_set_above_max_duty_is_clamped(board, link):
    link.config(max_duty=0.3)
    mark = board.log_length()
    link.set_duties([0.9, 0.1, 1.0, 0.3])
    cap = round(0.3 * FULL)
    want = (_pwm(cap), _pwm(round(0.1 * FULL)), _pwm(cap), _pwm(cap))
    _wait_pins(board, want, since=mark)
    np.testing.assert_allclose(link.status().duties, [0.3, 0.1, 0.3, 0.3], atol=1 / FULL)
    mark = board.log_length()
    link.config(max_duty=0.05)  # lowering the cap re-clamps what is on
    _wait_pins(board, (_pwm(round(0.05 * FULL)),) * 4, since=mark)
    # the hardware cap holds by default: full duty never reaches the pins
    link.config(max_duty=HARD)
    mark = board.log_length()
    link.set_duties([1, 1, 1, 1])
    assert max(_wait_pins(board, (_pwm(SPEC.hard_max_duty),) * 4, since=mark).pwm) < 255


@pytest.mark.parametrize(
    ("timeout_s", "max_duty"),
    [(0.005, 0.5), (6.0, 0.5), (0.2, min(1.0, HARD + 0.01))],
    ids=["timeout-too-short", "timeout-too-long", "duty-above-hard-cap"],
)
def test_config_out_of_range_is_refused(link, timeout_s, max_duty):
    if max_duty <= HARD and timeout_s == 0.2:
        pytest.skip("the spec's hardware cap is full scale: no duty above it")
    before = link.status()
    with pytest.raises(NakError) as exc:
        link.config(watchdog_timeout_s=timeout_s, max_duty=max_duty)
    assert exc.value.error == "range"
    after = link.status()
    assert after.watchdog_timeout_s == before.watchdog_timeout_s
    assert after.max_duty == before.max_duty
    assert after.bad_frames == before.bad_frames  # refused, but not a bad frame


def test_set_directions(board, link):
    link.set_duties([0.2, 0.2, 0.2, 0.2])
    mark = board.log_length()
    link.set_directions([True, False, True, False])
    swapped = ("reverse", "forward", "reverse", "forward")
    on = (_pwm(round(0.2 * FULL)),) * 4
    # the duties survive the swap: one state with both
    st = board.wait_for(lambda s: s.directions == swapped and s.pwm == on, since=mark)
    assert st is not None, f"changes {board.pin_log()[mark:]}"
    assert link.status().reverse_mask == 0b0101
    with pytest.raises(NakError, match="range"):
        link.set_directions(0x10)
    mark = board.log_length()
    link.set_directions(0)
    assert board.wait_for(lambda s: s.directions == FWD, since=mark) is not None


def _read_replies(port, decoder: FrameDecoder, until, timeout: float = 3.0) -> list:
    """Read replies until ``until(list_so_far)`` holds; return them."""
    got: list = []
    deadline = time.monotonic() + timeout
    while not until(got):
        if time.monotonic() > deadline:
            raise AssertionError(f"no expected reply; got {got[-5:]}")
        port.timeout = 0.02
        got += decoder.feed(port.read(max(1, port.in_waiting)))
    return got


def test_shared_vectors_on_the_firmware(link):
    port, dec = link.port, FrameDecoder("board")
    base = link.status().bad_frames
    for vec in VECTORS["valid"]:
        msg = SPEC.messages[vec["message"]]
        if msg.direction != "host" or msg.name == "SET":
            continue
        port.write(bytes.fromhex(vec["wire"]))
        got = _read_replies(
            port, dec, lambda g, s=vec["seq"]: any(isinstance(x, Frame) and x.seq == s for x in g)
        )
        reply = next(x for x in got if isinstance(x, Frame) and x.seq == vec["seq"])
        assert reply.name == msg.reply
    for i, vec in enumerate(VECTORS["invalid"]):
        port.write(bytes.fromhex(vec["chunk"]) + b"\x00")
        got = _read_replies(port, dec, lambda g: any(isinstance(x, Frame) for x in g))
        nak = next(x for x in got if isinstance(x, Frame))
        assert nak.name == "NAK"
        assert nak.fields["error"] == SPEC.errors[vec["error"]], vec["description"]
        assert link.status().bad_frames == base + i + 1


class _Model:
    """What the firmware's outputs must be after each valid command (from the spec's text)."""

    def __init__(self, st: Status) -> None:
        self.duty = [round(d * FULL) for d in st.duties]
        self.max_duty = round(st.max_duty * FULL)
        self.reverse = st.reverse_mask

    def apply(self, fr: Frame) -> None:
        lim = SPEC.limits
        if fr.name == "SET":
            self.duty = [min(d, self.max_duty) for d in fr.fields["duty"]]
        elif fr.name == "STOP":
            self.duty = [0] * 4
        elif fr.name == "CONFIG":
            t, m = fr.fields["watchdog_timeout_ms"], fr.fields["max_duty"]
            lo, hi = lim["watchdog_timeout_ms_min"], lim["watchdog_timeout_ms_max"]
            if lo <= t <= hi and m <= SPEC.hard_max_duty:
                self.max_duty = m
                self.duty = [min(d, m) for d in self.duty]
        elif fr.name == "SET_DIRECTIONS" and fr.fields["reverse_mask"] < 16:
            self.reverse = fr.fields["reverse_mask"]

    @property
    def pwm(self) -> tuple[int, ...]:
        return tuple(_pwm(d) for d in self.duty)


def _garbage(rng: np.random.Generator, seq: int) -> bytes:
    """One malformed chunk (delimiter included), of a random kind."""
    kind = rng.integers(0, 7)
    good = encode("SET", seq, duty=tuple(int(x) for x in rng.integers(0, FULL, 4)))
    if kind == 0:  # random bytes, no delimiter inside, possibly oversized
        n = int(rng.integers(1, MAX_ENC + 20))
        return bytes(rng.integers(1, 256, n, dtype=np.uint8)) + b"\x00"
    if kind == 1:  # one corrupted byte
        b = bytearray(good[:-1])
        b[int(rng.integers(0, len(b)))] = int(rng.integers(1, 256))
        return bytes(b) + b"\x00"
    if kind == 2:  # truncated
        return good[: int(rng.integers(1, len(good) - 1))] + b"\x00"
    if kind == 3:  # unknown command with a good CRC
        body = bytes((int(rng.choice([0x00, 0x07, 0x42, 0x80, 0x82, 0xFF])), seq))
        return _cobs(body + crc16(body).to_bytes(2, "little"))
    if kind == 4:  # right command, wrong payload length, good CRC
        body = bytes((SPEC.messages["SET"].code, seq)) + bytes(int(rng.integers(0, 12)) or 1)
        if len(body) == 2 + SPEC.messages["SET"].payload_size:
            body += b"\x01"
        return _cobs(body + crc16(body).to_bytes(2, "little"))
    if kind == 5:  # oversized run of non-zero bytes
        return bytes(rng.integers(1, 256, MAX_ENC + int(rng.integers(1, 80)), dtype=np.uint8)) + (
            b"\x00"
        )
    # random bytes with delimiters inside: several chunks, some empty
    return bytes(rng.integers(0, 256, int(rng.integers(2, 30)), dtype=np.uint8)) + b"\x00"


def _cobs(raw: bytes) -> bytes:
    from cobs import cobs

    return cobs.encode(raw) + b"\x00"


def _runs(values: list[int]) -> list[int]:
    return [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]


def _subsequence(observed: list[int], expected: list[int]) -> bool:
    """Whether the value changes in ``observed`` follow ``expected``'s, in order."""
    it = iter(_runs(expected))
    return all(any(v == e for e in it) for v in _runs(observed))


def test_fuzz_bad_frames_never_change_outputs(board, link):
    rng = np.random.default_rng(20240611)
    port = link.port
    link.config(watchdog_timeout_s=5.0, max_duty=HARD)
    link.set_duties([0.1, 0.2, 0.3, 0.4])
    start = link.status()
    model = _Model(start)
    expect = FrameDecoder("host")
    replies = FrameDecoder("board")
    bad_total, n_valid, n_garbage_chunks = 0, 0, 0
    last_uptime = start.uptime_s
    seq = 0
    n_batches, per_batch = 40, 250  # 10,000 malformed frames
    for _batch in range(n_batches):
        chunks = []
        for _ in range(per_batch):
            seq = seq % 250 + 1
            if rng.random() < 0.2:
                duty = tuple(int(x) for x in rng.integers(0, FULL, 4))
                chunks.append(encode("SET", seq, duty=duty))
            elif rng.random() < 0.05:
                chunks.append(encode("PING", seq))
            chunks.append(_garbage(rng, seq))
            n_garbage_chunks += 1
        data = b"".join(chunks)
        seq = seq % 250 + 1
        status_seq = seq
        data += encode("STATUS", status_seq)
        # what the firmware must see in this stream, by the host codec
        states: list[tuple[int, ...]] = [model.pwm]
        for item in expect.feed(data):
            if isinstance(item, ProtocolError):
                bad_total += 1
            else:
                n_valid += 1
                model.apply(item)
                if model.pwm != states[-1]:
                    states.append(model.pwm)
        t_batch = board.sim_time()
        n_log = len(board.pin_log())
        got: list = []
        for i in range(0, len(data), 512):
            port.write(data[i : i + 512])
            got += replies.feed(port.read(port.in_waiting))
        got += _read_replies(
            port,
            replies,
            lambda g, s=status_seq: any(
                isinstance(x, Frame) and x.name == "STATUS_REPLY" and x.seq == s for x in g
            ),
            timeout=10.0,
        )
        rep = next(
            x for x in got if isinstance(x, Frame) and x.name == "STATUS_REPLY" and x.seq == seq
        )
        st = Status.from_frame(rep)
        assert st.bad_frames - start.bad_frames == bad_total
        assert st.uptime_s >= last_uptime, "uptime went back: the board reset"
        last_uptime = st.uptime_s
        assert st.watchdog_trips == start.watchdog_trips
        np.testing.assert_array_equal(np.rint(st.duties * FULL), model.duty)
        _wait_pins(board, model.pwm)
        events = board.pin_log()[n_log:]
        assert all(e.t >= t_batch - 0.011 for e in events)
        for k in range(4):  # every output change is one that a valid frame asked for
            obs = [e.pwm[k] for e in events]
            assert _subsequence(obs, [s[k] for s in states]), (k, obs, states)
    assert n_garbage_chunks >= 10_000
    assert bad_total >= 10_000
    assert board.resets() == []
    assert n_valid > 1000


def test_hardware_watchdog_resets_a_hung_firmware():
    with SimBoard(build=False) as b:
        with b.open_link(timeout=0.2) as ln:
            ln.config(watchdog_timeout_s=5.0)  # only the hardware watchdog can act here
            mark = b.log_length()
            ln.set_duties([0.5, 0.5, 0.5, 0.5])
            on = _wait_pins(b, (_pwm(round(0.5 * FULL)),) * 4, since=mark)
            t_hang = b.hang()
            off = b.wait_for(lambda s: not s.any_on and s.t > on.t, timeout=2.0, since=mark)
            assert off is not None
            hw_ms = SPEC.limits["hardware_watchdog_ms"]
            # the AVR watchdog oscillator is nominal; allow simavr's rounding
            assert 0.5 * hw_ms <= (off.t - t_hang) * 1e3 <= 1.5 * hw_ms
            assert b.resets() and b.resets()[0] >= t_hang
        with b.open_link(timeout=0.2) as ln:  # the board came back, coils off, reset cause WDT
            st = ln.status()
            assert st.reset_cause & 8
            assert not st.flag("armed") and not st.flag("outputs_on")
            assert st.uptime_s < 1.0
