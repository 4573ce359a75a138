"""Re-send a recording's MAVLink onto a link, re-encoded from the stored fields.

Each message on a ``/mavlink/{sysid}/{compid}/{NAME}[/{name}]`` channel is rebuilt with
:func:`groundstation.schemas.json_to_message` and packed as MAVLink 2 with its original
sysid, compid and seq, so its payload is byte-identical to the recorded one. Derived
(Foxglove) channels are not sent. Pacing uses absolute deadlines on ``time.monotonic``
(``start + (log_time - t0) / rate``), so timing errors do not accumulate.

``pace="vehicle"`` paces by vehicle time instead of receive time: a lockstep flight (a
scenario's, a campaign's) was received at 15-25x real time, and replayed as received it flies
past a ground station in seconds. The vehicle clock is the time stamp of the channels that
carry the vehicle's time (the autopilot's set-point, duties and named values, the emulator's
truth position and attitude: :func:`vehicle_time_s`); every other message goes out at the
vehicle time of the last stamped one before it, in the recorded order.

With a signing key (``signing=``, ``gcs --signing-key FILE replay``) each frame is signed
afresh on the way out (same ids, seq and payload; a new timestamp), so a signed ``onboard``
takes it; the recording itself never holds a signature or the key.
"""

from __future__ import annotations

import fnmatch
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.flight_columns import TRUTH_ATT, TRUTH_POS, anchor_field
from groundstation.logio import read_messages
from groundstation.schemas import SchemaError, encode_frame, json_to_message
from qball_common.ids import GCS_COMPID, GCS_SYSID
from qball_common.link import SigningConfig, UdpLink

__all__ = ["PACES", "ReplayError", "describe_skipped", "parse_topic", "replay", "vehicle_time_s"]

PACES = ("log", "vehicle")
_TRUTH_STAMPED = (TRUTH_POS, TRUTH_ATT)


class ReplayError(ValueError):
    """Bad replay arguments."""


def parse_topic(topic: str) -> tuple[int, int, str] | None:
    """``(sysid, compid, NAME)`` of a ``/mavlink/...`` topic, None for other topics."""
    parts = topic.split("/")
    if len(parts) < 5 or parts[1] != "mavlink" or not parts[2].isdigit() or not parts[3].isdigit():
        return None
    return int(parts[2]), int(parts[3]), parts[4]


def vehicle_time_s(topic: str, fields: dict[str, Any]) -> float | None:
    """The vehicle time (s) a recorded message carries, None for a channel that does not carry
    it (texts, heartbeats, the mission protocol, streams stamped otherwise)."""
    anchor = anchor_field(topic)
    if anchor is None and topic in _TRUTH_STAMPED:
        anchor = ("time_boot_ms", 1e3)
    if anchor is None:
        return None
    v = fields.get(anchor[0])
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v) / anchor[1]


def replay(
    path: str | Path,
    out: UdpLink | str,
    rate: float = 1.0,
    loop: bool = False,
    topics: list[str] | None = None,
    start_offset_s: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
    *,
    stop: threading.Event | None = None,
    max_loops: int | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    signing: SigningConfig | None = None,
    pace: str = "log",
) -> dict[str, Any]:
    """Send the recorded MAVLink of ``path`` to ``out`` at the recorded pace.

    Parameters
    ----------
    path : str or Path
        MCAP recording (finished or not).
    out : UdpLink or str
        An open link, or an endpoint string (``udpout:127.0.0.1:14550``) opened and closed
        here.
    rate : float
        Speed factor (1 = as recorded, 2 = twice as fast); 0 sends as fast as possible.
    loop : bool
        Start again at the end until ``stop`` is set (or ``max_loops`` passes).
    topics : list of str, optional
        Glob patterns on topics (``/mavlink/1/25/*``); None sends every MAVLink topic.
    start_offset_s : float
        Skip the first ``start_offset_s`` seconds (log time) of the recording.
    progress : callable, optional
        ``progress(sent, log_time_ns)`` after each message.
    stop : threading.Event, optional
        Set to end the replay early.
    signing : SigningConfig, optional
        Sign every frame sent (only when ``out`` is an endpoint string; an open link signs
        with its own configuration, if it has one).
    pace : {"log", "vehicle"}
        What ``rate`` scales: the receive times (``log``, as recorded) or the vehicle time the
        messages carry (``vehicle``, see the module's docstring); ``start_offset_s`` is log
        time either way.

    Returns
    -------
    dict
        ``sent``, ``skipped`` (topics filtered out or not MAVLink), ``bad`` (stored fields
        that no longer encode), ``send_failed``, ``loops``, ``wall_s``, ``max_late_s``, and
        ``skipped`` by category: ``skipped_derived`` (the Foxglove channels the recorder
        derives: not MAVLink, never sent), ``skipped_topics`` (outside ``topics``) and
        ``skipped_offset`` (before ``start_offset_s``; not in ``skipped``).
    """
    if not rate >= 0:
        raise ReplayError(f"rate must be >= 0, got {rate}")
    if pace not in PACES:
        raise ReplayError(f"pace must be one of {', '.join(PACES)}, got {pace!r}")
    by_vehicle = pace == "vehicle"
    per_s = 1.0 if by_vehicle else 1e9  # units of the message time per second
    if start_offset_s < 0:
        raise ReplayError(f"start_offset_s must be >= 0, got {start_offset_s}")
    if max_loops is not None and max_loops < 1:
        raise ReplayError(f"max_loops must be >= 1, got {max_loops}")
    own = isinstance(out, str)
    if signing is not None and not own:
        raise ReplayError("signing applies to an endpoint string; an open link has its own")
    link = (UdpLink(out, GCS_SYSID, GCS_COMPID, signing=signing).open() if isinstance(out, str)
            else out)
    counts = {"sent": 0, "skipped": 0, "bad": 0, "send_failed": 0, "loops": 0,
              "skipped_derived": 0, "skipped_topics": 0, "skipped_offset": 0}
    max_late = 0.0
    t_wall0 = clock()
    try:
        while True:
            t0_log: float | None = None
            t0_wall = clock()
            first_ns: int | None = None
            t_vehicle: float | None = None  # the vehicle clock: the last stamp seen
            for topic, log_ns, seq, fields in read_messages(path):
                if first_ns is None:
                    first_ns = log_ns
                if log_ns - first_ns < start_offset_s * 1e9:
                    counts["skipped_offset"] += 1
                    continue
                ids = parse_topic(topic)
                if ids is None or (
                    topics is not None and not any(fnmatch.fnmatchcase(topic, p) for p in topics)
                ):
                    counts["skipped"] += 1
                    counts["skipped_derived" if ids is None else "skipped_topics"] += 1
                    continue
                try:
                    msg = json_to_message(ids[2], fields)
                    frame = b"" if link.signing is not None else encode_frame(
                        msg, ids[0], ids[1], seq)
                except SchemaError:
                    counts["bad"] += 1
                    continue
                if by_vehicle:
                    tv = vehicle_time_s(topic, fields)
                    if tv is not None and (t_vehicle is None or tv > t_vehicle):
                        t_vehicle = tv  # it only moves on (a late stamp waits for nothing)
                # the message's time: vehicle s, or log ns (integers: exact differences)
                t_msg: float | None = t_vehicle if by_vehicle else log_ns
                if rate > 0 and t_msg is not None:
                    if t0_log is None:
                        t0_log, t0_wall = t_msg, clock()
                    deadline = t0_wall + (t_msg - t0_log) / per_s / rate
                    delay = deadline - clock()
                    if delay > 0:
                        sleep(delay)
                    max_late = max(max_late, clock() - deadline)
                if stop is not None and stop.is_set():
                    return _done(counts, clock() - t_wall0, max_late)
                if link.signing is not None:
                    link.mav.seq = seq % 256  # signed afresh, the recorded seq kept
                    try:
                        ok = link.send(msg, as_sysid=ids[0], as_compid=ids[1])
                    except Exception:  # noqa: BLE001 (a value pymavlink cannot pack)
                        counts["bad"] += 1
                        continue
                else:
                    ok = link.send_bytes(frame)
                if ok:
                    counts["sent"] += 1
                else:
                    counts["send_failed"] += 1
                if progress is not None:
                    progress(counts["sent"], log_ns)
            counts["loops"] += 1
            if not loop or (max_loops is not None and counts["loops"] >= max_loops):
                break
            if stop is not None and stop.is_set():
                break
    finally:
        if own:
            link.close()
    return _done(counts, clock() - t_wall0, max_late)


def _done(counts: dict[str, int], wall_s: float, max_late_s: float) -> dict[str, Any]:
    return {**counts, "wall_s": wall_s, "max_late_s": max_late_s}


def describe_skipped(summary: dict[str, Any]) -> str:
    """What the replay left out, by category, e.g. ``"8690 skipped: 8690 derived Foxglove
    messages (not MAVLink)"``; empty when nothing was."""
    parts = []
    for key, what in (("skipped_derived", "derived Foxglove messages (not MAVLink)"),
                      ("skipped_topics", "outside --topics"),
                      ("skipped_offset", "before --start-offset")):
        if summary.get(key):
            parts.append(f"{summary[key]} {what}")
    if summary.get("bad"):
        parts.append(f"{summary['bad']} whose stored fields no longer encode")
    total = sum(int(summary.get(k) or 0) for k in ("skipped_derived", "skipped_topics",
                                                   "skipped_offset", "bad"))
    return f"{total} not sent: " + "; ".join(parts) if parts else ""
