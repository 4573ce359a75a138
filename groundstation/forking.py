"""Children forked from a process that has their code imported: a start-up without imports.

A campaign flies hundreds of flights, and every one starts three Python programs: its flight
process (the ground), the emulator and the autopilot. Each imports numpy, pymavlink's dialect
and its own modules again, 0.2-0.3 s of CPU apiece (with one BLAS thread), about 0.8 s of a run
of 4 s. A process that has imported them once forks each child instead: the child runs the
same program (its ``main(args)``) as a process of its own, with its own session, sockets, log
and exit code; only the imports are not done again. The campaign's launcher
(:mod:`groundstation.campaign.zygote`) holds the imports and forks the flight processes, and a
flight process forked from it forks its emulator and autopilot (``Children(fork=True)``).

A fork copies only the calling thread, and a lock another thread held stays held in the child,
so :func:`can_fork` allows it only from a process of one thread that has the program's module
imported; callers spawn the program as usual otherwise.

The child (:func:`child_main`): a session of its own; stdin from ``/dev/null``, stdout and
stderr to its log; the signal handlers a new interpreter has (the parent's SIGTERM handler
would raise the parent's exception in it); none of the parent's ``atexit`` callbacks; the
cores it is given; the parent's own stdio buffers flushed before the fork, so nothing of the
parent's is written twice. It never returns into the parent's code: it ends with
:func:`qball_common.quick_exit.quick_exit` whatever its program did.
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from qball_common.quick_exit import flush_stdio, quick_exit

__all__ = ["ENTRIES", "NAMES", "ForkedProcess", "can_fork", "child_main", "die_with_parent",
           "entry_of", "fork_program", "pidfd", "readable", "set_process_name", "threads",
           "wait_pidfd"]

# ``python -m NAME`` -> (module, function) of the program's main(args) -> exit code
ENTRIES: dict[str, tuple[str, str]] = {
    "sim_vehicle": ("sim_vehicle.__main__", "main"),
    "onboard": ("onboard.process", "main"),
    "groundstation.campaign.flight": ("groundstation.campaign.flight", "main"),
}
# A fork keeps its parent's command line (``ps -f``), so each child names itself (``ps``, top
# and psutil's name(): the kernel's 15-character comm) as its program's console script would.
NAMES = {"sim_vehicle": "sim-vehicle", "onboard": "onboard",
         "groundstation.campaign.flight": "qball-flight"}


def set_process_name(name: str) -> None:
    """This process's comm (``ps``, top), at most 15 characters; nothing where there is none."""
    try:
        with open("/proc/self/comm", "w") as f:
            f.write(name[:15])
    except OSError:
        pass


def entry_of(argv: Sequence[str]) -> tuple[str, list[str]] | None:
    """(program, args) of ``[sys.executable, "-m", PROGRAM, *args]`` for a program of
    :data:`ENTRIES`, else None."""
    if len(argv) >= 3 and argv[0] == sys.executable and argv[1] == "-m" and argv[2] in ENTRIES:
        return argv[2], list(argv[3:])
    return None


def threads() -> int:
    """This process's threads as the kernel counts them (a BLAS pool too), else Python's."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


# A thread that Python has joined may still be in the kernel's list for a moment (join returns
# once the thread's Python state is gone, before the thread itself has exited): this long, a
# second thread is taken for one that is ending.
EXITING_THREAD_S = 0.02


def can_fork(program: str) -> bool:
    """Whether this process may fork ``program``: one thread, and its module imported."""
    if not hasattr(os, "fork") or ENTRIES[program][0] not in sys.modules:
        return False
    end = time.monotonic() + EXITING_THREAD_S
    while threads() != 1:
        if time.monotonic() >= end:
            return False
        time.sleep(0.001)
    return True


def _exit_code(exc: SystemExit) -> int:
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    print(exc.code, file=sys.stderr)  # sys.exit("message"): as the interpreter prints it
    return 1


def die_with_parent(parent: int) -> None:
    """SIGTERM to this process when its parent ends (Linux ``PR_SET_PDEATHSIG``), so a child
    never outlives a runner killed with SIGKILL; if the parent has already ended, now."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: as a spawned child, it may outlive it
        return
    if os.getppid() != parent:  # it ended before the prctl
        os.kill(os.getpid(), signal.SIGTERM)


def child_main(program: str, args: list[str], log_path: Path, cpus: set[int] | None = None,
               close_fds: Sequence[int] = (), parent: int | None = None) -> NoReturn:
    """In a forked child: make it the program's own process, run ``main(args)``, end with its
    code. Never returns. ``close_fds``: the parent's descriptors the child must not hold (the
    ground's socket: a child that outlived a killed runner would keep its port); their Python
    objects stay referenced by the parent's frames, so nothing closes the numbers again.
    ``parent``: the child ends (SIGTERM, its own handler) when that process ends."""
    code = 1
    try:
        for fd in close_fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        os.setsid()
        set_process_name(NAMES[program])
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if parent is not None:
            die_with_parent(parent)
        atexit._clear()
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        nul = os.open(os.devnull, os.O_RDONLY)
        os.dup2(nul, 0)
        os.close(nul)
        if cpus:
            os.sched_setaffinity(0, cpus)
        sys.argv = [NAMES[program], *args]  # usage messages name the program
        module, function = ENTRIES[program]
        code = int(getattr(importlib.import_module(module), function)(args) or 0)
    except SystemExit as exc:
        code = _exit_code(exc)
    except BaseException:  # noqa: BLE001 - told in the log, as an uncaught exception is
        traceback.print_exc()
        code = 1
    quick_exit(code)


def readable(fd: int, timeout_s: float = 0.0) -> bool:
    """Whether ``fd`` is readable within ``timeout_s`` (poll: any descriptor number; a pidfd
    is readable once its process has exited)."""
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    return bool(poller.poll(max(0.0, timeout_s) * 1000.0))


def pidfd(pid: int) -> int | None:
    """A pidfd of process ``pid`` (Linux 5.3+: readable once it has exited, and never another
    process's), or None: no pidfd here, or the process has been reaped already."""
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


def wait_pidfd(pid: int, timeout_s: float) -> bool:
    """Block until process ``pid`` exits or ``timeout_s`` passes, on a pidfd (the exit is seen
    when it happens); False at once where there is no pidfd. Reaps nothing."""
    fd = pidfd(pid)
    if fd is None:
        return False
    try:
        readable(fd, timeout_s)
    finally:
        os.close(fd)
    return True


class ForkedProcess:
    """A forked child of this process, with what the runner uses of ``subprocess.Popen``."""

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid = pid
        self.args = args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its code is lost
                self.returncode = -1
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is not None:
            return self.returncode
        if timeout is None:
            try:
                _, status = os.waitpid(self.pid, 0)
                self.returncode = os.waitstatus_to_exitcode(status)
            except ChildProcessError:
                self.returncode = -1
            return self.returncode
        if not wait_pidfd(self.pid, timeout):  # no pidfd here: poll
            end = time.monotonic() + timeout
            while self.poll() is None and time.monotonic() < end:
                time.sleep(0.005)
        code = self.poll()
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork_program(program: str, args: list[str], log_path: Path, cpus: set[int] | None = None,
                 close_fds: Sequence[int] = (), with_parent: bool = True) -> ForkedProcess:
    """Fork ``program`` (``can_fork`` must hold) with ``args``; its log is ``log_path``; the
    child closes ``close_fds`` first and, ``with_parent``, ends when this process ends."""
    parent = os.getpid() if with_parent else None
    flush_stdio()  # nothing of this process's is written twice
    pid = os.fork()
    if pid == 0:
        child_main(program, args, log_path, cpus, close_fds, parent)
    return ForkedProcess(pid, [sys.executable, "-m", program, *args])
