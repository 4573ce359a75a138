"""tools/run_tests.py (``make test``): both sessions run, either one's failure fails it, and
a bad worker count is refused."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_selection_that_collects_nothing_fails_and_both_sessions_report() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "run_tests.py"),
                          "tests/unit/test_port_lane.py", "-k", "no_test_has_this_name_xyz"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 5, out.stdout[-2000:] + out.stderr[-2000:]  # pytest: none collected
    assert "not realtime: exit 5" in out.stdout and "realtime: exit 5" in out.stdout
    assert "----- the 'realtime' session" in out.stdout



def test_a_bad_worker_count_is_refused_before_any_test_runs() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "run_tests.py"), "-k", "x"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT,
                         env={**os.environ, "QBALL_TEST_WORKERS": "two"})
    assert out.returncode != 0
    assert "QBALL_TEST_WORKERS='two'" in out.stderr and "session" not in out.stdout
