"""The suite (``make test``): the CPU-bound tests on every core, then the wall-clock ones.

    python tools/run_tests.py [PYTEST ARGS...]

Most of the suite is CPU-bound (lockstep flights, unit tests) and does not care how long it
takes or what runs beside it: it runs first, spread over the machine's cores by pytest-xdist
(``-n CORES --dist loadgroup``: a module whose module-scoped flights are shared by its tests
is one ``xdist_group``, flown once on one worker; each worker picks its free ports in a lane of
its own, ``tests/conftest.py``). The tests marked ``realtime`` assert on wall-clock time (a stack
in real time, a stock client, a timeout, pacing) and spend most of their time waiting: they run
after, with the machine to themselves. (Run beside the CPU-bound tests, even with those at a
lower priority, they were starved now and then on a shared 2-core VM: four fresh-clone runs,
four different real-time failures.) The paced ones (a stack at 1-5x real time, a stock client,
the CLI against a fake vehicle) keep a core far from busy and run two at a time (``-n 2 --dist
loadfile``: a module and its module-scoped stack on one worker; ``QBALL_REALTIME_WORKERS=1``
runs them one at a time). Those marked ``alone`` load a core themselves (an unpaced lockstep
stack, a 10x flood, the fuzzers, a browser) or assert a window too tight to share the machine:
they run last, one at a time.

Arguments go to every session, except:

- ``-m EXPR`` narrows each session's own selection: ``(not realtime and not alone) and
  (EXPR)``, then ``(realtime and not alone) and (EXPR)``, then ``(alone) and (EXPR)``;
- ``-n N`` / ``--numprocesses`` and ``--dist`` set the first session's workers
  (``QBALL_TEST_WORKERS=N`` too; 1 or ``-p no:xdist``: no xdist); the shared real-time
  session has ``min(N, QBALL_REALTIME_WORKERS or 2)`` workers, the ``alone`` one never any;
- ``--basetemp DIR`` gives each session a directory of its own (``DIR/cpu``, ``DIR/realtime``,
  ``DIR/alone``; pytest empties its basetemp when a session starts; DIR relative to the
  caller's directory);
- test paths (``tests/unit/test_x.py[::name]``) replace ``tests``.

The exit status is the first of the sessions' that is neither 0 nor 5 ("no tests collected"),
else 0; 5 only when no session collected a test (a marker typo must not pass). The later
sessions are skipped after an interrupted run, a usage error, or a failure with ``-x`` /
``--maxfail``; an interrupted run never exits 0. Ctrl-C or SIGTERM is passed to the running
session as SIGINT (pytest then ends its tests' processes in their ``finally``), and the session
is killed only if it has not ended 60 s later. A bad worker count (``-n``, ``QBALL_TEST_WORKERS``,
``QBALL_REALTIME_WORKERS``) is refused in one line before any session starts.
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
ALONE = "alone"  # tests that load the machine or need it quiet: last, one at a time
REALTIME_WORKERS = 2  # paced real-time tests at once (each keeps a core far from busy)
WORKERS_ENV = "QBALL_TEST_WORKERS"
REALTIME_WORKERS_ENV = "QBALL_REALTIME_WORKERS"  # 1: the paced real-time tests one at a time too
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


@dataclass(frozen=True)
class Kind:
    """One session: its marker expression, its ``--basetemp`` part, the most workers it has."""

    name: str
    marks: str
    temp: str
    max_workers: int | None  # None: as many as the first session
    dist: str
    workers_env: str | None = None  # a variable that sets max_workers instead


SESSIONS = (
    Kind(f"not {MARK}", f"not {MARK} and not {ALONE}", "cpu", None, "loadgroup"),
    Kind(MARK, f"{MARK} and not {ALONE}", "realtime", REALTIME_WORKERS, "loadfile",
         REALTIME_WORKERS_ENV),
    Kind(ALONE, ALONE, "alone", 1, "no"),  # an `alone` test runs alone, realtime or not
)


def max_workers(kind: Kind) -> int | None:
    """The most workers of a session: its variable (``QBALL_REALTIME_WORKERS``), else its own."""
    raw = os.environ.get(kind.workers_env) if kind.workers_env is not None else None
    if raw is None or raw == "":
        return kind.max_workers
    if not raw.isdigit() or int(raw) < 1:
        raise SystemExit(f"run_tests: {kind.workers_env}={raw!r}: expected a whole number >= 1")
    return int(raw)


def session_workers(kind: Kind, n: int) -> int:
    cap = max_workers(kind)
    return n if cap is None else min(n, cap)


def command(args: Args, kind: Kind, n: int) -> list[str]:
    """The pytest command line of one session (``n``: the first session's workers)."""
    marks = kind.marks if args.marks is None else f"({kind.marks}) and ({args.marks})"
    cmd = [sys.executable, "-m", "pytest", "-q", *([] if args.paths else ["tests"]),
           "-m", marks]
    workers_here = session_workers(kind, n)
    if workers_here > 1:
        dist = args.dist if args.dist is not None and kind.max_workers is None else kind.dist
        cmd += ["-n", str(workers_here), "--dist", dist]
    if args.basetemp is not None:  # the caller's relative path; pytest makes only the last part
        base = Path(os.getcwd(), args.basetemp)
        base.mkdir(parents=True, exist_ok=True)
        cmd.append(f"--basetemp={base / kind.temp}")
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


def result(*codes: int) -> int:
    """The run's exit status from the exit statuses of the sessions that ran, in order."""
    for rc in codes:
        if rc not in (0, NO_TESTS):
            return rc
    return NO_TESTS if codes and all(rc == NO_TESTS for rc in codes) else 0


def _status(rc: int) -> str:
    return f"exit {rc} (none collected)" if rc == NO_TESTS else f"exit {rc}"


def summary(codes: list[int], times: list[float], rt_n: int) -> str:
    """One line: each session that ran, its exit status and wall time (5: it collected no test,
    which fails the run only when no session collected one)."""
    parts = [f"{kind.name}: {_status(rc)} in {t:.0f} s"
             for kind, rc, t in zip(SESSIONS, codes, times, strict=False)]
    if len(codes) == len(SESSIONS):  # the real-time tests as one, as before the split
        parts[1:] = [f"{MARK}: {_status(result(*codes[1:]))} in {times[1] + times[2]:.0f} s "
                     f"({rt_n} at a time: {_status(codes[1])} in {times[1]:.0f} s, "
                     f"{ALONE}: {_status(codes[2])} in {times[2]:.0f} s)"]
    return f"run_tests: {'; '.join(parts)}; whole suite {sum(times):.0f} s"


def _between(signum: int, _frame: FrameType | None) -> None:
    """Ctrl-C or SIGTERM while no session runs (between two): the next one is not started."""
    Session.interrupted = True


def main(argv: list[str] | None = None) -> int:
    before = {s: signal.signal(s, _between) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _main(argv)
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def _main(argv: list[str] | None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    n = workers(args)
    rt_n = session_workers(SESSIONS[1], n)
    print(f"run_tests: the tests marked neither '{MARK}' nor '{ALONE}' on {n} worker(s), then "
          f"the '{MARK}' ones {rt_n} at a time, then those marked '{ALONE}' one at a time",
          flush=True)
    codes: list[int] = []
    times: list[float] = []
    for i, kind in enumerate(SESSIONS):
        if i:
            last = codes[-1]
            if Session.interrupted or last in _STOP_AFTER_FIRST or (args.exitfirst and last == 1):
                print(f"\n{summary(codes, times, rt_n)}; the later sessions not run", flush=True)
                if Session.interrupted and result(*codes) in (0, NO_TESTS):
                    return INTERRUPTED  # never a pass with the later tests unrun
                return result(*codes)
        print(f"\n----- the '{kind.name}' session -----", flush=True)
        start = time.monotonic()
        codes.append(Session().run(command(args, kind, n)))
        times.append(time.monotonic() - start)
    print(f"\n{summary(codes, times, rt_n)}", flush=True)
    return result(*codes)


if __name__ == "__main__":
    sys.exit(main())
