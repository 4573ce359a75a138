"""Post-flight fast path: load_flight decodes only the channels it needs, same numbers.

The reference is a full read through the mcap library's own reader (every message,
``json.loads`` each) fed to the same row collector, so the topic filter and the chunk
scanner of ``logio`` are checked against code they do not share.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from groundstation import logio
from groundstation.metrics import compute_metrics, flight_from_messages, load_flight, wanted_topic
from groundstation.schemas import message_to_json
from qball_common.link import mavlink

# its module-scoped flights are flown once: all of its tests on one xdist worker (loadgroup)
pytestmark = pytest.mark.xdist_group("test_ground_fast_metrics")

T0_NS = 1_700_000_000_000_000_000


def _rows(seed: int) -> list[tuple[str, int, bytes]]:
    """(topic, log_ns, json) of a 20 s flight at 100 Hz with the topics load_flight skips too."""
    rng = np.random.default_rng(seed)
    rows: list[tuple[str, int, bytes]] = []
    for i in range(2000):
        ti = i / 100.0
        ms, log = int(round(ti * 1000)), T0_NS + int(round(ti * 1e9)) + int(rng.integers(0, 999))
        alt = min(0.8, max(0.0, (ti - 2) * 0.3)) + 0.003 * rng.normal()
        n_m = 0.1 * math.sin(ti) + 0.01 * rng.normal()
        z = -alt if i != 777 else math.nan  # one NaN -> null in the JSON
        rows.append(("/mavlink/1/25/LOCAL_POSITION_NED", log, message_to_json(
            mavlink.MAVLink_local_position_ned_message(ms, n_m, 0.01 * rng.normal(), z, 0, 0, 0))))
        rows.append(("/mavlink/1/1/LOCAL_POSITION_NED", log, message_to_json(
            mavlink.MAVLink_local_position_ned_message(ms, n_m, 0.0, -alt, 0, 0, 0))))
        rows.append(("/mavlink/1/25/ATTITUDE", log, message_to_json(
            mavlink.MAVLink_attitude_message(ms, *(0.05 * rng.normal(size=2)), 0, 0, 0, 0))))
        rows.append(("/mavlink/1/25/HIL_STATE_QUATERNION", log, message_to_json(
            mavlink.MAVLink_hil_state_quaternion_message(
                ms * 1000, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))))
        duty = 0.085 + 0.002 * rng.normal(size=4)
        rows.append(("/mavlink/1/1/SERVO_OUTPUT_RAW", log, message_to_json(
            mavlink.MAVLink_servo_output_raw_message(
                ms * 1000, 0, *[int(round(d * 20000)) for d in duty], 0, 0, 0, 0))))
        for name in ("QP_US", "TICK_US", "LATE_US"):
            rows.append((f"/mavlink/1/1/NAMED_VALUE_FLOAT/{name}", log, message_to_json(
                mavlink.MAVLink_named_value_float_message(ms, name.encode(),
                                                          float(rng.gamma(4.0, 20.0))))))
        rows.append(("/tf", log, b'{"x":1}'))
        if i % 10 == 0:
            rows.append(("/mavlink/1/1/HEARTBEAT", log, message_to_json(
                mavlink.MAVLink_heartbeat_message(2, 0, 129 if ti >= 1 else 1, 4, 4, 3))))
            rows.append(("/mavlink/1/25/HEARTBEAT", log, message_to_json(
                mavlink.MAVLink_heartbeat_message(2, 0, 1, 4, 4, 3))))
            mask = 0 if ti >= 2 else 0b111
            rows.append(("/mavlink/1/1/POSITION_TARGET_LOCAL_NED", log, message_to_json(
                mavlink.MAVLink_position_target_local_ned_message(
                    ms, 1, mask, 0.1 * math.sin(ti), 0, -0.8, 0, 0, 0, 0, 0, 0, 0, 0))))
        if i in (500, 1200):
            text = b"SIM: payload released t=%.2f" % ti if i == 500 else b"SIM: fault applied"
            rows.append(("/mavlink/1/25/STATUSTEXT", log, message_to_json(
                mavlink.MAVLink_statustext_message(6, text))))
        if i == 900:
            rows.append(("/mavlink/1/1/STATUSTEXT", log, message_to_json(
                mavlink.MAVLink_statustext_message(4, b"mode LOITER"))))
        if i == 200:
            rows.append(("/mavlink/1/1/STATUSTEXT", log, message_to_json(
                mavlink.MAVLink_statustext_message(6, b"takeoff to 0.80 m (mission)"))))
        if i % 10 == 5:  # the duty-saturation counters and a mission item reached now and then
            for name, v in (("CTL_N", float(i)), ("SAT_N", float(i // 7))):
                rows.append((f"/mavlink/1/1/NAMED_VALUE_FLOAT/{name}", log, message_to_json(
                    mavlink.MAVLink_named_value_float_message(ms, name.encode(), v))))
            if i % 500 == 5:
                rows.append(("/mavlink/1/1/MISSION_ITEM_REACHED", log, message_to_json(
                    mavlink.MAVLink_mission_item_reached_message(i // 500))))
    return rows


def _write(path: Path, rows: list[tuple[str, int, bytes]], **writer_kw: object) -> None:
    with open(path, "wb") as f:
        w = Writer(f, **writer_kw)  # type: ignore[arg-type]
        w.start(profile="", library="test")
        sid = w.register_schema("s", "jsonschema", b"{}")
        ch: dict[str, int] = {}
        for k, (topic, log, data) in enumerate(rows):
            if topic not in ch:
                ch[topic] = w.register_channel(topic, "json", sid)
            w.add_message(ch[topic], log, data, log, k % 256)
        w.finish()


def _reference(path: Path) -> list[tuple[str, int, int, dict]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.sequence, json.loads(m.data))
                for _s, c, m in make_reader(f, validate_crcs=True).iter_messages(
                    log_time_order=False)]


def _assert_same(a, b) -> None:  # noqa: ANN001
    for fl in dataclasses.fields(a):
        x, y = getattr(a, fl.name), getattr(b, fl.name)
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape, fl.name
            assert np.array_equal(x, y, equal_nan=True), fl.name
        else:
            assert x == y, fl.name


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("fast") / "flight.mcap"
    _write(p, _rows(11), chunk_size=16_384, compression=CompressionType.ZSTD)
    return p


def test_filtered_load_equals_full_reference_read(flight: Path) -> None:
    ref_rows = _reference(flight)
    ref = flight_from_messages(ref_rows)
    fast = load_flight(flight)
    _assert_same(fast, ref)
    n_mav = sum(1 for r in ref_rows if r[0].startswith("/mavlink/"))
    assert fast.messages_recorded == n_mav == 2000 * 8 + 200 * 3 + 4 + 200 * 2 + 4
    assert len(fast.events) == 4 and fast.events[1][0] == pytest.approx(5.0)
    assert len(fast.ctl_n) == 200 and [s for _, s in fast.reached] == [0, 1, 2, 3]
    assert np.isnan(fast.truth_ned_m[777, 2])
    m_fast = compute_metrics(flight, arrays=fast)
    m_ref = compute_metrics(flight, arrays=ref)
    assert m_fast == m_ref
    assert m_fast["rms_tracking_error_m"] is not None and m_fast["qp_solve_us_p99"] > 0
    # flight window from the take-off command (i = 200): counters from the last sample before it
    assert m_fast["duty_saturation_pct"] == pytest.approx(
        100 * (1995 // 7 - 195 // 7) / (1995 - 195))


def test_read_messages_fast_path_equals_mcap_reader(flight: Path) -> None:
    counts: dict[str, int] = {}
    got = list(logio.read_messages(flight, counts=counts))
    ref = _reference(flight)
    assert got == ref  # file order, topics, times, sequences and fields
    assert sum(counts.values()) == len(ref) and counts["/tf"] == 2000
    sel = list(logio.read_messages(flight, ["/tf", "/mavlink/1/1/HEARTBEAT"],
                                   where=lambda t: t != "/tf"))
    assert sel == [r for r in ref if r[0] == "/mavlink/1/1/HEARTBEAT"] and len(sel) == 200


def test_several_chunks_and_lz4_and_unchunked_agree(tmp_path: Path) -> None:
    rows = _rows(3)[:4000]
    outs = []
    writer_options: list[dict[str, Any]] = [
        dict(chunk_size=4096, compression=CompressionType.LZ4),
        dict(chunk_size=1 << 20, compression=CompressionType.NONE),
        dict(use_chunking=False),
    ]
    for k, kw in enumerate(writer_options):
        p = tmp_path / f"f{k}.mcap"
        _write(p, rows, **kw)
        outs.append(list(logio.read_messages(p, where=wanted_topic)))
    expect = [r for r in _reference(tmp_path / "f0.mcap") if wanted_topic(r[0])]
    assert len(expect) > 1000
    assert outs[0] == expect and outs[1] == expect and outs[2] == expect


def test_unfinished_file_same_as_prefix(tmp_path: Path, flight: Path) -> None:
    data = flight.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    counts: dict[str, int] = {}
    fa = load_flight(cut)
    rows = list(logio.read_messages(cut, counts=counts))
    _assert_same(fa, dataclasses.replace(flight_from_messages(rows)))
    assert 0 < len(rows) < len(_reference(flight)) and sum(counts.values()) == len(rows)


def test_corrupt_chunk_is_a_log_error(tmp_path: Path, flight: Path) -> None:
    data = bytearray(flight.read_bytes())
    with open(flight, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    start = sorted(ci.chunk_start_offset for ci in summary.chunk_indexes)[1]
    (clen,) = struct.unpack_from("<I", data, start + 9 + 28)
    data[start + 9 + 40 + clen + 20] ^= 0xFF  # a byte of the compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(logio.LogError, match="chunk at offset"):
        load_flight(bad)


def test_wanted_topic_rejects_odd_names() -> None:
    assert wanted_topic("/mavlink/1/25/LOCAL_POSITION_NED")
    assert not wanted_topic("/mavlink/1/1/LOCAL_POSITION_NED")
    assert wanted_topic("/mavlink/7/3/STATUSTEXT")
    assert wanted_topic("/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US")
    assert not wanted_topic("/mavlink/1/1/NAMED_VALUE_FLOAT/LATE_US")
    assert not wanted_topic("/mavlink/x/1/HEARTBEAT")
    assert not wanted_topic("/mavlink/1")
    assert not wanted_topic("/truth/pose")
