"""groundstation.forking: a program forked from a process that has it imported is that program
in a process of its own (its log, exit code, session, signals, none of the parent's exit
callbacks), and a process with a second thread spawns instead.

The forks run in a script of their own (one thread: a pytest-xdist worker has more)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from groundstation.forking import entry_of
from groundstation.launch import child_env

SCRIPT = textwrap.dedent('''
    import atexit, json, os, signal, subprocess, sys, threading, time
    from pathlib import Path
    import groundstation.forking as forking
    from groundstation.launch import Children
    import sim_vehicle.__main__  # the program Children forks below

    work = Path(sys.argv[1])

    def fake(args):
        what = args[0]
        print("out-line")
        print("err-line", file=sys.stderr)
        if what == "exit":
            sys.exit(4)
        if what == "exitmsg":
            sys.exit("boom")
        if what == "raise":
            raise ValueError("bad thing")
        if what == "sleep":
            time.sleep(30)
        if what == "state":
            try:
                os.fstat(int(os.environ["PARENT_SOCKET_FD"]))
                parent_socket = "open"
            except OSError:
                parent_socket = "closed"
            state = {"sigterm_default": signal.getsignal(signal.SIGTERM) == signal.SIG_DFL,
                     "parent_socket": parent_socket,
                     "own_session": os.getsid(0) == os.getpid(),
                     "stdin": os.readlink("/proc/self/fd/0"),
                     "comm": Path("/proc/self/comm").read_text().strip(),
                     "cpus": sorted(os.sched_getaffinity(0)),
                     "argv": sys.argv}
            (work / "state.json").write_text(json.dumps(state))
        return 3

    sys.modules["fake_program"] = sys.modules["__main__"]
    forking.ENTRIES["fake"] = ("fake_program", "fake")
    forking.NAMES["fake"] = "fake-program"
    # the parent's: a handler that must not fire in a child, a callback that must not run there
    signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(RuntimeError("parent's")))
    def _note():
        with open(work / "parent-atexit", "a") as f:
            f.write(f"{os.getpid()}\\n")
    atexit.register(_note)
    sys.stdout.reconfigure(write_through=False, line_buffering=False)  # as without -u
    print("parent's unflushed line", end="")  # flushed before the fork: written once

    import socket
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the ground's, say
    sock.bind(("127.0.0.1", 0))
    os.environ["PARENT_SOCKET_FD"] = str(sock.fileno())
    core = min(os.sched_getaffinity(0))
    out = {"can_fork": forking.can_fork("fake"), "pid": os.getpid(), "core": core}
    for what in ("ok", "exit", "exitmsg", "raise", "state"):
        p = forking.fork_program("fake", [what], work / f"{what}.log", cpus={core},
                                 close_fds=[sock.fileno()])
        out[what] = p.wait()
    out["socket_kept_here"] = sock.getsockname()[1] > 0  # the parent's own is still open
    p = forking.fork_program("fake", ["sleep"], work / "sleep.log")
    try:
        p.wait(timeout=0.2)
        out["timeout"] = "none"
    except subprocess.TimeoutExpired:
        out["timeout"] = "raised"
    out["poll_running"] = p.poll()
    p.terminate()
    out["terminated"] = p.wait(timeout=5)

    # a child whose parent is killed ends too (no orphan of a SIGKILLed runner)
    r, w = os.pipe()
    mid = os.fork()
    if mid == 0:
        child = forking.fork_program("fake", ["sleep"], work / "orphan.log")
        os.write(w, str(child.pid).encode())
        os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(mid, 0)
    orphan = int(os.read(r, 64))

    def running(pid):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False
        return stat.rsplit(")", 1)[1].split()[0] != "Z"
    end = time.monotonic() + 10
    while running(orphan) and time.monotonic() < end:
        time.sleep(0.05)
    out["orphan_ended"] = not running(orphan)
    if not out["orphan_ended"]:
        os.kill(orphan, signal.SIGKILL)

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    out["can_fork_with_a_thread"] = forking.can_fork("sim_vehicle")
    kids = Children(work, fork=True)
    kids.start("sim-vehicle", [sys.executable, "-m", "sim_vehicle", "--help"])
    out["with_a_thread"] = kids.launched["sim-vehicle"], kids.procs["sim-vehicle"].wait(10)
    stop.set()
    t.join()
    kids = Children(work, fork=True)
    kids.start("sim-vehicle", [sys.executable, "-m", "sim_vehicle", "--help"])
    out["alone"] = kids.launched["sim-vehicle"], kids.procs["sim-vehicle"].wait(10)
    out["help"] = "usage" in (work / "sim-vehicle.log").read_text()
    print()
    print(json.dumps(out))
''')


def _run(tmp_path: Path) -> tuple[dict[str, object], str]:
    script = tmp_path / "forks.py"
    script.write_text(SCRIPT)
    # one BLAS thread, as the launcher's environment has it (a BLAS pool is a thread: no fork)
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                       text=True, timeout=60, env=child_env())
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stdout


def test_a_forked_program_is_a_process_of_its_own(tmp_path: Path) -> None:
    out, stdout = _run(tmp_path)
    assert out["can_fork"] is True
    # exit codes: main's return, sys.exit(4), sys.exit("boom") -> 1, an exception -> 1
    assert (out["ok"], out["exit"], out["exitmsg"], out["raise"]) == (3, 4, 1, 1)
    ok = (tmp_path / "ok.log").read_text()
    assert "out-line" in ok and "err-line" in ok
    assert "parent's unflushed line" not in ok
    assert stdout.count("parent's unflushed line") == 1
    assert "boom" in (tmp_path / "exitmsg.log").read_text()
    raised = (tmp_path / "raise.log").read_text()
    assert "Traceback" in raised and "ValueError: bad thing" in raised
    state = json.loads((tmp_path / "state.json").read_text())
    assert state == {"sigterm_default": True, "parent_socket": "closed", "own_session": True,
                     "stdin": "/dev/null", "comm": "fake-program", "cpus": [out["core"]],
                     "argv": ["fake-program", "state"]}
    assert out["socket_kept_here"] is True
    # the parent's atexit callback ran once, in the parent, in none of its six children
    assert (tmp_path / "parent-atexit").read_text().split() == [str(out["pid"])]
    # a running child: wait(timeout) raises, poll is None; SIGTERM ends it (-15)
    assert (out["timeout"], out["poll_running"], out["terminated"]) == ("raised", None, -15)
    assert out["orphan_ended"] is True  # its parent SIGKILLed, it got SIGTERM


def test_a_process_with_a_second_thread_spawns_instead(tmp_path: Path) -> None:
    out, _ = _run(tmp_path)
    assert out["can_fork_with_a_thread"] is False
    assert out["with_a_thread"] == ["spawned", 0]
    assert out["alone"] == ["forked", 0]
    assert out["help"] is True


def test_a_thread_python_does_not_know_of_stops_the_fork(tmp_path: Path) -> None:
    """A kernel thread outside ``threading`` (as OpenBLAS's pool is: one a core at numpy's
    import unless OPENBLAS_NUM_THREADS=1) counts: a fork would copy none of them."""
    code = ("import _thread, threading, time; import groundstation.forking as f, "
            "sim_vehicle.__main__; before = f.can_fork('sim_vehicle'); "
            "_thread.start_new_thread(time.sleep, (5,)); time.sleep(0.2); "
            "print(before, threading.active_count(), f.threads(), f.can_fork('sim_vehicle'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60, env=child_env())
    assert r.stdout.split() == ["True", "1", "2", "False"], r.stdout + r.stderr


def test_entry_of_knows_only_the_programs_it_can_fork() -> None:
    assert entry_of([sys.executable, "-m", "sim_vehicle", "--lockstep"]) == (
        "sim_vehicle", ["--lockstep"])
    assert entry_of([sys.executable, "-m", "onboard"]) == ("onboard", [])
    assert entry_of([sys.executable, "-m", "groundstation", "scenario"]) is None
    assert entry_of(["/other/python", "-m", "onboard"]) is None  # another interpreter
    assert entry_of([sys.executable, "onboard"]) is None
