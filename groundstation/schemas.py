"""JSON Schemas and JSON codecs for MAVLink messages recorded to MCAP.

Every recorded MAVLink message is stored as a JSON object with one key per pymavlink field
(``fieldnames`` order). The schema (JSON Schema draft 2020-12, MCAP schema encoding
``jsonschema``, name ``mavlink.{NAME}``) is generated from the pymavlink message class:
integer types carry their range, ``char[N]`` is a string of at most N characters, other
arrays are arrays with ``minItems = maxItems = N``, floats are ``["number", "null"]``.

JSON has no NaN/Inf, so a non-finite float is written as ``null``. To keep replay exact,
every value JSON cannot hold exactly is also stored, as the hex of its little-endian wire
bytes, under the optional key ``_raw`` (``{"vx": "0000c07f", "data[3]": "0000807f"}``);
the same is done for a ``char[]`` field that is not valid UTF-8. :func:`json_to_message`
reads ``_raw`` back, so a re-encoded payload is byte-identical to the recorded one.

Also holds the Foxglove JSON schemas of the derived channels (``foxglove.PoseInFrame``,
``foxglove.PosesInFrame``, ``foxglove.FrameTransform``, ``foxglove.Log``).
"""

from __future__ import annotations

import functools
import json
import math
import struct
import threading
from typing import Any

from qball_common.link import mavlink
from qball_common.mavlink_internals import MESSAGE_CLASSES, char_bytes, layout

__all__ = [
    "FOXGLOVE_SCHEMAS",
    "SchemaError",
    "encode_frame",
    "json_schema_for",
    "json_to_message",
    "message_class",
    "message_to_dict",
    "message_to_json",
    "schema_bytes_for",
]

_DRAFT = "https://json-schema.org/draft/2020-12/schema"

_INT_RANGES: dict[str, tuple[int, int]] = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
}
_FLOAT_FMT = {"float": "<f", "double": "<d"}
_MAX_ENUM_NAMES = 64  # list enum names in the description only when the enum is small


class SchemaError(ValueError):
    """An unknown MAVLink message name or stored fields that do not fit the message."""


@functools.cache
def _classes_by_name() -> dict[str, type[Any]]:
    return {cls.msgname: cls for cls in MESSAGE_CLASSES.values()}


def message_class(name: str) -> type[Any]:
    """The pymavlink class of message ``name`` (e.g. ``"HEARTBEAT"``); SchemaError if unknown."""
    try:
        return _classes_by_name()[name]
    except KeyError:
        raise SchemaError(f"unknown MAVLink message {name!r} (not in the common dialect)") from None


@functools.cache
def _field_layout(name: str) -> tuple[tuple[str, str, int], ...]:
    """(field, type, array_length) in ``fieldnames`` order (array_lengths is wire order)."""
    lay = layout(message_class(name))
    return tuple((f, t, lay.length(f)) for f, t in zip(lay.fields, lay.types, strict=True))


def _field_schema(cls: type[Any], field: str, ftype: str, n: int) -> dict[str, Any]:
    desc_parts = []
    unit = cls.fieldunits_by_name.get(field)
    if unit:
        desc_parts.append(f"unit {unit}")
    enum_name = cls.fieldenums_by_name.get(field)
    if enum_name:
        entries = mavlink.enums.get(enum_name, {})
        names = [
            f"{k}={e.name}" for k, e in sorted(entries.items()) if not e.name.endswith("_ENUM_END")
        ]
        if 0 < len(names) <= _MAX_ENUM_NAMES:
            desc_parts.append(f"enum {enum_name}: " + ", ".join(names))
        else:
            desc_parts.append(f"enum {enum_name}")
    base: dict[str, Any]
    if ftype == "char":
        base = {"type": "string"}
        if n:
            base["maxLength"] = n
        else:
            base["maxLength"] = 1
    elif ftype in _FLOAT_FMT:
        base = {"type": ["number", "null"]}
    elif ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        base = {"type": "integer", "minimum": lo, "maximum": hi}
    else:  # pragma: no cover - every common-dialect type is listed above
        raise SchemaError(f"{cls.msgname}.{field}: unsupported MAVLink type {ftype!r}")
    if ftype != "char" and n:
        out: dict[str, Any] = {"type": "array", "items": base, "minItems": n, "maxItems": n}
    else:
        out = base
    desc_parts.insert(0, f"{ftype}[{n}]" if n else ftype)
    out["description"] = "; ".join(desc_parts)
    return out


@functools.cache
def _schema_cached(name: str) -> str:
    cls = message_class(name)
    props: dict[str, Any] = {}
    for field, ftype, n in _field_layout(name):
        props[field] = _field_schema(cls, field, ftype, n)
    props["_raw"] = {
        "type": "object",
        "description": "exact wire bytes (hex, little-endian) of values JSON cannot hold: "
        "non-finite floats (key 'field' or 'field[i]') and non-UTF-8 char arrays",
        "additionalProperties": {"type": "string", "pattern": "^([0-9a-f]{2})*$"},
    }
    schema = {
        "$schema": _DRAFT,
        "title": f"mavlink.{name}",
        "description": f"MAVLink message {name} (id {cls.id}), common dialect, from pymavlink",
        "type": "object",
        "properties": props,
        "required": [f for f, _, _ in _field_layout(name)],
        "additionalProperties": False,
    }
    return json.dumps(schema, sort_keys=False)


def json_schema_for(msg_type_name: str) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of message ``msg_type_name``, e.g. ``"ATTITUDE"``.

    Cached; returns a fresh dict each call so callers may modify it.
    """
    return json.loads(_schema_cached(msg_type_name))


def schema_bytes_for(msg_type_name: str) -> bytes:
    """The schema of :func:`json_schema_for` as UTF-8 JSON bytes (the MCAP schema data)."""
    return _schema_cached(msg_type_name).encode()


def _float_json(v: float, fmt: str, key: str, raw: dict[str, str]) -> float | None:
    v = float(v)
    if math.isfinite(v):
        return v
    raw[key] = struct.pack(fmt, v).hex()
    return None


def message_to_dict(msg: Any) -> dict[str, Any]:
    """Fields of a pymavlink message as a JSON-ready dict (non-finite floats -> None).

    Raises
    ------
    SchemaError
        If the message type is not in the common dialect (e.g. ``BAD_DATA``).
    """
    name = msg.get_type()
    out: dict[str, Any] = {}
    raw: dict[str, str] = {}
    for field, ftype, n in _field_layout(name):
        if ftype == "char":
            b = char_bytes(msg, field)
            try:
                out[field] = b.decode("utf-8")
            except UnicodeDecodeError:
                out[field] = b.decode("utf-8", errors="backslashreplace")[: max(n, 1)]
                raw[field] = b.hex()
            continue
        v = getattr(msg, field)
        fmt = _FLOAT_FMT.get(ftype)
        if fmt is not None:
            if n:
                out[field] = [_float_json(x, fmt, f"{field}[{i}]", raw) for i, x in enumerate(v)]
            else:
                out[field] = _float_json(v, fmt, field, raw)
        elif n:
            out[field] = [int(x) for x in v]
        else:
            out[field] = int(v)
    if raw:
        out["_raw"] = raw
    return out


def message_to_json(msg: Any) -> bytes:
    """UTF-8 JSON of :func:`message_to_dict` (compact, NaN/Inf as null)."""
    return json.dumps(message_to_dict(msg), separators=(",", ":"), allow_nan=False).encode()


def _float_back(v: Any, fmt: str, key: str, raw: dict[str, str], where: str) -> float:
    if key in raw:
        try:
            return float(struct.unpack(fmt, bytes.fromhex(raw[key]))[0])
        except (ValueError, struct.error) as exc:
            raise SchemaError(f"{where}: bad _raw entry {key!r}: {exc}") from None
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SchemaError(f"{where}: field {key!r} must be a number, got {v!r}")
    return float(v)


def json_to_message(name: str, obj: dict[str, Any]) -> Any:
    """Rebuild a pymavlink message of type ``name`` from its stored fields.

    Parameters
    ----------
    name : str
        MAVLink message name, e.g. ``"LOCAL_POSITION_NED"``.
    obj : dict
        Fields as written by :func:`message_to_dict` (``_raw`` honoured, missing
        extension fields default to zero).

    Raises
    ------
    SchemaError
        Unknown message, a required field missing, or a value of the wrong kind.
    """
    cls = message_class(name)
    if not isinstance(obj, dict):
        raise SchemaError(f"{name}: stored fields must be an object, got {type(obj).__name__}")
    raw = obj.get("_raw") or {}
    args: list[Any] = []
    for field, ftype, n in _field_layout(name):
        if field not in obj:
            raise SchemaError(f"{name}: missing field {field!r}")
        v = obj[field]
        if ftype == "char":
            if field in raw:
                args.append(bytes.fromhex(raw[field]))
            else:
                if v is None:
                    v = ""
                if not isinstance(v, str):
                    raise SchemaError(f"{name}: field {field!r} must be a string, got {v!r}")
                args.append(v.encode("utf-8"))
            continue
        fmt = _FLOAT_FMT.get(ftype)
        where = name
        if n:
            if not isinstance(v, list) or len(v) != n:
                raise SchemaError(f"{name}: field {field!r} must be a list of {n} values")
            if fmt is not None:
                args.append(
                    [_float_back(x, fmt, f"{field}[{i}]", raw, where) for i, x in enumerate(v)]
                )
            else:
                if not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                    raise SchemaError(f"{name}: field {field!r} must hold integers")
                args.append(list(v))
        elif fmt is not None:
            args.append(_float_back(v, fmt, field, raw, where))
        else:
            if isinstance(v, bool) or not isinstance(v, int):
                raise SchemaError(f"{name}: field {field!r} must be an integer, got {v!r}")
            args.append(v)
    try:
        return cls(*args)
    except Exception as exc:  # pymavlink constructors raise assorted errors
        raise SchemaError(f"{name}: cannot build message: {exc}") from exc


_tls = threading.local()


def encode_frame(msg: Any, sysid: int, compid: int, seq: int) -> bytes:
    """Pack ``msg`` as a MAVLink 2 frame with the given header (for replay: original ids/seq).

    Raises
    ------
    SchemaError
        If a field value does not fit its wire type (``struct.error`` from pymavlink).
    """
    mav = getattr(_tls, "mav", None)
    if mav is None:
        mav = mavlink.MAVLink(None)
        _tls.mav = mav
    mav.srcSystem = sysid
    mav.srcComponent = compid
    mav.seq = seq % 256
    try:
        return bytes(msg.pack(mav))
    except struct.error as exc:
        raise SchemaError(f"{msg.get_type()}: value out of range for the wire type: {exc}") from exc


# -- Foxglove schemas (https://github.com/foxglove/schemas, jsonschema flavour) ----------------
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VEC3 = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUAT = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _VEC3, "orientation": _QUAT},
}

FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame",
        "description": "An array of timestamped poses for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "poses": {"type": "array", "items": _POSE},
        },
    },
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _VEC3,
            "rotation": _QUAT,
        },
    },
    "foxglove.Log": {
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": {
                "title": "foxglove.LogLevel",
                "oneOf": [
                    {"title": t, "const": i}
                    for i, t in enumerate(["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"])
                ],
            },
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    },
}
