"""The router's decision alone: pymavlink messages built with its codec, no socket."""

from __future__ import annotations

from typing import Any

from onboard.routing import Route, route_ground
from qball_common.link import mavlink


def _rx(msg: Any, sysid: int = 255) -> Any:
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mavlink.MAVLink(None, srcSystem=sysid)))[0]


def test_routes() -> None:
    to_sim = _rx(mavlink.MAVLink_param_request_read_message(1, 25, b"SIM_X", -1))
    assert route_ground(to_sim, 255) == Route(to_core=False, to_sim=True)
    assert route_ground(_rx(mavlink.MAVLink_param_request_read_message(0, 25, b"SIM_X", -1)),
                        255) == Route(False, True)  # any system, the emulator's component
    assert route_ground(_rx(mavlink.MAVLink_param_request_read_message(1, 25, b"X", -1), 7),
                        255) == Route(True, False)  # a stranger: the core refuses and counts it
    assert route_ground(_rx(mavlink.MAVLink_param_request_read_message(1, 1, b"X", -1)),
                        255) == Route(True, False)
    assert route_ground(_rx(mavlink.MAVLink_param_request_list_message(1, 0)), 255) == \
        Route(True, True)  # a broadcast both components answer
    assert route_ground(_rx(mavlink.MAVLink_mission_request_list_message(1, 0, 0)), 255) == \
        Route(True, False)
    hb = _rx(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert route_ground(hb, 255) == Route(True, False)  # no target: the core's
    key = _rx(mavlink.MAVLink_setup_signing_message(1, 25, bytes(32), 0))
    assert route_ground(key, 255) == Route(True, False)  # never passed on: it carries the key
