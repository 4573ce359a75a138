"""Ground-side CPU per message: old (pymavlink parser + general JSON) vs new fast paths.

Traffic is a recording's own: every ``/mavlink/`` message of an MCAP re-encoded to its MAVLink 2
frame (original ids, seq and payload, as ``gcs replay`` sends it), one frame per datagram.
Rows, each the best of ``--repeat`` passes (s per message, us), old and new side by side:

- decode: ``MAVLink.parse_buffer`` (what ``UdpLink.decode`` runs) vs
  ``FrameDecoder.decode_lazy`` (what the ground station's client runs: WireMessages)
- json: ``message_to_json`` vs ``wire_json`` (falls back to the general encoder when needed)
- record: decode + ``McapRecorder`` (derived channels on, into memory) until ``finish``
- no-record ground: decode + ``TelemetryState.update`` + ``MemoryRecorder.record`` (a campaign
  run's ground without ``--keep-logs``), ``FrameDecoder.decode`` (pymavlink messages, the
  client's decoder until the WireMessages) vs ``decode_lazy``
- post-flight: ``flight_from_messages`` over a full mcap-reader read vs ``load_flight``

The new JSON is checked byte-equal to the old for every message before timing.

Run: ``.venv/bin/python bench/ground_decode.py [--mcap logs/X.mcap] [--repeat 3]``
(default: the newest ``logs/*.mcap``).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from groundstation.client import FrameDecoder
from groundstation.metrics import flight_from_messages, load_flight, wanted_topic
from groundstation.recorder import McapRecorder, MemoryRecorder, wire_json
from groundstation.schemas import SchemaError, encode_frame, json_to_message, message_to_json
from groundstation.status import TelemetryState
from qball_common.link import mavlink
from qball_common.mavlink_internals import wire_values

ROOT = Path(__file__).resolve().parents[1]


def frames_of(path: Path) -> list[tuple[bytes, int]]:
    out = []
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            parts = ch.topic.split("/")
            if parts[1] != "mavlink":
                continue
            try:
                msg = json_to_message(parts[4], json.loads(m.data))
                out.append((encode_frame(msg, int(parts[2]), int(parts[3]), m.sequence),
                            m.log_time))
            except SchemaError:
                continue
    return out


def best(fn: Callable[[], object], repeat: int) -> float:
    t_best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mcap", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    path = a.mcap
    if path is None:
        logs = sorted((ROOT / "logs").glob("*.mcap"), key=lambda p: p.stat().st_mtime)
        if not logs:
            sys.exit("no logs/*.mcap: run `gcs scenario run square --no-report` or pass --mcap")
        path = logs[-1]
    frames = frames_of(path)
    n = len(frames)
    datagrams = [f for f, _ in frames]

    def old_decode() -> list[Any]:
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        out: list[Any] = []
        for d in datagrams:
            out.extend(mav.parse_buffer(d) or [])
        return out

    def new_decode(lazy: bool = True) -> list[Any]:
        dec = FrameDecoder()
        decode = dec.decode_lazy if lazy else dec.decode
        out: list[Any] = []
        for d in datagrams:
            out.extend(decode(d) or [])
        return out

    old_msgs, new_msgs = old_decode(), new_decode()
    assert len(old_msgs) == len(new_msgs) == n, (len(old_msgs), len(new_msgs), n)
    fast_json = 0
    for o, m in zip(old_msgs, new_msgs, strict=True):
        w = wire_json(m.get_msgId(), wire_values(m))
        fast_json += w is not None
        assert (w or message_to_json(m)) == message_to_json(o), o.get_type()

    def old_json() -> None:
        for m in old_msgs:
            message_to_json(m)

    def new_json() -> None:
        for m in new_msgs:
            w = wire_json(m.get_msgId(), wire_values(m))
            if w is None:
                message_to_json(m)

    def record(decode: Callable[[], list], fast: bool) -> Callable[[], None]:
        def run() -> None:
            msgs = decode()
            with McapRecorder(io.BytesIO(), fast=fast) as rec:
                for m, (_f, log) in zip(msgs, frames, strict=True):
                    rec.record(m, log)
        return run

    def no_record(lazy: bool) -> Callable[[], None]:
        def run() -> None:
            msgs = new_decode(lazy)
            state, memory = TelemetryState(), MemoryRecorder(wanted_topic).start()
            for m, (_f, log) in zip(msgs, frames, strict=True):
                state.update(m, 0.0)
                memory.record(m, log)
        return run

    def old_post() -> None:
        with open(path, "rb") as f:
            rows = [(c.topic, m.log_time, m.sequence, json.loads(m.data)) for _s, c, m in
                    make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)]
        flight_from_messages(rows)

    rows: list[tuple[str, Callable[[], object], Callable[[], object], int]] = [
        ("decode", old_decode, new_decode, n),
        ("json", old_json, new_json, n),
        ("decode+record", record(old_decode, False), record(new_decode, True), n),
        ("no-record ground", no_record(False), no_record(True), n),
        ("post-flight load", old_post, lambda: load_flight(path), n),
    ]
    print(f"{path.name}: {n} MAVLink messages, {fast_json} ({100 * fast_json / n:.1f} %) "
          f"on the wire-JSON path; best of {a.repeat}")
    print(f"{'step':<18} {'old us/msg':>11} {'new us/msg':>11} {'old s':>8} {'new s':>8} "
          f"{'new/old':>8}")
    for name, old, new, count in rows:
        # alternate old/new so machine load hits both alike
        t_old = t_new = float("inf")
        for _ in range(a.repeat):
            t_old = min(t_old, best(old, 1))
            t_new = min(t_new, best(new, 1))
        print(f"{name:<18} {1e6 * t_old / count:>11.2f} {1e6 * t_new / count:>11.2f} "
              f"{t_old:>8.3f} {t_new:>8.3f} {t_new / t_old:>8.2f}")


if __name__ == "__main__":
    main()
