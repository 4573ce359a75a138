"""Dask's own CPU: an idle LocalCluster as a campaign starts it, and with Dask's defaults.

    python bench/dask_idle.py [--workers 2] [--seconds 10] [--repeat 2]

The campaign's LocalCluster (``groundstation.campaign.engine.dask_client``: processes, one
thread each, ``LOCAL_CLUSTER_CONFIG``) and the same cluster with only the task profiler off (the
settings before the 13th session) are started in turn, ``--repeat`` times each, alternating so
machine load hits both alike. Each sits idle for ``--seconds``; the CPU (user + system) that
this process (scheduler, client, nannies) and each worker process take meanwhile is what a
campaign's flights lose to Dask's housekeeping on the same cores. Prints a Markdown table and
the ratio of the medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psutil  # noqa: E402

from groundstation.campaign import engine  # noqa: E402


def _cpu_s(p: psutil.Process) -> float:
    t = p.cpu_times()
    return float(t.user + t.system)


def idle_cpu(config: dict[str, Any], workers: int, seconds: float) -> tuple[float, float]:
    """(CPU s of this process, CPU s of the worker processes) over ``seconds`` of an idle
    LocalCluster started with ``config`` as the campaign's configuration."""
    with engine.dask_client(workers, None, config):
        time.sleep(2.0)  # start-up over
        me = psutil.Process()
        others = me.children(recursive=True)
        t0 = _cpu_s(me), [_cpu_s(p) for p in others]
        time.sleep(seconds)
        return _cpu_s(me) - t0[0], sum(_cpu_s(p) - c for p, c in zip(others, t0[1],
                                                                       strict=True))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    arms: dict[str, dict[str, Any]] = {
        "campaign (LOCAL_CLUSTER_CONFIG)": dict(engine.LOCAL_CLUSTER_CONFIG),
        "Dask's defaults, profiler off": {engine.PROFILE_KEY: False},
    }
    got: dict[str, list[tuple[float, float]]] = {k: [] for k in arms}
    for _ in range(a.repeat):
        for name, cfg in arms.items():
            got[name].append(idle_cpu(cfg, a.workers, a.seconds))
    print(f"idle LocalCluster of {a.workers} workers, {a.seconds:g} s each, load average "
          f"{os.getloadavg()[0]:.1f}: CPU s per {a.seconds:g} s\n")
    print("| settings | this process (scheduler, client, nannies) | workers | total |")
    print("|---|---|---|---|")
    med = {}
    for name, runs in got.items():
        totals = [m + w for m, w in runs]
        med[name] = statistics.median(totals)
        cells = [", ".join(f"{v:.2f}" for v in col)
                 for col in ([m for m, _ in runs], [w for _, w in runs], totals)]
        print(f"| {name} | {' | '.join(cells)} |")
    new, old = med.values()
    print(f"\nmedian total: {new:.2f} vs {old:.2f} CPU s: {new / old:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
