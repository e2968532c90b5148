"""The rig protocol specification: ``rig/protocol/protocol.toml`` loaded into Python objects.

This module only reads and interprets the single shared spec (standard library only, so that
``rig/protocol/gen_header.py`` can load it with the system Python at firmware build time). The
frame codec itself is :mod:`magcarrier.rig.link.protocol`; the C header for the firmware and the
simulator harness is :func:`c_header`.
"""

from __future__ import annotations

import re
import struct
import tomllib
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path
from typing import Any

__all__ = [
    "SPEC_PATH",
    "Field",
    "Message",
    "Spec",
    "c_header",
    "load_spec",
]


def _spec_path() -> Path:
    """``rig/protocol/protocol.toml`` in a checkout, else the wheel's package data copy.

    Standard library only (no :mod:`magcarrier.resources`): ``rig/protocol/gen_header.py``
    loads this module by path for the firmware build, without the package installed.
    """
    here = Path(__file__).resolve()
    checkout = here.parents[3] / "rig" / "protocol" / "protocol.toml"
    return (
        checkout if checkout.is_file() else here.parents[2] / "_data" / "protocol" / "protocol.toml"
    )


#: Location of the shared specification (the checkout's, else the package data copy).
SPEC_PATH = _spec_path()

_TYPES = {"u8": ("B", 1), "u16": ("H", 2), "u32": ("I", 4)}
_FIELD_RE = re.compile(r"^(u8|u16|u32)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class Field:
    """One payload field of a message.

    Parameters
    ----------
    name : str
        Field name as in the spec.
    ctype : str
        Element type: ``"u8"``, ``"u16"`` or ``"u32"`` (unsigned, little-endian).
    count : int
        Number of elements; 1 for a scalar, > 1 for an array (decoded as a tuple).
    offset : int
        Byte offset of the field inside the payload.
    """

    name: str
    ctype: str
    count: int
    offset: int

    @property
    def size(self) -> int:
        """Size of the field in bytes."""
        return _TYPES[self.ctype][1] * self.count

    @property
    def max_value(self) -> int:
        """Largest value one element can hold."""
        return (1 << (8 * _TYPES[self.ctype][1])) - 1


@dataclass(frozen=True)
class Message:
    """A message type of the protocol.

    Parameters
    ----------
    name : str
        Upper-case message name (``"SET"``, ``"STATUS_REPLY"`` ...).
    code : int
        Type byte on the wire.
    direction : str
        ``"host"`` for commands sent to the board, ``"board"`` for replies.
    fields : tuple of Field
        Payload fields in wire order.
    reply : str or None
        Name of the reply message a command expects (``None`` for board messages).
    """

    name: str
    code: int
    direction: str
    fields: tuple[Field, ...]
    reply: str | None

    @property
    def payload_size(self) -> int:
        """Payload length in bytes (the frame adds header and CRC)."""
        return sum(f.size for f in self.fields)

    @property
    def struct_format(self) -> str:
        """:mod:`struct` format of the payload (little-endian, no padding)."""
        return self._struct.format

    @cached_property
    def _struct(self) -> struct.Struct:
        """The payload's compiled :class:`struct.Struct`, built once (every frame uses it)."""
        return struct.Struct("<" + "".join(f"{f.count}{_TYPES[f.ctype][0]}" for f in self.fields))

    def pack(self, values: dict[str, Any]) -> bytes:
        """Pack field values (ints, tuples for arrays) into the payload bytes."""
        flat: list[int] = []
        for f in self.fields:
            v = values[f.name]
            if f.count == 1:
                flat.append(int(v))
            else:
                flat.extend(int(x) for x in v)
        return self._struct.pack(*flat)

    def unpack(self, payload: bytes) -> dict[str, Any]:
        """Unpack payload bytes into ``{field: int | tuple[int, ...]}``."""
        flat = self._struct.unpack(payload)
        out: dict[str, Any] = {}
        i = 0
        for f in self.fields:
            out[f.name] = flat[i] if f.count == 1 else tuple(flat[i : i + f.count])
            i += f.count
        return out


@dataclass(frozen=True)
class Spec:
    """The whole protocol specification.

    Attributes mirror the TOML tables: ``protocol``, ``limits``, ``pins``, ``errors``,
    ``flags`` (plain dicts) and ``messages`` (name -> :class:`Message`).
    """

    protocol: dict[str, Any]
    limits: dict[str, Any]
    pins: dict[str, Any]
    errors: dict[str, int]
    flags: dict[str, int]
    messages: dict[str, Message]

    @property
    def by_code(self) -> dict[int, Message]:
        """Messages indexed by their type byte."""
        return {m.code: m for m in self.messages.values()}

    @property
    def hard_max_duty(self) -> int:
        """Duty cap in wire units: ``min(1, I_max R / V_supply)`` of full scale."""
        lim = self.limits
        frac = lim["driver_max_current_a"] * lim["coil_resistance_ohm"] / lim["supply_voltage_v"]
        return int(min(1.0, frac) * lim["duty_full_scale"])

    @property
    def max_decoded(self) -> int:
        """Longest decoded frame (header + payload + CRC) of any message, bytes."""
        p = self.protocol
        return max(m.payload_size for m in self.messages.values()) + (
            p["header_bytes"] + p["crc_bytes"]
        )


def _parse_fields(raw: list[list[str]]) -> tuple[Field, ...]:
    fields = []
    offset = 0
    for name, typ in raw:
        m = _FIELD_RE.match(typ)
        if m is None:
            raise ValueError(f"protocol spec: field {name!r} has unknown type {typ!r}")
        count = int(m.group(2) or 1)
        f = Field(name=name, ctype=m.group(1), count=count, offset=offset)
        fields.append(f)
        offset += f.size
    return tuple(fields)


@cache
def load_spec(path: Path | str = SPEC_PATH) -> Spec:
    """Load and interpret the protocol specification.

    Parameters
    ----------
    path : path-like
        The TOML file; the shared ``rig/protocol/protocol.toml`` by default.

    Returns
    -------
    Spec
        The parsed specification (cached per path).
    """
    with open(path, "rb") as fh:
        raw = tomllib.load(fh)
    messages = {}
    for m in raw["message"]:
        msg = Message(
            name=m["name"],
            code=int(m["code"]),
            direction=m["direction"],
            fields=_parse_fields(m["fields"]),
            reply=m.get("reply"),
        )
        messages[msg.name] = msg
    if len({m.code for m in messages.values()}) != len(messages):
        raise ValueError("protocol spec: duplicate message codes")
    return Spec(
        protocol=raw["protocol"],
        limits=raw["limits"],
        pins=raw["pins"],
        errors=raw["errors"],
        flags=raw["flags"],
        messages=messages,
    )


def c_header(spec: Spec) -> str:
    """Render the C header the firmware and the harness include.

    Parameters
    ----------
    spec : Spec
        The loaded specification.

    Returns
    -------
    str
        Header text: ``#define`` constants for every message code, payload length and field
        offset, error code, flag bit, limit and pin of the spec.
    """
    p, lim = spec.protocol, spec.limits
    out = [
        "/* Generated from rig/protocol/protocol.toml by rig/protocol/gen_header.py. Do not edit. */",
        "#ifndef MAGCARRIER_PROTOCOL_H",
        "#define MAGCARRIER_PROTOCOL_H",
        "",
        f"#define PROTO_VERSION_MAJOR {p['version'][0]}",
        f"#define PROTO_VERSION_MINOR {p['version'][1]}",
        f"#define PROTO_BAUD {p['baud']}UL",
        f"#define PROTO_MAX_ENCODED {p['max_encoded']}",
        f"#define PROTO_MAX_DECODED {spec.max_decoded}",
        f"#define PROTO_HEADER_BYTES {p['header_bytes']}",
        f"#define PROTO_CRC_BYTES {p['crc_bytes']}",
        f"#define PROTO_BOOT_MS {p['boot_ms']}",
        "",
        f"#define LIMIT_CHANNELS {lim['channels']}",
        f"#define LIMIT_DUTY_FULL_SCALE {lim['duty_full_scale']}U",
        f"#define LIMIT_PWM_FULL_SCALE {lim['pwm_full_scale']}U",
        f"#define LIMIT_HARD_MAX_DUTY {spec.hard_max_duty}U",
        f"#define LIMIT_WATCHDOG_TIMEOUT_MS_DEFAULT {lim['watchdog_timeout_ms_default']}U",
        f"#define LIMIT_WATCHDOG_TIMEOUT_MS_MIN {lim['watchdog_timeout_ms_min']}U",
        f"#define LIMIT_WATCHDOG_TIMEOUT_MS_MAX {lim['watchdog_timeout_ms_max']}U",
        f"#define LIMIT_HARDWARE_WATCHDOG_MS {lim['hardware_watchdog_ms']}",
        "",
    ]
    for key in ("enable", "in_a", "in_b"):
        vals = ", ".join(str(int(v)) for v in spec.pins[key])
        out.append(f"#define PINS_{key.upper()} {{{vals}}}")
    out.append("")
    for name, code in spec.errors.items():
        out.append(f"#define ERR_{name.upper()} {int(code)}")
    out.append("")
    for name, bit in spec.flags.items():
        out.append(f"#define FLAG_{name.upper()} (1U << {int(bit)})")
    out.append("")
    for m in spec.messages.values():
        out.append(f"#define MSG_{m.name} 0x{m.code:02X}")
        out.append(f"#define MSG_{m.name}_LEN {m.payload_size}")
        for f in m.fields:
            out.append(f"#define MSG_{m.name}_OFF_{f.name.upper()} {f.offset}")
    out += ["", "#endif /* MAGCARRIER_PROTOCOL_H */", ""]
    return "\n".join(out)
