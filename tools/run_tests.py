"""The suite (``make test``): the CPU-bound tests on every core, then the wall-clock ones alone.

    python tools/run_tests.py [PYTEST ARGS...]

Most of the suite is CPU-bound (lockstep flights, unit tests) and does not care how long it
takes or what runs beside it: it runs first, spread over the machine's cores by pytest-xdist
(``-n CORES --dist worksteal``; each worker picks its free ports in a lane of its own,
``tests/conftest.py``). The tests marked ``realtime`` assert on wall-clock time (a stack in
real time, a stock client, a timeout, pacing) and spend most of their time waiting: they run
after, in one ordinary session with the machine to themselves, as on a quiet machine. (Run
beside the CPU-bound tests, even with those at a lower priority, they were starved now and
then on a shared 2-core VM: four fresh-clone runs, four different real-time failures.)

``QBALL_TEST_WORKERS=N`` sets the worker count (1: no xdist, one session as plain pytest).
The exit status is the first non-zero of the two sessions (5, "no tests collected", counts as
a failure: a marker typo must not pass). Extra arguments go to both (e.g. ``-x``, ``-k flood``,
or test paths, which then replace ``tests``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARK = "realtime"
WORKERS_ENV = "QBALL_TEST_WORKERS"


def workers() -> int:
    """The CPU-bound session's worker count: ``QBALL_TEST_WORKERS``, else the usable cores."""
    raw = os.environ.get(WORKERS_ENV)
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise SystemExit(f"run_tests: {WORKERS_ENV}={raw!r}: expected a whole number >= 1")
        return n
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, cores or 1)


def _pytest(marker: str, extra: list[str], n: int) -> list[str]:
    # a test path among the arguments (tests/unit/test_x.py[::name]) replaces the whole suite
    paths = any(not a.startswith("-") and (ROOT / a.split("::")[0]).exists() for a in extra)
    cmd = [sys.executable, "-m", "pytest", "-q", *([] if paths else ["tests"]), "-m", marker]
    if n > 1:
        cmd += ["-n", str(n), "--dist", "worksteal"]
    return [*cmd, *extra]


def main(argv: list[str] | None = None) -> int:
    extra = sys.argv[1:] if argv is None else argv
    n = workers()
    t0 = time.monotonic()
    print(f"run_tests: the tests not marked '{MARK}' on {n} worker(s), then the '{MARK}' ones "
          "alone", flush=True)
    rest_rc = subprocess.call(_pytest(f"not {MARK}", extra, n), cwd=ROOT,
                              stdin=subprocess.DEVNULL)
    rest_s = time.monotonic() - t0
    print(f"\n----- the '{MARK}' session -----", flush=True)
    rt_rc = subprocess.call(_pytest(MARK, extra, 1), cwd=ROOT, stdin=subprocess.DEVNULL)
    rt_s = time.monotonic() - t0 - rest_s
    print(f"\nrun_tests: not {MARK}: exit {rest_rc} in {rest_s:.0f} s; {MARK}: exit {rt_rc} "
          f"in {rt_s:.0f} s; whole suite {rest_s + rt_s:.0f} s", flush=True)
    return rest_rc or rt_rc


if __name__ == "__main__":
    sys.exit(main())
