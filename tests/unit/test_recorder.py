"""McapRecorder: counts, schemas, validation, CRCs, derived Foxglove channels, SIGKILL safety."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation import logio
from groundstation.recorder import McapRecorder, RecorderError
from qball_common.link import mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)


def _rx(msg, sysid: int, compid: int, seq: int):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq % 256
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def _stream(n: int, rng: np.random.Generator) -> list:
    out = []
    for i in range(n):
        t_ms = 10 * i
        out.append(_rx(mavlink.MAVLink_local_position_ned_message(
            t_ms, *rng.normal(size=3), 0, 0, math.nan), 1, 25, i))
        out.append(_rx(mavlink.MAVLink_attitude_message(t_ms, *rng.normal(size=6) * 0.1), 1, 1, i))
        out.append(_rx(mavlink.MAVLink_named_value_float_message(t_ms, b"QP_US", 50.0), 1, 1, i))
        out.append(_rx(mavlink.MAVLink_named_value_float_message(t_ms, b"TICK_US", 80.0), 1, 1, i))
        if i % 10 == 0:
            out.append(_rx(mavlink.MAVLink_heartbeat_message(2, 0, 129, 4, 4, 3), 1, 1, i))
            out.append(_rx(mavlink.MAVLink_statustext_message(6, b"mode GUIDED"), 1, 1, i))
    return out


def test_counts_schemas_validation_and_crc() -> None:
    rng = np.random.default_rng(3)
    msgs = _stream(200, rng)
    buf = io.BytesIO()
    with McapRecorder(buf, metadata={"vehicle": {"name": "qball-x4", "mass_kg": 1.4}}) as rec:
        for k, m in enumerate(msgs):
            rec.record(m, 1_700_000_000_000_000_000 + k * 1000)
        rec.set_metadata("parameters", {"MPC_NP": 20})
    assert rec.stats["dropped"] == 0
    sent = Counter(
        f"/mavlink/1/{m.get_srcComponent()}/{m.get_type()}"
        + (f"/{m.name}" if m.get_type() == "NAMED_VALUE_FLOAT" else "")
        for m in msgs
    )
    buf.seek(0)
    reader = make_reader(buf, validate_crcs=True)
    got: Counter[str] = Counter()
    seqs: dict[str, list[int]] = {}
    for schema, channel, message in reader.iter_messages():
        assert schema is not None and schema.encoding == "jsonschema"
        assert channel.message_encoding == "json"
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))
        if channel.topic.startswith("/mavlink/"):
            assert schema.name == "mavlink." + channel.topic.split("/")[4]
            assert message.publish_time == message.log_time
        got[channel.topic] += 1
        seqs.setdefault(channel.topic, []).append(message.sequence)
    assert {k: got[k] for k in sent} == dict(sent)
    assert seqs["/mavlink/1/25/LOCAL_POSITION_NED"][:3] == [0, 1, 2]
    assert got["/truth/pose"] == 200 and got["/events"] == 20 and got["/tf"] == 200
    names = [m.name for m in reader.iter_metadata()]
    assert names == ["recording", "vehicle", "parameters"]


def test_derived_pose_is_ned_rotated_to_z_up() -> None:
    buf = io.BytesIO()
    roll, pitch, yaw = 0.1, -0.2, 0.3
    with McapRecorder(buf) as rec:
        rec.record(_rx(mavlink.MAVLink_attitude_message(0, roll, pitch, yaw, 0, 0, 0), 1, 25, 0))
        rec.record(_rx(mavlink.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0),
                       1, 25, 1))
    buf.seek(0)
    pose = next(json.loads(m.data) for _s, c, m in make_reader(buf).iter_messages()
                if c.topic == "/truth/pose")
    assert pose["pose"]["position"] == {"x": 1.0, "y": -2.0, "z": 3.0}
    # independent check: NED rotation matrix from Euler ZYX, then R_w = D R D, D = diag(1,-1,-1)
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    r_ned = np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                      [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                      [-sp, sr * cp, cr * cp]])
    d = np.diag([1.0, -1.0, -1.0])
    q = pose["pose"]["orientation"]
    w, x, y, z = q["w"], q["x"], q["y"], q["z"]
    r_q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(r_q, d @ r_ned @ d, atol=1e-12)


def test_horizon_channel() -> None:
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        for k, (n, vals) in enumerate([(b"HZN_N", [1.0, 2.0]), (b"HZN_E", [3.0, 4.0]),
                                       (b"HZN_A", [0.5, 0.75])]):
            data = [0.05, *vals] + [math.nan] * 55
            rec.record(_rx(mavlink.MAVLink_debug_float_array_message(99, n, k, data), 1, 1, k))
    buf.seek(0)
    h = [json.loads(m.data) for _s, c, m in make_reader(buf).iter_messages()
         if c.topic == "/mpc/horizon"]
    assert len(h) == 1
    assert [p["position"] for p in h[0]["poses"]] == [
        {"x": 1.0, "y": -3.0, "z": 0.5}, {"x": 2.0, "y": -4.0, "z": 0.75}]


def test_bad_input_counted_or_refused() -> None:
    rec = McapRecorder(io.BytesIO())
    assert rec.record(object()) is False and rec.stats["dropped"] == 1  # not started
    with pytest.raises(RecorderError, match="flush_interval_s"):
        McapRecorder(io.BytesIO(), flush_interval_s=0)
    with pytest.raises(RecorderError, match="metadata 'vehicle' must be a dict"):
        McapRecorder(io.BytesIO(), metadata={"vehicle": 3})  # type: ignore[dict-item]  # on purpose
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        rec.record(object())  # not a MAVLink message
        rec.record(mavlink.MAVLink_bad_data(b"\x01\x02", "junk"))
        rec.record(_rx(mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0), 1, 1, 0))
    assert rec.stats["unrecorded"] == 2 and rec.stats["recorded"] == 1


def test_bounded_queue_counts_drops() -> None:
    rec = McapRecorder(io.BytesIO(), queue_size=5).start()
    rec._queue.extend([(None, 0)] * 5)  # fill as a stalled writer would
    ok = rec.record(_rx(mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0), 1, 1, 0))
    assert ok is False and rec.dropped == 1
    rec._queue.clear()
    rec.finish()


_CHILD = textwrap.dedent(
    """
    import sys, time
    from groundstation.recorder import McapRecorder
    from qball_common.link import mavlink
    rec = McapRecorder(sys.argv[1], flush_interval_s=0.5).start()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    i = 0
    print("ready", flush=True)
    while True:
        m = mavlink.MAVLink_local_position_ned_message(i, 0.0, 0.0, -1.0, 0, 0, 0)
        m.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        rec.record(m)
        i += 1
        time.sleep(0.002)
    """
)


def test_sigkill_then_recover_loses_at_most_about_one_second(tmp_path: Path) -> None:
    raw = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(raw)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
        time.sleep(3.0)
        t_kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not logio.log_info(raw)["finished"]
    fixed = tmp_path / "fixed.mcap"
    rep = logio.recover(raw, fixed)
    assert rep["messages"] > 500
    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        times = [m.log_time for _s, c, m in reader.iter_messages()
                 if c.topic == "/mavlink/1/25/LOCAL_POSITION_NED"]
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
    assert stats.message_count == rep["messages"] == 3 * len(times)  # + /truth/pose, /tf
    lost_s = (t_kill_ns - times[-1]) / 1e9
    assert lost_s < 1.2, f"lost {lost_s:.2f} s"
    info = logio.log_info(fixed)
    assert info["finished"] and info["topics"]["/mavlink/1/25/LOCAL_POSITION_NED"] == len(times)
