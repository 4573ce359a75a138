"""Mission items, the "QGC WPL 110" text format and QGroundControl's ``.plan`` JSON files.

A mission is a list of :class:`MissionItem` as MAVLink carries it. In the vehicle's local frame,
MAV_FRAME_LOCAL_NED: ``x`` north m, ``y`` east m, ``z`` down m (altitude 0.8 m is
``z = -0.8``); in a global frame ``x``/``y`` are latitude/longitude (deg) and ``z`` the altitude
(m, AMSL or above home by the frame), which the autopilot converts to its local frame through
its origin parameters (ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M). The commands the
autopilot flies are NAV_TAKEOFF (z = target), NAV_WAYPOINT (param1 = hold s), NAV_LAND,
NAV_DELAY, DO_CHANGE_SPEED (param2 m/s) and DO_GRIPPER (param2 0 = release).

Frames read from a file from another tool:

- MAV_FRAME_LOCAL_NED (1): taken as is.
- MAV_FRAME_LOCAL_ENU (4): converted to NED on load (north = y_enu, east = x_enu,
  down = -z_enu); the item is stored as LOCAL_NED.
- MAV_FRAME_MISSION (2): taken as is (items whose x/y/z are not a position, e.g. DO_GRIPPER).
- Global frames GLOBAL (0), GLOBAL_RELATIVE_ALT (3), GLOBAL_INT (5), GLOBAL_RELATIVE_ALT_INT
  (6): a NAV_ item is kept as is (the vehicle converts it); a DO_ command (no position) is
  re-tagged MAV_FRAME_MISSION. Terrain frames (10, 11) are refused: the vehicle has no terrain.
  Index 0 as a NAV_WAYPOINT in frame 0 or 5 is QGC's and MAVProxy's home line: dropped on load
  (the vehicle sets home at arming; DO_SET_HOME moves it); the items after it are renumbered.
- A ``.plan`` file (QGC's JSON, ``mission.items`` of ``SimpleItem``s, ``params`` p1..p7 with
  null for NaN): each item as above; its ``plannedHomePosition`` is the home, not an item.

This module holds data and text only; the MAVLink encoding of an item is
:mod:`qball_common.mission_items` (shared with the autopilot), used by
:mod:`groundstation.mission_protocol`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from qball_common.mission_items import LOCAL_FRAMES, is_local_frame

__all__ = [
    "CMD_DO_GRIPPER",
    "CMD_NAV_LAND",
    "CMD_NAV_TAKEOFF",
    "CMD_NAV_WAYPOINT",
    "FRAME_LOCAL_ENU",
    "FRAME_LOCAL_NED",
    "FRAME_MISSION",
    "MissionFileError",
    "MissionItem",
    "dumps_qgc_wpl",
    "LOCAL_FRAMES",
    "is_local_frame",
    "load_mission",
    "load_qgc_plan",
    "load_qgc_wpl",
    "loads_qgc_plan",
    "loads_qgc_wpl",
    "save_qgc_wpl",
]

# MAV_FRAME numbers (common.xml); a unit test checks them against pymavlink.
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_LOCAL_ENU = 4
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_LOCAL_OFFSET_NED = 7
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11
GLOBAL_FRAMES = frozenset(
    {
        FRAME_GLOBAL,
        FRAME_GLOBAL_RELATIVE_ALT,
        FRAME_GLOBAL_INT,
        FRAME_GLOBAL_RELATIVE_ALT_INT,
        FRAME_GLOBAL_TERRAIN_ALT,
        FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
ACCEPTED_FRAMES = frozenset({FRAME_LOCAL_NED, FRAME_MISSION, FRAME_LOCAL_ENU})
TERRAIN_FRAMES = frozenset({FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT})

# MAV_CMD numbers (common.xml)
CMD_NAV_WAYPOINT = 16
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_GRIPPER = 211
CMD_NAV_DELAY = 93
CMD_DO_CHANGE_SPEED = 178
COMMAND_NAMES = {
    CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    CMD_NAV_LAND: "NAV_LAND",
    CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    CMD_NAV_DELAY: "NAV_DELAY",
    CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    CMD_DO_GRIPPER: "DO_GRIPPER",
}
NAV_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_LAND, CMD_NAV_TAKEOFF})

WPL_HEADER = "QGC WPL 110"


class MissionFileError(ValueError):
    """A mission file that cannot be read; the message names the file and line."""


@dataclasses.dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item, as MAVLink carries it (floats; metres in local frames).

    Parameters
    ----------
    seq : int
        Index in the mission, 0-based, no gaps.
    frame : int
        MAV_FRAME; LOCAL_NED (1) for positions, MISSION (2) for DO_ commands.
    command : int
        MAV_CMD: NAV_TAKEOFF 22, NAV_WAYPOINT 16, NAV_LAND 21, DO_GRIPPER 211.
    current : int
        1 on the item to start from (QGC marks item 0), else 0.
    autocontinue : int
        1 to go on to the next item when this one completes.
    param1, param2, param3, param4 : float
        Command parameters (NAV_WAYPOINT param1 = hold time s; DO_GRIPPER param2 0 = release).
        NaN means "default" in MAVLink and is allowed.
    x, y, z : float
        LOCAL_NED: north m, east m, down m. Must be finite.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("seq", 0, 65535),
            ("frame", 0, 255),
            ("command", 0, 65535),
            ("current", 0, 1),
            ("autocontinue", 0, 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"MissionItem.{name} = {value!r}: expected an int in {lo}..{hi}")
        for name in ("param1", "param2", "param3", "param4"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or math.isinf(value):
                raise ValueError(f"MissionItem.{name} = {value!r}: expected a finite float or NaN")
        for name in ("x", "y", "z"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"MissionItem.{name} = {value!r}: expected a finite float")

    @property
    def command_name(self) -> str:
        return COMMAND_NAMES.get(self.command, str(self.command))

    def to_dict(self) -> dict[str, float | int | str | None]:
        """Plain dict for JSON (NaN written as None)."""
        out: dict[str, float | int | str | None] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = None if isinstance(value, float) and math.isnan(value) else value
        out["command_name"] = self.command_name
        return out


def _fmt(value: float) -> str:
    """Shortest text that reads back to the same float."""
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return f"{value:.1f}"
    return repr(value)


def dumps_qgc_wpl(items: Sequence[MissionItem]) -> str:
    """The QGC WPL 110 text of ``items`` (tab-separated, one item a line)."""
    lines = [WPL_HEADER]
    for i, item in enumerate(items):
        if item.seq != i:
            raise ValueError(f"mission item {i} has seq {item.seq}: items must be numbered 0..n-1")
        fields = [
            str(item.seq),
            str(item.current),
            str(item.frame),
            str(item.command),
            *(_fmt(v) for v in (item.param1, item.param2, item.param3, item.param4)),
            *(_fmt(v) for v in (item.x, item.y, item.z)),
            str(item.autocontinue),
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def save_qgc_wpl(path: str | Path, items: Sequence[MissionItem]) -> Path:
    """Write ``items`` to ``path`` in QGC WPL 110; returns the path."""
    path = Path(path)
    path.write_text(dumps_qgc_wpl(items), encoding="utf-8")
    return path


def _parse_int(text: str, what: str, where: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise MissionFileError(f"{where}: {what} {text!r} is not a number") from None
    if not value.is_integer():
        raise MissionFileError(f"{where}: {what} {text!r} is not an integer")
    return int(value)


def _parse_float(text: str, what: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise MissionFileError(f"{where}: {what} {text!r} is not a number") from None


def loads_qgc_wpl(text: str, source: str = "<mission>") -> list[MissionItem]:
    """Parse QGC WPL 110 text; see the module docstring for the frames accepted.

    Raises
    ------
    MissionFileError
        With ``source:line N:`` and what is wrong on that line.
    """
    lines = text.splitlines()
    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    if first is None:
        raise MissionFileError(f"{source}: empty file, expected the header {WPL_HEADER!r}")
    header = lines[first].strip()
    if header != WPL_HEADER:
        raise MissionFileError(
            f"{source}:line {first + 1}: header {header[:40]!r} is not {WPL_HEADER!r}"
        )
    items: list[MissionItem] = []
    skipped = 0  # a home line at index 0 (see below)
    for lineno, line in enumerate(lines[first + 1 :], start=first + 2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{source}:line {lineno}"
        fields = line.split()
        if len(fields) != 12:
            raise MissionFileError(
                f"{where}: {len(fields)} fields, expected 12 (INDEX CURRENT FRAME COMMAND "
                "P1 P2 P3 P4 X Y Z AUTOCONTINUE)"
            )
        seq = _parse_int(fields[0], "index", where)
        current = _parse_int(fields[1], "current", where)
        frame = _parse_int(fields[2], "frame", where)
        command = _parse_int(fields[3], "command", where)
        p = [_parse_float(f, f"param{i + 1}", where) for i, f in enumerate(fields[4:8])]
        x, y, z = (_parse_float(f, n, where) for f, n in zip(fields[8:11], "xyz", strict=True))
        autocontinue = _parse_int(fields[11], "autocontinue", where)
        if seq != len(items) + skipped:
            raise MissionFileError(
                f"{where}: index {seq}, expected {len(items) + skipped} (no gaps)")
        if seq == 0 and command == 16 and frame in (0, 5):
            # QGC's and MAVProxy's export: index 0 a global-frame waypoint is the home
            # position, not a place to fly; the vehicle sets its own home at arming.
            skipped = 1
            continue
        seq -= skipped
        items.append(_item(where, seq, current, frame, command, p, x, y, z, autocontinue))
    return items


def _item(where: str, seq: int, current: int, frame: int, command: int, p: Sequence[float],
          x: float, y: float, z: float, autocontinue: int) -> MissionItem:
    """One item read from a file, its frame checked (see the module docstring)."""
    if command not in COMMAND_NAMES:
        known = ", ".join(f"{k} {v}" for k, v in sorted(COMMAND_NAMES.items()))
        raise MissionFileError(f"{where}: command {command} is not supported ({known})")
    if frame in TERRAIN_FRAMES and command in NAV_COMMANDS:
        raise MissionFileError(f"{where}: frame {frame} is terrain-relative; this vehicle has "
                               "no terrain model (use 3 GLOBAL_RELATIVE_ALT or 1 LOCAL_NED)")
    if frame in GLOBAL_FRAMES:
        if command not in NAV_COMMANDS:
            frame = FRAME_MISSION  # a DO_ command carries no position
        elif not (-90.0 <= x <= 90.0 and -180.0 <= y <= 180.0):
            raise MissionFileError(f"{where}: latitude {x} / longitude {y} out of range")
    elif frame == FRAME_LOCAL_ENU:
        x, y, z = y, x, -z  # ENU -> NED
        frame = FRAME_LOCAL_NED
    elif frame not in ACCEPTED_FRAMES:
        raise MissionFileError(
            f"{where}: frame {frame} is not supported "
            "(use 1 LOCAL_NED, 4 LOCAL_ENU, 2 MISSION or a global frame 0, 3, 5, 6)"
        )
    try:
        return MissionItem(seq, frame, command, current, autocontinue, p[0], p[1], p[2], p[3],
                           x, y, z)
    except ValueError as exc:
        raise MissionFileError(f"{where}: {exc}") from None


def loads_qgc_plan(text: str, source: str = "<plan>") -> list[MissionItem]:
    """Parse a QGroundControl ``.plan`` (JSON) file's mission: its ``SimpleItem``s in order.

    Raises
    ------
    MissionFileError
        Naming the file and the item (``mission.items[i]``) and what is wrong.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{source}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: not a QGC plan (fileType is not 'Plan')")
    mission = doc.get("mission")
    raw = mission.get("items") if isinstance(mission, dict) else None
    if not isinstance(raw, list):
        raise MissionFileError(f"{source}: no mission.items list")
    items: list[MissionItem] = []
    for i, it in enumerate(raw):
        where = f"{source}: mission.items[{i}]"
        if not isinstance(it, dict) or it.get("type") != "SimpleItem":
            kind = it.get("type") if isinstance(it, dict) else type(it).__name__
            raise MissionFileError(f"{where}: {kind!r} items are not supported (SimpleItem "
                                   "only: a survey or pattern must be exported as waypoints)")
        params = it.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: params must be a list of 7 values")
        vals: list[float] = []
        for k, v in enumerate(params):
            if v is None:
                vals.append(math.nan)
            elif isinstance(v, int | float) and not isinstance(v, bool):
                vals.append(float(v))
            else:
                raise MissionFileError(f"{where}: params[{k}] = {v!r} is not a number")
        try:
            command, frame = int(it["command"]), int(it["frame"])
        except (KeyError, TypeError, ValueError):
            raise MissionFileError(f"{where}: needs integer 'command' and 'frame'") from None
        if not all(math.isfinite(v) for v in vals[4:]):
            if command in NAV_COMMANDS:
                raise MissionFileError(f"{where}: a NAV_ item needs a latitude, longitude and "
                                       "altitude")
            vals[4:] = [0.0, 0.0, 0.0]
        items.append(_item(where, len(items), int(not items), frame, command, vals[:4],
                           vals[4], vals[5], vals[6], int(bool(it.get("autoContinue", True)))))
    return items


def _read_mission_text(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{path}: cannot read ({exc})") from None


def load_qgc_plan(path: str | Path) -> list[MissionItem]:
    """Read a QGC ``.plan`` file; errors name the file and item."""
    return loads_qgc_plan(_read_mission_text(path), source=str(path))


def load_mission(path: str | Path) -> list[MissionItem]:
    """A mission file by its name: ``.plan`` (QGC JSON), anything else QGC WPL 110."""
    if Path(path).suffix.lower() == ".plan":
        return load_qgc_plan(path)
    return load_qgc_wpl(path)


def load_qgc_wpl(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 110 file; errors name the file and line."""
    return loads_qgc_wpl(_read_mission_text(path), source=str(path))


def renumber(items: Iterable[MissionItem]) -> list[MissionItem]:
    """Copies of ``items`` numbered 0..n-1."""
    return [dataclasses.replace(item, seq=i) for i, item in enumerate(items)]
