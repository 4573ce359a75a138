"""MAVLink 2 frames as bytes: split a datagram, check a CRC, unpack a payload.

The fast path of the lockstep stack: a router that only passes a frame on needs neither
pymavlink's byte-by-byte parser nor a message object. Layout of an unsigned MAVLink 2 frame:
``0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE), payload[len], crc (2)``;
a signed one (``incompat & 1``) carries 13 more bytes of signature. The CRC covers bytes 1 ..
9 + len and the message's CRC_EXTRA byte.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

from fastcrc.crc16 import mcrf4xx as _mcrf4xx

from qball_common.link import mavlink

__all__ = ["HEADER_LEN", "RawFrame", "crc_ok", "field_index", "mcrf4xx", "payload_fields",
           "split_frames"]

HEADER_LEN = 10
STX = 0xFD
_CRC = struct.Struct("<H")
_MAP: dict[int, Any] = mavlink.mavlink_map
_CRC_EXTRA = {msgid: bytes((cls.crc_extra,)) for msgid, cls in _MAP.items()}


def mcrf4xx(data: bytes | bytearray | memoryview, initial: int = 0xFFFF) -> int:
    """MAVLink's X.25 CRC (CRC-16/MCRF4XX) at C speed (fastcrc, as pymavlink uses)."""
    return int(_mcrf4xx(bytes(data), initial))


class RawFrame(NamedTuple):
    """One frame of a datagram: ``data[start:end]`` is the whole frame."""

    msgid: int
    sysid: int
    compid: int
    start: int
    end: int


def split_frames(data: bytes) -> list[RawFrame] | None:
    """The unsigned MAVLink 2 frames that make up ``data`` exactly, CRC not yet checked.

    None when the datagram is anything else (a v1 frame, a signed frame, bytes before, after or
    between frames, a truncated frame): the caller hands such a datagram to the full parser,
    which counts what is bad.
    """
    out: list[RawFrame] = []
    n = len(data)
    i = 0
    while i < n:
        if n - i < HEADER_LEN + 2 or data[i] != STX or data[i + 2] != 0:
            return None
        end = i + HEADER_LEN + data[i + 1] + 2
        if end > n:
            return None
        out.append(RawFrame(data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16,
                            data[i + 5], data[i + 6], i, end))
        i = end
    return out


def crc_ok(data: bytes, frame: RawFrame) -> bool:
    """True when the frame's message id is known and its CRC (with CRC_EXTRA) is right."""
    extra = _CRC_EXTRA.get(frame.msgid)
    if extra is None:
        return False
    body = data[frame.start + 1:frame.end - 2]
    return _mcrf4xx(body + extra) == _CRC.unpack_from(data, frame.end - 2)[0]


def payload_fields(data: bytes, frame: RawFrame) -> tuple[Any, ...]:
    """The payload's values in wire order (arrays flattened; trailing zeros restored)."""
    cls = _MAP[frame.msgid]
    unpacker = cls.unpacker
    payload = data[frame.start + HEADER_LEN:frame.end - 2]
    if len(payload) < unpacker.size:
        payload = payload + bytes(unpacker.size - len(payload))
    return tuple(unpacker.unpack(payload[:unpacker.size]))


def field_index(cls: Any, names: Sequence[str]) -> list[int]:
    """Positions in :func:`payload_fields` of the first value of each named field."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    pos: dict[str, int] = {}
    k = 0
    for name, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        pos[name] = k
        k += length if length and types[name] != "char" else 1  # char[n] is one "ns" item
    return [pos[n] for n in names]
