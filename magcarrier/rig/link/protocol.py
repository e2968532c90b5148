"""Host codec of the rig serial protocol (COBS framing, sequence numbers, CRC-16).

The frame layout comes from the single shared spec ``rig/protocol/protocol.toml`` (see
:mod:`magcarrier.rig.link.protocol_spec`); the firmware includes a C header generated from the same file.

Frame on the wire: ``COBS(type | seq | payload | crc16_le) 0x00``, CRC-16/CCITT-FALSE
(:func:`binascii.crc_hqx` with init 0xFFFF) over type, seq and payload. :func:`decode` applies
the same checks in the same order as the firmware (``rig/firmware/frame.c``), so the host can
predict exactly which frames the board counts as bad.

Examples
--------
>>> wire = encode("SET", 7, duty=(0, 1000, 0, 65535))
>>> decode(wire[:-1], direction="host").fields["duty"]
(0, 1000, 0, 65535)
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from cobs import cobs

from magcarrier.exceptions import ProtocolError
from magcarrier.rig.link.protocol_spec import Message, Spec, load_spec
from magcarrier.validation import require

__all__ = [
    "SPEC",
    "Frame",
    "FrameDecoder",
    "ProtocolError",
    "crc16",
    "decode",
    "encode",
    "error_name",
    "protocol_error",
]

#: The loaded shared specification.
SPEC: Spec = load_spec()

_ERROR_NAMES = {code: name for name, code in SPEC.errors.items()}


def protocol_error(error: str, message: str, type_code: int = 0, seq: int = 0) -> ProtocolError:
    """A :class:`ProtocolError` carrying the spec's code of ``error``.

    Parameters
    ----------
    error : str
        Error name from the spec's ``[errors]`` table.
    message : str
        Human-readable explanation.
    type_code, seq : int
        Type byte and sequence number as far as they could be read (0 otherwise).

    Returns
    -------
    ProtocolError
    """
    return ProtocolError(error, message, type_code, seq, code=SPEC.errors[error])


@dataclass(frozen=True)
class Frame:
    """A decoded, valid frame.

    Parameters
    ----------
    name : str
        Message name (``"ACK"``, ``"STATUS_REPLY"``, ``"SET"`` ...).
    seq : int
        Sequence number, 0..255.
    fields : Mapping[str, int | tuple[int, ...]]
        Payload fields (arrays as tuples), read-only.
    """

    name: str
    seq: int
    fields: Mapping[str, Any] = field(default_factory=dict)

    @property
    def message(self) -> Message:
        """The spec entry of this frame's type."""
        return SPEC.messages[self.name]


def error_name(code: int) -> str:
    """Name of a NAK error code (``"unknown(<code>)"`` if the spec has none)."""
    return _ERROR_NAMES.get(int(code), f"unknown({int(code)})")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xor-out) of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


def _check_value(msg: Message, name: str, value: Any, count: int, max_value: int) -> None:
    vals = (value,) if count == 1 else tuple(value)
    if len(vals) != count:
        raise protocol_error(
            "length", f"{msg.name}.{name} needs {count} values, got {len(vals)}", msg.code
        )
    for v in vals:
        if isinstance(v, bool) or int(v) != v or not 0 <= int(v) <= max_value:
            raise protocol_error(
                "range", f"{msg.name}.{name} = {v!r} is not an integer in [0, {max_value}]"
            )


def encode(name: str, seq: int, **fields: Any) -> bytes:
    """Encode one frame, delimiter included.

    Parameters
    ----------
    name : str
        Message name from the spec (commands or replies).
    seq : int
        Sequence number, 0..255.
    **fields
        Payload fields by name: ints, or sequences of ints for array fields.

    Returns
    -------
    bytes
        ``COBS(type|seq|payload|crc) + b"\\x00"``.

    Raises
    ------
    ProtocolError
        Unknown message, missing/extra field, or a value that does not fit its field.
    """
    msg = SPEC.messages.get(name)
    if msg is None:
        raise protocol_error("unknown_command", f"no message named {name!r}")
    if isinstance(seq, bool) or int(seq) != seq or not 0 <= int(seq) <= 255:
        raise protocol_error("range", f"seq = {seq!r} is not an integer in [0, 255]")
    names = {f.name for f in msg.fields}
    if set(fields) != names:
        raise protocol_error(
            "length", f"{name} takes fields {sorted(names)}, got {sorted(fields)}", msg.code
        )
    for f in msg.fields:
        _check_value(msg, f.name, fields[f.name], f.count, f.max_value)
    body = bytes((msg.code, int(seq))) + msg.pack(fields)
    return cobs.encode(body + struct.pack("<H", crc16(body))) + b"\x00"


#: Known type codes by decode direction ("host": commands, "board": replies, None: any).
_KNOWN: dict[str | None, dict[int, Message]] = {
    d: {m.code: m for m in SPEC.messages.values() if d is None or m.direction == d}
    for d in ("host", "board", None)
}


def _known(direction: str | None) -> dict[int, Message]:
    """The messages known in ``direction``; ``ParameterError`` for an unknown direction."""
    known = _KNOWN.get(direction) if isinstance(direction, str | None) else None
    require(known is not None, "direction", direction, "'host', 'board' or None")
    return known  # type: ignore[return-value]


def decode(chunk: bytes, direction: str | None = None) -> Frame:
    """Decode one COBS chunk (the bytes between two delimiters).

    Parameters
    ----------
    chunk : bytes
        Encoded frame without its 0x00 delimiter (a single trailing 0x00 is tolerated).
    direction : {"host", "board", None}
        Which messages count as known: ``"host"`` = commands only (what the firmware accepts),
        ``"board"`` = replies only (what the host expects), ``None`` = any.

    Returns
    -------
    Frame

    Raises
    ------
    ProtocolError
        ``framing`` (oversized, not COBS, too short), ``crc``, ``unknown_command`` or
        ``length``, checked in this order, exactly as the firmware does.
    magcarrier.validation.ParameterError
        (a ``ValueError``) for a ``direction`` other than ``"host"``, ``"board"`` or ``None``.
    """
    known = _known(direction)
    chunk = bytes(chunk)
    if chunk.endswith(b"\x00"):
        chunk = chunk[:-1]
    if len(chunk) > SPEC.protocol["max_encoded"]:
        raise protocol_error("framing", f"chunk of {len(chunk)} bytes is oversized")
    try:
        raw = cobs.decode(chunk)
    except cobs.DecodeError as exc:
        raise protocol_error("framing", f"not valid COBS ({exc})") from None
    hdr, ncrc = SPEC.protocol["header_bytes"], SPEC.protocol["crc_bytes"]
    if len(raw) < hdr + ncrc:
        raise protocol_error("framing", f"{len(raw)} decoded bytes is too short")
    body, crc = raw[:-ncrc], struct.unpack("<H", raw[-ncrc:])[0]
    type_code, seq = body[0], body[1]
    if crc16(body) != crc:
        raise protocol_error("crc", "CRC mismatch", type_code, seq)
    msg = known.get(type_code)
    if msg is None:
        raise protocol_error("unknown_command", f"type 0x{type_code:02x}", type_code, seq)
    payload = body[hdr:]
    if len(payload) != msg.payload_size:
        raise protocol_error(
            "length",
            f"{msg.name} payload is {len(payload)} bytes, expected {msg.payload_size}",
            type_code,
            seq,
        )
    return Frame(msg.name, seq, MappingProxyType(msg.unpack(payload)))


class FrameDecoder:
    """Streaming splitter/decoder: bytes in, frames and errors out, like the firmware.

    Parameters
    ----------
    direction : {"host", "board", None}
        Passed to :func:`decode`.

    Notes
    -----
    Chunks are the bytes between 0x00 delimiters; empty chunks are ignored; a chunk longer than
    ``max_encoded`` is one framing error (its bytes are not kept, like in the firmware).
    """

    def __init__(self, direction: str | None = None) -> None:
        _known(direction)
        self.direction = direction
        self._buf = bytearray()
        self._overflow = False
        self._max = SPEC.protocol["max_encoded"]

    def feed(self, data: bytes) -> list[Frame | ProtocolError]:
        """Consume ``data``; return the frames (or errors) completed by it, in order."""
        out: list[Frame | ProtocolError] = []
        for part_i, part in enumerate(bytes(data).split(b"\x00")):
            if part_i > 0:  # a delimiter preceded this part: close the pending chunk
                out.extend(self._close())
            room = self._max - len(self._buf)
            if len(part) > room:
                self._overflow = True
                self._buf += part[:room]
            else:
                self._buf += part
        return out

    def _close(self) -> list[Frame | ProtocolError]:
        buf, overflow = bytes(self._buf), self._overflow
        self._buf.clear()
        self._overflow = False
        if overflow:
            return [protocol_error("framing", "chunk is oversized")]
        if not buf:
            return []
        try:
            return [decode(buf, self.direction)]
        except ProtocolError as exc:
            return [exc]
