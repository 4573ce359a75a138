"""qball_common.mavraw.FastEncoder (what every unsigned UdpLink.send now packs with) gives
pymavlink's bytes for every message id, random field values (NaN/Inf, extremes, char arrays)
and the sender ids/sequence; and UdpLink.send puts those bytes on the wire."""

from __future__ import annotations

import socket

import numpy as np
from test_ground_fast_decode import random_message

from qball_common.link import UdpLink, mavlink
from qball_common.mavraw import FastEncoder


def test_every_message_id_packs_as_pymavlink_does() -> None:
    rng = np.random.default_rng(17)
    mine = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    enc = FastEncoder(mine)
    n = 0
    for msgid in sorted(mavlink.mavlink_map):
        cls = mavlink.mavlink_map[msgid]
        for k in range(4):
            msg = random_message(cls, rng, special=k % 2 == 1)
            mine.srcSystem = ref.srcSystem = int(rng.integers(1, 256))
            mine.srcComponent = ref.srcComponent = int(rng.integers(0, 256))
            b = bytes(msg.pack(ref))
            ref.seq = (ref.seq + 1) % 256
            a = enc.encode_msg(msg)
            assert a == b, cls.msgname
            n += 1
    assert n == 4 * len(mavlink.mavlink_map) and mine.seq == ref.seq


def test_udp_link_sends_the_fast_bytes_and_pymavlink_reads_them() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    link = UdpLink(f"udpout:127.0.0.1:{rx.getsockname()[1]}", 1, 1).open()
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        msgs = [mavlink.MAVLink_named_value_float_message(1234, b"TICK_US", 151.5),
                mavlink.MAVLink_hil_actuator_controls_message(10_000, [0.85] * 4 + [1.0] +
                                                              [0.0] * 11, 128, 1),
                mavlink.MAVLink_statustext_message(4, b"refused vehicle data", 0, 0)]
        for i, m in enumerate(msgs):
            assert link.send(m, as_sysid=7 if i == 2 else None)
            ref.srcSystem = 7 if i == 2 else 1
            want = bytes(m.pack(ref))
            ref.seq = (ref.seq + 1) % 256
            data, _ = rx.recvfrom(2048)
            assert data == want
            back = mavlink.MAVLink(None).parse_buffer(data)
            assert back is not None and back[0].get_type() == m.get_type()
        assert link.mav.srcSystem == 1  # the routing override is undone
    finally:
        link.close()
        rx.close()
