"""A fake vehicle for the ground-station tests: a thread on loopback answering with pymavlink.

It plays the autopilot (1/1) and, for parameters, the emulator behind it (1/25). Scripts
choose what it drops or refuses, so the client's retries can be tested. Other test modules
import :class:`FakeVehicle` from here; the tests at the bottom pin the fake's own behaviour.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from qball_common.link import UdpLink, free_udp_port, mavlink

DROP = "drop"


class FakeVehicle:
    """Autopilot stand-in sending to ``udpout:127.0.0.1:gcs_port``.

    Attributes set before :meth:`start` (or any time; the thread reads them live):
    ``command_script[cmd]`` is a list consumed one entry per COMMAND_LONG received: ``DROP``
    (no answer) or a MAV_RESULT; when empty, ``command_default`` (ACCEPTED; ``DROP`` = silent).
    ``params[compid]`` an ordered ``{name: value}``; ``drop_param_indices`` are lost once from
    the list stream; ``reject_params`` are echoed with their old value. ``drop_request_seqs``
    MISSION_REQUEST_INT lost once during an upload (re-requested after ``mission_timeout_s``);
    ``ignore_download_seqs`` requests of a download ignored once.
    """

    def __init__(self, gcs_port: int, sysid: int = 1, compid: int = 1) -> None:
        self.link = UdpLink(f"udpout:127.0.0.1:{gcs_port}", sysid, compid)
        self.sysid, self.compid = sysid, compid
        self.command_script: dict[int, list[Any]] = {}
        self.command_default: Any = mavlink.MAV_RESULT_ACCEPTED
        self.commands: list[tuple[int, int, int, tuple[float, ...]]] = []  # cmd, conf, comp, p
        self.params: dict[int, dict[str, float]] = {
            1: {f"P{i:02d}": float(i) / 4 for i in range(20)},
            25: {"SIM_MOT1_EFF": 1.0, "SIM_MOT2_EFF": 1.0, "SIM_MOT3_EFF": 1.0,
                 "SIM_MOT4_EFF": 1.0, "SIM_FLT_T_S": -1.0, "SIM_FLT_EFF": 1.0,
                 "SIM_FLT_MASK": 0.0},
        }
        self.drop_param_indices: set[int] = set()
        self.reject_params: set[str] = set()
        self.param_reads: list[tuple[int, str, int]] = []
        self.param_sets: list[tuple[int, str, float]] = []
        self.mission: list[Any] = []
        self.upload: list[Any] | None = None
        self.upload_count = 0
        self.drop_request_seqs: set[int] = set()
        self.ignore_download_seqs: set[int] = set()
        self.mission_timeout_s = 0.3
        self.mission_requests_sent: list[int] = []
        self.download_requests: list[int] = []
        self.mission_acks: list[int] = []
        self.pending_request: tuple[int, float] | None = None
        self.custom_mode = 0
        self.armed = False
        self.pos = [0.0, 0.0, 0.0]  # NED m
        self.target: tuple[float, float, float] | None = None
        self.setpoints = 0
        self.speed_m_s = 2.0
        self.silent = False
        self.received: list[str] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> FakeVehicle:
        self.link.open()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.link.close()

    def __enter__(self) -> FakeVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- loop ----------------------------------------------------------------------------------
    def _send(self, msg: Any, compid: int | None = None) -> None:
        self.link.send(msg, as_compid=compid)

    def _run(self) -> None:
        next_hb = next_tel = time.monotonic()
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 0.2
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                )
                if not self.silent:
                    self._send(mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base,
                        self.custom_mode, mavlink.MAV_STATE_STANDBY, 3))
            if now >= next_tel:
                next_tel += 0.05
                self._move(now - last)
                last = now
                if not self.silent:
                    ms = int(now * 1000) & 0xFFFFFFFF
                    self._send(mavlink.MAVLink_local_position_ned_message(
                        ms, self.pos[0], self.pos[1], self.pos[2], 0.0, 0.0, 0.0))
                    self._send(mavlink.MAVLink_attitude_message(ms, 0.01, -0.02, 0.0, 0, 0, 0))
            if self.pending_request is not None and now >= self.pending_request[1]:
                seq = self.pending_request[0]
                self._request(seq)
            if self.link.wait(0.005):
                for msg in self.link.poll():
                    self.received.append(msg.get_type())
                    self._handle(msg)

    def _move(self, dt_s: float) -> None:
        if self.target is None:
            return
        d = [t - p for t, p in zip(self.target, self.pos, strict=True)]
        dist = math.sqrt(sum(v * v for v in d))
        step = self.speed_m_s * dt_s
        if dist <= step:
            self.pos = list(self.target)
        else:
            self.pos = [p + v / dist * step for p, v in zip(self.pos, d, strict=True)]

    def _request(self, seq: int) -> None:
        self.pending_request = (seq, time.monotonic() + self.mission_timeout_s)
        if seq in self.drop_request_seqs:
            self.drop_request_seqs.discard(seq)  # lost on the way; re-requested on timeout
            return
        self.mission_requests_sent.append(seq)
        self._send(mavlink.MAVLink_mission_request_int_message(255, 190, seq, 0))

    def _param_value(self, comp: int, name: str) -> Any:
        names = list(self.params[comp])
        return mavlink.MAVLink_param_value_message(
            name.encode(), self.params[comp][name], mavlink.MAV_PARAM_TYPE_REAL32,
            len(names), names.index(name))

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            self.commands.append((msg.command, msg.confirmation, msg.target_component, params))
            script = self.command_script.get(msg.command)
            action = script.pop(0) if script else self.command_default
            if action == DROP:
                return
            if action == mavlink.MAV_RESULT_ACCEPTED:
                if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.armed = msg.param1 == 1
                if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    self.custom_mode = int(msg.param2)
                if msg.command == mavlink.MAV_CMD_MISSION_START:
                    self.custom_mode = 3  # AUTO
            self._send(mavlink.MAVLink_command_ack_message(
                msg.command, action, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
                compid=msg.target_component)
        elif kind == "PARAM_REQUEST_LIST":
            comp = msg.target_component
            for i, name in enumerate(self.params.get(comp, {})):
                if i in self.drop_param_indices:
                    self.drop_param_indices.discard(i)
                    continue
                self._send(self._param_value(comp, name), compid=comp)
        elif kind == "PARAM_REQUEST_READ":
            comp = msg.target_component
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            self.param_reads.append((comp, pid, msg.param_index))
            names = list(self.params.get(comp, {}))
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self._send(self._param_value(comp, names[msg.param_index]), compid=comp)
            elif pid in names:
                self._send(self._param_value(comp, pid), compid=comp)
        elif kind == "PARAM_SET":
            comp = msg.target_component
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            self.param_sets.append((comp, pid, msg.param_value))
            if pid not in self.params.get(comp, {}):
                return
            if pid not in self.reject_params:
                self.params[comp][pid] = msg.param_value
            self._send(self._param_value(comp, pid), compid=comp)
        elif kind == "MISSION_COUNT":
            self.upload = [None] * msg.count
            self.upload_count += 1
            if msg.count == 0:
                self.mission = []
                self._send(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
            else:
                self._request(0)
        elif kind == "MISSION_ITEM_INT" and self.upload is not None:
            if self.pending_request is None or msg.seq != self.pending_request[0]:
                return
            self.upload[msg.seq] = msg
            if msg.seq + 1 < len(self.upload):
                self._request(msg.seq + 1)
            else:
                self.pending_request = None
                self.mission, self.upload = list(self.upload), None
                self._send(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
        elif kind == "MISSION_REQUEST_LIST":
            self._send(mavlink.MAVLink_mission_count_message(255, 190, len(self.mission), 0))
        elif kind == "MISSION_REQUEST_INT":
            self.download_requests.append(msg.seq)
            if msg.seq in self.ignore_download_seqs:
                self.ignore_download_seqs.discard(msg.seq)
                return
            if msg.seq < len(self.mission):
                self._send(self.mission[msg.seq])
        elif kind == "MISSION_ACK":
            self.mission_acks.append(msg.type)
        elif kind == "MISSION_CLEAR_ALL":
            self.mission = []
            self._send(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints += 1
            self.target = (msg.x, msg.y, msg.z)


def make_fake() -> tuple[FakeVehicle, int]:
    """A fake aimed at a fresh free port; returns (fake, gcs_port) - start it yourself."""
    port = free_udp_port()
    return FakeVehicle(port), port


def test_fake_vehicle_heartbeats_reach_a_listener() -> None:
    fake, port = make_fake()
    with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190) as gcs, fake:
        end = time.monotonic() + 2.0
        seen: list[Any] = []
        while time.monotonic() < end and not any(m.get_type() == "HEARTBEAT" for m in seen):
            if gcs.wait(0.05):
                seen.extend(gcs.poll())
    hb = [m for m in seen if m.get_type() == "HEARTBEAT"]
    assert hb, "no heartbeat from the fake"
    assert (hb[0].get_srcSystem(), hb[0].get_srcComponent()) == (1, 1)
    assert hb[0].type == mavlink.MAV_TYPE_QUADROTOR
