"""Global-frame positions (missions, set-points, DO_REPOSITION, DO_SET_HOME) into the local
NED frame the autopilot flies in, through the origin parameters (``ORIGIN_*``).

MAVLink's global frames: GLOBAL (0) and GLOBAL_INT (5) carry the altitude AMSL;
GLOBAL_RELATIVE_ALT (3) and GLOBAL_RELATIVE_ALT_INT (6) the altitude above home. Home is on
the floor (local down 0: arming sets it where the vehicle stands, DO_SET_HOME moves it north
and east), so a relative altitude is the height above the floor. Terrain frames (10, 11) have no
terrain model here and are not converted. Pure: the frame numbers are MAV_FRAME's (pinned to
the dialect by a unit test), the geodesy is ``qball_common.geo``'s.
"""

from __future__ import annotations

import enum
import math

from qball_common.geo import GeoOrigin, ned_from_geodetic


class Frame(enum.IntEnum):
    """The MAV_FRAME numbers the autopilot converts."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


AMSL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_INT})
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
GLOBAL_FRAMES = AMSL_FRAMES | RELATIVE_FRAMES


def local_from_global(origin: GeoOrigin, frame: int, lat_deg: float, lon_deg: float,
                      alt_m: float) -> tuple[float, float, float] | None:
    """Local NED (m) of a global-frame point; None for a frame that is not converted.

    ``alt_m`` is AMSL in GLOBAL/GLOBAL_INT, above home (the floor) in the relative frames.
    """
    if frame not in GLOBAL_FRAMES:
        return None
    amsl = alt_m if frame in AMSL_FRAMES else origin.alt_m + alt_m
    north, east, down = ned_from_geodetic(origin, lat_deg, lon_deg, amsl)
    if not all(math.isfinite(v) for v in (north, east, down)):
        return None
    return north, east, down
