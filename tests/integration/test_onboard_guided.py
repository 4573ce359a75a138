"""Issue 4, test 2: GUIDED set-points around a 1 m square (real processes, lockstep)."""

from __future__ import annotations

import math

import pytest
from test_onboard_harness import Stack

# the GUIDED set-point stream is timed on the wall clock (FS_SP_TMO_S): starved for a second,
# the autopilot loiters
# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

ALT_M = 0.8
# The thesis's square (Fig. 4.7): 1 m side, 10 s per corner.
CORNERS = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
CORNER_S = 10.0
TOL_M = 0.05


def test_guided_square_each_corner_within_5_cm_within_10_s(stack: Stack) -> None:
    stack.takeoff(ALT_M, settle_s=3.0)
    reach_s = []
    for n, e in CORNERS:
        first = len(stack.sp_sent)
        stack.stream_setpoint(n, e, ALT_M)  # 10 Hz wall: above the 2 Hz minimum
        # The corner's 10 s count from the set-point the autopilot applies: the first corner's
        # stream starts with its second set-point (the 2 Hz rule), 0.1 s of wall time that is
        # 2-5 s of vehicle time in lockstep; the later corners continue the stream.
        t0 = stack.wait_setpoint_applied(first)
        stack.spin_vt(t0 + CORNER_S - stack.vt_s)
        stack.stop_setpoints()
        inside = [t for t, tn, te, ta in stack.truth_between(t0, t0 + CORNER_S)
                  if math.dist((tn, te, ta), (n, e, ALT_M)) < TOL_M]
        assert inside, f"corner ({n}, {e}) not reached within {CORNER_S} s: at {stack.position()}"
        reach_s.append(inside[0] - t0)
        # Once there, it stays: the last 2 s of the corner inside the 5 cm ball.
        last = stack.truth_between(t0 + CORNER_S - 2.0, t0 + CORNER_S)
        worst = max(math.dist((tn, te, ta), (n, e, ALT_M)) for _, tn, te, ta in last)
        assert worst < TOL_M, f"corner ({n}, {e}): {worst:.3f} m off in the last 2 s"
    assert max(reach_s) < CORNER_S, reach_s
    assert stack.mode() == "GUIDED"
