"""Mission execution alone: each item's semantics on the pure rooms, the actions recorded."""

from __future__ import annotations

import numpy as np
from onboard_rooms import Rooms

from onboard.estimator import Estimate
from onboard.mission import Item
from onboard.mission_exec import ItemCommand as C
from onboard.state import Target
from qball_common.ids import MODES


def _item(seq: int, cmd: int, p1: float = 0.0, p2: float = 0.0, n: float = 0.0, e: float = 0.0,
          alt: float = 0.0, p3: float = 0.0, p4: float = 0.0) -> Item:
    return Item(seq, cmd, 1, p1, p2, p3, p4, n, e, -alt)


def _est(n: float, e: float, alt: float) -> Estimate:
    return Estimate(np.array([n, e, -alt]), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, True)


def _auto(items: list[Item]) -> Rooms:
    r = Rooms(items=items)
    r.modes.arm()
    r.modes.set_mode(MODES["AUTO"], "command")
    r.texts()
    return r


def test_takeoff_waypoint_hold_and_complete() -> None:
    r = _auto([_item(0, C.NAV_TAKEOFF, alt=0.8), _item(1, C.NAV_WAYPOINT, 2.0, 0.1, 1.0, 0.0, 0.8)])
    m, s = r.mission, r.state
    m.run(_est(0, 0, 0))
    assert r.actions.calls == [("start_flight",)] and s.flying
    assert s.ramp == (0.8, r.params["TKOFF_RATE_MS"])
    s.ramp = None
    radius = r.params["WP_RADIUS_M"]
    m.run(_est(0, 0, 0.8 - radius))  # strictly within
    assert m.seq == 0
    m.run(_est(0, 0, 0.8 - radius / 2))
    assert (m.seq, m.reached) == (1, 0)
    m.run(_est(0, 0, 0.8))
    assert s.target == Target(1.0, 0.0, 0.8)
    r.later(10.0)
    m.run(_est(1.0, 0.0, 0.8 - 0.099))  # within its own radius p2 = 0.1: hold 2 s from now
    r.later(11.99)
    m.run(_est(1.0, 0.0, 0.8))
    assert m.seq == 1
    r.later(12.0)
    m.run(_est(1.0, 0.0, 0.8))
    assert m.seq == 2 and m.reached == 1 and "mission complete" in r.texts()
    assert r.actions.calls[-1] == ("set_mode", MODES["LOITER"], "mission complete", True)
    assert s.target == Target(1.0, 0.0, 0.8)  # the last item's position, not "here"


def test_takeoff_not_reached_aborts() -> None:
    r = _auto([_item(0, C.NAV_TAKEOFF, alt=0.8), _item(1, C.NAV_LAND)])
    m, s = r.mission, r.state
    r.later(1.0)
    m.run(_est(0, 0, 0))
    s.ramp = None  # the climb reference got there at t = 1 s
    tmo = r.params["MIS_TKOFF_TMO_S"]
    r.later(1.0 + tmo - 0.01)
    m.run(_est(0, 0, 0.5))
    assert m.seq == 0
    r.later(1.0 + tmo)
    m.run(_est(0, 0, -0.001))
    assert r.texts()[-2:] == ["takeoff not reached: 0.00 of 0.80 m, aborted",
                              "mode LOITER (mission aborted)"]
    assert m.seq == 2 and s.mode == MODES["LOITER"]


def test_gripper_delay_and_land() -> None:
    r = _auto([_item(0, C.DO_GRIPPER, 1, 0.0), _item(1, C.NAV_DELAY, -1, 0, p3=1, p4=2.5),
               _item(2, C.NAV_LAND, n=0.5, e=0.5)])
    m, s = r.mission, r.state
    r.modes.start_flight()
    s.ref_alt_m = 0.8
    m.run(_est(0, 0, 0.8))
    assert ("gripper", False) in r.actions.calls and m.seq == 1
    m.run(_est(0, 0, 0.8))  # the delay starts: until 62.5 s on the vehicle clock
    r.later(62.5 - 1e-6)
    m.run(_est(0, 0, 0.8))
    assert m.seq == 1
    r.later(62.5)
    m.run(_est(0, 0, 0.8))
    assert m.seq == 2
    m.run(_est(0, 0, 0.8))
    assert s.target == Target(0.5, 0.5, 0.8) and s.ramp == (0.0, r.params["LAND_RATE_MS"])
    m.run(_est(0.5, 0.5, 0.0))
    assert m.seq == 2  # done on touch-down only
    s.flying = False
    m.run(_est(0.5, 0.5, 0.0))
    assert m.seq == 3


def test_nothing_happens_outside_auto() -> None:
    r = _auto([_item(0, C.NAV_TAKEOFF, alt=0.8)])
    r.state.mode = MODES["LOITER"]
    r.mission.run(_est(0, 0, 0))
    assert r.actions.calls == [] and not r.state.flying
