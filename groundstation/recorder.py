"""Record every MAVLink message seen to MCAP, plus Foxglove-ready derived channels.

Channels
--------
- ``/mavlink/{sysid}/{compid}/{NAME}``: every message, JSON per :mod:`groundstation.schemas`
  (schema ``mavlink.{NAME}``); ``NAMED_VALUE_FLOAT``/``NAMED_VALUE_INT`` get one channel per
  name, ``/mavlink/{sysid}/{compid}/NAMED_VALUE_FLOAT/{name}``. ``sequence`` = MAVLink seq,
  ``log_time`` = ``publish_time`` = receive time (ns since the Unix epoch by default).
- ``/vehicle/pose``, ``/truth/pose`` (``foxglove.PoseInFrame``): the estimate (1/1) and the
  emulator's truth (1/25) ``LOCAL_POSITION_NED`` with the latest attitude of the same
  component (``ATTITUDE_QUATERNION``/``HIL_STATE_QUATERNION``/``ATTITUDE``).
- ``/tf`` (``foxglove.FrameTransform``): ``world`` -> ``base_link`` (estimate) and
  ``world`` -> ``truth`` (truth).
- ``/mpc/horizon`` (``foxglove.PosesInFrame``): the predicted horizon, emitted when
  ``DEBUG_FLOAT_ARRAY`` ``HZN_N``, ``HZN_E`` and ``HZN_A`` with the same ``time_usec`` have all
  arrived; points end at the first NaN.
- ``/events`` (``foxglove.Log``): every ``STATUSTEXT``.

Frame of the derived channels: Foxglove draws z up, so positions are given in the thesis's
frame ``world`` = x north, y west, z up: ``(x, y, z) = (n, -e, -d)``, a rotation by 180 deg
about north. The body frame is likewise FLU: the FRD->NED quaternion ``(w, x, y, z)``
becomes ``(w, x, -y, -z)`` (conjugation by the same rotation).

The writer runs on one thread; :meth:`McapRecorder.record` only appends to a bounded queue
(drops are counted, never silent), the chunk is closed and the file flushed at least every
``flush_interval_s`` so a killed recorder loses at most about that much.
"""

from __future__ import annotations

import atexit
import collections
import json
import math
import operator
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer

from groundstation.fast_json import wire_fields, wire_json
from groundstation.flight_columns import (
    ChannelSamples,
    FlightColumns,
    TextRow,
    finite,
    text_row,
    topic_kind,
)
from groundstation.mcap_internals import FastWriter
from groundstation.schemas import FOXGLOVE_SCHEMAS, SchemaError, message_to_json, schema_bytes_for
from qball_common.mavlink_internals import layout, message_class, wire_values
from qball_common.mavraw import WireMessage, payload_table

__all__ = ["FastWriter", "McapRecorder", "MemoryRecorder", "RecorderError",
           "install_signal_handlers", "message_json", "message_topic", "wire_json"]

_NAMED = ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT")
_HORIZON_NAMES = ("HZN_N", "HZN_E", "HZN_A")
# MAV_SEVERITY 0..7 -> foxglove.LogLevel (1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL)
_LOG_LEVEL = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}
_STOP = object()


class RecorderError(RuntimeError):
    """Misuse of the recorder (record before start, bad metadata)."""


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _stringify(meta: dict[str, Any], name: str) -> dict[str, str]:
    if not isinstance(meta, dict):
        raise RecorderError(f"metadata {name!r} must be a dict, got {type(meta).__name__}")
    return {
        str(k): v if isinstance(v, str) else json.dumps(v, default=str) for k, v in meta.items()
    }


def channel_key(msg: Any, name: str) -> tuple[Any, ...]:
    """(sysid, compid, name[, value name]) of message ``msg`` of type ``name``: its channel."""
    src = (msg.get_srcSystem(), msg.get_srcComponent(), name)
    return (*src, str(msg.name)) if name in _NAMED else src


def key_topic(key: tuple[Any, ...]) -> str:
    """The topic of channel ``key``: ``/mavlink/SYSID/COMPID/NAME[/VALUE_NAME]``."""
    return "/mavlink/" + "/".join(map(str, key))


def message_topic(msg: Any) -> tuple[tuple[Any, ...], str, str]:
    """(channel key, topic, message name) of one MAVLink message, as the recorder files it."""
    name = msg.get_type()
    key = channel_key(msg, name)
    return key, key_topic(key), name


def message_json(msg: Any, fast: bool = True) -> bytes:
    """The JSON the recorder writes for one MAVLink message (raises for what it cannot record:
    BAD_DATA, UNKNOWN_nnn, not a MAVLink message)."""
    wire = wire_values(msg) if fast else None
    data = None if wire is None else wire_json(msg.get_msgId(), wire)
    return message_to_json(msg) if data is None else data


class MemoryRecorder:
    """The ``/mavlink/`` rows of the topics ``where`` selects, kept in memory as
    :class:`McapRecorder` writes them (the same topic, sequence and receive time; the fields a
    reader's ``json.loads`` gives of the recorder's JSON: built from the wire values by
    :func:`~groundstation.fast_json.wire_fields` where the recorder's fast JSON applies, else
    ``json.loads`` of :func:`message_json`): a flight's metrics without writing its MCAP
    (``gcs scenario run --no-record``, campaign runs without ``--keep-logs``).

    :meth:`record` keeps a selected message as it is when the frame decoder built it (a checked
    frame of a type the dialect knows: unpacking it and its JSON cannot fail later) or carries
    its payload's wire values, else its fields at once; :meth:`rows` builds the row dicts from
    them, :meth:`columns` the metrics' columns without the dicts
    (:mod:`groundstation.flight_columns`), a channel of the frame decoder's messages unpacked in
    one call (:func:`~qball_common.mavraw.payload_table`).

    ``mavlink_count`` counts every message the MCAP would hold on a ``/mavlink/`` channel,
    selected or not (``messages_recorded``). Same lifecycle as :class:`McapRecorder`; no
    thread: :meth:`record` runs on the caller's thread.
    """

    def __init__(self, where: Callable[[str], bool]) -> None:
        self._where = where
        self._wanted: dict[tuple[Any, ...], str | None] = {}  # key -> topic if selected
        # WireMessage.frame_source() -> topic if selected
        self._by_source: dict[tuple[Any, ...], str | None] = {}
        # (topic, log_time_ns, sequence, the message (see record) or the fields of one)
        self._rows: list[tuple[str, int, int, Any]] = []
        self.mavlink_count = 0
        self.unrecorded = 0
        self.dropped = 0  # the recorder's counters, for the same checks
        self._started = self._finished = False

    def start(self) -> MemoryRecorder:
        if self._started:
            raise RecorderError("recorder already started")
        self._started = True
        return self

    def finish(self) -> None:
        self._finished = True

    def record(self, msg: Any, log_time_ns: int | None = None) -> bool:
        if not self._started or self._finished:
            self.dropped += 1
            return False
        try:
            kept: Any = msg
            if isinstance(msg, WireMessage):  # the frame decoder's: filed by its frame, kept
                source = msg.frame_source()       # as it is (a known type, a checked frame)
                wanted = self._by_source.get(source, "")
                if wanted == "":
                    wanted = self._by_source[source] = self._topic(msg, msg.get_type())
            else:
                name = msg.get_type()
                if name == "BAD_DATA" or name.startswith("UNKNOWN_"):
                    self.unrecorded += 1  # what McapRecorder cannot encode either
                    return True
                wanted = self._topic(msg, name)
                if wanted is not None and wire_values(msg) is None:  # its JSON's fields now
                    kept = json.loads(message_json(msg))
        except (SchemaError, AttributeError, TypeError, ValueError):
            self.unrecorded += 1
            return True
        self.mavlink_count += 1
        if wanted is not None:
            t_ns = time.time_ns() if log_time_ns is None else log_time_ns
            self._rows.append((wanted, t_ns, msg.get_seq(), kept))
        return True

    def _topic(self, msg: Any, name: str) -> str | None:
        """The topic of ``msg``'s channel if ``where`` selects it, else None (once a channel)."""
        key = channel_key(msg, name)
        wanted = self._wanted.get(key, "")
        if wanted == "":  # a new channel: its topic, and whether it is selected
            topic = key_topic(key)
            wanted = self._wanted[key] = topic if self._where(topic) else None
        return wanted

    def rows(self) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
        """``(topic, log_time_ns, sequence, fields)`` in arrival order, as
        :func:`groundstation.logio.read_messages` gives a file's."""
        for topic, t_ns, seq, kept in self._rows:
            yield topic, t_ns, seq, _fields(kept)

    def columns(self) -> FlightColumns:
        """The metrics' channels (:data:`~groundstation.flight_columns.CHANNELS`), texts and
        stamps of the rows, as :func:`~groundstation.flight_columns.columns_from_rows` gives
        them of :meth:`rows`, read from the wire values (fields of a non-finite float NaN)."""
        by_topic: dict[str, list[int]] = {}
        for i, row in enumerate(self._rows):
            by_topic.setdefault(row[0], []).append(i)
        rows = self._rows
        channels: dict[str, ChannelSamples] = {}
        stamp_rows = []
        texts: list[TextRow] = []
        for topic, idx in by_topic.items():
            kind, names, stamp = topic_kind(topic)
            if kind == "text":
                texts.extend(text_row(i, rows[i][1], names, _fields(rows[i][3])) for i in idx)
                continue
            if kind != "channel" or (not names and stamp is None):
                continue
            want = list(names)
            if stamp is not None and stamp[0] not in want:
                want.append(stamp[0])
            kept = [rows[i][3] for i in idx]
            log_ns = [rows[i][1] for i in idx]
            got = _wire_samples(kept, want, idx, log_ns) or ChannelSamples.of(
                want, idx, log_ns, _values(kept, want))
            if names:
                channels[topic] = ChannelSamples(got.order, got.log_ns,
                                                 {n: got.fields[n] for n in names})
            if stamp is not None:
                stamp_rows.append((got.order, got.fields[stamp[0]] / stamp[1]))
        texts.sort()
        return FlightColumns.build(channels, texts, stamp_rows, len(rows))


def _fields(kept: Any) -> dict[str, Any]:
    """The JSON fields of a kept message (see :class:`MemoryRecorder`)."""
    if isinstance(kept, dict):
        return kept
    fields = wire_fields(kept.get_msgId(), wire_values(kept))
    return json.loads(message_json(kept)) if fields is None else fields


_pickers: dict[tuple[int, tuple[str, ...]], Callable[[Any], tuple[Any, ...]]] = {}


def _wire_samples(kept: list[Any], names: list[str], order: list[int],
                  log_ns: list[int]) -> ChannelSamples | None:
    """One channel's samples unpacked at once from the payloads of its messages
    (:func:`~qball_common.mavraw.payload_table`), when every one is a frame decoder's
    message; else None."""
    if not kept or not all(isinstance(k, WireMessage) for k in kept):
        return None
    table = payload_table(kept[0].get_msgId(), [k.frame_payload() for k in kept])
    if table is None:
        return None
    return ChannelSamples(np.array(order, dtype=np.int64), np.array(log_ns, dtype=np.int64),
                          {n: finite(table[n].astype(float)) for n in names})


def _values(kept: list[Any], names: list[str]) -> list[tuple[Any, ...]]:
    """The values of fields ``names`` of one channel's kept messages (one message type),
    straight from their wire values (a non-finite float as it is: ``ChannelSamples.of`` makes
    it NaN), or from the fields kept of a message without them."""
    pick: Callable[[Any], tuple[Any, ...]] | None = None
    out: list[tuple[Any, ...]] = []
    for k in kept:
        if isinstance(k, dict):
            out.append(tuple(k.get(n) for n in names))
            continue
        if pick is None:
            pick = _picker(k.get_msgId(), names)
        out.append(pick(wire_values(k)))
    return out


def _picker(msgid: int, names: list[str]) -> Callable[[Any], tuple[Any, ...]]:
    """The values of fields ``names`` from a message's wire values (cached per id and names)."""
    key = (msgid, tuple(names))
    pick = _pickers.get(key)
    if pick is None:
        pos = layout(message_class(msgid)).wire_pos
        get = operator.itemgetter(*[pos[n] for n in names])
        pick = _pickers[key] = get if len(names) > 1 else _one(get)
    return pick


def _one(get: Callable[[Any], Any]) -> Callable[[Any], tuple[Any, ...]]:
    return lambda w: (get(w),)


class McapRecorder:
    """Thread-safe MCAP sink for MAVLink messages.

    Parameters
    ----------
    out : str, Path or binary file object
        Where to write. A path is opened (and closed by :meth:`finish`); a file object is
        written and flushed but left open (tests use ``io.BytesIO``).
    metadata : dict, optional
        Metadata records to write at start, ``{record_name: {key: value}}``, e.g.
        ``{"vehicle": {...}, "parameters": {...}, "mission": {...}}``. Non-string values are
        stored as JSON.
    flush_interval_s : float
        Longest time, in s, between chunk closes / file flushes (crash-loss bound).
    queue_size : int
        Bound of the record queue; messages beyond it are counted in ``dropped``.
    derived : bool
        Also write the Foxglove channels described in the module docstring.
    compression : str
        ``"zstd"``, ``"lz4"`` or ``"none"``.
    fast : bool
        Lean paths that write the same file: JSON from the wire values of messages the
        client's ``FrameDecoder`` built, and a leaner MCAP ``add_message``. False runs the
        general encoder and the library's writer for everything (the benchmark's baseline).
    derivers : sequence, optional
        More derived channels: objects with ``feed(msg, t_ns) -> [(topic, schema name,
        schema JSON, message JSON)]`` (e.g. :class:`groundstation.scene.SceneDeriver`), called
        on the writer thread after each MAVLink message.
    taps : sequence, optional
        ``tap(topic, schema name, schema JSON, message JSON, log_time_ns)`` for every message
        written, MAVLink and derived (e.g. :class:`groundstation.live.LiveView`); a tap that
        raises is counted in ``tap_errors`` and the recording goes on.
    """

    def __init__(
        self,
        out: str | Path | BinaryIO,
        metadata: dict[str, dict[str, Any]] | None = None,
        flush_interval_s: float = 1.0,
        *,
        queue_size: int = 500_000,
        derived: bool = True,
        compression: str = "zstd",
        fast: bool = True,
        derivers: Sequence[Any] = (),
        taps: Sequence[Callable[[str, str, bytes, bytes, int], None]] = (),
    ) -> None:
        if not flush_interval_s > 0:
            raise RecorderError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        if queue_size < 1:
            raise RecorderError(f"queue_size must be >= 1, got {queue_size}")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        if compression not in comp:
            raise RecorderError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self._out = out
        self._initial_meta = dict(metadata or {})
        for name, meta in self._initial_meta.items():
            _stringify(meta, name)
        self.flush_interval_s = float(flush_interval_s)
        self.queue_size = int(queue_size)
        self.derived = derived
        self.fast = fast
        self._compression = comp[compression]
        self._derivers = list(derivers)
        self._taps = list(taps)
        self._schema_data: dict[str, bytes] = {}
        self.tap_errors = 0
        self._queue: collections.deque[Any] = collections.deque()
        self._thread: threading.Thread | None = None
        self._writer: Writer | None = None
        self._file: BinaryIO | None = None
        self._own_file = False
        self._finished = False
        self._started = False
        self._lock = threading.Lock()
        self._error: BaseException | None = None
        # writer-thread state
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[Any, ...], int] = {}
        self._attitude: dict[tuple[int, int], tuple[float, float, float, float]] = {}
        self._horizon: dict[str, tuple[int, list[float]]] = {}
        self._quat_seen: set[tuple[int, int]] = set()
        # counters
        self.counts: dict[str, int] = collections.defaultdict(int)
        self.dropped = 0
        self.unrecorded = 0
        self.recorded = 0
        self.derived_written = 0
        self.flushes = 0
        self.queue_high_water = 0

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> McapRecorder:
        """Open the output, write the header and metadata, start the writer thread."""
        if self._started:
            raise RecorderError("recorder already started")
        if isinstance(self._out, str | Path):
            path = Path(self._out)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "wb")  # noqa: SIM115 - closed in finish()
            self._own_file = True
        else:
            self._file = self._out
        self._writer = (FastWriter if self.fast else Writer)(self._file,
                                                              compression=self._compression)
        self._writer.start(profile="", library="qball-mpc groundstation")
        self._writer.add_metadata(
            "recording",
            {"start_time_ns": str(time.time_ns()), "writer": "groundstation.recorder",
             "frame": "derived channels: world = x north, y west, z up (thesis frame)"},
        )
        for name, meta in self._initial_meta.items():
            self._writer.add_metadata(name, _stringify(meta, name))
        self._file.flush()
        self._started = True
        self._thread = threading.Thread(target=self._run, name="mcap-recorder", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> McapRecorder:
        return self if self._started else self.start()

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def record(self, msg: Any, log_time_ns: int | None = None) -> bool:
        """Enqueue one pymavlink message (cheap, thread safe).

        Returns False when the message was dropped (queue full or recorder not running).
        """
        q = self._queue
        if not self._started or self._finished or len(q) >= self.queue_size:
            self.dropped += 1
            return False
        q.append((msg, time.time_ns() if log_time_ns is None else log_time_ns))
        return True

    def set_metadata(self, name: str, meta: dict[str, Any]) -> None:
        """Write a metadata record ``name`` (e.g. ``"parameters"``) from any thread."""
        if not self._started or self._finished:
            raise RecorderError("set_metadata needs a started, unfinished recorder")
        self._queue.append((_META, (name, _stringify(meta, name))))

    def finish(self) -> None:
        """Drain the queue, write summary and index, close what we opened. Idempotent."""
        with self._lock:
            if self._finished or not self._started:
                self._finished = True
                return
            self._finished = True
        self._queue.append((_STOP, None))
        if self._thread is not None:
            self._thread.join()
        assert self._writer is not None and self._file is not None
        self._writer.finish()
        self._file.flush()
        if self._own_file:
            self._file.close()
        if self._error is not None:
            raise RecorderError(f"writer thread failed: {self._error!r}") from self._error

    @property
    def stats(self) -> dict[str, Any]:
        """Counters: recorded, dropped (must stay 0), unrecorded, per-topic counts, flushes."""
        return {
            "recorded": self.recorded,
            "dropped": self.dropped,
            "unrecorded": self.unrecorded,
            "derived": self.derived_written,
            "flushes": self.flushes,
            "queue_high_water": self.queue_high_water,
            "topics": dict(self.counts),
        }

    # -- writer thread ---------------------------------------------------------------------
    def _run(self) -> None:
        q = self._queue
        w = self._writer
        assert w is not None and self._file is not None
        last_flush = time.monotonic()
        dirty = False
        try:
            while True:
                if not q:
                    now = time.monotonic()
                    if dirty and now - last_flush >= self.flush_interval_s:
                        w.flush()
                        self.flushes += 1
                        last_flush, dirty = now, False
                    time.sleep(0.002)
                    continue
                self.queue_high_water = max(self.queue_high_water, len(q))
                # batch: at most ~flush interval of work between flush checks
                for _ in range(min(len(q), 2000)):
                    item, t_ns = q.popleft()
                    if item is _STOP:
                        return
                    if item is _META:
                        w.add_metadata(*t_ns)
                        continue
                    self._write(item, t_ns)
                    dirty = True
                now = time.monotonic()
                if dirty and now - last_flush >= self.flush_interval_s:
                    w.flush()
                    self.flushes += 1
                    last_flush, dirty = now, False
        except BaseException as exc:  # keep the error for finish(); never die silently
            self._error = exc
            # keep draining so record() callers are not blocked forever
            while q:
                item, _ = q.popleft()
                if item is _STOP:
                    return

    def _schema_id(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            assert self._writer is not None
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._schemas[name] = sid
        return sid

    def _channel(self, key: tuple[Any, ...], topic: str, schema_name: str, data: bytes) -> int:
        cid = self._channels.get(key)
        if cid is None:
            assert self._writer is not None
            sid = self._schema_id(schema_name, data)
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[key] = cid
        return cid

    def _write(self, msg: Any, t_ns: int) -> None:
        try:
            data = message_json(msg, self.fast)
            key, topic, name = message_topic(msg)
        except (SchemaError, AttributeError, TypeError, ValueError):
            self.unrecorded += 1  # BAD_DATA, UNKNOWN_nnn or not a MAVLink message
            return
        sysid, compid = key[0], key[1]
        cid = self._channels.get(key)
        if cid is None:
            cid = self._channel(key, topic, f"mavlink.{name}", schema_bytes_for(name))
        assert self._writer is not None
        self._writer.add_message(cid, t_ns, data, t_ns, msg.get_seq())
        self.recorded += 1
        self.counts[topic] += 1
        if self._taps:
            self._tap(topic, f"mavlink.{name}", schema_bytes_for(name), data, t_ns)
        if self.derived:
            self._derive(name, sysid, compid, msg, t_ns)
            for deriver in self._derivers:
                for d_topic, d_schema, d_schema_data, d_data in deriver.feed(msg, t_ns):
                    self._emit_bytes(d_topic, d_schema, d_data, t_ns, d_schema_data)

    def _tap(self, topic: str, schema: str, schema_data: bytes, data: bytes, t_ns: int) -> None:
        for tap in self._taps:
            try:
                tap(topic, schema, schema_data, data, t_ns)
            except Exception:  # noqa: BLE001 - a viewer's failure must not end the recording
                self.tap_errors += 1

    # -- derived Foxglove channels ---------------------------------------------------------
    def _emit(self, topic: str, schema: str, obj: dict[str, Any], t_ns: int) -> None:
        data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        self._emit_bytes(topic, schema, data, t_ns)

    def _derive(self, name: str, sysid: int, compid: int, msg: Any, t_ns: int) -> None:
        src = (sysid, compid)
        if name in ("ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION"):
            if name == "ATTITUDE_QUATERNION":
                q = (msg.q1, msg.q2, msg.q3, msg.q4)
            else:
                q = tuple(msg.attitude_quaternion)
            if all(math.isfinite(v) for v in q):
                self._attitude[src] = q
                self._quat_seen.add(src)
        elif name == "ATTITUDE":
            # Euler attitude only when this component sends no quaternion
            vals = (msg.roll, msg.pitch, msg.yaw)
            if src not in self._quat_seen and all(math.isfinite(v) for v in vals):
                self._attitude[src] = _quat_from_euler(*vals)
        elif name == "LOCAL_POSITION_NED":
            pos = (msg.x, msg.y, msg.z)
            if not all(math.isfinite(v) for v in pos):
                return
            w, x, y, z = self._attitude.get(src, (1.0, 0.0, 0.0, 0.0))
            truth = compid != 1
            if self.fast and type(t_ns) is int and all(
                    type(v) is float for v in (*pos, w, x, y, z)):
                self._emit_pose_fast(truth, pos, (x, y, z, w), t_ns)
                return
            # NED -> world (x north, y west, z up); FRD -> FLU: q -> (w, x, -y, -z)
            position = {"x": pos[0], "y": -pos[1], "z": -pos[2]}
            orientation = {"x": x, "y": -y, "z": -z, "w": w}
            self._emit(
                "/truth/pose" if truth else "/vehicle/pose",
                "foxglove.PoseInFrame",
                {"timestamp": _time(t_ns), "frame_id": "world",
                 "pose": {"position": position, "orientation": orientation}},
                t_ns,
            )
            self._emit(
                "/tf",
                "foxglove.FrameTransform",
                {"timestamp": _time(t_ns), "parent_frame_id": "world",
                 "child_frame_id": "truth" if truth else "base_link",
                 "translation": position, "rotation": orientation},
                t_ns,
            )
        elif name == "STATUSTEXT":
            self._emit(
                "/events",
                "foxglove.Log",
                {"timestamp": _time(t_ns), "level": _LOG_LEVEL.get(int(msg.severity), 0),
                 "message": str(msg.text), "name": f"{sysid}/{compid}", "file": "", "line": 0},
                t_ns,
            )
        elif name == "DEBUG_FLOAT_ARRAY" and str(msg.name) in _HORIZON_NAMES:
            self._horizon[str(msg.name)] = (int(msg.time_usec), list(msg.data))
            stamps = {self._horizon[n][0] for n in _HORIZON_NAMES if n in self._horizon}
            if len(self._horizon) == 3 and len(stamps) == 1:
                self._emit_horizon(t_ns)
                self._horizon.clear()

    def _emit_pose_fast(self, truth: bool, pos: tuple[float, ...],
                        xyzw: tuple[float, ...], t_ns: int) -> None:
        """The two messages of the general LOCAL_POSITION_NED branch, formatted directly.

        Only for plain finite floats and an int time, so ``%r`` prints what ``json.dumps``
        prints; the key order is the dicts' order there.
        """
        x, y, z, w = xyzw
        stamp = _STAMP % (t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        p = _XYZ % (pos[0], -pos[1], -pos[2])
        q = _XYZW % (x, -y, -z, w)
        pose = _POSE % (stamp, p, q)
        tf = _TF % (stamp, "truth" if truth else "base_link", p, q)
        self._emit_bytes("/truth/pose" if truth else "/vehicle/pose", "foxglove.PoseInFrame",
                         pose.encode(), t_ns)
        self._emit_bytes("/tf", "foxglove.FrameTransform", tf.encode(), t_ns)

    def _emit_bytes(self, topic: str, schema: str, data: bytes, t_ns: int,
                    schema_data: bytes | None = None) -> None:
        key = ("derived", topic)
        cid = self._channels.get(key)
        if cid is None:
            if schema_data is None:
                schema_data = json.dumps(FOXGLOVE_SCHEMAS[schema]).encode()
            self._schema_data[topic] = schema_data
            cid = self._channel(key, topic, schema, schema_data)
        assert self._writer is not None
        self._writer.add_message(cid, t_ns, data, t_ns, 0)
        self.derived_written += 1
        if self._taps:
            self._tap(topic, schema, self._schema_data[topic], data, t_ns)

    def _emit_horizon(self, t_ns: int) -> None:
        axes = []
        for n in _HORIZON_NAMES:
            vals = self._horizon[n][1][1:]
            pts = []
            for v in vals:
                if not math.isfinite(v):
                    break
                pts.append(float(v))
            axes.append(pts)
        count = min(len(a) for a in axes)
        if self.fast and type(t_ns) is int:  # points are plain floats: format directly
            poses_json = ",".join([_HZN_POSE % (axes[0][i], -axes[1][i], axes[2][i])
                                   for i in range(count)])
            stamp = _STAMP % (t_ns // 1_000_000_000, t_ns % 1_000_000_000)
            self._emit_bytes("/mpc/horizon", "foxglove.PosesInFrame",
                             (_HZN % (stamp, poses_json)).encode(), t_ns)
            return
        ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        poses = [
            {"position": {"x": axes[0][i], "y": -axes[1][i], "z": axes[2][i]},
             "orientation": ident}
            for i in range(count)
        ]
        self._emit(
            "/mpc/horizon",
            "foxglove.PosesInFrame",
            {"timestamp": _time(t_ns), "frame_id": "world", "poses": poses},
            t_ns,
        )


_META = object()
# JSON of the derived pose channels, in the key order of the dicts _derive builds
_STAMP = '{"sec":%d,"nsec":%d}'
_XYZ = '{"x":%r,"y":%r,"z":%r}'
_XYZW = '{"x":%r,"y":%r,"z":%r,"w":%r}'
_POSE = '{"timestamp":%s,"frame_id":"world","pose":{"position":%s,"orientation":%s}}'
_TF = ('{"timestamp":%s,"parent_frame_id":"world","child_frame_id":"%s",'
       '"translation":%s,"rotation":%s}')
_HZN = '{"timestamp":%s,"frame_id":"world","poses":[%s]}'
_HZN_POSE = ('{"position":{"x":%r,"y":%r,"z":%r},'
             '"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}')


def install_signal_handlers(
    recorder: McapRecorder, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> Callable[[], None]:
    """Finish ``recorder`` on SIGINT/SIGTERM and at exit; returns a function that uninstalls.

    After finishing, the previous handler runs (SIGINT raises KeyboardInterrupt as usual;
    SIGTERM with the default handler exits with status 128 + 15). Call from the main thread.
    """
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        try:
            recorder.finish()
        finally:
            prev = previous.get(signum)
            if callable(prev):
                prev(signum, frame)
            elif prev == signal.SIG_IGN:
                pass
            else:
                sys.exit(128 + signum)

    for s in signals:
        previous[s] = signal.signal(s, handler)
    atexit.register(recorder.finish)

    def uninstall() -> None:
        for s, prev in previous.items():
            signal.signal(s, prev)
        atexit.unregister(recorder.finish)

    return uninstall
