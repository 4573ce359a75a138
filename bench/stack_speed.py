"""Benchmark of the whole lockstep stack: ``gcs scenario run square`` as x real time.

``speed_x_realtime`` is the runner's (vehicle time over the wall time from starting the
children to the end of the flight); the table also splits off the start-up + configuration
(children's imports, first heartbeat, parameters, mission) and gives the flight alone.

Three processes on the machine's cores: sim-vehicle, onboard and the ground (this script's
worker: GroundClient + MCAP recorder). Each run reports the scenario's speed_x_realtime, its
wall time and the CPU seconds each process used (read from ``/proc`` just before the
children are ended), so the serial chain sim -> onboard -> ground can be compared.

``--baseline REF`` also runs the stack from ``git archive REF`` (a temporary copy, put first
on PYTHONPATH; the repository is not touched) and prints both side by side with ratios; runs
alternate between the two trees so machine load hits both alike.

``--baseline-dir DIR`` compares with a tree already on disk instead (e.g. ``git archive HEAD``
with this work's commits reverted: ``git show C1 C2 | patch -R -p1``).

``--profile DIR`` runs the two children under cProfile timed by CPU (``DIR/sim-vehicle.prof``,
``DIR/onboard.prof``) and the worker too (``DIR/ground.prof``), for one run of this tree.

Run: ``.venv/bin/python bench/stack_speed.py [--runs 3] [--baseline HEAD~3] [--scenario square]``
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """utime + stime of a live process, s (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TICKS


def worker(scenario: str, profile_dir: str | None) -> dict[str, Any]:
    """Fly one scenario in this process (whichever tree is first on sys.path)."""
    import groundstation.scenario as gs

    cpu: dict[str, float] = {}
    orig_start, orig_close = gs._Children.start, gs._Children.close

    def start(self: Any, name: str, argv: list[str]) -> None:
        if profile_dir is not None:  # argv = [python, "-m", module, ...]
            argv = [argv[0], str(Path(__file__).resolve()), "--child-profile",
                    str(Path(profile_dir) / f"{name}.prof"), *argv[2:]]
        orig_start(self, name, argv)

    def close(self: Any) -> None:
        for name, p in self.procs.items():
            cpu[name] = _cpu_s(p.pid)
        orig_close(self)

    gs._Children.start = start  # type: ignore[method-assign]
    gs._Children.close = close  # type: ignore[method-assign]
    out_dir = Path(tempfile.mkdtemp(prefix="stack-speed-"))
    prof = None
    if profile_dir is not None:
        import cProfile

        prof = cProfile.Profile(time.process_time)
        prof.enable()
    marks: dict[str, float] = {}

    def progress(line: str) -> None:  # the runner's progress lines, timed here
        for key in ("started", "configured"):
            if key in line and key not in marks:
                marks[key] = time.monotonic()

    c0 = time.process_time()
    res = gs.run_scenario(scenario, gs.RunOptions(out_dir=out_dir, report=False,
                                                  progress=progress))
    cpu["ground"] = time.process_time() - c0
    if prof is not None:
        prof.disable()
        prof.dump_stats(str(Path(profile_dir) / "ground.prof"))  # type: ignore[arg-type]
    startup_s = marks.get("configured", math.nan) - marks.get("started", math.nan)
    flight_s = res["wall_time_s"] - startup_s
    return {"speed_x": res["speed_x_realtime"], "wall_s": res["wall_time_s"],
            "startup_s": startup_s, "flight_x": res["sim_time_s"] / flight_s,
            "sim_s": res["sim_time_s"], "rms_m": res["rms_tracking_error_m"],
            "messages": res.get("messages_recorded"), "cpu": cpu}


def child_profile(out: str, module: str, args: list[str]) -> None:
    """Run ``python -m module args`` under cProfile timed by CPU (waits do not count)."""
    import cProfile
    import runpy

    sys.argv = [module, *args]
    prof = cProfile.Profile(time.process_time)
    prof.enable()
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit:
        pass
    finally:
        prof.disable()
        prof.dump_stats(out)


def _export(ref: str) -> Path:
    """The tree of ``ref`` in a temporary directory (git archive; the repo is untouched)."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", ref],
                          check=True, capture_output=True).stdout
    dest = Path(tempfile.mkdtemp(prefix="stack-speed-base-"))
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(dest, filter="data")
    return dest


def _run_tree(tree: Path, scenario: str, profile_dir: str | None = None) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    argv = [sys.executable, str(Path(__file__).resolve()), "--worker", "--scenario", scenario]
    if profile_dir is not None:
        argv += ["--profile", profile_dir]
    out = subprocess.run(argv, cwd=str(tree), env=env, capture_output=True, text=True,
                         timeout=300)
    if out.returncode != 0:
        raise RuntimeError(f"worker in {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _median(runs: list[dict[str, Any]], key: str, sub: str | None = None) -> float:
    vals = [r[key][sub] if sub else r[key] for r in runs]
    return float(statistics.median(vals))


def main() -> None:
    if len(sys.argv) > 3 and sys.argv[1] == "--child-profile":
        child_profile(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="square")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=None, metavar="REF", help="git ref to compare with")
    ap.add_argument("--baseline-dir", default=None, metavar="DIR",
                    help="a tree to compare with (e.g. HEAD with some commits reverted)")
    ap.add_argument("--profile", default=None, metavar="DIR")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.scenario, args.profile)))
        return
    if args.profile is not None:
        Path(args.profile).mkdir(parents=True, exist_ok=True)
        r = _run_tree(ROOT, args.scenario, str(Path(args.profile).resolve()))
        print(f"profiled run: {r['speed_x']:.1f}x real time; profiles in {args.profile}")
        return
    trees = {"this tree": ROOT}
    if args.baseline is not None:
        trees = {f"baseline {args.baseline}": _export(args.baseline), **trees}
    elif args.baseline_dir is not None:
        trees = {"baseline dir": Path(args.baseline_dir).resolve(), **trees}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in trees}
    for _ in range(args.runs):
        for name, tree in trees.items():
            runs[name].append(_run_tree(tree, args.scenario))
    names = list(trees)
    rows = [("speed_x_realtime (median)", "speed_x", None, "{:.2f}"),
            ("wall time, s", "wall_s", None, "{:.2f}"),
            ("  of which start-up + configuration, s", "startup_s", None, "{:.2f}"),
            ("flight alone, x real time", "flight_x", None, "{:.2f}"),
            ("vehicle time flown, s", "sim_s", None, "{:.1f}"),
            ("rms tracking error, m", "rms_m", None, "{:.4f}"),
            ("messages recorded", "messages", None, "{:.0f}"),
            ("CPU s: sim-vehicle", "cpu", "sim-vehicle", "{:.2f}"),
            ("CPU s: onboard", "cpu", "onboard", "{:.2f}"),
            ("CPU s: ground (client+recorder)", "cpu", "ground", "{:.2f}")]
    head = f"{'measurement (' + args.scenario + f', {args.runs} runs)':40s}"
    head += "".join(f"{n:>22s}" for n in names)
    if len(names) == 2:
        head += f"{'ratio new/base':>16s}"
    print(head)
    for label, key, sub, fmt in rows:
        vals = [_median(runs[n], key, sub) for n in names]
        line = f"{label:40s}" + "".join(f"{fmt.format(v):>22s}" for v in vals)
        if len(names) == 2 and vals[0]:
            line += f"{vals[1] / vals[0]:16.2f}"
        print(line)
    per_run = ", ".join(f"{n}: " + " ".join(f"{r['speed_x']:.1f}" for r in runs[n]) for n in names)
    print(f"speed_x_realtime per run -> {per_run}")
    best = _median(runs["this tree"], "speed_x")
    print(f"target >= 20x real time: {'PASS' if best >= 20 else 'FAIL'} ({best:.1f}x)")


if __name__ == "__main__":
    main()
