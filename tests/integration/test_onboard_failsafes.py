"""Issue 4, test 7: link failsafes on the wall clock, in fast lockstep (real processes).

Set-point stream stopped -> LOITER 1 s later; ground heartbeats stopped -> LAND 5 s later
although another sysid keeps sending heartbeats. The vehicle clock runs several times faster
than the wall clock meanwhile, so the timeouts are shown to be the network's (wall) and not
the vehicle's.

Never early (20 ms for the clocks' resolution), and late by at most SCHED_S: the wall time is
this test's receive time of the STATUSTEXT, so it carries the scheduling of three real
processes on a shared 2-core machine (a fresh-clone CI run saw 1.32 s for the 1 s timeout).
The threshold itself (fires strictly above the timeout, once) is tested exactly, with no
clock, in tests/unit/test_onboard_failsafe_rules.py.
"""

from __future__ import annotations

import time

import pytest
from test_onboard_harness import Stack, text_of

from qball_common.ids import MODES
from qball_common.link import mavlink

# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

ALT_M = 0.8
SCHED_S = 0.6  # the latest a failsafe text may reach this test after its timeout


def test_setpoint_loss_loiter_1_s_and_ground_loss_land_5_s_wall(stack: Stack) -> None:
    client = stack.client
    assert client is not None
    stack.takeoff(ALT_M, settle_s=2.0)
    stack.stream_setpoint(0.0, 0.0, ALT_M)  # 10 Hz wall
    end = time.monotonic() + 1.5
    stack.spin_until(lambda: time.monotonic() >= end, wall_timeout_s=3.0)
    assert not stack.texts_matching("failsafe")
    # 1. Stop the stream.
    stack.stop_setpoints()
    t_stop, vt_stop = stack.sp_sent_wall[-1], stack.vt_s
    assert stack.spin_until(lambda: bool(stack.texts_matching("setpoint stream lost")),
                            wall_timeout_s=3.0)
    fs = stack.texts_matching("setpoint stream lost")[0]
    assert 1.0 - 0.02 <= fs.wall_s - t_stop <= 1.0 + SCHED_S, fs.wall_s - t_stop
    assert fs.vt_s - vt_stop > 2.0  # fast lockstep: > 2 vehicle s in that 1 wall s
    # the mode's own text comes from the same tick, but may leave in the next ground datagram
    assert stack.spin_until(lambda: bool(stack.texts_matching("mode LOITER (failsafe)")),
                            wall_timeout_s=1.0), [text_of(r.msg) for r in stack.texts]
    assert stack.texts_matching("mode LOITER (failsafe)")[0].vt_s - fs.vt_s < 0.05
    # 2. Ground heartbeats stop; a foreign sysid's heartbeats (5 Hz) must not keep the link
    # (not a ground station's: any GCS heartbeat is an admitted station unless GCS_STRICT).
    client.remove_periodic("heartbeat")
    t_hb, vt_hb = stack.hb_sent_wall[-1], stack.vt_s
    foreign = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    client.add_periodic("foreign", 0.2, lambda: stack.link.send(foreign, as_sysid=200))
    assert stack.spin_until(lambda: bool(stack.texts_matching("ground link lost")),
                            wall_timeout_s=8.0)
    fs = stack.texts_matching("ground link lost")[0]
    assert 5.0 - 0.02 <= fs.wall_s - t_hb <= 5.0 + SCHED_S, fs.wall_s - t_hb
    assert fs.vt_s - vt_hb > 10.0
    assert not stack.texts_matching("mode LAND (failsafe)")[0].wall_s < t_hb + 4.98
    # ... and it lands and disarms (heartbeats back so the ground sees it).
    client.add_periodic("heartbeat", 1.0, client.send_heartbeat)
    assert stack.spin_until(lambda: bool(stack.texts_matching("disarmed (landed)")),
                            vt_timeout_s=15.0)
    stack.spin_until(lambda: stack.heartbeats[-1].wall_s > stack.texts[-1].wall_s,
                     wall_timeout_s=2.5)
    assert stack.heartbeats[-1].msg.custom_mode == MODES["LAND"]
    assert stack.position()[2] < 0.02
