"""Fly a campaign on Dask: a ``distributed.LocalCluster`` (processes, one thread each, one per
core) by default, or any running cluster given by its scheduler address.

Each run is one task (:func:`groundstation.campaign.worker.fly`); results come back in the
order they finish (``distributed.as_completed``) and each is appended to ``DIR/results.jsonl``
at once (flushed and synced), so a killed campaign loses only the runs in flight. A failed run
is submitted once more (it may land on another worker); the line written is the last attempt's,
with ``attempts`` and the first attempt's ``retry_reason``. ``resume`` skips the run ids
already in the file. Only the final outcome of a run is written, so every run id is there once.

Each flight's ground runs in a process of its own (``groundstation.campaign.flight``), and
Dask's task profiler is off on the LocalCluster's workers (``PROFILE_KEY``), and its periodic
housekeeping runs less often (``LOCAL_CLUSTER_CONFIG``). When the ground ran
in the task itself, the worker's event-loop thread (the profiler walks the running task's stack
every 10 ms, under the GIL; heartbeats, the memory monitor) starved it for seconds with two
flights on two cores: 5 s without a ground heartbeat and the autopilot's link failsafe landed
the vehicle, in 5 of the first 16 flights of one campaign (3 of 24 smoke flights with the
profiler on, 1 of 24 with it off; 0 of 8 with the ground in its own process, with a second
campaign flying beside it). Workers of a cluster given by ``--scheduler`` are the user's: their
profiler setting is checked and a line says how to turn it off.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from groundstation.campaign.spec import CampaignSpec, RunSpec, arm_label
from groundstation.campaign.worker import FlightTask, close_launchers, fly
from groundstation.paths import nearest_existing
from qball_common.constants import CONTROLLERS, QP_CONTROLLERS

RESULTS = "results.jsonl"
PROFILE_KEY = "distributed.worker.profile.enabled"
PROFILE_ENV = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False"
SCHEDULER_SCHEMES = ("tcp://", "tls://", "ws://", "wss://")
# The LocalCluster's settings (a cluster given by --scheduler keeps its own). Beside the
# profiler, Dask's periodic housekeeping held the cores a campaign's flights need: a LocalCluster
# of 2 idle workers took 0.95 CPU s per 10 s (scheduler, client and nannies in this process
# 0.5-0.64, each worker 0.2-0.28), about 0.2 s of each run's core in a 2-worker campaign; with
# these 0.17-0.23 s per 10 s (bench/dask_idle.py; the event-loop check alone: 0.44).
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    PROFILE_KEY: False,
    # the event-loop health check, 50 times a second in every server (scheduler, nannies,
    # workers); it feeds the heartbeats' loop-latency figures and a log line for a loop blocked
    # over 3 s, which a 500 ms tick still gives
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.tick.cycle": "5s",
    # the dashboard's system plots (CPU, memory, I/O of each server), twice a second
    "distributed.admin.system-monitor.interval": "2s",
    # a worker's and a nanny's memory thresholds (pause, spill, restart), ten times a second:
    # a run's memory is its flight process's, not the worker's
    "distributed.worker.memory.monitor-interval": "1s",
}
MAX_ATTEMPTS = 2  # a failed run is tried once more, never dropped


class CampaignError(RuntimeError):
    """The campaign could not start (bad directory, no cluster); the message says why."""


@dataclasses.dataclass(frozen=True, slots=True)
class CampaignOutcome:
    planned: int
    skipped: int  # already in results.jsonl (resume)
    flown: int
    counts: dict[str, int]  # status -> runs flown now
    wall_time_s: float
    workers: int
    dashboard: str | None
    flight_wall_s: float = 0.0  # from the first submission to the last result (no start-up)


def read_results(path: Path) -> list[dict[str, Any]]:
    """The records of ``results.jsonl``, the last line of a run id winning; a torn last line
    (a campaign killed mid-write) is skipped."""
    if not path.is_file():
        return []
    by_id: dict[str, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("run_id"), str):
            by_id[rec["run_id"]] = rec
    return list(by_id.values())


def _held_by(out_dir: Path) -> str:
    """Which campaign a folder's ``campaign.json`` says flew its runs, for a message."""
    try:
        meta = json.loads((out_dir / "campaign.json").read_text())
        name = meta["name"]
    except (OSError, ValueError, KeyError, TypeError):
        return "no readable campaign.json beside them"
    source = meta.get("source")
    return f"flown by campaign {name!r}" + (f" of {source}" if source else "")


def campaign_meta(spec: CampaignSpec, runs: list[RunSpec]) -> dict[str, Any]:
    """What the report needs besides the results: names in spec order and the dispersions."""
    return {
        "name": spec.name,
        "description": spec.description,
        "source": spec.source,
        "scenarios": list(dict.fromkeys(r.scenario for r in runs)),
        "arms": spec.arms(),
        "solvers": list(spec.solvers),
        "seeds": list(spec.seeds),
        "samples": spec.samples,
        "sampling_seed": spec.sampling_seed,
        "dispersions": {d.name: d.describe() for d in spec.dispersions},
        "planned_runs": len(runs),
        "run_ids": [r.run_id for r in runs],
    }


def _fmt_s(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None,
                config: dict[str, Any] | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` on a new LocalCluster (``workers`` processes, one thread each,
    Dask configured with ``config``, by default :data:`LOCAL_CLUSTER_CONFIG`) or on the running
    scheduler at ``scheduler``; closed on the way out."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        if not scheduler.startswith(SCHEDULER_SCHEMES):
            raise CampaignError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT")
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            try:
                client.wait_for_workers(1, timeout=30)
            except TimeoutError:
                raise CampaignError(f"--scheduler {scheduler}: no worker joined in 30 s") \
                    from None
            yield client  # (a TimeoutError of the campaign itself is not the cluster's)
        finally:
            client.close()
        return
    import dask

    n = workers or usable_cores()
    # (the nannies hand the configuration to their workers; the scheduler and the client live
    # in this process and read it as they run)
    with dask.config.set(LOCAL_CLUSTER_CONFIG if config is None else config):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def usable_cores() -> int:
    """The cores this process may run on (the default number of workers)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _dashboard(client: Any) -> str | None:
    """The dashboard address, when the scheduler serves one (it needs bokeh)."""
    try:
        link = client.dashboard_link
    except (KeyError, AttributeError, OSError):
        return None
    if not link:
        return None
    try:
        import bokeh  # noqa: F401 - without it a local scheduler serves no dashboard pages
    except ImportError:
        return None
    return str(link)


def _profiling(client: Any) -> list[str]:
    """The workers that profile their tasks (module docstring), by address."""
    import dask

    on = client.run(lambda: bool(dask.config.get(PROFILE_KEY, default=True)))
    return sorted(addr for addr, enabled in on.items() if enabled)


def _flights_per_host(client: Any) -> tuple[tuple[str, int], ...]:
    per: Counter[str] = Counter()
    for addr, w in client.scheduler_info()["workers"].items():
        host = addr.split("://")[-1].rsplit(":", 1)[0]
        per[host] += int(w.get("nthreads", 1))
    return tuple(sorted(per.items()))


class _KillChildren(WorkerPlugin):
    """Dask worker plugin: a worker closed mid-flight ends that flight's children (the runner's
    ``finally`` runs in a thread the closing worker does not wait for)."""

    name = "qball-campaign-kill-children"

    def teardown(self, worker: Any) -> None:
        import psutil

        for child in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):
                child.terminate()


def failed_record(run: RunSpec, task: FlightTask, reason: str) -> dict[str, Any]:
    return {
        "run_id": run.run_id, "scenario": run.scenario, "controller": run.controller,
        "solver": run.solver, "seed": run.seed, "sample": run.sample,
        "params": run.params_dict, "status": "failed", "reason": reason, "worker": None,
        "attempt": task.attempt, "cpus": None, "wall_time_s": None, "cpu_s": None,
        "metrics": None, "mcap": None, "launch": None,
    }


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_logs: bool = False,
    resume: bool = False,
    placement: str = "shares",
    say: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
) -> CampaignOutcome:
    """Fly every run of ``spec`` not yet in ``out_dir/results.jsonl``; append each result.

    ``placement`` "shares" gives each of the flights at once on a machine its own cores
    (:func:`groundstation.campaign.worker.claim_cpus`); "kernel" leaves them to the scheduler
    of the operating system (``bench/campaign.py --placement`` compares the two)."""
    if placement not in ("shares", "kernel"):
        raise ValueError(f"placement: {placement!r} is not 'shares' or 'kernel'")
    out_dir = Path(out_dir).resolve()
    there = nearest_existing(out_dir)  # it must be a folder, to make the rest in
    if not there.is_dir():
        raise CampaignError(f"--out {out_dir}: {there} exists and is not a folder")
    results = out_dir / RESULTS
    runs = spec.runs()
    done = read_results(results) if resume else []
    done_ids = {r["run_id"] for r in done}
    if not resume and results.is_file() and results.stat().st_size > 0:
        raise CampaignError(f"{results} exists: --resume to go on with it, or another --out")
    foreign = done_ids - {r.run_id for r in runs}
    if foreign:  # another spec's runs (or this spec changed): resuming would mix two campaigns
        extra = [r for r in done if r["run_id"] in foreign]
        baselines = set(CONTROLLERS) - set(QP_CONTROLLERS)
        if all(r.get("controller") in baselines and r.get("solver") != spec.solvers[0]
               for r in extra):
            raise CampaignError(
                f"{results} holds {len(foreign)} runs of PID, GS-PID or LQR with a solver other "
                f"than {spec.solvers[0]!r}: they solve no QP, so this version flies them once "
                "(with the first solver); remove those lines to --resume, or another --out")
        raise CampaignError(
            f"{results} holds {len(foreign)} of {len(done_ids)} runs that are not in the plan of "
            f"{spec.name!r} ({_held_by(out_dir)}): --resume goes on with the spec that flew "
            "them; another --out for this one")
    meta = campaign_meta(spec, runs)
    meta["command"] = sys.argv
    todo = [r for r in runs if r.run_id not in done_ids]
    skipped = len(runs) - len(todo)

    def start() -> None:  # the directory only once the engine is there (or nothing to fly)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "campaign.json").write_text(json.dumps(meta, indent=2) + "\n")
        say(f"campaign {spec.name}: {len(runs)} runs, {skipped} already in {results}, "
            f"{len(todo)} to fly")

    t0 = time.monotonic()
    counts: Counter[str] = Counter()  # this invocation's runs
    planned = {r.run_id for r in runs}
    shown = Counter(str(r.get("status")) for r in done if r["run_id"] in planned)  # and before
    if not todo:
        start()
        return CampaignOutcome(len(runs), skipped, 0, dict(counts), 0.0, 0, None)
    with dask_client(workers, scheduler) as client:
        from distributed import as_completed

        start()

        dashboard = _dashboard(client)
        n_workers = len(client.scheduler_info()["workers"])
        where = scheduler or "a LocalCluster"
        # a LocalCluster's dashboard lives as long as the campaign; a cluster's own, longer
        live = " (while the campaign runs)" if scheduler is None else ""
        say(f"engine: {n_workers} Dask workers on {where}"
            + (f"; dashboard{live} {dashboard}" if dashboard else ""))
        profiling = _profiling(client)
        if profiling:
            say(f"warning: {len(profiling)} of {n_workers} workers profile their tasks every "
                f"10 ms ({PROFILE_KEY}), which can starve a flight's ground of the CPU until "
                f"the autopilot's ground-link failsafe lands it; start them with {PROFILE_ENV}")
        with contextlib.suppress(Exception):  # a cluster that refuses plugins still flies
            client.register_plugin(_KillChildren())
        per_host = _flights_per_host(client)
        base = dict(out_dir=str(out_dir), keep_logs=keep_logs, timeout_s=spec.timeout_s,
                    flights_per_host=per_host, placement=placement)
        by_key: dict[str, tuple[RunSpec, FlightTask]] = {}
        first_reason: dict[str, str] = {}

        def submit(run: RunSpec, attempt: int) -> Any:
            task = FlightTask(run.run_id, run.scenario, run.scenario_ref, run.controller,
                              run.solver, run.seed, run.sample, run.params, attempt=attempt,
                              **base)  # type: ignore[arg-type]
            key = f"flight-{run.run_id}-{attempt}"
            by_key[key] = (run, task)
            return client.submit(fly, task, key=key, pure=False, retries=0)

        t_submit = time.monotonic()
        pending = as_completed([submit(r, 1) for r in todo])
        n_done = 0
        if results.is_file() and results.stat().st_size > 0:
            with open(results, "rb") as fb:
                fb.seek(-1, os.SEEK_END)
                torn = fb.read(1) != b"\n"
            if torn:  # a campaign killed mid-write: start a new line, the torn one is skipped
                with open(results, "a") as ft:
                    ft.write("\n")
        with open(results, "a") as out:
            for fut in pending:
                run, task = by_key.pop(fut.key)
                try:
                    rec = fut.result()
                except Exception as exc:  # noqa: BLE001 - the worker died or the task erred
                    rec = failed_record(run, task, f"worker: {type(exc).__name__}: {exc}")
                fut.release()
                if rec["status"] == "failed" and task.attempt < MAX_ATTEMPTS:
                    first_reason[run.run_id] = str(rec["reason"])
                    arm = arm_label(run.controller, run.solver, spec.solvers)
                    say(f"  retry {run.scenario} {arm} seed {run.seed} ({run.run_id}): "
                        f"{rec['reason']}")
                    pending.add(submit(run, task.attempt + 1))
                    continue
                rec["attempts"] = task.attempt
                rec["retry_reason"] = first_reason.pop(run.run_id, None)
                out.write(json.dumps(rec) + "\n")
                out.flush()
                os.fsync(out.fileno())
                n_done += 1
                counts[rec["status"]] += 1
                shown[rec["status"]] += 1
                elapsed = time.monotonic() - t0
                # the flights' pace, from the first submission (the cluster's start is not one)
                eta = (time.monotonic() - t_submit) / n_done * (len(todo) - n_done)
                wall = rec.get("wall_time_s")
                say(f"[{n_done + skipped}/{len(runs)}] {rec['status']:<7} {run.scenario} "
                    f"{arm_label(run.controller, run.solver, spec.solvers)} seed {run.seed} "
                    f"({run.run_id}) "
                    + (f"{wall:.1f} s " if isinstance(wall, int | float) else "")
                    + f"| ok {shown['ok']} invalid {shown['invalid']} "
                    f"failed {shown['failed']} | {_fmt_s(elapsed)} elapsed, ETA {_fmt_s(eta)}")
        flight_wall = time.monotonic() - t_submit
        with contextlib.suppress(Exception):  # the workers' launchers: idle in a cluster kept
            client.run(close_launchers)
    return CampaignOutcome(len(runs), skipped, n_done, dict(counts), time.monotonic() - t0,
                           n_workers, dashboard, flight_wall)
