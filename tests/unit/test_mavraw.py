"""qball_common.mavraw against pymavlink: frame split, CRC check and payload unpacking."""

from __future__ import annotations

import numpy as np

from qball_common import mavraw
from qball_common.link import mavlink


def _frames() -> list[object]:
    return [
        mavlink.MAVLink_hil_state_quaternion_message(123, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3,
                                                     1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9),
        mavlink.MAVLink_local_position_ned_message(10, 0.5, -0.25, -0.8, 0.0, 0.0, 0.0),
        mavlink.MAVLink_param_value_message(b"MOT1_EFF", 0.9, 9, 11, 0),
        mavlink.MAVLink_att_pos_mocap_message(77, [0.5, 0.5, 0.5, 0.5], 1.0, 2.0, 3.0,
                                              [float("nan")] + [0.0] * 20),
        mavlink.MAVLink_hil_sensor_message(10_000, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0,
                                           0.4, 1013.0, 0.0, 0.5, 20.0, 0x1FFF, 0),
    ]


def test_split_matches_pymavlink_and_payload_fields_round_trip() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    msgs = _frames()
    parts = [bytes(m.pack(mav)) for m in msgs]  # type: ignore[attr-defined]
    data = b"".join(parts)
    frames = mavraw.split_frames(data)
    assert frames is not None and len(frames) == 5
    assert [f.msgid for f in frames] == [type(m).id for m in msgs]  # type: ignore[attr-defined]
    assert all((f.sysid, f.compid) == (1, 25) for f in frames)
    assert [data[f.start:f.end] for f in frames] == parts
    assert all(mavraw.crc_ok(data, f) for f in frames)
    # HIL_SENSOR's payload ends in zeros that MAVLink 2 truncates: the fields come back
    hs = mavraw.payload_fields(data, frames[4])
    i = mavraw.field_index(mavlink.MAVLink_hil_sensor_message, ["time_usec", "zacc", "id"])
    assert (hs[i[0]], round(hs[i[1]], 4), hs[i[2]]) == (10_000, -9.8, 0)
    mc = mavraw.payload_fields(data, frames[3])
    q, x = mavraw.field_index(mavlink.MAVLink_att_pos_mocap_message, ["q", "x"])
    assert mc[q:q + 4] == (0.5, 0.5, 0.5, 0.5) and mc[x:x + 3] == (1.0, 2.0, 3.0)
    # char[16] is one struct item: the field after it is found
    pv = mavraw.payload_fields(data, frames[2])
    pid, ptype = mavraw.field_index(mavlink.MAVLink_param_value_message,
                                    ["param_id", "param_type"])
    assert pv[pid].rstrip(b"\0") == b"MOT1_EFF" and pv[ptype] == 9


def test_bad_crc_unknown_id_and_odd_datagrams() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    good = bytes(_frames()[1].pack(mav))  # type: ignore[attr-defined]
    flipped = bytearray(good)
    flipped[12] ^= 0x01  # one payload bit
    fr = mavraw.split_frames(bytes(flipped))
    assert fr is not None and not mavraw.crc_ok(bytes(flipped), fr[0])
    unknown = bytearray(good)
    unknown[7:10] = (0xFFFF00).to_bytes(3, "little")
    fr = mavraw.split_frames(bytes(unknown))
    assert fr is not None and not mavraw.crc_ok(bytes(unknown), fr[0])
    assert mavraw.split_frames(good + b"\x00") is None  # trailing byte
    assert mavraw.split_frames(good[:-1]) is None  # truncated
    assert mavraw.split_frames(b"\xfe" + good[1:]) is None  # MAVLink 1 start
    signed = bytearray(good)
    signed[2] = 1
    assert mavraw.split_frames(bytes(signed)) is None  # signed: the full parser's job
    assert mavraw.split_frames(b"") == []
    rng = np.random.default_rng(11)
    for _ in range(2000):  # random bytes never raise; anything split is CRC-checked safely
        data = rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8).tobytes()
        if rng.random() < 0.5:
            data = b"\xfd" + bytes([len(data) % 40, 0]) + data
        frames = mavraw.split_frames(data)
        for f in frames or []:
            mavraw.crc_ok(data, f)


def test_mcrf4xx_matches_pymavlink() -> None:
    from pymavlink.generator.mavcrc import x25crc_slow

    data = bytes(range(200))
    assert mavraw.mcrf4xx(data) == x25crc_slow(data).crc


def test_one_payload_is_split_check_and_unpack_of_one_frame() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgid = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
    for controls in ([0.5] * 16, [0.0] * 16):  # the second ends in zeros: truncated on the wire
        data = bytes(mavlink.MAVLink_hil_actuator_controls_message(
            7, controls, 0, 0).pack(mav))
        frames = mavraw.split_frames(data)
        assert frames is not None and len(frames) == 1
        assert mavraw.one_payload(data, msgid) == mavraw.payload_fields(data, frames[0])
    assert mavraw.one_payload(data, mavlink.MAVLINK_MSG_ID_HEARTBEAT) is None  # another id
    bad = bytearray(data)
    bad[-1] ^= 1
    assert mavraw.one_payload(bytes(bad), msgid) is None  # CRC
    assert mavraw.one_payload(data + data, msgid) is None  # two frames
    assert mavraw.one_payload(data[:-1], msgid) is None  # truncated
