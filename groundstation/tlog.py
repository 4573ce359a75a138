"""Convert recordings between MCAP and ``.tlog``, the MAVLink world's telemetry log.

A tlog (MAVProxy, QGroundControl, Mission Planner; read by MAVExplorer and UAV Log Viewer) is
a plain sequence of records: an 8-byte big-endian timestamp in microseconds since the Unix
epoch, then one raw MAVLink frame (v1 or v2), as pymavlink's ``mavlogfile`` writes and reads
them.

- MCAP -> tlog: every message of the ``/mavlink/{sysid}/{compid}/{NAME}[/{name}]`` channels,
  re-encoded from its stored fields as replay does (its original sysid, compid and seq, so the
  payload is byte-identical to the recorded one), stamped with its receive time (``log_time``,
  cut to whole microseconds). The derived Foxglove channels are not MAVLink and are left out.
- tlog -> MCAP: each frame is decoded (CRC checked) and given to :class:`~groundstation.
  recorder.McapRecorder` with its tlog time as receive time, so the file has the same channels,
  schemas and derived Foxglove channels as a live recording; ``gcs report`` and ``gcs replay``
  take it. Frames the common dialect does not know (e.g. ArduPilot's own messages) and bytes
  that are no frame are counted and skipped, never silently.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Any

from groundstation.logio import read_messages
from groundstation.replay import parse_topic
from groundstation.schemas import SchemaError, encode_frame, json_to_message
from qball_common.link import mavlink

__all__ = ["TlogError", "convert", "mcap_to_tlog", "tlog_to_mcap"]

_STAMP = struct.Struct(">Q")
_V1, _V2 = 0xFE, 0xFD
_SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = 13


class TlogError(ValueError):
    """Not a file this converter reads, or an unknown pair of extensions."""


def mcap_to_tlog(mcap_path: str | Path, tlog_path: str | Path) -> dict[str, int]:
    """Write every recorded MAVLink message of ``mcap_path`` to ``tlog_path``.

    Returns ``{"frames": written, "derived": Foxglove messages left out, "bad": stored fields
    that no longer encode}``.
    """
    counts = {"frames": 0, "derived": 0, "bad": 0}
    with open(tlog_path, "wb") as out:
        for topic, log_ns, seq, fields in read_messages(mcap_path):
            ids = parse_topic(topic)
            if ids is None:
                counts["derived"] += 1
                continue
            try:
                frame = encode_frame(json_to_message(ids[2], fields), ids[0], ids[1], seq)
            except SchemaError:
                counts["bad"] += 1
                continue
            out.write(_STAMP.pack(log_ns // 1000))
            out.write(frame)
            counts["frames"] += 1
    return counts


def _frame_len(buf: bytes | memoryview, i: int) -> int | None:
    """Length of the MAVLink frame starting at ``buf[i]``, None if no frame starts there."""
    if i + 3 > len(buf):
        return None
    magic, plen = buf[i], buf[i + 1]
    if magic == _V1:
        return 6 + plen + 2
    if magic == _V2:
        return 10 + plen + 2 + (_SIGNATURE_LEN if buf[i + 2] & _SIGNED else 0)
    return None


def iter_tlog(tlog_path: str | Path, counts: dict[str, int]) -> Any:
    """``(time_us, message)`` of each frame of a tlog; fills ``counts`` (``frames``,
    ``unknown``: ids not in the common dialect, ``bad``: CRC or decode failures,
    ``skipped_bytes``: bytes between frames, e.g. a truncated last record)."""
    data = Path(tlog_path).read_bytes()
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    i, n = 0, len(data)
    while i + 8 < n:
        (t_us,) = _STAMP.unpack_from(data, i)
        length = _frame_len(data, i + 8)
        if length is None or i + 8 + length > n:
            # no frame after this stamp: step one byte and look again (pymavlink does the same)
            counts["skipped_bytes"] += 1
            i += 1
            continue
        frame = bytearray(data[i + 8:i + 8 + length])
        i += 8 + length
        try:
            msg = mav.decode(frame)
        except mavlink.MAVError:  # CRC or length mismatch
            counts["bad"] += 1
            continue
        if msg is None or msg.get_type() == "BAD_DATA":
            counts["bad"] += 1
            continue
        if msg.get_type().startswith("UNKNOWN"):  # an id outside the common dialect
            counts["unknown"] += 1
            continue
        counts["frames"] += 1
        yield t_us, msg
    counts["skipped_bytes"] += max(0, n - i)


def tlog_to_mcap(tlog_path: str | Path, mcap_path: str | Path) -> dict[str, int]:
    """Record the frames of ``tlog_path`` into ``mcap_path`` as the recorder does live.

    Returns ``{"frames", "unknown", "bad", "skipped_bytes", "recorded"}``.
    """
    from groundstation.recorder import McapRecorder

    counts = {"frames": 0, "unknown": 0, "bad": 0, "skipped_bytes": 0}
    meta = {"source": {"tlog": str(tlog_path), "converter": "gcs log convert"}}
    from groundstation.scene import SceneDeriver

    rec = McapRecorder(mcap_path, metadata=meta, derivers=[SceneDeriver()])  # as `gcs record`
    rec.start()
    queue = getattr(rec, "_queue", None)  # back-pressure: the recorder's queue drops when full
    try:
        for t_us, msg in iter_tlog(tlog_path, counts):
            while queue is not None and len(queue) >= rec.queue_size // 2:
                time.sleep(0.002)
            if not rec.record(msg, log_time_ns=t_us * 1000):
                raise TlogError(f"{mcap_path}: the recorder dropped a message")
    finally:
        rec.finish()
    if counts["frames"] == 0:
        raise TlogError(f"{tlog_path}: no MAVLink frame found (not a tlog?); "
                        f"{counts['skipped_bytes']} bytes skipped")
    return {**counts, "recorded": int(rec.stats["recorded"])}


def convert(src: str | Path, dst: str | Path) -> dict[str, int]:
    """Convert by extension: ``.mcap`` -> ``.tlog`` or ``.tlog`` -> ``.mcap``."""
    a, b = Path(src).suffix.lower(), Path(dst).suffix.lower()
    if Path(src).resolve() == Path(dst).resolve():
        raise TlogError(f"{dst}: convert needs a different output file")
    if (a, b) == (".mcap", ".tlog"):
        return mcap_to_tlog(src, dst)
    if (a, b) == (".tlog", ".mcap"):
        return tlog_to_mcap(src, dst)
    raise TlogError(f"cannot convert {a or 'no extension'} to {b or 'no extension'}: "
                    "give IN and OUT as .mcap and .tlog (either way)")
