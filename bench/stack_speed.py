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

``--budget DIR`` times the stages of each process (:data:`BUDGET_STAGES`: the functions of the
per-frame path, wrapped in the child or the worker) and prints the per-frame CPU budget: us per
10 ms vehicle frame, per process and stage, the median call times the calls per frame (what a
stage costs without the machine's preemptions; the mean beside it keeps them), and what the
top-level stages leave of the process's CPU in flight (``/proc``, from the first physics step /
the first ticked frame after the hold to the end of the flight): the poll, the wake-ups, the
loop itself and the stages' tails. The wrappers cost about a microsecond a call, so the speeds
of a ``--budget`` run are lower; with ``--baseline`` both trees run the same wrappers.
``--no-pin`` lets the kernel place the processes (the runner's ``--no-pin-cpus``).
``--no-record`` flies as a campaign run without ``--keep-logs`` does (no MCAP, the metrics from
the rows kept in memory; ``gcs scenario run --no-record``).

Each run also flies the scenario in one process (``bench/inprocess.py``: the same physics and
autopilot, no sockets, checked against the scenario's ``[expect]``) after the stack's flights,
and the table ends with the stack's flight-alone speed as a share of it (``--no-inprocess``
skips it).

Run: ``.venv/bin/python bench/stack_speed.py [--runs 3] [--baseline HEAD~3] [--scenario square]
[--budget DIR]``
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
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


def worker(scenario: str, profile_dir: str | None,
           budget_dir: str | None = None, pin: bool = True, record: bool = True) -> dict[str, Any]:
    """Fly one scenario in this process (whichever tree is first on sys.path)."""
    import groundstation.scenario as gs

    ground_times = install_budget("ground") if budget_dir is not None else None

    cpu: dict[str, float] = {}
    orig_start, orig_close = gs._Children.start, gs._Children.close

    def start(self: Any, name: str, argv: list[str], *rest: Any, **kw: Any) -> None:
        if profile_dir is not None:  # argv = [python, "-m", module, ...]
            argv = [argv[0], str(Path(__file__).resolve()), "--child-profile",
                    str(Path(profile_dir) / f"{name}.prof"), *argv[2:]]
        elif budget_dir is not None:
            argv = [argv[0], str(Path(__file__).resolve()), "--child-budget",
                    str(Path(budget_dir) / f"{name}.json"), name, *argv[2:]]
        orig_start(self, name, argv, *rest, **kw)  # (close_fds: a tree that forks)

    def close(self: Any) -> None:
        if budget_dir is not None:
            _FLIGHT_END.append(time.process_time())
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
                if key == "configured" and budget_dir is not None:
                    _FLIGHT_CPU0.append(time.process_time())

    c0 = time.process_time()
    opts = gs.RunOptions(out_dir=out_dir, report=False, progress=progress, pin_cpus=pin)
    if not record and "record" in {f.name for f in dataclasses.fields(opts)}:
        opts = dataclasses.replace(opts, record=False)  # a tree without the option records
    res = gs.run_scenario(scenario, opts)
    cpu["ground"] = time.process_time() - c0
    if ground_times is not None:
        _budget_dump(str(Path(budget_dir) / "ground.json"), ground_times, c0)  # type: ignore[arg-type]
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


# ---- per-stage CPU budget (--budget) ------------------------------------------------------
# Each stage is a function wrapped in the child (or the worker) with a perf_counter_ns pair;
# on the chain's core a stage that does not block runs on the CPU for its wall time, so the
# median per call is its CPU cost with the machine's preemptions left out (the mean keeps
# them). What is not in a stage (poll, the wake-ups, the loop itself) is the process's CPU
# (/proc) minus the stages' sums.
BUDGET_STAGES: dict[str, list[tuple[str, str, str, bool]]] = {
    # process -> (module, attr, label, top level: the top-level stages do not overlap, and
    # what they leave of the process's CPU is the loop itself: poll, wake-ups, bookkeeping)
    "sim-vehicle": [
        ("sim_vehicle.hil", "HilServer._read", "recvfrom + actuator decode", True),
        ("sim_vehicle.hil", "HilServer._actuator", "actuator sanitize", True),
        ("sim_vehicle.simulator", "Simulator.step", "physics step (motors, RK4, sensors)", True),
        ("sim_vehicle.hil", "frame_fields", "  frame fields", False),
        ("qball_common.mavraw", "FastEncoder.encode", "  MAVLink encode (per message)", False),
        ("qball_common.link", "UdpLink.send_bytes", "  sendto", False),
        ("sim_vehicle.hil", "HilServer.send_frame", "frame out (fields, encode, sendto)", True),
    ],
    "onboard": [
        ("onboard.process", "OnboardProcess._drain_sim", "recvfrom + sensor decode", True),
        ("onboard.estimator", "Estimator.predict", "  estimator predict", False),
        ("onboard.estimator", "Estimator.correct_mocap", "  estimator mocap correction", False),
        ("onboard.health", "ActuatorHealth.update", "  health (mass + fault estimators)", False),
        ("onboard.control_stack", "ControlStack.outer_step", "  outer loops (MPC + QP)", False),
        ("onboard.control_stack", "ControlStack.inner", "  attitude loop + mixer", False),
        ("onboard.core", "Autopilot.tick_control", "tick_control (all of it)", True),
        ("onboard.core", "TickOutputs.actuator_message", "actuator message build", True),
        ("qball_common.link", "UdpLink.send_bytes", "actuator encode + sendto", True),
        ("onboard.process", "OnboardProcess._forward_raw", "forward truth frames", True),
        ("onboard.process", "OnboardProcess._drain_ground", "ground datagrams in", True),
        ("onboard.core", "Autopilot.tick_finish", "  telemetry build (tick_finish)", False),
        ("qball_common.mavraw", "FastEncoder.encode_msg", "  MAVLink encode (per message)",
         False),
        ("onboard.process", "OnboardProcess._emit", "telemetry build + encode", True),
        ("onboard.routing", "GroundLink.flush", "sendto (ground)", True),
    ],
    "ground": [
        ("groundstation.client", "GroundClient.poll", "recvfrom + decode", True),
        ("groundstation.status", "TelemetryState.update", "  telemetry state", False),
        ("groundstation.recorder", "McapRecorder.record", "  recorder enqueue", False),
        ("groundstation.client", "GroundClient.dispatch", "dispatch (state, listeners)", True),
        ("groundstation.recorder", "McapRecorder._write", "recorder write (JSON + MCAP)", True),
        ("groundstation.launch", "Children.dead", "children check", True),
    ],
}


# The call that starts the flight in each child (the first physics step, the onboard tick of
# the second frame: the first comes before the hold is released): its process time splits
# start-up + configuration from the flight.
BUDGET_FLIGHT_MARK = {"sim-vehicle": "physics step (motors, RK4, sensors)",
                      "onboard": "  estimator predict"}
_FLIGHT_CPU0: list[float] = []
_FLIGHT_END: list[float] = []  # the worker: when the flight loop ended (metrics come after)


def install_budget(process: str) -> dict[str, list[int]]:
    """Wrap the stages of ``process``; returns label -> list of call durations (ns)."""
    import importlib

    times: dict[str, list[int]] = {}
    clock = time.perf_counter_ns
    mark = BUDGET_FLIGHT_MARK.get(process)
    for module, attr, label, _ in BUDGET_STAGES[process]:
        mod = importlib.import_module(module)
        owner: Any = mod
        *path, name = attr.split(".")
        for p in path:
            owner = getattr(owner, p)
        fn = getattr(owner, name)
        acc = times.setdefault(label, [])

        def wrapped(*a: Any, _fn: Any = fn, _acc: list[int] = acc, _mark: bool = label == mark,
                    **kw: Any) -> Any:
            if _mark and len(_acc) == 1:
                _FLIGHT_CPU0.append(time.process_time())
            t0 = clock()
            try:
                return _fn(*a, **kw)
            finally:
                _acc.append(clock() - t0)

        setattr(owner, name, wrapped)
    return times


def _budget_dump(out: str, times: dict[str, list[int]], cpu0: float) -> None:
    end = _FLIGHT_END[0] if _FLIGHT_END else time.process_time()
    res = {"gc": gc.get_stats(), "cpu_s": end - cpu0,
           "flight_cpu_s": end - (_FLIGHT_CPU0 or [cpu0])[0], "threads": _thread_cpu(),
           "stages": {k: [len(v), sum(v) / 1e9, statistics.median(v) / 1e3 if v else 0.0]
                      for k, v in times.items()}}
    Path(out).write_text(json.dumps(res))


def _thread_cpu() -> dict[str, float]:
    out: dict[str, float] = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            f = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[f"{name}-{task.name}"] = (int(f[11]) + int(f[12])) / _TICKS
    return out


def child_budget(out: str, process: str, module: str, args: list[str]) -> None:
    """Run ``python -m module args`` with its stages timed (see :data:`BUDGET_STAGES`)."""
    import atexit
    import runpy

    times = install_budget(process)
    sys.argv = [module, *args]
    cpu0 = time.process_time()
    # the programs end with quick_exit (os._exit after the atexit callbacks): no finally runs
    atexit.register(_budget_dump, out, times, cpu0)
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit:
        pass


def _export(ref: str) -> Path:
    """The tree of ``ref`` in a temporary directory (git archive; the repo is untouched)."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", ref],
                          check=True, capture_output=True).stdout
    dest = Path(tempfile.mkdtemp(prefix="stack-speed-base-"))
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(dest, filter="data")
    return dest


def _run_tree(tree: Path, scenario: str, profile_dir: str | None = None,
              budget_dir: str | None = None, no_pin: bool = False,
              no_record: bool = False) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    argv = [sys.executable, str(Path(__file__).resolve()), "--worker", "--scenario", scenario]
    if profile_dir is not None:
        argv += ["--profile", profile_dir]
    if budget_dir is not None:
        argv += ["--budget", budget_dir]
    if no_pin:
        argv += ["--no-pin"]
    if no_record:
        argv += ["--no-record"]
    out = subprocess.run(argv, cwd=str(tree), env=env, capture_output=True, text=True,
                         timeout=300)
    if out.returncode != 0:
        raise RuntimeError(f"worker in {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _budget_cell(runs: list[tuple[dict[str, Any], int]], label: str | None) -> str:
    """One process's stage over runs of (stage timings, frames): us of CPU per frame as the
    median call times the calls per frame (preemptions left out), then calls per frame and
    the mean us per frame (preemptions in); ``label`` None: the process's CPU per frame."""
    vals = []
    for b, f in runs:
        if label is None:
            vals.append((b["flight_cpu_s"] * 1e6 / f, 0.0, 0.0))
            continue
        st = b["stages"].get(label)
        if st is None:
            return f"{'-':>26s}"
        vals.append((st[2] * st[0] / f, st[0] / f, st[1] * 1e6 / f))
    us, per, mean = (statistics.median(v[i] for v in vals) for i in range(3))
    if label is None:
        return f"{us:26.0f}"
    return f"{f'{us:.0f} ({per:.2f}/f, mean {mean:.0f})':>26s}"


def budget_rows(dirs: dict[str, list[Path]]) -> list[tuple[str, list[str]]]:
    """The per-frame budget, per process and stage, of each tree's --budget runs."""
    rows: list[tuple[str, list[str]]] = []
    frames = {n: [json.loads((d / "sim-vehicle.json").read_text())["stages"][
        "physics step (motors, RK4, sensors)"][0] for d in ds] for n, ds in dirs.items()}
    for proc, stages in BUDGET_STAGES.items():
        runs = {n: list(zip([json.loads((d / f"{proc}.json").read_text()) for d in ds],
                            frames[n], strict=True)) for n, ds in dirs.items()}
        rows.append((f"{proc}: the process in flight (/proc)",
                     [_budget_cell(runs[n], None) for n in dirs]))
        for _, _, label, _ in stages:
            rows.append((f"  {label}", [_budget_cell(runs[n], label) for n in dirs]))
        rest = []
        for n in dirs:
            vals = []
            for b, f in runs[n]:
                top = sum(b["stages"][lb][2] * b["stages"][lb][0]
                          for _, _, lb, is_top in stages if is_top and lb in b["stages"])
                vals.append((b["flight_cpu_s"] * 1e6 - top) / f)
            rest.append(f"{statistics.median(vals):26.0f}")
        rows.append(("  the rest (poll, wake-ups, the loop, the stages' tails)", rest))
    return rows


def _budget_table(dirs: dict[str, list[Path]]) -> None:
    names = list(dirs)
    print(f"{'per 10 ms frame: us of CPU (median x calls; calls/frame, mean)':58s}"
          + "".join(f"{n:>26s}" for n in names))
    for label, cells in budget_rows(dirs):
        print(f"{label:58s}" + "".join(cells))


def _run_inprocess(scenario: str) -> dict[str, Any]:
    """``bench/inprocess.py``'s flight of ``scenario`` (this tree), in a process of its own."""
    argv = [sys.executable, str(ROOT / "bench" / "inprocess.py"), "--scenario", scenario]
    from groundstation.launch import child_env  # one BLAS thread, as the stack's children

    out = subprocess.run(argv, cwd=str(ROOT), capture_output=True, text=True, timeout=300,
                         env=child_env())
    lines = out.stdout.strip().splitlines()
    if not lines:
        raise RuntimeError(f"bench/inprocess.py failed:\n{out.stderr[-2000:]}")
    r: dict[str, Any] = json.loads(lines[-1])
    if not r["valid"]:  # a flight that did not fly its scenario is no reference
        raise RuntimeError(f"the in-process {scenario} flight is not valid: {r['reason']}")
    return r


def _median(runs: list[dict[str, Any]], key: str, sub: str | None = None) -> float:
    vals = [r[key][sub] if sub else r[key] for r in runs]
    return float(statistics.median(vals))


def main() -> None:
    if len(sys.argv) > 3 and sys.argv[1] == "--child-profile":
        child_profile(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    if len(sys.argv) > 4 and sys.argv[1] == "--child-budget":
        child_budget(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="square")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=None, metavar="REF", help="git ref to compare with")
    ap.add_argument("--baseline-dir", default=None, metavar="DIR",
                    help="a tree to compare with (e.g. HEAD with some commits reverted)")
    ap.add_argument("--profile", default=None, metavar="DIR")
    ap.add_argument("--budget", default=None, metavar="DIR",
                    help="time each stage of each process (one run per tree) and print the "
                         "per-frame CPU budget; the stage timings go to DIR")
    ap.add_argument("--no-pin", action="store_true",
                    help="let the kernel place the processes (the runner's --no-pin-cpus)")
    ap.add_argument("--no-record", action="store_true",
                    help="fly as a campaign run without --keep-logs does (no MCAP; the metrics "
                         "from memory); a tree without that option records")
    ap.add_argument("--no-inprocess", action="store_true",
                    help="skip the in-process reference flight (bench/inprocess.py)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.scenario, args.profile, args.budget, not args.no_pin,
                                not args.no_record)))
        return
    if args.profile is not None:
        Path(args.profile).mkdir(parents=True, exist_ok=True)
        r = _run_tree(ROOT, args.scenario, str(Path(args.profile).resolve()),
                      no_pin=args.no_pin, no_record=args.no_record)
        print(f"profiled run: {r['speed_x']:.1f}x real time; profiles in {args.profile}")
        return
    trees = {"this tree": ROOT}
    if args.baseline is not None:
        trees = {f"baseline {args.baseline}": _export(args.baseline), **trees}
    elif args.baseline_dir is not None:
        trees = {"baseline dir": Path(args.baseline_dir).resolve(), **trees}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in trees}
    inproc: list[dict[str, Any]] = []
    budget_dirs: dict[str, list[Path]] = {k: [] for k in trees}
    for i in range(args.runs):
        for j, (name, tree) in enumerate(trees.items()):
            bdir = None
            if args.budget is not None:
                bdir = Path(args.budget).resolve() / f"tree{j}-run{i}"
                bdir.mkdir(parents=True, exist_ok=True)
                budget_dirs[name].append(bdir)
            runs[name].append(_run_tree(tree, args.scenario,
                                        budget_dir=None if bdir is None else str(bdir),
                                        no_pin=args.no_pin, no_record=args.no_record))
        if not args.no_inprocess:
            inproc.append(_run_inprocess(args.scenario))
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
    if args.budget is not None:
        print("(stage wrappers on: the speeds above are slower than without --budget)")
        _budget_table(budget_dirs)
    if inproc:
        ip_x = statistics.median(r["x_realtime"] for r in inproc)
        stack_x = _median(runs["this tree"], "flight_x")
        print("in process, the same flight (physics + autopilot, no sockets, "
              "bench/inprocess.py), x real time per run -> "
              + " ".join(f"{r['x_realtime']:.1f}" for r in inproc))
        print(f"  median {ip_x:.1f}x, CPU {statistics.median(r['cpu_s'] for r in inproc):.2f} s, "
              f"rms tracking error {statistics.median(r['rms_m'] for r in inproc):.4f} m; this "
              f"tree's stack, flight alone: {stack_x:.1f}x = {stack_x / ip_x:.2f} of in process")
    best = _median(runs["this tree"], "speed_x")
    print(f"target >= 30x real time (issue 13): {'PASS' if best >= 30 else 'FAIL'} "
          f"({best:.1f}x)")


if __name__ == "__main__":
    main()
