"""A real scenario flight (a short hover mission) through tlog and back: every MAVLink message
the same (fields included: they came off the wire), the metrics the same, and `gcs report`
writes its page."""

from __future__ import annotations

from pathlib import Path

from test_onboard_harness import hover_scenario_toml
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.logio import read_messages
from groundstation.metrics import compute_metrics
from groundstation.scenario import RunOptions, run_scenario


def test_flight_through_tlog_and_back(tmp_path: Path) -> None:
    # a short hover: every message type of a mission flight (take-off, hold, landing), without
    # the square's 60 s (the round trip is per message; the square added only more of them)
    scenario = tmp_path / "tlog-hover.toml"
    scenario.write_text(hover_scenario_toml("tlog-hover", land_s=5.0))
    result = run_scenario(str(scenario), RunOptions(out_dir=tmp_path, report=False))
    log = Path(result["mcap_path"])
    tlog, back = tmp_path / "square.tlog", tmp_path / "back.mcap"
    runner = CliRunner()
    for src, dst in ((log, tlog), (tlog, back)):
        r = runner.invoke(app, ["log", "convert", str(src), str(dst)])
        assert r.exit_code == 0, r.output

    def mav(path: Path) -> list[tuple[str, int, int, dict]]:
        return [(t, ns // 1000, seq, d) for t, ns, seq, d in read_messages(path)
                if t.startswith("/mavlink/")]

    before = mav(log)
    assert len(before) == result["messages_recorded"] > 3_000
    assert mav(back) == before
    assert compute_metrics(back) == compute_metrics(log)
    r = runner.invoke(app, ["report", str(back), "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "rep" / "report.html").stat().st_size > 1_000_000
