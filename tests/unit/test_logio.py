"""logio: info, truncated files, recover, non-MCAP and corrupt files."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation import logio
from groundstation.recorder import McapRecorder
from qball_common.link import mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)


def _write(path: Path, n: int) -> None:
    with McapRecorder(path, flush_interval_s=0.01, derived=False) as rec:
        for i in range(n):
            m = mavlink.MAVLink_attitude_message(i, 0.01 * i, 0, 0, 0, 0, 0)
            m.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
            rec.record(m, 1_000_000_000 + i * 10_000_000)
            if i % 100 == 99:
                time.sleep(0.05)  # the writer drains and flushes: several chunks in the file


def test_info_of_finished_file(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    _write(p, 500)
    info = logio.log_info(p)
    assert info["finished"] is True
    assert info["topics"] == {"/mavlink/1/1/ATTITUDE": 500}
    assert info["schemas"] == {"/mavlink/1/1/ATTITUDE": "mavlink.ATTITUDE"}
    assert info["duration_s"] == pytest.approx(4.99)
    assert info["metadata"] == ["recording"]
    rows = list(logio.read_messages(p))
    assert len(rows) == 500 and rows[3][3]["time_boot_ms"] == 3 and rows[3][2] == 0


def test_truncated_file_scans_and_recovers(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    _write(p, 500)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    info = logio.log_info(cut)
    assert info["finished"] is False and "truncated" in info["reason"]
    n = info["topics"]["/mavlink/1/1/ATTITUDE"]
    assert 0 < n < 500
    assert sum(1 for _ in logio.read_messages(cut)) == n
    fixed = tmp_path / "fixed.mcap"
    rep = logio.recover(cut, fixed)
    assert rep["messages"] == n and rep["channels"] == 1 and rep["metadata"] == 1
    with open(fixed, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in r.iter_messages()) == n
        assert r.get_summary().statistics.message_count == n  # type: ignore[union-attr]
    with pytest.raises(logio.LogError, match="different output"):
        logio.recover(fixed, fixed)


def test_not_mcap_and_corrupt(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, this is not a log file at all")
    with pytest.raises(logio.LogError, match="not an MCAP file"):
        logio.log_info(junk)
    with pytest.raises(logio.LogError, match="not an MCAP file"):
        list(logio.read_messages(junk))
    with pytest.raises(logio.LogError, match="not an MCAP file"):
        logio.recover(junk, tmp_path / "out.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(logio.LogError, match="not an MCAP file"):
        logio.log_info(empty)
    with pytest.raises(logio.LogError, match="cannot open"):
        logio.log_info(tmp_path / "missing.mcap")
    # flip bytes inside a chunk of a finished file: CRC validation must catch it
    good = tmp_path / "good.mcap"
    _write(good, 300)
    b = bytearray(good.read_bytes())
    mid = len(b) // 3
    b[mid : mid + 8] = bytes(x ^ 0xFF for x in b[mid : mid + 8])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    with pytest.raises(logio.LogError, match="corrupt"):
        list(logio.read_messages(bad))
    info = logio.log_info(bad)  # the scan stops at the damaged record
    assert info["finished"] is False and info["message_count"] < 300


def test_the_commands_warn_of_an_unfinished_file(tmp_path: Path) -> None:
    """report, replay and log convert read an unfinished file up to its last complete record
    and say so; log recover of a file with nothing to keep fails instead of 'kept 0'."""
    from typer.testing import CliRunner

    from groundstation.cli import app

    p = tmp_path / "a.mcap"
    _write(p, 500)
    assert logio.unfinished(p) is None
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert "no MCAP footer" in (logio.unfinished(cut) or "")
    runner = CliRunner()
    warn = f"warning: {cut} has no MCAP footer"
    r = runner.invoke(app, ["log", "convert", str(cut), str(tmp_path / "cut.tlog")])
    assert r.exit_code == 0 and warn in r.output and "gcs log recover" in r.output, r.output
    r = runner.invoke(app, ["replay", str(cut), "--rate", "0", "--out", "udpout:127.0.0.1:9"])
    assert warn in r.output, r.output
    r = runner.invoke(app, ["report", str(cut), "--out", str(tmp_path / "rep")])
    assert warn in r.output, r.output  # (and then: no flight in it, exit 1)
    r = runner.invoke(app, ["log", "convert", str(p), str(tmp_path / "a.tlog")])
    assert r.exit_code == 0 and "warning" not in r.output  # a finished file: no warning
    stub = tmp_path / "stub.mcap"
    stub.write_bytes(p.read_bytes()[:100])
    r = runner.invoke(app, ["log", "recover", str(stub)])
    assert r.exit_code == 1 and "no message to recover" in r.output, r.output
