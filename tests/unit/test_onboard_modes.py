"""The mode state machine alone: arming, mode changes, take-off and landing, on the pure rooms."""

from __future__ import annotations

import numpy as np
import pytest
from onboard_rooms import Rooms

from onboard.estimator import Estimate
from onboard.mission import Item
from onboard.mission_exec import ItemCommand
from onboard.state import Result, Target
from qball_common.ids import MODES


def _flying(r: Rooms, alt_m: float = 0.8) -> None:
    assert r.modes.arm() == Result.ACCEPTED
    assert r.modes.takeoff(alt_m) == Result.ACCEPTED
    r.state.ref_alt_m = alt_m  # the climb is done
    r.state.ramp = None
    r.texts()


def _est(n: float, e: float, alt: float) -> Estimate:
    return Estimate(np.array([n, e, -alt]), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, True)


def test_arm_needs_a_fresh_estimate_on_the_ground() -> None:
    r = Rooms(start=(1.0, 2.0, 0.0))
    r.later(0.6)  # mocap 0.6 s old
    assert r.modes.arm() == Result.TEMPORARILY_REJECTED
    assert r.texts() == ["arm refused: no position estimate"]
    assert not r.state.armed
    assert Rooms(start=(0.0, 0.0, 0.2)).modes.arm() == Result.DENIED  # not on the floor
    r = Rooms(start=(1.0, 2.0, 0.0))
    assert r.modes.arm() == Result.ACCEPTED and r.state.armed
    assert r.state.home == (1.0, 2.0) and r.state.target == Target(1.0, 2.0, 0.0)
    assert r.modes.arm() == Result.ACCEPTED and r.texts() == ["armed"]  # idempotent


def test_disarm_in_flight_needs_force() -> None:
    r = Rooms()
    _flying(r)
    assert r.modes.disarm(force=False) == Result.DENIED and r.state.armed
    assert r.texts() == ["disarm refused: in flight"]
    assert r.modes.disarm(force=True) == Result.ACCEPTED
    assert not r.state.armed and not r.state.flying and r.stack.controllers == {}
    assert r.texts() == ["disarmed (command)"]


def test_takeoff_bounds_retry_and_mode() -> None:
    r = Rooms()
    assert r.modes.takeoff(1.0) == Result.TEMPORARILY_REJECTED  # disarmed
    r.modes.arm()
    fence = r.params["FENCE_ALT_M"]
    for bad in (0.09, fence + 0.01, float("nan")):
        assert r.modes.takeoff(bad) == Result.DENIED
    assert r.modes.takeoff(1.0) == Result.ACCEPTED
    assert r.state.mode == MODES["GUIDED"] and r.state.flying
    assert r.state.ramp == (1.0, r.params["TKOFF_RATE_MS"])
    assert set(r.stack.controllers) == {"north", "east", "alt"}
    assert r.modes.takeoff(1.0) == Result.ACCEPTED  # a retry of the same take-off
    assert r.modes.takeoff(1.5) == Result.TEMPORARILY_REJECTED


def test_mode_changes() -> None:
    r = Rooms(start=(1.0, 2.0, 0.0))
    assert r.modes.set_mode(7, "command") == Result.DENIED  # not a mode of ours
    assert r.modes.set_mode(MODES["AUTO"], "command") == Result.DENIED
    assert r.texts() == ["AUTO refused: no mission"]
    _flying(r)
    assert r.modes.set_mode(MODES["STABILIZE"], "command") == Result.DENIED  # in flight
    r.state.target = Target(4.0, 5.0, 0.8)
    assert r.modes.set_mode(MODES["LOITER"], "command") == Result.ACCEPTED
    assert (r.state.target.north_m, r.state.target.east_m) == pytest.approx((1.0, 2.0))  # here
    assert r.modes.set_mode(MODES["RTL"], "command") == Result.ACCEPTED
    assert r.state.target == Target(1.0, 2.0, 0.8)
    assert r.modes.set_mode(MODES["LAND"], "command") == Result.ACCEPTED
    assert r.state.ramp == (0.0, r.params["LAND_RATE_MS"])
    assert r.texts() == ["mode LOITER (command)", "mode RTL (command)", "mode LAND (command)"]
    assert r.modes.set_mode(MODES["LAND"], "command") == Result.ACCEPTED and r.texts() == []


def test_auto_starts_the_mission_from_its_first_item() -> None:
    item = Item(0, ItemCommand.NAV_WAYPOINT, 1, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, -0.8)
    r = Rooms(items=[item])
    assert r.modes.set_mode(MODES["AUTO"], "command") == Result.TEMPORARILY_REJECTED  # disarmed
    r.modes.arm()
    assert r.modes.set_mode(MODES["AUTO"], "command") == Result.ACCEPTED
    assert r.mission.seq == 0 and r.state.mode == MODES["AUTO"]


def test_landed_disarms_at_the_floor_only() -> None:
    r = Rooms()
    _flying(r)
    r.modes.set_mode(MODES["LAND"], "command")
    r.state.ref_alt_m = 0.0
    assert not r.modes.landed(_est(0.0, 0.0, 0.05))  # strictly below 5 cm
    assert r.modes.landed(_est(0.0, 0.0, 0.049))
    assert not r.state.armed and not r.state.flying and r.state.ramp is None
    assert r.texts()[-2:] == ["landed", "disarmed (landed)"]
