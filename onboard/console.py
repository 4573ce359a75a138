"""What the ``onboard`` process tells its operator: the start line (what it runs and listens
on), the exit line (why it stopped and what it did) and the real-time lateness log.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING

from onboard.control.mpc import resolve_solver_name
from qball_common.constants import CONSTRAINT_POLICIES, CONTROLLERS, SOLVERS
from qball_common.link import UdpLink

if TYPE_CHECKING:
    from onboard.process import OnboardProcess

__all__ = ["exit_line", "start_line", "write_lateness_log"]


def start_line(proc: OnboardProcess) -> str:
    """What the process runs: mode, links, controller and solver, loop rates (one line)."""
    p = proc.core.params
    ctrl = p.choice("CTRL_TYPE", CONTROLLERS)
    if ctrl.startswith("mpc"):
        solver = p.choice("MPC_SOLVER", SOLVERS)
        policy = p.choice("MPC_CON_POL", CONSTRAINT_POLICIES)
        resolved = resolve_solver_name(solver, policy)
        qp = f"solver {solver}" + (f" ({resolved})" if resolved != solver else "")
    else:
        qp = "no QP"
    ground = ", ".join(_describe_link(g) for g in proc.gcs)
    mode = "lockstep" if proc.opts.lockstep else "real time"
    return (f"onboard: {mode}, vehicle {_describe_link(proc.sim)}, ground {ground}; "
            f"controller {ctrl}, {qp}; loop {proc.opts.rate_hz:g} Hz, "
            f"outer {1.0 / p['MPC_TS_S']:g} Hz (MPC_TS_S {p['MPC_TS_S']:g} s)")


def exit_line(proc: OnboardProcess) -> str:
    """Why the loop stopped and what it did (one line)."""
    wall_s = time.monotonic() - proc._wall_start if proc._wall_start is not None else 0.0
    ticks = proc.core.counters["ticks"]
    if proc.opts.lockstep:
        timing = "lockstep (no deadlines)"
    else:
        late = sorted(proc.lateness_us)
        p99 = late[int(0.99 * (len(late) - 1))] if late else math.nan
        timing = (f"{proc.overruns} missed deadlines (late > 1 period), "
                  f"lateness p99 {p99:.0f} us")
    return (f"onboard: stopped ({proc.stop_reason or 'loop ended'}) after {ticks} control "
            f"ticks, {wall_s:.1f} s wall, vehicle t={proc._vehicle_s:.2f} s; {timing}")


def _describe_link(link: UdpLink) -> str:
    """``udpout:HOST:PORT`` with the local port it sends from, or ``udpin:HOST:PORT``."""
    ep = link.endpoint
    return str(ep) if ep.scheme == "udpin" else f"{ep} (from port {link.local_port})"


def write_lateness_log(proc: OnboardProcess, path: str) -> None:
    """One line per kept real-time tick: its start (monotonic ns) and its lateness (us)."""
    try:
        with open(path, "w") as f:
            for t_ns, late in zip(proc.tick_ns, proc.lateness_us, strict=True):
                f.write(f"{t_ns} {late:.1f}\n")
    except OSError as exc:
        print(f"onboard: --lateness-log {path}: {exc}", file=sys.stderr)
