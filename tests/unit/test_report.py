"""write_report: the six PNGs, metrics.md and metrics.json."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from groundstation.metrics import DEFINITIONS, compute_metrics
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


def _cells(row: str) -> list[str]:
    """The cells of a GitHub-flavoured table row, as a renderer splits it (an escaped \\| stays)."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]


def test_every_table_row_has_its_three_cells() -> None:
    """A definition holding '|' (|mean altitude error|, |roll| or |pitch|) and a value holding
    one or a newline stay in their own cell."""
    metrics = {k: 1.0 for k in DEFINITIONS} | {"invalid_reasons": ["a|b", "c\nd"]}
    lines = metrics_markdown(metrics).splitlines()
    rows = lines[lines.index("|---|---|---|") + 1:]
    assert len(rows) == len(metrics)
    for row in rows:
        assert len(_cells(row)) == 3, row
    by_name = {_cells(r)[0]: _cells(r) for r in rows}
    assert by_name["steady_state_offset_m"][2].startswith("\\|mean altitude error\\| over")
    assert by_name["invalid_reasons"][1] == "a\\|b; c d"


def test_markdown_says_an_invalid_flight_is_not_a_result() -> None:
    md = metrics_markdown({"valid": False, "invalid_reasons": ["take-off not reached: 0.46 of "
                                                               "0.80 m by 12.0 s"]})
    assert md.splitlines()[0] == ("**Invalid**, because take-off not reached: 0.46 of 0.80 m by "
                                  "12.0 s. The numbers below are not a result.")
    assert metrics_markdown({"valid": True}).startswith("**Valid**")
