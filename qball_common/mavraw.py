"""The stack's one MAVLink 2 frame codec: split a datagram, check a CRC, unpack a payload,
pack a message (:class:`FastEncoder`), build message objects (:class:`FrameDecoder`).

The fast path of the lockstep stack: a router that only passes a frame on needs neither
pymavlink's byte-by-byte parser nor a message object. Every fast path (the autopilot's router,
the emulator's actuator reader, the ground station's decoder, every unsigned ``UdpLink.send``)
goes through this module; what it needs of pymavlink's internals it takes from
:mod:`qball_common.mavlink_internals`. Layout of an unsigned MAVLink 2 frame:
``0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE), payload[len], crc (2)``;
a signed one (``incompat & 1``) carries 13 more bytes of signature. The CRC covers bytes 1 ..
9 + len and the message's CRC_EXTRA byte.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from fastcrc.crc16 import mcrf4xx as _mcrf4xx

from qball_common.mavlink_internals import (
    MESSAGE_CLASSES,
    WIRE_ATTR,
    Layout,
    adopt_frame,
    char_attr,
    layout,
)

__all__ = ["HEADER_LEN", "FastEncoder", "FrameDecoder", "OutMessage", "RawFrame", "WireMessage",
           "crc_ok", "field_index", "mcrf4xx", "one_payload", "payload_dtype", "payload_fields",
           "payload_table", "split_frames"]

HEADER_LEN = 10
STX = 0xFD
_CRC = struct.Struct("<H")
_HEADER = struct.Struct("<BBBBBBBHB")
_ADDR = struct.Struct("<BBHB")  # sysid, compid, msgid low 16 bits, msgid high 8 bits (at 5)
_tuple_new = tuple.__new__
_MAP = MESSAGE_CLASSES
_CRC_EXTRA = {msgid: bytes((layout(cls).crc_extra,)) for msgid, cls in _MAP.items()}
_UNPACKER = {msgid: layout(cls).unpacker for msgid, cls in _MAP.items()}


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
    new, unpack = _tuple_new, _ADDR.unpack_from
    while i < n:
        if n - i < HEADER_LEN + 2 or data[i] != STX or data[i + 2] != 0:
            return None
        end = i + HEADER_LEN + data[i + 1] + 2
        if end > n:
            return None
        sysid, compid, id_lo, id_hi = unpack(data, i + 5)
        # tuple.__new__ builds the named tuple without RawFrame.__new__'s Python frame
        out.append(new(RawFrame, (id_lo | id_hi << 16, sysid, compid, i, end)))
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
    unpacker = _UNPACKER[frame.msgid]
    start, stop = frame.start + HEADER_LEN, frame.end - 2
    if stop - start >= unpacker.size:  # a whole payload: unpacked in place
        return unpacker.unpack_from(data, start)
    return unpacker.unpack(data[start:stop] + bytes(unpacker.size - (stop - start)))


def one_payload(data: bytes, msgid: int) -> tuple[Any, ...] | None:
    """The payload values of a datagram that is exactly one good unsigned frame of ``msgid``
    no longer than the class knows; None for anything else (the full parser's job).

    :func:`split_frames` + :func:`crc_ok` + :func:`payload_fields` for one frame, without the
    list (the emulator runs it on every actuator frame).
    """
    n = len(data)
    if n < HEADER_LEN + 2 or data[0] != STX or data[2] != 0:
        return None
    plen = data[1]
    if n != HEADER_LEN + plen + 2 or (data[7] | data[8] << 8 | data[9] << 16) != msgid:
        return None
    unpacker = _UNPACKER.get(msgid)
    if unpacker is None or plen > unpacker.size:
        return None
    if _mcrf4xx(data[1:HEADER_LEN + plen] + _CRC_EXTRA[msgid]) != _CRC.unpack_from(data, n - 2)[0]:
        return None
    return unpacker.unpack(data[HEADER_LEN:n - 2] + bytes(unpacker.size - plen))


def field_index(cls: Any, names: Sequence[str]) -> list[int]:
    """Positions in :func:`payload_fields` of the first value of each named field."""
    pos = layout(cls).wire_pos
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
        self._getters: dict[Any, tuple[Any, Any]] = {}

    def _spec(self, cls: Any) -> tuple[Any, Any, list[int] | None, tuple[int, ...], int, int,
                                       bytes]:
        spec = self._specs.get(cls)
        if spec is None:
            lay = layout(cls)
            names = list(lay.fields)
            order = [names.index(n) for n in lay.wire_fields]
            types = dict(zip(lay.fields, lay.types, strict=True))
            # wire positions of numeric arrays (flattened); char[n] packs as one bytes item
            arrays = [i for i, (n, ln) in enumerate(zip(lay.wire_fields, lay.wire_lengths,
                                                        strict=True))
                      if ln and types[n] != "char"]
            chars = tuple(i for i, n in enumerate(lay.wire_fields) if types[n] == "char")
            getter = operator.itemgetter(*order) if len(order) > 1 else (
                lambda a, _i=order[0]: (a[_i],))
            spec = (lay.unpacker, getter, arrays or None, chars, lay.msgid >> 16,
                    lay.msgid & 0xFFFF, bytes((lay.crc_extra,)))
            self._specs[cls] = spec
        return spec

    def encode(self, cls: Any, args: tuple[Any, ...]) -> bytes:
        spec = self._specs.get(cls)
        if spec is None:
            spec = self._spec(cls)
        return self._pack(spec, spec[1](args))

    def _pack(self, spec: tuple[Any, Any, list[int] | None, tuple[int, ...], int, int, bytes],
              wire: Any) -> bytes:
        """The frame of one message from its field values in wire order."""
        packer, _, arrays, chars, id_hi, id_lo, crc_extra = spec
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
        seq = mav.seq
        body = _HEADER.pack(0xFD, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent,
                            id_lo, id_hi) + payload
        mav.seq = (seq + 1) % 256
        return body + _CRC.pack(_mcrf4xx(body[1:] + crc_extra))

    def encode_msg(self, msg: Any) -> bytes:
        """``msg.pack(mav)`` for an unsigned link, from the message object's fields (an
        :class:`OutMessage` from its arguments, a :class:`WireMessage` from its message).

        A char field is packed from its raw bytes (:func:`~qball_common.mavlink_internals.
        char_attr`, what pymavlink packs), so the bytes are pymavlink's for any content. The
        fields are read in wire order by one getter (no constructor-order tuple between).
        """
        cls = type(msg)
        if cls is OutMessage:  # packed from its constructor arguments
            return self.encode(msg.cls, msg.args)
        if isinstance(msg, WireMessage):  # a received message sent on: its pymavlink message
            msg = msg.message()
            cls = type(msg)
        plan = self._getters.get(cls)
        if plan is None:
            spec = self._specs.get(cls) or self._spec(cls)
            lay = layout(cls)
            types = dict(zip(lay.fields, lay.types, strict=True))
            attrs = [char_attr(n) if types[n] == "char" else n for n in lay.wire_fields]
            one = operator.attrgetter(*attrs)
            get = one if len(attrs) > 1 else (lambda m, _g=one: (_g(m),))
            plan = self._getters[cls] = (spec, get)
        spec, get = plan
        return self._pack(spec, get(msg))


# --- decoding into message objects -----------------------------------------------------------

def _arg_builder(lay: Layout) -> Callable[[tuple[Any, ...]], Any]:
    """Wire-order unpacked values -> constructor arguments, as pymavlink's decode builds them.

    ``ctor_orders[i]`` is the wire position of constructor field ``i``; ``wire_items`` are the
    wire-order item counts (a ``char[n]`` is one bytes item, NULs stripped at the end).
    """
    lengths = list(lay.wire_items)
    start = [sum(lengths[:k]) for k in range(len(lengths))]
    steps: list[tuple[int, int]] = [(start[o], lengths[o]) for o in lay.ctor_orders]
    chars = [i for i, t in enumerate(lay.types) if t == "char"]
    if len(steps) > 1 and all(n == 1 for _, n in steps):  # no arrays (a char[n] counts 1)
        pick = operator.itemgetter(*[tip for tip, _ in steps])
        if not chars:
            return pick  # scalars only: one C call

        def build_chars(t: tuple[Any, ...]) -> list[Any]:
            out = list(pick(t))
            for i in chars:
                out[i] = out[i].rstrip(b"\x00")
            return out

        return build_chars

    def build(t: tuple[Any, ...]) -> list[Any]:
        out: list[Any] = []
        for tip, n in steps:
            v = t[tip]
            if isinstance(v, bytes):
                out.append(v.rstrip(b"\x00"))
            elif n == 1:
                out.append(v)
            else:
                out.append(list(t[tip:tip + n]))
        return out

    return build


class _Kind:
    """What the decoder knows of one message id: its class, how to unpack and build it, and
    the :class:`WireMessage` subclass whose properties read its fields."""

    __slots__ = ("cls", "msgid", "name", "build", "wire_cls")

    def __init__(self, cls: Any) -> None:
        lay = layout(cls)
        self.cls, self.msgid, self.name, self.build = cls, lay.msgid, lay.name, _arg_builder(lay)
        types = dict(zip(lay.fields, lay.types, strict=True))
        props = {f: _field_property(lay.wire_pos[f], n, types[f] == "char")
                 for f, n in zip(lay.wire_fields, lay.wire_lengths, strict=True)}
        self.wire_cls: type[WireMessage] = type(
            f"Wire_{lay.name}", (WireMessage,), {"__slots__": (), **props})


def _field_property(pos: int, n: int, char: bool) -> property:
    """A field of a :class:`WireMessage` read from its unpacked payload as pymavlink's message
    has it: a ``char[n]`` as its text, a numeric array as a list, a scalar as itself."""
    if char:
        return property(lambda m: _char_text(m.payload_values()[pos]))
    if n:
        return property(lambda m: list(m.payload_values()[pos:pos + n]))
    return property(lambda m: m.payload_values()[pos])


def _char_text(raw: bytes) -> str:
    """A ``char[n]`` field's text as pymavlink's constructors make it (up to the first NUL,
    ASCII, undecodable bytes replaced); ``problems`` checks it against pymavlink."""
    return raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")


# numpy's type of each MAVLink field type (little-endian, as the wire)
_NP_TYPES = {"uint8_t": "<u1", "uint8_t_mavlink_version": "<u1", "int8_t": "<i1",
             "uint16_t": "<u2", "int16_t": "<i2", "uint32_t": "<u4", "int32_t": "<i4",
             "uint64_t": "<u8", "int64_t": "<i8", "float": "<f4", "double": "<f8"}
_dtypes: dict[int, np.dtype[Any] | None] = {}


def payload_dtype(msgid: int) -> np.dtype[Any] | None:
    """The numpy structured type of a whole payload of ``msgid`` (wire order, no padding; a
    ``char[n]`` as ``S{n}``, an array as a sub-array), None for an unknown id or one whose
    layout it would not match byte for byte."""
    if msgid in _dtypes:
        return _dtypes[msgid]
    cls = _MAP.get(msgid)
    dt: np.dtype[Any] | None = None
    if cls is not None:
        lay = layout(cls)
        types = dict(zip(lay.fields, lay.types, strict=True))
        parts: list[tuple[Any, ...]] = []
        for name, n in zip(lay.wire_fields, lay.wire_lengths, strict=True):
            t = types[name]
            if t == "char":
                parts.append((name, f"S{max(n, 1)}"))
            elif t in _NP_TYPES:
                parts.append((name, _NP_TYPES[t], (n,)) if n else (name, _NP_TYPES[t]))
            else:
                parts = []
                break
        if parts:
            dt = np.dtype(parts)
            if dt.itemsize != lay.unpacker.size:
                dt = None
    _dtypes[msgid] = dt
    return dt


def payload_table(msgid: int, payloads: Sequence[bytes]) -> np.ndarray | None:
    """Payloads of ``msgid`` as received (:meth:`WireMessage.frame_payload`) unpacked at once: one
    record of :func:`payload_dtype` each (trailing zeros restored), None where that type is
    None. The same values as :func:`payload_fields` of each (``tests/unit/
    test_ground_fast_decode.py``): a payload longer than the layout (a sender with a newer
    dialect's extension fields) is read up to the layout's size, as pymavlink reads it."""
    dt = payload_dtype(msgid)
    if dt is None:
        return None
    size = dt.itemsize
    zeros = bytes(size)
    buf = b"".join(p if len(p) == size else p + zeros[len(p):] if len(p) < size else p[:size]
                   for p in payloads)
    return np.frombuffer(buf, dtype=dt)


# where a named value's name (its last field, char[10]) starts in its payload
_NAME_LEN = 10
_NAME_AT = {lay.msgid: lay.unpacker.size - _NAME_LEN for lay in (
    layout(_MAP[251]), layout(_MAP[252])) if lay.wire_fields[-1] == "name"}


class WireMessage:
    """A received message kept as its frame, for a reader that needs little of most messages.

    The header (type, id, source, sequence) is read at once; the payload is unpacked the first
    time a field or :data:`~qball_common.mavlink_internals.WIRE_ATTR` is read; a field reads as
    the pymavlink message has it (a ``char[n]`` as its text, an array as a list); anything else
    (``to_dict``, ``_name_raw``, ``get_header``, private state) builds the pymavlink message
    ``MAVLink.decode`` builds (:meth:`message`, once) and reads it there. The ground station's
    client decodes every datagram of the lockstep stack into these: a campaign run's ground
    files its 42k messages by their header and reads the fields of those its metrics keep.

    Where it is not a pymavlink message: it is no instance of a pymavlink class (its class
    attributes, ``msgname`` or ``fieldnames``, are the message's: :meth:`message`); its fields
    are read-only; ``wire_message == parsed`` holds but pymavlink's ``parsed == wire_message``
    does not (compare :meth:`message`); it does not pickle (copy does). A value a constructor
    refuses would raise when the message is built, not when the frame is decoded (pymavlink
    2.4.50's constructors only assign; :meth:`FrameDecoder.decode` builds at once and hands such
    a datagram to the full parser).
    """

    __slots__ = ("_kind", "_data", "_frame", "_wire", "_msg")

    def __init__(self, kind: _Kind, data: bytes, frame: RawFrame) -> None:
        self._kind, self._data, self._frame = kind, data, frame
        self._wire: tuple[Any, ...] | None = None
        self._msg: Any = None

    def get_type(self) -> str:
        return self._kind.name

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._kind.msgid

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._frame.sysid

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._frame.compid

    def get_seq(self) -> int:
        return self._data[self._frame.start + 4]

    def frame_payload(self) -> bytes:
        """The payload's bytes as received (MAVLink 2 may have cut its trailing zeros):
        :func:`payload_table` unpacks many of one message id at once."""
        fr = self._frame
        return self._data[fr.start + HEADER_LEN:fr.end - 2]

    def frame_head(self) -> tuple[int, int, str, int]:
        """(system, component, type, sequence) in one call: what a reader of every message's
        header (the ground's telemetry state) reads."""
        fr = self._frame
        return fr.sysid, fr.compid, self._kind.name, self._data[fr.start + 4]

    def frame_source(self) -> tuple[Any, ...]:
        """(message id, system, component), and for a named value (``NAMED_VALUE_FLOAT`` /
        ``_INT``) its name's bytes as received: what a recorder files the message under, read
        off the frame without unpacking it (a name is its own channel; a recorder maps each of
        these to its channel once)."""
        fr = self._frame
        at = _NAME_AT.get(fr.msgid)
        if at is None:
            return fr[:3]
        s = fr.start + HEADER_LEN
        return (*fr[:3], self._data[s + at:min(s + at + _NAME_LEN, fr.end - 2)])

    def payload_values(self) -> tuple[Any, ...]:
        """The payload unpacked in wire order (unpacked once; also :data:`~qball_common.
        mavlink_internals.WIRE_ATTR`, as on a message :meth:`FrameDecoder.decode` built)."""
        wire = self._wire
        if wire is None:
            wire = self._wire = payload_fields(self._data, self._frame)
        return wire

    def message(self) -> Any:
        """The pymavlink message of this frame, as ``MAVLink.decode`` builds it (built once)."""
        m = self._msg
        if m is None:
            kind, fr, wire = self._kind, self._frame, self.payload_values()
            m = kind.cls(*kind.build(wire))
            adopt_frame(m, self._data, fr.start, fr.end, wire)
            self._msg = m
        return m

    def __getattr__(self, name: str) -> Any:  # not a field (those are properties): the message's
        if name.startswith("__") or name in _WIRE_SLOTS:  # copy's probes, an unset slot
            raise AttributeError(name)
        return getattr(self.message(), name)

    def __eq__(self, other: object) -> bool:
        return self.message() == (other.message() if isinstance(other, WireMessage) else other)

    __hash__ = None  # type: ignore[assignment]  # as pymavlink's messages (they define __eq__)

    def __str__(self) -> str:
        return str(self.message())

    def __repr__(self) -> str:
        return repr(self.message())


setattr(WireMessage, WIRE_ATTR, property(WireMessage.payload_values))  # what wire_values reads
_WIRE_SLOTS = frozenset(WireMessage.__slots__)


class OutMessage:
    """A message to send, kept as its pymavlink class and constructor arguments.

    ``OutMessage(cls, *args)`` stands for ``cls(*args)``: :meth:`FastEncoder.encode_msg` packs
    it straight from ``args`` (the same bytes, no message object built), and anything that
    reads it beyond its type (a field, ``pack`` on a signed link, ``to_dict``) reads the
    pymavlink message, built once (:meth:`message`). The autopilot's per-tick telemetry is
    made of these: building a pymavlink message and reading its fields back cost about 3 us a
    message, six or seven a frame. Arguments are as the constructor takes them (pymavlink's
    constructors only assign): a ``char[n]`` as ``bytes``, as pymavlink's constructor wants it.
    Equality is one-way, as :class:`WireMessage`'s: ``out == message`` compares the built
    message, while pymavlink's ``message == out`` is False (compare :meth:`message`).
    """

    __slots__ = ("cls", "args", "_msg")

    def __init__(self, cls: Any, *args: Any) -> None:
        self.cls, self.args = cls, args
        self._msg: Any = None

    def get_type(self) -> str:
        return str(self.cls.msgname)

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return int(self.cls.id)

    def message(self) -> Any:
        """``cls(*args)``, built once."""
        m = self._msg
        if m is None:
            m = self._msg = self.cls(*self.args)
        return m

    def __getattr__(self, name: str) -> Any:  # a field, pack, to_dict: the message's
        if name.startswith("__") or name in _OUT_SLOTS:
            raise AttributeError(name)
        return getattr(self.message(), name)

    def __eq__(self, other: object) -> bool:
        return bool(self.message() == (other.message() if isinstance(other, OutMessage)
                                       else other))

    __hash__ = None  # type: ignore[assignment]  # as pymavlink's messages

    def __str__(self) -> str:
        return str(self.message())

    def __repr__(self) -> str:
        return f"OutMessage({self.message()!r})"


_OUT_SLOTS = frozenset(OutMessage.__slots__)


class FrameDecoder:
    """Datagram -> messages without pymavlink's byte-by-byte parser.

    Handles a datagram made only of unsigned MAVLink 2 frames of known ids with good CRCs
    (what the stack sends); :meth:`decode` returns None for anything else (MAVLink 1, signed,
    unknown id, bad CRC, truncated, stray bytes), and the caller hands that datagram to the
    full parser, which counts what is bad. :meth:`decode` builds each message as pymavlink's
    ``decode`` builds it (same constructor arguments and private state, :func:`~qball_common.
    mavlink_internals.adopt_frame`), carrying its payload unpacked in wire order
    (``wire_values``), which the recorder turns into JSON without reading the attributes back;
    :meth:`decode_lazy` gives :class:`WireMessage` s, which build that message only when read
    beyond their header and fields.
    """

    def __init__(self) -> None:
        self._kinds: dict[int, _Kind | None] = {}
        self.decoded = 0
        self.refused = 0

    def _kind(self, msgid: int) -> _Kind | None:
        cls = _MAP.get(msgid)
        kind = self._kinds[msgid] = None if cls is None else _Kind(cls)
        return kind

    def decode_lazy(self, data: bytes) -> list[WireMessage] | None:
        """The messages of ``data`` as :class:`WireMessage` s (CRCs checked, payloads not yet
        unpacked), or None when it needs the full parser."""
        frames = split_frames(data)
        if not frames:
            self.refused += 1
            return None
        out: list[WireMessage] = []
        kinds = self._kinds
        for fr in frames:
            kind = kinds[fr.msgid] if fr.msgid in kinds else self._kind(fr.msgid)
            if kind is None or not crc_ok(data, fr):
                self.refused += 1
                return None
            out.append(kind.wire_cls(kind, data, fr))
        self.decoded += len(out)
        return out

    def decode(self, data: bytes) -> list[Any] | None:
        """The messages of ``data`` as pymavlink objects, or None when it needs the full
        parser."""
        msgs = self.decode_lazy(data)
        if msgs is None:
            return None
        try:
            return [m.message() for m in msgs]
        except Exception:  # a value a constructor refuses: let the full parser judge it
            self.decoded -= len(msgs)
            self.refused += 1
            return None
