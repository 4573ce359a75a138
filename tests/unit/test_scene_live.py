"""Scene channels (reference pose, mission, fence, trail) valid against Foxglove's schemas,
the recorder's deriver and tap hooks, and the live view speaking the Foxglove WebSocket
protocol to a real client."""

from __future__ import annotations

import io
import json
import math
import struct
import threading
import time
from pathlib import Path

import jsonschema
import pytest

import groundstation
from groundstation.live import LiveView
from groundstation.recorder import McapRecorder
from groundstation.scene import (
    SceneDeriver,
    mission_from_wpl,
    scene_channels,
    scene_schema_bytes,
)
from groundstation.schemas import FOXGLOVE_SCHEMAS, schema_bytes_for
from qball_common.link import mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

SCENE = json.loads(scene_schema_bytes())
T0 = 1_700_000_000_000_000_000
WPL = ("QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-0.8\t1\n"
       "1\t0\t2\t93\t-1\t0\t0\t5\t0\t0\t0\t1\n"
       "2\t0\t1\t16\t0\t0.1\t0\t0\t1.0\t0.5\t-0.8\t1\n3\t0\t1\t16\t0\t0.1\t0\t0\t0\t0\t-0.8\t1\n")


def _from(m, comp: int):
    m._header.srcSystem, m._header.srcComponent = 1, comp
    return m


def _by_topic(out) -> dict[str, list[dict]]:
    got: dict[str, list[dict]] = {}
    for topic, schema, sdata, data in out:
        obj = json.loads(data)
        jsonschema.validate(obj, json.loads(sdata))  # every message against its own schema
        got.setdefault(topic, []).append(obj)
        assert schema == ("foxglove.SceneUpdate" if topic.startswith("/scene/")
                          else "foxglove.PoseInFrame")
    return got


def test_scene_messages_follow_the_link() -> None:
    d = SceneDeriver(mission_from_wpl(WPL), repeat_s=100.0, trail_period_s=100.0)
    out = d.feed(_from(mavlink.MAVLink_position_target_local_ned_message(
        0, 1, 0, 1.0, 0.5, -0.8, 0, 0, 0, 0, 0, 0, math.pi / 2, 0), 1), T0)
    got = _by_topic(out)
    ref = got["/reference/pose"][0]["pose"]
    assert ref["position"] == {"x": 1.0, "y": -0.5, "z": 0.8}  # world = (n, -e, -d)
    # yaw 90 deg (east) in NED is -90 deg about the world's z (up)
    assert ref["orientation"]["z"] == pytest.approx(-math.sqrt(0.5))
    mission = got["/scene/mission"][0]["entities"][0]
    assert [p for p in mission["lines"][0]["points"]] == [
        {"x": 0.0, "y": -0.0, "z": 0.8}, {"x": 1.0, "y": -0.5, "z": 0.8},
        {"x": 0.0, "y": -0.0, "z": 0.8}]  # take-off over home, then the two waypoints
    assert [t["text"] for t in mission["texts"]] == ["WP1", "WP2"]
    fence = got["/scene/fence"][0]["entities"][0]["lines"][0]["points"]
    assert max(p["z"] for p in fence) == 3.0 and max(p["x"] for p in fence) == 5.0
    # a PARAM_VALUE that moves the fence sends it again at once; an unrelated one does not
    pv = mavlink.MAVLink_param_value_message(b"FENCE_ALT_M", 2.0, 9, 100, 1)
    got = _by_topic(d.feed(_from(pv, 1), T0 + 1))
    assert max(p["z"] for p in got["/scene/fence"][0]["entities"][0]["lines"][0]["points"]) == 2.0
    assert d.feed(_from(mavlink.MAVLink_param_value_message(b"MPC_TS_S", 0.05, 9, 100, 2), 1),
                  T0 + 2) == []
    # trail: estimate until truth appears, then truth only; a point per 2 cm
    for k in range(12):
        d.feed(_from(mavlink.MAVLink_local_position_ned_message(k, 0.1 * k, 0, -1, 0, 0, 0), 1),
               T0 + 3 + k)
    assert d._trail_src == 1 and len(d._trail) == 12
    d.trail_ns = 0  # from here every new point is sent
    out = []
    for k in range(12):
        out += d.feed(_from(mavlink.MAVLink_local_position_ned_message(
            k, 0.005 * k, 0, -1, 0, 0, 0), 25), T0 + 20 + k)  # 5 mm steps: every 4th counts
    trail = _by_topic(out)["/scene/trail"][-1]["entities"][0]["lines"][0]["points"]
    assert [p["x"] for p in trail] == pytest.approx([0.0, 0.02, 0.04])


def test_scene_channels_name_every_channel_the_deriver_writes() -> None:
    """What a live view makes before its first client (scene_channels) is what the deriver
    writes, schema for schema: else a channel would be made twice, or mid-connection."""
    d = SceneDeriver(mission_from_wpl(WPL), repeat_s=100.0, trail_period_s=0.0)
    out = d.feed(_from(mavlink.MAVLink_position_target_local_ned_message(
        0, 1, 0, 1.0, 0.5, -0.8, 0, 0, 0, 0, 0, 0, 0.0, 0), 1), T0)
    for k in range(3):
        out += d.feed(_from(mavlink.MAVLink_local_position_ned_message(
            k, 0.1 * k, 0, -1, 0, 0, 0), 25), T0 + 1 + k)
    written = {(topic, name, schema) for topic, name, schema, _data in out}
    assert {t for t, _n, _s in written} == {"/scene/mission", "/scene/fence", "/scene/trail",
                                            "/reference/pose"}
    assert written == set(scene_channels())


def test_a_live_view_advertises_its_scene_channels_before_any_message() -> None:
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    view = LiveView(0).start(scene_channels())
    try:
        with connect(f"ws://127.0.0.1:{view.port}", subprotocols=[Subprotocol("foxglove.sdk.v1")],
                     open_timeout=5, close_timeout=1) as ws:
            topics: set[str] = set()
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and len(topics) < 4:
                try:
                    m = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                    topics |= {c["topic"] for c in json.loads(m)["channels"]}
    finally:
        view.stop()
    assert topics == {t for t, _n, _s in scene_channels()}
    assert view.logged == 0  # made, nothing logged on them yet


def test_a_scene_message_missing_a_field_fails_the_schema() -> None:
    d = SceneDeriver([(16, 1.0, 0.0, -0.8)])
    _topic, _s, _sd, data = next(m for m in d.feed(
        _from(mavlink.MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3), 1), T0)
        if m[0] == "/scene/mission")
    obj = json.loads(data)
    del obj["entities"][0]["lifetime"]
    with pytest.raises(jsonschema.ValidationError, match="lifetime"):
        jsonschema.validate(obj, SCENE)


def test_recorder_derivers_and_taps() -> None:
    seen: list[tuple[str, str, int]] = []

    def tap(topic: str, schema: str, sdata: bytes, data: bytes, t_ns: int) -> None:
        json.loads(data), json.loads(sdata)
        seen.append((topic, schema, t_ns))

    def bad_tap(*_a: object) -> None:
        raise RuntimeError("viewer gone")

    buf = io.BytesIO()
    rec = McapRecorder(buf, derivers=[SceneDeriver()], taps=[tap, bad_tap]).start()
    for k in range(50):
        rec.record(_from(mavlink.MAVLink_local_position_ned_message(
            k * 10, 0.05 * k, 0, -0.5, 0, 0, 0), 25), T0 + k * 10_000_000)
    rec.finish()
    topics = {t for t, _s, _n in seen}
    assert {"/mavlink/1/25/LOCAL_POSITION_NED", "/truth/pose", "/tf", "/scene/trail",
            "/scene/mission", "/scene/fence"} <= topics
    assert len(seen) == rec.recorded + rec.derived_written  # every message written, once
    assert rec.tap_errors == len(seen)  # the failing tap is counted, the recording went on
    assert len(buf.getvalue()) > 1000


_RETRY_ID = 1 << 20  # subscription ids of the second asking (the first: the channel's id)


def _client_messages(port: int, want: set[str], seconds: float,
                     least: dict[str, int] | None = None) -> dict[str, list[dict]]:
    """Subscribe to ``want`` as a Foxglove client would and decode what arrives, until each
    topic has ``least[topic]`` messages (default 2) or ``seconds`` have passed."""
    need = {t: 2 for t in want} | (least or {})
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    got: dict[str, list[dict]] = {}
    deadline = time.monotonic() + seconds

    with connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")],
                 open_timeout=5, close_timeout=1) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        subs: dict[int, str] = {}
        while time.monotonic() < deadline and any(len(got.get(t, [])) < need[t] for t in want):
            try:
                m = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except ConnectionClosed:  # the server ended (the flight is over)
                break
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "status":  # the server's complaints, shown if a check fails
                    got.setdefault("_status", []).append(op)
                    # a subscription the server refused (made as the channel was advertised)
                    # is asked for once more, as a client would: channels with nothing yet
                    again = [(cid, t) for cid, t in list(subs.items())
                             if cid < _RETRY_ID and not got.get(t) and cid + _RETRY_ID not in subs]
                    for cid, t in again:
                        subs[cid + _RETRY_ID] = t
                    if again:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": cid + _RETRY_ID, "channelId": cid} for cid, _t in again]}))
                elif op["op"] == "advertise":
                    # a channel advertised twice (on connect and as it is made) is subscribed once
                    new = [c for c in op["channels"] if c["topic"] in want and c["id"] not in subs]
                    for c in new:
                        subs[c["id"]] = c["topic"]
                        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
            else:
                opcode, sub, _log_ns = struct.unpack_from("<BIQ", m)  # MessageData header
                if opcode == 1 and sub in subs:  # MessageData
                    got.setdefault(subs[sub], []).append(json.loads(m[13:]))
    return got


def test_live_view_serves_decoded_messages() -> None:
    view = LiveView(0).start()
    stop = threading.Event()

    def feed() -> None:
        k = 0
        while not stop.is_set():
            data = json.dumps({"time_boot_ms": k, "x": 0.1 * k}).encode()
            view("/mavlink/1/1/LOCAL_POSITION_NED", "mavlink.LOCAL_POSITION_NED",
                 schema_bytes_for("LOCAL_POSITION_NED"), data, T0 + k)
            view("/tf", "foxglove.FrameTransform",
                 json.dumps(FOXGLOVE_SCHEMAS["foxglove.FrameTransform"]).encode(),
                 b'{"child_frame_id":"base_link"}', T0 + k)
            k += 1
            time.sleep(0.01)

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    try:
        got = _client_messages(view.port, {"/mavlink/1/1/LOCAL_POSITION_NED", "/tf"}, 10.0)
    finally:
        stop.set()
        thread.join()
        view.stop()
    assert len(got["/mavlink/1/1/LOCAL_POSITION_NED"]) >= 2
    assert got["/tf"][0] == {"child_frame_id": "base_link"}


def test_layout_names_only_channels_and_fields_the_recorder_writes() -> None:
    layout = json.loads((Path(groundstation.__file__).parent / "foxglove" / "layout.json")
                        .read_text())
    panels = layout["configById"]
    assert any(k.startswith("3D!") for k in panels) and sum(k.startswith("Plot!")
                                                            for k in panels) >= 4
    derived = {"/vehicle/pose", "/truth/pose", "/reference/pose", "/mpc/horizon",
               "/scene/mission", "/scene/fence", "/scene/trail", "/events"}
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= derived
    for key, cfg in panels.items():
        for path in cfg.get("paths", []):
            topic, field = path["value"].rsplit(".", 1)
            parts = topic.split("/")
            name = parts[4]
            assert field in json.loads(schema_bytes_for(name))["properties"], (key, path)
    assert "{" not in json.dumps(sorted(derived))  # the names themselves are plain topics


def test_live_view_latches_the_scene_for_a_late_subscriber() -> None:
    view = LiveView(0).start()
    try:
        scene = scene_schema_bytes()
        view("/scene/mission", "foxglove.SceneUpdate", scene, b'{"entities":[],"deletions":[]}', T0)
        view("/mavlink/1/1/HEARTBEAT", "mavlink.HEARTBEAT", schema_bytes_for("HEARTBEAT"),
             b'{"type":2}', T0)  # not latched: sent once, before anyone listened
        got = _client_messages(view.port, {"/scene/mission", "/mavlink/1/1/HEARTBEAT"}, 3.0)
    finally:
        view.stop()
    assert got["/scene/mission"] == [{"entities": [], "deletions": []}] and view.resent == 1
    assert "/mavlink/1/1/HEARTBEAT" not in got
