"""A campaign flight in a process of its own (groundstation.campaign.flight, worker.fly_in_process):
what comes back when the process cannot fly, fails, or never ends, and that nothing of it is
left running afterwards; each spawned, and forked from the launcher
(groundstation.campaign.zygote)."""

from __future__ import annotations

import os
import threading
import time
import uuid
from pathlib import Path

import psutil
import pytest

from groundstation.campaign import worker
from groundstation.campaign.worker import FlightTask, close_launchers, fly, fly_in_process
from groundstation.campaign.zygote import Zygote

LAUNCH = pytest.mark.parametrize("fork", [False, True], ids=["spawn", "fork"])


@pytest.fixture(autouse=True)
def _fresh_launcher() -> object:
    """A launcher of this test's own (started with its environment), ended after it."""
    close_launchers()
    yield
    close_launchers()


def _request(tmp_path: Path, scenario: str, **kw: object) -> dict[str, object]:
    return {"scenario": scenario, "controller": "pid", "solver": "auto", "seed": 1,
            "out_dir": str(tmp_path / "out"), "pin": False, "timeout_s": None, **kw}


def _ours(mark: str) -> list[psutil.Process]:
    """The processes alive with ``QBALL_TEST_MARK=mark`` in their environment (inherited from
    this test: the flight process and its emulator and autopilot), zombies and the launcher
    (kept for the thread's next flight) aside."""
    out = []
    for p in psutil.process_iter():
        try:
            if p.pid != os.getpid() and p.environ().get("QBALL_TEST_MARK") == mark \
                    and p.status() != psutil.STATUS_ZOMBIE and p.name() != "qball-launcher":
                out.append(p)
        except psutil.Error:  # ended meanwhile, or not ours to read
            continue
    return out


@LAUNCH
def test_an_unknown_scenario_is_a_failed_run_with_the_runners_reason(tmp_path: Path,
                                                                    fork: bool) -> None:
    status, reason, result, cpu_s, children = fly_in_process(
        _request(tmp_path, "no-such-scenario"), tmp_path, fork=fork)
    assert (cpu_s is not None) == fork and children == {}  # none started
    assert status == "failed" and result is None
    assert "no-such-scenario" in reason, reason


@LAUNCH
def test_a_process_that_dies_without_an_outcome_says_so_with_its_last_lines(
        tmp_path: Path, fork: bool) -> None:
    req = _request(tmp_path, "square")
    del req["controller"]  # the process cannot even read its request
    status, reason, result, _cpu, _children = fly_in_process(req, tmp_path, fork=fork)
    assert status == "failed" and result is None
    assert reason.startswith("the flight process exited 1 with no outcome: "), reason
    assert "KeyError: 'controller'" in reason


@LAUNCH
def test_a_flight_past_its_guard_is_ended_with_its_children(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fork: bool) -> None:
    mark = uuid.uuid4().hex
    monkeypatch.setenv("QBALL_TEST_MARK", mark)
    # mid-flight: a spawned flight process is still importing at 1 s, a forked one flies the
    # whole square in under 3 s of wall time
    guard_s = 1.0 if fork else 3.0
    start = time.monotonic()
    status, reason, result, _cpu, children = fly_in_process(
        _request(tmp_path, "square"), tmp_path, guard_s=guard_s, fork=fork)
    assert status == "failed"
    # the runner ends cleanly on the SIGTERM and tells what it had
    assert reason.startswith(f"the flight process gave no outcome in {guard_s:.0f} s; then "
                             "terminated"), reason
    assert result is None  # no metrics from a flight cut short (its MCAP is kept)
    how = "forked" if fork else "spawned"
    assert children == {"sim-vehicle": how, "onboard": how}
    assert time.monotonic() - start < guard_s + 20.0  # the guard, then at most the grace
    deadline = time.monotonic() + 5.0
    while _ours(mark) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _ours(mark), [p.cmdline() for p in _ours(mark)]


def test_close_launchers_ends_the_kept_launcher(tmp_path: Path) -> None:
    fly_in_process(_request(tmp_path, "no-such-scenario"), tmp_path, fork=True)
    kept = [p for p in psutil.Process().children() if p.name() == "qball-launcher"]
    assert len(kept) == 1  # kept for this thread's next flight
    assert close_launchers() == 1
    assert not kept[0].is_running() or kept[0].status() == psutil.STATUS_ZOMBIE
    assert close_launchers() == 0
    # and the next forked flight starts one again
    status, reason, _result, cpu_s, _children = fly_in_process(
        _request(tmp_path, "no-such-scenario"), tmp_path, fork=True)
    assert status == "failed" and "no-such-scenario" in reason and cpu_s is not None


def test_a_launcher_that_fails_is_told_and_the_attempt_spawns(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a launcher that takes the request and ends without forking
    monkeypatch.setattr(Zygote, "COMMAND", ("-c", "import sys; sys.stdin.readline(); "
                                                  "sys.exit(3)"))
    data = Path(__file__).resolve().parent / "campaign_data"
    task = FlightTask("t1", "hover-short", str(data / "hover-short.toml"), "pid", "auto", 1, 0,
                      (("MDL_MASS_KG", 25.0),), str(tmp_path))  # refused: a quick failed run
    rec = fly(task)
    assert rec["launch"]["flight"] == "spawned"
    assert rec["launch"]["launcher"].startswith("failed: the launcher ended (exit 3)"), rec
    assert rec["status"] == "failed" and "MDL_MASS_KG" in rec["reason"], rec["reason"]


def test_a_launcher_flying_is_not_closed(tmp_path: Path) -> None:
    """Two campaigns on one cluster: the end of one leaves the other's flights their launcher."""
    fly_in_process(_request(tmp_path, "no-such-scenario"), tmp_path, fork=True)
    z = worker._launcher()  # this thread's, as fly_in_process used it
    with z.busy:  # as while a flight flies from it
        assert close_launchers() == 0
        assert z.alive()
    assert close_launchers() == 1 and not z.alive()


def test_a_launcher_dying_mid_flight_leaves_the_flight_its_attempt(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The flight process runs on (an orphan): it is waited for and its outcome read, the
    attempt does not fly it a second time, and nothing of it is left running."""
    mark = uuid.uuid4().hex
    monkeypatch.setenv("QBALL_TEST_MARK", mark)
    got: list[worker.FlightOutcome] = []
    launcher: list[Zygote] = []

    def fly_square() -> None:
        got.append(fly_in_process(_request(tmp_path, "square"), tmp_path, guard_s=60.0,
                                  fork=True))
        launcher.append(worker._launcher())  # this thread's

    t = threading.Thread(target=fly_square, daemon=True)
    t.start()
    try:
        deadline = time.monotonic() + 20.0
        flights: list[psutil.Process] = []
        while not flights and time.monotonic() < deadline:
            launchers = [p for p in psutil.Process().children() if p.name() == "qball-launcher"]
            flights = [c for la in launchers for c in la.children() if c.name() == "qball-flight"]
            time.sleep(0.05)
        assert flights, "no flight process"
        time.sleep(0.5)  # flying
        launchers[0].kill()
    finally:
        t.join(timeout=120)
    assert not t.is_alive()
    status, reason, result, cpu_s, children = got[0]
    assert status == "ok", reason  # the orphan flew to its end and wrote its outcome
    assert result is not None and result["valid"] is True
    assert cpu_s is None  # nobody waited for it to tell
    assert children == {"sim-vehicle": "forked", "onboard": "forked"}  # not flown again
    assert launcher[0].failures == 1 and not launcher[0].broken
    launcher[0].close()
    deadline = time.monotonic() + 5.0
    while _ours(mark) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _ours(mark), [p.cmdline() for p in _ours(mark)]
