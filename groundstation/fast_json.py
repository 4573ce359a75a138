"""The recorder's fast JSON: a message's JSON straight from its wire-order payload values.

:func:`wire_json` gives the bytes :func:`groundstation.schemas.message_to_json` gives (tested
for every common-dialect message), with one %-format per message id instead of a dict and
``json.dumps``; it declines (None) whatever needs the general encoder. :func:`wire_fields` gives
what ``json.loads`` of those bytes gives, without the text (the metrics' rows of a flight that
is not recorded, :class:`groundstation.recorder.MemoryRecorder`).
"""

from __future__ import annotations

import json
import operator
from collections.abc import Callable
from typing import Any, TypeVar

from qball_common.mavlink_internals import layout, message_class

__all__ = ["wire_fields", "wire_json"]

_FLOAT_TYPES = ("float", "double")
_ascii_json = json.encoder.encode_basestring_ascii  # what json.dumps uses for str (C)

# (format, values getter, floats getter, char slots) per message id; None = no fast path
_JsonPlan = tuple[str, Callable[[Any], Any], Callable[[Any], Any] | None, tuple[int, ...]]
_json_plans: dict[int, _JsonPlan | None] = {}
_P = TypeVar("_P")


def _getter(idx: list[int]) -> Callable[[Any], Any] | None:
    if not idx:
        return None
    if len(idx) == 1:
        k = idx[0]
        return lambda t: (t[k],)
    return operator.itemgetter(*idx)


def _fields_layout(msgid: int) -> tuple[Any, dict[str, str], dict[str, int]] | None:
    """(layout, type by field, wire array length by field) of a message id; None if unknown."""
    cls = message_class(msgid)
    if cls is None:
        return None
    lay = layout(cls)
    return (lay, dict(zip(lay.fields, lay.types, strict=True)),
            dict(zip(lay.wire_fields, lay.wire_lengths, strict=True)))


def _cached_plan(cache: dict[int, _P | None], build: Callable[[Any, dict[str, str],
                 dict[str, int]], _P], msgid: int) -> _P | None:
    """The plan of ``msgid`` in ``cache``, built from its layout the first time (None, kept
    too, for an id the dialect does not know)."""
    found = _fields_layout(msgid)
    plan = cache[msgid] = None if found is None else build(*found)
    return plan


def _json_plan(lay: Any, types: dict[str, str], lengths: dict[str, int]) -> _JsonPlan:
    """A %-format that prints the JSON of :func:`message_to_json` from wire-order values."""
    parts: list[str] = []
    perm: list[int] = []
    floats: list[int] = []
    chars: list[int] = []
    for name in lay.fields:  # message_to_dict's key order
        pos, n = lay.wire_pos[name], lengths[name]
        ftype = types[name]
        if ftype == "char":
            chars.append(len(perm))
            perm.append(pos)
            parts.append(f'"{name}":%s')
            continue
        spec = "%r" if ftype in _FLOAT_TYPES else "%d"
        idx = list(range(pos, pos + n)) if n else [pos]
        perm.extend(idx)
        if ftype in _FLOAT_TYPES:
            floats.extend(idx)
        parts.append(f'"{name}":' + ("[" + ",".join([spec] * n) + "]" if n else spec))
    values = _getter(perm)
    assert values is not None  # every common-dialect message has a field
    return "{" + ",".join(parts) + "}", values, _getter(floats), tuple(chars)


def wire_json(msgid: int, wire: tuple[Any, ...] | None) -> bytes | None:
    """The bytes :func:`~groundstation.schemas.message_to_json` gives, from wire values.

    ``wire`` is the payload unpacked with the class's struct
    (:func:`~qball_common.mavlink_internals.wire_values` of a message the frame decoder built).
    None when the message needs the general encoder: no wire values, a non-finite float
    (``null`` plus ``_raw``), a ``char`` field that is not UTF-8, or an unknown id.
    """
    plan = (_json_plans[msgid] if msgid in _json_plans
            else _cached_plan(_json_plans, _json_plan, msgid))
    if plan is None or wire is None:
        return None
    fmt, values, floats, chars = plan
    if floats is not None:
        total = sum(floats(wire))
        if total - total != 0.0:  # NaN or Inf somewhere (or an overflowing sum): general path
            return None
    vals = values(wire)
    if chars:
        vals = list(vals)
        for i in chars:
            try:
                vals[i] = _ascii_json(vals[i].rstrip(b"\x00").decode("utf-8"))
            except UnicodeDecodeError:
                return None
    return (fmt % tuple(vals)).encode()


# (name, wire position, array length (0: scalar), char) per field, and the floats getter
_FieldsPlan = tuple[tuple[tuple[str, int, int, bool], ...], Callable[[Any], Any] | None]
_fields_plans: dict[int, _FieldsPlan | None] = {}


def _fields_plan(lay: Any, types: dict[str, str], lengths: dict[str, int]) -> _FieldsPlan:
    fields: list[tuple[str, int, int, bool]] = []
    floats: list[int] = []
    for name in lay.fields:  # message_to_dict's key order, as wire_json writes them
        pos, n, ftype = lay.wire_pos[name], lengths[name], types[name]
        if ftype == "char":
            fields.append((name, pos, 0, True))
            continue
        if ftype in _FLOAT_TYPES:
            floats.extend(range(pos, pos + n) if n else [pos])
        fields.append((name, pos, n, False))
    return tuple(fields), _getter(floats)


def wire_fields(msgid: int, wire: tuple[Any, ...] | None) -> dict[str, Any] | None:
    """``json.loads(wire_json(msgid, wire))``, built from the wire values without the JSON text;
    None exactly where :func:`wire_json` is None (the general encoder's cases)."""
    plan = (_fields_plans[msgid] if msgid in _fields_plans
            else _cached_plan(_fields_plans, _fields_plan, msgid))
    if plan is None or wire is None:
        return None
    fields, floats = plan
    if floats is not None:
        total = sum(floats(wire))
        if total - total != 0.0:  # NaN or Inf: wire_json declines these too
            return None
    out: dict[str, Any] = {}
    for name, pos, n, char in fields:
        if char:
            try:
                out[name] = wire[pos].rstrip(b"\x00").decode("utf-8")
            except UnicodeDecodeError:
                return None
        else:
            out[name] = list(wire[pos:pos + n]) if n else wire[pos]
    return out
