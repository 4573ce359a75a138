"""Run only by test_run_tests.py::test_sigterm_ends_the_session_through_its_finally, named on
the command line (not ``test_*.py``: the suite never collects it): sleeps until interrupted,
then says its ``finally`` ran."""

from __future__ import annotations

import os
import time
from pathlib import Path


def test_sleep_probe() -> None:
    d = Path(os.environ["QBALL_SLEEP_PROBE_OUT"])
    try:
        (d / "pid.tmp").write_text(str(os.getpid()))
        (d / "pid.tmp").rename(d / "pid")  # whole when it appears
        time.sleep(120)
    finally:
        (d / "cleaned").write_text("yes")
