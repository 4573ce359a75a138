"""Crash handling in process: a motor fault that drops the vehicle ends disarmed on the floor
with a STATUSTEXT, and clearing the fault does not make it take off by itself (issue 12)."""

from __future__ import annotations

from loop import Loop

from qball_common.ids import MODES


def _hover() -> Loop:
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(7.0)
    assert abs(L.sim.truth.alt_m - 0.8) < 0.05
    return L


def test_a_fall_is_detected_disarmed_and_a_cleared_fault_does_not_take_off() -> None:
    L = _hover()
    L.sim.set_motor_effectiveness(1, 0.0)  # one motor dead: the vehicle falls
    floor_t = None
    for _ in range(500):  # 5 s
        L.run(0.01)
        if floor_t is None and L.sim.truth.alt_m < 0.15:
            floor_t = L.sim.t_s
        if not L.ap.armed:
            break
    assert floor_t is not None, "the vehicle did not fall"
    texts = [e for e in L.events if e.startswith("crash detected:")]
    assert len(texts) == 1 and texts[0].endswith(", disarmed"), L.events[-5:]
    assert not L.ap.armed and not L.ap.flying and L.ap.mode == MODES["STABILIZE"]
    # detected within CRASH_TMO_S (0.5 s) of reaching the floor, plus a bounce
    assert L.sim.t_s - floor_t < 1.5
    L.sim.set_motor_effectiveness(1, 1.0)  # `gcs fault clear`
    L.run(5.0)
    assert not L.ap.armed and L.sim.truth.alt_m < 0.05  # stays on the floor


def test_a_normal_take_off_and_landing_is_no_crash() -> None:
    L = _hover()
    L.set_mode("LAND")
    L.run(8.0)
    assert not L.ap.armed and any(e.startswith("landed") for e in L.events)
    assert not any("crash" in e for e in L.events)


def test_a_second_take_off_that_cannot_leave_the_floor_is_no_crash() -> None:
    # The crash watch starts again with every flight: "airborne" from the first flight must not
    # turn a second take-off that stays on the floor (motors too weak) into a crash.
    L = _hover()
    L.set_mode("LAND")
    L.run(8.0)
    assert not L.ap.armed
    for m in range(4):
        L.sim.set_motor_effectiveness(m + 1, 0.4)  # 40 %: less thrust than the weight
    L.arm_and_takeoff(0.8)
    L.run(4.0)
    assert L.sim.truth.alt_m < 0.05 and L.ap.armed  # still trying, on the floor
    assert not any("crash" in e for e in L.events), L.events[-5:]
