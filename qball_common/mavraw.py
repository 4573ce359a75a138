"""MAVLink 2 frames as bytes: split a datagram, check a CRC, unpack a payload.

The fast path of the lockstep stack: a router that only passes a frame on needs neither
pymavlink's byte-by-byte parser nor a message object. Layout of an unsigned MAVLink 2 frame:
``0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE), payload[len], crc (2)``;
a signed one (``incompat & 1``) carries 13 more bytes of signature. The CRC covers bytes 1 ..
9 + len and the message's CRC_EXTRA byte.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

from fastcrc.crc16 import mcrf4xx as _mcrf4xx

from qball_common.link import mavlink

__all__ = ["HEADER_LEN", "FastEncoder", "RawFrame", "crc_ok", "field_index", "mcrf4xx",
           "payload_fields", "split_frames"]

HEADER_LEN = 10
STX = 0xFD
_CRC = struct.Struct("<H")
_HEADER = struct.Struct("<BBBBBBBHB")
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


class FastEncoder:
    """MAVLink 2 packing without pymavlink's per-message machinery.

    ``encode(cls, args)`` packs a message of pymavlink class ``cls`` from its constructor
    arguments (``cls.fieldnames`` order); :meth:`encode_msg` packs a message object. Byte-
    identical to ``msg.pack(mav)`` (tested); shares ``mav``'s sequence number and identity.
    Unsigned only: a signing link packs with pymavlink.
    """

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self._specs: dict[Any, tuple[Any, Any, list[int] | None, tuple[int, ...], int, int,
                                     bytes]] = {}
        self._getters: dict[Any, Any] = {}

    def _spec(self, cls: Any) -> tuple[Any, Any, list[int] | None, tuple[int, ...], int, int,
                                       bytes]:
        spec = self._specs.get(cls)
        if spec is None:
            names = list(cls.fieldnames)
            order = [names.index(n) for n in cls.ordered_fieldnames]
            types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
            # wire positions of numeric arrays (flattened); char[n] packs as one bytes item
            arrays = [i for i, (n, ln) in enumerate(zip(cls.ordered_fieldnames,
                                                        cls.array_lengths, strict=True))
                      if ln and types[n] != "char"]
            chars = tuple(i for i, n in enumerate(cls.ordered_fieldnames) if types[n] == "char")
            getter = operator.itemgetter(*order) if len(order) > 1 else (
                lambda a, _i=order[0]: (a[_i],))
            spec = (cls.unpacker, getter, arrays or None, chars, cls.id >> 16,
                    cls.id & 0xFFFF, bytes((cls.crc_extra,)))
            self._specs[cls] = spec
        return spec

    def encode(self, cls: Any, args: tuple[Any, ...]) -> bytes:
        packer, getter, arrays, chars, id_hi, id_lo, crc_extra = self._spec(cls)
        wire = getter(args)
        if chars:  # text given as str packs as its bytes (only the char fields are looked at)
            wire = list(wire)
            for i in chars:
                v = wire[i]
                if isinstance(v, str):
                    wire[i] = v.encode()
        if arrays is None:
            payload = packer.pack(*wire)
        else:
            flat: list[Any] = []
            k = 0
            for i in arrays:  # numeric arrays flattened in wire order
                flat.extend(wire[k:i])
                flat.extend(wire[i])
                k = i + 1
            flat.extend(wire[k:])
            payload = packer.pack(*flat)
        payload = payload.rstrip(b"\0") or payload[:1]  # MAVLink 2 trailing-zero truncation
        mav = self.mav
        body = _HEADER.pack(0xFD, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                            id_lo, id_hi) + payload
        mav.seq = (mav.seq + 1) % 256
        return body + _CRC.pack(_mcrf4xx(body[1:] + crc_extra))

    def encode_msg(self, msg: Any) -> bytes:
        """``msg.pack(mav)`` for an unsigned link, from the message object's fields.

        A char field is packed from its raw bytes (pymavlink keeps ``_<name>_raw`` beside the
        decoded text, and packs that), so the bytes are pymavlink's for any content.
        """
        cls = type(msg)
        get = self._getters.get(cls)
        if get is None:
            attrs = [f"_{n}_raw" if t == "char" else n
                     for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
            one = operator.attrgetter(*attrs)
            get = one if len(attrs) > 1 else (lambda m, _g=one: (_g(m),))
            self._getters[cls] = get
        return self.encode(cls, get(msg))
