"""The rough edges of issue 15, each with an input that shows it: wrapped yaw, status --watch
waiting, record leaving no empty file, replay's skips by category, the shipped missions."""

from __future__ import annotations

import math
import socket
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import groundstation
from groundstation.cli import app
from groundstation.missions import load_qgc_wpl
from groundstation.recorder import McapRecorder
from groundstation.replay import describe_skipped, replay
from groundstation.status import TelemetryState, format_status, snapshot
from qball_common.link import free_udp_port, mavlink

sys.path.insert(0, str(Path(__file__).parent))
from test_client_fakes import FakeVehicle  # noqa: E402

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

runner = CliRunner()


def _msg(m, comp: int):
    m._header.srcSystem, m._header.srcComponent = 1, comp
    return m


def test_status_shows_yaw_wrapped() -> None:
    yaw = 289.0  # rad: 46 turns and a bit, as a continuous estimate can reach
    state = TelemetryState()
    state.update(_msg(mavlink.MAVLink_heartbeat_message(2, 0, 1, 0, 3, 3), 1), 0.0)
    state.update(_msg(mavlink.MAVLink_attitude_message(0, 0, 0, yaw, 0, 0, 0), 1), 0.0)
    state.update(_msg(mavlink.MAVLink_attitude_message(0, 0, 0, -yaw, 0, 0, 0), 25), 0.0)
    snap = snapshot(state, 1, 1, 0.0)
    want = math.degrees(math.atan2(math.sin(yaw), math.cos(yaw)))  # independent wrap
    assert snap["attitude"]["yaw_deg"] == pytest.approx(want, abs=0.01)
    assert snap["truth"]["yaw_deg"] == pytest.approx(-want, abs=0.01)
    assert f"yaw {want:+.1f} deg" in format_status(snap)
    assert abs(math.degrees(yaw)) > 16000  # what the unwrapped screen showed


def test_status_watch_waits_for_the_vehicle_and_says_so() -> None:
    port = free_udp_port()
    vehicle = FakeVehicle(port)
    later = threading.Timer(1.5, vehicle.start)  # the vehicle comes up after the first wait
    later.start()
    try:
        r = runner.invoke(app, ["--link", f"udpin:127.0.0.1:{port}", "--timeout", "0.5",
                                "status", "--watch", "--count", "1"])
    finally:
        later.cancel()
        vehicle.stop()
    assert r.exit_code == 0, r.output
    assert f"status: waiting for vehicle 1 on udpin:127.0.0.1:{port}" in r.output
    assert "mode STABILIZE" in r.output
    # without --watch it still gives up, in about --timeout
    r = runner.invoke(app, ["--link", f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "0.5",
                            "status"])
    assert r.exit_code == 1 and "no HEARTBEAT" in r.output


def test_record_without_a_vehicle_leaves_no_file(tmp_path: Path) -> None:
    out = tmp_path / "none.mcap"
    t0 = time.monotonic()
    r = runner.invoke(app, ["--link", f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "0.5",
                            "record", "--out", str(out)])
    assert time.monotonic() - t0 < 3.0
    assert r.exit_code == 1
    assert "nothing recorded, no file written" in r.output
    assert not out.exists()


def test_replay_explains_its_skips_by_category(tmp_path: Path) -> None:
    log = tmp_path / "r.mcap"
    t0 = 1_700_000_000_000_000_000
    with McapRecorder(log) as rec:  # derived channels on: /tf, /vehicle/pose, /truth/pose
        for i in range(10):
            ms = i * 100
            rec.record(_msg(mavlink.MAVLink_local_position_ned_message(ms, i, 0, -1, 0, 0, 0), 1),
                       t0 + i * 100_000_000)
            rec.record(_msg(mavlink.MAVLink_local_position_ned_message(ms, i, 0, -1, 0, 0, 0), 25),
                       t0 + i * 100_000_000)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    out = f"udpout:127.0.0.1:{sink.getsockname()[1]}"
    try:
        res = replay(log, out, rate=0, topics=["/mavlink/1/1/*"], start_offset_s=0.25)
        # 3 samples of each kind are before the offset (0, 0.1, 0.2 s): 2 MAVLink, 4 derived each
        assert res["skipped_offset"] == 3 * 6
        assert res["sent"] == 7 and res["skipped_topics"] == 7
        assert res["skipped_derived"] == 7 * 4  # /vehicle/pose, /truth/pose, 2 x /tf
        assert res["skipped"] == res["skipped_topics"] + res["skipped_derived"]
        r = runner.invoke(app, ["replay", str(log), "--rate", "0", "--out", out, "--topics",
                                "/mavlink/1/1/*"])
    finally:
        sink.close()
    assert r.exit_code == 0, r.output
    assert ("10 messages sent to " + out + ", 50 not sent: 40 derived Foxglove messages "
            "(not MAVLink); 10 outside --topics") in r.output
    assert describe_skipped({"sent": 3}) == ""


def test_shipped_missions_load() -> None:
    files = sorted((Path(groundstation.__file__).parent / "missions").glob("*.waypoints"))
    assert [f.name for f in files] == ["square.waypoints"]
    items = load_qgc_wpl(files[0])
    assert [it.command for it in items] == [22, 16, 16, 16, 16, 21]  # take-off, square, land
    corners = [(it.x, it.y, -it.z) for it in items if it.command == 16]
    assert corners == [(1.0, 0.0, 0.8), (1.0, 1.0, 0.8), (0.0, 1.0, 0.8), (0.0, 0.0, 0.8)]
