"""Replay paced by vehicle time (``pace="vehicle"``, ``gcs replay --pace vehicle``): a lockstep
recording, received at many times real time, goes out at the pace of the vehicle time its
messages carry; messages without a stamp go out at the last stamp's time; a stamp that goes
back waits for nothing. A fake clock makes the pacing exact (no wall time)."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.recorder import McapRecorder
from groundstation.replay import ReplayError, replay, vehicle_time_s
from qball_common.link import free_udp_port, mavlink

LOG_DT_NS = 1_000_000  # received 1 ms apart: a lockstep flight at 10x real time


def _record(path: Path) -> None:
    """An autopilot set-point every 10 ms of vehicle time, a truth position 5 ms after each,
    a heartbeat (no stamp) and a late stamp, received 1 ms apart."""
    m = mavlink
    msgs = []
    for k in range(5):
        t_ms = 1000 + 10 * k
        msgs.append((m.MAVLink_position_target_local_ned_message(
            t_ms, 1, 0, 0.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0, 0), 1, 1))
        msgs.append((m.MAVLink_local_position_ned_message(t_ms + 5, 0, 0, -1, 0, 0, 0), 1, 25))
    msgs.insert(3, (m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), 1, 1))
    msgs.insert(6, (m.MAVLink_named_value_float_message(990, b"QP_US", 1.0), 1, 1))  # late
    with McapRecorder(path) as rec:
        for i, (msg, sysid, compid) in enumerate(msgs):
            frame = msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid))
            rec.record(mavlink.MAVLink(None).parse_buffer(frame)[0],
                       1_000_000_000 + i * LOG_DT_NS)


class FakeTime:
    def __init__(self) -> None:
        self.now = 100.0
        self.sent_at: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


def _paced(path: Path, pace: str, rate: float = 1.0) -> tuple[dict, list[float]]:
    ft = FakeTime()
    times: list[float] = []
    summary = replay(path, f"udpout:127.0.0.1:{free_udp_port()}", rate=rate, pace=pace,
                     clock=ft.clock, sleep=ft.sleep,
                     progress=lambda sent, log_ns: times.append(ft.now - 100.0))
    return summary, times


def test_vehicle_pace_follows_the_vehicle_clock(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    _record(path)
    summary, times = _paced(path, "vehicle")
    assert summary["sent"] == 12
    # the set-points at 1.000, 1.010, ... s and the truth 5 ms after each, from the first
    want = [0.0, 0.005, 0.010, 0.010, 0.015, 0.020, 0.020, 0.025, 0.030, 0.035, 0.040, 0.045]
    # heartbeat (4th) at the last stamp's time; the late QP_US (7th, 0.990 s) waits for nothing
    assert times == pytest.approx(want, abs=1e-9)
    assert summary["max_late_s"] == pytest.approx(0.0, abs=1e-9)  # the late stamp: not late
    _, twice = _paced(path, "vehicle", rate=2.0)
    assert twice == pytest.approx([t / 2 for t in want], abs=1e-9)


def test_log_pace_is_the_receive_times_as_before(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    _record(path)
    _, times = _paced(path, "log")
    assert times == pytest.approx([i * LOG_DT_NS / 1e9 for i in range(12)], abs=1e-9)


def test_a_bad_pace_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    _record(path)
    with pytest.raises(ReplayError, match="pace must be one of log, vehicle"):
        replay(path, f"udpout:127.0.0.1:{free_udp_port()}", pace="wall")


def test_which_channels_carry_the_vehicle_time() -> None:
    assert vehicle_time_s("/mavlink/1/1/SERVO_OUTPUT_RAW", {"time_usec": 2_500_000}) == 2.5
    assert vehicle_time_s("/mavlink/1/25/ATTITUDE", {"time_boot_ms": 1500}) == 1.5
    assert vehicle_time_s("/mavlink/1/1/NAMED_VALUE_FLOAT/TICK_US", {"time_boot_ms": 20}) == 0.02
    assert vehicle_time_s("/mavlink/1/1/HEARTBEAT", {"time_boot_ms": 5}) is None
    assert vehicle_time_s("/mavlink/1/1/GLOBAL_POSITION_INT", {"time_boot_ms": 5}) is None
    assert vehicle_time_s("/mavlink/1/25/ATTITUDE", {"time_boot_ms": None}) is None
    assert vehicle_time_s("/mavlink/1/25/ATTITUDE", {}) is None


def test_gcs_replay_takes_the_pace_and_hints_it_for_a_lockstep_flight(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    import groundstation.replay as replay_mod
    from groundstation.cli import app

    lock = tmp_path / "lockstep.mcap"
    with McapRecorder(lock, metadata={"scenario": {"name": "square", "mode": "lockstep"}}) as rec:
        rec.record(mavlink.MAVLink(None).parse_buffer(mavlink.MAVLink_heartbeat_message(
            2, 3, 129, 3, 4, 3).pack(mavlink.MAVLink(None, 1, 1)))[0], 1_000_000_000)
    plain = tmp_path / "plain.mcap"
    _record(plain)
    paces: list[str] = []

    def fake(path: Path, out: str, **kw: object) -> dict:
        paces.append(str(kw["pace"]))
        return {"sent": 1, "skipped": 0}

    monkeypatch.setattr(replay_mod, "replay", fake)
    runner = CliRunner()
    r = runner.invoke(app, ["replay", str(lock), "--out", "udpout:127.0.0.1:14551"])
    assert r.exit_code == 0, r.output
    assert "a lockstep recording" in r.output and "--pace vehicle" in r.output
    r = runner.invoke(app, ["replay", str(lock), "--pace", "vehicle", "--out",
                            "udpout:127.0.0.1:14551"])
    assert r.exit_code == 0 and "a lockstep recording" not in r.output
    r = runner.invoke(app, ["replay", str(plain), "--out", "udpout:127.0.0.1:14551"])
    assert r.exit_code == 0 and "a lockstep recording" not in r.output  # no scenario: no hint
    assert paces == ["log", "vehicle", "log"]
    r = runner.invoke(app, ["replay", str(plain), "--pace", "wall"])
    assert r.exit_code == 2 and "--pace" in r.output and paces == ["log", "vehicle", "log"]
