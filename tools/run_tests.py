"""The suite as two pytest sessions at once (``make test-split``): wall-clock tests and the rest.

    python tools/run_tests.py [PYTEST ARGS...]

Most of the suite is CPU-bound (lockstep flights, unit tests) and does not care how long it
takes; the tests marked ``realtime`` assert on wall-clock time (a stack in real time, a stock
client, a timeout, pacing) and spend most of their time waiting. Run one after the other, the
waiting adds up (about a third of the suite's wall time); run side by side, the CPU-bound
session fills the cores the real-time one leaves idle. The CPU-bound session runs at a lower
priority (``nice`` +10), so a real-time test's processes get a core when they wake up, as on a
quiet machine.

The CPU-bound session streams its output here; the real-time one writes to a log printed when
both have ended. Each gets its own ``--basetemp``. The exit status is the first non-zero of
the two (5, "no tests collected", counts as a failure: a marker typo must not pass). Extra
arguments go to both sessions (e.g. ``-x``, ``-k flood``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NICE = 10  # the CPU-bound session's niceness: the real-time tests' processes come first
MARK = "realtime"


def _pytest(marker: str, basetemp: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "pytest", "-q", "tests", "-m", marker,
            f"--basetemp={basetemp}", *extra]


def main(argv: list[str] | None = None) -> int:
    extra = sys.argv[1:] if argv is None else argv
    with tempfile.TemporaryDirectory(prefix="qball-tests-") as tmp:
        base = Path(tmp)
        rt_log = base / "realtime.log"
        t0 = time.monotonic()
        rest: subprocess.Popen[bytes] | None = None
        with open(rt_log, "wb") as log:
            rt = subprocess.Popen(_pytest(MARK, base / "rt", extra), cwd=ROOT,
                                  stdout=log, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL)
            try:
                print(f"run_tests: the '{MARK}' tests in a session of their own (pid {rt.pid}), "
                      f"the rest here at nice +{NICE}", flush=True)
                rest = subprocess.Popen(_pytest(f"not {MARK}", base / "rest", extra), cwd=ROOT,
                                        stdin=subprocess.DEVNULL,
                                        preexec_fn=lambda: os.nice(NICE))
                rest_rc = rest.wait()
                rest_s = time.monotonic() - t0
                rt_rc = rt.wait()
                rt_s = time.monotonic() - t0
            finally:  # Ctrl-C or an error here: neither session is left running
                for p in (rt, rest):
                    if p is not None and p.poll() is None:
                        p.kill()
                        p.wait()
        print(f"\n----- the '{MARK}' session (ended at {rt_s:.0f} s) -----", flush=True)
        sys.stdout.write(rt_log.read_text(errors="replace"))
        print(f"\nrun_tests: not {MARK}: exit {rest_rc} at {rest_s:.0f} s; {MARK}: exit {rt_rc} "
              f"at {rt_s:.0f} s; whole suite {max(rest_s, rt_s):.0f} s", flush=True)
    return rest_rc or rt_rc


if __name__ == "__main__":
    sys.exit(main())
