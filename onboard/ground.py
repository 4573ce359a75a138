"""Ground messages in (an edge module: it reads pymavlink messages): who may command the vehicle
(GCS_SYSID, and any sender of a GCS heartbeat unless GCS_STRICT),
and the dispatch of each message to its room. Commands go to ``onboard.commands``, set-points
are decoded into ``guidance.Setpoint``, the mission protocol is ``onboard.mission``'s; the PARAM
protocol (PARAM_REQUEST_LIST with true count and index, PARAM_REQUEST_READ, PARAM_SET echoed by
PARAM_VALUE) and SETUP_SIGNING are answered here.
"""

from __future__ import annotations

from typing import Any

from onboard.commands import Commands, ack
from onboard.globalframe import GLOBAL_FRAMES, local_from_global
from onboard.guidance import Guidance, Setpoint
from onboard.mission import MissionProtocol
from onboard.params import SPECS, ParamError, ParamStore, geo_origin
from onboard.state import Events, FlightState, Severity
from qball_common.geo import GeoOrigin
from qball_common.ids import param_id
from qball_common.link import mavlink

YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
PARAM_NAMES = frozenset(s.name for s in SPECS)
COMMANDS = ("COMMAND_LONG", "COMMAND_INT")


def decode_setpoint(msg: Any) -> Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED by its type_mask: position, velocity and yaw, or None."""
    mask = msg.type_mask
    return Setpoint(
        msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED,
        None if mask & 0b111 == 0b111 else (msg.x, msg.y, msg.z),
        None if mask & 0b111000 == 0b111000 else (msg.vx, msg.vy, msg.vz),
        None if mask & YAW_IGNORE else float(msg.yaw),
    )


def decode_global_setpoint(msg: Any, origin: GeoOrigin) -> Setpoint:
    """SET_POSITION_TARGET_GLOBAL_INT (lat/lon degrees * 1e7; alt AMSL in GLOBAL_INT, above
    home in GLOBAL_RELATIVE_ALT_INT) converted through the origin; another frame (terrain) is
    not converted (refused as a frame)."""
    mask = msg.type_mask
    pos = None
    ok = msg.coordinate_frame in GLOBAL_FRAMES
    if ok and mask & 0b111 != 0b111:
        local = local_from_global(origin, msg.coordinate_frame, msg.lat_int / 1e7,
                                  msg.lon_int / 1e7, float(msg.alt))
        ok = local is not None
        pos = local
    return Setpoint(
        ok, pos,
        None if mask & 0b111000 == 0b111000 else (msg.vx, msg.vy, msg.vz),
        None if mask & YAW_IGNORE else float(msg.yaw),
    )


INTEGER_PARAMS = frozenset(s.name for s in SPECS if s.integer)


def param_value(name: str, value: float, index: int) -> Any:
    """PARAM_VALUE of parameter ``index`` of all ``len(SPECS)``: integers as INT32 with the
    plain number in the float field (ArduPilot's convention, which MAVSDK applies to an
    ArduPilot heartbeat; MAVProxy and gcs read the number either way), the rest REAL32."""
    ptype = (mavlink.MAV_PARAM_TYPE_INT32 if name in INTEGER_PARAMS
             else mavlink.MAV_PARAM_TYPE_REAL32)
    return mavlink.MAVLink_param_value_message(name.encode(), value, ptype, len(SPECS), index)


class GroundInput:
    """Dispatches each ground message; counts in the core's ``counters``."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        events: Events,
        counters: dict[str, int],
        commands: Commands,
        guidance: Guidance,
        missions: MissionProtocol,
        sysid: int,
    ) -> None:
        self.state = state
        self.params = params
        self.events = events
        self.counters = counters
        self.commands = commands
        self.guidance = guidance
        self.missions = missions
        self.sysid = sysid
        self.last_heartbeat_wall: float | None = None  # the ground's, for its link failsafe
        # A SETUP_SIGNING accepted: (key, initial timestamp) for the process to apply.
        self.signing_request: tuple[bytes, int] | None = None
        self._next_foreign_note_wall = -float("inf")
        # sysids whose HEARTBEAT says MAV_TYPE_GCS: admitted unless GCS_STRICT (MAVSDK is 245)
        self.gcs_sysids: set[int] = set()

    def handle(self, msg: Any, wall_s: float, to_ground: list[Any], to_sim: list[Any]) -> None:
        """One message; a field no handler expected is dropped and counted, never raised."""
        try:
            self._dispatch(msg, wall_s, to_ground, to_sim)
        except (ValueError, OverflowError, TypeError, KeyError, IndexError) as exc:
            # int(inf), a NaN index...: a command still gets its ACK; bad input never stops it
            self.counters["bad_ground"] += 1
            self.events.note(Severity.WARNING, f"bad {msg.get_type()[:20]}: {type(exc).__name__}")
            if msg.get_type() in COMMANDS:
                to_ground.append(ack(msg, mavlink.MAV_RESULT_FAILED))

    def _dispatch(self, msg: Any, wall_s: float, to_ground: list[Any], to_sim: list[Any]) -> None:
        t = msg.get_type()
        src_sys = msg.get_srcSystem()
        if t == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_GCS and src_sys != self.sysid:
            self.gcs_sysids.add(src_sys)  # a ground station that says it is one
        allowed = src_sys == self.params.get_int("GCS_SYSID") or (
            not self.params.get_int("GCS_STRICT") and src_sys in self.gcs_sysids)
        if t == "HEARTBEAT":
            if allowed:
                self.last_heartbeat_wall = wall_s
            return
        target_sys = getattr(msg, "target_system", self.sysid)  # broadcasts carry none
        if target_sys not in (0, self.sysid):
            return
        if not allowed:
            self.counters["foreign_commands"] += 1
            if wall_s >= self._next_foreign_note_wall:  # one note per second at most
                self._next_foreign_note_wall = wall_s + 1.0
                self.events.note(Severity.WARNING, f"refused {t[:20]} from sysid {src_sys}")
            if t in COMMANDS:
                to_ground.append(ack(msg, mavlink.MAV_RESULT_DENIED))
            elif t == "MISSION_COUNT":  # a refused request is answered, never ignored
                to_ground.append(mavlink.MAVLink_mission_ack_message(
                    src_sys, msg.get_srcComponent(), mavlink.MAV_MISSION_DENIED,
                    getattr(msg, "mission_type", 0)))
            return
        if t == "SETUP_SIGNING":
            self._setup_signing(msg)
        elif t in COMMANDS:
            to_ground.append(self.commands.handle(msg, to_sim))
            to_ground.extend(self.commands.replies)
            self.commands.replies.clear()
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self.guidance.setpoint(decode_setpoint(msg), wall_s)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self.guidance.setpoint(decode_global_setpoint(msg, geo_origin(self.params)), wall_s)
        elif t.startswith("MISSION_"):
            to_ground.extend(self.missions.handle(msg, wall_s))
        elif t == "PARAM_REQUEST_LIST":
            for i, (name, value) in enumerate(self.params.items()):
                to_ground.append(param_value(name, value, i))
        elif t == "PARAM_REQUEST_READ":
            try:
                if msg.param_index >= 0:
                    name, value = self.params.by_index(msg.param_index)
                else:
                    name = param_id(msg.param_id)
                    value = self.params[name]
                to_ground.append(param_value(name, value, self.params.index_of(name)))
            except (ParamError, KeyError):
                self.events.note(Severity.WARNING, f"param read: no {param_id(msg.param_id)!r}")
        elif t == "PARAM_SET":
            name = param_id(msg.param_id)
            try:
                self.params.set(name, float(msg.param_value))
            except ParamError as exc:
                self.events.note(Severity.WARNING, f"param refused: {exc}")
                if name not in PARAM_NAMES:
                    return
            to_ground.append(param_value(name, self.params[name], self.params.index_of(name)))

    def _setup_signing(self, msg: Any) -> None:
        """SETUP_SIGNING: a new key (all zero = signing off), refused while armed.

        The key is handed to the process (``signing_request``) and never written to an event.
        """
        if self.state.armed:
            self.counters["setup_signing_refused"] += 1
            self.events.note(Severity.WARNING, "signing setup refused: armed")
            return
        key = bytes(msg.secret_key)
        self.signing_request = (key, int(msg.initial_timestamp))
        self.events.note(
            Severity.INFO, "signing disabled" if not any(key) else "signing key updated"
        )
