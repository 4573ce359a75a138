"""A campaign worker's launcher of flight processes: ``python -m groundstation.campaign.zygote``.

It imports a flight's code once (the runner, the recorder, the metrics, and the emulator's and
the autopilot's programs: :data:`PRELOAD`) and forks each flight process from there
(:mod:`groundstation.forking`); a flight process forked so forks its emulator and autopilot
in turn. A run then starts no interpreter and imports nothing again: about 0.8 s of CPU less a
run (0.3 s for the flight process, 0.2-0.3 s for each child, with one BLAS thread each).

Each child is still a process of its own: the flight process (its own session, its log, the
request and outcome files of :mod:`groundstation.campaign.flight`) runs ``flight.main`` as
``python -m groundstation.campaign.flight REQ OUT`` would.

The protocol, one JSON object a line, one flight at a time:

- stdin: ``{"args": [REQ, OUT], "log": LOG, "cpus": [CORE, ...] or null}``;
- stdout: ``{"pid": PID}`` once the flight process runs, then ``{"pid": PID, "exit": CODE,
  "cpu_s": S}`` when it has ended (``os.wait4``: its CPU and that of the children it waited
  for, the emulator and the autopilot), or ``{"error": TEXT}`` for a request it cannot take.

The worker starts it with :func:`groundstation.launch.child_env` (one BLAS thread: the
children inherit it). End of stdin ends it. It has one thread (the forks need it), and it
waits for each flight process itself (``os.wait4``), which gives the flight's CPU.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from groundstation.forking import can_fork, fork_program, readable, set_process_name
from groundstation.forking import pidfd as open_pidfd

__all__ = ["FLIGHT", "PRELOAD", "Zygote", "ZygoteError", "main"]

FLIGHT = "groundstation.campaign.flight"
# ending a flight past its guard: SIGTERM to its group (the runner ends its children and tells
# what it had, as for a spawned one), then SIGKILL; each step waits this long
END_STEPS = ((signal.SIGTERM, 15.0), (signal.SIGKILL, 5.0))
# what a flight imports by its end (the default controllers and solver); the others
# (scipy.signal for the observer design, osqp) are imported by the child that needs them
PRELOAD = (
    FLIGHT, "groundstation.scenario", "groundstation.live", "groundstation.scene",
    "groundstation.recorder", "groundstation.metrics", "groundstation.validation", "numpy.ma",
    "encodings.idna", "sim_vehicle.__main__", "sim_vehicle.hil", "onboard.process",
    "onboard.control.mpc", "onboard.control.efficient", "onboard.control.pid",
    "onboard.control.lqr", "onboard.control.baselines_config", "onboard.control.models",
)


def _reply(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _fly(req: dict[str, Any]) -> None:
    args = [str(a) for a in req["args"]]
    log = Path(str(req["log"]))
    cpus = set(int(c) for c in req["cpus"]) if req.get("cpus") else None
    if not can_fork(FLIGHT):
        _reply({"error": "cannot fork here (more than one thread)"})
        return
    # not with_parent: a flight outlives a launcher that dies (the worker waits for it)
    pid = fork_program(FLIGHT, args, log, cpus, with_parent=False).pid
    _reply({"pid": pid})
    _, status, usage = os.wait4(pid, 0)
    _reply({"pid": pid, "exit": os.waitstatus_to_exitcode(status),
            "cpu_s": usage.ru_utime + usage.ru_stime})


def main() -> int:
    set_process_name("qball-launcher")
    for name in PRELOAD:
        importlib.import_module(name)
    # The imports live as long as every process forked from here: out of the cycle
    # collector's passes (a full collection in a flight or its children would walk them, and
    # write to their pages, which fork shares until written)
    gc.collect()
    gc.freeze()
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            req = json.loads(line)
            if not isinstance(req, dict) or not isinstance(req.get("args"), list) \
                    or "log" not in req:
                raise ValueError("want {'args': [...], 'log': PATH, 'cpus': [...] or null}")
        except ValueError as exc:
            _reply({"error": f"bad request: {exc}"})
            continue
        _fly(req)
    return 0


class ZygoteError(RuntimeError):
    """The launcher could not start a flight (it did not start, refused the request or stopped
    answering before the flight process ran): nothing flew, so the attempt may spawn instead."""


class Zygote:
    """A worker thread's launcher: the process started on first use, one flight at a time.

    ``fly`` sends a request and waits for the flight process's end, ending a flight that
    outlives ``guard_s`` as the worker ends a spawned one (SIGTERM to its process group, so the
    runner ends its children and tells what it had, then SIGKILL). Once the flight process
    runs, the flight is this attempt's whatever the launcher does: a launcher that dies then is
    no reason to fly it again, its flight is waited for (a pidfd) and ended as any other.
    After :data:`MAX_FAILURES` failures :attr:`broken` says to spawn instead.
    """

    START_S = 60.0  # the first answer: the launcher's imports (about 0.5 s here), then a fork
    COMMAND = ("-m", "groundstation.campaign.zygote")  # after sys.executable
    MAX_FAILURES = 2

    def __init__(self, log_path: Path) -> None:
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None
        self._buf = b""
        self.busy = threading.Lock()  # held while a flight flies (close_idle leaves it)
        self.failures = 0

    @property
    def broken(self) -> bool:
        return self.failures >= self.MAX_FAILURES

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def start(self) -> None:
        from groundstation.launch import child_env

        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, *self.COMMAND], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=log, start_new_session=True, env=child_env())
        self._buf = b""

    def _answer(self, timeout_s: float) -> dict[str, Any] | None:
        """The launcher's next answer (a JSON object), None after ``timeout_s``; ZygoteError if
        it ended, ValueError if it said something else."""
        assert self.proc is not None and self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not readable(fd, left):
                return None
            chunk = os.read(fd, 65536)
            if not chunk:
                raise ZygoteError(f"the launcher ended (exit {self.proc.wait()}): "
                                  f"{self.log_path}")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        answer = json.loads(line)
        if not isinstance(answer, dict):
            raise ValueError(f"not an answer: {line[:200]!r}")
        return answer

    def fly(self, args: list[str], log: Path, cpus: set[int] | None,
            guard_s: float) -> tuple[int | None, float | None, bool]:
        """(exit code, CPU s of the flight and its children, whether it outlived ``guard_s``);
        the code and the CPU are None when the launcher did not see the flight end. Raises
        ZygoteError when no flight process ran (the attempt may fly another way)."""
        with self.busy:
            try:
                pid = self._start_flight(args, log, cpus)
            except BaseException as exc:
                self.failures += 1
                launcher_failed = isinstance(exc, ZygoteError | ValueError | OSError)
                forked = self._abandon()  # it may have forked all the same: then it flies
                if forked is None:
                    if launcher_failed:
                        raise ZygoteError(str(exc)) from exc
                    raise
                pidfd = open_pidfd(forked)
                try:
                    if not launcher_failed:  # (KeyboardInterrupt, ...): end it, then go on
                        _end_group(pidfd, forked, 0.0)
                        raise
                    return None, None, not _end_group(pidfd, forked, guard_s)
                finally:
                    _close(pidfd)
            return self._wait_flight(pid, guard_s)

    def _start_flight(self, args: list[str], log: Path, cpus: set[int] | None) -> int:
        if not self.alive():
            self.start()
        assert self.proc is not None and self.proc.stdin is not None
        req = {"args": args, "log": str(log), "cpus": sorted(cpus) if cpus else None}
        try:
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            self.proc.stdin.flush()
        except OSError as exc:
            raise ZygoteError(f"the launcher is gone: {exc}") from exc
        first = self._answer(self.START_S)
        if first is None or not isinstance(first.get("pid"), int) or "exit" in first:
            raise ZygoteError(f"the launcher did not fork: {first or 'no answer'}")
        return int(first["pid"])

    def _abandon(self) -> int | None:
        """Kill the launcher, then read what it had said: the pid of a flight it forked and did
        not see end, or None."""
        p, self.proc = self.proc, None
        if p is None:
            return None
        p.kill()
        p.wait()
        said = self._buf + (p.stdout.read() if p.stdout is not None else b"")
        self._buf = b""
        if p.stdout is not None:
            p.stdout.close()
        if p.stdin is not None:
            with contextlib.suppress(OSError):
                p.stdin.close()
        forked: set[int] = set()
        for line in said.splitlines():
            with contextlib.suppress(ValueError):
                a = json.loads(line)
                if isinstance(a, dict) and isinstance(a.get("pid"), int):
                    (forked.discard if "exit" in a else forked.add)(a["pid"])
        return max(forked) if forked else None

    def _wait_flight(self, pid: int, guard_s: float) -> tuple[int | None, float | None, bool]:
        """Wait for flight process ``pid``'s end (ending it past ``guard_s``)."""
        pidfd = open_pidfd(pid)  # now: later checks of a reaped pid cannot reach another process
        deadline = time.monotonic() + guard_s
        done: dict[str, Any] | None = None
        hung = False
        try:
            done = self._end_answer(pid, guard_s)
            hung = done is None
            for sig, wait_s in END_STEPS:
                if done is not None:
                    break
                _signal_group(pidfd, pid, sig)
                done = self._end_answer(pid, wait_s)
        except (ZygoteError, ValueError, OSError):  # the launcher died or garbled mid-flight
            self.failures += 1
            self.close()
            left = 0.0 if hung else max(0.0, deadline - time.monotonic())
            return None, None, not _end_group(pidfd, pid, left) or hung
        except BaseException:
            self.failures += 1
            self.close()
            _end_group(pidfd, pid, 0.0)
            raise
        finally:
            _close(pidfd)
        if done is None:  # it never saw the flight end, even after SIGKILL
            self.failures += 1
            self.close()
            return None, None, hung
        self.failures = 0  # a working launcher again
        return int(done["exit"]), float(done["cpu_s"]), hung

    def _end_answer(self, pid: int, timeout_s: float) -> dict[str, Any] | None:
        a = self._answer(timeout_s)
        if a is not None and not (a.get("pid") == pid and isinstance(a.get("exit"), int)
                                  and isinstance(a.get("cpu_s"), int | float)):
            raise ValueError(f"not flight {pid}'s end: {a}")
        return a

    def close_idle(self) -> bool:
        """End the launcher unless a flight is flying from it; True if it was running and is
        ended (another campaign's flight on the same worker keeps its launcher)."""
        if not self.busy.acquire(blocking=False):
            return False
        try:
            was = self.alive()
            self.close()
            return was
        finally:
            self.busy.release()

    def close(self) -> None:
        """End the launcher (end of stdin, then SIGKILL). Idempotent."""
        p, self.proc = self.proc, None
        if p is None:
            return
        with contextlib.suppress(OSError):
            if p.stdin is not None:
                p.stdin.close()
        try:
            p.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        if p.stdout is not None:
            p.stdout.close()


def _close(fd: int | None) -> None:
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)


def _running(pidfd: int | None, pid: int) -> bool:
    """Whether flight process ``pid`` still runs (its pidfd when there is one: a pid reused
    after it was reaped is not it)."""
    if pidfd is not None:
        return not readable(pidfd)  # readable once it has exited
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (its parent died too, nobody reaped it yet) has ended
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True  # kill(pid, 0) found it


def _signal_group(pidfd: int | None, pid: int, sig: int) -> None:
    if _running(pidfd, pid):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pid, sig)


def _end_group(pidfd: int | None, pid: int, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for a flight process this process cannot reap (its launcher
    died), then end it as ``Zygote.fly`` does; True if it ended within ``timeout_s``."""
    def wait(t: float) -> None:
        if pidfd is not None:
            readable(pidfd, t)
            return
        end = time.monotonic() + t
        while _running(pidfd, pid) and time.monotonic() < end:
            time.sleep(0.05)

    wait(timeout_s)
    if not _running(pidfd, pid):
        return True
    for sig, wait_s in END_STEPS:
        _signal_group(pidfd, pid, sig)
        wait(wait_s)
        if not _running(pidfd, pid):
            break
    return False


if __name__ == "__main__":
    from qball_common.quick_exit import quick_exit

    quick_exit(main())
