"""Harness for the onboard integration tests: real ``sim_vehicle`` and ``onboard`` processes.

:class:`Stack` starts ``python -m sim_vehicle`` and ``python -m onboard`` on free loopback ports
(lockstep, as fast as the peers answer), opens the ground link and a
:class:`~groundstation.client.GroundClient` as the ground station, and records what the ground
sees: the emulator's truth (``LOCAL_POSITION_NED`` of component 25, forwarded by the router),
the autopilot's heartbeats, STATUSTEXTs, COMMAND_ACKs and SERVO_OUTPUT_RAW, each tagged with the
vehicle time of the latest truth frame (the router forwards a frame's truth before that tick's
telemetry, on one socket, so the tag is the tick's vehicle time) and the wall time of receipt.

``close()`` ends both children (SIGTERM, then SIGKILL) whatever happened; the test files wrap
it in a fixture with ``finally``. The tests of this file check the harness itself.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from test_gcs_stack import SIM_TIMEOUT_S

from groundstation.client import GroundClient
from groundstation.launch import end_processes
from onboard.guidance import MIN_STREAM_HZ
from qball_common.ids import MODE_NAMES, MODES, SIM_COMPID
from qball_common.link import UdpLink, free_udp_port, mavlink

PY = sys.executable
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@dataclasses.dataclass(frozen=True, slots=True)
class Rx:
    """One received message with its vehicle-time tag (s) and wall receipt time (s)."""

    vt_s: float
    wall_s: float
    msg: Any


def text_of(msg: Any) -> str:
    t = msg.text
    return t.decode(errors="replace").rstrip("\x00") if isinstance(t, bytes) else str(t)


class Stack:
    """The emulator and the autopilot as child processes, and a ground client.

    Parameters
    ----------
    params : dict
        Onboard parameter values, written to a TOML file passed with ``--params``.
    payload_kg : float
        Payload hung under the emulated vehicle (also the autopilot's ``MDL_PAYLOAD_KG``
        unless ``params`` says otherwise).
    seed : int
        Emulator seed.
    """

    def __init__(self, params: dict[str, float] | None = None, payload_kg: float = 0.0,
                 seed: int = 1) -> None:
        # FS_SIM_TMO_S: the slack test_gcs_stack gives a starved lockstep emulator (at the
        # default 0.5 s of wall time a loaded machine disarmed a take-off test)
        self.params = {"MDL_PAYLOAD_KG": payload_kg, "FS_SIM_TMO_S": SIM_TIMEOUT_S,
                       **(params or {})}
        self.payload_kg = payload_kg
        self.seed = seed
        self.sim_port = free_udp_port()
        self.gcs_port = free_udp_port()
        self.work = Path(tempfile.mkdtemp(prefix="onboard-it-"))
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.link = UdpLink(f"udpin:127.0.0.1:{self.gcs_port}", 255, 190)
        self.client: GroundClient | None = None
        self.vt_s = -1.0  # vehicle time of the latest truth frame
        self.sp_sent: list[tuple[float, float]] = []  # every set-point sent: (wall, vt)
        self.truth: list[tuple[float, float, float, float]] = []  # (t_s, north, east, alt)
        self.est: list[tuple[float, float, float, float]] = []
        self.heartbeats: list[Rx] = []
        self.texts: list[Rx] = []
        self.acks: list[Rx] = []
        self.servo: list[Rx] = []
        self.rx: list[Rx] = []  # everything else from the autopilot worth keeping
        self.sim_mass: list[tuple[float, float]] = []
        self.hb_sent_wall: list[float] = []

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> GroundClient:
        pfile = self.work / "params.toml"
        pfile.write_text("".join(f"{k} = {float(v)!r}\n" for k, v in self.params.items()))
        self._spawn("sim", ["-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{self.sim_port}",
                            "--lockstep", "--seed", str(self.seed),
                            "--payload-kg", repr(float(self.payload_kg)),
                            # truth every frame: the tags below are per-tick vehicle times
                            "--truth-hz", "100"])
        self._spawn("onboard", ["-m", "onboard", "--sim-link", f"udpout:127.0.0.1:{self.sim_port}",
                                "--gcs-link", f"udpout:127.0.0.1:{self.gcs_port}", "--lockstep",
                                "--params", str(pfile)])
        self.link.open()
        client = GroundClient(self.link, timeout_s=0.5, retries=6)
        self.client = client
        send_hb = client.send_heartbeat

        def _hb() -> None:
            self.hb_sent_wall.append(time.monotonic())
            send_hb()

        client.remove_periodic("heartbeat")
        client.add_periodic("heartbeat", 1.0, _hb)
        client.add_listener(self._record)
        client.wait_heartbeat(20.0)
        # Arming needs a mocap estimate: wait for frames to flow.
        self.spin_until(lambda: self.vt_s >= 0.3, wall_timeout_s=20.0)
        return client

    def _spawn(self, name: str, args: list[str]) -> None:
        log = open(self.work / f"{name}.log", "wb")
        try:
            self.procs[name] = subprocess.Popen(
                [PY, *args], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        finally:
            log.close()

    def close(self) -> None:
        end_processes(self.procs.values())
        self.link.close()

    def alive(self) -> dict[str, bool]:
        return {name: p.poll() is None for name, p in self.procs.items()}

    def log_tail(self, name: str, lines: int = 20) -> str:
        path = self.work / f"{name}.log"
        if not path.exists():
            return ""
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])

    # ------------------------------------------------------------------ recording
    def _record(self, msg: Any, _rx_ns: int) -> None:
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        wall = time.monotonic()
        if src == (1, SIM_COMPID):
            if t == "LOCAL_POSITION_NED":
                self.vt_s = msg.time_boot_ms / 1000.0
                self.truth.append((self.vt_s, msg.x, msg.y, -msg.z))
            elif t == "NAMED_VALUE_FLOAT" and _name(msg) == "SIM_MASS":
                self.sim_mass.append((self.vt_s, float(msg.value)))
            elif t == "STATUSTEXT":
                self.texts.append(Rx(self.vt_s, wall, msg))
            return
        if src != (1, 1):
            return
        rx = Rx(self.vt_s, wall, msg)
        if t == "HEARTBEAT":
            self.heartbeats.append(rx)
        elif t == "STATUSTEXT":
            self.texts.append(rx)
        elif t == "COMMAND_ACK":
            self.acks.append(rx)
        elif t == "SERVO_OUTPUT_RAW":
            self.servo.append(rx)
        elif t == "LOCAL_POSITION_NED":
            self.est.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, -msg.z))
        elif t in ("MISSION_ITEM_REACHED", "MISSION_CURRENT", "PARAM_VALUE", "NAMED_VALUE_FLOAT"):
            self.rx.append(rx)

    # ------------------------------------------------------------------ driving
    def spin_until(self, pred: Callable[[], bool], vt_timeout_s: float = math.inf,
                   wall_timeout_s: float = 30.0) -> bool:
        """Pump until ``pred()``; False when the vehicle or wall timeout comes first."""
        assert self.client is not None
        vt_end = self.vt_s + vt_timeout_s
        wall_end = time.monotonic() + wall_timeout_s
        while not pred():
            if self.vt_s >= vt_end or time.monotonic() >= wall_end:
                return False
            dead = [n for n, ok in self.alive().items() if not ok]
            if dead:
                raise AssertionError(f"{dead} exited: {self.log_tail(dead[0])}")
            self.client.pump(0.02)
        return True

    def spin_vt(self, dt_s: float, wall_timeout_s: float = 30.0) -> None:
        """Pump until ``dt_s`` more of vehicle time has passed."""
        end = self.vt_s + dt_s
        if not self.spin_until(lambda: self.vt_s >= end, wall_timeout_s=wall_timeout_s):
            raise AssertionError(f"vehicle time stuck at {self.vt_s:.2f} s (wanted {end:.2f} s)")

    def takeoff(self, alt_m: float = 0.8, settle_s: float = 8.0) -> float:
        """Arm, NAV_TAKEOFF, fly until ``settle_s`` after the climb ramp; return take-off vt."""
        assert self.client is not None
        self.client.arm(True)
        self.client.takeoff(alt_m)
        t0 = self.vt_s
        self.spin_vt(alt_m / 0.16 + settle_s)
        return t0

    # ------------------------------------------------------------------ queries
    def truth_between(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        return [s for s in self.truth if t0 <= s[0] <= t1]

    def position(self) -> tuple[float, float, float]:
        _, n, e, a = self.truth[-1]
        return n, e, a

    def mode(self) -> str:
        hb = self.heartbeats[-1].msg
        return MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode))

    def texts_matching(self, part: str) -> list[Rx]:
        return [r for r in self.texts if part in text_of(r.msg)]

    def acks_for(self, command: int, since_wall_s: float = -math.inf) -> list[Rx]:
        return [r for r in self.acks if r.msg.command == command and r.wall_s >= since_wall_s]

    def send_command(self, cmd: int, *params: float, confirmation: int = 0,
                     as_sysid: int | None = None, command_int: bool = False) -> float:
        """Send one raw COMMAND_LONG (or COMMAND_INT); return the wall time it left."""
        assert self.client is not None
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if command_int:
            msg = mavlink.MAVLink_command_int_message(1, 1, mavlink.MAV_FRAME_LOCAL_NED, cmd, 0, 0,
                                                      *p[:4], int(p[4]), int(p[5]), p[6])
        else:
            msg = mavlink.MAVLink_command_long_message(1, 1, cmd, confirmation, *p)
        wall = time.monotonic()
        self.link.send(msg, as_sysid=as_sysid)
        return wall

    def stream_setpoint(self, north_m: float, east_m: float, alt_m: float,
                        period_s: float = 0.1) -> None:
        """Send the position set-point every ``period_s`` wall seconds from the pump loop."""
        assert self.client is not None
        client = self.client
        self.sp_sent_wall: list[float] = []

        def _send() -> None:
            now = time.monotonic()
            self.sp_sent_wall.append(now)
            self.sp_sent.append((now, self.vt_s))
            client.send_position_target(north_m, east_m, alt_m)

        client.add_periodic("setpoint", period_s, _send)

    def setpoint_applied_vt(self, first: int) -> float | None:
        """Vehicle time of the first set-point sent at or after ``sp_sent[first]`` that the
        autopilot applies: one sent within 0.5 s of wall time of the one before it (the 2 Hz
        stream rule, ``guidance.setpoint``); None while there is none. In lockstep the first
        set-point of a new stream waits for the second, a stream period of wall time that is
        seconds of vehicle time at 20x."""
        for k in range(max(first, 1), len(self.sp_sent)):
            if self.sp_sent[k][0] - self.sp_sent[k - 1][0] <= 1.0 / MIN_STREAM_HZ:
                return self.sp_sent[k][1]
        return None

    def wait_setpoint_applied(self, first: int, wall_timeout_s: float = 5.0) -> float:
        """Pump until a set-point from ``sp_sent[first]`` on is applied; its vehicle time."""
        if not self.spin_until(lambda: self.setpoint_applied_vt(first) is not None,
                               wall_timeout_s=wall_timeout_s):
            raise AssertionError(f"no set-point stream in {wall_timeout_s} s: "
                                 f"{self.sp_sent[first:]}")
        vt = self.setpoint_applied_vt(first)
        assert vt is not None
        return vt

    def stop_setpoints(self) -> None:
        assert self.client is not None
        self.client.remove_periodic("setpoint")


def _name(msg: Any) -> str:
    n = msg.name
    s = n.decode(errors="replace") if isinstance(n, bytes) else str(n)
    return s.rstrip("\x00")


# ---------------------------------------------------------------------- the harness's own tests
def test_stack_starts_both_processes_and_close_ends_them() -> None:
    stack = Stack()
    try:
        stack.start()
        assert stack.alive() == {"sim": True, "onboard": True}
        hb = stack.heartbeats[-1].msg
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # ArduCopter mode numbers
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert hb.custom_mode == MODES["STABILIZE"]
        # Truth flows through the router, resting on the floor at the origin.
        assert stack.truth and abs(stack.position()[2]) < 0.01
    finally:
        stack.close()
    assert stack.alive() == {"sim": False, "onboard": False}


def hover_scenario_toml(name: str, land_s: float, alt_m: float = 0.5) -> str:
    """A short scenario file: take off at 1 s to ``alt_m``, hover, land at ``land_s``."""
    return f"""\
name = "{name}"
description = "take off at 1 s to {alt_m} m, hover, land at {land_s:g} s"
duration_s = {land_s + 2.0}
hold_windows_s = [[{land_s - 3.0}, {land_s}]]

[sim]
payload_kg = 0.0

[expect]
takeoff = {{ alt_m = {alt_m}, by_s = {land_s}, tol_m = 0.05 }}
mission_completed = true

[[mission]]
cmd = "delay_until"
t_s = 1.0
[[mission]]
cmd = "takeoff"
alt_m = {alt_m}
[[mission]]
cmd = "delay_until"
t_s = {land_s}
[[mission]]
cmd = "land"
"""
