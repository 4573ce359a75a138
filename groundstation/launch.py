"""The scenario runner's child processes: start, pin to cores, watch, end; SIGTERM handling.

Lockstep runs are a serial chain (the emulator waits for the autopilot and back), so the runner
puts both children on one core (:func:`cpu_plan`) and its own threads on the others.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from groundstation.forking import ForkedProcess, can_fork, entry_of, fork_program, wait_pidfd
from groundstation.scenario_config import ScenarioError
from qball_common.constants import CONTROLLERS as CONTROLLERS  # re-exported: users' scripts
from qball_common.constants import SOLVERS as SOLVERS  # take the names from here

__all__ = ["SINGLE_THREAD_ENV", "Children", "Terminated", "child_env", "cpu_plan",
           "end_processes", "raise_on_sigterm", "restore_thread_affinity", "set_thread_affinity",
           "wait_exit"]

Process = subprocess.Popen[Any] | ForkedProcess  # a child: spawned, or forked (forking)


def wait_exit(p: Process, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for ``p`` to end; True once it has ended (and is reaped).

    Blocks on a pidfd (Linux 5.3+), so an exit is seen when it happens: ``Popen.wait(timeout)``
    polls with sleeps that grow to 50 ms, about 25 ms lost on every process a flight ends, with
    a core idle meanwhile when flights fly side by side. Elsewhere, ``Popen.wait``.
    """
    if p.poll() is not None:
        return True
    if not wait_pidfd(p.pid, timeout_s):  # no pidfd here
        try:
            p.wait(timeout=max(0.0, timeout_s))
        except subprocess.TimeoutExpired:
            return False
        return True
    return p.poll() is not None


def end_processes(procs: Iterable[Process], grace_s: float = 3.0) -> None:
    """SIGTERM every process still running (so each ends cleanly: onboard writes its logs),
    then SIGKILL whatever has not ended ``grace_s`` after the signals (one shared deadline)."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        if not wait_exit(p, max(0.05, deadline - time.monotonic())):
            p.kill()
            p.wait(timeout=3.0)


def cpu_plan(available: set[int] | None = None) -> tuple[set[int], set[int]] | None:
    """(cores for sim-vehicle and onboard, cores for the ground) of a lockstep run, or None.

    Lockstep is a serial chain (the emulator waits for the autopilot and back), so one core
    carries both; a hand-off between two processes on one core is a context switch, while one
    across cores must wake the other core (``bench/ipc_floor.py`` on this project's 2-core VM,
    quiet: a bare round trip, two hand-offs, p50 22-23 us on one core and 29-30 us across two,
    whose p99 reaches milliseconds when the other core has gone to sleep; ~60 us a hand-off
    under load in the 13th session). The ground (client + recorder) runs alongside on the
    other cores: recording, it needs about as much CPU as the autopilot, so a core shared with
    it would slow the chain (16th session: the emulator and the ground on one core, the
    autopilot on the other, flew the recorded square at 14.0-18.4x against 17.6-18.4x).
    None with fewer than two cores or no affinity support.
    """
    if available is None:
        if not hasattr(os, "sched_getaffinity"):
            return None
        available = set(os.sched_getaffinity(0))
    if len(available) < 2:
        return None
    chain = max(available)
    return {chain}, set(available) - {chain}


def set_thread_affinity(cpus: set[int]) -> dict[int, set[int]]:
    """Put every thread of this process on ``cpus``; returns what each had (to restore)."""
    before: dict[int, set[int]] = {}
    for tid in (int(t) for t in os.listdir("/proc/self/task")):
        try:
            before[tid] = set(os.sched_getaffinity(tid))
            os.sched_setaffinity(tid, cpus)
        except OSError:  # a thread that ended meanwhile, or a kernel that refuses
            continue
    return before


def restore_thread_affinity(before: dict[int, set[int]]) -> None:
    for tid, cpus in before.items():
        try:
            os.sched_setaffinity(tid, cpus)
        except OSError:
            continue


# One BLAS thread per process unless the user set their own: a flight's emulator and autopilot
# share one core (the runner's plan), so OpenBLAS's pool (one thread per core, spun up at numpy
# import: ~0.08 s of CPU a process here) only competes with them; one thread also keeps a
# flight's floating point independent of the machine's core count.
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """``base`` (default ``os.environ``) with :data:`SINGLE_THREAD_ENV` where it sets nothing."""
    env = dict(os.environ if base is None else base)
    for k, v in SINGLE_THREAD_ENV.items():
        env.setdefault(k, v)
    return env


class Children:
    """The two child processes; ended in ``close()`` whatever happened.

    ``fork``: a program this process has imported (:mod:`groundstation.forking`) is forked
    instead of spawned, while the process has one thread; :attr:`launched` says which.
    """

    def __init__(self, log_dir: Path, fork: bool = False) -> None:
        self.procs: dict[str, Process] = {}
        self.logs: dict[str, Path] = {}
        self.log_dir = log_dir
        self.fork = fork
        self.launched: dict[str, str] = {}  # name -> "forked" or "spawned"

    def pin(self, cpus: set[int]) -> None:
        """Put every child on ``cpus`` (a child that already died is left to dead())."""
        for p in self.procs.values():
            try:
                os.sched_setaffinity(p.pid, cpus)
            except OSError:
                pass

    def start(self, name: str, argv: list[str], close_fds: Sequence[int] = ()) -> None:
        """Start ``argv`` as ``name``; a forked child closes ``close_fds`` (this process's own
        descriptors it must not hold; a spawned one inherits none)."""
        log = self.log_dir / f"{name}.log"
        self.logs[name] = log
        entry = entry_of(argv) if self.fork else None
        if entry is not None and can_fork(entry[0]):
            self.procs[name] = fork_program(entry[0], entry[1], log, close_fds=close_fds)
            self.launched[name] = "forked"
            return
        self.launched[name] = "spawned"
        with open(log, "wb") as f:
            self.procs[name] = subprocess.Popen(
                argv,
                stdout=f,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=child_env(),
            )

    def dead(self) -> str | None:
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None:
                tail = self.logs[name].read_text(errors="replace").strip().splitlines()[-3:]
                return f"{name} exited with code {code}" + (f": {' | '.join(tail)}" if tail else "")
        return None

    def close(self) -> None:
        end_processes(self.procs.values())


class Terminated(ScenarioError):
    """The runner got SIGTERM mid-flight (its children were ended first)."""


_TERM_MESSAGE = "terminated (SIGTERM): children ended, the recording kept"
_term_seen: list[int] = []  # the handler's mark: a Terminated swallowed on its way still counts


def raise_on_sigterm() -> Any:
    """SIGTERM raises :class:`Terminated` while a flight runs, so the ``finally`` that ends the
    children runs (Python's default handler would leave them flying). The handler also leaves a
    mark that :func:`raise_if_terminated` turns into the same error: the raise can land inside
    a decoder's ``except Exception`` (a bad datagram is dropped, not raised) and be lost there,
    and the flight loop checks the mark on every pump. Returns the previous handler, or None
    off the main thread (where no handler can be set)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    _term_seen.clear()

    def _handler(signum: int, frame: Any) -> None:
        _term_seen.append(signum)
        raise Terminated(_TERM_MESSAGE)

    return signal.signal(signal.SIGTERM, _handler)


def raise_if_terminated() -> None:
    """Raise :class:`Terminated` if SIGTERM came since :func:`raise_on_sigterm`, even when the
    handler's own raise was swallowed by the code it interrupted."""
    if _term_seen:
        raise Terminated(_TERM_MESSAGE)
