"""Live fast path: FrameDecoder + wire_json give what pymavlink's parser + message_to_json give.

``decode`` builds pymavlink messages; ``decode_lazy`` gives WireMessages (what the ground
station's client reads), whose header and fields read as the parsed message's without building
it, and which build the same message for anything else.

The reference is pymavlink's own ``parse_buffer`` and the schemas module's general encoder,
on every message id of the common dialect with seeded random field values (NaN, Inf and
non-UTF-8 text included), and on a recording's traffic re-encoded frame by frame.
"""

from __future__ import annotations

import copy
import io
import json
import math
import socket
import struct
import time
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.client import FrameDecoder, GroundClient
from groundstation.fast_json import wire_fields
from groundstation.recorder import McapRecorder, wire_json
from groundstation.schemas import encode_frame, json_to_message, message_to_json
from qball_common.link import UdpLink, free_udp_port, mavlink
from qball_common.mavlink_internals import WIRE_ATTR, wire_values
from qball_common.mavraw import FastEncoder, WireMessage, mcrf4xx

_INT = {"uint8_t": (0, 255), "uint8_t_mavlink_version": (0, 255), "int8_t": (-128, 127),
        "uint16_t": (0, 65535), "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
        "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
        "int64_t": (-(2**63), 2**63 - 1)}


def _value(rng: np.random.Generator, ftype: str, special: bool) -> object:
    if ftype in ("float", "double"):
        r = rng.random()
        if special and r < 0.15:
            return [math.nan, math.inf, -math.inf][int(rng.integers(0, 3))]
        if r < 0.3:
            return 0.0
        return float(rng.normal() * 10.0 ** int(rng.integers(-3, 6)))
    lo, hi = _INT[ftype]
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))


def _chars(rng: np.random.Generator, n: int, special: bool) -> bytes:
    k = int(rng.integers(0, n + 1))
    if special and rng.random() < 0.2:
        return bytes(rng.integers(0, 256, size=k, dtype=np.uint8))  # maybe not UTF-8
    alphabet = list("abcXYZ_09 \"\\/%" + ("é" if special else ""))  # é may be cut: not UTF-8
    return "".join(rng.choice(alphabet, size=k)).encode("utf-8")[:n]


def random_message(cls: type[Any], rng: np.random.Generator, special: bool) -> Any:
    """A message of pymavlink class ``cls`` with random field values (pymavlink is untyped)."""
    return cls(*random_args(cls, rng, special))


def random_args(cls: type[Any], rng: np.random.Generator, special: bool) -> list[object]:
    """Random constructor arguments of pymavlink class ``cls`` (``cls.fieldnames`` order)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[object] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[name]
        if ftype == "char":
            args.append(_chars(rng, max(n, 1), special))
        elif n:
            args.append([_value(rng, ftype, special) for _ in range(n)])
        else:
            args.append(_value(rng, ftype, special))
    return args


def _frames(seed: int, special: bool, per_id: int = 3) -> list[bytes]:
    rng = np.random.default_rng(seed)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for msgid in sorted(mavlink.mavlink_map):
        cls = mavlink.mavlink_map[msgid]
        for _ in range(per_id):
            mav.srcSystem, mav.srcComponent = int(rng.integers(1, 256)), int(rng.integers(0, 256))
            out.append(bytes(random_message(cls, rng, special).pack(mav)))
            mav.seq = (mav.seq + 1) % 256
    return out


def _reference(frames: bytes) -> list[Any]:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    return mav.parse_buffer(frames) or []


def _same(fast: Any, ref: Any) -> None:
    assert fast.get_type() == ref.get_type()
    for name in ref.get_fieldnames():
        a, b = getattr(fast, name), getattr(ref, name)
        if isinstance(b, float) and math.isnan(b):
            assert isinstance(a, float) and math.isnan(a), name
        elif isinstance(b, list):
            assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), name
        else:
            assert a == b and type(a) is type(b), name
    for attr in ("_msgbuf", "_payload", "_crc", "_signed"):
        assert getattr(fast, attr) == getattr(ref, attr), attr
    assert vars(fast.get_header()) == vars(ref.get_header())
    assert set(vars(fast)) - set(vars(ref)) == {WIRE_ATTR}


@pytest.mark.parametrize("special", [False, True])
def test_every_message_id_decodes_like_pymavlink(special: bool) -> None:
    frames = _frames(21 if special else 7, special)
    dec = FrameDecoder()
    n_fast_json = 0
    for frame in frames:
        ref = _reference(frame)
        assert len(ref) == 1 and ref[0].get_type() != "BAD_DATA"
        got = dec.decode(frame)
        assert got is not None and len(got) == 1
        _same(got[0], ref[0])
        expect = message_to_json(ref[0])
        fast = wire_json(got[0].get_msgId(), wire_values(got[0]))
        fields = wire_fields(got[0].get_msgId(), wire_values(got[0]))
        assert (fields is None) == (fast is None)  # the same cases take the general path
        if fast is not None:
            assert fields is not None
            n_fast_json += 1
            assert fast == expect
            assert fields == json.loads(fast)  # what a reader of the file gets
            assert list(fields) == list(json.loads(fast))  # in the same order
        assert (fast or message_to_json(got[0])) == expect
    assert dec.decoded == len(frames) == 3 * len(mavlink.mavlink_map)
    if special:
        assert 0 < n_fast_json < len(frames)  # NaN / non-UTF-8 took the general encoder
    else:
        assert n_fast_json == len(frames)


def _same_fields(lazy: WireMessage, ref: Any) -> None:
    """The header and every field of ``lazy`` read as ``ref`` has them, the message unbuilt."""
    assert isinstance(lazy, WireMessage)
    assert (lazy.get_type(), lazy.get_msgId(), lazy.get_srcSystem(), lazy.get_srcComponent(),
            lazy.get_seq()) == (ref.get_type(), ref.get_msgId(), ref.get_srcSystem(),
                                ref.get_srcComponent(), ref.get_seq())
    for name in ref.get_fieldnames():
        a, b = getattr(lazy, name), getattr(ref, name)
        if isinstance(b, float) and math.isnan(b):
            assert isinstance(a, float) and math.isnan(a), name
        elif isinstance(b, list):
            assert type(a) is list and np.array_equal(np.asarray(a), np.asarray(b),
                                                      equal_nan=True), name
        else:
            assert a == b and type(a) is type(b), name
    assert lazy._msg is None  # noqa: SLF001 - nothing above built the message


@pytest.mark.parametrize("special", [False, True])
def test_every_message_id_reads_lazily_like_pymavlink(special: bool) -> None:
    frames = _frames(22 if special else 8, special)
    dec = FrameDecoder()
    for frame in frames:
        ref = _reference(frame)[0]
        got = dec.decode_lazy(frame)
        assert got is not None and len(got) == 1
        lazy = got[0]
        _same_fields(lazy, ref)
        eager = FrameDecoder().decode(frame)
        assert eager is not None
        assert repr(wire_values(lazy)) == repr(wire_values(eager[0]))  # the recorder's input (NaN)
        assert lazy._msg is None  # noqa: SLF001 - the payload alone, no message yet
        # anything beyond the header and the fields: the message MAVLink.decode builds
        assert lazy.get_header().seq == ref.get_header().seq
        _same(lazy.message(), ref)
        assert lazy.message() is lazy.message()  # built once
        assert message_to_json(lazy) == message_to_json(ref)
    assert dec.decoded == len(frames)


@pytest.mark.parametrize("special", [False, True])
def test_every_message_id_unpacks_at_once_as_one_by_one(special: bool) -> None:
    """``payload_table`` of a message id's payloads as received (truncated ones among them)
    holds the values ``payload_fields`` unpacks of each (NaN, Inf, arrays, text bytes)."""
    from qball_common.mavraw import layout, payload_table

    by_id: dict[int, list[Any]] = {}
    dec = FrameDecoder()
    for frame in _frames(23 if special else 9, special, per_id=4):
        got = dec.decode_lazy(frame)
        assert got is not None and len(got) == 1
        by_id.setdefault(got[0].get_msgId(), []).append(got[0])
    truncated = 0
    for msgid, msgs in by_id.items():
        table = payload_table(msgid, [m.frame_payload() for m in msgs])
        assert table is not None and len(table) == len(msgs)
        lay = layout(msgs[0]._kind.cls)  # noqa: SLF001 - its class
        truncated += sum(len(m.frame_payload()) < lay.unpacker.size for m in msgs)
        for rec, m in zip(table, msgs, strict=True):
            wire = m.payload_values()
            for name, n in zip(lay.wire_fields, lay.wire_lengths, strict=True):
                pos = lay.wire_pos[name]
                want = wire[pos] if not n or isinstance(wire[pos], bytes) else wire[pos:pos + n]
                got = rec[name]
                if isinstance(want, bytes):  # numpy's S{n} drops trailing NULs
                    assert bytes(got) == want.rstrip(b"\x00"), (msgid, name)
                else:
                    assert np.array_equal(np.asarray(got, dtype=float),
                                          np.asarray(want, dtype=float), equal_nan=True), (
                        msgid, name)
    assert len(by_id) == len(mavlink.mavlink_map) and truncated > 50


def longer_frame(msg: Any, extra: bytes, sysid: int = 1, compid: int = 1) -> bytes:
    """``msg``'s MAVLink 2 frame with ``extra`` bytes after its payload and a good CRC: what a
    sender whose dialect has more extension fields sends."""
    from qball_common.mavraw import HEADER_LEN, mcrf4xx

    frame = bytes(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)))
    payload = frame[HEADER_LEN:-2] + extra
    body = bytes((frame[0], len(payload))) + frame[2:HEADER_LEN] + payload
    crc = mcrf4xx(body[1:] + bytes((msg.crc_extra,)))
    return body + crc.to_bytes(2, "little")


@pytest.mark.parametrize("extra", [1, 9, 40])
def test_a_payload_longer_than_its_layout_unpacks_as_pymavlink_reads_it(extra: int) -> None:
    """A payload longer than the layout (a newer dialect's extension fields) is read up to the
    layout's size, one by one, at once (``payload_table``: no shifted records, whatever the
    extra length) and by pymavlink."""
    from qball_common.mavraw import payload_table

    msgs = [mavlink.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3),
            mavlink.MAVLink_heartbeat_message(2, 3, 1, 5, 4, 3)]
    frames = [longer_frame(msgs[0], bytes(range(1, extra + 1))), bytes(msgs[1].pack(
        mavlink.MAVLink(None, srcSystem=1, srcComponent=1)))]
    dec = FrameDecoder()
    got = [dec.decode_lazy(f)[0] for f in frames]  # type: ignore[index]
    assert len(got[0].frame_payload()) > len(got[1].frame_payload())
    ref = [_reference(f)[0] for f in frames]
    assert [r.base_mode for r in ref] == [m.base_mode for m in got] == [129, 1]
    table = payload_table(0, [m.frame_payload() for m in got])
    assert table is not None and table["base_mode"].tolist() == [129, 1]
    assert table["custom_mode"].tolist() == [3, 5]


def test_a_wire_message_stands_for_its_message() -> None:
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    ref = mavlink.MAVLink_named_value_float_message(1234, b"QP_US", 2.5)
    frame = bytes(ref.pack(mav))
    got = FrameDecoder().decode_lazy(frame)
    assert got is not None and len(got) == 1
    lazy = got[0]
    parsed = _reference(frame)[0]
    assert lazy.name == "QP_US" and lazy.value == 2.5 and lazy.time_boot_ms == 1234
    assert lazy == parsed and parsed == lazy.message()
    assert str(lazy) == str(parsed) and repr(lazy) == repr(lazy.message())
    assert lazy.to_dict() == parsed.to_dict()
    assert lazy._name_raw == b"QP_US"  # noqa: SLF001 - what pack packs
    assert bytes(lazy.get_msgbuf()) == frame
    with pytest.raises(AttributeError):
        _ = lazy.no_such_field
    with pytest.raises(TypeError):
        hash(lazy)  # as pymavlink's messages: they define equality, not a hash


def test_no_field_of_the_dialect_hides_a_wire_message_method() -> None:
    """A WireMessage reads its fields as properties of its type's subclass: a field named as
    one of the base class's methods would hide it (``payload`` and ``source`` are fields)."""
    methods = {n for n in dir(WireMessage) if not n.startswith("__")}
    fields = {f for cls in mavlink.mavlink_map.values() for f in cls.fieldnames}
    assert methods and not methods & fields, methods & fields


def test_a_wire_messages_head_and_source_are_its_header_and_channel() -> None:
    """``head`` is the header's four getters in one call; ``source`` tells the channels a
    recorder files messages under apart (a named value's name is part of it, whatever its
    length; other messages by id and source only)."""
    m = mavlink
    dec = FrameDecoder()

    def one(msg: Any, sysid: int = 1, compid: int = 1) -> Any:
        got = dec.decode_lazy(bytes(msg.pack(m.MAVLink(None, srcSystem=sysid,
                                                        srcComponent=compid))))
        assert got is not None and len(got) == 1
        return got[0]

    hb = one(m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), 7, 9)
    assert hb.frame_head() == (7, 9, "HEARTBEAT", hb.get_seq())
    other = one(m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 7, 9)
    assert hb.frame_source() == (0, 7, 9) == other.frame_source()
    elsewhere = one(m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), 7, 8)
    assert hb.frame_source() != elsewhere.frame_source()
    names = [b"QP_US", b"QP_US", b"TICK_US", b"ABCDEFGHIJ", b"", b"A"]
    nvf = [one(m.MAVLink_named_value_float_message(5 + i, n, float(i))) for i, n in
           enumerate(names)]
    srcs = [w.frame_source() for w in nvf]
    assert srcs[0] == srcs[1] == (251, 1, 1, b"QP_US")  # one name, one channel
    assert len(set(srcs[1:])) == len(names) - 1  # each other name its own
    assert srcs[3] == (251, 1, 1, b"ABCDEFGHIJ") and srcs[4] == (251, 1, 1, b"")
    nvi = one(m.MAVLink_named_value_int_message(5, b"QP_US", 3))
    assert nvi.frame_source() == (252, 1, 1, b"QP_US")  # not the float channel of that name


def test_a_truncated_payload_reads_its_trailing_zeros() -> None:
    """MAVLink 2 drops a payload's trailing zero bytes; the fields read them back as zeros."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(mavlink.MAVLink_attitude_message(77, 0.5, 0, 0, 0, 0, 0).pack(mav))
    assert frame[1] < mavlink.MAVLink_attitude_message.unpacker.size  # it was truncated
    got = FrameDecoder().decode_lazy(frame)
    ref = _reference(frame)[0]
    assert got is not None and len(got) == 1
    lazy = got[0]
    _same_fields(lazy, ref)
    assert (lazy.roll, lazy.yawspeed) == (0.5, 0.0)


@pytest.mark.parametrize("lazy", [False, True])
def test_datagram_of_several_frames(lazy: bool) -> None:
    frames = _frames(3, False, per_id=1)[:40]
    data = b"".join(frames)
    dec = FrameDecoder()
    got = dec.decode_lazy(data) if lazy else dec.decode(data)
    ref = _reference(data)
    assert got is not None and len(got) == len(ref) == 40
    for a, b in zip(got, ref, strict=True):
        if lazy:
            _same_fields(a, b)
            a = a.message()
        _same(a, b)


def test_unusual_input_goes_to_the_full_parser() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = bytes(mavlink.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    unknown = bytearray(good)
    unknown[7:10] = (60001).to_bytes(3, "little")
    v1 = bytes(mavlink.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(
        mav, force_mavlink1=True))
    signed = bytearray(good)
    signed[2] = 1
    signed += bytes(13)
    cases = [good[:-3], bad_crc, bytes(unknown), v1, bytes(signed), b"garbage!" * 3, b"",
             good + b"\x00", good + bad_crc]
    for lazy in (False, True):
        dec = FrameDecoder()
        decode = dec.decode_lazy if lazy else dec.decode
        for data in cases:
            assert decode(data) is None, (lazy, data)
        assert dec.refused == len(cases) and dec.decoded == 0
        assert decode(good) is not None and dec.decoded == 1


def test_client_counts_and_drops_bad_input_as_the_link_does() -> None:
    """Same datagrams through the fast client and through UdpLink.poll: same result."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = _frames(5, True, per_id=1)[:60]
    good = bytes(mavlink.MAVLink_heartbeat_message(2, 0, 129, 4, 4, 3).pack(mav))
    junk = [good[:-3], good[:-1] + bytes([good[-1] ^ 0xFF]), b"\xfd\x05garbage", b"xyz" * 9,
            good + good[:7]]
    datagrams = frames[:30] + junk + frames[30:] + [b"".join(frames[:5])]
    results = []
    for fast in (True, False):
        port = free_udp_port()
        with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190) as link, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.bind(("127.0.0.1", 0))
            tx.sendto(good, ("127.0.0.1", port))  # becomes the peer
            client = GroundClient(link, heartbeat_period_s=0, fast_decode=fast)
            got: list[object] = []
            deadline = time.monotonic() + 5.0
            while not got and time.monotonic() < deadline:
                link.wait(0.05)
                got.extend(client.poll())
            for d in datagrams:
                tx.sendto(d, ("127.0.0.1", port))
            n_expect = 1 + len(frames) + 1 + 5  # good + good[:7]: the parser keeps the first
            while len(got) < n_expect and time.monotonic() < deadline:
                link.wait(0.05)
                got.extend(client.poll())
            time.sleep(0.05)
            got.extend(client.poll())
            st = link.stats
            results.append(([message_to_json(m) for m in got],
                            (st.messages_in, st.bad_frames, st.bad_datagrams, st.datagrams_in)))
            if fast:
                assert client.decoder is not None and client.decoder.decoded >= 60
    assert results[0] == results[1]
    assert results[0][1][0] == 1 + len(frames) + 1 + 5
    assert results[0][1][1] + results[0][1][2] >= len(junk)


def test_recorded_traffic_round_trip_gives_the_same_mcap() -> None:
    """Frames re-encoded from a recording: fast and pymavlink paths record identical MCAP."""
    rng = np.random.default_rng(9)
    src = io.BytesIO()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with McapRecorder(src, derived=False) as rec:
        for i in range(600):
            for m in (
                mavlink.MAVLink_local_position_ned_message(i * 10, *rng.normal(size=6)),
                random_message(mavlink.MAVLink_hil_state_quaternion_message, rng, True),
                random_message(mavlink.MAVLink_servo_output_raw_message, rng, False),
                random_message(mavlink.MAVLink_param_value_message, rng, True),
                mavlink.MAVLink_named_value_float_message(i * 10, b"QP_US", rng.gamma(2.0)),
                mavlink.MAVLink_debug_float_array_message(
                    i * 10_000, b"HZN_N", 1, [math.nan if k > 30 else float(k) for k in
                                              range(58)]),
                mavlink.MAVLink_statustext_message(6, b"SIM: t=%d ok" % i),
            ):
                m.pack(mav)  # received messages carry float32 values: decode the bytes
                rec.record(_reference(bytes(m.get_msgbuf()))[0], 1_000 + i)
    src.seek(0)
    rows = [(c.topic, m.log_time, m.sequence, m.data)
            for _s, c, m in make_reader(src).iter_messages(log_time_order=False)]
    frames = []
    for topic, log, seq, data in rows:
        parts = topic.split("/")
        msg = json_to_message(parts[4], json.loads(data))
        frames.append((encode_frame(msg, int(parts[2]), int(parts[3]), seq), log))
    outs = []
    for fast, lazy in ((True, False), (True, True), (False, False)):
        buf = io.BytesIO()
        dec = FrameDecoder()
        with McapRecorder(buf, fast=fast) as rec:
            for frame, log in frames:
                msgs = ((dec.decode_lazy(frame) if lazy else dec.decode(frame)) if fast
                        else _reference(frame))
                assert msgs is not None and len(msgs) == 1
                rec.record(msgs[0], log)
        buf.seek(0)
        outs.append([(c.topic, m.log_time, m.sequence, m.data) for _s, c, m in
                     make_reader(buf).iter_messages(log_time_order=False)])
    assert outs[0] == outs[1] == outs[2]
    assert len(outs[0]) > len(rows) and [r for r in outs[0] if r[0].startswith("/mavlink")] == rows


def test_wire_json_refuses_unknown_id() -> None:
    assert wire_json(60001, (1, 2)) is None
    assert struct.calcsize("<f") == 4


def test_a_wire_message_copies_compares_and_sends_as_its_message() -> None:
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    frame = bytes(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    other = bytes(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.4, 0, 0, 0).pack(mav))
    dec = FrameDecoder()
    a, b = (dec.decode_lazy(f) for f in (frame, other))
    assert a is not None and b is not None
    assert a[0] != b[0] and not a[0] == b[0]  # noqa: SIM201 - both operators, one answer
    assert a[0] == dec.decode_lazy(frame)[0]  # type: ignore[index]
    c = copy.copy(a[0])
    assert (c.yaw, c.get_seq()) == (a[0].yaw, a[0].get_seq()) and c == a[0]
    # sent on (an unsigned link's encoder): the same bytes, its own sequence number
    enc = FastEncoder(mavlink.MAVLink(None, srcSystem=3, srcComponent=4))
    assert enc.encode_msg(a[0]) == frame


def test_a_refused_constructor_sends_the_datagram_to_the_full_parser(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A release whose constructor refused a value: decode hands the datagram on (None); the
    lazy message raises when it is built, and its fields still read."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))

    def refuse(self: object, *args: object) -> None:
        raise ValueError("roll out of range")

    monkeypatch.setattr(mavlink.MAVLink_attitude_message, "__init__", refuse)
    dec = FrameDecoder()
    assert dec.decode(frame) is None and dec.refused == 1 and dec.decoded == 0
    lazy = dec.decode_lazy(frame)
    assert lazy is not None and abs(lazy[0].roll - 0.1) < 1e-6
    with pytest.raises(ValueError, match="out of range"):
        lazy[0].to_dict()


def test_a_signed_frame_goes_to_the_full_parser() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    frame = bytes(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    assert frame[2] & 1 and len(frame) == 10 + frame[1] + 2 + 13  # a real signature
    dec = FrameDecoder()
    assert dec.decode_lazy(frame) is None and dec.decode(frame) is None and dec.refused == 2


def test_a_payload_longer_than_the_class_reads_its_known_fields() -> None:
    """A newer sender's extension fields: the fields this dialect knows read as pymavlink's
    parser reads them."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    base = bytes(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(mav))
    payload = base[10:-2] + b"\x01\x02\x03"
    head = bytes([0xFD, len(payload)]) + base[2:10]
    crc = mcrf4xx(head[1:] + payload + bytes([mavlink.MAVLink_attitude_message.crc_extra]))
    frame = head + payload + struct.pack("<H", crc)
    ref = _reference(frame)
    assert len(ref) == 1 and ref[0].get_type() == "ATTITUDE"
    got = FrameDecoder().decode_lazy(frame)
    assert got is not None and len(got) == 1
    _same_fields(got[0], ref[0])
