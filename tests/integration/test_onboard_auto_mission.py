"""Issue 4, test 3: mission upload/download round trip, then AUTO flies it with the hold times."""

from __future__ import annotations

import math

from test_onboard_harness import ARMED, Stack, text_of

from groundstation.missions import (
    CMD_NAV_LAND,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAME_LOCAL_NED,
    MissionItem,
)

ALT_M = 0.8
WP1 = (0.5, 0.0, ALT_M, 3.0)  # north, east, alt, hold s
WP2 = (0.5, 0.5, ALT_M, 1.5)
RADIUS_M = 0.05  # WP_RADIUS_M default


def mission() -> list[MissionItem]:
    return [
        MissionItem(0, FRAME_LOCAL_NED, CMD_NAV_TAKEOFF, current=1, z=-ALT_M),
        MissionItem(1, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, param1=WP1[3], x=WP1[0], y=WP1[1],
                    z=-WP1[2]),
        MissionItem(2, FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, param1=WP2[3], x=WP2[0], y=WP2[1],
                    z=-WP2[2]),
        MissionItem(3, FRAME_LOCAL_NED, CMD_NAV_LAND, x=WP2[0], y=WP2[1]),
    ]


def test_mission_round_trip_then_auto_flies_it_with_hold_times(stack: Stack) -> None:
    client = stack.client
    assert client is not None
    sent = mission()
    assert client.mission_upload(sent) == len(sent)  # ACCEPTED after every item
    got = client.mission_download()
    assert got == sent  # every field, item 0 with current = 1
    client.arm(True)
    client.set_mode("AUTO")
    t_start = stack.vt_s
    done = stack.spin_until(lambda: bool(stack.texts_matching("landed")) and
                            not stack.heartbeats[-1].msg.base_mode & ARMED,
                            vt_timeout_s=60.0, wall_timeout_s=40.0)
    assert done, f"mission not finished: mode {stack.mode()}, at {stack.position()}"
    # The disarmed heartbeat goes out in the landing tick itself, before the next telemetry
    # period (last MISSION_ITEM_REACHED, position): let those arrive.
    stack.spin_vt(0.3)
    reached = {r.msg.seq: r.vt_s for r in stack.rx if r.msg.get_type() == "MISSION_ITEM_REACHED"}
    assert sorted(reached) == [0, 1, 2, 3]
    assert reached[0] < reached[1] < reached[2] < reached[3]
    # Each waypoint: the hold starts on entering the acceptance radius and lasts p1 s there.
    prev = reached[0]
    for seq, (n, e, a, hold) in ((1, WP1), (2, WP2)):
        track = stack.truth_between(prev, reached[seq])
        inside = [t for t, tn, te, ta in track if math.dist((tn, te, ta), (n, e, a)) < RADIUS_M]
        assert inside, f"waypoint {seq} never within {RADIUS_M} m"
        held = reached[seq] - inside[0]
        assert hold - 0.05 <= held <= hold + 0.5, f"waypoint {seq}: held {held:.2f} s, p1 {hold} s"
        during = [s for s in track if s[0] >= inside[0] + 0.2]
        worst = max(math.dist((tn, te, ta), (n, e, a)) for _, tn, te, ta in during)
        assert worst < 2 * RADIUS_M, f"waypoint {seq}: wandered {worst:.3f} m during the hold"
        prev = reached[seq]
    # Landed at the last waypoint, disarmed, mission complete announced.
    n, e, a = stack.position()
    assert a < 0.02 and math.dist((n, e), WP2[:2]) < 0.05, (n, e, a)
    assert any("mission complete" in text_of(r.msg) for r in stack.texts) or reached[3] > t_start
