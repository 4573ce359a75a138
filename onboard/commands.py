"""COMMAND_LONG / COMMAND_INT in, exactly one COMMAND_ACK out (an edge module: it speaks MAVLink).

A command is decoded into a ``CommandIntent`` (its number, the seven parameters, who sent it) and
executed on the pure rooms, whose ``Result`` becomes the ACK's MAV_RESULT. A retry (MAVLink's
``confirmation`` > 0) of the command just answered gets the same answer without running again:
the first copy may have been executed and only its ACK lost.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Protocol

from onboard.globalframe import local_from_global
from onboard.modes import Modes
from onboard.params import ParamStore, geo_origin
from onboard.state import Events, FlightState, Result, Severity
from qball_common.ids import MODE_NAMES, MODES, SIM_COMPID
from qball_common.link import mavlink

PAYLOAD_SERVO_CHANNEL = 5  # DO_SET_SERVO instance of the payload servo
FORCE_DISARM_MAGIC = 21196
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
R = mavlink


@dataclasses.dataclass(frozen=True, slots=True)
class CommandIntent:
    """One command as the rooms see it: ``params`` are param1..7 (COMMAND_INT: x, y, z last)."""

    command: int
    params: tuple[float, ...]
    src: tuple[int, int]  # (sysid, compid) of the sender, who gets the ACK
    kind: str  # "COMMAND_LONG" or "COMMAND_INT"
    confirmation: int = 0
    frame: int = 0  # COMMAND_INT's MAV_FRAME; COMMAND_LONG: GLOBAL (positions AMSL)

    @property
    def key(self) -> tuple[Any, ...]:
        """What a retry repeats (repr: NaN == NaN)."""
        return (*self.src, self.kind, self.command, tuple(repr(v) for v in self.params))


def decode_command(msg: Any) -> CommandIntent:
    """A COMMAND_LONG or COMMAND_INT message as an intent."""
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    kind = msg.get_type()
    if kind == "COMMAND_INT":
        p += [msg.x, msg.y, msg.z]
    else:
        p += [msg.param5, msg.param6, msg.param7]
    return CommandIntent(
        msg.command,
        tuple(p),
        (msg.get_srcSystem(), msg.get_srcComponent()),
        kind,
        getattr(msg, "confirmation", 0),
        int(msg.frame) if kind == "COMMAND_INT" else 0,
    )


def ack(msg: Any, result: int) -> Any:
    """The COMMAND_ACK of ``msg`` with ``result`` (MAV_RESULT)."""
    return mavlink.MAVLink_command_ack_message(
        msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


# What the autopilot speaks, for AUTOPILOT_VERSION: MAVSDK picks the mission INT messages on
# MISSION_INT.
CAPABILITIES = (R.MAV_PROTOCOL_CAPABILITY_MISSION_INT | R.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | R.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | R.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | R.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | R.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
BRAKE = 17  # ArduCopter's BRAKE custom mode


def autopilot_version() -> Any:
    """AUTOPILOT_VERSION: the capabilities; version 0.1.0 (the package's)."""
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, (0 << 24) | (1 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)


class Payload(Protocol):
    def gripper(self, grab: bool) -> None: ...


class Commands:
    """Executes commands on the rooms; ``handle`` answers one message with its ACK."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        events: Events,
        modes: Modes,
        payload: Payload,
        sysid: int,
    ) -> None:
        self.state = state
        self.params = params
        self.events = events
        self.modes = modes
        self.payload = payload
        self.sysid = sysid
        self._last: tuple[tuple[Any, ...], int] | None = None
        self.replies: list[Any] = []  # messages a command asked for, sent after its ACK
        self.home_message: Callable[[], Any] | None = None  # the core's HOME_POSITION
        # the telemetry's: a message by id for REQUEST_MESSAGE (None: not one we send), and
        # the stream rates (SET_/GET_MESSAGE_INTERVAL)
        self.request_message: Callable[[int], Any | None] | None = None
        self.set_interval: Callable[[int, float], tuple[Result, str | None]] | None = None
        self.get_interval: Callable[[int], int] | None = None

    def handle(self, msg: Any, to_sim: list[Any]) -> Any:
        """The ACK for ``msg``; a retry of the command just answered gets the same answer."""
        intent = decode_command(msg)
        key = intent.key
        last = self._last
        if last is not None and intent.confirmation > 0 and last[0] == key:
            return ack(msg, last[1])
        result = self.execute(intent, to_sim)
        self._last = (key, result)
        return ack(msg, result)

    def execute(self, c: CommandIntent, to_sim: list[Any]) -> Result:
        """Run one command; INJECT_FAILURE appends the command for the emulator to ``to_sim``."""
        cmd, p = c.command, c.params
        m = self.modes
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return m.arm()
            if p[0] == 0.0:
                return m.disarm(force=int(p[1]) == FORCE_DISARM_MAGIC)
            return Result.DENIED
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & CUSTOM:
                return Result.UNSUPPORTED
            if int(p[1]) == BRAKE:  # MAVSDK's hold/pause for ArduPilot: hold here
                return m.set_mode(MODES["LOITER"], "command (BRAKE)")
            result = m.set_mode(int(p[1]), "command")
            if result == Result.DENIED and int(p[1]) not in MODE_NAMES:
                self.events.note(Severity.WARNING, f"mode {int(p[1])} refused: unknown mode")
            return result
        if cmd == R.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(R.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if cmd == R.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(R.MAVLINK_MSG_ID_HOME_POSITION)
        if cmd == R.MAV_CMD_NAV_TAKEOFF:
            return m.takeoff(p[6])
        if cmd == R.MAV_CMD_NAV_LAND:
            return m.land()
        if cmd == R.MAV_CMD_MISSION_START:
            return m.start_mission()
        if cmd == R.MAV_CMD_DO_GRIPPER:
            if p[1] not in (0.0, 1.0):
                return Result.DENIED
            self.payload.gripper(p[1] == 1.0)
            return Result.ACCEPTED
        if cmd == R.MAV_CMD_DO_SET_SERVO:
            if int(p[0]) != PAYLOAD_SERVO_CHANNEL or not (
                math.isfinite(p[1]) and 800 <= p[1] <= 2200
            ):
                return Result.DENIED
            self.state.servo = max(-1.0, min(1.0, (p[1] - 1500.0) / 500.0))
            return Result.ACCEPTED
        if cmd == R.MAV_CMD_INJECT_FAILURE:
            return self._inject_failure(c, to_sim)
        if cmd == R.MAV_CMD_DO_REPOSITION:
            return self._reposition(c)
        if cmd == R.MAV_CMD_DO_CHANGE_SPEED:
            return m.change_speed(p[1])
        if cmd == R.MAV_CMD_DO_SET_HOME:
            return self._set_home(c)
        if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            if self.set_interval is None:
                return Result.UNSUPPORTED
            result, why = self.set_interval(int(p[0]), p[1])
            if why is not None:
                self.events.note(Severity.WARNING, f"message interval {int(p[0])} refused: {why}")
            return result
        if cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL and self.get_interval is not None:
            self.replies.append(mavlink.MAVLink_message_interval_message(
                int(p[0]), self.get_interval(int(p[0]))))
            return Result.ACCEPTED
        return Result.UNSUPPORTED

    def _point(self, c: CommandIntent) -> tuple[float, float, float] | None:
        """(north, east, alt m) of a command's x/y/z in its frame (COMMAND_INT: degrees * 1e7;
        COMMAND_LONG: degrees, AMSL); a latitude/longitude left out (NaN, INT32_MAX) or an
        altitude NaN keeps the target in effect's. None: a frame not converted."""
        x, y, z = c.params[4], c.params[5], c.params[6]
        s = self.state
        tg = s.target
        scale = 1e7 if c.kind == "COMMAND_INT" else 1.0
        missing = lambda v: not math.isfinite(v) or v == 2**31 - 1  # noqa: E731
        origin = geo_origin(self.params)
        lat = origin.lat_deg if missing(x) else x / scale
        lon = origin.lon_deg if missing(y) else y / scale
        local = local_from_global(origin, c.frame, lat, lon, 0.0 if missing(z) else z)
        if local is None or abs(lat) > 90 or abs(lon) > 180:
            return None
        north = tg.north_m if missing(x) else local[0]
        east = tg.east_m if missing(y) else local[1]
        return north, east, s.ref_alt_m if missing(z) else -local[2]

    def _reposition(self, c: CommandIntent) -> Result:
        """DO_REPOSITION: p1 speed m/s (-1 default), p2 bit 0 switch to GUIDED, p4 yaw rad
        (NaN: keep); x/y/z the goal in the command's global frame."""
        p = c.params
        goal = self._point(c)
        if goal is None:
            self.events.note(Severity.WARNING, f"reposition refused: frame {c.frame} not "
                             "supported (global frames 0, 3, 5, 6)")
            return Result.UNSUPPORTED
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        yaw = p[3] if math.isfinite(p[3]) else None
        return self.modes.reposition(goal, yaw, speed, bool(int(p[1]) & 1))

    def _set_home(self, c: CommandIntent) -> Result:
        """DO_SET_HOME: p1 1 = here; else home at x/y (its altitude: home is on the floor)."""
        if c.params[0] == 1.0:
            est = self.modes.estimator.estimate()
            if not est.valid:
                self.events.note(Severity.WARNING, "home refused: no position estimate")
                return Result.TEMPORARILY_REJECTED
            return self.modes.set_home(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]))
        goal = self._point(c)
        x, y = c.params[4], c.params[5]
        if goal is None or not (math.isfinite(x) and math.isfinite(y)):
            self.events.note(Severity.WARNING, "home refused: no latitude/longitude in frame "
                             f"{c.frame}")
            return Result.DENIED
        return self.modes.set_home(goal[0], goal[1])

    def _request_message(self, msg_id: int) -> Result:
        """REQUEST_MESSAGE: AUTOPILOT_VERSION, HOME_POSITION, or any message the telemetry
        sends (``request_message``); another: UNSUPPORTED with a text."""
        if msg_id == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.replies.append(autopilot_version())
            return Result.ACCEPTED
        if msg_id == R.MAVLINK_MSG_ID_HOME_POSITION and self.home_message is not None:
            self.replies.append(self.home_message())
            return Result.ACCEPTED
        msg = None if self.request_message is None else self.request_message(msg_id)
        if msg is None:
            self.events.note(Severity.WARNING, f"message {msg_id} refused: not one this "
                             "autopilot sends on request")
            return Result.UNSUPPORTED
        self.replies.append(msg)
        return Result.ACCEPTED

    def _inject_failure(self, c: CommandIntent, to_sim: list[Any]) -> Result:
        """Motor failures only, passed on to the emulator; refused unless enabled and armed."""
        p = c.params
        if self.params.get_int("SYS_FAILURE_EN") != 1 or not self.state.armed:
            return Result.DENIED
        if (
            int(p[0]) != R.FAILURE_UNIT_SYSTEM_MOTOR
            or int(p[1]) not in (R.FAILURE_TYPE_OK, R.FAILURE_TYPE_OFF)
            or not 0 <= int(p[2]) <= 4
        ):
            return Result.UNSUPPORTED
        to_sim.append(
            mavlink.MAVLink_command_long_message(
                self.sysid, SIM_COMPID, c.command, 0, *[float(v) for v in p]
            )
        )
        self.events.note(
            Severity.WARNING, f"failure injected: motor {int(p[2])} type {int(p[1])}"
        )
        return Result.ACCEPTED
