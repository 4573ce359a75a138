"""The mission-item codec both ends of the mission protocol use: MISSION_ITEM_INT (or the
legacy MISSION_ITEM) <-> :class:`WireItem`, the item's fields with x/y in their natural unit.

MAVLink's MISSION_ITEM_INT carries x/y as int32: metres * 1e4 in the local frames, degrees *
1e7 in the global ones, as is in MAV_FRAME_MISSION; the legacy MISSION_ITEM carries floats.
What an item means (validation, execution, file formats) is each program's own.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from qball_common.link import mavlink

__all__ = ["INT32_MAX", "LOCAL_FRAMES", "LOCAL_XY_SCALE", "WireItem", "decode_item",
           "encode_item", "is_local_frame", "xy_scale"]

INT32_MAX = 2**31 - 1
LOCAL_XY_SCALE = 1e4  # MISSION_ITEM_INT local frames: x/y = metres * 1e4
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU,
                          mavlink.MAV_FRAME_LOCAL_OFFSET_NED})
# BODY_NED, BODY_OFFSET_NED, VISION_NED, and the FRD/FLU frames of common.xml: metric too
_OTHER_METRIC_FRAMES = frozenset({8, 9, 12, 20, 21, 22, 23, 24, 25})


def is_local_frame(frame: int) -> bool:
    """True for frames whose x/y are metres (MISSION_ITEM_INT scales them by 1e4)."""
    return frame in LOCAL_FRAMES or frame in _OTHER_METRIC_FRAMES


def xy_scale(frame: int) -> float:
    """Wire units per unit of x/y in ``frame`` (1e4 local, 1e7 global, 1 for MISSION)."""
    if is_local_frame(frame):
        return LOCAL_XY_SCALE
    if frame == mavlink.MAV_FRAME_MISSION:
        return 1.0
    return 1e7


@dataclasses.dataclass(frozen=True, slots=True)
class WireItem:
    """The fields of one mission item; x/y in metres (local frames) or degrees (global)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int = 0


def decode_item(msg: Any) -> WireItem:
    """The :class:`WireItem` of a received MISSION_ITEM_INT or MISSION_ITEM (values as sent)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        scale = xy_scale(msg.frame)
        x, y = msg.x / scale, msg.y / scale
    else:
        x, y = msg.x, msg.y
    return WireItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                    int(msg.autocontinue), float(msg.param1), float(msg.param2),
                    float(msg.param3), float(msg.param4), float(x), float(y), float(msg.z),
                    int(getattr(msg, "mission_type", 0)))


def encode_item(item: WireItem, target_sysid: int, target_compid: int) -> Any:
    """The MISSION_ITEM_INT of ``item``; ValueError when x or y overflows int32 on the wire."""
    scale = xy_scale(item.frame)
    x, y = round(item.x * scale), round(item.y * scale)
    for name, value in (("x", x), ("y", y)):
        if not -INT32_MAX - 1 <= value <= INT32_MAX:
            raise ValueError(f"mission item {item.seq}: {name} = {value} overflows int32")
    return mavlink.MAVLink_mission_item_int_message(
        target_sysid, target_compid, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, x, y, item.z,
        item.mission_type)
