"""Host codec of the rig protocol: round trips, robustness, agreement with spec and firmware."""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.rig.link import protocol
from magcarrier.rig.link.protocol import SPEC, FrameDecoder, ProtocolError, crc16, decode, encode
from magcarrier.rig.link.protocol_spec import c_header, load_spec
from magcarrier.validation import ParameterError

ROOT = Path(__file__).resolve().parents[1]
VECTORS = json.loads((ROOT / "rig" / "protocol" / "vectors.json").read_text())
FW = ROOT / "rig" / "firmware"


def _crc_reference(data: bytes) -> int:
    """Bitwise CRC-16/CCITT-FALSE, written from the algorithm's definition."""
    crc = 0xFFFF
    for byte in data:
        for i in range(8):
            bit = (byte >> (7 - i)) & 1
            top = (crc >> 15) & 1
            crc = (crc << 1) & 0xFFFF
            if top ^ bit:
                crc ^= 0x1021
    return crc


def _fields(msg):
    parts = {}
    for f in msg.fields:
        elem = st.integers(0, f.max_value)
        parts[f.name] = elem if f.count == 1 else st.tuples(*[elem] * f.count)
    return st.fixed_dictionaries(parts)


_MESSAGES = sorted(SPEC.messages)


# -- known answers --------------------------------------------------------------------------
def test_crc_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert _crc_reference(b"123456789") == 0x29B1


@given(st.binary(max_size=64))
def test_crc_matches_reference(data):
    assert crc16(data) == _crc_reference(data)


@pytest.mark.parametrize(
    ("raw", "enc"),
    [  # examples of the COBS paper / common reference tables
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    ],
)
def test_frame_is_cobs_of_body_and_crc(raw, enc):
    from cobs import cobs

    assert cobs.encode(raw) == enc
    # a full frame: the PING vector by hand, independent of encode()
    body = bytes((SPEC.messages["PING"].code, 1))
    frame = cobs.encode(body + struct.pack("<H", _crc_reference(body))) + b"\x00"
    assert encode("PING", 1) == frame


# -- round trips -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", _MESSAGES)
@given(data=st.data())
def test_round_trip_every_message(name, data):
    msg = SPEC.messages[name]
    fields = data.draw(_fields(msg))
    seq = data.draw(st.integers(0, 255))
    wire = encode(name, seq, **fields)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    assert len(wire) - 1 <= SPEC.protocol["max_encoded"]
    fr = decode(wire, direction=msg.direction)
    assert (fr.name, fr.seq) == (name, seq)
    assert dict(fr.fields) == fields
    # the stream decoder agrees, across arbitrary split points
    cut = data.draw(st.integers(0, len(wire)))
    dec = FrameDecoder(direction=msg.direction)
    out = dec.feed(wire[:cut]) + dec.feed(wire[cut:])
    assert out == [fr]


@given(st.binary(max_size=200))
def test_random_bytes_raise_only_protocol_error(data):
    for direction in ("host", "board", None):
        for chunk in (data.replace(b"\x00", b""), data):  # also with delimiters inside
            try:
                decode(chunk, direction)
            except ProtocolError:
                pass
        for item in FrameDecoder(direction).feed(data):
            assert isinstance(item, protocol.Frame | ProtocolError)


@given(st.binary(min_size=1, max_size=40), st.integers(0, 7))
def test_any_single_bit_flip_is_detected(data, bit):
    wire = bytearray(encode("SET", 3, duty=(1, 2, 3, 4)))
    i = data[0] % (len(wire) - 1)
    wire[i] ^= 1 << bit
    if 0 in wire[:-1]:
        return  # the flip made a delimiter: two chunks, both checked elsewhere
    with pytest.raises(ProtocolError):
        decode(bytes(wire), "host")


# -- error paths -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "kwargs", "error"),
    [
        (("NOPE", 1), {}, "unknown_command"),
        (("PING", 256), {}, "range"),
        (("PING", -1), {}, "range"),
        (("PING", True), {}, "range"),
        (("SET", 1), {}, "length"),
        (("SET", 1), {"duty": (1, 2, 3)}, "length"),
        (("SET", 1), {"duty": (1, 2, 3, 65536)}, "range"),
        (("SET", 1), {"duty": (1, 2, 3, 0.5)}, "range"),
        (("PING", 1), {"extra": 1}, "length"),
        (("CONFIG", 1), {"watchdog_timeout_ms": -1, "max_duty": 0}, "range"),
    ],
)
def test_encode_rejects(args, kwargs, error):
    with pytest.raises(ProtocolError) as exc:
        encode(*args, **kwargs)
    assert exc.value.error == error
    assert isinstance(exc.value, ValueError)


def test_decode_direction_filters_known_types():
    ack = encode("ACK", 1, command=1)
    assert decode(ack, "board").name == "ACK"
    with pytest.raises(ProtocolError, match="unknown_command"):
        decode(ack, "host")
    assert protocol.error_name(SPEC.errors["crc"]) == "crc"
    assert protocol.error_name(200) == "unknown(200)"


def test_spec_errors(tmp_path):
    text = (ROOT / "rig" / "protocol" / "protocol.toml").read_text()
    bad = tmp_path / "type.toml"
    bad.write_text(text.replace('fields = [["duty", "u16[4]"]]', 'fields = [["duty", "f32[4]"]]'))
    with pytest.raises(ValueError, match="unknown type"):
        load_spec(bad)
    bad = tmp_path / "dup.toml"
    bad.write_text(text.replace("code = 0x03", "code = 0x01", 1))
    with pytest.raises(ValueError, match="duplicate"):
        load_spec(bad)


# -- shared vectors and the firmware's generated header -------------------------------------
@pytest.mark.parametrize("vec", VECTORS["valid"], ids=lambda v: v["message"])
def test_valid_vectors(vec):
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in vec["fields"].items()}
    assert encode(vec["message"], vec["seq"], **fields).hex() == vec["wire"]
    fr = decode(bytes.fromhex(vec["wire"]), SPEC.messages[vec["message"]].direction)
    assert dict(fr.fields) == fields


@pytest.mark.parametrize("vec", VECTORS["invalid"], ids=lambda v: v["description"])
def test_invalid_vectors(vec):
    chunk = bytes.fromhex(vec["chunk"])
    with pytest.raises(ProtocolError) as exc:
        decode(chunk, "host")
    assert exc.value.error == vec["error"]
    assert FrameDecoder("host").feed(chunk + b"\x00")[0].error == vec["error"]


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (\w+) (.+)$", text, flags=re.M))


def test_header_matches_spec():
    d = _defines(c_header(SPEC))
    for m in SPEC.messages.values():
        assert int(d[f"MSG_{m.name}"], 16) == m.code
        assert int(d[f"MSG_{m.name}_LEN"]) == m.payload_size == struct.calcsize(m.struct_format)
        for f in m.fields:
            assert int(d[f"MSG_{m.name}_OFF_{f.name.upper()}"]) == f.offset
    for name, code in SPEC.errors.items():
        assert int(d[f"ERR_{name.upper()}"]) == code
    assert int(d["PROTO_MAX_ENCODED"]) == SPEC.protocol["max_encoded"]
    assert int(d["LIMIT_HARD_MAX_DUTY"].rstrip("U")) == SPEC.hard_max_duty
    assert SPEC.hard_max_duty <= SPEC.limits["duty_full_scale"]
    built = FW / "build" / "protocol.h"
    if built.exists():  # the header the firmware was compiled against is the current one
        assert built.read_text() == c_header(SPEC)


# -- the firmware's own C codec, compiled natively ----------------------------------------
@pytest.fixture(scope="module")
def libframe():
    if not (shutil.which("gcc") and shutil.which("make")):
        if os.environ.get("CI"):
            pytest.fail("gcc/make missing in CI: cannot build the firmware codec")
        pytest.skip("gcc/make missing")
    res = subprocess.run(
        ["make", "-s", "-C", str(FW), "host"], capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stdout + res.stderr
    lib = ctypes.CDLL(str(FW / "build" / "host" / "libframe.so"))
    lib.frame_parse.restype = ctypes.c_uint8
    lib.frame_encode.restype = ctypes.c_uint8
    lib.frame_crc.restype = ctypes.c_uint16
    return lib


class _CFrame(ctypes.Structure):
    _fields_ = [
        ("type", ctypes.c_uint8),
        ("seq", ctypes.c_uint8),
        ("payload", ctypes.POINTER(ctypes.c_uint8)),
        ("len", ctypes.c_uint8),
    ]


def _c_parse(lib, chunk: bytes) -> tuple[int, int, int, bytes]:
    buf = (ctypes.c_uint8 * SPEC.protocol["max_encoded"])()
    out = _CFrame()
    err = lib.frame_parse(bytes(chunk), len(chunk), buf, ctypes.byref(out))
    return err, out.type, out.seq, bytes(out.payload[: out.len])


def _py_parse(chunk: bytes) -> tuple[int, int, int, bytes]:
    try:
        fr = decode(chunk, "host")
    except ProtocolError as exc:
        return exc.code, exc.type_code, exc.seq, b""
    return 0, fr.message.code, fr.seq, fr.message.pack(fr.fields)


_chunks = st.one_of(
    st.binary(min_size=1, max_size=SPEC.protocol["max_encoded"]).map(
        lambda b: b.replace(b"\x00", b"\x01")
    ),
    st.builds(
        lambda name, seq, duty, i, x: _mutate(encode(name, seq, **_defaults(name, duty)), i, x),
        st.sampled_from([m for m in _MESSAGES if SPEC.messages[m].direction == "host"]),
        st.integers(0, 255),
        st.tuples(*[st.integers(0, 65535)] * 4),
        st.integers(0, 63),
        st.integers(0, 255),
    ),
)


def _defaults(name: str, duty) -> dict:
    vals = {"duty": duty, "watchdog_timeout_ms": duty[0], "max_duty": duty[1], "reverse_mask": 3}
    return {f.name: vals[f.name] for f in SPEC.messages[name].fields}


def _mutate(wire: bytes, i: int, x: int) -> bytes:
    chunk = bytearray(wire[:-1])
    if x < 128:  # keep valid
        return bytes(chunk)
    if x < 200:
        chunk[i % len(chunk)] = x  # corrupt one byte
    else:
        del chunk[i % len(chunk) :]  # truncate
    return bytes(chunk).replace(b"\x00", b"\x01") or b"\x01"


@given(_chunks)
def test_firmware_codec_agrees_with_host_codec(libframe, chunk):
    assert _c_parse(libframe, chunk) == _py_parse(chunk)


@pytest.mark.parametrize("vec", VECTORS["valid"], ids=lambda v: v["message"])
def test_firmware_encoder_reproduces_vectors(libframe, vec):
    msg = SPEC.messages[vec["message"]]
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in vec["fields"].items()}
    payload = msg.pack(fields)
    out = (ctypes.c_uint8 * 64)()
    n = libframe.frame_encode(msg.code, vec["seq"], payload, len(payload), out)
    assert bytes(out[:n]).hex() == vec["wire"]
    assert libframe.frame_crc(b"123456789", 9) == 0x29B1


def test_firmware_pwm_count_is_the_rounded_division(libframe):
    """All 65536 wire duties: the firmware's division-free PWM count equals (d + 128) // 257."""
    lib_count = libframe.frame_pwm_count
    lib_count.restype = ctypes.c_uint8
    lib_count.argtypes = [ctypes.c_uint16]
    duty = np.arange(SPEC.limits["duty_full_scale"] + 1)
    got = np.array([lib_count(int(d)) for d in duty])
    want = np.rint(duty * SPEC.limits["pwm_full_scale"] / SPEC.limits["duty_full_scale"])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, (duty + 128) // 257)


@pytest.mark.parametrize("direction", ["both", "HOST", 1])
def test_decode_and_decoder_reject_an_unknown_direction(direction):
    wire = encode("STOP", 1)
    with pytest.raises(ParameterError, match="direction"):
        decode(wire[:-1], direction=direction)
    with pytest.raises(ParameterError, match="direction"):
        FrameDecoder(direction=direction)
