"""The ``gcs`` command line: help, bad arguments, no vehicle, and each command against the fake."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).parent))

from test_client_fakes import FakeVehicle  # noqa: E402

from groundstation.cli import app  # noqa: E402
from groundstation.missions import MissionItem, load_qgc_wpl, save_qgc_wpl  # noqa: E402
from qball_common.link import free_udp_port, mavlink  # noqa: E402

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

runner = CliRunner()

COMMANDS = [
    ["status"], ["arm"], ["disarm"], ["takeoff"], ["land"], ["mode"], ["goto"],
    ["mission"], ["mission", "upload"], ["mission", "download"], ["mission", "start"],
    ["mission", "clear"], ["payload"], ["payload", "release"], ["fault"], ["fault", "motor"],
    ["fault", "clear"], ["param"], ["param", "list"], ["param", "get"], ["param", "set"],
    ["param", "save"], ["param", "load"], ["record"], ["replay"], ["report"], ["log"],
    ["log", "info"], ["log", "recover"],
]


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_help_on_every_command(path: list[str]) -> None:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage: gcs " + " ".join(path) in " ".join(result.output.split())


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--link", "tcp:127.0.0.1:1", "arm"], "unknown scheme"),
        (["--link", "udpin:127.0.0.1:99999", "arm"], "outside 0..65535"),
        (["--timeout", "0", "arm"], "timeout_s"),
        (["takeoff", "-1"], "altitude"),
        (["takeoff", "high"], "unable to parse"),
        (["mode", "ACRO"], "unknown mode"),
        (["goto", "1", "2"], "Missing argument"),
        (["goto", "1", "2", "1", "--rate", "1"], "--rate"),
        (["fault", "motor", "--instance", "5", "--effectiveness", "0.5"], "1, 2, 3, 4 or all"),
        (["fault", "motor", "--instance", "1", "--effectiveness", "1.5"], "[0, 1]"),
        (["fault", "motor", "--instance", "1", "--effectiveness", "0.5", "--inject"], "--inject"),
        (["param", "list", "--component", "7"], "--component"),
        (["param", "get", "A_VERY_LONG_PARAMETER_NAME"], "1..16"),
        (["param", "set", "X", "abc"], "unable to parse"),
        (["mission", "upload", "/nonexistent/m.waypoints"], "does not exist"),
        (["replay", "/nonexistent.mcap"], "does not exist"),
        (["log", "info"], "Missing argument"),
        (["nosuchcommand"], "No such command"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(argv: list[str], needle: str) -> None:
    result = runner.invoke(app, argv)
    assert result.exit_code == 2, result.output
    assert needle in " ".join(result.output.replace("│", " ").split())
    assert "Traceback" not in result.output


def test_no_vehicle_is_a_clear_timeout_in_process() -> None:
    t0 = time.monotonic()
    result = runner.invoke(app, ["--link", f"udpin:127.0.0.1:{free_udp_port()}", "--timeout",
                                 "1", "arm"])
    assert time.monotonic() - t0 < 2.5
    assert result.exit_code == 1
    assert "gcs arm: error: no HEARTBEAT from vehicle 1/1" in result.output
    assert "Traceback" not in result.output


def test_no_vehicle_subprocess_gives_up_after_its_3_s_default() -> None:
    env = dict(os.environ)
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "--link", f"udpin:127.0.0.1:{free_udp_port()}",
         "param", "list"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    elapsed = time.monotonic() - t0
    # the default wait is 3 s, said in the one line; the process (interpreter start-up, the
    # imports, the wait) is over well before the 10 s allowed here even on a loaded machine
    # (over 5 s was seen with a campaign flying on both cores)
    assert "within 3 s" in err, err
    assert elapsed < 10.0
    assert proc.returncode == 1
    assert err.strip().splitlines() == [
        err.strip().splitlines()[0]
    ] and "no HEARTBEAT" in err  # exactly one line
    assert "Traceback" not in err and out == ""


@pytest.fixture()
def fake() -> Iterator[tuple[FakeVehicle, list[str]]]:
    port = free_udp_port()
    vehicle = FakeVehicle(port)
    vehicle.start()
    try:
        yield vehicle, ["--link", f"udpin:127.0.0.1:{port}", "--timeout", "2"]
    finally:
        vehicle.stop()


def test_arm_refusal_and_takeoff(fake) -> None:
    vehicle, base = fake
    result = runner.invoke(app, [*base, "arm"])
    assert result.exit_code == 0 and result.output.strip() == "arm: ACCEPTED"
    vehicle.command_script[mavlink.MAV_CMD_NAV_TAKEOFF] = [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
    result = runner.invoke(app, [*base, "takeoff", "0.8"])
    assert result.exit_code == 1
    assert "NAV_TAKEOFF refused: TEMPORARILY_REJECTED" in result.output
    result = runner.invoke(app, [*base, "takeoff", "0.8"])
    assert result.exit_code == 0, result.output
    cmd, _conf, _comp, params = vehicle.commands[-1]
    assert cmd == mavlink.MAV_CMD_NAV_TAKEOFF and params[6] == pytest.approx(0.8)


def test_silent_vehicle_command_times_out(fake) -> None:
    vehicle, base = fake
    vehicle.command_default = "drop"
    t0 = time.monotonic()
    result = runner.invoke(app, [*base, "--timeout", "1", "land"])
    assert time.monotonic() - t0 < 2.5
    assert result.exit_code == 1 and "no COMMAND_ACK for NAV_LAND" in result.output
    assert [c for cmd, c, _x, _p in vehicle.commands if cmd == mavlink.MAV_CMD_NAV_LAND] == [
        0, 1, 2, 3
    ]


def test_mode_payload_and_mission_start(fake) -> None:
    vehicle, base = fake
    assert runner.invoke(app, [*base, "mode", "loiter"]).exit_code == 0
    assert vehicle.custom_mode == 5
    result = runner.invoke(app, [*base, "payload", "release"])
    assert result.exit_code == 0 and "payload release: ACCEPTED" in result.output
    cmd, _c, _t, params = vehicle.commands[-1]
    assert cmd == mavlink.MAV_CMD_DO_GRIPPER and params[1] == 0.0
    assert runner.invoke(app, [*base, "mission", "start"]).exit_code == 0
    assert vehicle.custom_mode == 3
    cmd, _c, _t, params = vehicle.commands[-1]
    assert cmd == mavlink.MAV_CMD_MISSION_START and params[:2] == (0.0, 0.0)


def test_status_json_and_text(fake) -> None:
    vehicle, base = fake
    vehicle.armed, vehicle.custom_mode, vehicle.pos = True, 4, [1.0, -2.0, -0.75]
    result = runner.invoke(app, [*base, "status", "--json"])
    assert result.exit_code == 0, result.output
    snap = json.loads(result.output)
    assert snap["mode"] == "GUIDED" and snap["armed"] is True
    assert snap["position"]["alt_m"] == pytest.approx(0.75)
    assert snap["position"]["east_m"] == pytest.approx(-2.0)
    assert snap["attitude"]["pitch_deg"] == pytest.approx(-1.15, abs=0.01)  # -0.02 rad
    assert snap["link"]["lost"] == 0 and snap["link"]["received"] > 0
    text = runner.invoke(app, [*base, "status", "--watch", "--count", "2", "--interval", "0.1"])
    assert text.exit_code == 0 and text.output.count("mode GUIDED  ARMED") == 2


def test_param_commands(fake, tmp_path: Path) -> None:
    vehicle, base = fake
    vehicle.drop_param_indices = {4}
    result = runner.invoke(app, [*base, "param", "list", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output) == vehicle.params[1]
    result = runner.invoke(app, [*base, "param", "get", "P05"])
    assert result.output.strip() == "P05 = 1.25"
    result = runner.invoke(app, [*base, "param", "set", "P05", "3.5"])
    assert result.exit_code == 0 and result.output.strip() == "P05 = 3.5 (was 1.25)"
    assert vehicle.params[1]["P05"] == 3.5
    vehicle.reject_params = {"P06"}
    result = runner.invoke(app, [*base, "--timeout", "0.6", "param", "set", "P06", "9"])
    assert result.exit_code == 1 and "P06 not set: vehicle kept 1.5" in result.output
    result = runner.invoke(app, [*base, "--timeout", "0.6", "param", "get", "NOPE",
                                 "--component", "25"])
    assert result.exit_code == 1 and "no PARAM_VALUE for NOPE from 1/25" in result.output

    path = tmp_path / "p.params"
    assert runner.invoke(app, [*base, "param", "save", str(path)]).exit_code == 0
    assert len([ln for ln in path.read_text().splitlines() if not ln.startswith("#")]) == 20
    vehicle.params[1]["P05"] = 0.0
    vehicle.params[1]["P07"] = 0.0
    vehicle.reject_params = set()
    result = runner.invoke(app, [*base, "param", "load", str(path)])
    assert result.exit_code == 0, result.output
    assert "2 set, 18 unchanged, 0 failed" in result.output
    assert vehicle.params[1]["P05"] == 3.5 and vehicle.params[1]["P07"] == 1.75


def test_param_list_describe_from_the_shared_table(fake) -> None:
    vehicle, base = fake
    vehicle.params[1] = {"MPC_TS_S": 0.05, "ATT_KI": 1.0, "CTRL_TYPE": 2.0, "P_FROM_ELSEWHERE": 7.0}
    result = runner.invoke(app, [*base, "param", "list", "--describe"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].split() == ["MPC_TS_S", "0.05", "s", "MPC", "sample", "time", "(Table",
                                "4.1)", "[0.01,", "0.2]"]
    assert lines[1].split()[:4] == ["ATT_KI", "1", "N", "m/(rad"]
    assert lines[2].split()[:3] == ["CTRL_TYPE", "2", "-"] and "2 pid" in lines[2]
    assert "P_FROM_ELSEWHERE" in lines[3] and "not in this ground station's table" in lines[3]
    assert lines[4] == "param list: 4 parameters of 1/1 (1 not described)"
    # without --describe the list is as it was: name and value
    plain = runner.invoke(app, [*base, "param", "list"]).output.splitlines()
    assert plain[0].split() == ["MPC_TS_S", "0.05"]
    got = json.loads(runner.invoke(app, [*base, "param", "list", "--describe", "--json"]).output)
    assert got["MPC_TS_S"] == {"value": pytest.approx(0.05), "unit": "s", "integer": False,
                               "description": "MPC sample time (Table 4.1)", "min": 0.01,
                               "max": 0.2}
    assert got["P_FROM_ELSEWHERE"] == {"value": 7.0, "unit": None, "description": None}
    # the emulator's component has its own table
    sim = runner.invoke(app, [*base, "param", "list", "--describe", "--component", "25"])
    assert sim.exit_code == 0, sim.output
    first = sim.output.splitlines()[0]
    assert first.split()[:3] == ["SIM_MOT1_EFF", "1", "-"] and "effectiveness" in first
    assert "SIM_FLT_T_S      -1         s " in sim.output
    assert sim.output.splitlines()[-1] == "param list: 7 parameters of 1/25"


def test_mission_upload_download_files(fake, tmp_path: Path) -> None:
    vehicle, base = fake
    items = [MissionItem(0, 1, 22, current=1, z=-0.8),
             MissionItem(1, 1, 16, param1=10.0, x=1.0, z=-0.8),
             MissionItem(2, 2, 211, param1=1.0, param2=0.0),
             MissionItem(3, 1, 21)]
    src = save_qgc_wpl(tmp_path / "up.waypoints", items)
    vehicle.drop_request_seqs = {1}
    result = runner.invoke(app, [*base, "mission", "upload", str(src)])
    assert result.exit_code == 0 and "4 items ACCEPTED" in result.output
    dst = tmp_path / "down.waypoints"
    result = runner.invoke(app, [*base, "mission", "download", str(dst), "--json"])
    assert result.exit_code == 0, result.output
    assert [d["command"] for d in json.loads(result.output)] == [22, 16, 211, 21]
    assert load_qgc_wpl(dst) == items
    assert runner.invoke(app, [*base, "mission", "clear"]).exit_code == 0
    assert vehicle.mission == []
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t1\t22\t0\n")
    result = runner.invoke(app, [*base, "mission", "upload", str(bad)])
    assert result.exit_code == 1 and "line 2: 5 fields" in result.output


def test_fault_motor_now_scheduled_and_clear(fake) -> None:
    vehicle, base = fake
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "2",
                                 "--effectiveness", "0.9"])
    assert result.exit_code == 0, result.output
    assert vehicle.params[25]["SIM_MOT2_EFF"] == pytest.approx(0.9)
    assert vehicle.params[25]["SIM_MOT1_EFF"] == 1.0
    vehicle.param_sets.clear()
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "all",
                                 "--effectiveness", "0.9", "--at-s", "25"])
    assert result.exit_code == 0, result.output
    names = [name for comp, name, _v in vehicle.param_sets]
    assert names[-1] == "SIM_FLT_T_S" and {"SIM_FLT_EFF", "SIM_FLT_MASK"} <= set(names)
    assert all(comp == 25 for comp, _n, _v in vehicle.param_sets)
    assert vehicle.params[25]["SIM_FLT_MASK"] == 15.0
    assert vehicle.params[25]["SIM_FLT_T_S"] == 25.0
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "3",
                                 "--effectiveness", "0", "--inject"])
    assert result.exit_code == 0, result.output
    cmd, _c, comp, params = vehicle.commands[-1]
    assert (cmd, comp) == (mavlink.MAV_CMD_INJECT_FAILURE, 25)
    assert params[:3] == (mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF, 3.0)
    result = runner.invoke(app, [*base, "fault", "clear"])
    assert result.exit_code == 0, result.output
    assert vehicle.params[25]["SIM_MOT2_EFF"] == 1.0 and vehicle.params[25]["SIM_FLT_T_S"] == -1.0


def test_fault_motor_in_s_counts_from_the_vehicles_time(fake) -> None:
    vehicle, base = fake
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "1",
                                 "--effectiveness", "0.8", "--in-s", "10"])
    assert result.exit_code == 0, result.output
    # the fake stamps its telemetry with its monotonic clock, as a vehicle with its own time
    assert vehicle.params[25]["SIM_FLT_T_S"] == pytest.approx(time.monotonic() + 10, abs=2.0)
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "1",
                                 "--effectiveness", "0.8", "--in-s", "1", "--at-s", "5"])
    assert result.exit_code == 2 and "one of --at-s" in result.output


def test_a_refused_fault_time_puts_the_plan_back(fake) -> None:
    """The emulator refuses SIM_FLT_T_S (e.g. a time already past): SIM_FLT_EFF and
    SIM_FLT_MASK, set first, get their values back; the refusal is the command's error."""
    vehicle, base = fake
    before = vehicle.params[25]["SIM_FLT_EFF"], vehicle.params[25]["SIM_FLT_MASK"]
    vehicle.reject_params.add("SIM_FLT_T_S")
    result = runner.invoke(app, [*base, "fault", "motor", "--instance", "all",
                                 "--effectiveness", "0.5", "--at-s", "25"])
    assert result.exit_code == 1, result.output
    assert "put back: nothing scheduled" in result.output
    assert (vehicle.params[25]["SIM_FLT_EFF"], vehicle.params[25]["SIM_FLT_MASK"]) == before
    assert before != (0.5, 15.0)


def test_status_shows_the_vehicle_time(fake) -> None:
    vehicle, base = fake
    result = runner.invoke(app, [*base, "status", "--json"])
    assert result.exit_code == 0, result.output
    t = json.loads(result.output)["vehicle_time_s"]
    assert t == pytest.approx(time.monotonic(), abs=2.0)
    first = runner.invoke(app, [*base, "status"]).output.splitlines()[0]
    m = re.search(r"  t (\d+\.\d\d) s$", first)
    assert m is not None and float(m.group(1)) == pytest.approx(time.monotonic(), abs=2.0), first


def test_goto_streams_setpoints_and_reaches(fake) -> None:
    vehicle, base = fake
    vehicle.pos = [0.0, 0.0, -0.5]
    t0 = time.monotonic()
    result = runner.invoke(app, [*base, "goto", "1.0", "-0.5", "0.8", "--timeout", "5"])
    elapsed = time.monotonic() - t0
    assert result.exit_code == 0, result.output
    assert "reached N 1 E -0.5 alt 0.8 m" in result.output
    assert vehicle.custom_mode == 4  # switched to GUIDED once the stream ran
    assert vehicle.target == pytest.approx((1.0, -0.5, -0.8))
    # 5 Hz stream: at least 2 set-points before GUIDED, then >= 2 Hz over the flight
    assert vehicle.setpoints >= 2 + 2 * (elapsed - 0.6)
    vehicle.speed_m_s = 0.0
    result = runner.invoke(app, [*base, "goto", "3", "0", "1", "--timeout", "0.5"])
    assert result.exit_code == 1 and "not reached within 0.5 s" in result.output


def test_record_then_log_info(fake, tmp_path: Path) -> None:
    _vehicle, base = fake
    out = tmp_path / "rec.mcap"
    result = runner.invoke(app, [*base, "record", "--out", str(out), "--duration", "0.6"])
    assert result.exit_code == 0, result.output
    info = runner.invoke(app, ["log", "info", str(out), "--json"])
    assert info.exit_code == 0, info.output
    data = json.loads(info.output)
    assert data["finished"] is True
    assert data["message_count"] >= 10  # 20 Hz position + attitude, 5 Hz heartbeat, 0.6 s
    assert any("HEARTBEAT" in t for t in data["topics"])


def test_replay_report_recover_wiring(monkeypatch, tmp_path: Path) -> None:
    import groundstation.logio as logio
    import groundstation.metrics as metrics
    import groundstation.replay as replay
    import groundstation.report as report

    log = tmp_path / "x.mcap"
    log.write_bytes(b"\x89MCAP0\r\n")
    calls: dict[str, object] = {}

    def fake_replay(path, out, rate=1.0, loop=False, topics=None, start_offset_s=0.0,
                    progress=None, **kw):
        calls["replay"] = (Path(path), out, rate, loop, topics, start_offset_s)
        progress(1, 0)
        return {"sent": 7, "skipped": 0}

    monkeypatch.setattr(replay, "replay", fake_replay)
    result = runner.invoke(app, ["replay", str(log), "--rate", "0", "--loop", "--topics",
                                 "/mavlink/1/1/*,/mavlink/1/25/*", "--start-offset", "2",
                                 "--out", "udpout:127.0.0.1:14551"])
    assert result.exit_code == 0, result.output
    assert calls["replay"] == (log, "udpout:127.0.0.1:14551", 0.0, True,
                               ["/mavlink/1/1/*", "/mavlink/1/25/*"], 2.0)
    assert "7 messages sent" in result.output
    result = runner.invoke(app, ["replay", str(log), "--out", "serial:/dev/ttyS0"])
    assert result.exit_code == 2

    monkeypatch.setattr(metrics, "compute_metrics", lambda p: {"rms_3d_m": 0.0421, "n": 3})
    monkeypatch.setattr(report, "write_report",
                        lambda p, d, metrics=None, **kw: [Path(d) / "a.png", Path(d) / "b.png"])
    jpath = tmp_path / "m.json"
    result = runner.invoke(app, ["report", str(log), "--out", str(tmp_path / "r"),
                                 "--json", str(jpath)])
    assert result.exit_code == 0, result.output
    assert "rms_3d_m" in result.output and "0.0421" in result.output
    assert json.loads(jpath.read_text()) == {"rms_3d_m": 0.0421, "n": 3}

    def bad_info(path):
        raise logio.LogError(f"{path}: corrupt MCAP")

    monkeypatch.setattr(logio, "log_info", bad_info)
    result = runner.invoke(app, ["log", "info", str(log)])
    assert result.exit_code == 1 and "corrupt MCAP" in result.output
    assert "Traceback" not in result.output
    monkeypatch.setattr(logio, "recover", lambda p, o: {"messages": 42, "out": str(o)})
    result = runner.invoke(app, ["log", "recover", str(log)])
    assert result.exit_code == 0 and "42 messages kept in" in result.output
    assert "x.recovered.mcap" in result.output
