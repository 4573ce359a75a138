"""Issue 4, test 8: garbage datagrams and NaN set-points are refused; the flight goes on."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from test_onboard_harness import Stack

from qball_common.link import mavlink

# the GUIDED set-point stream is timed on the wall clock (FS_SP_TMO_S): starved for a second,
# the autopilot loiters
# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

ALT_M = 0.8
M = mavlink


def _sp(x: float, y: float, z: float, mask: int = 0b110111111000,
        v: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> object:
    return M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, x, y, z, *v, 0, 0, 0, 0, 0)


def _garbage(rng: np.random.Generator, good: bytes) -> list[bytes]:
    out = [rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
           for _ in range(40)]
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    out += [bytes(bad_crc), good[: len(good) // 2], b"\xfd" * 20, b"\xfe\x09" + b"\x00" * 5,
            b"", good[:-3] + b"\x00\x00\x00", good * 3 + b"\xfd\x00"]
    return out


def test_garbage_and_nan_setpoints_refused_flight_unaffected(stack: Stack) -> None:
    client = stack.client
    assert client is not None
    stack.takeoff(ALT_M, settle_s=3.0)
    stack.stream_setpoint(0.0, 0.0, ALT_M)
    stack.spin_vt(1.0)
    rng = np.random.default_rng(4)
    good = _sp(0.0, 0.0, -ALT_M).pack(M.MAVLink(None, 255, 190))  # type: ignore[attr-defined]
    onboard_addr = stack.link.peer
    assert onboard_addr is not None
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0, w0 = stack.vt_s, time.monotonic()
    try:
        bad_sps = [_sp(math.nan, 0, -ALT_M), _sp(0, math.inf, -ALT_M), _sp(0, 0, math.nan),
                   _sp(100.0, 0, -ALT_M), _sp(0, 0, -50.0), _sp(0, 0, 0.5),  # fence / floor
                   _sp(0, 0, 0, mask=0b110111000111, v=(math.nan, 0, 0)),  # NaN velocity
                   _sp(0, 0, 0, mask=0b110111111111)]  # ignores everything
        for _round in range(5):
            for blob in _garbage(rng, good):
                raw.sendto(blob, onboard_addr)
                raw.sendto(blob, ("127.0.0.1", stack.sim_port))
            for msg in bad_sps:
                client.send(msg)
            client.pump(0.05)
        stack.spin_vt(3.0)
    finally:
        raw.close()
    assert stack.alive() == {"sim": True, "onboard": True}
    # Refused and announced; the mode and the hover are untouched.
    assert len(stack.texts_matching("setpoint refused")) >= 5
    assert stack.spin_until(lambda: stack.heartbeats[-1].wall_s > w0, wall_timeout_s=2.5)
    assert stack.mode() == "GUIDED"
    worst = max(math.dist((n, e, a), (0.0, 0.0, ALT_M))
                for _, n, e, a in stack.truth_between(t0, stack.vt_s))
    assert worst < 0.02, f"hover moved {worst:.3f} m under garbage"
    # Still obeys a good set-point afterwards.
    stack.stop_setpoints()
    stack.stream_setpoint(0.3, 0.0, ALT_M)
    assert stack.spin_until(lambda: math.dist(stack.position(), (0.3, 0.0, ALT_M)) < 0.05,
                            vt_timeout_s=10.0)
