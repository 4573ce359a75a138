"""The client's protocol state machines, driven through pymavlink's codec (no sockets)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from groundstation.client import (
    ClientTimeout,
    CommandTransaction,
    MissionDownloadTransaction,
    MissionError,
    MissionUploadTransaction,
    ParamError,
    ParamListTransaction,
    ParamSetTransaction,
    format_param_value,
    item_from_msg,
    item_to_msg,
    result_name,
)
from groundstation.missions import MissionItem
from qball_common.link import mavlink


class Wire:
    """Two codecs: what the ground packs, the vehicle parses, and back."""

    def __init__(self) -> None:
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.gcs_rx = mavlink.MAVLink(None)
        self.veh_rx = mavlink.MAVLink(None)

    def up(self, msgs: list[Any]) -> list[Any]:
        """Ground -> vehicle."""
        out: list[Any] = []
        for m in msgs:
            out.extend(self.veh_rx.parse_buffer(m.pack(self.gcs)) or [])
        return out

    def down(self, msg, compid: int = 1):
        """Vehicle -> ground (one message)."""
        self.veh.srcComponent = compid
        return self.gcs_rx.parse_buffer(msg.pack(self.veh))[0]


def test_result_names() -> None:
    assert result_name(mavlink.MAV_RESULT_DENIED) == "DENIED"
    assert result_name(mavlink.MAV_RESULT_UNSUPPORTED) == "UNSUPPORTED"


def test_command_retry_increments_confirmation_and_ignores_strangers() -> None:
    w = Wire()
    txn = CommandTransaction(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 0.8], 255,
                             timeout_s=0.5, retries=2)
    sent = w.up(txn.start(0.0))
    assert sent[0].confirmation == 0 and sent[0].param7 == pytest.approx(0.8)
    assert txn.on_tick(0.49) == []
    sent = w.up(txn.on_tick(0.5))
    assert sent[0].confirmation == 1
    # an ACK from the emulator's component, or for another command, is not ours
    assert txn.on_message(w.down(mavlink.MAVLink_command_ack_message(22, 0, 0, 0, 255, 190), 25),
                          0.6) == []
    assert txn.on_message(w.down(mavlink.MAVLink_command_ack_message(21, 0, 0, 0, 255, 190)),
                          0.6) == []
    # IN_PROGRESS extends the wait without a re-send
    txn.on_message(w.down(mavlink.MAVLink_command_ack_message(22, 5, 0, 0, 255, 190)), 0.9)
    assert txn.on_tick(1.0) == [] and not txn.done
    txn.on_message(w.down(mavlink.MAVLink_command_ack_message(22, 2, 0, 0, 255, 190)), 1.1)
    assert txn.done and txn.result == mavlink.MAV_RESULT_DENIED and txn.error is None


def test_command_gives_up_after_retries() -> None:
    txn = CommandTransaction(1, 1, 400, [1], 255, timeout_s=0.2, retries=2)
    txn.start(0.0)
    assert len(txn.on_tick(0.2)) == 1
    assert len(txn.on_tick(0.41)) == 1
    assert txn.on_tick(0.62) == []
    assert txn.done and isinstance(txn.error, ClientTimeout)
    assert "3 tries" in str(txn.error) and txn.sent == 3


def _pv(name: str, value: float, count: int, index: int):
    return mavlink.MAVLink_param_value_message(name.encode(), value,
                                               mavlink.MAV_PARAM_TYPE_REAL32, count, index)


def test_param_list_re_requests_missing_indices_by_index() -> None:
    w = Wire()
    txn = ParamListTransaction(1, 1, timeout_s=0.5, retries=2, gap_s=0.1)
    assert w.up(txn.start(0.0))[0].get_type() == "PARAM_REQUEST_LIST"
    for i in (0, 1, 3, 5):
        txn.on_message(w.down(_pv(f"A{i}", i * 1.5, 6, i)), 0.01)
    reqs = w.up(txn.on_tick(0.2))
    assert sorted(r.param_index for r in reqs) == [2, 4]
    assert all(r.get_type() == "PARAM_REQUEST_READ" for r in reqs)
    txn.on_message(w.down(_pv("A2", 3.0, 6, 2)), 0.25)
    assert not txn.done
    reqs = w.up(txn.on_tick(0.8))
    assert [r.param_index for r in reqs] == [4]
    txn.on_message(w.down(_pv("A4", 6.0, 6, 4)), 0.85)
    assert txn.done and [e.name for e in txn.result] == [f"A{i}" for i in range(6)]
    assert [e.value for e in txn.result] == [i * 1.5 for i in range(6)]


def test_param_list_fails_when_an_index_never_comes() -> None:
    txn = ParamListTransaction(1, 1, timeout_s=0.5, retries=2, gap_s=0.1, index_retries=2)
    txn.start(0.0)
    txn.on_message(_pv_parsed("A0", 0.0, 2, 0), 0.0)
    txn.on_tick(0.2)
    txn.on_tick(0.8)
    txn.on_tick(1.4)
    assert txn.done and isinstance(txn.error, ParamError) and "indices [1]" in str(txn.error)


def _pv_parsed(name: str, value: float, count: int, index: int):
    return Wire().down(_pv(name, value, count, index))


def test_param_set_verifies_echo_at_float32() -> None:
    w = Wire()
    txn = ParamSetTransaction(1, 1, "MPC_NP", 0.1, timeout_s=0.3, retries=1)
    sent = w.up(txn.start(0.0))[0]
    assert sent.param_id == "MPC_NP" and sent.param_value == pytest.approx(0.1)
    txn.on_message(w.down(_pv("MPC_NP", 0.2, 10, 3)), 0.1)  # stale / refused value
    assert not txn.done
    txn.on_message(w.down(_pv("MPC_NP", 0.1, 10, 3)), 0.2)  # float32(0.1) != 0.1 in float64
    assert txn.done and txn.result == pytest.approx(0.1, abs=1e-7)


def test_param_set_reports_the_kept_value() -> None:
    txn = ParamSetTransaction(1, 1, "X", 5.0, timeout_s=0.3, retries=1)
    txn.start(0.0)
    txn.on_message(_pv_parsed("X", 2.0, 1, 0), 0.1)
    txn.on_tick(0.3)
    txn.on_tick(0.6)
    assert isinstance(txn.error, ParamError) and "kept 2 (asked 5)" in str(txn.error)
    with pytest.raises(ValueError, match="parameter name"):
        ParamSetTransaction(1, 1, "A" * 17, 1.0)


def test_mission_item_int_scaling_local_and_global() -> None:
    w = Wire()
    item = MissionItem(3, 1, 16, param1=2.0, x=1.2345, y=-0.5, z=-0.8)
    msg = w.up([item_to_msg(item, 1, 1)])[0]
    assert (msg.x, msg.y) == (12345, -5000)  # MAVLink: local x/y are metres * 1e4
    back = item_from_msg(msg)
    assert back == item
    glob = MissionItem(0, 6, 16, x=47.3977419, y=8.5455938, z=10.0)
    gmsg = w.up([item_to_msg(glob, 1, 1)])[0]
    assert (gmsg.x, gmsg.y) == (473977419, 85455938)  # global: degrees * 1e7
    with pytest.raises(MissionError, match="overflows int32"):
        item_to_msg(MissionItem(0, 1, 16, x=3e5), 1, 1)


def test_mission_upload_answers_re_requests_and_checks_ack() -> None:
    w = Wire()
    items = [MissionItem(0, 1, 22, z=-0.8), MissionItem(1, 1, 21)]
    txn = MissionUploadTransaction(1, 1, items, timeout_s=0.5, retries=1)
    assert w.up(txn.start(0.0))[0].count == 2
    assert w.up(txn.on_tick(0.5))[0].get_type() == "MISSION_COUNT"  # no request yet: re-send
    req = mavlink.MAVLink_mission_request_int_message(255, 190, 0, 0)
    assert w.up(txn.on_message(w.down(req), 0.6))[0].seq == 0
    assert w.up(txn.on_message(w.down(req), 0.7))[0].seq == 0  # re-requested: answered again
    req1 = mavlink.MAVLink_mission_request_int_message(255, 190, 1, 0)
    assert w.up(txn.on_message(w.down(req1), 0.8))[0].command == 21
    nak = mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_NO_SPACE, 0)
    txn.on_message(w.down(nak), 0.9)
    assert isinstance(txn.error, MissionError) and "NO_SPACE" in str(txn.error)


def test_mission_upload_re_sends_last_item_when_the_ack_is_lost() -> None:
    w = Wire()
    items = [MissionItem(0, 1, 22, z=-0.8)]
    txn = MissionUploadTransaction(1, 1, items, timeout_s=0.5, retries=1)
    txn.start(0.0)
    req = mavlink.MAVLink_mission_request_int_message(255, 190, 0, 0)
    txn.on_message(w.down(req), 0.1)
    again = w.up(txn.on_tick(0.61))  # no ACK: the last item goes again
    assert [m.get_type() for m in again] == ["MISSION_ITEM_INT"] and again[0].seq == 0
    ack = mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_ACCEPTED, 0)
    txn.on_message(w.down(ack), 0.7)
    assert txn.done and txn.error is None and txn.result == 1


def test_mission_download_re_requests_a_lost_item() -> None:
    w = Wire()
    txn = MissionDownloadTransaction(1, 1, timeout_s=0.5, retries=2)
    txn.start(0.0)
    cnt = mavlink.MAVLink_mission_count_message(255, 190, 2, 0)
    assert w.up(txn.on_message(w.down(cnt), 0.1))[0].seq == 0
    assert w.up(txn.on_tick(0.6))[0].seq == 0  # item 0 lost: asked again
    items = [MissionItem(0, 1, 22, z=-0.8), MissionItem(1, 1, 16, param1=3.0, x=1.0)]
    m0 = w.down(item_to_msg(items[0], 255, 190))
    assert w.up(txn.on_message(m0, 0.7))[0].seq == 1
    assert txn.on_message(m0, 0.75) == []  # a duplicate is ignored
    out = w.up(txn.on_message(w.down(item_to_msg(items[1], 255, 190)), 0.8))
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert txn.result == items


def test_format_param_value() -> None:
    assert format_param_value(0.10000000149011612) == "0.1"
    assert format_param_value(20.0, mavlink.MAV_PARAM_TYPE_INT32) == "20"
    assert format_param_value(-0.03) == "-0.03"
    assert format_param_value(math.nan) == "nan"
    assert format_param_value(100.0) == "100"
    assert format_param_value(1e-5) == "1e-05"
    assert format_param_value(0.2618) == "0.2618"
