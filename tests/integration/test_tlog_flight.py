"""A real scenario flight through tlog and back: every MAVLink message the same (fields
included: they came off the wire), the metrics the same, and `gcs report` writes its page."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.logio import read_messages
from groundstation.metrics import compute_metrics
from groundstation.scenario import RunOptions, run_scenario


def test_square_through_tlog_and_back(tmp_path: Path) -> None:
    result = run_scenario("square", RunOptions(out_dir=tmp_path, report=False))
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
    assert len(before) == result["messages_recorded"] > 30_000
    assert mav(back) == before
    assert compute_metrics(back) == compute_metrics(log)
    r = runner.invoke(app, ["report", str(back), "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "rep" / "report.html").stat().st_size > 1_000_000
