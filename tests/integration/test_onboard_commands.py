"""Issue 4, test 5: every command gets exactly one final COMMAND_ACK with the right result."""

from __future__ import annotations

import math
import time

import pytest
from test_onboard_harness import ARMED, Stack

from qball_common.ids import MODES
from qball_common.link import mavlink as M

CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
A, DENIED, UNSUP, TEMP = (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED,
                          M.MAV_RESULT_TEMPORARILY_REJECTED)
MOTOR, OFF, OK = M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_OK
# each ACK must come within 0.3 s of wall time: run apart (tools/run_tests.py); beside the
# parallel lockstep session a behind ground read one after its window once
# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]


def one_ack(stack: Stack, cmd: int, *params: float, window_s: float = 0.3, **kw: object) -> int:
    """Send once; exactly one ACK for it may come within ``window_s`` wall; its result."""
    since = stack.send_command(cmd, *params, **kw)  # type: ignore[arg-type]
    end = time.monotonic() + window_s
    stack.spin_until(lambda: time.monotonic() >= end, wall_timeout_s=window_s + 1)
    acks = stack.acks_for(cmd, since)
    recent = [(r.msg.command, r.msg.result) for r in stack.acks[-5:]]
    assert len(acks) == 1, f"command {cmd}: {len(acks)} ACKs (recent: {recent})"
    ack = acks[0].msg
    assert (ack.target_system, ack.target_component) == (kw.get("as_sysid") or 255, 190)
    return int(ack.result)


def test_each_command_one_final_ack_with_true_result(stack: Stack) -> None:
    # On the floor, disarmed.
    assert one_ack(stack, 31999) == UNSUP  # unknown command (a user-range id)
    assert one_ack(stack, 31999, command_int=True) == UNSUP  # COMMAND_INT path too
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.8) == TEMP  # disarmed
    assert one_ack(stack, M.MAV_CMD_NAV_LAND) == TEMP
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, CUSTOM, MODES["AUTO"]) == DENIED  # no mission
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, 0, MODES["GUIDED"]) == UNSUP  # not custom
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, CUSTOM, 42) == DENIED  # no such mode
    assert one_ack(stack, M.MAV_CMD_INJECT_FAILURE, MOTOR, OFF, 1) == DENIED  # not enabled
    assert one_ack(stack, M.MAV_CMD_DO_SET_SERVO, 3, 1500) == DENIED  # not the payload channel
    assert one_ack(stack, M.MAV_CMD_DO_SET_SERVO, 5, math.nan) == DENIED
    assert one_ack(stack, M.MAV_CMD_DO_SET_SERVO, 5, 2000) == A  # payload servo, hold
    assert one_ack(stack, M.MAV_CMD_DO_GRIPPER, 1, 0.5) == DENIED  # p2 must be 0 or 1
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 2) == DENIED  # p1 neither 0 nor 1
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A  # disarm when disarmed
    # A command from a sysid that is not the ground's: refused, counted, not executed.
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, as_sysid=42) == DENIED
    assert not stack.texts_matching("armed")
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1) == A  # retry
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, math.nan) == DENIED
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 50.0) == DENIED  # fence
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.6) == A
    # A retry of the same take-off is the same answer, not a second take-off.
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.6,
                   confirmation=1) == A
    assert len(stack.texts_matching("takeoff to 0.60")) == 1
    stack.spin_vt(1.0)
    assert one_ack(stack, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 1.0) == TEMP  # flying
    assert one_ack(stack, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == DENIED  # in flight
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, CUSTOM, MODES["STABILIZE"]) == DENIED  # flying
    # INJECT_FAILURE: enabled and armed -> accepted and forwarded to the emulator.
    assert stack.client is not None
    stack.client.param_set("SYS_FAILURE_EN", 1)
    assert one_ack(stack, M.MAV_CMD_INJECT_FAILURE, MOTOR, 99, 1) == UNSUP  # unknown type
    assert one_ack(stack, M.MAV_CMD_INJECT_FAILURE, MOTOR, OK, 7) == UNSUP  # no motor 7
    assert one_ack(stack, M.MAV_CMD_INJECT_FAILURE, MOTOR, OK, 2) == A
    assert stack.spin_until(lambda: bool(stack.texts_matching("SIM: motor 2 on")), vt_timeout_s=2.0)
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, CUSTOM, MODES["LOITER"]) == A
    assert one_ack(stack, M.MAV_CMD_DO_SET_MODE, CUSTOM, MODES["LOITER"], confirmation=1) == A
    assert len(stack.texts_matching("mode LOITER")) == 1  # the retry changed nothing
    assert one_ack(stack, M.MAV_CMD_NAV_LAND) == A
    assert stack.spin_until(lambda: bool(stack.texts_matching("disarmed (landed)")),
                            vt_timeout_s=15.0)
    stack.spin_until(lambda: not stack.heartbeats[-1].msg.base_mode & ARMED, wall_timeout_s=2.5)
    assert stack.heartbeats[-1].msg.custom_mode == MODES["LAND"]
    assert not stack.heartbeats[-1].msg.base_mode & ARMED
