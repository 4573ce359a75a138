"""tlog both ways: our export read by pymavlink's own tlog reader, MCAP -> tlog -> MCAP keeps
every MAVLink frame, and a converted tlog gives the recorder's channels and a report."""

from __future__ import annotations

import math
import socket
import struct
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.logio import log_info, read_messages
from groundstation.recorder import McapRecorder
from groundstation.replay import parse_topic, replay
from groundstation.schemas import encode_frame, json_to_message
from groundstation.tlog import TlogError, convert, iter_tlog, mcap_to_tlog, tlog_to_mcap
from qball_common.link import mavlink

sys.path.insert(0, str(Path(__file__).parent))
from html_flight import html_flight  # noqa: E402

T0_NS = 1_700_000_000_123_456_789


def _small_log(path: Path) -> list[tuple[int, int, int, int]]:
    """Five messages from three components, one NaN field; returns (sys, comp, seq, log_ns)."""
    rows = []
    with McapRecorder(path) as rec:
        for k, (msg, sysid, comp, seq) in enumerate((
            (mavlink.MAVLink_heartbeat_message(2, 0, 129, 3, 4, 3), 1, 1, 7),
            (mavlink.MAVLink_local_position_ned_message(1500, 0.5, -0.25, -0.8, math.nan, 0, 0),
             1, 25, 200),
            (mavlink.MAVLink_named_value_float_message(1500, b"QP_US", 41.5), 1, 1, 8),
            (mavlink.MAVLink_statustext_message(4, b"SIM: fault applied t=1.50"), 1, 25, 201),
            (mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 255, 190, 255),
        )):
            msg._header.srcSystem, msg._header.srcComponent, msg._header.seq = sysid, comp, seq
            log_ns = T0_NS + k * 10_000_123
            rec.record(msg, log_ns)
            rows.append((sysid, comp, seq, log_ns))
    return rows


def test_pymavlink_reads_our_tlog(tmp_path: Path) -> None:
    from pymavlink import mavutil  # the stock reader (mavlogfile), as MAVExplorer uses it

    log, tlog = tmp_path / "a.mcap", tmp_path / "a.tlog"
    rows = _small_log(log)
    assert mcap_to_tlog(log, tlog)["frames"] == 5
    conn = mavutil.mavlink_connection(str(tlog))
    got = []
    while (m := conn.recv_msg()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "LOCAL_POSITION_NED",
                                           "NAMED_VALUE_FLOAT", "STATUSTEXT", "HEARTBEAT"]
    assert [(m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in got] == [
        r[:3] for r in rows]
    for m, r in zip(got, rows, strict=True):  # receive time, to the microsecond
        assert abs(m._timestamp - (r[3] // 1000) / 1e6) < 1e-6
    assert math.isnan(got[1].vx) and got[1].y == -0.25 and got[2].value == 41.5
    assert got[3].text == "SIM: fault applied t=1.50"


def test_round_trip_keeps_every_mavlink_frame(tmp_path: Path) -> None:
    log, tlog, back = tmp_path / "f.mcap", tmp_path / "f.tlog", tmp_path / "back.mcap"
    html_flight(log)
    exported = mcap_to_tlog(log, tlog)
    imported = tlog_to_mcap(tlog, back)
    assert exported["derived"] > 0 and imported["bad"] == imported["unknown"] == 0

    def frames(path: Path) -> list[tuple[str, int, bytes]]:
        # the wire frame each stored message stands for (the synthetic log was built from
        # Python floats, so its JSON holds float64 values the float32 wire rounds)
        out = []
        for t, ns, seq, d in read_messages(path):
            ids = parse_topic(t)
            if ids is not None:
                out.append((t, ns // 1000, encode_frame(json_to_message(ids[2], d), ids[0],
                                                        ids[1], seq)))
        return out

    before, after = frames(log), frames(back)
    assert len(before) == exported["frames"] == imported["frames"] > 1000
    assert after == before  # topic, receive time (us) and the frame: ids, seq, payload
    a, b = log_info(log), log_info(back)
    mav_a = {t: n for t, n in a["schemas"].items() if t.startswith("/mavlink/")}
    mav_b = {t: n for t, n in b["schemas"].items() if t.startswith("/mavlink/")}
    assert mav_a == mav_b  # the same MAVLink channels and schemas
    # the recorder's derived channels, plus the scene channels `gcs record` also writes
    assert set(a["schemas"].items()) <= set(b["schemas"].items())
    assert {"/scene/trail", "/scene/fence", "/reference/pose"} <= set(b["schemas"])


def test_report_and_replay_take_a_converted_tlog(tmp_path: Path) -> None:
    log, tlog, back = tmp_path / "f.mcap", tmp_path / "f.tlog", tmp_path / "back.mcap"
    html_flight(log)
    runner = CliRunner()
    r = runner.invoke(app, ["log", "convert", str(log), str(tlog)])
    assert r.exit_code == 0 and "MAVLink frames to" in r.output, r.output
    r = runner.invoke(app, ["log", "convert", str(tlog), str(back)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["report", str(back), "--out", str(tmp_path / "rep"), "--no-html"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "rep" / "altitude.png").is_file()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    try:
        res = replay(back, f"udpout:127.0.0.1:{sink.getsockname()[1]}", rate=0)
    finally:
        sink.close()
    n_mav = sum(1 for t, *_ in read_messages(back) if t.startswith("/mavlink/"))
    assert res["sent"] == n_mav and res["bad"] == 0


def test_tlog_reader_counts_what_it_skips(tmp_path: Path) -> None:
    from pymavlink.dialects.v20 import ardupilotmega

    mav = mavlink.MAVLink(None)
    good = mavlink.MAVLink_heartbeat_message(2, 0, 1, 0, 4, 3).pack(mav)
    apm = ardupilotmega.MAVLink(None)
    foreign = ardupilotmega.MAVLink_ahrs_message(0, 0, 0, 0, 0, 0, 0).pack(apm)  # id 163
    broken = bytearray(good)
    broken[-1] ^= 0xFF  # CRC
    stamp = struct.Struct(">Q").pack
    blob = (stamp(1) + good + b"\x00\x01\x02" + stamp(2) + foreign + stamp(3) + bytes(broken)
            + stamp(4) + good + b"\x00" * 5)
    tlog = tmp_path / "x.tlog"
    tlog.write_bytes(blob)
    counts = {"frames": 0, "unknown": 0, "bad": 0, "skipped_bytes": 0}
    got = [(t, m.get_type()) for t, m in iter_tlog(tlog, counts)]
    assert got == [(1, "HEARTBEAT"), (4, "HEARTBEAT")]
    assert counts == {"frames": 2, "unknown": 1, "bad": 1, "skipped_bytes": 3 + 5}


def test_convert_refuses_what_it_cannot_read(tmp_path: Path) -> None:
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"not a tlog at all, no frames in here")
    with pytest.raises(TlogError, match="no MAVLink frame found"):
        convert(junk, tmp_path / "out.mcap")
    r = CliRunner().invoke(app, ["log", "convert", str(junk), str(tmp_path / "x.csv")])
    assert r.exit_code == 1 and "cannot convert .tlog to .csv" in r.output
