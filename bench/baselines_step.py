"""Per-call cost of the baseline controllers, the attitude loop and the allocator.

Prints one table, side by side in one run, with ratios to the single PID. Not a test.
Run: .venv/bin/python bench/baselines_step.py
"""

from __future__ import annotations

import time

import numpy as np

from onboard.control.attitude import AttitudeController
from onboard.control.baselines_config import (
    default_gs_pid_configs,
    default_lqr_config,
    default_pid_config,
)
from onboard.control.lqr import LqrTracker
from onboard.control.mixer import allocate
from onboard.control.pid import GainScheduledPid, Pid
from onboard.control.types import AxisReference

N = 20000


def _time(fn, n: int = N) -> float:
    for _ in range(200):
        fn()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> None:
    ref = AxisReference(1.0)
    rng = np.random.default_rng(0)
    ys = rng.normal(0.5, 0.01, 1024)
    i = [0]

    def axis_call(ctl):
        def f():
            i[0] = (i[0] + 1) & 1023
            ctl.update(0.0, float(ys[i[0]]), ref)
        return f

    att = AttitudeController()
    att.reset(np.full(4, 3.43))
    e = np.radians([1.0, -1.0, 0.0])
    z = np.zeros(3)
    rows = [
        ("Pid.update (alt)", _time(axis_call(Pid("alt", default_pid_config("alt"))))),
        ("GainScheduledPid.update", _time(axis_call(
            GainScheduledPid("alt", default_gs_pid_configs("alt"))))),
        ("LqrTracker.update (alt)", _time(axis_call(
            LqrTracker("alt", 1.4, default_lqr_config("alt"))))),
        ("AttitudeController.update", _time(lambda: att.update(e, z, z, 13.734), N // 4)),
        ("allocate", _time(lambda: allocate(13.734, np.array([0.1, -0.1, 0.01])), N // 4)),
    ]
    base = rows[0][1]
    print(f"{'call':<28}{'us/call':>10}{'x Pid':>8}")
    for name, t in rows:
        print(f"{name:<28}{t * 1e6:>10.2f}{t / base:>8.2f}")


if __name__ == "__main__":
    main()
