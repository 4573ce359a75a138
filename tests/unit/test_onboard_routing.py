"""The router's decision alone: pymavlink messages built with its codec, no socket."""

from __future__ import annotations

from typing import Any

from onboard.routing import GROUND_DATAGRAM_BYTES, GroundLink, Route, route_ground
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


class _Wire:
    """Stands in for the socket: the datagrams sent, in order."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: Any) -> int:
        self.sent.append(bytes(data))
        return len(data)


def _corked_link() -> tuple[GroundLink, _Wire]:
    link = GroundLink("udpout:127.0.0.1:14550", 1, 1)
    wire = _Wire()
    link._sock = wire  # type: ignore[assignment]  # no socket: the bytes are what is looked at
    link.peer = ("127.0.0.1", 14550)  # what open() sets for udpout
    link.corked = True
    return link, wire


def test_send_all_sends_the_bytes_send_does() -> None:
    # 60 named values (~30 bytes each) and a STATUSTEXT: more than one datagram's worth
    msgs: list[Any] = [mavlink.MAVLink_named_value_float_message(i, f"V{i}".encode(), i * 0.5)
                       for i in range(60)]
    msgs.insert(30, mavlink.MAVLink_statustext_message(6, b"text in the middle", 0, 0))
    one, wire_one = _corked_link()
    for m in msgs:
        one.send(m)
    one.flush()
    many, wire_many = _corked_link()
    many.send_all(msgs[:10])
    many.send_all(msgs[10:])
    many.flush()
    assert len(wire_one.sent) >= 2  # the batch was split at GROUND_DATAGRAM_BYTES
    assert max(len(d) for d in wire_one.sent) <= GROUND_DATAGRAM_BYTES
    assert wire_many.sent == wire_one.sent  # same datagrams, same bytes, same sequence numbers
    assert many.stats.messages_out == one.stats.messages_out == len(msgs)
    assert many.mav.seq == one.mav.seq == len(msgs) % 256
    parsed = mavlink.MAVLink(None).parse_buffer(b"".join(wire_many.sent))
    assert [p.get_type() for p in parsed] == [m.get_type() for m in msgs]


def test_send_all_uncorked_sends_each_message_now() -> None:
    link, wire = _corked_link()
    link.corked = False
    msgs = [mavlink.MAVLink_named_value_float_message(i, b"X", 1.0) for i in range(3)]
    link.send_all(msgs)
    assert len(wire.sent) == 3  # one datagram each, as send() does uncorked
