"""The global frame in process (issue 12): the ORIGIN_* parameters turn the local NED estimate
into GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD, GPS_GLOBAL_ORIGIN and HOME_POSITION; stream
rates follow SET_MESSAGE_INTERVAL (refusals with the reason); global-frame missions,
DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT and DO_SET_HOME convert through the origin;
DO_CHANGE_SPEED paces the legs; RTL lands at home; EXTENDED_SYS_STATE names the landed state.
Expected positions come from ``qball_common.geo`` (itself tested against an exact ellipsoid)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from loop import Loop, command, ground

from qball_common.geo import GeoOrigin, geodetic_from_ned, ned_from_geodetic
from qball_common.ids import MODES
from qball_common.link import mavlink

R = mavlink
LAB = GeoOrigin(45.4973, -73.579, 50.0)


def _out(L: Loop, kind: str, since: int = 0) -> list:
    return [m for m in L.out_msgs[since:] if m.get_type() == kind]


def _ll(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = geodetic_from_ned(LAB, n, e, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


def _command_int(cmd: int, frame: int, p: tuple[float, float, float, float], x: int, y: int,
                 z: float) -> object:
    return ground(R.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p, x, y, z))


def test_global_telemetry_is_the_estimate_through_the_origin() -> None:
    L = Loop()
    L.run(2.0)
    mark = len(L.out_msgs)
    L.run(2.0)
    gpi = _out(L, "GLOBAL_POSITION_INT", mark)
    assert 19 <= len(gpi) <= 21  # 10 Hz of vehicle time by default
    est = L.ap.estimator.estimate()
    n, e, d = ned_from_geodetic(LAB, gpi[-1].lat / 1e7, gpi[-1].lon / 1e7, gpi[-1].alt / 1000)
    assert math.dist((n, e, d), est.pos_ned_m.tolist()) < 0.02  # int 1e7 deg: ~1 cm
    assert abs(gpi[-1].relative_alt) <= 20 and abs(gpi[-1].alt - 50_000) <= 20  # mm
    raw = _out(L, "GPS_RAW_INT", mark)
    assert 3 <= len(raw) <= 5 and raw[-1].fix_type == R.GPS_FIX_TYPE_3D_FIX
    assert abs(raw[-1].lat - gpi[-1].lat) < 5 and abs(raw[-1].lon - gpi[-1].lon) < 5
    origin = _out(L, "GPS_GLOBAL_ORIGIN", mark)[-1]
    assert (origin.latitude, origin.longitude, origin.altitude) == (454973000, -735790000, 50000)
    hud = _out(L, "VFR_HUD", mark)
    assert 7 <= len(hud) <= 9 and abs(hud[-1].alt - 50.0) < 0.02 and hud[-1].throttle == 0
    st = L.ap.telemetry.sys_status()
    gps = R.MAV_SYS_STATUS_SENSOR_GPS
    assert st.onboard_control_sensors_present & gps and st.onboard_control_sensors_health & gps
    assert _out(L, "EXTENDED_SYS_STATE", mark)[-1].landed_state == R.MAV_LANDED_STATE_ON_GROUND


def test_landed_state_follows_takeoff_flight_and_landing_and_home_goes_out_at_arming() -> None:
    L = Loop()
    L.run(2.0)
    mark = len(L.out_msgs)
    L.arm_and_takeoff(0.8)
    homes = _out(L, "HOME_POSITION", mark)
    assert homes, "HOME_POSITION at arming"
    h = homes[-1]
    n, e, _ = ned_from_geodetic(LAB, h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1000)
    assert math.hypot(n - L.ap.home[0], e - L.ap.home[1]) < 0.02 and h.altitude == 50_000
    L.run(1.0)
    assert L.ap.telemetry.landed_state() == R.MAV_LANDED_STATE_TAKEOFF
    L.run(7.0)
    assert L.ap.telemetry.landed_state() == R.MAV_LANDED_STATE_IN_AIR
    L.send(command(R.MAV_CMD_NAV_LAND))
    L.run(0.5)
    assert L.ap.telemetry.landed_state() == R.MAV_LANDED_STATE_LANDING
    L.run(6.0)
    assert not L.ap.armed and L.ap.telemetry.landed_state() == R.MAV_LANDED_STATE_ON_GROUND


def test_message_intervals_are_honoured_or_refused_with_the_reason() -> None:
    L = Loop()
    L.run(0.5)
    gpi_id = R.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    L.send(command(R.MAV_CMD_SET_MESSAGE_INTERVAL, gpi_id, 250_000))  # 4 Hz
    L.send(command(R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, -1))
    L.run(0.02)
    assert [a.result for a in L.acks[-2:]] == [R.MAV_RESULT_ACCEPTED] * 2
    mark = len(L.out_msgs)
    L.run(3.0)
    assert 11 <= len(_out(L, "GLOBAL_POSITION_INT", mark)) <= 13
    assert not _out(L, "EXTENDED_SYS_STATE", mark)
    L.send(command(R.MAV_CMD_GET_MESSAGE_INTERVAL, gpi_id))
    L.send(command(R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5))
    L.send(command(R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAVLINK_MSG_ID_RAW_IMU, 1e5))
    L.send(command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
    L.send(command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_RAW_IMU))
    mark = len(L.out_msgs)
    L.run(0.02)
    assert [a.result for a in L.acks[-5:]] == [
        R.MAV_RESULT_ACCEPTED, R.MAV_RESULT_DENIED, R.MAV_RESULT_UNSUPPORTED,
        R.MAV_RESULT_ACCEPTED, R.MAV_RESULT_UNSUPPORTED]
    assert _out(L, "MESSAGE_INTERVAL", mark)[0].interval_us == 250_000
    assert _out(L, "GPS_GLOBAL_ORIGIN", mark)
    assert "message interval 32 refused: sent at TELEM_RATE_HZ (a parameter)" in L.events
    assert "message interval 27 refused: not a message this autopilot streams" in L.events
    assert any(t.startswith("message 27 refused: not one this autopilot sends") for t in L.events)
    L.send(command(R.MAV_CMD_SET_MESSAGE_INTERVAL, gpi_id, 0))  # back to the default
    L.run(0.02)
    assert L.ap.telemetry.rates.interval_us(gpi_id) == 100_000


def _upload(L: Loop, items: list[tuple[Any, ...]]) -> list:
    """(frame, command, p1, p2, p3, p4, x, y, z) as MISSION_ITEM_INT (x/y already on the wire
    scale); the MISSION_ACKs."""
    mark = len(L.out_msgs)
    L.send(ground(R.MAVLink_mission_count_message(1, 1, len(items), 0)))
    for seq, (frame, cmd, p1, p2, p3, p4, x, y, z) in enumerate(items):
        L.send(ground(R.MAVLink_mission_item_int_message(
            1, 1, seq, frame, cmd, int(seq == 0), 1, p1, p2, p3, p4, int(x), int(y), z)))
    L.run(0.05)
    return _out(L, "MISSION_ACK", mark)


def test_a_mavsdk_style_global_mission_with_speed_and_delay_flies_paced_and_completes() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    rel, msn = R.MAV_FRAME_GLOBAL_RELATIVE_ALT, R.MAV_FRAME_MISSION
    wp, spd, dly = R.MAV_CMD_NAV_WAYPOINT, R.MAV_CMD_DO_CHANGE_SPEED, R.MAV_CMD_NAV_DELAY
    nan = math.nan
    corners = [(0.0, 0.0), (1.5, 0.0), (1.5, 1.0)]
    items: list[tuple[Any, ...]] = []
    for i, (n, e) in enumerate(corners):  # what MAVSDK 4.1 sent (REPORT.md): wp, speed, delay
        items.append((rel, wp, 0.0, 0.1, 0.0, nan, *_ll(n, e), 0.8))
        items.append((msn, spd, 1.0, 0.4, -1.0, 0.0, 0, 0, nan))
        if i == 1:
            items.append((msn, dly, 1.0, -1.0, -1.0, -1.0, 0, 0, nan))
    assert [a.type for a in _upload(L, items)] == [R.MAV_MISSION_ACCEPTED]
    north = [it.north_m for it in L.ap.missions.items if it.command == wp]
    assert np.allclose(north, [0.0, 1.5, 1.5], atol=0.01)  # converted through the origin
    L.set_mode("AUTO")
    t0 = len(L.log)
    L.run(16.0)
    assert "mission complete" in L.events
    t, pos, _, _ = L.arrays()
    t, pos = t[t0:], pos[t0:]
    speed = np.hypot(np.diff(pos[:, 0]), np.diff(pos[:, 1])) / np.diff(t)
    # the legs are flown at the commanded 0.4 m/s (MPC alone: 0.69 m/s peak on this 1.5 m leg)
    smooth = np.convolve(speed, np.ones(25) / 25, mode="valid")
    assert 0.3 < smooth.max() < 0.5, smooth.max()
    cur = _out(L, "MISSION_CURRENT")[-1]
    assert (cur.total, cur.mission_state) == (len(items), R.MISSION_STATE_COMPLETE)
    reached = [m.seq for m in _out(L, "MISSION_ITEM_REACHED")]
    assert reached[-1] == len(items) - 1 and reached == sorted(reached)
    assert abs(L.sim.truth.pos_ned_m[0] - 1.5) < 0.05 and abs(L.sim.truth.pos_ned_m[1] - 1.0) < 0.05


def test_global_items_that_cannot_be_flown_are_refused_with_the_reason() -> None:
    L = Loop()
    L.run(0.5)
    acks = _upload(L, [(R.MAV_FRAME_MISSION, R.MAV_CMD_DO_CHANGE_SPEED, 1, 5.0, -1, 0, 0, 0,
                        math.nan)])
    assert [a.type for a in acks] == [R.MAV_MISSION_DENIED]
    assert "mission refused: item 0 speed 5 m/s > MIS_SPEED_MAX_MS 2" in L.events
    acks = _upload(L, [(R.MAV_FRAME_GLOBAL_TERRAIN_ALT, R.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0,
                        *_ll(1.0, 0.0), 1.0)])
    assert [a.type for a in acks] == [R.MAV_MISSION_UNSUPPORTED_FRAME]
    assert "mission refused: item 0 frame 10 not supported" in L.events
    acks = _upload(L, [(R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, R.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0,
                        *_ll(20.0, 0.0), 1.0)])  # 20 m north: outside the 5 m fence
    assert [a.type for a in acks] == [R.MAV_MISSION_DENIED]
    assert any(t.startswith("mission refused: item 0 20.0 m from home") for t in L.events)


def test_reposition_goes_in_guided_and_is_refused_with_the_reason_otherwise() -> None:
    L = Loop()
    L.run(0.5)
    rep = R.MAV_CMD_DO_REPOSITION
    x, y = _ll(1.0, 0.5)
    L.send(_command_int(rep, R.MAV_FRAME_GLOBAL_INT, (-1, 1, 0, math.nan), x, y, 51.0))
    L.run(0.02)
    assert L.acks[-1].result == R.MAV_RESULT_TEMPORARILY_REJECTED
    assert "reposition refused: take off first" in L.events
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    L.set_mode("LOITER")
    L.send(_command_int(rep, R.MAV_FRAME_GLOBAL_INT, (-1, 0, 0, math.nan), x, y, 51.0))
    L.run(0.02)
    assert L.acks[-1].result == R.MAV_RESULT_DENIED
    assert "reposition refused: LOITER, needs GUIDED (or p2 bit 0)" in L.events
    far_x, far_y = _ll(9.0, 0.0)
    L.send(_command_int(rep, R.MAV_FRAME_GLOBAL_INT, (-1, 1, 0, math.nan), far_x, far_y, 51.0))
    L.run(0.02)
    assert L.acks[-1].result == R.MAV_RESULT_DENIED
    assert any(t.startswith("reposition refused: outside fence (9.0 m from home")
               for t in L.events)
    # MAVSDK's goto_location: GLOBAL (AMSL), p2 bit 0 switches to GUIDED
    L.send(_command_int(rep, R.MAV_FRAME_GLOBAL, (-1, 1, 0, math.nan), x, y, 51.0))
    L.run(0.02)
    assert L.acks[-1].result == R.MAV_RESULT_ACCEPTED and L.ap.mode == MODES["GUIDED"]
    L.run(8.0)
    assert math.dist(L.sim.truth.pos_ned_m, (1.0, 0.5, -1.0)) < 0.05
    # relative altitude, at 0.3 m/s (p1): the target travels and stops on the goal
    x2, y2 = _ll(0.0, 0.5)
    L.send(_command_int(rep, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (0.3, 0, 0, math.nan), x2, y2,
                        1.2))
    L.run(1.0)
    assert L.ap.target.vel_ned_m_s[0] < -0.25  # moving south at the set speed
    L.run(9.0)
    assert math.dist(L.sim.truth.pos_ned_m, (0.0, 0.5, -1.2)) < 0.05
    assert L.ap.target.vel_ned_m_s == (0.0, 0.0, 0.0) and L.ap.target.north_m == 0.0


def test_global_int_setpoints_fly_in_guided() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    lat, lon = _ll(0.0, -1.0)
    mask = 0b0000_1111_1111_1000  # position only (MAVSDK's set_position_global: + yaw)
    for _ in range(80):  # 20 Hz for 4 s
        L.send(ground(R.MAVLink_set_position_target_global_int_message(
            0, 1, 1, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, lat, lon, 1.0,
            0, 0, 0, 0, 0, 0, 0, 0)))
        L.run(0.05)
    L.run(4.0)
    assert math.dist(L.sim.truth.pos_ned_m, (0.0, -1.0, -1.0)) < 0.05


def test_set_home_moves_rtl_which_lands_there() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    x, y = _ll(1.0, 1.0)
    mark = len(L.out_msgs)
    L.send(_command_int(R.MAV_CMD_DO_SET_HOME, R.MAV_FRAME_GLOBAL_INT, (0, 0, 0, 0), x, y, 50.0))
    L.run(0.05)
    assert L.acks[-1].result == R.MAV_RESULT_ACCEPTED
    assert np.allclose(L.ap.home, (1.0, 1.0), atol=0.01)
    home = _out(L, "HOME_POSITION", mark)[-1]  # sent at once when home moves
    assert (home.latitude, home.longitude) == (x, y)
    far = _ll(-9.0, 0.0)
    L.send(_command_int(R.MAV_CMD_DO_SET_HOME, R.MAV_FRAME_GLOBAL_INT, (0, 0, 0, 0), *far, 50.0))
    L.run(0.02)
    assert L.acks[-1].result == R.MAV_RESULT_DENIED
    assert any(t.startswith("home refused: vehicle outside its fence") for t in L.events)
    L.set_mode("RTL")
    L.run(15.0)
    assert "RTL: over home, landing" in L.events and not L.ap.armed
    assert math.hypot(L.sim.truth.pos_ned_m[0] - 1.0, L.sim.truth.pos_ned_m[1] - 1.0) < 0.05
    assert -L.sim.truth.pos_ned_m[2] < 0.02
