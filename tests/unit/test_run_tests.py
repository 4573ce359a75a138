"""tools/run_tests.py (``make test``): both sessions run, and either one's failure fails it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_selection_that_collects_nothing_fails_and_both_sessions_report() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "run_tests.py"), "-k",
                          "no_test_has_this_name_xyz"], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 5, out.stdout[-2000:] + out.stderr[-2000:]  # pytest: none collected
    assert "not realtime: exit 5" in out.stdout and "realtime: exit 5" in out.stdout
    assert "----- the 'realtime' session" in out.stdout

