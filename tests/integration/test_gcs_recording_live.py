"""Recording a real lockstep flight, then replaying and reporting it with the ``gcs`` CLI.

One flight (module fixture): sim-vehicle + onboard on loopback, a GroundClient flies a small
mission (take-off 0.6 m, waypoint 0.3 m north, land) and records with McapRecorder subscribed
as a listener, as the scenario runner does. A second listener on the same client counts every
message per channel and keeps its exact wire bytes (``get_msgbuf()``): the independent record
the MCAP, the replay and the report are checked against. The MCAP is read here with the mcap
library directly (CRC validation on), not through groundstation.logio.
"""

from __future__ import annotations

import collections
import json
import math
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from test_gcs_stack import ENV, PY, Stack, gcs, observer, pump_until, relax_sim_timeout

from groundstation.missions import MissionItem
from groundstation.recorder import McapRecorder
from qball_common.link import mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

FLIGHT_S = 16.0  # vehicle time
NAMED = ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT")
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux; Python does not export it


def topic_of(msg: Any) -> str:
    base = f"/mavlink/{msg.get_srcSystem()}/{msg.get_srcComponent()}/{msg.get_type()}"
    return f"{base}/{msg.name}" if msg.get_type() in NAMED else base


@dataclass
class Flight:
    path: Path
    counts: collections.Counter[str] = field(default_factory=collections.Counter)
    # (topic, seq, rx_ns, frame bytes) in receive order
    wire: list[tuple[str, int, int, bytes]] = field(default_factory=list)
    messages_in: int = 0
    stats: dict[str, Any] = field(default_factory=dict)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    fl = Flight(tmp_path_factory.mktemp("rec") / "flight.mcap")
    st = Stack(("gcs",), speed=5.0)
    client = rec = None
    try:
        st.start()
        client = observer(st, "gcs", heartbeat=True)
        rec = McapRecorder(fl.path, metadata={"vehicle": {"name": "e2e"}}).start()
        client.add_listener(rec.record)

        def count(msg: Any, rx_ns: int) -> None:
            fl.counts[topic_of(msg)] += 1
            fl.wire.append((topic_of(msg), msg.get_seq(), rx_ns, bytes(msg.get_msgbuf())))

        client.add_listener(count)
        client.wait_heartbeat(10.0)
        pump_until(client, lambda: client.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        relax_sim_timeout(client)
        local = mavlink.MAV_FRAME_LOCAL_NED
        client.mission_upload([
            MissionItem(0, local, mavlink.MAV_CMD_NAV_TAKEOFF, z=-0.6),
            MissionItem(1, local, mavlink.MAV_CMD_NAV_WAYPOINT, param1=2.0, x=0.3, z=-0.6),
            MissionItem(2, local, mavlink.MAV_CMD_NAV_LAND, x=0.3),
        ])
        client.arm(True)
        client.set_mode("AUTO")
        pump_until(client, lambda: client.state.get(1, 1, "LOCAL_POSITION_NED").time_boot_ms
                   > FLIGHT_S * 1e3, 30.0, "flight")
        assert st.alive(), st.logs()
    finally:
        if client is not None:
            fl.messages_in = client.link.stats.messages_in
            client.link.close()
        st.close()
        if rec is not None:
            rec.finish()
            fl.stats = rec.stats
    yield fl


def read_all(path: Path) -> tuple[dict[str, Any], list[tuple[Any, Any, Any]], Any]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages(log_time_order=False))
    assert summary is not None, f"{path}: no summary"
    return {c.topic: c for c in summary.channels.values()}, msgs, summary


def test_counts_per_channel_equal_an_independent_count(flight: Flight) -> None:
    channels, msgs, summary = read_all(flight.path)
    got = collections.Counter(ch.topic for _s, ch, _m in msgs if ch.topic.startswith("/mavlink/"))
    assert got == flight.counts
    assert sum(got.values()) == flight.messages_in == len(flight.wire)  # link layer agrees
    assert flight.stats["dropped"] == 0 and flight.stats["unrecorded"] == 0
    assert summary.statistics.message_count == len(msgs)
    # The flight put the expected sources on the link: estimate, truth, controller internals.
    for topic in ("/mavlink/1/1/LOCAL_POSITION_NED", "/mavlink/1/25/LOCAL_POSITION_NED",
                  "/mavlink/1/25/HIL_STATE_QUATERNION", "/mavlink/1/1/SERVO_OUTPUT_RAW",
                  "/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US", "/mavlink/1/1/MISSION_ACK"):
        assert got[topic] > 0, topic
    assert {"/vehicle/pose", "/truth/pose", "/tf", "/events"} <= set(channels)


def test_every_channel_has_a_jsonschema_and_every_message_validates(flight: Flight) -> None:
    channels, msgs, summary = read_all(flight.path)
    validators: dict[int, Draft202012Validator] = {}
    for ch in channels.values():
        schema = summary.schemas[ch.schema_id]  # KeyError = schemaless channel
        assert (schema.encoding, ch.message_encoding) == ("jsonschema", "json"), ch.topic
        if ch.topic.startswith("/mavlink/"):
            assert schema.name == f"mavlink.{ch.topic.split('/')[4]}"
        else:
            assert schema.name.startswith("foxglove."), (ch.topic, schema.name)
        doc = json.loads(schema.data)
        Draft202012Validator.check_schema(doc)
        validators[ch.id] = Draft202012Validator(doc)
    bad = []
    for _s, ch, m in msgs:
        errors = list(validators[ch.id].iter_errors(json.loads(m.data)))
        if errors:
            bad.append((ch.topic, errors[0].message))
    assert bad == [] and len(msgs) > 5000


def test_sequence_and_log_time_are_the_wire_seq_and_receive_time(flight: Flight) -> None:
    _c, msgs, _s = read_all(flight.path)
    recorded = [(ch.topic, m.sequence, m.log_time) for _s, ch, m in msgs
                if ch.topic.startswith("/mavlink/")]
    assert recorded == [(t, seq, rx) for t, seq, rx, _b in flight.wire]


class Catcher:
    """A UDP listener on a free port that keeps every datagram with its kernel arrival time
    (SO_TIMESTAMPNS, ns since the epoch: free of this thread's scheduling delay)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[int, bytes]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(65535, 64)
            except TimeoutError:
                continue
            t_ns = next((int.from_bytes(d[:8], "little") * 10**9 + int.from_bytes(d[8:16], "little")
                         for lvl, typ, d in anc
                         if (lvl, typ) == (socket.SOL_SOCKET, SO_TIMESTAMPNS)), -1)
            self.got.append((t_ns, data))

    def close(self, linger_s: float = 0.5) -> None:
        time.sleep(linger_s)
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


def test_replay_cli_sends_byte_identical_frames(flight: Flight) -> None:
    catcher = Catcher()
    try:
        r = gcs(None, "replay", str(flight.path), "--rate", "0",
                "--out", f"udpout:127.0.0.1:{catcher.port}", timeout_s=60)
    finally:
        catcher.close()
    assert r.returncode == 0, r.stderr
    sent = [d for _t, d in catcher.got]
    want = [b for _t, _s, _r, b in flight.wire]
    assert len(sent) == len(want)
    # Whole MAVLink 2 frames: header (len, seq, sysid, compid, msgid), payload and CRC.
    mismatched = [i for i, (a, b) in enumerate(zip(sent, want, strict=True)) if a != b]
    assert mismatched == []
    assert f"replay: {len(want)} messages sent" in r.stdout


def test_replay_at_rate_1_keeps_the_recorded_timing(flight: Flight) -> None:
    topics = ["/mavlink/1/1/HEARTBEAT", "/mavlink/1/1/SYS_STATUS"]
    rec_ns = [t_ns for t, _s, t_ns, _b in flight.wire if t in topics]
    assert len(rec_ns) >= 4
    catcher = Catcher()
    try:
        r = gcs(None, "replay", str(flight.path), "--rate", "1", "--topics", ",".join(topics),
                "--out", f"udpout:127.0.0.1:{catcher.port}", timeout_s=60)
    finally:
        catcher.close(0.1)
    assert r.returncode == 0, r.stderr
    arrive_ns = np.array([t for t, _d in catcher.got], dtype=float)
    assert len(arrive_ns) == len(rec_ns) and arrive_ns.min() > 0
    err_s = np.abs(np.diff(arrive_ns) - np.diff(np.array(rec_ns, dtype=float))) / 1e9
    # The 5 ms holds for the typical gap (0.3-2.5 ms measured on an idle machine); the
    # sender's sleep wake-up on a shared 2-core box at load ~5 has been seen 5.7 ms late, so
    # the worst gap gets a looser bound.
    assert np.median(err_s) < 0.005 and err_s.max() < 0.015, err_s


def _independent_metrics(path: Path) -> dict[str, float]:
    """max tilt, PWM min/max while armed, RMS tracking error, QP p50: computed here from the
    raw channels (definitions of groundstation.metrics' docstring / DESIGN section 6): tracking
    and tilt over every sample from the take-off command (its STATUSTEXT says t=) to the end."""
    truth, refs, tilt, pwm, qp = [], [], [], [], []
    t_cmd_ms = math.inf
    armed = False
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            d = json.loads(m.data)
            t = ch.topic
            if t == "/mavlink/1/1/HEARTBEAT":
                armed = bool(d["base_mode"] & 128)
            elif t == "/mavlink/1/1/SERVO_OUTPUT_RAW" and armed:
                pwm += [d[f"servo{i}_raw"] / 20000.0 for i in (1, 2, 3, 4)]
            elif t == "/mavlink/1/25/ATTITUDE":
                tilt.append((d["time_boot_ms"],
                             math.acos(math.cos(d["roll"]) * math.cos(d["pitch"]))))
            elif t == "/mavlink/1/1/STATUSTEXT" and d["text"].startswith("takeoff to"):
                t_cmd_ms = min(t_cmd_ms, 1000.0 * float(d["text"].rsplit("t=", 1)[1]))
            elif t == "/mavlink/1/25/LOCAL_POSITION_NED":
                truth.append((d["time_boot_ms"], d["x"], d["y"], d["z"]))
            elif t == "/mavlink/1/1/POSITION_TARGET_LOCAL_NED":
                ok = not d["type_mask"] & 0b111
                refs.append((d["time_boot_ms"], d["x"], d["y"], d["z"]) if ok else
                            (d["time_boot_ms"], None, None, None))
            elif t == "/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US":
                qp.append(d["value"])
    refs.sort(key=lambda r: r[0])
    sq, j, cur = [], -1, None
    for tb, x, y, z in sorted(truth, key=lambda r: r[0]):
        while j + 1 < len(refs) and refs[j + 1][0] <= tb:
            j += 1
            cur = refs[j]
        if cur is None or cur[1] is None or tb < t_cmd_ms:
            continue
        sq.append((x - cur[1]) ** 2 + (y - cur[2]) ** 2 + (z - cur[3]) ** 2)
    return {"max_tilt_rad": max(v for tb, v in tilt if tb >= t_cmd_ms),
            "pwm_min": min(pwm), "pwm_max": max(pwm),
            "rms_tracking_error_m": math.sqrt(sum(sq) / len(sq)),
            # every QP_US sample from the first MPC step on (before it: 0, no QP has run)
            "qp_solve_us_p50": float(np.median(qp[next(i for i, v in enumerate(qp) if v > 0):]))}


def test_report_cli_writes_the_plots_and_metrics_that_match(flight: Flight,
                                                            tmp_path: Path) -> None:
    out, js = tmp_path / "report", tmp_path / "metrics.json"
    r = gcs(None, "report", str(flight.path), "--out", str(out), "--json", str(js), timeout_s=90)
    assert r.returncode == 0, r.stderr
    for name in ("trajectory_xy.png", "trajectory_3d.png", "altitude.png", "attitude.png",
                 "pwm.png", "qp_time_hist.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    metrics = json.loads(js.read_text())
    assert json.loads((out / "metrics.json").read_text()) == metrics
    want = _independent_metrics(flight.path)
    for key, value in want.items():
        assert metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert metrics["messages_recorded"] == sum(flight.counts.values())
    # A sane flight: it flew (error well under the 0.3 m leg), PWM within the HiQ band.
    assert 0.0 < want["rms_tracking_error_m"] < 0.3
    assert 0.06 <= want["pwm_min"] and want["pwm_max"] <= 0.1
    assert metrics["constraint_violations"] == 0


def test_record_sigkill_then_log_recover(tmp_path: Path) -> None:
    """``gcs record`` SIGKILLed mid-flight: ``gcs log recover`` gives a valid file holding a
    gap-free prefix of what the recorder received, ending less than ~1 s before the kill."""
    raw, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    st = Stack(("fly", "rec"), speed=5.0)
    client = rec = None
    try:
        st.start()
        rec = subprocess.Popen([PY, "-m", "groundstation", "--link", st.endpoint("rec"), "record",
                                "--out", str(raw), "--no-params"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=ENV)
        client = observer(st, "fly", heartbeat=True)
        client.wait_heartbeat(10.0)
        pump_until(client, lambda: client.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        relax_sim_timeout(client)
        client.arm(True)
        client.takeoff(0.5)
        pump_until(client, lambda: raw.exists() and raw.stat().st_size > 20000, 10.0, "recording")
        client.spin(3.0)
        assert rec.poll() is None, rec.communicate()
        t_kill_ns = time.time_ns()
        rec.kill()
        rec.wait(5)
    finally:
        if rec is not None and rec.poll() is None:
            rec.kill()
            rec.wait(5)
        if client is not None:
            client.link.close()
        st.close()
    info = json.loads(gcs(None, "log", "info", str(raw), "--json").stdout)
    assert info["finished"] is False
    r = gcs(None, "log", "recover", str(raw), "--out", str(fixed))
    assert r.returncode == 0, r.stderr
    kept = int(r.stdout.split("log recover: ")[1].split()[0])
    _c, msgs, summary = read_all(fixed)
    assert kept == len(msgs) == summary.statistics.message_count > 1000
    mav = [(ch.topic, m) for _s, ch, m in msgs if ch.topic.startswith("/mavlink/")]
    # The end: within the flush interval (1 s) plus scheduling slack of the kill.
    last_ns = max(m.log_time for _t, m in mav)
    assert t_kill_ns - last_ns < 1.2e9, (t_kill_ns - last_ns) / 1e9
    # Gap-free: the autopilot numbers its frames on this link 0, 1, 2, ... (mod 256), so a
    # missing message in the middle shows as a jump.
    seqs = [m.sequence for t, m in mav if t.startswith("/mavlink/1/1/")]
    jumps = [(b - a) % 256 for a, b in zip(seqs, seqs[1:], strict=False) if (b - a) % 256 != 1]
    assert jumps == [] and len(seqs) > 500
    assert json.loads(gcs(None, "log", "info", str(fixed), "--json").stdout)["finished"] is True
