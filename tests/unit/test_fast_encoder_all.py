"""qball_common.mavraw.FastEncoder (what every unsigned UdpLink.send now packs with) gives
pymavlink's bytes for every message id, random field values (NaN/Inf, extremes, char arrays)
and the sender ids/sequence; and UdpLink.send puts those bytes on the wire."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from test_ground_fast_decode import random_args

from qball_common.link import UdpLink, mavlink
from qball_common.mavraw import FastEncoder, OutMessage
from qball_common.signing import SigningConfig


def test_every_message_id_packs_as_pymavlink_does() -> None:
    rng = np.random.default_rng(17)
    mine = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    enc = FastEncoder(mine)
    n = 0
    for msgid in sorted(mavlink.mavlink_map):
        cls = mavlink.mavlink_map[msgid]
        for k in range(4):
            args = random_args(cls, rng, special=k % 2 == 1)
            msg = cls(*args)
            mine.srcSystem = ref.srcSystem = int(rng.integers(1, 256))
            mine.srcComponent = ref.srcComponent = int(rng.integers(0, 256))
            b = bytes(msg.pack(ref))
            ref.seq = (ref.seq + 1) % 256
            # the message object, and the same message as an OutMessage (packed from its
            # arguments), each with the next sequence number
            assert enc.encode_msg(msg) == b, cls.msgname
            b = bytes(cls(*args).pack(ref))
            ref.seq = (ref.seq + 1) % 256
            assert enc.encode_msg(OutMessage(cls, *args)) == b, cls.msgname
            n += 1
    assert n == 4 * len(mavlink.mavlink_map) and mine.seq == ref.seq


def test_an_out_message_reads_as_the_message_it_stands_for() -> None:
    """Type and id without building the message; a field, ``pack``, equality and the text
    through the pymavlink message, built once; no field of the dialect is hidden by one of
    its own names (a field named ``message`` would read as the method)."""
    cls = mavlink.MAVLink_named_value_float_message
    out = OutMessage(cls, 1234, b"TICK_US", 151.5)
    assert out.get_type() == "NAMED_VALUE_FLOAT" and out.get_msgId() == cls.id
    assert object.__getattribute__(out, "_msg") is None  # the header alone built nothing
    assert out.name == "TICK_US" and out.value == 151.5 and out.time_boot_ms == 1234
    assert out.message() is out.message()
    assert out == cls(1234, b"TICK_US", 151.5) and out == OutMessage(cls, 1234, b"TICK_US", 151.5)
    assert out != cls(1234, b"TICK_US", 151.0)
    assert not cls(1234, b"TICK_US", 151.5) == out  # noqa: SIM201 - one-way, as documented
    assert str(out) == str(cls(1234, b"TICK_US", 151.5))
    with pytest.raises(AttributeError):
        _ = out.no_such_field
    with pytest.raises(TypeError):
        hash(out)
    ref = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    assert bytes(out.pack(ref)) == bytes(cls(1234, b"TICK_US", 151.5).pack(
        mavlink.MAVLink(None, srcSystem=3, srcComponent=4)))
    names = {n for n in dir(OutMessage) if not n.startswith("__")} | set(OutMessage.__slots__)
    fields = {f for c in mavlink.mavlink_map.values() for f in c.fieldnames}
    assert names and not names & fields, names & fields


def test_a_signed_link_signs_an_out_message_as_the_message() -> None:
    """A signing link packs with pymavlink: an OutMessage goes out as its message, signed."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    key = bytes(range(32))
    link = UdpLink(f"udpout:127.0.0.1:{rx.getsockname()[1]}", 1, 1,
                   signing=SigningConfig(key=key)).open()
    try:
        out = OutMessage(mavlink.MAVLink_attitude_message, 5, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
        assert link.send(out)
        data, _ = rx.recvfrom(2048)
        peer = mavlink.MAVLink(None)
        peer.signing.secret_key = key
        peer.signing.allow_unsigned_callback = lambda *_: False
        back = peer.parse_buffer(data)
        assert back is not None and back[0].get_type() == "ATTITUDE"
        assert back[0].get_signed() and back[0].roll == pytest.approx(0.1)
    finally:
        link.close()
        rx.close()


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
