"""Missions on the vehicle: item validation and the MAVLink mission protocol, pure state machines.

Upload (ground -> vehicle): MISSION_COUNT, then we request each item with MISSION_REQUEST_INT,
re-requesting on a timeout (wall clock), and close with MISSION_ACK. Download: MISSION_REQUEST_LIST
-> MISSION_COUNT, then answer each MISSION_REQUEST_INT / MISSION_REQUEST with MISSION_ITEM_INT.
Frames: MAV_FRAME_LOCAL_NED (x north, y east, z down; x/y as int32 m * 1e4) and the global
frames GLOBAL / GLOBAL_INT (z AMSL) and GLOBAL_RELATIVE_ALT / _INT (z above home), converted
to local NED through the origin parameters at upload (``onboard.globalframe``); an item keeps
what was sent, so a download returns it as uploaded. Non-positional items (DO_*, NAV_DELAY)
in any frame (MAVSDK sends them in MAV_FRAME_MISSION).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from onboard.globalframe import GLOBAL_FRAMES, local_from_global
from qball_common.geo import GeoOrigin
from qball_common.link import mavlink
from qball_common.mission_items import LOCAL_XY_SCALE, WireItem, decode_item, encode_item

SUPPORTED_COMMANDS = {
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_DO_GRIPPER,
    mavlink.MAV_CMD_NAV_DELAY,
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
}
LOCAL_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED}
# ArduPilot's convention, which QGC WPL files and MAVProxy's `wp load` follow: item 0 a
# NAV_WAYPOINT in an AMSL global frame is the home position, not a place to fly. MAVSDK's
# first item (GLOBAL_RELATIVE_ALT, frame 3) is a real waypoint and is not matched.
HOME_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
XY_SCALE = LOCAL_XY_SCALE
REQUEST_TIMEOUT_S = 0.25
MAX_RETRIES = 8
MAX_ITEMS = 500


@dataclasses.dataclass(frozen=True, slots=True)
class Item:
    """One mission item in the local NED frame (metres)."""

    seq: int
    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    north_m: float
    east_m: float
    down_m: float
    autocontinue: int = 1
    home_placeholder: bool = False  # seq 0 in a global frame (QGC WPL, MAVProxy): not flown
    wire: WireItem | None = None  # as uploaded (a global item: its latitude, longitude)

    @property
    def alt_m(self) -> float:
        return -self.down_m

    def delay_until_s(self, started_s: float) -> float:
        """NAV_DELAY: the vehicle time (s) at which the delay ends."""
        if self.param1 == -1:
            return self.param2 * 3600.0 + self.param3 * 60.0 + self.param4
        return started_s + self.param1


def item_from_msg(msg: Any, origin: GeoOrigin | None = None) -> tuple[Item | None, int]:
    """Validate a MISSION_ITEM_INT / MISSION_ITEM; return (item, MAV_MISSION_RESULT).

    ``origin``: where local NED 0 is, for global-frame items (None: global frames refused).
    """
    wire = decode_item(msg)
    frame, command = wire.frame, wire.command
    params = [wire.param1, wire.param2, wire.param3, wire.param4]
    x, y, z = wire.x, wire.y, wire.z
    if wire.seq == 0 and command == mavlink.MAV_CMD_NAV_WAYPOINT and frame in HOME_FRAMES:
        return Item(0, command, frame, wire.param1, wire.param2, wire.param3, wire.param4,
                    north_m=x, east_m=y, down_m=z, autocontinue=wire.autocontinue,
                    home_placeholder=True, wire=wire), mavlink.MAV_MISSION_ACCEPTED
    if command not in SUPPORTED_COMMANDS:
        return None, mavlink.MAV_MISSION_UNSUPPORTED
    if command in (
        mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_LAND,
    ):
        if frame in GLOBAL_FRAMES and origin is not None:
            if command != mavlink.MAV_CMD_NAV_TAKEOFF and (
                    not all(math.isfinite(v) for v in (x, y, z)) or abs(x) > 90 or abs(y) > 180):
                return None, mavlink.MAV_MISSION_INVALID
            if command == mavlink.MAV_CMD_NAV_TAKEOFF:  # climbs where it stands: the height
                x, y = origin.lat_deg, origin.lon_deg  # only (QGC may send lat/lon 0 or NaN)
            local = local_from_global(origin, frame, x, y, z)
            if local is None:
                return None, mavlink.MAV_MISSION_INVALID
            x, y, z = local
        elif frame not in LOCAL_FRAMES:
            return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        if not all(math.isfinite(v) for v in (x, y, z)):
            return None, mavlink.MAV_MISSION_INVALID
        if abs(x) > 1e4 or abs(y) > 1e4 or abs(z) > 1e4:
            return None, mavlink.MAV_MISSION_INVALID
    if command == mavlink.MAV_CMD_DO_CHANGE_SPEED and not (
        params[1] == -1 or (math.isfinite(params[1]) and params[1] > 0)
    ):
        return None, mavlink.MAV_MISSION_INVALID_PARAM2  # a speed m/s, or -1: no change
    if command == mavlink.MAV_CMD_NAV_WAYPOINT and (
        not math.isfinite(params[0]) or not 0 <= params[0] <= 3600
    ):
        return None, mavlink.MAV_MISSION_INVALID_PARAM1
    if command == mavlink.MAV_CMD_NAV_TAKEOFF and not (-z > 0.05):
        return None, mavlink.MAV_MISSION_INVALID_PARAM7
    if command == mavlink.MAV_CMD_NAV_DELAY:
        # param1 >= 0: wait that many seconds; param1 = -1: wait until the vehicle clock reads
        # param2 h param3 min param4 s (the vehicle has no calendar: its day starts at boot).
        if not all(math.isfinite(v) for v in params):
            return None, mavlink.MAV_MISSION_INVALID
        if params[0] == -1:
            if not (0 <= params[1] <= 23 and 0 <= params[2] <= 59 and 0 <= params[3] < 60):
                return None, mavlink.MAV_MISSION_INVALID_PARAM2
        elif not 0 <= params[0] <= 86400:
            return None, mavlink.MAV_MISSION_INVALID_PARAM1
    if command == mavlink.MAV_CMD_DO_GRIPPER and params[1] not in (0.0, 1.0):
        return None, mavlink.MAV_MISSION_INVALID_PARAM2
    item = Item(wire.seq, command, frame, wire.param1, wire.param2, wire.param3, wire.param4,
                north_m=x, east_m=y, down_m=z, autocontinue=wire.autocontinue,
                wire=wire if frame in GLOBAL_FRAMES else None)
    return item, mavlink.MAV_MISSION_ACCEPTED


def item_to_msg(item: Item, target_sysid: int, target_compid: int) -> object:
    # current = 1 on item 0, as other autopilots answer a download (ground tools expect it)
    if item.wire is not None:  # a global item: as it was uploaded
        w = item.wire
        return encode_item(dataclasses.replace(w, seq=item.seq, current=int(item.seq == 0),
                                               mission_type=mavlink.MAV_MISSION_TYPE_MISSION),
                           target_sysid, target_compid)
    return encode_item(WireItem(item.seq, item.frame, item.command, int(item.seq == 0),
                                item.autocontinue, item.param1, item.param2, item.param3,
                                item.param4, item.north_m, item.east_m, item.down_m,
                                mavlink.MAV_MISSION_TYPE_MISSION), target_sysid, target_compid)


class MissionProtocol:
    """Vehicle side of the mission protocol: fed messages and the wall clock, it returns replies."""

    def __init__(self) -> None:
        # The core's checks of an item against the vehicle (the fence): a reason refuses it
        # with MISSION_ACK DENIED, and the reason goes to ``note`` (a STATUSTEXT).
        self.check_item: Callable[[Item], str | None] | None = None
        self.note: Callable[[str], None] | None = None
        self.origin: Callable[[], GeoOrigin] | None = None  # the global frame's, at upload
        self.items: list[Item] = []
        self.version = 0  # bumps on every completed upload or clear
        self._upload: dict[int, Item] | None = None
        self._upload_count = 0
        self._upload_peer = (0, 0)
        self._next_seq = 0
        self._last_request_s = 0.0
        self._retries = 0

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def handle(self, msg: Any, wall_s: float) -> list[object]:
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) not in (0, mavlink.MAV_MISSION_TYPE_MISSION):
            return [
                self._ack(src, mavlink.MAV_MISSION_UNSUPPORTED, getattr(msg, "mission_type", 0))
            ]
        if t == "MISSION_COUNT":
            count = int(msg.count)
            if count > MAX_ITEMS:
                return [self._ack(src, mavlink.MAV_MISSION_NO_SPACE)]
            if count == 0:
                self.items = []
                self.version += 1
                self._upload = None
                return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)]
            self._upload, self._upload_count, self._upload_peer = {}, count, src
            self._next_seq, self._retries = 0, 0
            return [self._request(wall_s)]
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if self._upload is None:
                return []
            seq = int(msg.seq)
            if seq != self._next_seq:
                return [self._request(wall_s)] if seq > self._next_seq else []
            item, result = item_from_msg(msg, None if self.origin is None else self.origin())
            if result == mavlink.MAV_MISSION_UNSUPPORTED_FRAME and self.note is not None:
                self.note(f"mission refused: item {seq} frame {int(msg.frame)} not supported")
            why = None if item is None or self.check_item is None else self.check_item(item)
            if why is not None:
                item, result = None, mavlink.MAV_MISSION_DENIED
                if self.note is not None:
                    self.note(f"mission refused: item {seq} {why}")
            if item is None:
                self._upload = None
                return [self._ack(src, result)]
            self._upload[seq] = item
            self._next_seq += 1
            self._retries = 0
            if self._next_seq == self._upload_count:
                self.items = [self._upload[i] for i in range(self._upload_count)]
                self.version += 1
                self._upload = None
                return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)]
            return [self._request(wall_s)]
        if t == "MISSION_REQUEST_LIST":
            return [
                mavlink.MAVLink_mission_count_message(
                    src[0], src[1], len(self.items), mavlink.MAV_MISSION_TYPE_MISSION
                )
            ]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                return [self._ack(src, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
            return [item_to_msg(self.items[seq], src[0], src[1])]
        if t == "MISSION_CLEAR_ALL":
            self.items = []
            self.version += 1
            self._upload = None
            return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)]
        return []

    def service(self, wall_s: float) -> list[object]:
        """Re-request the awaited item on a timeout; give up after MAX_RETRIES."""
        if self._upload is None or wall_s - self._last_request_s < REQUEST_TIMEOUT_S:
            return []
        self._retries += 1
        if self._retries > MAX_RETRIES:
            peer = self._upload_peer
            self._upload = None
            return [self._ack(peer, mavlink.MAV_MISSION_OPERATION_CANCELLED)]
        return [self._request(wall_s)]

    def _request(self, wall_s: float) -> object:
        self._last_request_s = wall_s
        return mavlink.MAVLink_mission_request_int_message(
            self._upload_peer[0],
            self._upload_peer[1],
            self._next_seq,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )

    @staticmethod
    def _ack(peer: tuple[int, int], result: int, mission_type: int = 0) -> object:
        return mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)
