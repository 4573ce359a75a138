"""``gcs report FILE`` of a scenario's recording gives the metrics the runner gave: the
recording names the hold windows and tilt limit they were computed with (the ``scenario``
metadata), so the hover metrics are not lost on a re-report (they were None before)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.flight_series import metric_windows, read_metadata

HOVER = Path(__file__).resolve().parent / "campaign_data" / "hover-short.toml"
HOVER_KEYS = ("steady_state_offset_m", "hover_max_tilt_rad", "hover_thrust_std_n")


def test_a_reported_recording_has_the_runners_hover_metrics(tmp_path: Path) -> None:
    out, runner_json = tmp_path / "out", tmp_path / "runner.json"
    r = subprocess.run([sys.executable, "-m", "groundstation", "scenario", "run", str(HOVER),
                        "--controller", "pid", "--out", str(out), "--no-report", "--quiet",
                        "--metrics-json", str(runner_json)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    runner = json.loads(runner_json.read_text())
    (mcap,) = out.glob("*.mcap")
    assert metric_windows(read_metadata(mcap)) == {"hold_windows_s": [(7.0, 12.0)],
                                                   "tilt_limit_rad": pytest.approx(0.2618,
                                                                                   abs=0.2)}
    rep = subprocess.run([sys.executable, "-m", "groundstation", "report", str(mcap), "--json",
                          "-", "--no-html", "--out", str(tmp_path / "rep")],
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr[-2000:]
    again = json.loads(rep.stdout)
    for key in HOVER_KEYS:
        assert runner[key] is not None and again[key] == pytest.approx(runner[key]), key


@pytest.mark.parametrize("scenario", [
    {},  # gcs record: no scenario record
    {"name": "x"},  # an older recording: no windows
    {"hold_windows_s": "not json", "tilt_limit_rad": "[1, 2]"},
    {"hold_windows_s": "[[1, 2, 3]]", "tilt_limit_rad": "NaN"},
])
def test_a_recording_without_usable_windows_gives_none(scenario: dict[str, str]) -> None:
    meta = {"scenario": scenario} if scenario else {}
    assert metric_windows(meta) == {}
