"""A HEARTBEAT goes out at once when the armed state or the mode changes (not only at 1 Hz of
wall time): in lockstep a wall second is ~20 s of flight, and the log's armed flag (the PWM
metrics use it) would otherwise change up to that late."""

from __future__ import annotations

from loop import Loop, command

from qball_common.link import mavlink

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def _heartbeats(lp: Loop, n0: int) -> list[tuple[bool, int]]:
    return [(bool(m.base_mode & ARMED), m.custom_mode) for m in lp.out_msgs[n0:]
            if m.get_type() == "HEARTBEAT"]


def test_arm_and_mode_change_are_announced_in_the_same_tick() -> None:
    lp = Loop()
    lp.run(0.5)  # vehicle time = wall time here: the 1 Hz heartbeat came at t = 0 only
    n0 = len(lp.out_msgs)
    lp.run(0.3)
    assert _heartbeats(lp, n0) == []  # nothing changed, nothing due
    n0 = len(lp.out_msgs)
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    lp.run(0.01)  # one tick
    assert _heartbeats(lp, n0) == [(True, lp.ap.mode)]
    n0 = len(lp.out_msgs)
    lp.set_mode("LOITER")
    lp.run(0.01)
    hb = _heartbeats(lp, n0)
    assert len(hb) == 1 and hb[0][1] == lp.ap.mode
    n0 = len(lp.out_msgs)
    lp.run(0.2)
    assert _heartbeats(lp, n0) == []  # and then 1 Hz again


def test_a_tick_sends_its_heartbeat_before_its_telemetry() -> None:
    """The tick that disarms outputs the stop duty: its SERVO_OUTPUT_RAW must follow the
    disarmed HEARTBEAT so that a log read in order gives it to the disarmed state."""
    lp = Loop()
    lp.run(0.2)
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    both = 0
    for k in range(60):  # arm, then disarm at every phase of the 20 Hz telemetry
        if k % 6 == 5:
            armed = lp.ap.armed
            lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0 if armed else 1))
        n0 = len(lp.out_msgs)
        lp.run(0.01)
        kinds = [m.get_type() for m in lp.out_msgs[n0:]]
        if "HEARTBEAT" in kinds and "SERVO_OUTPUT_RAW" in kinds:
            both += 1
            assert kinds.index("HEARTBEAT") < kinds.index("SERVO_OUTPUT_RAW"), kinds
    assert both >= 2
