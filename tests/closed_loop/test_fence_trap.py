"""The issue's fence trap, in process: out-of-fence targets refused with the reason, and a breach
that leaves LAND, RTL and GUIDED usable (it used to re-trigger LOITER on every tick)."""

from __future__ import annotations

from loop import Loop, command, ground

from qball_common.ids import MODES
from qball_common.link import mavlink

LOCAL = mavlink.MAV_FRAME_LOCAL_NED


def _hover(params: dict[str, float] | None = None) -> Loop:
    L = Loop(params)
    L.arm_and_takeoff(0.8)
    L.run(6.0)
    return L


def _item(seq: int, cmd: int, n: float, e: float, alt: float) -> object:
    return ground(mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, LOCAL, cmd, 0, 1, 0, 0, 0, 0, int(n * 1e4), int(e * 1e4), -alt))


def test_a_waypoint_20_m_away_with_a_5_m_fence_is_refused_with_the_reason() -> None:
    L = Loop()
    L.run(0.5)
    L.send(ground(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)))
    L.send(_item(0, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0.8))
    L.send(_item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 20.0, 0.0, 0.8))
    L.run(0.05)
    acks = [m for m in L.out_msgs if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [mavlink.MAV_MISSION_DENIED]
    assert "mission refused: item 1 20.0 m from home > FENCE_XY_M 5" in L.events
    assert L.ap.missions.items == []  # nothing of it kept


def test_a_guided_setpoint_20_m_away_is_refused_with_the_reason() -> None:
    L = _hover()
    for _ in range(5):  # a 10 Hz stream
        L.send(ground(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, LOCAL, 0b110111111000, 20.0, 0.0, -0.8, 0, 0, 0, 0, 0, 0, 0, 0)))
        L.run(0.1)
    assert "setpoint refused: outside fence (20.0 m from home > FENCE_XY_M 5)" in L.events
    assert abs(L.ap.target.north_m - L.ap.home[0]) < 0.05


def _breach(L: Loop) -> None:
    L.ap.target.north_m = 0.9
    L.run(5.0)
    L.ap.params.set("FENCE_XY_M", 0.8)  # the fence shrinks under the vehicle: a breach
    L.run(0.05)
    assert L.ap.mode == MODES["LOITER"] and "failsafe: geofence -> LOITER" in L.events


def test_after_a_breach_land_is_obeyed_and_lands() -> None:
    L = _hover({"FENCE_XY_M": 2.0})
    _breach(L)
    L.send(command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), 0, 0, 0))
    L.run(0.05)
    assert L.acks[-1].result == mavlink.MAV_RESULT_ACCEPTED and L.ap.mode == MODES["LAND"]
    modes = []
    for _ in range(80):  # 8 s: 0.8 m at LAND_RATE_MS, then disarmed
        L.run(0.1)
        modes.append(L.ap.mode)
    assert set(modes) == {MODES["LAND"]}  # never switched back to LOITER
    assert not L.ap.armed and L.sim.truth.alt_m < 0.03
    assert sum("failsafe: geofence" in e for e in L.events) <= 2


def test_after_a_breach_rtl_goes_home_and_guided_holds_inside() -> None:
    L = _hover({"FENCE_XY_M": 2.0})
    _breach(L)
    L.set_mode("GUIDED")  # "hold here" would hold outside: pulled inside the fence instead
    L.run(3.0)
    assert L.ap.mode == MODES["GUIDED"]
    assert L.ap.target.north_m - L.ap.home[0] <= 0.8 - 1.5 * 0.8 / 3 + 1e-9  # margin: fence/3
    L.set_mode("RTL")
    L.run(8.0)
    assert L.ap.mode == MODES["RTL"]
    assert abs(L.sim.truth.pos_ned_m[0] - L.ap.home[0]) < 0.05


def test_a_breach_while_landing_keeps_land_and_says_so() -> None:
    L = _hover({"FENCE_XY_M": 2.0})
    L.ap.target.north_m = 0.9
    L.run(5.0)
    L.set_mode("LAND")
    L.run(0.05)
    L.ap.params.set("FENCE_XY_M", 0.8)  # the fence shrinks under the landing vehicle
    L.run(0.05)
    assert "failsafe: geofence, keeping LAND" in L.events
    assert "failsafe: geofence -> LOITER" not in L.events
    assert L.ap.mode == MODES["LAND"]
    L.run(8.0)
    assert not L.ap.armed and L.sim.truth.alt_m < 0.03


def test_a_breach_of_the_ceiling_holds_below_the_inset_ceiling() -> None:
    L = _hover({"FENCE_ALT_M": 3.0})
    L.ap.params.set("FENCE_ALT_M", 0.7)  # the ceiling drops under the 0.8 m hover
    L.run(0.05)
    assert L.ap.mode == MODES["LOITER"] and "failsafe: geofence -> LOITER" in L.events
    p = L.ap.params
    inset = 1.5 * min(p["FENCE_MARGIN_M"], p["FENCE_XY_M"] / 3, 0.7 / 3)
    assert L.ap.target.alt_m <= 0.7 - inset + 1e-9
    L.run(5.0)
    assert L.sim.truth.alt_m < 0.7 - inset + 0.05


def test_sys_status_reports_the_fence_healthy_until_a_breach() -> None:
    L = _hover({"FENCE_XY_M": 2.0})
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    st = L.ap.telemetry.sys_status()
    # present + enabled + healthy: MAVProxy says "fence breach" when healthy is missing
    assert st.onboard_control_sensors_present & fence and st.onboard_control_sensors_enabled & fence
    assert st.onboard_control_sensors_health & fence
    _breach(L)
    assert not L.ap.telemetry.sys_status().onboard_control_sensors_health & fence
    L.ap.params.set("FENCE_ENABLE", 0)
    assert not L.ap.telemetry.sys_status().onboard_control_sensors_enabled & fence
