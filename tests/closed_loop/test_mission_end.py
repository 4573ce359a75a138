"""Missions fly to their end: the last item is reached and held, the end holds its position, and a
take-off that cannot reach its altitude aborts with a reason (in process, no sockets)."""

from __future__ import annotations

import numpy as np
from loop import Loop, command

from onboard.mission import Item
from qball_common.ids import MODES
from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams

LOCAL = mavlink.MAV_FRAME_LOCAL_NED


def _item(seq: int, cmd: int, n: float = 0.0, e: float = 0.0, alt: float = 0.8,
          p1: float = 0.0, p2: float = 0.0) -> Item:
    return Item(seq, cmd, LOCAL, p1, p2, 0.0, 0.0, n, e, -alt)


def _fly(loop: Loop, items: list[Item], seconds: float) -> None:
    loop.ap.missions.items = items
    loop.run(0.5)
    loop.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    loop.run(0.05)
    loop.set_mode("AUTO")
    loop.run(seconds)


def _reached(loop: Loop) -> list[int]:
    return [m.seq for m in loop.out_msgs if m.get_type() == "MISSION_ITEM_REACHED"]


def test_last_waypoint_is_reached_held_and_its_position_kept_after_the_end() -> None:
    loop = Loop()
    items = [
        _item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
        _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, n=1.0, p2=0.1),
        # the last item: reached within 5 cm, then held 3 s
        _item(2, mavlink.MAV_CMD_NAV_WAYPOINT, n=1.0, e=1.0, p1=3.0, p2=0.05),
    ]
    _fly(loop, items, 30.0)
    done = [i for i, e in enumerate(loop.events) if e == "mission complete"]
    assert done, loop.events
    assert _reached(loop) == [0, 1, 2]
    assert loop.ap.mode == MODES["LOITER"]
    # the end holds the last item's position, not where the vehicle happened to be
    tgt = loop.ap.target
    assert (tgt.north_m, tgt.east_m, tgt.alt_m) == (1.0, 1.0, 0.8)
    t, pos, _, _ = loop.arrays()
    end = pos[-1]
    assert np.linalg.norm(end - np.array([1.0, 1.0, -0.8])) < 0.05
    # "mission complete" came only after the hold: the vehicle was within 5 cm of the last
    # waypoint for 3 s before it (MISSION_ITEM_REACHED of item 2 is sent then)
    d = np.linalg.norm(pos - np.array([1.0, 1.0, -0.8]), axis=1)
    first_in = t[np.argmax(d < 0.05)]
    t_done = next(
        m.time_boot_ms for m in reversed(loop.out_msgs) if m.get_type() == "LOCAL_POSITION_NED"
    )
    assert t_done / 1e3 > first_in + 3.0


def test_mission_end_keeps_the_last_target_even_when_the_vehicle_is_elsewhere() -> None:
    loop = Loop()
    items = [
        _item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
        # a wide radius is "reached" at once; the end must still hold (2, 0), not "here"
        _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, n=2.0, p2=5.0),
    ]
    _fly(loop, items, 20.0)
    assert "mission complete" in loop.events
    tgt = loop.ap.target
    assert (tgt.north_m, tgt.east_m) == (2.0, 0.0)
    _, pos, _, _ = loop.arrays()
    assert abs(pos[-1][0] - 2.0) < 0.1  # and it flies there after the end


def test_takeoff_that_cannot_reach_its_altitude_aborts_with_a_reason() -> None:
    # 2.2 kg: more than four motors at full duty lift (4 x 120 x 0.04 = 19.2 N < 21.6 N)
    heavy = VehicleParams.load().replace(mass_kg=2.2)
    loop = Loop(params={"MIS_TKOFF_TMO_S": 4.0}, vehicle=heavy)
    items = [
        _item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
        _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, n=1.0, p2=0.1),
    ]
    _fly(loop, items, 15.0)
    aborted = [e for e in loop.events
               if e.startswith("takeoff not reached:") and e.endswith(", aborted")]
    assert aborted, loop.events
    assert " of 0.80 m" in aborted[0]
    assert "mission complete" not in loop.events
    assert loop.ap.mode == MODES["LOITER"]
    assert 1 not in _reached(loop)
    # ramp 0.8 m at 0.16 m/s = 5 s, then the 4 s time-out: aborted at ~9.5 s, not before
    t_abort = next(
        i for i, m in enumerate(loop.out_msgs)
        if m.get_type() == "STATUSTEXT" and "aborted" in str(m.text)
    )
    t_pos = [m.time_boot_ms for m in loop.out_msgs[:t_abort]
             if m.get_type() == "LOCAL_POSITION_NED"][-1] / 1e3
    assert 9.0 <= t_pos <= 10.5


def test_mission_start_in_auto_flies_the_mission_again_from_its_first_item() -> None:
    """A mission that ended with its landing leaves the vehicle disarmed in AUTO; MISSION_START
    (`gcs mission start`) then starts the (new) mission from its first item. It used to be
    ACCEPTED as a switch to the mode already in force, and nothing flew."""
    loop = Loop()
    _fly(loop, [_item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.6),
                _item(1, mavlink.MAV_CMD_NAV_LAND)], 20.0)
    assert loop.ap.mode == MODES["AUTO"] and not loop.ap.armed, loop.events
    n_acks = len(loop.acks)
    loop.send(command(mavlink.MAV_CMD_MISSION_START, 0, 0))  # disarmed: refused, with why
    loop.run(0.05)
    assert [(a.command, a.result) for a in loop.acks[n_acks:]] == [
        (mavlink.MAV_CMD_MISSION_START, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)]
    assert "mission start refused: arm first" in loop.events
    # a new upload (three items: the old mission's position, 2, is one of them) ...
    loop.ap.missions.items = [_item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                              _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, n=1.0, p2=0.1),
                              _item(2, mavlink.MAV_CMD_NAV_TAKEOFF, alt=1.2)]
    loop.ap.missions.version += 1  # (as a completed MISSION_COUNT/ITEM exchange bumps it)
    n_reached, n_acks = len(_reached(loop)), len(loop.acks)
    loop.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    loop.run(1.0)  # ... is not flown from there on arming in AUTO: it waits for its start
    _, pos, _, _ = loop.arrays()
    assert loop.ap.armed and -pos[-1][2] < 0.05
    assert "new mission: holding until mission start" in loop.events
    loop.send(command(mavlink.MAV_CMD_MISSION_START, 0, 0))
    loop.run(15.0)
    acks = [(a.command, a.result) for a in loop.acks[n_acks:]]
    assert (mavlink.MAV_CMD_MISSION_START, mavlink.MAV_RESULT_ACCEPTED) in acks
    assert "mission started again from its first item" in loop.events
    assert _reached(loop)[n_reached:] == [0, 1, 2]
    _, pos, _, _ = loop.arrays()
    assert np.linalg.norm(pos[-1] - np.array([1.0, 0.0, -1.2])) < 0.1  # its last item


def test_a_mission_started_again_in_flight_reports_its_items_again() -> None:
    """MISSION_START in flight, after item 0 only: item 0 is reached (and reported) again."""
    loop = Loop()
    _fly(loop, [_item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, n=1.0, p1=20.0, p2=0.05)], 8.0)
    assert _reached(loop) == [0], _reached(loop)
    loop.send(command(mavlink.MAV_CMD_MISSION_START, 0, 0))
    loop.run(6.0)
    assert _reached(loop) == [0, 0], _reached(loop)
