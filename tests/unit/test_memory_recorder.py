"""MemoryRecorder keeps the rows a recording's reader gets for the selected topics: the same
topics, receive times, sequences and fields as McapRecorder's file read back, and the same
count of /mavlink/ messages; what the recorder cannot write it does not count either."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from groundstation.logio import read_messages
from groundstation.metrics import wanted_topic
from groundstation.recorder import McapRecorder, MemoryRecorder, RecorderError
from qball_common.link import mavlink
from qball_common.mavraw import FrameDecoder


def _decoded(msgs: list[tuple[Any, int, int]]) -> list[Any]:
    """Each message packed by (sysid, compid) and decoded by the ground's FrameDecoder."""
    out: list[Any] = []
    dec = FrameDecoder()
    for msg, sysid, compid in msgs:
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        got = dec.decode(msg.pack(mav))
        assert got is not None and len(got) == 1
        out.append(got[0])
    return out


class _Bad:
    def get_type(self) -> str:
        return "BAD_DATA"


def _flight() -> list[Any]:
    nan = float("nan")
    return _decoded([
        (mavlink.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), 1, 1),
        (mavlink.MAVLink_local_position_ned_message(1000, 0.5, -0.25, -0.8, 0, 0, 0), 1, 25),
        (mavlink.MAVLink_local_position_ned_message(1000, 0.4, -0.2, -0.7, 0, 0, 0), 1, 1),
        (mavlink.MAVLink_named_value_float_message(1000, b"TICK_US", 250.5), 1, 1),
        (mavlink.MAVLink_named_value_float_message(1000, b"QP_IT", 3.0), 1, 1),  # not read
        (mavlink.MAVLink_named_value_float_message(1010, b"QP_US", nan), 1, 1),  # the JSON path
        (mavlink.MAVLink_statustext_message(6, b"mission complete"), 1, 1),
        (mavlink.MAVLink_attitude_message(1000, 0.01, -0.02, 0.3, 0, 0, 0), 1, 25),
    ])


def test_the_rows_and_count_are_what_the_file_gives(tmp_path: Path) -> None:
    msgs = _flight()
    path = tmp_path / "f.mcap"
    rec = McapRecorder(path, derived=False).start()
    mem = MemoryRecorder(wanted_topic).start()
    for i, m in enumerate([*msgs[:3], _Bad(), object(), *msgs[3:]]):
        t_ns = 1_000_000_000 + i
        rec.record(m, t_ns)
        assert mem.record(m, t_ns) is True
    rec.finish()
    mem.finish()
    counts: dict[str, int] = {}
    from_file = list(read_messages(path, where=wanted_topic, counts=counts))
    rows = list(mem.rows())
    assert rows == from_file  # topic, receive time, sequence and fields, in order
    assert {r[0] for r in rows} == {
        "/mavlink/1/1/HEARTBEAT", "/mavlink/1/25/LOCAL_POSITION_NED",
        "/mavlink/1/1/NAMED_VALUE_FLOAT/TICK_US", "/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US",
        "/mavlink/1/1/STATUSTEXT", "/mavlink/1/25/ATTITUDE"}
    assert rows[-2][3]["text"] == "mission complete"
    assert rows[3][3]["value"] is None  # NaN, as the file's JSON null
    n_file = sum(n for t, n in counts.items() if t.startswith("/mavlink/"))
    assert mem.mavlink_count == n_file == len(msgs)  # QP_IT and the estimate counted, unkept
    assert mem.unrecorded == rec.unrecorded == 2


def test_before_start_and_after_finish_a_message_is_dropped() -> None:
    mem = MemoryRecorder(wanted_topic)
    msg = _flight()[0]
    assert mem.record(msg) is False and mem.dropped == 1
    mem.start()
    assert mem.record(msg) is True and mem.mavlink_count == 1
    with pytest.raises(RecorderError, match="already started"):
        mem.start()
    mem.finish()
    assert mem.record(msg) is False and mem.dropped == 2
    assert len(list(mem.rows())) == 1
