"""tools/run_tests.py (``make test``): the three sessions, their arguments, their exit statuses,
and an interrupted run that ends every test process it started."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "run_tests.py"


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("run_tests", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["run_tests"] = mod  # its dataclass looks its module up
    spec.loader.exec_module(mod)
    return mod


rt = _module()


def _run(*args: str, env: dict[str, str] | None = None,
         timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env={**os.environ, **(env or {})})


def test_a_selection_that_collects_nothing_fails_and_both_sessions_report() -> None:
    out = _run("tests/unit/test_port_lane.py", "-k", "no_test_has_this_name_xyz")
    assert out.returncode == 5, out.stdout[-2000:] + out.stderr[-2000:]  # pytest: none collected
    assert "not realtime: exit 5" in out.stdout and "; realtime: exit 5" in out.stdout
    assert "alone: exit 5" in out.stdout
    assert "----- the 'realtime' session" in out.stdout


def test_tests_on_one_side_only_pass_and_a_failure_on_either_side_fails() -> None:
    out = _run("tests/unit/test_port_lane.py", "-k", "test_lane_values")  # none are realtime
    assert out.returncode == 0, out.stdout[-2000:]
    assert "; realtime: exit 5" in out.stdout  # the empty sessions ran, and do not fail it
    assert "----- the 'alone' session" in out.stdout
    assert rt.result(0, 5) == rt.result(5, 0) == rt.result(0, 0) == rt.result(5, 5, 0) == 0
    assert rt.result(1, 0) == rt.result(0, 1) == rt.result(5, 1) == rt.result(0, 5, 1) == 1
    assert rt.result(5, 5) == rt.result(5, 5, 5) == 5 and rt.result(4) == 4
    assert rt.result(0, 3, 1) == 3  # the first that failed


def test_a_bad_worker_count_is_refused_before_any_test_runs() -> None:
    for bad in ("two", "0", "-1"):
        out = _run("-k", "x", env={"QBALL_TEST_WORKERS": bad}, timeout=60)
        assert out.returncode != 0
        assert f"QBALL_TEST_WORKERS={bad!r}" in out.stderr and "session" not in out.stdout
    out = _run("-n", "0", "-k", "x", timeout=60)
    assert out.returncode != 0 and "-n='0'" in out.stderr


def test_the_three_command_lines() -> None:
    a = rt.parse(["-x", "-mnot slow", "--basetemp", "/tmp/bt", "-p", "no:cacheprovider"])
    assert a.exitfirst and a.marks == "not slow" and not a.paths
    cpu, shared, alone = (rt.command(a, kind, 4) for kind in rt.SESSIONS)
    assert cpu[cpu.index("-m", 3) + 1] == "(not realtime and not alone) and (not slow)"
    assert shared[shared.index("-m", 3) + 1] == "(realtime and not alone) and (not slow)"
    assert alone[alone.index("-m", 3) + 1] == "(alone) and (not slow)"  # realtime or not
    assert cpu[cpu.index("-n") + 1] == "4" and "loadgroup" in cpu
    # two real-time tests at a time, a module on one worker; the loading ones never beside any
    assert shared[shared.index("-n"):shared.index("-n") + 4] == ["-n", "2", "--dist", "loadfile"]
    assert "-n" not in alone
    assert ("--basetemp=/tmp/bt/cpu" in cpu and "--basetemp=/tmp/bt/realtime" in shared
            and "--basetemp=/tmp/bt/alone" in alone)
    assert "tests" in cpu and cpu[-3:] == ["-x", "-p", "no:cacheprovider"]
    p = rt.parse(["tests/unit/test_port_lane.py::test_lane_values", "-n", "3", "--dist=load"])
    cmd = rt.command(p, rt.SESSIONS[0], rt.workers(p))
    assert p.paths and "tests" not in cmd and cmd[-1].endswith("::test_lane_values")
    assert cmd[cmd.index("-n"):cmd.index("-n") + 4] == ["-n", "3", "--dist", "load"]
    assert "load" not in rt.command(p, rt.SESSIONS[1], 3)  # --dist is the first session's
    for kind in rt.SESSIONS:  # one worker: plain pytest in every session
        assert "-n" not in rt.command(rt.parse([]), kind, 1)


def test_sigterm_ends_the_session_through_its_finally(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "tests/unit/probes/probe_sleep.py"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "QBALL_SLEEP_PROBE_OUT": str(tmp_path),
                                 "QBALL_TEST_WORKERS": "2"})
    try:
        end = time.monotonic() + 60
        while not (tmp_path / "pid").exists() and time.monotonic() < end:
            time.sleep(0.1)
        assert (tmp_path / "pid").exists(), "the probe never started"
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
        assert rc == 2  # interrupted (pytest's status), the real-time session not run
        assert (tmp_path / "cleaned").read_text() == "yes"  # the test's finally ran
        pid = int((tmp_path / "pid").read_text())
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # the worker that ran it is gone
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_no_xdist_basetemp_and_marks_edge_cases(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                               ) -> None:
    assert rt.workers(rt.parse(["-p", "no:xdist"])) == 1  # no -n for a pytest without xdist
    assert rt.parse(["-m", ""]).marks is None and rt.parse(["-m=slow"]).marks == "slow"
    monkeypatch.chdir(tmp_path)
    cmd = rt.command(rt.parse(["--basetemp", "new/bt"]), rt.SESSIONS[1], 1)  # relative, new
    assert f"--basetemp={tmp_path / 'new' / 'bt' / 'realtime'}" in cmd
    assert (tmp_path / "new" / "bt").is_dir()  # pytest makes only the last part itself


def test_a_session_that_ignores_the_interrupt_is_killed_after_the_grace(tmp_path: Path) -> None:
    """SIGTERM to run_tests while its session ignores SIGINT: killed GRACE_S later, not never."""
    script = tmp_path / "grace.py"
    script.write_text(
        "import sys, runpy\n"
        f"mod = runpy.run_path({str(SCRIPT)!r}, run_name='run_tests_grace')\n"
        "S = mod['Session']\n"
        "mod['GRACE_S'] = 1.0\n"
        "S.run.__globals__['GRACE_S'] = 1.0\n"
        "rc = S().run([sys.executable, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); print(1, flush=True); time.sleep(30)'])\n"
        "print('rc', rc, flush=True)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "1"  # started
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
        assert f"rc {-signal.SIGKILL}" in out  # the session was killed
        assert time.monotonic() - t0 < 8  # about GRACE_S, far from the child's 30 s
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_the_later_sessions_stop_where_the_run_must_end(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A usage error or a failure with -x in any session skips the ones after it (and says what
    ran); an interrupt in a later session never passes; QBALL_REALTIME_WORKERS caps the shared
    real-time session, and a bad value is refused."""
    def fake(codes: list[int], interrupt_at: int | None = None) -> list[list[str]]:
        ran: list[list[str]] = []

        def run(self: object, cmd: list[str]) -> int:
            ran.append(cmd)
            if interrupt_at is not None and len(ran) == interrupt_at:
                rt.Session.interrupted = True
            return codes[len(ran) - 1]

        monkeypatch.setattr(rt.Session, "run", run)
        monkeypatch.setattr(rt.Session, "interrupted", False)
        return ran

    ran = fake([0, 1, 0])
    assert rt.main(["-x"]) == 1 and len(ran) == 2  # the shared real-time session failed: stop
    out = capsys.readouterr().out
    assert "realtime: exit 1 in" in out and "the later sessions not run" in out
    ran = fake([0, 1, 0])
    assert rt.main([]) == 1 and len(ran) == 3  # without -x every session runs
    ran = fake([0, 4, 0])
    assert rt.main([]) == 4 and len(ran) == 2  # a usage error stops the run
    ran = fake([0, 0, 0], interrupt_at=2)
    assert rt.main([]) == rt.INTERRUPTED and len(ran) == 2  # interrupted: never a pass
    ran = fake([5, 0, 1])
    assert rt.main([]) == 1 and len(ran) == 3  # the alone session's failure fails the run
    monkeypatch.setenv("QBALL_REALTIME_WORKERS", "1")
    assert "-n" not in rt.command(rt.parse([]), rt.SESSIONS[1], 4)
    monkeypatch.setenv("QBALL_REALTIME_WORKERS", "3")
    shared = rt.command(rt.parse([]), rt.SESSIONS[1], 4)
    assert shared[shared.index("-n") + 1] == "3"
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("QBALL_REALTIME_WORKERS", bad)
        with pytest.raises(SystemExit, match="QBALL_REALTIME_WORKERS"):
            rt.command(rt.parse([]), rt.SESSIONS[1], 4)


def test_an_interrupt_between_two_sessions_starts_no_other(monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGINT after a session ended and before the next started: no traceback, no other
    session, and the run does not pass."""
    ran: list[list[str]] = []

    def run(self: object, cmd: list[str]) -> int:
        ran.append(cmd)
        os.kill(os.getpid(), signal.SIGINT)  # as if it came just after the session ended
        return 0

    monkeypatch.setattr(rt.Session, "run", run)
    monkeypatch.setattr(rt.Session, "interrupted", False)
    before = signal.getsignal(signal.SIGINT)
    assert rt.main([]) == rt.INTERRUPTED and len(ran) == 1
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handler back
