"""The one module that relies on pymavlink's internals (its generated classes' layout and a
message object's private state); every fast path of the stack reaches them through here.

What we rely on, each checked by :func:`problems` (``tests/unit/test_mavlink_internals.py``
fails with the pymavlink version when one no longer holds):

- a generated message class's layout attributes: ``id``, ``msgname``, ``crc_extra``,
  ``unpacker`` (the ``struct.Struct`` of the full payload), ``fieldnames`` / ``fieldtypes``
  (constructor order), ``ordered_fieldnames`` / ``array_lengths`` (wire order, 0 = scalar),
  ``orders`` and ``lengths``; the dialect's ``mavlink_map`` (id -> class);
- beside each ``char[n]`` field ``f`` a message keeps ``_f_raw``, the bytes that ``pack`` packs;
- a constructor makes a ``char[n]`` field's text of its bytes up to the first NUL, decoded as
  ASCII with undecodable bytes replaced (what a :class:`~qball_common.mavraw.WireMessage`'s
  field reads without building the message);
- the private state ``MAVLink.decode`` leaves on a parsed message (``_msgbuf``, ``_payload``,
  ``_crc`` and the ``_header`` fields), which :func:`adopt_frame` writes the same way.

The version range this was written against is bounded in ``pyproject.toml`` (``pymavlink``).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import struct
from typing import Any

from qball_common.link import mavlink

__all__ = ["MESSAGE_CLASSES", "PYMAVLINK_VERSION", "WIRE_ATTR", "Layout", "adopt_frame",
           "char_attr", "char_bytes", "layout", "message_class", "problems", "wire_values"]

PYMAVLINK_VERSION = importlib.metadata.version("pymavlink")
# Our own attribute on a message the frame decoder built: the payload unpacked in wire order.
WIRE_ATTR = "_qb_wire"
# id -> message class of the common dialect (pymavlink's generated map)
MESSAGE_CLASSES: dict[int, Any] = mavlink.mavlink_map
_MAP = MESSAGE_CLASSES


@dataclasses.dataclass(frozen=True, slots=True)
class Layout:
    """How one message class lays out its fields on the wire and in its constructor.

    ``wire_pos[name]`` is the position of the field's first value in the payload unpacked
    with ``unpacker`` (numeric arrays flattened; a ``char[n]`` is one bytes item).
    """

    cls: Any
    msgid: int
    name: str
    crc_extra: int
    unpacker: struct.Struct
    fields: tuple[str, ...]  # constructor order
    types: tuple[str, ...]  # constructor order
    wire_fields: tuple[str, ...]  # wire order
    wire_lengths: tuple[int, ...]  # wire order, 0 = scalar
    wire_pos: dict[str, int]
    ctor_orders: tuple[int, ...]  # wire index of each constructor field
    wire_items: tuple[int, ...]  # wire order: unpacked items per field (a char[n] is 1)

    def length(self, field: str) -> int:
        """The array length of ``field`` (0 for a scalar)."""
        return self.wire_lengths[self.wire_fields.index(field)]


_layouts: dict[Any, Layout] = {}


def message_class(msgid: int) -> Any | None:
    """The pymavlink class of ``msgid`` in the common dialect, None if unknown."""
    return _MAP.get(msgid)


def layout(cls: Any) -> Layout:
    """The :class:`Layout` of a pymavlink message class (cached)."""
    lay = _layouts.get(cls)
    if lay is None:
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        pos: dict[str, int] = {}
        k = 0
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
            pos[name] = k
            k += n if n and types[name] != "char" else 1
        lay = Layout(cls, int(cls.id), str(cls.msgname), int(cls.crc_extra), cls.unpacker,
                     tuple(cls.fieldnames), tuple(cls.fieldtypes), tuple(cls.ordered_fieldnames),
                     tuple(cls.array_lengths), pos, tuple(cls.orders), tuple(cls.lengths))
        _layouts[cls] = lay
    return lay


def char_attr(field: str) -> str:
    """The attribute that holds the raw bytes of ``char`` field ``field`` (what pack packs)."""
    return f"_{field}_raw"


def char_bytes(msg: Any, field: str) -> bytes:
    """The wire bytes of a ``char`` field, NULs stripped (the decoded text loses non-UTF-8)."""
    raw = getattr(msg, f"_{field}_raw", None)
    if raw is None:
        raw = getattr(msg, field)
    if isinstance(raw, str):
        raw = raw.encode("utf-8")
    return bytes(raw).rstrip(b"\x00")


def adopt_frame(m: Any, data: bytes, start: int, end: int, wire: tuple[Any, ...]) -> None:
    """Give ``m`` (built from the frame ``data[start:end]``) the state ``MAVLink.decode`` gives
    a parsed message, and ``wire``, its payload unpacked in wire order (:func:`wire_values`)."""
    buf = bytearray(data[start:end])
    m._msgbuf = buf
    m._payload = buf[6:-2]  # as pymavlink's decode slices it
    m._crc = buf[-2] | buf[-1] << 8
    h = m._header  # MAVLink_header(msgId, incompat, compat, mlen, seq, srcSystem, srcComponent)
    h.compat_flags, h.mlen, h.seq = data[start + 3], data[start + 1], data[start + 4]
    h.srcSystem, h.srcComponent = data[start + 5], data[start + 6]
    m._qb_wire = wire  # WIRE_ATTR


def wire_values(msg: Any) -> tuple[Any, ...] | None:
    """The wire-order payload values :func:`adopt_frame` attached, None for any other message."""
    return getattr(msg, WIRE_ATTR, None)


_CLASS_ATTRS = ("id", "msgname", "crc_extra", "unpacker", "fieldnames", "fieldtypes",
                "ordered_fieldnames", "array_lengths", "orders", "lengths")
_DECODE_STATE = ("_msgbuf", "_payload", "_crc", "_header")
_HEADER_FIELDS = ("msgId", "incompat_flags", "compat_flags", "mlen", "seq", "srcSystem",
                  "srcComponent")


def _parsed(msg: Any, mav: Any) -> Any:
    frame = bytes(msg.pack(mav))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = parser.parse_buffer(frame) or []
    if len(out) != 1:
        raise AssertionError(f"parse_buffer gave {out!r} for its own frame")
    return out[0], frame


def problems() -> list[str]:
    """What this module relies on and the installed pymavlink no longer does ([] = all holds).

    Checks every common-dialect class's layout attributes, and on a few messages (scalars,
    arrays, a ``char[n]`` with non-UTF-8 bytes, extension fields) that the frame decoder builds
    the message ``MAVLink.parse_buffer`` builds, private state included, that ``_f_raw``
    holds each char field's wire bytes, and that a :class:`~qball_common.mavraw.WireMessage`
    reads each field (a char field's text too) as the parsed message has it.
    """
    from qball_common.mavraw import FrameDecoder  # (mavraw imports this module)

    out: list[str] = []
    for msgid, cls in sorted(_MAP.items()):
        missing = [a for a in _CLASS_ATTRS if not hasattr(cls, a)]
        if missing:
            out.append(f"{getattr(cls, '__name__', msgid)} lacks {missing}")
            continue
        try:
            lay = layout(cls)
        except (TypeError, ValueError) as exc:
            out.append(f"{cls.__name__}: layout does not line up: {exc}")
            continue
        items = sum(n if n and lay.types[lay.fields.index(f)] != "char" else 1
                    for f, n in zip(lay.wire_fields, lay.wire_lengths, strict=True))
        if len(lay.unpacker.unpack(bytes(lay.unpacker.size))) != items:
            out.append(f"{cls.__name__}: unpacker does not give one item per wire value")
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=9)
    samples = [
        mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
        # not ASCII (a valid UTF-8 letter, a stray byte) and text after a NUL: decoded as
        # ASCII with replacement and cut at the first NUL, as a WireMessage reads it
        mavlink.MAVLink_statustext_message(4, b"caf\xc3\xa9 \xff text\x00tail", 3, 1),
        mavlink.MAVLink_hil_actuator_controls_message(5, [0.5] * 16, 129, 1),
        mavlink.MAVLink_param_value_message(b"SIM_MASS", 1.5, 9, 20, 3),
    ]
    for sample in samples:
        try:
            got, frame = _parsed(sample, mav)
        except Exception as exc:  # any failure here is a change we rely on
            out.append(f"{sample.get_type()}: round trip failed: {exc!r}")
            continue
        name = got.get_type()
        lacking = [a for a in _DECODE_STATE if not hasattr(got, a)]
        lacking += [f"_header.{a}" for a in _HEADER_FIELDS if not hasattr(got._header, a)]
        lacking += [char_attr(f) for f, t in zip(got.fieldnames, got.fieldtypes, strict=True)
                    if t == "char" and not hasattr(got, char_attr(f))]
        if lacking:
            out.append(f"{name}: a parsed message lacks {lacking}")
            continue
        built = FrameDecoder().decode(frame)
        if not built:
            out.append(f"{name}: the frame decoder refused pymavlink's own frame")
            continue
        ours = dict(vars(built[0]))
        ours.pop(WIRE_ATTR, None)
        theirs = dict(vars(got))
        h_ours, h_theirs = vars(ours.pop("_header")), vars(theirs.pop("_header"))
        if ours != theirs or h_ours != h_theirs:
            diff = sorted(k for k in {*ours, *theirs} if ours.get(k) != theirs.get(k))
            diff += [f"_header.{k}" for k in {*h_ours, *h_theirs}
                     if h_ours.get(k) != h_theirs.get(k)]
            out.append(f"{name}: decode's message state differs from adopt_frame's in {diff}")
        for f, t in zip(got.fieldnames, got.fieldtypes, strict=True):
            if t == "char" and char_bytes(got, f) != bytes(getattr(sample, char_attr(f))):
                out.append(f"{name}: {char_attr(f)} does not hold the wire bytes")
        lazy = FrameDecoder().decode_lazy(frame)
        fields = list(got.fieldnames)
        if not lazy or [getattr(lazy[0], f) for f in fields] != [getattr(got, f) for f in fields]:
            out.append(f"{name}: a WireMessage's fields read otherwise than the parsed message's")
    return out
