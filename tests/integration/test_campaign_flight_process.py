"""A campaign flight in a process of its own (groundstation.campaign.flight, worker.fly_in_process):
what comes back when the process cannot fly, fails, or never ends, and that nothing of it is
left running afterwards."""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

import psutil
import pytest

from groundstation.campaign.worker import fly_in_process


def _request(tmp_path: Path, scenario: str, **kw: object) -> dict[str, object]:
    return {"scenario": scenario, "controller": "pid", "solver": "auto", "seed": 1,
            "out_dir": str(tmp_path / "out"), "pin": False, "timeout_s": None, **kw}


def _ours(mark: str) -> list[psutil.Process]:
    """The processes alive with ``QBALL_TEST_MARK=mark`` in their environment (inherited from
    this test: the flight process and its emulator and autopilot), zombies aside."""
    out = []
    for p in psutil.process_iter():
        try:
            if p.pid != os.getpid() and p.environ().get("QBALL_TEST_MARK") == mark \
                    and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:  # ended meanwhile, or not ours to read
            continue
    return out


def test_an_unknown_scenario_is_a_failed_run_with_the_runners_reason(tmp_path: Path) -> None:
    status, reason, result = fly_in_process(_request(tmp_path, "no-such-scenario"), tmp_path)
    assert status == "failed" and result is None
    assert "no-such-scenario" in reason, reason


def test_a_process_that_dies_without_an_outcome_says_so_with_its_last_lines(
        tmp_path: Path) -> None:
    req = _request(tmp_path, "square")
    del req["controller"]  # the process cannot even read its request
    status, reason, result = fly_in_process(req, tmp_path)
    assert status == "failed" and result is None
    assert reason.startswith("the flight process exited 1 with no outcome: "), reason
    assert "KeyError: 'controller'" in reason


def test_a_flight_past_its_guard_is_ended_with_its_children(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mark = uuid.uuid4().hex
    monkeypatch.setenv("QBALL_TEST_MARK", mark)
    start = time.monotonic()
    status, reason, result = fly_in_process(_request(tmp_path, "square"), tmp_path, guard_s=3.0)
    assert status == "failed"
    # the runner ends cleanly on the SIGTERM and tells what it had
    assert reason.startswith("the flight process gave no outcome in 3 s; then terminated"), reason
    assert result is None  # no metrics from a flight cut short (its MCAP is kept)
    assert time.monotonic() - start < 3.0 + 20.0  # the guard, then at most the grace to end
    deadline = time.monotonic() + 5.0
    while _ours(mark) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _ours(mark), [p.cmdline() for p in _ours(mark)]
