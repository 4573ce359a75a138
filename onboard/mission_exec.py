"""Mission execution in AUTO: what each item does, when it is done, and the mission's end.

Item semantics (the protocol and validation are ``onboard.mission``'s):

* NAV_TAKEOFF: climb at TKOFF_RATE_MS (lift-off first if on the ground); done within
  WP_RADIUS_M of its altitude; aborted to LOITER if not done MIS_TKOFF_TMO_S after the climb
  reference got there.
* NAV_WAYPOINT: fly to it; done p1 seconds after coming within p2 (else WP_RADIUS_M) of it.
* NAV_LAND: land at its north/east; done on touch-down.
* NAV_DELAY: wait p1 s, or until the vehicle clock reads p2 h p3 min p4 s (p1 = -1).
* DO_GRIPPER: p2 = 1 grab, 0 release; done at once.
* DO_CHANGE_SPEED: p2 = speed m/s (-1: no change) for the waypoints after it; done at once.
  With a speed, a waypoint's target travels from the last target to it at that speed (a
  velocity feed-forward the outer loops track) and stops on it; without one (the default,
  reset when a mission starts) the target jumps to the waypoint and the MPCs choose the pace.

After the last item the vehicle holds the target in effect in LOITER. Pure: no MAVLink (the
item numbers are MAV_CMD's, pinned to the dialect by a unit test).
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING, Protocol

from onboard.estimator import Estimate
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Result, Severity, Target, travel
from qball_common.ids import MODES

if TYPE_CHECKING:
    from onboard.mission import Item


class ItemCommand(enum.IntEnum):
    """The MAV_CMD numbers of the items a mission may hold."""

    NAV_WAYPOINT = 16
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_DELAY = 93
    DO_CHANGE_SPEED = 178
    DO_GRIPPER = 211


class ItemSource(Protocol):
    """Where the uploaded items are (the mission protocol)."""

    items: list[Item]
    version: int  # bumps on every completed upload or clear


class FlightActions(Protocol):
    """What an item may ask of the rest of the autopilot."""

    def start_flight(self) -> None: ...

    def gripper(self, grab: bool) -> None: ...

    def set_mode(self, mode: int, why: str, keep_target: bool = False) -> Result: ...


class MissionExec:
    """The current item (``seq``), its hold, and the last item reported reached."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        events: Events,
        source: ItemSource,
        actions: FlightActions,
    ) -> None:
        self.state = state
        self.params = params
        self.events = events
        self.source = source
        self.actions = actions
        self.seq = -1
        self.reached = -1  # the last item done (MISSION_ITEM_REACHED)
        self.reached_n = 0  # items done so far: an item done again (a mission restarted) counts
        self._hold_until: float | None = None
        self._item_started = False
        self._item_t0 = 0.0
        self._version = source.version  # the upload begin() started (a newer one waits)

    def has_items(self) -> bool:
        return bool(self.source.items)

    def begin(self) -> None:
        """AUTO entered: from the first item (after a home placeholder at seq 0)."""
        items = self.source.items
        self.seq = 1 if items and getattr(items[0], "home_placeholder", False) else 0
        self.reached = -1
        self._version = self.source.version
        self._hold_until = None
        self._item_started = False
        self._item_t0 = self.state.vehicle_s
        self.state.speed_m_s = None  # each mission starts at the controllers' own pace

    @property
    def complete(self) -> bool:
        """The last item is done (or the mission aborted): MISSION_CURRENT's COMPLETE."""
        return bool(self.source.items) and self.seq >= len(self.source.items)

    def run(self, est: Estimate) -> None:
        """One control tick of the mission (AUTO and armed only)."""
        s = self.state
        if self.source.version != self._version:
            # a mission uploaded (or cleared) since begin(): none of its items runs until the
            # mission is started (MISSION_START, or AUTO entered again), not from where the
            # one before it was (arming in AUTO would otherwise fly its item `seq` at once)
            self._version = self.source.version
            if 0 <= self.seq:
                self.seq = -1
                if s.mode == MODES["AUTO"] and s.armed:
                    self.events.note(Severity.INFO, "new mission: holding until mission start")
        if s.mode != MODES["AUTO"] or not s.armed:
            return
        items = self.source.items
        if not 0 <= self.seq < len(items):
            return
        item = items[self.seq]
        t = s.vehicle_s
        if not self._item_started:
            self._item_started = True
            self._item_t0 = t
            if item.command == ItemCommand.NAV_TAKEOFF:
                if not s.flying:
                    self.actions.start_flight()
                s.target = Target(s.target.north_m, s.target.east_m, s.ref_alt_m)
                s.ramp = (item.alt_m, self.params["TKOFF_RATE_MS"])
                self.events.note(
                    Severity.INFO, f"takeoff to {item.alt_m:.2f} m (mission) t={t:.2f}"
                )
            elif item.command == ItemCommand.NAV_WAYPOINT:
                tg = s.target
                s.target = travel((tg.north_m, tg.east_m, tg.alt_m),
                                  (item.north_m, item.east_m, item.alt_m), s.speed_m_s)
                s.ramp = None
            elif item.command == ItemCommand.NAV_LAND:
                s.target = Target(item.north_m, item.east_m, s.ref_alt_m)
                s.ramp = (0.0, self.params["LAND_RATE_MS"])
            elif item.command == ItemCommand.NAV_DELAY:
                self._hold_until = item.delay_until_s(t)
            elif item.command == ItemCommand.DO_GRIPPER:
                self.actions.gripper(item.param2 == 1.0)
                self.advance()
                return
            elif item.command == ItemCommand.DO_CHANGE_SPEED:
                if item.param2 > 0.0:  # -1: no change (validated at upload)
                    s.speed_m_s = item.param2
                    self.events.note(Severity.INFO, f"speed {item.param2:.2f} m/s (mission)")
                self.advance()
                return
        if item.command == ItemCommand.NAV_TAKEOFF:
            if s.ramp is None and abs(est.alt_m - item.alt_m) < self.params["WP_RADIUS_M"]:
                self.advance()
            elif s.ramp is not None:
                self._item_t0 = t  # the time-out counts once the climb reference is there
            elif t - self._item_t0 >= self.params["MIS_TKOFF_TMO_S"]:
                alt = max(0.0, est.alt_m)  # resting on the floor reads 0.00, not -0.00
                self.abort(f"takeoff not reached: {alt:.2f} of {item.alt_m:.2f} m")
        elif item.command == ItemCommand.NAV_WAYPOINT:
            if self._hold_until is None:
                d = math.dist(
                    (est.pos_ned_m[0], est.pos_ned_m[1], est.alt_m),
                    (item.north_m, item.east_m, item.alt_m),
                )
                # p2: acceptance radius
                radius = item.param2 if item.param2 > 0 else self.params["WP_RADIUS_M"]
                if d < radius:
                    self._hold_until = t + item.param1
            elif t >= self._hold_until:
                self.advance()
        elif item.command == ItemCommand.NAV_LAND:
            if not s.flying:
                self.advance()
        elif item.command == ItemCommand.NAV_DELAY:
            if self._hold_until is not None and t + 1e-9 >= self._hold_until:
                self.advance()

    def advance(self) -> None:
        """The current item is done: on to the next, or the mission is complete."""
        self.reached = self.seq
        self.reached_n += 1
        self.seq += 1
        self._hold_until = None
        self._item_started = False
        if self.seq >= len(self.source.items):
            self.events.note(Severity.INFO, "mission complete")
            if self.state.flying:  # hold the last item's position (the target in effect)
                self.actions.set_mode(MODES["LOITER"], "mission complete", keep_target=True)

    def abort(self, why: str) -> None:
        """End the mission short of its last item: say why, hold the target in effect."""
        self.events.note(Severity.WARNING, f"{why}, aborted")  # STATUSTEXT: 50 chars
        self.seq = len(self.source.items)
        self._hold_until = None
        self._item_started = False
        self.state.ramp = None
        self.actions.set_mode(MODES["LOITER"], "mission aborted", keep_target=True)
