"""Telemetry out (an edge module: it builds pymavlink messages): HEARTBEAT and SYS_STATUS,
SERVO_OUTPUT_RAW and TICK_US at TELEM_CTL_HZ, the rest at TELEM_RATE_HZ (LOCAL_POSITION_NED,
ATTITUDE, ATTITUDE_QUATERNION, POSITION_TARGET_LOCAL_NED, the NAMED_VALUE_FLOAT counters, the
DEBUG_FLOAT_ARRAY horizons), the streams whose rates SET_MESSAGE_INTERVAL sets (``StreamRates``:
the global frame's GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD, GPS_GLOBAL_ORIGIN, HOME_POSITION,
and EXTENDED_SYS_STATE, BATTERY_STATUS, MISSION_CURRENT), the mission's progress, STATUSTEXT
events, and the actuator message to the emulator. It reads the rooms and decides nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from onboard.control.types import AXES
from onboard.control_stack import ControlStack
from onboard.estimator import Estimate
from onboard.failsafes import FailsafeMonitor, VehicleLinkWatch
from onboard.mission import MissionProtocol
from onboard.mission_exec import MissionExec
from onboard.params import ParamStore, geo_origin
from onboard.state import Events, FlightState, Now, Result
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, US_PER_DUTY
from qball_common.frames import quat_from_euler
from qball_common.geo import geodetic_from_ned
from qball_common.ids import HIL_FLAG_LOCKSTEP, HIL_MODE_ARMED, MODES
from qball_common.link import mavlink
from qball_common.mavraw import OutMessage
from qball_common.statustext import statustext_chunks

BATTERY_PERIOD_S = 0.5  # BATTERY_STATUS to the ground at 2 Hz of vehicle time
SLOW_PERIOD_S = 0.2  # horizons and MISSION_CURRENT at 5 Hz of vehicle time
MIN_STREAM_PERIOD_S = 0.01  # SET_MESSAGE_INTERVAL: at most 100 Hz (the default tick rate)
M = mavlink
# The per-tick telemetry's classes (sent as OutMessage: packed from their arguments)
_SERVO_OUTPUT_RAW = M.MAVLink_servo_output_raw_message
_NAMED_FLOAT = M.MAVLink_named_value_float_message
_LOCAL_POSITION_NED = M.MAVLink_local_position_ned_message
_ATTITUDE = M.MAVLink_attitude_message
_ATTITUDE_QUATERNION = M.MAVLink_attitude_quaternion_message
_POSITION_TARGET_LOCAL_NED = M.MAVLink_position_target_local_ned_message
_DEBUG_FLOAT_ARRAY = M.MAVLink_debug_float_array_message
_U_NAMES = tuple(f"U_{axis[:3].upper()}".encode() for axis in AXES)  # U_NOR, U_EAS, U_ALT
_HZN_NAMES = tuple(f"HZN_{c}".encode() for c in "NEA"[:len(AXES)])
# The streams SET_MESSAGE_INTERVAL may change, with their default periods (s, vehicle time).
STREAM_PERIODS_S: dict[int, float] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    M.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 5.0,  # and at once when home moves
    M.MAVLINK_MSG_ID_BATTERY_STATUS: BATTERY_PERIOD_S,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: SLOW_PERIOD_S,  # while a mission is loaded
}
# What it sends at rates of their own: a SET_MESSAGE_INTERVAL of these is refused with why.
FIXED_RATES: dict[int, str] = {
    **{i: "sent at TELEM_RATE_HZ (a parameter)" for i in (
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY)},
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "sent at TELEM_CTL_HZ (a parameter)",
    M.MAVLINK_MSG_ID_HEARTBEAT: "fixed 1 Hz of wall time and on change",
    M.MAVLINK_MSG_ID_SYS_STATUS: "fixed 1 Hz of wall time and on change",
}
LANDED = (M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_IN_AIR,
          M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_LANDING)


def time_reached(t_s: float, next_s: float, period_s: float) -> bool:
    """Whether a message due at ``next_s`` (s of vehicle time) goes at ``t_s``: its time has
    come, or the clock went back by more than a period (a new emulator starts again at 0: the
    streams do not wait for the old clock's time)."""
    return t_s + 1e-9 >= next_s or t_s + period_s + 1e-9 < next_s


def next_due(next_s: float, t_s: float, period_s: float) -> float:
    """When a message sent at ``t_s`` is next due: a period after the last due time (a late
    tick catches up, no further than ``t_s``), or a period from ``t_s`` after the clock went
    back."""
    if next_s > t_s + period_s + 1e-9:
        return t_s + period_s
    return max(next_s + period_s, t_s)


class StreamRates:
    """The period of each stream of ``STREAM_PERIODS_S`` (s of vehicle time; None: off) as
    SET_MESSAGE_INTERVAL left it: interval -1 off, 0 the default, > 0 that interval (us), at
    most one per control tick (``min_period_s``)."""

    def __init__(self, min_period_s: float) -> None:
        self.min_period_s = min_period_s
        self.period_s: dict[int, float | None] = dict(STREAM_PERIODS_S)
        self._next_s: dict[int, float] = dict.fromkeys(STREAM_PERIODS_S, 0.0)

    def set_interval(self, msg_id: int, interval_us: float) -> tuple[Result, str | None]:
        """SET_MESSAGE_INTERVAL: (result, why it was refused or None)."""
        if msg_id in FIXED_RATES:
            return Result.DENIED, FIXED_RATES[msg_id]
        if msg_id not in STREAM_PERIODS_S:
            return Result.UNSUPPORTED, "not a message this autopilot streams"
        if interval_us == -1:
            self.period_s[msg_id] = None
        elif interval_us == 0:
            self.period_s[msg_id] = STREAM_PERIODS_S[msg_id]
        elif math.isfinite(interval_us) and interval_us > 0:
            self.period_s[msg_id] = max(interval_us * 1e-6, self.min_period_s)
        else:
            return Result.DENIED, f"interval {interval_us:g} us (-1 off, 0 default, > 0)"
        self._next_s[msg_id] = 0.0  # the new rate starts now
        return Result.ACCEPTED, None

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: the interval (us), -1 off, 0 not a stream of ours."""
        if msg_id not in self.period_s:
            return 0
        period = self.period_s[msg_id]
        return -1 if period is None else int(round(period * 1e6))

    def due(self, msg_id: int, t_s: float) -> bool:
        """True (once per period) when stream ``msg_id`` is due at vehicle time ``t_s``; a time
        more than a period before the last one sent (a new emulator: its clock starts again at
        0) is due at once, so the streams do not wait for the old clock's time."""
        period = self.period_s[msg_id]
        if period is None or not time_reached(t_s, self._next_s[msg_id], period):
            return False
        self._next_s[msg_id] = t_s + period
        return True
UINT16_MAX = 65535
INT16_MAX = 32767
# POSITION_TARGET_LOCAL_NED: position, velocity (zero without a feed-forward) and yaw in use;
# acceleration and yaw rate ignored.
TARGET_MASK_POS_VEL_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def actuator_message(duty: np.ndarray | None, servo: float, armed: bool, time_usec: int,
                     lockstep: bool) -> Any:
    """HIL_ACTUATOR_CONTROLS: duty / DUTY_MAX per motor (stop without duties), the servo
    (an :class:`~qball_common.mavraw.OutMessage`, packed from its arguments)."""
    controls = [0.0] * 16
    d = duty if duty is not None else np.full(4, DUTY_DEADBAND)
    for i in range(4):
        controls[i] = float(d[i]) / DUTY_MAX
    controls[4] = servo
    return OutMessage(
        M.MAVLink_hil_actuator_controls_message, time_usec, controls,
        HIL_MODE_ARMED if armed else 0, HIL_FLAG_LOCKSTEP if lockstep else 0,
    )


MOCAP_FRESH_S = 0.5  # a mocap sample at most this old makes the global fix (GPS_RAW_INT) 3D


def _mocap_fresh(est: Estimate | None) -> bool:
    """The mocap-derived global fix holds: an estimate with a mocap sample in the last 0.5 s
    (``est``: the tick's estimate; None before the first control tick)."""
    return est is not None and est.valid and est.mocap_age_s <= MOCAP_FRESH_S


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(v))))


def _floats(a: Any) -> list[float]:
    """A small vector as plain floats (one call, not one float() per element)."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(x) for x in a]


class Telemetry:
    """What the ground sees, at its rates; ``tick_us`` and ``late_us_max`` per period."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        events: Events,
        stack: ControlStack,
        failsafes: FailsafeMonitor,
        link: VehicleLinkWatch,
        missions: MissionProtocol,
        mission: MissionExec,
    ) -> None:
        self.state = state
        self.params = params
        self.events = events
        self.stack = stack
        self.failsafes = failsafes
        self.link = link
        self.missions = missions
        self.mission = mission
        self.tick_us = 0.0  # the slowest tick of the TICK_US period
        self.outer_tick_us = 0.0  # ... of the ticks that ran the outer step (OUT_US period)
        self.late_us_max = 0.0
        self._next_telem_s = 0.0
        self._next_ctl_telem_s = 0.0
        self._next_hb_wall = -math.inf
        self._hb_state: tuple[bool, int] | None = None  # (armed, mode) of the last heartbeat
        self._next_slow_s = 0.0
        self._reached_n_sent = 0
        self._text_id = 0  # the last STATUSTEXT id of a chunked text (1..65535)
        self.prearm_ok: Callable[[], bool] = lambda: False  # the core's arming check
        self.rates = StreamRates(MIN_STREAM_PERIOD_S)
        self._home_sent: tuple[float, ...] | None = None  # home and origin last sent
        self._last_est: Estimate | None = None
        self._duty_now = np.full(4, DUTY_DEADBAND)

    def finish(self, now: Now, est: Estimate | None, duty: np.ndarray, to_ground: list[Any],
               to_sim: list[Any]) -> None:
        """A tick's heartbeats, telemetry (control ticks: ``est`` given) and event texts."""
        # 1 Hz of wall time, and at once when armed or mode changes: in lockstep a second of
        # wall time is 20 s of flight, and a log would otherwise date the change that late.
        # Before this tick's telemetry: its SERVO_OUTPUT_RAW already has the new state's
        # outputs (e.g. the stop duty of the tick that disarmed), so a log read in order
        # attributes it to that state.
        hb_state = (self.state.armed, self.state.mode)
        if now.wall_s >= self._next_hb_wall or hb_state != self._hb_state:
            self._next_hb_wall = now.wall_s + 1.0
            self._hb_state = hb_state
            to_ground.append(self.heartbeat())
            to_ground.append(self.sys_status())
            to_sim.append(self.heartbeat())
        if est is not None:
            self.send(now, est, duty, to_ground)
        for severity, text in self.events.pending:
            data = text.encode()
            if len(data) > 50:
                self._text_id = self._text_id % 65535 + 1
            to_ground.extend(statustext_chunks(severity, data, self._text_id))
        self.events.pending.clear()

    def heartbeat(self) -> Any:
        s = self.state
        base = CUSTOM | (ARMED_FLAG if s.armed else 0)
        if self.link.lost or self.failsafes.active("tilt"):
            status = mavlink.MAV_STATE_CRITICAL
        elif s.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            # ArduPilot (3) with ArduCopter's mode numbers, which we use: MAVSDK, MAVProxy and
            # QGC then name the modes right (onboard/README.md, "How it presents itself")
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, s.mode, status, 3
        )

    def home_position(self) -> Any:
        """HOME_POSITION: home on the floor, local (x, y, z 0) and global (through the origin
        parameters: latitude/longitude of (x, y), altitude ORIGIN_ALT_M)."""
        n, e = self.state.home
        lat, lon, alt = geodetic_from_ned(geo_origin(self.params), n, e, 0.0)
        return mavlink.MAVLink_home_position_message(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000), float(n), float(e), 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.state.vehicle_s * 1e6))

    def gps_global_origin(self) -> Any:
        """GPS_GLOBAL_ORIGIN: where local NED (0, 0, 0) is (the ORIGIN_* parameters)."""
        o = geo_origin(self.params)
        return mavlink.MAVLink_gps_global_origin_message(
            round(o.lat_deg * 1e7), round(o.lon_deg * 1e7), round(o.alt_m * 1000),
            int(self.state.vehicle_s * 1e6))

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: on the ground unless flying; taking off while a climb ramp runs;
        landing on a ramp to the floor (LAND, RTL's descent, a mission's NAV_LAND)."""
        s = self.state
        if not (s.armed and s.flying):
            return LANDED[0]
        if s.ramp is not None:
            return LANDED[3] if s.ramp[0] == 0.0 else LANDED[2]
        return LANDED[3] if s.mode == MODES["LAND"] else LANDED[1]

    def extended_sys_state(self) -> Any:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def global_fields(self, est: Estimate) -> tuple[float, float, float, float, float, float]:
        """(lat deg, lon deg, alt m AMSL, ground speed m/s, course deg, heading deg)."""
        n, e, d = _floats(est.pos_ned_m)
        lat, lon, alt = geodetic_from_ned(geo_origin(self.params), n, e, d)
        vn, ve, _ = _floats(est.vel_ned_m_s)
        heading = math.degrees(float(est.euler_rad[2])) % 360.0
        return lat, lon, alt, math.hypot(vn, ve), math.degrees(math.atan2(ve, vn)) % 360.0, heading

    def global_position_int(self, t: float, est: Estimate) -> Any:
        """GLOBAL_POSITION_INT from the estimate: altitude AMSL and above home (the floor),
        velocity in cm/s, heading in cdeg."""
        lat, lon, alt, _, _, heading = self.global_fields(est)
        vn, ve, vd = (_i16(v * 100.0) for v in _floats(est.vel_ned_m_s))
        return mavlink.MAVLink_global_position_int_message(
            int(round(t * 1000)) & 0xFFFFFFFF, round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000), round(est.alt_m * 1000), vn, ve, vd,
            int(round(heading * 100)) % 36000)

    def gps_raw_int(self, t: float, est: Estimate) -> Any:
        """GPS_RAW_INT as a mocap-derived fix: 3D while the mocap is fresh (no fix when it is
        stale); DOP and satellites unknown; accuracies the mocap's (1 cm, 5 cm/s)."""
        lat, lon, alt, speed, course, _ = self.global_fields(est)
        fix = mavlink.GPS_FIX_TYPE_3D_FIX if _mocap_fresh(est) else mavlink.GPS_FIX_TYPE_NO_FIX
        cog = int(round(course * 100)) % 36000 if speed >= 0.05 else UINT16_MAX
        return mavlink.MAVLink_gps_raw_int_message(
            int(t * 1e6), fix, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            UINT16_MAX, UINT16_MAX, min(UINT16_MAX - 1, int(round(speed * 100))), cog, 255,
            0, 10, 10, 50, 0, 0)

    def vfr_hud(self, est: Estimate) -> Any:
        """VFR_HUD: no wind indoors, so airspeed = ground speed; throttle the mean duty over
        the working range 0.06..0.1 in %."""
        _, _, alt, speed, _, heading = self.global_fields(est)
        duty = float(np.mean(self._duty_now))
        throttle = int(round(100.0 * (duty - DUTY_DEADBAND) / (DUTY_MAX - DUTY_DEADBAND)))
        return mavlink.MAVLink_vfr_hud_message(
            speed, speed, int(round(heading)) % 360, max(0, min(100, throttle)), alt,
            -float(est.vel_ned_m_s[2]))

    def mission_current(self) -> Any:
        """MISSION_CURRENT with its mission_state (MAVSDK reads COMPLETE as finished)."""
        n_items = len(self.missions.items)
        ex = self.mission
        if ex.complete:
            state = mavlink.MISSION_STATE_COMPLETE
        elif self.state.mode == MODES["AUTO"]:
            state = mavlink.MISSION_STATE_ACTIVE
        elif ex.seq >= 0:
            state = mavlink.MISSION_STATE_PAUSED
        else:
            state = mavlink.MISSION_STATE_NOT_STARTED
        seq = max(0, min(ex.seq, n_items - 1))
        return mavlink.MAVLink_mission_current_message(seq, n_items, state, 0)

    def requested(self, msg_id: int) -> Any | None:
        """REQUEST_MESSAGE: the message ``msg_id`` now, or None (not one it sends, or no
        estimate yet for a position message)."""
        est, t = self._last_est, self.state.vehicle_s
        simple: dict[int, Callable[[], Any]] = {
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
        }
        if msg_id in simple:
            return simple[msg_id]()
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission_current() if self.missions.items else None
        if est is None:
            return None
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self.global_position_int(t, est)
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return self.gps_raw_int(t, est)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            return self.vfr_hud(est)
        return None

    def streams(self, t: float, est: Estimate, out: list[Any]) -> None:
        """The streams of :class:`StreamRates`, each when due; HOME_POSITION also at once when
        home (or the origin) moves, e.g. at arming. Never on a tick that ran the outer loops
        (a stream due then goes one tick later), which keeps the slowest tick short."""
        self._last_est = est
        if self.stack.outer_ran:
            return
        due = self.rates.due
        if due(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t):
            out.append(self.global_position_int(t, est))
        if due(M.MAVLINK_MSG_ID_GPS_RAW_INT, t):
            out.append(self.gps_raw_int(t, est))
        if due(M.MAVLINK_MSG_ID_VFR_HUD, t):
            out.append(self.vfr_hud(est))
        if due(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, t):
            out.append(self.extended_sys_state())
        if due(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, t):
            out.append(self.gps_global_origin())
        home_key = (*self.state.home, self.params["ORIGIN_LAT_DEG"],
                    self.params["ORIGIN_LON_DEG"], self.params["ORIGIN_ALT_M"])
        if due(M.MAVLINK_MSG_ID_HOME_POSITION, t) or (
                home_key != self._home_sent and self.rates.period_s[
                    M.MAVLINK_MSG_ID_HOME_POSITION] is not None):
            self._home_sent = home_key
            out.append(self.home_position())
        if due(M.MAVLINK_MSG_ID_BATTERY_STATUS, t):
            out.append(self.battery_status())
        if self.missions.items and due(M.MAVLINK_MSG_ID_MISSION_CURRENT, t):
            out.append(self.mission_current())

    def sys_status(self) -> Any:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG  # the HiQ card's (stock clients need it)
            | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        )
        lost = self.link.lost
        healthy = 0 if lost else sensors
        # the mocap-derived global fix (GPS_RAW_INT): MAVSDK's global position health
        sensors |= mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if _mocap_fresh(self._last_est) and not lost:
            healthy |= mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if self.state.battery is not None:  # the same numbers as BATTERY_STATUS
            sensors |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            if not self.failsafes.active("battery") and not lost:
                healthy |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        v = self.state.battery_v
        volt = min(UINT16_MAX - 1, max(0, int(v * 1000))) if math.isfinite(v) else UINT16_MAX
        _, current_ca, _, remaining = self.battery_fields()
        load = int(min(1000, self.tick_us / 10))
        enabled = sensors
        # The fence: present always, enabled by FENCE_ENABLE, healthy unless breached
        # (MAVProxy reads a missing health bit as "fence breach").
        fence = mavlink.MAV_SYS_STATUS_GEOFENCE
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        present = sensors | fence | prearm
        enabled |= prearm
        if self.params.get_int("FENCE_ENABLE"):
            enabled |= fence
        if not self.failsafes.active("geofence"):
            healthy |= fence
        if self.prearm_ok():  # exactly what arming checks (MAVSDK's is_armable)
            healthy |= prearm
        return mavlink.MAVLink_sys_status_message(
            present, enabled, healthy, load, volt, current_ca, remaining, *([0] * 9)
        )

    def battery_fields(self) -> tuple[list[int], int, int, int]:
        """(voltages[10] mV, current cA, consumed mAh, remaining %) as BATTERY_STATUS has them,
        the MAVLink "unknown" value (UINT16_MAX, -1) where the battery monitor gave none."""
        b = self.state.battery
        if b is None or not math.isfinite(b.voltage_v):
            return [UINT16_MAX] * 10, -1, -1, -1
        if b.cells_mv:
            volts = [min(UINT16_MAX - 1, max(1, int(v))) for v in b.cells_mv[:10]]
        else:  # total only: cell 0, spilling (UINT16_MAX - 1) at a time into the next cells
            mv = max(0, int(round(b.voltage_v * 1000.0)))
            volts = []
            while mv > UINT16_MAX - 1 and len(volts) < 9:
                volts.append(UINT16_MAX - 1)
                mv -= UINT16_MAX - 1
            volts.append(min(mv, UINT16_MAX - 1))
        volts += [UINT16_MAX] * (10 - len(volts))
        current = -1
        if b.current_a is not None and math.isfinite(b.current_a):
            current = min(32767, max(0, int(round(b.current_a * 100.0))))
        consumed = -1
        if b.consumed_mah is not None and math.isfinite(b.consumed_mah):
            consumed = min(2**31 - 1, max(0, int(round(b.consumed_mah))))
        remaining = -1 if b.remaining_pct is None else min(100, max(0, int(b.remaining_pct)))
        return volts, current, consumed, remaining

    def battery_status(self) -> Any:
        volts, current, consumed, remaining = self.battery_fields()
        if self.state.battery is None:
            charge = mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        elif self.failsafes.active("battery"):  # below FS_BATT_V: the failsafe is landing
            charge = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        else:
            charge = mavlink.MAV_BATTERY_CHARGE_STATE_OK
        return mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
            INT16_MAX,  # temperature not measured
            volts, current, consumed,
            -1,  # energy consumed: not estimated
            remaining,
            0,  # time remaining: not estimated
            charge,
            [0, 0, 0, 0],  # no cells 11-14
            0, 0,
        )

    def _due(self, t: float, next_s: float, rate_hz: float) -> bool:
        """Due at ``t``, and not on a tick that ran the outer loops (it waits one tick then,
        same messages, same rate, which keeps the slowest tick short)."""
        period_s = 1.0 / rate_hz
        if not time_reached(t, next_s, period_s):
            return False
        return not (self.stack.outer_ran and period_s >= 2.0 * self.stack.dt_s - 1e-9)

    def control_telemetry(self, t: float, duty: np.ndarray, out: list[Any]) -> None:
        """SERVO_OUTPUT_RAW and TICK_US at TELEM_CTL_HZ (the scenarios: every tick)."""
        rate_hz = self.params["TELEM_CTL_HZ"]
        if not self._due(t, self._next_ctl_telem_s, rate_hz):
            return
        self._next_ctl_telem_s = next_due(self._next_ctl_telem_s, t, 1.0 / rate_hz)
        pwm = [int(round(d * US_PER_DUTY)) for d in _floats(duty)]
        pwm += [int(round(1500 + 500 * self.state.servo))] + [0] * 3
        out.append(OutMessage(_SERVO_OUTPUT_RAW, int(t * 1e6) & 0xFFFFFFFF, 0, *pwm, *([0] * 8)))
        out.append(OutMessage(_NAMED_FLOAT, int(round(t * 1000)), b"TICK_US", float(self.tick_us)))
        self.tick_us = 0.0  # TICK_US is the slowest tick of each of its periods

    def send(self, now: Now, est: Estimate, duty: np.ndarray, out: list[Any]) -> None:
        """A control tick's telemetry, each message at its rate."""
        t = now.vehicle_s
        self._duty_now = duty
        self.control_telemetry(t, duty, out)
        self.streams(t, est, out)
        rate_hz = self.params["TELEM_RATE_HZ"]
        if not self._due(t, self._next_telem_s, rate_hz):
            return
        self._next_telem_s = next_due(self._next_telem_s, t, 1.0 / rate_hz)
        ms = int(round(t * 1000))
        p, v, e, w = (
            _floats(est.pos_ned_m),
            _floats(est.vel_ned_m_s),
            _floats(est.euler_rad),
            _floats(est.rates_rad_s),
        )
        out.append(OutMessage(_LOCAL_POSITION_NED, ms, *p, *v))
        out.append(OutMessage(_ATTITUDE, ms, *e, *w))
        q = quat_from_euler(*e)
        out.append(OutMessage(_ATTITUDE_QUATERNION, ms, *map(float, q), *w, [0.0] * 4))
        s, st = self.state, self.stack
        tg = s.target
        out.append(
            OutMessage(
                _POSITION_TARGET_LOCAL_NED, ms, mavlink.MAV_FRAME_LOCAL_NED,
                TARGET_MASK_POS_VEL_YAW, tg.north_m, tg.east_m, -s.ref_alt_m, *tg.vel_ned_m_s,
                0.0, 0.0, 0.0, s.yaw_sp_rad, 0.0,
            )
        )
        for name, value in (
            (b"QP_US", st.qp_us),
            (b"QP_IT", st.qp_it),
            (b"LATE_US", self.late_us_max),
            (b"OUT_US", self.outer_tick_us),
            (b"CTL_N", st.ctl_ticks),
            (b"SAT_N", st.sat_ticks),
            (b"OUT_N", st.outer_steps),
            (b"SOFT_N", st.soft_steps),
        ):
            out.append(OutMessage(_NAMED_FLOAT, ms, name, float(value)))
        self.late_us_max = 0.0
        self.outer_tick_us = 0.0  # OUT_US is the slowest outer-step tick of each period
        if s.flying:
            self._axes(t, ms, out)
        if time_reached(t, self._next_slow_s, SLOW_PERIOD_S):
            self._next_slow_s = t + SLOW_PERIOD_S
        m = self.mission
        if m.reached_n != self._reached_n_sent and m.reached >= 0:
            # (counted, not compared: a mission started again reports its items again)
            self._reached_n_sent = m.reached_n
            out.append(OutMessage(mavlink.MAVLink_mission_item_reached_message, m.reached))

    def _axes(self, t: float, ms: int, out: list[Any]) -> None:
        """U_NOR/U_EAS/U_ALT, and at 5 Hz the predicted horizons HZN_N/E/A."""
        st = self.stack
        for i, axis in enumerate(AXES):
            cmd = st.last_cmd.get(axis)
            if cmd is None:
                continue
            out.append(OutMessage(_NAMED_FLOAT, ms, _U_NAMES[i], cmd.u))
            if not time_reached(t, self._next_slow_s, SLOW_PERIOD_S):
                continue
            pred = cmd.predicted
            if pred is None:  # the MPCs compute their horizon on demand (predict_horizon off)
                stepped = st.stepped.get(axis)
                pred = stepped.predicted_horizon() if stepped is not None else None
            if pred is not None:
                data = [float(st.controllers[axis].ts_s)]
                data += np.asarray(pred[:57], dtype=float).tolist()
                data += [0.0] * (58 - len(data))
                out.append(OutMessage(_DEBUG_FLOAT_ARRAY, int(t * 1e6), _HZN_NAMES[i], i, data))
