"""write_report: the six PNGs, metrics.md and metrics.json."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from groundstation.metrics import compute_metrics
from groundstation.report import PNGS, metrics_markdown, write_report

sys.path.insert(0, str(Path(__file__).parent))
from test_metrics import make_flight  # noqa: E402


def test_report_files(tmp_path: Path) -> None:
    p = tmp_path / "f.mcap"
    make_flight(p)
    files = write_report(p, tmp_path / "rep")
    names = [f.name for f in files]
    assert names == [*PNGS, "metrics.md", "metrics.json", "report.html"]
    for f in files[:6]:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
    js = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert js == json.loads(json.dumps(compute_metrics(p)))
    md = (tmp_path / "rep" / "metrics.md").read_text()
    assert "| floor_contacts_in_flight | 1 |" in md and "| tick_us_p99 | — |" in md


def test_markdown_formatting() -> None:
    assert metrics_markdown({"a": 0.123456, "b": None, "c": 3}).splitlines()[2:] == [
        "| a | 0.1235 |  |", "| b | — |  |", "| c | 3 |  |"]
    rms = metrics_markdown({"rms_tracking_error_m": 0.3}).splitlines()[2]
    assert rms.startswith("| rms_tracking_error_m | 0.3 | RMS 3-D truth - target")


def test_markdown_says_an_invalid_flight_is_not_a_result() -> None:
    md = metrics_markdown({"valid": False, "invalid_reasons": ["take-off not reached: 0.46 of "
                                                               "0.80 m by 12.0 s"]})
    assert md.splitlines()[0] == ("**Invalid**, because take-off not reached: 0.46 of 0.80 m by "
                                  "12.0 s. The numbers below are not a result.")
    assert metrics_markdown({"valid": True}).startswith("**Valid**")
