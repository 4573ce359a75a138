"""What the geofence refuses before a flight gets there: uploaded mission items (and the
mission's speed) that the fence or its limits would not let the vehicle fly. Pure: the items
come decoded (``onboard.mission``, the edge, decodes them); the reason is a short text.

The breach itself (a failsafe rule, the hold at the fence) is in ``onboard.failsafes`` and the
core; set-points and take-offs are checked where they are accepted (``guidance``, ``modes``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from onboard.estimator import Estimator
from onboard.failsafes import fence_violation
from onboard.params import ParamStore
from onboard.state import FlightState

if TYPE_CHECKING:
    from onboard.mission import Item

__all__ = ["MissionFence"]

MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF = 16, 21, 22  # no pymavlink here
MAV_CMD_DO_CHANGE_SPEED = 178


class MissionFence:
    """The fence's check of uploaded items, against home as the fence sees it."""

    def __init__(self, state: FlightState, params: ParamStore, estimator: Estimator) -> None:
        self.state, self.params, self.estimator = state, params, estimator

    def home(self) -> tuple[float, float]:
        """Home as the fence sees it: set at arming; before, where arming would set it."""
        if self.state.armed:
            return self.state.home
        est = self.estimator.estimate()
        return (float(est.pos_ned_m[0]), float(est.pos_ned_m[1])) if est.valid else self.state.home

    def item_refusal(self, item: Item) -> str | None:
        """An uploaded item whose position or altitude the fence would not let it reach, or a
        speed above ``MIS_SPEED_MAX_MS``; None when the item may fly."""
        if item.home_placeholder:
            return None
        if item.command == MAV_CMD_DO_CHANGE_SPEED:
            top = self.params["MIS_SPEED_MAX_MS"]
            if item.param2 <= top:
                return None
            return f"speed {item.param2:g} m/s > MIS_SPEED_MAX_MS {top:g}"
        home = self.home()
        if item.command == MAV_CMD_NAV_TAKEOFF:
            return fence_violation(home[0], home[1], item.alt_m, home, self.params)
        if item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND):
            alt = 0.0 if item.command == MAV_CMD_NAV_LAND else item.alt_m
            return fence_violation(item.north_m, item.east_m, alt, home, self.params)
        return None
