"""The samples a flight's metrics read, channel by channel, in columns.

:func:`groundstation.metrics.flight_from_columns` turns a :class:`FlightColumns` into the
metrics' :class:`~groundstation.flight.FlightArrays`. Two builders give one, and give the same
columns for the same messages (``tests/unit/test_flight_columns.py``):

- :func:`columns_from_rows`: a recording's ``(topic, log_time_ns, sequence, fields)`` rows in
  file order, as :func:`groundstation.logio.read_messages` reads them from an MCAP;
- :meth:`groundstation.recorder.MemoryRecorder.columns`: the wire values a flight that is not
  recorded kept in memory (``gcs scenario run --no-record``, campaign runs), without the row
  dicts between (their building was most of such a flight's ground CPU).

A channel's samples keep their place in the recording (``order``: the row's position among its
``/mavlink/`` rows), so what depends on the order across channels (the armed flag of the last
heartbeat before a duty sample, the vehicle time of the sender's last stamped message before a
text) is found by position. Every field is a float64 column; a non-finite float is NaN (the
recording writes it as ``null``, which the metrics read as NaN). No I/O here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qball_common.statustext import TextJoiner

__all__ = [
    "CHANNELS",
    "ChannelSamples",
    "FlightColumns",
    "TextRow",
    "anchor_field",
    "column",
    "columns_from_rows",
    "finite",
    "join_text_chunks",
    "text_row",
]

F = NDArray[np.float64]
I64 = NDArray[np.int64]

_TRUTH, _AUTOPILOT = "/mavlink/1/25/", "/mavlink/1/1/"
_NAMED = _AUTOPILOT + "NAMED_VALUE_FLOAT/"
# the metrics' channels: the emulator's truth (forwarded by the autopilot), the autopilot's own
TRUTH_POS, TRUTH_ATT = _TRUTH + "LOCAL_POSITION_NED", _TRUTH + "ATTITUDE"
TARGET, SERVO = _AUTOPILOT + "POSITION_TARGET_LOCAL_NED", _AUTOPILOT + "SERVO_OUTPUT_RAW"
HEARTBEAT, REACHED = _AUTOPILOT + "HEARTBEAT", _AUTOPILOT + "MISSION_ITEM_REACHED"
NAMED = _NAMED  # + the value's name
# The channels the metrics read, with the fields they read of each (STATUSTEXT aside: texts)
CHANNELS: dict[str, tuple[str, ...]] = {
    TRUTH_POS: ("time_boot_ms", "x", "y", "z"),
    TRUTH_ATT: ("time_boot_ms", "roll", "pitch"),
    TARGET: ("time_boot_ms", "type_mask", "x", "y", "z"),
    SERVO: ("time_usec", "servo1_raw", "servo2_raw", "servo3_raw", "servo4_raw"),
    HEARTBEAT: ("base_mode",),
    REACHED: ("seq",),
    **{_NAMED + n: ("time_boot_ms", "value")
       for n in ("QP_US", "TICK_US", "CTL_N", "SAT_N", "OUT_N", "SOFT_N")},
}


def anchor_field(topic: str) -> tuple[str, float] | None:
    """(time field, its units per s) of a channel whose messages stamp the autopilot's tick,
    None for any other: its set-point, its duties and every named value it sends. A text or a
    reached item without a time of its own takes the time of the last of these before it."""
    if topic.startswith(_NAMED):
        return "time_boot_ms", 1e3
    if topic == TARGET:
        return "time_boot_ms", 1e3
    if topic == SERVO:
        return "time_usec", 1e6
    return None


def column(values: Sequence[Any]) -> F:
    """Values as a float64 column, a non-finite one (or None, JSON's ``null``) as NaN."""
    return finite(np.array(values, dtype=float).ravel())


def finite(a: F) -> F:
    """``a`` with its non-finite entries NaN (in place)."""
    a[~np.isfinite(a)] = math.nan
    return a


@dataclasses.dataclass(frozen=True, slots=True)
class ChannelSamples:
    """One channel's samples in file order: their rows' places, receive times and fields."""

    order: I64
    log_ns: I64
    fields: dict[str, F]

    @classmethod
    def of(cls, names: Sequence[str], order: Sequence[int], log_ns: Sequence[int],
           values: Sequence[Sequence[Any]]) -> ChannelSamples:
        """From one ``values`` row per sample (the fields in the order of ``names``)."""
        table = finite(np.array(values, dtype=float).reshape(len(values), len(names)))
        return cls(np.array(order, dtype=np.int64), np.array(log_ns, dtype=np.int64),
                   {n: np.ascontiguousarray(table[:, i]) for i, n in enumerate(names)})

    def __len__(self) -> int:
        return len(self.order)


@dataclasses.dataclass(frozen=True, slots=True)
class FlightColumns:
    """The metrics' channels of one flight (:data:`CHANNELS`, a missing one empty), its texts
    ``(order, log_ns, "sysid/compid", text)``, the autopilot's stamps ``(order, t_s)`` (see
    :func:`anchor_field`) and the number of ``/mavlink/`` rows."""

    channels: dict[str, ChannelSamples]
    texts: tuple[tuple[int, int, str, str], ...]
    stamps: tuple[I64, F]
    mavlink_rows: int

    def get(self, topic: str) -> ChannelSamples:
        found = self.channels.get(topic)
        if found is None:
            names = CHANNELS[topic]
            found = ChannelSamples.of(names, [], [], [])
        return found

    @classmethod
    def build(cls, channels: dict[str, ChannelSamples], texts: Iterable[TextRow],
              stamp_rows: Iterable[tuple[I64, F]], mavlink_rows: int) -> FlightColumns:
        """With the stamps of every stamping channel merged in file order and the chunks of
        each long text joined (:func:`join_text_chunks`)."""
        parts = list(stamp_rows)
        order = np.concatenate([np.zeros(0, np.int64), *[p[0] for p in parts]])
        t_s = np.concatenate([np.zeros(0), *[p[1] for p in parts]])
        k = np.argsort(order, kind="stable")
        return cls(channels, join_text_chunks(texts), (order[k], t_s[k]), mavlink_rows)


# a STATUSTEXT row: (order, log_ns, "sysid/compid", text, id, chunk_seq)
TextRow = tuple[int, int, str, str, int, int]


def join_text_chunks(texts: Iterable[TextRow]) -> tuple[tuple[int, int, str, str], ...]:
    """``(order, log_ns, source, text)`` in file order, a long text's chunks (MAVLink 2: the
    same nonzero ``id``, ``chunk_seq`` from 0, a chunk shorter than 50 bytes the last) joined
    into one at its first chunk's place; a text whose last chunk never came is kept as far as
    it came. Joined by the ground client's own joiner (``qball_common.statustext``)."""
    out: list[list[Any]] = []
    open_at: dict[tuple[str, int], int] = {}  # a text not complete yet: its place in out
    joiners: dict[str, TextJoiner] = {}
    for order, log_ns, src, text, text_id, seq in sorted(texts):
        if not text_id:
            out.append([order, log_ns, src, text])
            continue
        key = (src, text_id)
        if seq == 0 or key not in open_at:
            open_at[key] = len(out)
            out.append([order, log_ns, src, ""])
        joiner = joiners.setdefault(src, TextJoiner())
        done = joiner.add_chunk(text, text_id, seq)
        out[open_at[key]][3] = joiner.so_far(text_id) if done is None else done
        if done is not None:
            del open_at[key]
    return tuple((int(o), int(ns), str(src), str(t)) for o, ns, src, t in out)


# what a topic is to the columns: ("channel", fields, stamp), ("text", source, None) or _SKIP
# (not MAVLink: not a row)
_Kind = tuple[str, Any, Any]
_SKIP: _Kind = ("skip", None, None)


def topic_kind(topic: str) -> _Kind:
    """``("channel", CHANNELS' fields or (), anchor_field)``, ``("text", "sysid/compid", None)``
    for a STATUSTEXT channel, or ``("skip", None, None)`` for a topic that is not MAVLink."""
    if not topic.startswith("/mavlink/"):
        return _SKIP
    parts = topic.split("/")
    if len(parts) > 4 and parts[4] == "STATUSTEXT":
        return ("text", f"{parts[2]}/{parts[3]}", None)
    return ("channel", CHANNELS.get(topic, ()), anchor_field(topic))  # (), None: only counted


def text_row(order: int, log_ns: int, src: str, d: dict[str, Any]) -> TextRow:
    """The :data:`TextRow` of a STATUSTEXT's fields."""
    return (order, log_ns, src, str(d["text"]), int(d.get("id") or 0),
            int(d.get("chunk_seq") or 0))


def columns_from_rows(rows: Iterable[tuple[str, int, int, dict[str, Any]]]) -> FlightColumns:
    """The columns of a recording's rows in file order (``(topic, log_time_ns, sequence,
    fields)``, as :func:`groundstation.logio.read_messages` gives them)."""
    kinds: dict[str, _Kind] = {}
    got: dict[str, tuple[list[int], list[int], list[tuple[Any, ...]]]] = {}
    stamps: dict[str, tuple[list[int], list[float]]] = {}
    texts: list[TextRow] = []
    n = 0
    for topic, log_ns, _seq, d in rows:
        kind = kinds.get(topic)
        if kind is None:
            kind = kinds[topic] = topic_kind(topic)
        if kind[0] == "skip":
            continue
        i = n
        n += 1
        if kind[0] == "text":
            texts.append(text_row(i, log_ns, kind[1], d))
        elif kind[0] == "channel":
            names, stamp = kind[1], kind[2]
            if names:
                o, t, v = got.setdefault(topic, ([], [], []))
                o.append(i)
                t.append(log_ns)
                v.append(tuple(d.get(k) for k in names))  # a field missing: NaN
            if stamp is not None and stamp[0] in d:
                so, st = stamps.setdefault(topic, ([], []))
                so.append(i)
                st.append(d[stamp[0]])
    channels = {topic: ChannelSamples.of(CHANNELS[topic], o, t, v)
                for topic, (o, t, v) in got.items()}
    stamp_rows = [(np.array(so, dtype=np.int64), column(st) / anchor_field(topic)[1])  # type: ignore[index]
                  for topic, (so, st) in stamps.items()]
    return FlightColumns.build(channels, texts, stamp_rows, n)
