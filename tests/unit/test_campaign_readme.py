"""tools/campaign_readme.py: the README's campaign digest from a hand-made summary.json."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "campaign_readme.py"
_spec = importlib.util.spec_from_file_location("campaign_readme", _TOOL)
assert _spec is not None and _spec.loader is not None
cr = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cr)


def _stat(sc: str, arm: str, metric: str, mean: float, std: float, p5: float, p95: float,
          n: int = 3) -> dict[str, Any]:
    return {"scenario": sc, "arm": arm, "metric": metric, "timing": False, "n": n,
            "mean": mean, "std": std, "p5": p5, "p50": mean, "p95": p95}


SUMMARY: dict[str, Any] = {
    "campaign": {"name": "demo"},
    "runs": {"planned": 8, "recorded": 7, "missing": 1, "ok": 5, "invalid": 1, "failed": 1},
    "groups": [
        {"scenario": "payload-drop", "arm": "mpc", "runs": 3, "ok": 3, "invalid": 0, "failed": 0},
        {"scenario": "payload-drop", "arm": "pid", "runs": 2, "ok": 2, "invalid": 0, "failed": 0},
        {"scenario": "square", "arm": "mpc", "runs": 1, "ok": 0, "invalid": 1, "failed": 0},
        {"scenario": "square", "arm": "pid", "runs": 1, "ok": 0, "invalid": 0, "failed": 1},
        {"scenario": "square", "arm": "lqr", "runs": 1, "ok": 1, "invalid": 0, "failed": 0},
    ],
    "reasons": [
        {"scenario": "square", "arm": "mpc", "status": "invalid", "reason": "x", "count": 1,
         "example": "take-off not reached | by 12 s"},
        {"scenario": "square", "arm": "pid", "status": "failed", "reason": "y", "count": 1,
         "example": "configuration failed"},
    ],
    "metrics": [
        _stat("payload-drop", "mpc", "rms_tracking_error_m", 0.1234, 0.01, 0.11, 0.14),
        _stat("payload-drop", "mpc", "payload_overshoot_pct", 2.5, 0.25, 2.1, 2.9),
        _stat("payload-drop", "pid", "payload_overshoot_pct", 6.0, 0.5, 5.5, 6.5, n=2),
        {**_stat("square", "lqr", "max_tilt_rad", 0.2, 0.0, 0.2, 0.2, n=1), "std": None},
    ],
    "paired": [
        {"scenario": "payload-drop", "a": "mpc", "b": "pid", "metric": "payload_overshoot_pct",
         "n": 2, "mean": -3.5, "ci95": [-4.0, -3.0]},
        {"scenario": "payload-drop", "a": "mpc", "b": "pid", "metric": "rms_tracking_error_m",
         "n": 2, "mean": 9.0, "ci95": [8.0, 10.0]},  # not the headline: not shown
    ],
}


def test_headline_metric_by_scenario_family() -> None:
    assert cr.headline("payload-drop-constrained")[0] == "payload_overshoot_pct"
    assert cr.headline("fault-beyond-single")[0] == "touchdown_rate_m_s"
    assert cr.headline("fault-single-undeclared")[0] == "fault_max_alt_loss_m"
    assert cr.headline("model-error-tref")[0] == "steady_state_offset_m"
    assert cr.headline("something-else")[0] == "rms_tracking_error_m"


def test_digest_rows_cells_reasons_and_paired_headline() -> None:
    lines = cr.digest(SUMMARY).splitlines()
    assert lines[0] == "7 of 8 runs: 5 valid, 1 invalid, 1 failed."
    assert ("| payload-drop | mpc | 3/3 | 0.123 +- 0.01 [0.11, 0.14] | overshoot % | "
            "2.5 +- 0.25 [2.1, 2.9] |  |") in lines
    assert "| payload-drop | pid | 2/2 | - | overshoot % | 6 +- 0.5 [5.5, 6.5] |  |" in lines
    # a pipe in a reason would break the table
    assert ("| square | mpc | 0/1 | - | max tilt rad | - | take-off not reached / by 12 s (1) |"
            in lines)
    assert "| square | pid | 0/1 | - | max tilt rad | - | configuration failed (1) |" in lines
    assert "| square | lqr | 1/1 | - | max tilt rad | 0.2 +- - [0.2, 0.2] |  |" in lines  # n = 1
    assert "| payload-drop | overshoot % | -3.5 [-4, -3] (2) | - |" in lines  # mpc - pid, - lqr
    assert "| square | max tilt rad | - | - |" in lines
    assert "9 [8, 10]" not in "\n".join(lines)


def test_write_replaces_only_the_marked_block_and_refuses_a_file_without(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text(json.dumps(SUMMARY))
    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- campaign-demo:start -->\nold\n<!-- campaign-demo:end -->\nb\n")
    proc = subprocess.run([sys.executable, str(_TOOL), str(tmp_path), "--write", str(readme)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    text = readme.read_text()
    assert text.startswith("a\n<!-- campaign-demo:start -->\n7 of 8 runs")
    assert text.endswith("| square | max tilt rad | - | - |\n<!-- campaign-demo:end -->\nb\n")
    assert "old" not in text
    bare = tmp_path / "bare.md"
    bare.write_text("nothing here\n")
    with pytest.raises(ValueError, match="no <!-- campaign-demo:start -->"):
        cr.write_block(bare, "demo", "x")
    assert bare.read_text() == "nothing here\n"
    proc = subprocess.run([sys.executable, str(_TOOL), str(tmp_path / "nope")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "run gcs campaign report" in proc.stderr
