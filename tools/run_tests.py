"""The suite (``make test``): the CPU-bound tests on every core, then the wall-clock ones alone.

    python tools/run_tests.py [PYTEST ARGS...]

Most of the suite is CPU-bound (lockstep flights, unit tests) and does not care how long it
takes or what runs beside it: it runs first, spread over the machine's cores by pytest-xdist
(``-n CORES --dist loadgroup``: a module whose module-scoped flights are shared by its tests
is one ``xdist_group``, flown once on one worker; each worker picks its free ports in a lane of
its own, ``tests/conftest.py``). The tests marked ``realtime`` assert on wall-clock time (a stack in
real time, a stock client, a timeout, pacing) and spend most of their time waiting: they run
after, in one plain session with the machine to themselves, as on a quiet machine. (Run beside
the CPU-bound tests, even with those at a lower priority, they were starved now and then on a
shared 2-core VM: four fresh-clone runs, four different real-time failures.)

Arguments go to both sessions, except:

- ``-m EXPR`` narrows each session's own selection: ``(not realtime) and (EXPR)``, then
  ``realtime and (EXPR)``;
- ``-n N`` / ``--numprocesses`` and ``--dist`` set the first session's workers
  (``QBALL_TEST_WORKERS=N`` too; 1 or ``-p no:xdist``: no xdist); the real-time session never
  has workers;
- ``--basetemp DIR`` gives each session a directory of its own (``DIR/cpu``, ``DIR/realtime``;
  pytest empties its basetemp when a session starts; DIR relative to the caller's directory);
- test paths (``tests/unit/test_x.py[::name]``) replace ``tests``.

The exit status is the first session's unless it is 0 or 5 ("no tests collected"), then the
second's; 5 only when neither session collected a test (a marker typo must not pass). The
real-time session is skipped after an interrupted run, a usage error, or a failure with ``-x``
/ ``--maxfail``; an interrupted run never exits 0. Ctrl-C or SIGTERM is passed to the running
session as SIGINT (pytest then ends its tests' processes in their ``finally``), and the session
is killed only if it has not ended 60 s later.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

ROOT = Path(__file__).resolve().parents[1]
MARK = "realtime"
WORKERS_ENV = "QBALL_TEST_WORKERS"
GRACE_S = 60.0  # an interrupted session's time to end its tests' processes
NO_TESTS = 5  # pytest's exit status when nothing was collected
INTERRUPTED = 2  # pytest's exit status of an interrupted session
_STOP_AFTER_FIRST = {2, 3, 4}  # interrupted, internal error, usage error
_VALUED = {"-m": "marks", "-n": "workers", "--numprocesses": "workers", "--dist": "dist",
           "--basetemp": "basetemp"}


@dataclass
class Args:
    """The arguments of a run, split into the ones this script handles and the rest."""

    rest: list[str] = field(default_factory=list)
    marks: str | None = None
    workers: str | None = None
    dist: str | None = None
    basetemp: str | None = None
    paths: bool = False
    exitfirst: bool = False
    no_xdist: bool = False


def parse(argv: list[str]) -> Args:
    """Pick ``-m``, ``-n``/``--numprocesses``, ``--dist`` and ``--basetemp`` out of ``argv``
    (as ``-m X``, ``-mX`` or ``--opt=X``); note test paths and ``-x``/``--maxfail``."""
    out = Args()
    it = iter(argv)
    for a in it:
        name, value = a, None
        if a.startswith("--") and "=" in a:
            name, value = a.split("=", 1)
        elif a[:2] in ("-m", "-n") and len(a) > 2:
            name, value = a[:2], a[2:].removeprefix("=")
        if name in _VALUED:
            if value is None:
                value = next(it, None)
                if value is None:
                    raise SystemExit(f"run_tests: {name} needs a value")
            setattr(out, _VALUED[name], value or None)  # -m "": no filter, as in pytest
            continue
        if a in ("no:xdist", "-pno:xdist"):
            out.no_xdist = True
        if a in ("-x", "--exitfirst") or a.startswith("--maxfail"):
            out.exitfirst = True
        if not a.startswith("-") and (ROOT / a.split("::")[0]).exists():
            out.paths = True
        out.rest.append(a)
    return out


def workers(args: Args) -> int:
    """The first session's worker count: ``-n``, else ``QBALL_TEST_WORKERS``, else the cores
    (1 with ``-p no:xdist``)."""
    if args.no_xdist:
        return 1
    raw = args.workers if args.workers is not None else os.environ.get(WORKERS_ENV)
    if raw and raw != "auto":  # "auto" (xdist's word), like nothing: the cores
        n = int(raw) if raw.lstrip("-").isdigit() else 0
        if n < 1:
            what = "-n" if args.workers is not None else WORKERS_ENV
            raise SystemExit(f"run_tests: {what}={raw!r}: expected a whole number >= 1")
        return n
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, cores or 1)


def command(args: Args, realtime: bool, n: int) -> list[str]:
    """The pytest command line of one session."""
    marks = MARK if realtime else f"not {MARK}"
    if args.marks is not None:
        marks = f"({marks}) and ({args.marks})"
    cmd = [sys.executable, "-m", "pytest", "-q", *([] if args.paths else ["tests"]),
           "-m", marks]
    if not realtime and n > 1:
        cmd += ["-n", str(n), "--dist", args.dist or "loadgroup"]
    if args.basetemp is not None:  # the caller's relative path; pytest makes only the last part
        base = Path(os.getcwd(), args.basetemp)
        base.mkdir(parents=True, exist_ok=True)
        cmd.append(f"--basetemp={base / ('realtime' if realtime else 'cpu')}")
    return [*cmd, *args.rest]


class Session:
    """One pytest session in a process group of its own; SIGINT/SIGTERM here become a SIGINT
    there, and the group is killed only if it outlives :data:`GRACE_S` after that."""

    interrupted = False

    def __init__(self) -> None:
        self.proc: subprocess.Popen[bytes] | None = None

    def _forward(self, signum: int, _frame: FrameType | None) -> None:
        Session.interrupted = True
        self._signal(signal.SIGINT)

    def _signal(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:  # it ended meanwhile
                pass

    def run(self, cmd: list[str]) -> int:
        before = {s: signal.signal(s, self._forward) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL,
                                         start_new_session=True)
            if Session.interrupted:  # a signal came while it was starting
                self._signal(signal.SIGINT)
            deadline: float | None = None
            while True:
                try:
                    return self.proc.wait(0.5)
                except subprocess.TimeoutExpired:
                    if not Session.interrupted:
                        continue
                    if deadline is None:
                        deadline = time.monotonic() + GRACE_S
                    elif time.monotonic() >= deadline:  # interrupted and still running
                        self._signal(signal.SIGKILL)
                        return self.proc.wait()
        finally:
            if self.proc is not None and self.proc.poll() is None:  # an error here: no orphan
                self._signal(signal.SIGKILL)
                self.proc.wait()
            for s, h in before.items():
                signal.signal(s, h)


def result(first: int, second: int | None) -> int:
    """The run's exit status from its sessions' (``second`` None: not run)."""
    if second is None or first not in (0, NO_TESTS):
        return first
    if first == NO_TESTS and second == NO_TESTS:
        return NO_TESTS
    return second if second != NO_TESTS else 0


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    n = workers(args)
    t0 = time.monotonic()
    print(f"run_tests: the tests not marked '{MARK}' on {n} worker(s), then the '{MARK}' ones "
          "alone", flush=True)
    rest_rc = Session().run(command(args, False, n))
    rest_s = time.monotonic() - t0
    rt_rc: int | None = None
    if Session.interrupted or rest_rc in _STOP_AFTER_FIRST or (args.exitfirst and rest_rc == 1):
        print(f"\nrun_tests: not {MARK}: exit {rest_rc} in {rest_s:.0f} s; the '{MARK}' "
              "session not run", flush=True)
        if Session.interrupted and rest_rc in (0, NO_TESTS):
            return INTERRUPTED  # never a pass with the real-time tests unrun
        return result(rest_rc, None)
    print(f"\n----- the '{MARK}' session -----", flush=True)
    rt_rc = Session().run(command(args, True, 1))
    rt_s = time.monotonic() - t0 - rest_s
    print(f"\nrun_tests: not {MARK}: exit {rest_rc} in {rest_s:.0f} s; {MARK}: exit {rt_rc} "
          f"in {rt_s:.0f} s; whole suite {rest_s + rt_s:.0f} s", flush=True)
    return result(rest_rc, rt_rc)


if __name__ == "__main__":
    sys.exit(main())
