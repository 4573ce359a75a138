"""Scene channels for Foxglove's 3D panel, derived from the MAVLink a recorder sees.

Beside the recorder's own derived channels (poses, ``/tf``, horizon, events) a
:class:`SceneDeriver` adds:

- ``/reference/pose`` (``foxglove.PoseInFrame``): the autopilot's target in effect
  (``POSITION_TARGET_LOCAL_NED`` of 1/1), heading from its yaw;
- ``/scene/mission`` (``foxglove.SceneUpdate``): the mission path (a line through the take-off
  point and every NAV_WAYPOINT) and a sphere per waypoint, from the items given at start (the
  scenario's mission) or the ``MISSION_ITEM_INT`` the vehicle sends (a download);
- ``/scene/fence`` (``foxglove.SceneUpdate``): the autopilot's box fence, ``FENCE_XY_M``
  half-width around home and ``FENCE_ALT_M`` ceiling (onboard defaults until a PARAM_VALUE
  says otherwise);
- ``/scene/trail`` (``foxglove.SceneUpdate``): the flown trail, a line through the truth
  positions (the estimate's when no truth is on the link), a point per 2 cm moved.

Frame ``world`` as the recorder's: x north, y west, z up, ``(n, e, d) -> (n, -e, -d)``. The
mission and fence entities are re-sent every ``repeat_s`` of receive time so a viewer that
seeks into the file still draws them; the trail every ``trail_period_s`` or 10 new points
(a lockstep flight runs many times faster than its receive time).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from groundstation.schemas import FOXGLOVE_SCHEMAS
from qball_common.ids import param_id
from qball_common.param_table import AUTOPILOT

__all__ = ["SCENE_SCHEMA_NAME", "DerivedMessage", "SceneDeriver", "mission_from_wpl",
           "scene_schema_bytes"]

SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
_SCHEMA_FILE = Path(__file__).parent / "foxglove" / "SceneUpdate.schema.json"
DerivedMessage = tuple[str, str, bytes, bytes]  # topic, schema name, schema JSON, message JSON
# the autopilot's defaults, from the table it serves
FENCE_DEFAULTS = {s.name: s.default for s in AUTOPILOT if s.name in ("FENCE_XY_M", "FENCE_ALT_M")}
_NAV_WAYPOINT, _NAV_TAKEOFF = 16, 22
_TRAIL_MAX = 5000  # points kept (oldest dropped): 100 s at 0.5 m/s per 2 cm


@functools.cache
def scene_schema_bytes() -> bytes:
    """The JSON Schema of ``foxglove.SceneUpdate`` (vendored, see ``foxglove/README.md``)."""
    return json.dumps(json.loads(_SCHEMA_FILE.read_text())).encode()


@functools.cache
def _pose_schema() -> bytes:
    return json.dumps(FOXGLOVE_SCHEMAS["foxglove.PoseInFrame"]).encode()


def scene_channels() -> list[tuple[str, str, bytes]]:
    """(topic, schema name, schema) of every channel :class:`SceneDeriver` writes (a live view
    makes them before its first client: ``groundstation.live``)."""
    scene = scene_schema_bytes()
    return [("/scene/mission", SCENE_SCHEMA_NAME, scene),
            ("/scene/fence", SCENE_SCHEMA_NAME, scene), ("/scene/trail", SCENE_SCHEMA_NAME, scene),
            ("/reference/pose", "foxglove.PoseInFrame", _pose_schema())]


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _world(n: float, e: float, d: float) -> dict[str, float]:
    return {"x": float(n), "y": -float(e), "z": -float(d)}


_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _line(points: list[dict[str, float]], color: dict[str, float], thickness: float,
          kind: int = 0) -> dict[str, Any]:
    return {"type": kind, "pose": _IDENTITY, "thickness": thickness, "scale_invariant": False,
            "points": points, "color": color, "colors": [], "indices": []}


def _entity(t_ns: int, eid: str, *, lines: list[Any] | None = None,
            spheres: list[Any] | None = None, texts: list[Any] | None = None) -> dict[str, Any]:
    """A complete SceneEntity (the schema requires every field)."""
    return {"timestamp": _time(t_ns), "frame_id": "world", "id": eid,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
            "arrows": [], "cubes": [], "spheres": spheres or [], "cylinders": [],
            "lines": lines or [], "triangles": [], "texts": texts or [], "models": []}


def mission_from_wpl(text: str) -> list[tuple[int, float, float, float]]:
    """(command, north, east, down) of the local-frame items of a QGC WPL 110 text, read
    leniently (the scenarios' missions hold NAV_DELAY items the upload loader refuses)."""
    out = []
    for line in text.splitlines()[1:]:
        f = line.split("\t")
        try:
            if len(f) >= 12 and int(f[2]) in (1, 7):  # MAV_FRAME_LOCAL_NED, LOCAL_OFFSET_NED
                out.append((int(f[3]), float(f[8]), float(f[9]), float(f[10])))
        except ValueError:
            continue
    return out


class SceneDeriver:
    """Turns MAVLink messages into the scene channels above (pure: no I/O, no clock).

    Parameters
    ----------
    mission : iterable of (command, north_m, east_m, down_m), optional
        The mission flown (e.g. the scenario's), MAV_CMD numbers; others are ignored.
    repeat_s : float
        Re-send the mission and fence at least this often (receive time), s.
    trail_period_s : float
        Send the trail at most this often, s.
    """

    def __init__(self, mission: Iterable[tuple[int, float, float, float]] | None = None,
                 repeat_s: float = 2.0, trail_period_s: float = 0.5) -> None:
        self.repeat_ns = int(repeat_s * 1e9)
        self.trail_ns = int(trail_period_s * 1e9)
        self.mission: list[tuple[int, float, float, float]] = list(mission or [])
        self.fence = dict(FENCE_DEFAULTS)
        self._download: dict[int, tuple[int, float, float, float]] = {}
        self._trail: list[dict[str, float]] = []
        self._trail_src: int | None = None  # 25 once truth is seen, else 1
        self._last_static_ns: int | None = None
        self._last_trail_ns: int | None = None
        self._dirty_static = True
        self._dirty_trail = False
        self._new_points = 0

    def feed(self, msg: Any, t_ns: int) -> list[DerivedMessage]:
        """The scene messages that ``msg`` (received at ``t_ns``) makes due."""
        out: list[DerivedMessage] = []
        name = msg.get_type()
        comp = msg.get_srcComponent()
        if name == "POSITION_TARGET_LOCAL_NED" and comp == 1:
            out.append(self._reference(msg, t_ns))
        elif name == "LOCAL_POSITION_NED":
            self._track(msg, comp)
        elif name == "PARAM_VALUE":
            pid = param_id(msg.param_id)
            if pid in self.fence and math.isfinite(msg.param_value) \
                    and self.fence[pid] != float(msg.param_value):
                self.fence[pid] = float(msg.param_value)
                self._dirty_static = True
        elif name == "MISSION_ITEM_INT" and comp == 1 and msg.frame in (1, 7):  # local frames
            self._download[int(msg.seq)] = (int(msg.command), msg.x / 1e4, msg.y / 1e4,
                                            float(msg.z))
            if len(self._download) and max(self._download) + 1 == len(self._download):
                self.mission = [self._download[k] for k in sorted(self._download)]
                self._dirty_static = True
        if self._dirty_static or self._last_static_ns is None \
                or t_ns - self._last_static_ns >= self.repeat_ns:
            out.extend(self._static(t_ns))
        if self._dirty_trail and (self._last_trail_ns is None or self._new_points >= 10
                                  or t_ns - self._last_trail_ns >= self.trail_ns):
            out.append(self._trail_msg(t_ns))
        return out

    # -- pieces ---------------------------------------------------------------------------
    def _reference(self, msg: Any, t_ns: int) -> DerivedMessage:
        yaw = float(msg.yaw) if math.isfinite(msg.yaw) else 0.0
        # NED yaw quaternion (cos y/2, 0, 0, sin y/2) in the FLU world: (w, x, -y, -z)
        pose = {"position": _world(msg.x, msg.y, msg.z) if all(
            math.isfinite(v) for v in (msg.x, msg.y, msg.z)) else _world(0, 0, 0),
            "orientation": {"x": 0.0, "y": 0.0, "z": -math.sin(yaw / 2), "w": math.cos(yaw / 2)}}
        data = {"timestamp": _time(t_ns), "frame_id": "world", "pose": pose}
        return ("/reference/pose", "foxglove.PoseInFrame", _pose_schema(),
                json.dumps(data, separators=(",", ":")).encode())

    def _track(self, msg: Any, comp: int) -> None:
        if comp == 25:
            if self._trail_src != 25:  # truth wins over the estimate from its first sample
                self._trail_src, self._trail = 25, []
        elif comp == 1 and self._trail_src in (None, 1):
            self._trail_src = 1
        else:
            return
        if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
            return
        p = _world(msg.x, msg.y, msg.z)
        if self._trail:
            q = self._trail[-1]
            if math.dist((p["x"], p["y"], p["z"]), (q["x"], q["y"], q["z"])) < 0.02:
                return
        self._trail.append(p)
        del self._trail[:-_TRAIL_MAX]
        self._dirty_trail = True
        self._new_points += 1

    def _static(self, t_ns: int) -> list[DerivedMessage]:
        self._last_static_ns, self._dirty_static = t_ns, False
        out = []
        pts, spheres, texts = [], [], []
        k = 0
        for cmd, n, e, d in self.mission:
            if cmd == _NAV_TAKEOFF:
                pts.append(_world(0.0, 0.0, d))  # climbs over home
            elif cmd == _NAV_WAYPOINT:
                k += 1
                p = _world(n, e, d)
                pts.append(p)
                pose = {"position": p, "orientation": _IDENTITY["orientation"]}
                spheres.append({"pose": pose, "size": {"x": 0.1, "y": 0.1, "z": 0.1},
                                "color": _color(0.1, 0.7, 0.2, 0.8)})
                texts.append({"pose": pose, "billboard": True, "font_size": 14.0,
                              "scale_invariant": True, "color": _color(1, 1, 1), "text": f"WP{k}"})
        mission = {"deletions": [], "entities": [
            _entity(t_ns, "mission", lines=[_line(pts, _color(0.1, 0.7, 0.2, 0.9), 0.02)]
                    if len(pts) > 1 else [], spheres=spheres, texts=texts)]}
        out.append(("/scene/mission", SCENE_SCHEMA_NAME, scene_schema_bytes(),
                    json.dumps(mission, separators=(",", ":")).encode()))
        h, top = self.fence["FENCE_XY_M"], self.fence["FENCE_ALT_M"]
        corners = [(h, h), (h, -h), (-h, -h), (-h, h)]
        edges = []
        for i in range(4):  # floor and ceiling squares and the four uprights, as LINE_LIST
            (a, b), (c, d) = corners[i], corners[(i + 1) % 4]
            for z in (0.0, top):
                edges += [{"x": a, "y": b, "z": z}, {"x": c, "y": d, "z": z}]
            edges += [{"x": a, "y": b, "z": 0.0}, {"x": a, "y": b, "z": top}]
        fence = {"deletions": [], "entities": [
            _entity(t_ns, "fence", lines=[_line(edges, _color(0.9, 0.2, 0.2, 0.7), 0.01, 2)])]}
        out.append(("/scene/fence", SCENE_SCHEMA_NAME, scene_schema_bytes(),
                    json.dumps(fence, separators=(",", ":")).encode()))
        return out

    def _trail_msg(self, t_ns: int) -> DerivedMessage:
        self._last_trail_ns, self._dirty_trail, self._new_points = t_ns, False, 0
        color = _color(0.2, 0.5, 1.0) if self._trail_src == 25 else _color(1.0, 0.6, 0.1)
        trail = {"deletions": [], "entities": [
            _entity(t_ns, "trail", lines=[_line(list(self._trail), color, 0.015)])]}
        return ("/scene/trail", SCENE_SCHEMA_NAME, scene_schema_bytes(),
                json.dumps(trail, separators=(",", ":")).encode())
