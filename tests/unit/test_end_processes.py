"""groundstation.launch.end_processes: what every runner and harness ends its children with."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from groundstation.launch import end_processes

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

PY = sys.executable
_READY_THEN_SLEEP = "import sys, time; print('ready', flush=True); time.sleep(60)"
_IGNORE_TERM = ("import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                "print('ready', flush=True); time.sleep(60)")


def _start(code: str) -> subprocess.Popen[bytes]:
    p = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    assert p.stdout is not None and p.stdout.readline().strip() == b"ready"
    return p


def test_sigterm_first_then_sigkill_for_what_ignores_it() -> None:
    polite = _start(_READY_THEN_SLEEP)
    stubborn = _start(_IGNORE_TERM)
    try:
        t0 = time.monotonic()
        end_processes([polite, stubborn], grace_s=0.5)
        took = time.monotonic() - t0
        assert polite.returncode == -signal.SIGTERM
        assert stubborn.returncode == -signal.SIGKILL
        assert took < 3.0  # one shared grace period, not one per process
    finally:
        for p in (polite, stubborn):
            if p.poll() is None:
                p.kill()
                p.wait()


def test_already_ended_processes_are_left_as_they_ended() -> None:
    done = subprocess.Popen([PY, "-c", "raise SystemExit(7)"])
    done.wait()
    end_processes([done])
    assert done.returncode == 7
