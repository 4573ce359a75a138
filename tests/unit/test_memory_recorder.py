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


def _rich_flight() -> list[Any]:
    """Every channel the metrics read, interleaved as a flight sends them, with a NaN and an
    Inf, a text that is not UTF-8, texts of both sources, and a named value read only for its
    time stamp (LATE_US)."""
    nan, inf = float("nan"), float("inf")
    m = mavlink
    return _decoded([
        (m.MAVLink_heartbeat_message(2, 3, 1, 3, 4, 3), 1, 1),  # disarmed
        (m.MAVLink_local_position_ned_message(1000, 0.5, -0.25, -0.8, 0, 0, 0), 1, 25),
        (m.MAVLink_statustext_message(6, b"SIM: fault applied t=1.00 mask=1"), 1, 25),
        (m.MAVLink_statustext_message(6, b"truth text"), 1, 25),
        (m.MAVLink_attitude_message(1000, 0.01, -0.02, 0.3, 0, 0, 0), 1, 25),
        (m.MAVLink_servo_output_raw_message(1_010_000, 0, 1200, 1300, 1400, 1500, 0, 0, 0, 0),
         1, 1),
        (m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), 1, 1),  # armed
        (m.MAVLink_position_target_local_ned_message(1020, 1, 0b100, 1.0, inf, -0.7, 0, 0, 0,
                                                     0, 0, 0, 0, 0), 1, 1),
        (m.MAVLink_named_value_float_message(1030, b"LATE_US", 9.0), 1, 1),
        (m.MAVLink_statustext_message(6, b"after late"), 1, 1),
        (m.MAVLink_mission_item_reached_message(2), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"TICK_US", 250.5), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"QP_US", nan), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"CTL_N", 10.0), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"SAT_N", 1.0), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"OUT_N", 5.0), 1, 1),
        (m.MAVLink_named_value_float_message(1040, b"SOFT_N", 0.0), 1, 1),
        (m.MAVLink_statustext_message(6, b"bad \xff utf-8"), 1, 1),
        (m.MAVLink_servo_output_raw_message(1_050_000, 0, 1210, 1310, 1410, 1510, 0, 0, 0, 0),
         1, 1),
        (m.MAVLink_local_position_ned_message(1060, 0.6, -0.2, -0.9, 0, 0, 0), 1, 25),
    ])


def _same_columns(a: Any, b: Any) -> None:
    import numpy as np

    assert a.mavlink_rows == b.mavlink_rows
    assert a.texts == b.texts
    assert set(a.channels) == set(b.channels)
    for topic, ca in a.channels.items():
        cb = b.channels[topic]
        assert ca.order.tolist() == cb.order.tolist() and ca.log_ns.tolist() == cb.log_ns.tolist()
        assert set(ca.fields) == set(cb.fields), topic
        for k, v in ca.fields.items():
            assert v.dtype == cb.fields[k].dtype and np.array_equal(v, cb.fields[k],
                                                                    equal_nan=True), (topic, k)
    for x, y in zip(a.stamps, b.stamps, strict=True):
        assert np.array_equal(x, y, equal_nan=True)


def test_a_longer_payload_gives_the_columns_of_the_rows() -> None:
    """A heartbeat longer than the dialect's (extra bytes, good CRC) among normal ones: the
    columns read it as the rows do, up to the layout's size (one record per sample)."""
    from test_ground_fast_decode import longer_frame

    from groundstation.flight_columns import columns_from_rows

    m = mavlink
    dec = FrameDecoder()
    mem = MemoryRecorder(wanted_topic).start()
    frames = [longer_frame(m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), bytes(range(1, 10))),
              bytes(m.MAVLink_heartbeat_message(2, 3, 1, 3, 4, 3).pack(m.MAVLink(None, 1, 1))),
              longer_frame(m.MAVLink_heartbeat_message(2, 3, 129, 3, 4, 3), b"\x07")]
    for i, frame in enumerate(frames):
        (msg,) = dec.decode_lazy(frame)  # type: ignore[misc]
        assert mem.record(msg, 1_000_000_000 + 1000 * i)
    cols = mem.columns()
    _same_columns(cols, columns_from_rows(mem.rows()))
    hb = cols.get("/mavlink/1/1/HEARTBEAT")
    assert len(hb) == 3 and hb.fields["base_mode"].tolist() == [129, 1, 129]


@pytest.mark.parametrize("keep", ["metrics", "everything"])
def test_the_columns_are_those_of_the_rows(keep: str) -> None:
    """What the runner reads of a flight that is not recorded (``columns``) is what the
    recording's rows give (``columns_from_rows``), and so are the metrics' arrays: with the
    metrics' topics kept, and with every topic (a stamp-only named value among them)."""
    import dataclasses

    import numpy as np

    from groundstation.flight_columns import columns_from_rows
    from groundstation.metrics import flight_from_columns

    mem = MemoryRecorder(wanted_topic if keep == "metrics" else (lambda t: True)).start()
    msgs = _rich_flight()
    # the slow path's pymavlink message (no wire values: its fields kept at once) among them
    msgs.insert(3, mavlink.MAVLink_local_position_ned_message(1005, 0.1, 0.2, -0.3, 0, 0, 0))
    msgs[3]._header = mavlink.MAVLink_header(32, srcSystem=1, srcComponent=25)
    for i, msg in enumerate(msgs):
        assert mem.record(msg, 1_000_000_000 + 1000 * i)
    cols, from_rows = mem.columns(), columns_from_rows(mem.rows())
    _same_columns(cols, from_rows)
    assert len(cols.get("/mavlink/1/25/LOCAL_POSITION_NED")) == 3
    assert np.isnan(cols.get("/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US").fields["value"]).all()
    assert np.isnan(cols.get("/mavlink/1/1/POSITION_TARGET_LOCAL_NED").fields["y"]).all()
    assert [t[3] for t in cols.texts][-1].startswith("bad ")
    a, b = flight_from_columns(cols), flight_from_columns(from_rows)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert (np.array_equal(x, y, equal_nan=True) if isinstance(x, np.ndarray)
                else x == y), f.name
    assert a.pwm_armed.tolist() == [False, True]  # the heartbeat before each duty sample
    # the texts' times: the emulator's own t=, the truth before the other, the autopilot's
    # last stamp before its text (LATE_US only when every topic is kept), the reached item's
    ev = {text: t for t, _src, text in a.events}
    assert ev["SIM: fault applied t=1.00 mask=1"] == 1.0
    assert ev["truth text"] == 1.005  # the truth sample just before it (the slow path's)
    assert ev["after late"] == (1.03 if keep == "everything" else 1.02)
    assert a.reached == ((1.03 if keep == "everything" else 1.02, 2),)


def test_a_long_text_is_one_event_on_both_paths(tmp_path: Path) -> None:
    """A STATUSTEXT sent in chunks (MAVLink 2: id, chunk_seq) is one text in the flight's
    columns, as the ground prints it, whether read from the MCAP or kept in memory; the
    metrics' events (the report's event list) then hold it whole, with the first chunk's time."""
    from groundstation.flight_columns import join_text_chunks

    long = "param refused: FS_GCS_TMO_S: value -5.0 outside [0.5, 600.0]"
    assert len(long) > 50
    msgs = _decoded([
        (mavlink.MAVLink_statustext_message(4, long[:50].encode(), 9, 0), 1, 1),
        (mavlink.MAVLink_statustext_message(6, b"SIM: payload released t=1.00", 0, 0), 1, 25),
        (mavlink.MAVLink_statustext_message(4, long[50:].encode(), 9, 1), 1, 1),
        (mavlink.MAVLink_statustext_message(6, b"mission complete"), 1, 1),
    ])
    path = tmp_path / "f.mcap"
    rec = McapRecorder(path, derived=False).start()
    mem = MemoryRecorder(wanted_topic).start()
    for i, m in enumerate(msgs):
        rec.record(m, 1_000_000_000 + i)
        mem.record(m, 1_000_000_000 + i)
    rec.finish()
    mem.finish()
    from groundstation.flight_columns import columns_from_rows

    want = ((0, 1_000_000_000, "1/1", long), (1, 1_000_000_001, "1/25",
                                               "SIM: payload released t=1.00"),
            (3, 1_000_000_003, "1/1", "mission complete"))
    assert columns_from_rows(read_messages(path, where=wanted_topic)).texts == want
    assert mem.columns().texts == want
    # from rows: a chunk 0 of an id whose text never ended starts a new text, and rows
    # without the MAVLink 2 fields (an older recording) are texts of their own
    topic = "/mavlink/1/1/STATUSTEXT"
    rows: list[tuple[str, int, int, dict[str, Any]]] = [
        (topic, 1, 0, {"text": "a" * 50, "id": 3, "chunk_seq": 0}),
        (topic, 2, 0, {"text": "x", "id": 3, "chunk_seq": 0}),
        (topic, 3, 0, {"text": "b" * 50}), (topic, 4, 0, {"text": "y"})]
    assert [t[3] for t in columns_from_rows(rows).texts] == ["a" * 50, "x", "b" * 50, "y"]
    # a text whose last chunk never came is kept as far as it came; a chunk 0 starts anew
    text_rows = [(0, 0, "1/1", "a" * 50, 3, 0), (1, 1, "1/1", "b" * 50, 3, 0),
                 (2, 2, "1/1", "c", 3, 1)]
    assert join_text_chunks(text_rows) == ((0, 0, "1/1", "a" * 50), (1, 1, "1/1", "b" * 50 + "c"))
