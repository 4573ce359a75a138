"""What stock ground stations (MAVSDK, MAVProxy, QGC) need of the autopilot, in process
(issue 12 and /work/proto12/REPORT.md): ArduPilot identity, BRAKE as hold, any GCS admitted
unless GCS_STRICT, SYS_STATUS bits, integer params as INT32, AUTOPILOT_VERSION and
HOME_POSITION on request, a home line at item 0 not flown."""

from __future__ import annotations

import math

from loop import Loop, command, ground

from qball_common.ids import MODES
from qball_common.link import mavlink

R = mavlink


def _gcs_heartbeat(sysid: int, mav_type: int = R.MAV_TYPE_GCS) -> object:
    return ground(R.MAVLink_heartbeat_message(mav_type, R.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3),
                  sysid=sysid)


def _out(L: Loop, kind: str) -> list:
    return [m for m in L.out_msgs if m.get_type() == kind]


def test_heartbeat_says_ardupilot_with_arducopter_mode_numbers() -> None:
    L = Loop()
    L.run(0.1)
    hb = L.ap.telemetry.heartbeat()
    assert (hb.type, hb.autopilot) == (R.MAV_TYPE_QUADROTOR, R.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == MODES["STABILIZE"] == 0


def test_brake_holds_as_loiter() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(6.0)
    L.send(command(R.MAV_CMD_DO_SET_MODE, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 17))
    L.run(0.05)
    assert L.acks[-1].result == R.MAV_RESULT_ACCEPTED and L.ap.mode == MODES["LOITER"]
    L.send(command(R.MAV_CMD_DO_SET_MODE, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 42))
    L.run(0.05)
    assert L.acks[-1].result == R.MAV_RESULT_DENIED
    assert "mode 42 refused: unknown mode" in L.events


def _arm_from(sysid: int, params: dict[str, float] | None = None, hb_type: int = 6) -> Loop:
    L = Loop(params)
    L.run(0.5)
    L.send(_gcs_heartbeat(sysid, hb_type))
    L.send(ground(R.MAVLink_command_long_message(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                 1, 0, 0, 0, 0, 0, 0), sysid=sysid))
    L.run(0.05)
    return L


def test_any_ground_station_that_says_so_is_admitted_unless_strict() -> None:
    L = _arm_from(245)  # MAVSDK's default sysid
    assert L.acks[-1].result == R.MAV_RESULT_ACCEPTED and L.ap.armed
    L = _arm_from(245, hb_type=R.MAV_TYPE_QUADROTOR)  # not a ground station
    assert L.acks[-1].result == R.MAV_RESULT_DENIED and not L.ap.armed
    L = _arm_from(245, {"GCS_STRICT": 1})  # signed deployments: GCS_SYSID only
    assert L.acks[-1].result == R.MAV_RESULT_DENIED and not L.ap.armed
    # a refused mission upload is answered, not ignored
    L.send(ground(R.MAVLink_mission_count_message(1, 1, 2, 0), sysid=245))
    L.run(0.05)
    assert [a.type for a in _out(L, "MISSION_ACK")] == [R.MAV_MISSION_DENIED]


def test_sys_status_bits_and_prearm_is_what_arming_checks() -> None:
    L = Loop()
    st = L.ap.telemetry.sys_status()  # before any mocap frame: arming would be refused
    pre = R.MAV_SYS_STATUS_PREARM_CHECK
    assert st.onboard_control_sensors_present & pre and not st.onboard_control_sensors_health & pre
    L.run(0.5)
    st = L.ap.telemetry.sys_status()
    for bit in (R.MAV_SYS_STATUS_SENSOR_3D_GYRO, R.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                R.MAV_SYS_STATUS_SENSOR_3D_MAG, R.MAV_SYS_STATUS_GEOFENCE, pre):
        assert st.onboard_control_sensors_present & bit, bit
        assert st.onboard_control_sensors_enabled & bit, bit
        assert st.onboard_control_sensors_health & bit, bit
    assert L.ap.modes.arm_check()[1] is None


def test_integer_params_are_int32_with_the_plain_value() -> None:
    L = Loop()
    L.run(0.1)
    L.send(ground(R.MAVLink_param_request_read_message(1, 1, b"GCS_SYSID", -1)))
    L.send(ground(R.MAVLink_param_request_read_message(1, 1, b"FENCE_XY_M", -1)))
    L.run(0.02)
    got = {m.param_id: (m.param_type, m.param_value) for m in _out(L, "PARAM_VALUE")}
    assert got["GCS_SYSID"] == (R.MAV_PARAM_TYPE_INT32, 255.0)
    assert got["FENCE_XY_M"] == (R.MAV_PARAM_TYPE_REAL32, 5.0)


def test_autopilot_version_and_home_position_on_request() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    mark = len(L.out_msgs)  # HOME_POSITION also streams (0.2 Hz) and goes out at arming
    for cmd, p1 in ((R.MAV_CMD_REQUEST_MESSAGE, 148), (R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1),
                    (R.MAV_CMD_REQUEST_MESSAGE, 242), (R.MAV_CMD_GET_HOME_POSITION, 0)):
        L.send(command(cmd, p1))
        L.run(0.02)
        assert L.acks[-1].result == R.MAV_RESULT_ACCEPTED, cmd
    versions = _out(L, "AUTOPILOT_VERSION")
    assert len(versions) == 2
    assert versions[0].capabilities & R.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    homes = [m for m in L.out_msgs[mark:] if m.get_type() == "HOME_POSITION"]
    assert len(homes) == 2
    assert (homes[0].x, homes[0].y) == (L.ap.home[0], L.ap.home[1])


def test_a_home_line_at_item_0_is_kept_but_not_flown() -> None:
    L = Loop()
    L.run(0.5)
    items = [  # as MAVProxy's `wp load` of a QGC WPL file sends them
        (0, R.MAV_FRAME_GLOBAL, R.MAV_CMD_NAV_WAYPOINT, 47.3977, 8.5456, 488.0),
        (1, R.MAV_FRAME_LOCAL_NED, R.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, -0.8),
        (2, R.MAV_FRAME_LOCAL_NED, R.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, -0.8),
    ]
    L.send(ground(R.MAVLink_mission_count_message(1, 1, len(items), 0)))
    for seq, frame, cmd, x, y, z in items:
        scale = 1e7 if frame == R.MAV_FRAME_GLOBAL else 1e4
        L.send(ground(R.MAVLink_mission_item_int_message(
            1, 1, seq, frame, cmd, int(seq == 0), 1, 0, 0.5, 0, math.nan,
            int(round(x * scale)), int(round(y * scale)), z)))
    L.run(0.05)
    assert [a.type for a in _out(L, "MISSION_ACK")] == [R.MAV_MISSION_ACCEPTED]
    assert L.ap.missions.items[0].home_placeholder and len(L.ap.missions.items) == 3
    L.send(command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    L.set_mode("AUTO")
    L.run(15.0)
    assert abs(L.sim.truth.pos_ned_m[0] - 1.0) < 0.1  # flew items 1 and 2 (not to 47 deg N)
    assert "mission complete" in L.events
