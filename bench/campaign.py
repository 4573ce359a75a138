"""Campaign throughput: runs per minute with 1 and with 2 Dask workers, side by side.

    python bench/campaign.py [--scenario square] [--runs 8] [--repeat 1] [--placement shares]
                             [--launch both]

The same runs (``--scenario`` with mpc and pid, ``--runs / 2`` seeds, the plant's mass
dispersed as in ``smoke.toml``) fly as a campaign on a LocalCluster of 1 worker and of 2
workers, alternating when ``--repeat`` > 1 so machine load hits both alike. Runs per minute
count from the first submission to the last result (the cluster's start-up is shown apart);
the ratio 2 workers / 1 worker is the speed-up (target >= 1.7x on a 2-core machine). Each
run's ``cpu_s`` (its ground, emulator and autopilot, start-up included) gives the bound the
CPU puts on that ratio: cores x (1 worker's wall per run) / (2 workers' CPU per run), and where a
run of 2 workers spends its core beyond 1 worker's wall per run (the CPU one worker runs beside
its chain, the time of a run outside its processes' CPU, the time between runs).
``--launch both`` (the default) flies each worker count twice, side by side: with every
process spawned (``QBALL_CAMPAIGN_FORK=0``: a new interpreter that imports everything) and
forked from each worker's launcher (the campaign's default,
:mod:`groundstation.campaign.zygote`), and gives the ratio fork / spawn per worker count.
``--placement kernel`` leaves the flights' processes to the operating system instead of giving
each flight its own core (the campaign's default, ``shares``). At the end, one flight of the
scenario through the whole stack (as a campaign run flies it, no MCAP) and the same flight in
one process (``bench/inprocess.py``) give the stack's speed as a share of the in-process one
(``--no-stack-speed`` skips them).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.campaign.engine import read_results, run_campaign  # noqa: E402
from groundstation.campaign.spec import parse_spec  # noqa: E402
from groundstation.campaign.worker import FORK_ENV  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stack_speed import ROOT, _run_inprocess, _run_tree  # noqa: E402

TARGET = 1.7


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="square")
    ap.add_argument("--runs", type=int, default=8, help="flights per campaign (even)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--placement", choices=("shares", "kernel"), default="shares")
    ap.add_argument("--launch", choices=("fork", "spawn", "both"), default="both",
                    help="processes forked from each worker's launcher (a campaign's default), "
                         "spawned (QBALL_CAMPAIGN_FORK=0), or both side by side")
    ap.add_argument("--no-stack-speed", action="store_true",
                    help="skip the stack's speed beside the in-process flight")
    args = ap.parse_args()
    seeds = max(1, args.runs // 2)
    spec = parse_spec({"name": "bench", "scenarios": [args.scenario],
                       "controllers": ["mpc", "pid"], "seeds": seeds,
                       "dispersions": {"SIM_MASS_KG": {"scale_sd": 0.03}}},
                      "bench/campaign.py", Path.cwd())
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"campaign throughput: {args.scenario} x (mpc, pid) x {seeds} seeds = "
          f"{2 * seeds} flights per campaign, {cores} cores, placement {args.placement}, "
          f"load average {os.getloadavg()[0]:.1f}")
    launches = ("spawn", "fork") if args.launch == "both" else (args.launch,)
    table: dict[str, dict[int, list[dict[str, float]]]] = {la: {1: [], 2: []} for la in launches}
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        for rep in range(args.repeat):
            for launch, workers in ((la, w) for la in launches for w in (1, 2)):
                os.environ[FORK_ENV] = "1" if launch == "fork" else "0"  # the workers inherit it
                out = Path(tmp) / f"{launch}-w{workers}-{rep}"
                o = run_campaign(spec, out, workers=workers, placement=args.placement,
                                 say=lambda s: None)
                recs = read_results(out / "results.jsonl")
                ok = sum(r["status"] == "ok" for r in recs)
                want = "forked" if launch == "fork" else "spawned"
                for r in recs:
                    if r["status"] != "ok":  # say why: under load a flight can fail
                        print(f"  {launch}, {workers} worker(s): {r['status']} "
                              f"{r['controller']} seed {r['seed']}: {r['reason'][:300]}")
                    elif set((r.get("launch") or {}).values()) != {want}:
                        print(f"  {launch}: a run started as {r.get('launch')}")
                table[launch][workers].append({
                    "flights": o.flown, "ok": ok, "wall": o.wall_time_s,
                    "startup": o.wall_time_s - o.flight_wall_s, "flight_wall": o.flight_wall_s,
                    "rpm": 60.0 * o.flown / o.flight_wall_s,
                    "run_s": statistics.mean(r["wall_time_s"] for r in recs),
                    # None where the worker could not count it (a failed run's record)
                    "cpu_s": statistics.mean([r["cpu_s"] for r in recs
                                              if r.get("cpu_s") is not None] or [math.nan]),
                })
    print()
    print("| launch | workers | flights | ok | campaign wall s | cluster start-up s "
          "| flying wall s | runs/min | mean run wall s | mean run CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for launch, rows in table.items():
        for workers, rs in rows.items():
            for r in rs:
                print(f"| {launch} | {workers} | {r['flights']:.0f} | {r['ok']:.0f} | "
                      f"{r['wall']:.1f} | {r['startup']:.1f} | {r['flight_wall']:.1f} | "
                      f"{r['rpm']:.1f} | {r['run_s']:.2f} | {r['cpu_s']:.2f} |")
    if len(launches) == 2:
        print()
        for workers in (1, 2):
            f, sp = (statistics.median(r["rpm"] for r in table[la][workers])
                     for la in ("fork", "spawn"))
            print(f"{workers} worker(s): fork {f:.1f} runs/min, spawn {sp:.1f}: {f / sp:.2f}x")
    for launch, rows in table.items():
        print()
        print(f"{launch}:")
        _ratio(rows, cores or 1)
    if not args.no_stack_speed:
        # one flight of the scenario as a campaign run flies it (no MCAP), then the same flight
        # in one process (bench/inprocess.py): what the sockets and processes cost, this run
        stack = _run_tree(ROOT, args.scenario, no_record=True)
        inproc = _run_inprocess(args.scenario)
        print(f"whole stack, flight alone: {stack['flight_x']:.1f}x real time; in process "
              f"(physics + autopilot, no sockets): {inproc['x_realtime']:.1f}x; the stack flies "
              f"at {stack['flight_x'] / inproc['x_realtime']:.2f} of the in-process speed "
              "(bench/stack_speed.py: several runs and the per-frame budget)")
    return 0


def _ratio(rows: dict[int, list[dict[str, float]]], n_cores: int) -> None:
    """One launch's 2 / 1 workers ratio, the bound its CPU puts on it, where a run's core goes."""
    rpm1 = statistics.median(r["rpm"] for r in rows[1])
    rpm2 = statistics.median(r["rpm"] for r in rows[2])
    ratio = rpm2 / rpm1
    print()
    print(f"runs/min: 1 worker {rpm1:.1f}, 2 workers {rpm2:.1f}: {ratio:.2f}x "
          f"(target >= {TARGET}x: {'PASS' if ratio >= TARGET else 'FAIL'})")
    # what the CPU allows: n workers fly at most cores / (CPU per run) runs a second, whatever
    # their number; one worker flies a run per its wall time (its CPU per run is higher: the
    # chain and its ground hand off across cores)
    for workers in (1, 2):
        cpu = statistics.median(r["cpu_s"] for r in rows[workers])
        print(f"{workers} worker(s): {cpu:.2f} CPU s per run, so at most "
              f"{60.0 * n_cores / cpu:.1f} runs/min on {n_cores} cores")
    cpu2 = statistics.median(r["cpu_s"] for r in rows[2])
    wall1 = statistics.median(r["run_s"] for r in rows[1])
    print(f"CPU bound on the ratio: {n_cores} cores x {wall1:.2f} s (1 worker's wall per run) / "
          f"{cpu2:.2f} CPU s (2 workers' per run) = {n_cores * wall1 / cpu2:.2f}x")
    # where the ratio goes: a run of 2 workers takes its core for 1 worker's wall per run, plus
    # the CPU one worker spends beside its chain on the other core (the ground, the second
    # child's imports), plus the time of the run its processes' CPU does not cover (a flight
    # process alone on a core idles ~0.01 s: this is mostly the Dask worker's and scheduler's
    # own CPU on the same cores, and the task's file work), plus the time between two runs
    wall2 = statistics.median(r["run_s"] for r in rows[2])
    slot2 = statistics.median(2 * r["flight_wall"] / r["flights"] for r in rows[2])
    print(f"2 workers: a run holds its core {slot2:.2f} s = {wall1:.2f} s (1 worker's wall per "
          f"run) + {cpu2 - wall1:.2f} CPU s (what 1 worker runs beside its chain) + "
          f"{wall2 - cpu2:.2f} s of the run outside its processes' CPU (Dask's own work "
          f"beside it, the task's files) + {slot2 - wall2:.2f} s between runs")


if __name__ == "__main__":
    sys.exit(main())
