"""groundstation.launch.end_processes (what every runner and harness ends its children with)
and wait_exit (what it and the campaign worker wait with)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from groundstation.launch import end_processes, wait_exit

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


@pytest.mark.parametrize("pidfd", [True, False])
def test_wait_exit_tells_ended_from_running(pidfd: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Both ways of waiting (a pidfd, and Popen.wait where there is none) give the same
    answers: True for a process that ends (reaped, its status kept), False for one still
    running when the wait is over."""
    if not pidfd:
        monkeypatch.delattr(os, "pidfd_open", raising=False)
    else:  # Linux 5.3+ and Python 3.9+, as the runner's machines (Debian)
        assert hasattr(os, "pidfd_open")
    sleeper = _start(_READY_THEN_SLEEP)
    quick = subprocess.Popen([PY, "-c", "raise SystemExit(3)"])
    try:
        assert wait_exit(quick, 30.0) and quick.returncode == 3
        assert wait_exit(quick, 0.0)  # already reaped: at once
        assert not wait_exit(sleeper, 0.2) and sleeper.returncode is None
        sleeper.send_signal(signal.SIGTERM)
        assert wait_exit(sleeper, 30.0) and sleeper.returncode == -signal.SIGTERM
    finally:
        for p in (sleeper, quick):
            if p.poll() is None:
                p.kill()
                p.wait()
