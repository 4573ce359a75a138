"""``gcs`` as a subprocess against the real stack (sim-vehicle + onboard, lockstep, loopback).

The onboard process has three ground links, as a user flying by hand would have: ``cli`` for the
one-shot commands, ``rec`` for ``gcs record`` in a second terminal, and ``obs``, an in-process
observer that sends no heartbeat (so it does not keep the ground-link failsafe quiet itself).
The module's tests share one stack and run in file order (on the ground first, then the flight).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from test_gcs_stack import ENV, PY, Stack, gcs, observer, pump_until, relax_sim_timeout

from groundstation.client import GroundClient
from groundstation.status import TelemetryState, format_status, snapshot
from qball_common.ids import MODES
from qball_common.link import UdpLink, free_udp_port, mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)


@pytest.fixture(scope="module")
def stack() -> Iterator[tuple[Stack, GroundClient]]:
    st = Stack(("cli", "rec", "obs"), speed=2.0)
    obs = None
    try:
        st.start()
        obs = observer(st, "obs")
        obs.wait_heartbeat(10.0)
        pump_until(obs, lambda: obs.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "first estimate")
        relax_sim_timeout(obs)
        yield st, obs
    finally:
        if obs is not None:
            obs.link.close()
        st.close()


def read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The next stdout line of ``proc`` ("" if none within ``timeout_s``)."""
    box: list[str] = []
    out = proc.stdout
    assert out is not None, "started without stdout=PIPE"
    t = threading.Thread(target=lambda: box.append(out.readline()), daemon=True)
    t.start()
    t.join(timeout_s)
    return box[0] if box else ""


def one_error_line(r: subprocess.CompletedProcess[str], cmd: str) -> str:
    """The failure contract: exit 1, exactly one stderr line ``gcs CMD: error: ...``."""
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gcs {cmd}: error: "), r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    return lines[0]


# --- no vehicle ---------------------------------------------------------------------------


@pytest.mark.parametrize(("cmd", "args"), [
    ("arm", ("arm",)),  # the default --timeout (3 s)
    ("status", ("--timeout", "1", "status", "--json")),
    ("param get", ("--timeout", "1", "param", "get", "X")),
])
def test_no_vehicle_times_out_clearly_in_under_5_s(cmd: str, args: tuple[str, ...]) -> None:
    t0 = time.monotonic()
    r = gcs(f"udpin:127.0.0.1:{free_udp_port()}", *args)
    elapsed = time.monotonic() - t0
    assert "no HEARTBEAT from vehicle 1/1" in one_error_line(r, cmd)
    assert elapsed < 5.0, elapsed


# --- on the ground ------------------------------------------------------------------------


def test_status_json_shows_the_autopilot_estimate(stack: tuple[Stack, GroundClient]) -> None:
    st, _ = stack
    r = gcs(st.endpoint("cli"), "status", "--json")
    assert r.returncode == 0, r.stderr
    snap = json.loads(r.stdout)
    assert (snap["sysid"], snap["compid"]) == (1, 1)
    assert (snap["mode"], snap["armed"], snap["system_status"]) == ("STABILIZE", False, "STANDBY")
    assert abs(snap["position"]["alt_m"]) < 0.02  # on the floor, mm-level mocap noise
    assert abs(snap["attitude"]["roll_deg"]) < 1.0
    # The emulator's truth is on the link too: shown, but apart and labelled.
    assert snap["truth"]["source"].startswith("1/25 (emulator ground truth")
    assert abs(snap["truth"]["alt_m"]) < 0.02
    assert 11.0 < snap["battery"]["voltage_v"] < 13.0  # 3S pack, BATTERY_STATUS of 1/1
    assert snap["battery"]["current_a"] == pytest.approx(0.5, abs=0.01)  # disarmed: avionics
    assert snap["battery"]["remaining_pct"] == 100
    assert snap["link"]["received"] > 0 and snap["link"]["lost"] == 0


def test_refused_commands_exit_1_with_the_mav_result(stack: tuple[Stack, GroundClient]) -> None:
    st, _ = stack
    line = one_error_line(gcs(st.endpoint("cli"), "takeoff", "0.5"), "takeoff")
    # the MAV_RESULT, then the vehicle's reason
    assert line.endswith("TEMPORARILY_REJECTED (vehicle: takeoff refused: arm first)")  # disarmed
    line = one_error_line(gcs(st.endpoint("cli"), "takeoff", "50"), "takeoff")
    assert line.endswith("DENIED (vehicle: takeoff 50 m refused: outside 0.1..FENCE_ALT_M 3)")
    r = gcs(st.endpoint("cli"), "takeoff", "abc")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_param_get_set_on_autopilot_and_emulator(stack: tuple[Stack, GroundClient]) -> None:
    st, _ = stack
    ep = st.endpoint("cli")
    r = gcs(ep, "param", "get", "FS_GCS_TMO_S")
    assert (r.returncode, r.stdout.strip()) == (0, "FS_GCS_TMO_S = 5"), r.stderr
    r = gcs(ep, "param", "set", "WP_RADIUS_M", "0.08")
    assert (r.returncode, r.stdout.strip()) == (0, "WP_RADIUS_M = 0.08 (was 0.05)"), r.stderr
    r = gcs(ep, "param", "get", "WP_RADIUS_M", "--json")
    got = json.loads(r.stdout)
    assert got["name"] == "WP_RADIUS_M" and got["value"] == pytest.approx(0.08, abs=1e-7)
    assert got["count"] > 40 and 0 <= got["index"] < got["count"]
    # Component 25 (the emulator) through the autopilot's router.
    r = gcs(ep, "param", "get", "SIM_MOCAP_LAT_MS", "--component", "25", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["value"] == pytest.approx(10.0)
    r = gcs(ep, "param", "set", "SIM_MOCAP_LAT_MS", "12", "--component", "25")
    assert (r.returncode, r.stdout.strip()) == (0, "SIM_MOCAP_LAT_MS = 12 (was 10)"), r.stderr
    r = gcs(ep, "param", "get", "SIM_MOCAP_LAT_MS", "--component", "25")
    assert (r.returncode, r.stdout.strip()) == (0, "SIM_MOCAP_LAT_MS = 12"), r.stderr
    r = gcs(st.endpoint("cli"), "--timeout", "1", "param", "get", "NO_SUCH_PARAM")
    assert "NO_SUCH_PARAM" in one_error_line(r, "param get")


# A mission as another tool writes it (tabs, QGC WPL 110): take-off, two waypoints, gripper, land.
WPL = """QGC WPL 110
0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-0.6\t1
1\t0\t1\t16\t2\t0\t0\t0\t0.5\t-0.25\t-0.6\t1
2\t0\t1\t16\t0\t0.1\t0\t0\t0\t0\t-0.7\t1
3\t0\t2\t211\t1\t0\t0\t0\t0\t0\t0\t1
4\t0\t1\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


def _wpl_rows(text: str) -> list[list[float]]:
    """Parse QGC WPL 110 here, independently of groundstation.missions."""
    lines = text.strip().splitlines()
    assert lines[0].split() == ["QGC", "WPL", "110"]
    return [[float(f) for f in line.split("\t")] for line in lines[1:]]


def test_mission_upload_download_round_trip(stack: tuple[Stack, GroundClient],
                                            tmp_path: Path) -> None:
    st, _ = stack
    ep = st.endpoint("cli")
    src, back = tmp_path / "mission.waypoints", tmp_path / "back.waypoints"
    src.write_text(WPL)
    r = gcs(ep, "mission", "upload", str(src))
    assert (r.returncode, r.stdout.strip()) == (0, "mission upload: 5 items ACCEPTED"), r.stderr
    r = gcs(ep, "mission", "download", str(back))
    assert (r.returncode, r.stdout.strip()) == (0, f"mission download: 5 items to {back}"), r.stderr
    want, got = _wpl_rows(WPL), _wpl_rows(back.read_text())
    assert len(got) == 5
    for w, g in zip(want, got, strict=True):
        # seq, frame, command, params and position; x/y ride as metres * 1e4 integers.
        assert [g[0], g[2], g[3]] == [w[0], w[2], w[3]]
        assert g[4:11] == pytest.approx(w[4:11], abs=1e-4)
    # The vehicle holds the mission: AUTO is refused while disarmed, and after a clear with none.
    line = one_error_line(gcs(ep, "mode", "AUTO"), "mode")
    assert line.endswith("TEMPORARILY_REJECTED (vehicle: AUTO refused: arm first)")
    assert gcs(ep, "mission", "clear").returncode == 0
    line = one_error_line(gcs(ep, "mode", "AUTO"), "mode")
    assert line.endswith("DENIED (vehicle: AUTO refused: no mission)")


# --- flying by hand while `gcs record` runs in a second terminal --------------------------


def test_fly_by_hand_while_recording(stack: tuple[Stack, GroundClient], tmp_path: Path) -> None:
    """The README's recipe: the recorder's 1 Hz heartbeat keeps the ground-link failsafe quiet
    between one-shot commands; once it stops, the failsafe lands the vehicle."""
    st, obs = stack
    ep = st.endpoint("cli")
    out = tmp_path / "by-hand.mcap"
    assert gcs(ep, "param", "set", "FS_GCS_TMO_S", "1.5").returncode == 0  # shorter for the test
    rec = subprocess.Popen([PY, "-m", "groundstation", "--link", st.endpoint("rec"), "record",
                            "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=ENV)
    try:
        # It prints this once it has the autopilot's heartbeat: from here it records everything.
        assert read_line(rec, 20.0).startswith("record: recording to"), rec.stderr
        assert gcs(ep, "arm").stdout.strip() == "arm: ACCEPTED"
        r = gcs(ep, "takeoff", "0.5")
        assert (r.returncode, r.stdout.strip()) == (0, "takeoff: ACCEPTED (to 0.5 m)"), r.stderr
        pump_until(obs, lambda: (p := obs.position_ned()) and p[2] > 0.45, 15.0, "climb to 0.5 m")
        t_quiet = time.monotonic()
        obs.spin(3.0)  # two failsafe timeouts without a CLI command
        hb = obs.heartbeat()
        assert hb.custom_mode == MODES["GUIDED"] and hb.base_mode & 128
        assert not any("ground link lost" in t for _, _, t in obs.state.statustext)
        # status: the estimate of 1/1, never the forwarded truth of 1/25.
        r = gcs(ep, "status", "--json")
        snap = json.loads(r.stdout)
        assert (snap["mode"], snap["armed"]) == ("GUIDED", True)
        assert snap["position"]["alt_m"] == pytest.approx(0.5, abs=0.05)
        assert snap["truth"]["alt_m"] == pytest.approx(0.5, abs=0.05)
        screen = gcs(ep, "status").stdout
        assert "mode GUIDED  ARMED" in screen and "emulator ground truth" in screen
        assert time.monotonic() - t_quiet > 3.0
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
        try:
            rec_out, rec_err = rec.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            rec.kill()
            rec_out, rec_err = rec.communicate()
    assert rec.returncode == 0, rec_err
    assert rec_out.strip().splitlines()[-1].startswith("record: ")
    # Recorder gone: no heartbeat from any ground station -> LAND after FS_GCS_TMO_S.
    # (its text goes out after the tick's heartbeat, and may be in the tick's next datagram)
    pump_until(obs, lambda: obs.heartbeat().custom_mode == MODES["LAND"] and any(
        "ground link lost -> LAND" in t for _, _, t in obs.state.statustext), 6.0,
        "failsafe LAND and its text")
    # The recording is finished (CRC-valid), holds the CLI's commands' ACKs (sent to every ground
    # link) and no failsafe, and the parameters of both components as metadata.
    acks: list[dict[str, Any]] = []
    texts: list[dict[str, Any]] = []
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for _s, ch, msg in reader.iter_messages(topics=["/mavlink/1/1/COMMAND_ACK",
                                                        "/mavlink/1/1/STATUSTEXT"]):
            d = json.loads(msg.data)
            (acks if ch.topic.endswith("ACK") else texts).append(d)
    accepted = {a["command"] for a in acks if a["result"] == mavlink.MAV_RESULT_ACCEPTED}
    assert {mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF} <= accepted
    assert not any("ground link lost" in t["text"] for t in texts)
    assert float(json.loads(meta["parameters_1"]["FS_GCS_TMO_S"])) == pytest.approx(1.5)
    assert "SIM_MOCAP_LAT_MS" in meta["parameters_25"]


def test_snapshot_and_position_never_take_the_emulators_truth() -> None:
    """Regression: compid 25 forwards LOCAL_POSITION_NED/ATTITUDE truth, newer and more often
    than the estimate; status and ``position_ned()`` must still show 1/1's estimate."""
    m = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def lpn(compid: int, north: float, alt: float) -> object:
        msg = mavlink.MAVLink_local_position_ned_message(1000, north, 0.0, -alt, 0, 0, 0)
        m.srcComponent = compid
        msg.pack(m)
        return mavlink.MAVLink(None).decode(msg.get_msgbuf())

    def att(compid: int, roll: float) -> object:
        msg = mavlink.MAVLink_attitude_message(1000, roll, 0.0, 0.0, 0, 0, 0)
        m.srcComponent = compid
        msg.pack(m)
        return mavlink.MAVLink(None).decode(msg.get_msgbuf())

    state = TelemetryState()
    state.update(lpn(1, 1.0, 0.5), 10.0)
    state.update(att(1, 0.01), 10.0)
    state.update(lpn(25, 9.0, 0.7), 11.0)  # newer truth
    state.update(att(25, 0.2), 11.0)
    snap = snapshot(state, 1, 1, 11.0)
    assert snap["position"]["north_m"] == 1.0 and snap["position"]["alt_m"] == 0.5
    assert snap["attitude"]["roll_deg"] == pytest.approx(math.degrees(0.01), abs=0.01)
    assert snap["truth"]["north_m"] == 9.0 and snap["truth"]["alt_m"] == 0.7
    assert "N +9.00 m" in format_status(snap).splitlines()[4]  # the labelled truth line
    assert "N +1.00 m" in format_status(snap).splitlines()[1]
    assert state.get_any(1, "LOCAL_POSITION_NED").x == 1.0
    assert state.get_any(1, "LOCAL_POSITION_NED", include_truth=True).x == 9.0
    client = GroundClient(UdpLink(f"udpin:127.0.0.1:{free_udp_port()}", 255, 190))
    client.state = state
    assert client.position_ned() == (1.0, 0.0, 0.5)
