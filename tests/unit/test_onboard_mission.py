"""The vehicle side of the MAVLink mission protocol, with pymavlink's codec and no sockets."""

from onboard.mission import XY_SCALE, MissionProtocol
from qball_common.link import mavlink

GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _decode(msg):
    """Round-trip a message through the codec so it carries a source header like a received one."""
    buf = msg.pack(GCS)
    return mavlink.MAVLink(None).parse_buffer(buf)[0]


def _item(seq, cmd, n=0.0, e=0.0, alt=0.8, p1=0.0, p2=0.0, frame=mavlink.MAV_FRAME_LOCAL_NED):
    return _decode(
        mavlink.MAVLink_mission_item_int_message(
            1, 1, seq, frame, cmd, 0, 1, p1, p2, 0, 0, int(n * XY_SCALE), int(e * XY_SCALE), -alt, 0
        )
    )


def _upload(proto, items, drop_first_request=False, t=0.0):
    out = proto.handle(_decode(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)), t)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == 0
    if drop_first_request:
        assert proto.service(t + 0.1) == []  # not yet timed out
        again = proto.service(t + 0.3)
        assert again[0].get_type() == "MISSION_REQUEST_INT" and again[0].seq == 0
    for it in items:
        out = proto.handle(it, t)
    return out


def test_upload_then_download_round_trip_with_a_lost_request():
    proto = MissionProtocol()
    items = [
        _item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=0.8),
        _item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 0.8, p1=10.0),
        _item(2, mavlink.MAV_CMD_DO_GRIPPER, p2=0.0, alt=0.0),
        _item(3, mavlink.MAV_CMD_NAV_LAND, 1.0, 0.0, 0.0),
    ]
    out = _upload(proto, items, drop_first_request=True)
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == mavlink.MAV_MISSION_ACCEPTED
    assert len(proto.items) == 4
    assert (
        proto.items[1].north_m == 1.0
        and proto.items[1].param1 == 10.0
        and abs(proto.items[1].alt_m - 0.8) < 1e-6
    )
    count = proto.handle(_decode(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), 1.0)[0]
    assert count.count == 4
    for seq, orig in enumerate(items):
        back = proto.handle(
            _decode(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0)), 1.0
        )[0]
        assert (back.command, back.x, back.y, back.z, back.param1) == (
            orig.command,
            orig.x,
            orig.y,
            orig.z,
            orig.param1,
        )


def test_bad_items_are_refused_with_the_right_code_and_keep_the_old_mission():
    proto = MissionProtocol()
    _upload(proto, [_item(0, mavlink.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 0.8)])
    assert len(proto.items) == 1
    out = _upload(
        proto,
        [
            _item(
                0,
                mavlink.MAV_CMD_NAV_WAYPOINT,
                1.0,
                0.0,
                0.8,
                frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            )
        ],
    )
    assert out[-1].type == mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    out = _upload(proto, [_item(0, mavlink.MAV_CMD_NAV_LOITER_UNLIM)])
    assert out[-1].type == mavlink.MAV_MISSION_UNSUPPORTED
    out = _upload(proto, [_item(0, mavlink.MAV_CMD_NAV_WAYPOINT, p1=-5.0)])
    assert out[-1].type == mavlink.MAV_MISSION_INVALID_PARAM1
    nan_item = _decode(
        mavlink.MAVLink_mission_item_int_message(
            1,
            1,
            0,
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            0,
            0,
            0,
            float("nan"),
            0,
        )
    )
    out = _upload(proto, [nan_item])
    assert out[-1].type == mavlink.MAV_MISSION_INVALID
    assert len(proto.items) == 1 and proto.items[0].north_m == 1.0


def test_upload_gives_up_after_retries():
    proto = MissionProtocol()
    proto.handle(_decode(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    replies = []
    t = 0.0
    for _ in range(20):
        t += 0.3
        replies += proto.service(t)
    assert replies[-1].get_type() == "MISSION_ACK"
    assert replies[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert not proto.uploading
