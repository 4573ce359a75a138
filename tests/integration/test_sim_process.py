"""The real ``sim-vehicle`` process over loopback UDP with a pymavlink client."""

from __future__ import annotations

import collections
import math
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from qball_common.link import UdpLink, free_udp_port, mavlink
from sim_vehicle.sim_params import PARAMS

# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

PY = sys.executable
STOP = [0.6] * 4  # duty 0.06 / 0.1


def spawn(*args: str) -> tuple[subprocess.Popen[bytes], int]:
    port = free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([PY, "-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{port}",
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    return proc, port


def kill(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(5)


class Client:
    """A minimal GCS/autopilot stand-in: one link, one reader."""

    def __init__(self, port: int) -> None:
        self.link = UdpLink(f"udpout:127.0.0.1:{port}", 1, 1).open()
        self.seen: list[Any] = []
        self._queue: collections.deque[Any] = collections.deque()

    def close(self) -> None:
        self.link.close()

    def until(self, pred: Callable[[Any], bool], timeout_s: float = 3.0) -> Any:
        end = time.monotonic() + timeout_s
        while True:
            while self._queue:
                m = self._queue.popleft()
                if pred(m):
                    return m
            if time.monotonic() >= end:
                break
            if self.link.wait(0.05):
                msgs = self.link.poll()
                self.seen.extend(msgs)
                self._queue.extend(msgs)
        raise AssertionError("no matching message within timeout")

    def drain(self, duration_s: float) -> list[Any]:
        """Everything queued or arriving within ``duration_s``."""
        end = time.monotonic() + duration_s
        out: list[Any] = list(self._queue)
        self._queue.clear()
        while time.monotonic() < end:
            if self.link.wait(0.02):
                msgs = self.link.poll()
                self.seen.extend(msgs)
                out.extend(msgs)
        return out

    def hello(self) -> Any:
        """Poke until the first frame (t = 0) arrives (the process may still be starting)."""
        for _ in range(100):
            self.link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
            try:
                return self.until(lambda m: m.get_type() == "HIL_SENSOR", 0.1)
            except AssertionError:
                continue
        raise AssertionError("sim-vehicle never sent a frame")

    def actuate(self, time_usec: int, controls: list[float], armed: bool = True) -> None:
        ctl = list(controls) + [0.0] * (16 - len(controls))
        self.link.send(mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, ctl, 128 if armed else 0, 1))

    def frame(self, time_usec: int, controls: list[float]) -> Any:
        self.actuate(time_usec, controls)
        return self.until(lambda m: m.get_type() == "HIL_SENSOR" and m.time_usec != time_usec)


@pytest.fixture()
def sim() -> Iterator[tuple[subprocess.Popen[bytes], Client]]:
    proc, port = spawn("--lockstep", "--seed", "3")
    client = Client(port)
    try:
        yield proc, client
    finally:
        client.close()
        kill(proc)


def test_lockstep_one_period_per_actuator_and_none_without(sim: Any) -> None:
    proc, c = sim
    f0 = c.hello()
    assert f0.time_usec == 0
    f = c.frame(0, STOP + [1.0])
    assert f.time_usec == 10_000
    # Truth at the default 50 Hz: frame 1 (odd) carries mocap and sensors only
    kinds = [m.get_type() for m in c.seen]
    prev = kinds.index("HIL_SENSOR")
    order = [k for k in kinds[prev + 1:] if k != "HEARTBEAT"]
    assert order == ["ATT_POS_MOCAP", "HIL_SENSOR"]
    f = c.frame(10_000, STOP + [1.0])
    assert f.time_usec == 20_000
    # Frame order: HIL_SENSOR last, after the truth and mocap of the same frame
    kinds = [m.get_type() for m in c.seen]
    last = len(kinds) - 1
    prev = last - 1 - kinds[last - 1::-1].index("HIL_SENSOR")
    order = [k for k in kinds[prev + 1:last + 1] if k != "HEARTBEAT"]
    assert order[:4] == ["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE",
                         "ATT_POS_MOCAP"]
    assert order[-1] == "HIL_SENSOR"
    # Duplicate (stale) actuator: no advance; after 0.5 s the same frame is re-sent
    c.actuate(10_000, STOP + [1.0])
    msgs = c.drain(0.8)
    times = [m.time_usec for m in msgs if m.get_type() == "HIL_SENSOR"]
    assert times and set(times) == {20_000}
    t = 20_000
    for _ in range(49):
        t = c.frame(t, STOP + [1.0]).time_usec
    assert t == 510_000
    # Nothing sent: time does not move
    msgs = c.drain(0.3)
    assert all(m.time_usec == 510_000 for m in msgs if m.get_type() == "HIL_SENSOR")
    # LOCAL_POSITION_NED carries sim time in ms, every 2nd frame at 50 Hz (last: frame 50)
    lp = [m.time_boot_ms for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
    assert lp[-1] == 500
    assert sorted(set(lp)) == list(range(0, 510, 20))
    assert proc.poll() is None


def _roll_rate(c: Client) -> float:
    return [m for m in c.seen if m.get_type() == "ATTITUDE"][-1].rollspeed


def test_param_set_mot1_eff_takes_effect(sim: Any) -> None:
    _, c = sim
    c.hello()
    t = 0
    for _ in range(40):  # full throttle: lift off (19.2 N > 16.7 N)
        t = c.frame(t, [1.0] * 4 + [1.0]).time_usec
    assert _roll_rate(c) == 0.0  # symmetric thrust, truth has no noise
    c.link.send(mavlink.MAVLink_param_request_list_message(1, 25))
    n = len(PARAMS)  # the emulator's table (17 with SIM_KMOT_N and SIM_WMOT_RAD_S)
    values = [c.until(lambda m: m.get_type() == "PARAM_VALUE") for _ in range(n)]
    assert {v.param_count for v in values} == {n}
    assert sorted(v.param_index for v in values) == list(range(n))
    c.link.send(mavlink.MAVLink_param_set_message(1, 25, b"SIM_MOT1_EFF", 0.5,
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
    pv = c.until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_MOT1_EFF")
    assert pv.param_value == pytest.approx(0.5)
    for _ in range(10):
        t = c.frame(t, [1.0] * 4 + [1.0]).time_usec
    # Motor 1 (right) weaker: F3 > F1 -> positive NED roll rate
    assert _roll_rate(c) > 0.1
    # Refused: out of range -> unchanged value echoed and a STATUSTEXT
    c.link.send(mavlink.MAVLink_param_set_message(1, 25, b"SIM_MOT1_EFF", 1.5,
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
    pv = c.until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_MOT1_EFF")
    assert pv.param_value == pytest.approx(0.5)
    st = c.until(lambda m: m.get_type() == "STATUSTEXT" and "refused" in m.text)
    assert "SIM_MOT1_EFF" in st.text
    c.link.send(mavlink.MAVLink_param_request_read_message(1, 25, b"SIM_FLT_T_S", -1))
    pv = c.until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_FLT_T_S")
    assert pv.param_value == -1.0 and pv.param_index == 4


def test_inject_failure_motor_off_and_unsupported(sim: Any) -> None:
    _, c = sim
    c.hello()
    c.link.send(mavlink.MAVLink_command_long_message(
        1, 25, mavlink.MAV_CMD_INJECT_FAILURE, 0, 101, 1, 2, 0, 0, 0, 0))
    ack = c.until(lambda m: m.get_type() == "COMMAND_ACK")
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_INJECT_FAILURE,
                                         mavlink.MAV_RESULT_ACCEPTED)
    c.until(lambda m: m.get_type() == "STATUSTEXT" and "fault applied" in m.text
            and "mask=2 eff=0 (off)" in m.text)
    c.link.send(mavlink.MAVLink_command_long_message(
        1, 25, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
    ack = c.until(lambda m: m.get_type() == "COMMAND_ACK")
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    c.link.send(mavlink.MAVLink_command_long_message(
        1, 25, mavlink.MAV_CMD_INJECT_FAILURE, 0, 101, 3, 1, 0, 0, 0, 0))  # type STUCK
    ack = c.until(lambda m: m.get_type() == "COMMAND_ACK")
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    hb = c.until(lambda m: m.get_type() == "HEARTBEAT", 2.0)
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID)
    assert hb.get_srcComponent() == 25


def test_garbage_bad_crc_and_nan_controls_survive(sim: Any) -> None:
    proc, c = sim
    c.hello()
    t = c.frame(0, STOP + [1.0]).time_usec
    rng = np.random.default_rng(99)
    for i in range(1000):
        n = int(rng.integers(1, 300))
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        if i % 3 == 0:
            data = b"\xfd" + data  # looks like a MAVLink 2 start
        c.link.send_bytes(data)
    # A valid actuator frame with its CRC broken
    good = mavlink.MAVLink_hil_actuator_controls_message(t, STOP + [1.0] + [0.0] * 11, 128, 1)
    buf = bytearray(good.pack(c.link.mav))
    buf[-1] ^= 0xFF
    for _ in range(20):
        c.link.send_bytes(bytes(buf))
    # NaN controls with a valid CRC: ignored, time does not advance
    c.actuate(t, [math.nan, 0.6, 0.6, 0.6, 1.0])
    c.actuate(t, [0.6, 0.6, math.inf, 0.6, 1.0])
    msgs = c.drain(0.3)
    assert all(m.time_usec == t for m in msgs if m.get_type() == "HIL_SENSOR")
    # Out of range is clamped and used
    f = c.frame(t, [5.0, -3.0, 0.6, 0.6, 9.0])
    assert f.time_usec == t + 10_000
    st = c.until(lambda m: m.get_type() == "STATUSTEXT" and "dropped" in m.text, 3.0)
    dropped = int(st.text.split("dropped ")[1].split()[0])
    assert dropped >= 100
    assert proc.poll() is None
    # Still answering normally
    f = c.frame(f.time_usec, STOP + [1.0])
    assert f.time_usec == t + 20_000


def test_realtime_esc_timeout() -> None:
    proc, port = spawn("--realtime", "--seed", "1")
    c = Client(port)
    try:
        c.hello()
        end = time.monotonic() + 0.4
        while time.monotonic() < end:
            m = c.until(lambda m: m.get_type() == "HIL_SENSOR")
            c.actuate(m.time_usec, [0.9] * 4 + [1.0])
        t_stop = time.monotonic()
        st = c.until(lambda m: m.get_type() == "STATUSTEXT" and "ESC timeout" in m.text, 2.0)
        assert st.text.startswith("SIM: ")
        assert time.monotonic() - t_stop < 1.0
        # Paced by the wall clock: about 100 frames per second
        c.seen.clear()
        msgs = c.drain(0.5)
        n = sum(m.get_type() == "HIL_SENSOR" for m in msgs)
        assert 30 <= n <= 60
    finally:
        c.close()
        kill(proc)


def test_bad_flag_exit_2_and_sigterm_clean() -> None:
    r = subprocess.run([PY, "-m", "sim_vehicle", "--warp", "9"], capture_output=True, timeout=30)
    assert r.returncode == 2 and b"--warp" in r.stderr
    r = subprocess.run([PY, "-m", "sim_vehicle", "--link", "tcp:1.2.3.4:5"],
                       capture_output=True, timeout=30)
    assert r.returncode == 2 and b"unknown scheme" in r.stderr
    r = subprocess.run([PY, "-m", "sim_vehicle", "--rate-hz", "-5"], capture_output=True,
                       timeout=30)
    assert r.returncode == 2
    proc, port = spawn()
    c = Client(port)
    try:
        c.hello()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
    finally:
        c.close()
        kill(proc)


def test_struct_sanity_of_hil_sensor_time() -> None:
    """HIL_SENSOR time_usec is an exact integer multiple of the period (no float drift)."""
    from sim_vehicle.params import VehicleParams
    from sim_vehicle.simulator import Simulator
    from sim_vehicle.types import ActuatorCommand

    s = Simulator(VehicleParams.load(), seed=0)
    for _ in range(12345):
        s.frame += 1  # time is frame count x period
    assert s.time_usec == 123_450_000
    assert struct.calcsize("<Q") == 8
    s.step(ActuatorCommand())
    assert s.time_usec == 123_460_000


def test_lockstep_speed_cap_paces_frames() -> None:
    proc, port = spawn("--lockstep", "--speed", "2")
    c = Client(port)
    try:
        c.hello()
        t = 0
        t0 = time.monotonic()
        for _ in range(40):  # 0.4 s of sim time at 2x real time: at least 0.2 s of wall
            t = c.frame(t, STOP + [1.0]).time_usec
        wall = time.monotonic() - t0
        assert t == 400_000
        assert 0.19 <= wall < 2.0
    finally:
        c.close()
        kill(proc)


def test_hold_keeps_time_at_zero_until_sim_hold_is_cleared(tmp_path: Any) -> None:
    """--hold: frames are re-sent at t = 0 and actuator replies do not step until SIM_HOLD = 0."""
    import subprocess
    import sys as _sys

    from qball_common.link import UdpLink, free_udp_port

    port = free_udp_port()
    proc = subprocess.Popen([_sys.executable, "-m", "sim_vehicle", "--link",
                             f"udpin:127.0.0.1:{port}", "--lockstep", "--hold"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    link = UdpLink(f"udpout:127.0.0.1:{port}", 1, 1).open()
    try:
        times: list[int] = []

        def frames(n: int, reply: bool) -> None:
            deadline = time.monotonic() + 10
            while len(times) < n and time.monotonic() < deadline:
                link.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                link.wait(0.1)
                for m in link.poll():
                    if m.get_type() == "HIL_SENSOR":
                        times.append(m.time_usec)
                        if reply:
                            link.send(mavlink.MAVLink_hil_actuator_controls_message(
                                m.time_usec, [0.6] * 4 + [1.0] + [0.0] * 11, 128, 1))

        frames(5, reply=True)
        assert set(times) == {0}  # held: answered frames do not advance time
        link.send(mavlink.MAVLink_param_set_message(1, 25, b"SIM_HOLD", 0.0, 9))
        t_release = time.monotonic()
        times.clear()
        frames(1, reply=True)
        # released: the held frame comes again at once, not after the 0.5 s re-send period
        # (which stalled every scenario's start and made the autopilot say "vehicle link lost")
        assert times == [0] and time.monotonic() - t_release < 0.25, time.monotonic() - t_release
        frames(20, reply=True)
        assert max(times) >= 10 * 10_000  # running again: 10 ms per answered frame
        # SIM_HOLD_AT_S: time stops at the flight's end however many replies come
        t_end_us = max(times) + 5 * 10_000
        link.send(mavlink.MAVLink_param_set_message(1, 25, b"SIM_HOLD_AT_S",
                                                    t_end_us / 1e6, 9))
        times.clear()
        frames(40, reply=True)
        assert max(times) == t_end_us
        assert times[-10:] == [t_end_us] * 10
    finally:
        link.close()
        proc.terminate()
        proc.wait(5)
