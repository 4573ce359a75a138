"""sim-vehicle obeys HIL_ACTUATOR_CONTROLS only from its current peer and the autopilot's ids.

A stranger sending valid actuator frames to the emulator's port (another address, or the
peer's address with a foreign sysid/compid) must neither advance lockstep time nor change the
motors; every such frame is counted (the process's exit line and the "dropped N bad input"
STATUSTEXT). A new address takes over only after the peer was silent 0.5 s.
"""

from __future__ import annotations

import re
import time
from typing import Any

import pytest
from test_sim_process import STOP, Client, kill, spawn

from qball_common.link import UdpLink, mavlink

# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]


def _stats(proc: Any) -> dict[str, int]:
    """The HilStats counters from the exit line on stderr (after SIGTERM)."""
    proc.terminate()
    _, err = proc.communicate(timeout=5)
    line = [s for s in err.decode().splitlines() if "stopped at" in s][-1]
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}


def _actuator(link: UdpLink, t_us: int, sysid: int | None = None,
              compid: int | None = None) -> None:
    msg = mavlink.MAVLink_hil_actuator_controls_message(t_us, STOP + [1.0] + [0.0] * 11, 128, 1)
    link.send(msg, as_sysid=sysid, as_compid=compid)


def test_stranger_address_and_foreign_ids_cannot_step_the_vehicle() -> None:
    proc, port = spawn("--lockstep", "--seed", "4")
    c = Client(port)
    stranger = UdpLink(f"udpout:127.0.0.1:{port}", 1, 1).open()
    try:
        c.hello()
        t = c.frame(0, STOP + [1.0]).time_usec
        assert t == 10_000
        # 30 valid actuator frames (right time, sysid 1 compid 1) from another address, and 20
        # from the peer's address with foreign ids: none steps the vehicle.
        for _ in range(30):
            _actuator(stranger, t)
        for i in range(20):
            _actuator(c.link, t, sysid=42 if i % 2 else 1, compid=1 if i % 2 else 190)
        msgs = c.drain(0.3)
        assert all(m.time_usec == t for m in msgs if m.get_type() == "HIL_SENSOR")
        # The peer keeps flying: the next matching frame advances exactly one period.
        assert c.frame(t, STOP + [1.0]).time_usec == 20_000
        c.drain(0.3)
        texts = [m.text for m in c.seen if m.get_type() == "STATUSTEXT" and "dropped" in m.text]
        # reported at most once a second: the first report may come mid-burst
        assert texts and 1 <= max(int(x.split("dropped ")[1].split()[0]) for x in texts) <= 50
        stats = _stats(proc)
        assert stats["actuators_not_peer"] == 30
        assert stats["actuators_foreign"] == 20
        assert stats["steps"] == 2
    finally:
        stranger.close()
        c.close()
        kill(proc)


def test_new_address_takes_over_only_after_the_peer_is_silent() -> None:
    proc, port = spawn("--lockstep", "--seed", "4")
    c = Client(port)
    other = UdpLink(f"udpout:127.0.0.1:{port}", 1, 1).open()
    try:
        c.hello()
        t = c.frame(0, STOP + [1.0]).time_usec
        _actuator(other, t)  # the peer spoke 0 s ago: refused
        time.sleep(0.2)
        assert not [m for m in c.drain(0.1) if m.get_type() == "HIL_SENSOR"
                    and m.time_usec != t]
        time.sleep(0.5)  # the peer has now been silent > 0.5 s
        _actuator(other, t)
        end = time.monotonic() + 3.0
        got = None
        while got is None and time.monotonic() < end:
            if other.wait(0.05):
                got = next((m for m in other.poll() if m.get_type() == "HIL_SENSOR"
                            and m.time_usec == t + 10_000), None)
        assert got is not None, "the new peer's actuator frame did not step the vehicle"
        # ...and the old address is now the stranger
        _actuator(c.link, t + 10_000)
        time.sleep(0.2)
        stats = _stats(proc)
        assert stats["steps"] == 2
        assert stats["actuators_not_peer"] == 2
    finally:
        other.close()
        c.close()
        kill(proc)


def test_truth_rate_flag() -> None:
    proc, port = spawn("--lockstep", "--truth-hz", "25")
    c = Client(port)
    try:
        c.hello()
        t = 0
        for _ in range(20):
            t = c.frame(t, STOP + [1.0]).time_usec
        sensors = [m.time_usec for m in c.seen if m.get_type() == "HIL_SENSOR"]
        truth = [m.time_usec for m in c.seen if m.get_type() == "HIL_STATE_QUATERNION"]
        att = [m.time_boot_ms for m in c.seen if m.get_type() == "ATTITUDE"]
        assert sorted(set(sensors)) == list(range(0, 210_000, 10_000))
        assert sorted(set(truth)) == list(range(0, 210_000, 40_000))  # every 4th frame
        assert sorted(set(att)) == list(range(0, 210, 40))
    finally:
        c.close()
        kill(proc)
    bad = spawn("--truth-hz", "200")[0]  # above --rate-hz 100
    try:
        _, err = bad.communicate(timeout=10)
        assert bad.returncode == 2
        assert b"truth_hz" in err
    finally:
        kill(bad)
