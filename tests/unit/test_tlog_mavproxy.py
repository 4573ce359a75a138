"""A tlog that MAVProxy recorded against the stack imports: every frame pymavlink's own reader
finds, the recorder's channels, and a report of the take-off it holds."""

from __future__ import annotations

import gzip
from pathlib import Path

from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.logio import log_info
from groundstation.metrics import compute_metrics
from groundstation.tlog import tlog_to_mcap

DATA = Path(__file__).parents[1] / "data" / "mavproxy-takeoff.tlog.gz"


def test_mavproxy_tlog_imports(tmp_path: Path) -> None:
    from pymavlink import mavutil

    tlog, log = tmp_path / "mp.tlog", tmp_path / "mp.mcap"
    tlog.write_bytes(gzip.decompress(DATA.read_bytes()))
    conn = mavutil.mavlink_connection(str(tlog))  # pymavlink's count, by its own parser
    n_stock = 0
    while (m := conn.recv_msg()) is not None:
        n_stock += m.get_type() != "BAD_DATA"
    rep = tlog_to_mcap(tlog, log)
    assert rep["frames"] == rep["recorded"] == n_stock > 4000
    assert rep["bad"] == rep["unknown"] == rep["skipped_bytes"] == 0
    info = log_info(log)
    assert info["schemas"]["/mavlink/1/1/LOCAL_POSITION_NED"] == "mavlink.LOCAL_POSITION_NED"
    assert info["schemas"]["/truth/pose"] == "foxglove.PoseInFrame"  # derived, as live
    assert info["topics"]["/mavlink/255/230/COMMAND_LONG"] > 0  # MAVProxy's own frames kept
    m = compute_metrics(log)
    assert m["takeoff_command_s"] is not None and m["messages_recorded"] == n_stock
    r = CliRunner().invoke(app, ["report", str(log), "--out", str(tmp_path / "rep"),
                                 "--no-html"])
    assert r.exit_code == 0, r.output
