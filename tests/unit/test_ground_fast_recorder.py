"""The recorder's lean MCAP writer writes exactly the bytes mcap's own Writer writes."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from groundstation.mcap_internals import FastWriter
from groundstation.recorder import McapRecorder
from qball_common.link import mavlink


def _script(seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    ops: list[tuple] = [("schema", "a"), ("channel", "/x", 1), ("channel", "/y", 1)]
    t = 1_700_000_000_000_000_000
    for i in range(3000):
        t += int(rng.integers(-2_000_000, 10_000_000))  # sometimes out of order
        size = int(rng.integers(0, 400))
        ops.append(("msg", int(rng.integers(1, 4 if i > 100 else 3)), t,
                    bytes(rng.integers(0, 256, size=size, dtype=np.uint8)),
                    t + int(rng.integers(0, 5)), int(rng.integers(0, 2**32))))
        if i == 100:
            ops.append(("channel", "/z", 1))
        if i % 700 == 699:
            ops.append(("flush",))
        if i % 1100 == 5:
            ops.append(("meta", f"m{i}", {"k": str(i)}))
    return ops


def _run(cls: type, ops: list[tuple], **kw: object) -> bytes:
    buf = io.BytesIO()
    w = cls(buf, **kw)
    w.start(profile="", library="test")
    for op in ops:
        if op[0] == "schema":
            w.register_schema(op[1], "jsonschema", b"{}")
        elif op[0] == "channel":
            w.register_channel(op[1], "json", op[2])
        elif op[0] == "msg":
            w.add_message(op[1], op[2], op[3], op[4], op[5])
        elif op[0] == "flush":
            w.flush()
        else:
            w.add_metadata(op[1], op[2])
    w.finish()
    return buf.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4,
                                         CompressionType.NONE])
@pytest.mark.parametrize("chunk_size", [4096, 1 << 20])
def test_fast_writer_bytes_equal_library_writer(compression: CompressionType,
                                                chunk_size: int) -> None:
    ops = _script(chunk_size)
    kw = dict(compression=compression, chunk_size=chunk_size)
    fast = FastWriter(io.BytesIO(), **kw)
    assert fast.fast  # the lean path is the one under test
    a, b = _run(FastWriter, ops, **kw), _run(Writer, ops, **kw)
    assert len(a) > 100_000 and a == b


def test_unchunked_writer_falls_back_to_the_library() -> None:
    ops = _script(3)[:500]
    w = FastWriter(io.BytesIO(), use_chunking=False)
    assert not w.fast
    assert _run(FastWriter, ops, use_chunking=False) == _run(Writer, ops, use_chunking=False)


def _content(buf: io.BytesIO) -> list[tuple]:
    buf.seek(0)
    return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _s, c, m in make_reader(buf).iter_messages(log_time_order=False)]


def test_derived_poses_fast_equal_general_json(monkeypatch: pytest.MonkeyPatch) -> None:
    """Received (float32) and locally built (ints, numpy floats) messages: same channels."""
    calls = []
    orig = McapRecorder._emit_pose_fast

    def counted(self: McapRecorder, *a: Any) -> Any:
        calls.append(1)
        return orig(self, *a)

    monkeypatch.setattr(McapRecorder, "_emit_pose_fast", counted)
    rng = np.random.default_rng(17)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = []
    for i in range(400):
        comp = 25 if i % 2 else 1
        batch = [
            mavlink.MAVLink_local_position_ned_message(i, *rng.normal(size=3), 0.0, 0.0, 0.0),
            mavlink.MAVLink_attitude_message(i, *rng.normal(size=3) * 0.1, 0, 0, 0),
        ]
        if i > 200:
            batch.append(mavlink.MAVLink_attitude_quaternion_message(
                i, *rng.normal(size=4), 0, 0, 0))
        if i % 7 == 0:
            batch.append(mavlink.MAVLink_local_position_ned_message(i, 0, 0, -1, 0, 0, 0))
            batch.append(mavlink.MAVLink_local_position_ned_message(
                i, np.float64(0.5), -0.0, 0.0, 0, 0, 0))
        for m in batch:
            mav.srcComponent = comp
            if i % 3:  # as received: parsed back from the wire
                m = mav.parse_buffer(bytes(m.pack(mav)))[0]
            else:
                m._header.srcSystem, m._header.srcComponent = 1, comp
            msgs.append(m)
    outs = []
    for fast in (True, False):
        buf = io.BytesIO()
        with McapRecorder(buf, fast=fast) as rec:
            for k, m in enumerate(msgs):
                rec.record(m, 1_700_000_000_123_456_789 + 10_000_000 * k)
        outs.append(_content(buf))
    derived = [r for r in outs[0] if not r[0].startswith("/mavlink/")]
    assert len(derived) > 800 and {r[0] for r in derived} == {"/tf", "/truth/pose",
                                                               "/vehicle/pose"}
    assert outs[0] == outs[1]
    assert 200 < len(calls) < 400 + 2 * 58  # the fast branch ran for the received ones only


def test_horizon_fast_equals_general_json() -> None:
    rng = np.random.default_rng(23)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = []
    for i in range(60):
        cut = {n: int(rng.integers(0, 59)) for n in ("HZN_N", "HZN_E", "HZN_A")}
        if i == 7:
            cut["HZN_E"] = 1  # only data[0] (not a point): an empty horizon
        for name in ("HZN_N", "HZN_E", "HZN_A"):
            data = [float(v) if k < cut[name] else math.nan
                    for k, v in enumerate(rng.normal(size=58))]
            if i % 5 == 0:
                data[3] = 0  # an int, and -0.0 after the east flip
            m = mavlink.MAVLink_debug_float_array_message(i * 50_000, name.encode(), 1, data)
            msgs.append(mav.parse_buffer(bytes(m.pack(mav)))[0] if i % 2 else m)
    outs = []
    for fast in (True, False):
        buf = io.BytesIO()
        with McapRecorder(buf, fast=fast) as rec:
            for k, m in enumerate(msgs):
                rec.record(m, 1_700_000_000_000_000_000 + 1_000_000 * k)
        outs.append(_content(buf))
    hzn = [r for r in outs[0] if r[0] == "/mpc/horizon"]
    assert len(hzn) == 60 and b'"poses":[]' in hzn[7][4]
    assert sum(r[4].count(b'"position"') for r in hzn) > 60 * 10
    assert outs[0] == outs[1]
