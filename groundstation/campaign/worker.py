"""One campaign run on a Dask worker: a lockstep scenario flight of the real processes.

:func:`fly` writes the scenario with the sampled parameters into a scenario file of its own
(the runner loads a path as it loads a name), has a process of its own fly it
(:mod:`groundstation.campaign.flight`: :func:`groundstation.scenario.run_scenario` as ``gcs
scenario run`` calls it: free ports, ``sim-vehicle`` + ``onboard`` started, configured, flown,
recorded, metrics from the MCAP, children always ended) and returns the result record; it
never raises. In the worker's own process the flight's ground shared the GIL with the worker's
event loop and was starved for seconds on a busy machine (``groundstation.campaign.flight``).

CPU placement: the runner puts a lockstep flight's chain (emulator + autopilot) on one core and
its ground on the others. With several flights at once on one machine each flight gets its own
share of the cores first (:func:`claim_cpus`, a lock file per share, so two campaigns on one
machine share out too), and the runner plans within that share: one core each on a 2-core
machine with 2 workers, where the runner's own plan would put both chains on the same core.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

from groundstation.campaign.flight import json_safe
from groundstation.campaign.params import is_sim_param
from groundstation.campaign.tomlw import dumps
from groundstation.campaign.zygote import Zygote, ZygoteError
from groundstation.launch import child_env, end_processes, wait_exit
from groundstation.scenario import METRIC_KEYS, scenario_dir

LOCK_DIR = Path(tempfile.gettempdir()) / "qball-campaign-cpus"


@dataclasses.dataclass(frozen=True, slots=True)
class FlightTask:
    """What a worker needs for one attempt of one run (plain data: Dask pickles it)."""

    run_id: str
    scenario: str
    scenario_ref: str
    controller: str
    solver: str
    seed: int
    sample: int
    params: tuple[tuple[str, float], ...]
    out_dir: str  # the campaign directory (absolute; shared by the workers for --keep-logs)
    keep_logs: bool = False
    timeout_s: float | None = None
    attempt: int = 1
    flights_per_host: tuple[tuple[str, int], ...] = ()  # host -> flights at once there
    placement: str = "shares"  # or "kernel": no core shares, no pinning


def scenario_source(ref: str) -> Path:
    """The TOML file of a scenario reference (a shipped name or a path)."""
    path = Path(ref)
    return path if path.suffix else scenario_dir() / f"{ref}.toml"


def write_dispersed_scenario(ref: str, params: dict[str, float], path: Path) -> Path:
    """The scenario ``ref`` with ``params`` set in its ``[sim]`` (SIM_*) / ``[onboard]`` tables."""
    doc: dict[str, Any] = tomllib.loads(scenario_source(ref).read_text())
    doc.setdefault("name", Path(ref).stem)  # the runner names a nameless file after it
    for name, value in params.items():
        doc.setdefault("sim" if is_sim_param(name) else "onboard", {})[name] = float(value)
    path.write_text(dumps(doc))
    return path


def cpu_shares(cpus: list[int], flights: int) -> list[list[int]]:
    """``cpus`` cut into ``flights`` contiguous shares; [] when there are fewer cores."""
    cpus = sorted(cpus)
    if flights < 2 or len(cpus) < flights:
        return []
    size, extra = divmod(len(cpus), flights)
    out, i = [], 0
    for k in range(flights):
        n = size + (1 if k < extra else 0)
        out.append(cpus[i:i + n])
        i += n
    return out


@contextlib.contextmanager
def claim_cpus(flights: int) -> Iterator[tuple[set[int] | None, bool]]:
    """(cores this flight may use or None for all, whether the runner should pin) for one
    flight while ``flights`` fly at once on this machine; the calling thread is held to the
    share (its children inherit it) and given back its cores afterwards."""
    if not hasattr(os, "sched_getaffinity"):
        yield None, False
        return
    cpus = sorted(os.sched_getaffinity(0))
    if flights < 2:
        yield None, True  # alone: the runner's own plan (chain on one core, ground the rest)
        return
    shares = cpu_shares(cpus, flights)
    if not shares:
        yield None, False  # more flights than cores: the runner would stack the chains
        return
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for share in shares:
        f = open(LOCK_DIR / ("cpus-" + "-".join(map(str, share)) + ".lock"), "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        before = set(os.sched_getaffinity(0))
        try:
            os.sched_setaffinity(0, set(share))
            yield set(share), True
        finally:
            os.sched_setaffinity(0, before)
            f.close()  # releases the lock
        return
    yield None, False  # every share taken (another campaign here): leave it to the kernel


@contextlib.contextmanager
def _unplaced() -> Iterator[tuple[set[int] | None, bool]]:
    yield None, False


def _dask_worker() -> Any:
    """The Dask worker running this task, or None (tests, bench)."""
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def _worker_name() -> str:
    w = _dask_worker()
    return f"pid {os.getpid()}@{socket.gethostname()}" if w is None else f"{w.name}@{w.address}"


def _host() -> str:
    w = _dask_worker()
    return "127.0.0.1" if w is None else str(w.address.split("://")[-1].rsplit(":", 1)[0])


def fly(task: FlightTask) -> dict[str, Any]:
    """Fly one attempt of one run; the result record (status ok, invalid or failed)."""
    t0 = time.monotonic()
    record: dict[str, Any] = {
        "run_id": task.run_id,
        "scenario": task.scenario,
        "controller": task.controller,
        "solver": task.solver,
        "seed": task.seed,
        "sample": task.sample,
        "params": dict(task.params),
        "status": "failed",
        "reason": "",
        "worker": _worker_name(),
        "attempt": task.attempt,
        "cpus": None,
        "wall_time_s": None,
        "cpu_s": None,
        "metrics": None,
        "mcap": None,
        # how each process started: {"flight": "forked" or "spawned", "sim-vehicle": ...,
        # "onboard": ...} (groundstation.campaign.zygote)
        "launch": None,
    }
    campaign = Path(task.out_dir)
    run_dir = campaign / "runs" / task.run_id
    scratch = Path(tempfile.mkdtemp(prefix=f"campaign-{task.run_id}-"))
    out_dir = run_dir if task.keep_logs else scratch / "out"
    result: dict[str, Any] | None = None
    try:
        path = write_dispersed_scenario(task.scenario_ref, dict(task.params),
                                        scratch / f"{task.scenario}.toml")
        flights = dict(task.flights_per_host).get(_host(), 1)
        placement = claim_cpus(flights) if task.placement == "shares" else _unplaced()
        with placement as (share, pin):
            record["cpus"] = None if share is None else sorted(share)
            request = {"scenario": str(path), "controller": task.controller,
                       "solver": task.solver, "seed": task.seed, "out_dir": str(out_dir),
                       "pin": pin, "timeout_s": task.timeout_s,
                       # a log nobody keeps is not written: the metrics from memory
                       "record": task.keep_logs}
            c0 = _children_cpu_s()
            fork = forking()
            launch: dict[str, str] = {"flight": "forked" if fork else "spawned"}
            if fork and _launcher().broken:
                fork = False
                launch = {"flight": "spawned", "launcher": f"off after {Zygote.MAX_FAILURES} "
                          f"failures on this thread (its log: {_launcher().log_path})"}
            try:
                outcome = fly_in_process(request, scratch, fork=fork)
            except ZygoteError as exc:  # no flight process ran: this attempt spawns instead
                launch = {"flight": "spawned", "launcher": f"failed: {exc}"}
                c0 = _children_cpu_s()  # the failed launcher's reaped flights are not this one
                outcome = fly_in_process(request, scratch)
            record["status"], record["reason"], result = (outcome.status, outcome.reason,
                                                          outcome.result)
            record["launch"] = {**launch, **outcome.children}
            if outcome.cpu_s is not None:
                record["cpu_s"] = outcome.cpu_s
            elif launch["flight"] == "spawned" and _worker_threads() == 1:
                # (a forked flight the launcher did not see end has none: the difference would
                # hold the launcher's reaped flights; with more threads, other tasks' flights)
                record["cpu_s"] = _children_cpu_s() - c0
    except Exception as exc:  # noqa: BLE001 - a run never takes the campaign down
        record["reason"] = f"{type(exc).__name__}: {exc}"
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if result is not None:
        metrics = {k: result.get(k) for k in METRIC_KEYS}
        if task.keep_logs and metrics.get("mcap_path"):
            mcap = Path(str(metrics["mcap_path"]))
            record["mcap"] = str(mcap.relative_to(campaign)) if mcap.is_relative_to(
                campaign) else str(mcap)
        else:
            metrics["mcap_path"] = None  # removed with the scratch directory
        record["metrics"] = metrics
    record["wall_time_s"] = time.monotonic() - t0
    safe: dict[str, Any] = json_safe(record)
    return safe


def _worker_threads() -> int:
    """Task threads of this Dask worker (1 off a worker: tests, bench)."""
    w = _dask_worker()
    return 1 if w is None else int(w.state.nthreads)


def _children_cpu_s() -> float:
    """User + system CPU of this process's waited-for children and theirs (the flight process,
    its emulator and autopilot), s. On a worker of one thread the difference around a flight is
    that flight's (``cpu_s`` is None on a worker of more: the flights at once share the count;
    a hung flight's children, killed and reaped by nobody, are not in it)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# "0": spawn every flight process and its children (a new interpreter each, as before the
# launcher); else fork them from this thread's launcher (groundstation.campaign.zygote)
FORK_ENV = "QBALL_CAMPAIGN_FORK"
_launchers = threading.local()  # a worker thread's Zygote, kept across its tasks
_every_launcher: list[Zygote] = []  # this process's, for close_launchers
_every_lock = threading.Lock()


def forking() -> bool:
    """Whether flights are forked from a launcher (:data:`FORK_ENV` is not "0")."""
    return os.environ.get(FORK_ENV, "1") != "0" and hasattr(os, "fork")


def _launcher() -> Zygote:
    z: Zygote | None = getattr(_launchers, "zygote", None)
    if z is None:
        z = Zygote(Path(tempfile.gettempdir()) / f"qball-campaign-launcher-{os.getpid()}.log")
        _launchers.zygote = z
        with _every_lock:
            _every_launcher.append(z)
    return z


def close_launchers() -> int:
    """End this process's idle launchers (a campaign's end, a test's; a flight flying from one,
    another campaign's on the same worker, keeps it); a thread's next forked flight starts its
    launcher again. The number ended."""
    with _every_lock:
        return sum(z.close_idle() for z in _every_launcher)


class FlightOutcome(NamedTuple):
    """What a flight process tells of its flight (:func:`fly_in_process`)."""

    status: str  # ok, invalid or failed
    reason: str
    result: dict[str, Any] | None  # the runner's result (the metrics), None if none
    cpu_s: float | None  # the flight's and its children's, when the launcher waited for it
    children: dict[str, str]  # how the emulator and the autopilot started


def fly_in_process(request: dict[str, Any], scratch: Path, guard_s: float | None = None,
                   fork: bool = False) -> FlightOutcome:
    """The outcome of one flight flown by a process of its own
    (:mod:`groundstation.campaign.flight`) on this thread's cores. It is ended with its
    children whatever happens here (SIGTERM, so the runner ends the emulator and the autopilot
    itself, then SIGKILL to its process group); ``guard_s`` (default: the flight's wall
    timeout + 60 s, or 30 min) bounds a process that never ends.

    ``fork``: the flight process is forked from this thread's launcher and forks its own
    children (:mod:`groundstation.campaign.zygote`); the CPU s are the flight's and its
    children's, as the launcher waited for it. Else it is spawned (the CPU is None: the caller
    measures it)."""
    req_path, out_path, log_path = (scratch / "flight-request.json",
                                    scratch / "flight-outcome.json", scratch / "flight.log")
    req_path.write_text(json.dumps({**request, "fork": fork}))
    if guard_s is None:
        timeout = request.get("timeout_s")
        guard_s = float(timeout) + 60.0 if timeout else 1800.0
    cpu_s: float | None = None
    code: int | None
    if fork:
        code, cpu_s, hung = _launcher().fly([str(req_path), str(out_path)], log_path,
                                            set(os.sched_getaffinity(0)), guard_s)
    else:
        with open(log_path, "wb") as log:
            p = subprocess.Popen(
                [sys.executable, "-m", "groundstation.campaign.flight", str(req_path),
                 str(out_path)], stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                env=child_env())
        hung = False
        try:
            hung = not wait_exit(p, guard_s)
        finally:
            end_processes([p], grace_s=15.0)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)  # what a killed runner left behind
        code = p.returncode
    late = f"the flight process gave no outcome in {guard_s:.0f} s"
    if out_path.exists():  # also after the SIGTERM of a hung one: the runner tells what it had
        outcome = json.loads(out_path.read_text())
        children = dict(outcome.get("children") or {})
        if hung:
            return FlightOutcome("failed", f"{late}; then {outcome['reason']}",
                                 outcome["result"], cpu_s, children)
        return FlightOutcome(str(outcome["status"]), str(outcome["reason"]), outcome["result"],
                             cpu_s, children)
    tail = " | ".join(log_path.read_text(errors="replace").strip().splitlines()[-3:])
    why = late if hung else (
        f"the flight process exited {code} with no outcome" if code is not None else
        "the flight process ended with no outcome (its launcher died meanwhile)")
    return FlightOutcome("failed", why + (f": {tail}" if tail else ""), None, cpu_s, {})
