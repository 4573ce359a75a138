"""Benchmark of the onboard autopilot's tick (issue 4).

Part 1, in process: ``Autopilot.tick`` (both parts, telemetry included) on the emulator's
physics (no sockets), take-off to 0.8 m and hover, once per controller and QP solver. The
headline figures are raw percentiles (p50, p99, max) of the compute time of every airborne
tick of ONE flight (from 0.1 s after the take-off command, i.e. without the tick that builds
the controllers), and the same over the MPC-step ticks alone (every ``MPC_TS_S``):
preemption, garbage collection and cold caches stay in. Beside them, clearly named, "p99
min-of-N": the deterministic flight is flown ``--repeat`` times, each tick keeps its fastest
flight, and the p99 is taken over those minima (the cost when nothing interferes, which is not
what the control loop sees). ``bench/inflight_tick.py`` puts these beside the autopilot's own
TICK_US telemetry of real flights.

Part 2, real time: ``sim-vehicle --realtime`` and the onboard loop (``OnboardProcess`` in its
own interpreter, ``--realtime``) at 100, 250 and 500 Hz, this script as the ground station
(arm, take off, hover). Lateness of each tick against its absolute deadline (p50/p99/max),
overruns (a tick later than one period), tick compute time p99, and the onboard process's
peak RSS (``getrusage`` in that process).

Targets (issue 4): tick p99 (one flight) <= 300 us with the default MPC; 100 Hz lateness p99
<= 1 ms; peak RSS <= 150 MB. Prints Markdown tables. ``--rt-seconds`` shortens the real-time
runs (issue: 30).

    .venv/bin/python bench/onboard_tick.py [--flight-s 10] [--repeat 3] [--skip-rt]
                                           [--rt-seconds 10] [--rates 100,250,500]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.client import GroundClient
from groundstation.launch import end_processes
from onboard.core import Autopilot, Now, TickInputs
from onboard.params import ParamStore
from qball_common.constants import CONTROLLERS, SOLVERS, enum_index
from qball_common.link import UdpLink, free_udp_port, mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mpc_solve import _quiet  # noqa: E402  (one copy: fd 1 on /dev/null while OSQP prints)

_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _ground(msg: object) -> object:
    return mavlink.MAVLink(None).parse_buffer(msg.pack(_GCS))[0]  # type: ignore[attr-defined]


def _cmd(cmd: int, *p: float) -> object:
    q = list(p) + [0.0] * (7 - len(p))
    return _ground(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *q))


def in_process(controller: str, solver: str, flight_s: float, repeat: int = 1) -> dict[str, Any]:
    """Tick compute times (us) over an in-process take-off and hover.

    Headline (``median``, ``p99``, ``max``, ``mpc_*``): every airborne tick of the first
    flight. The flight is deterministic (seeded); with ``repeat`` > 1 it is flown again and
    ``p99_min`` is the p99 over each tick's fastest flight (NaN for one flight). ``telemetry``
    holds the TICK_US and QP_US values the autopilot itself sent in the first flight.
    """
    passes = [_flight(controller, solver, flight_s) for _ in range(max(1, repeat))]
    a, m = passes[0].times_us, passes[0].mpc_times_us
    if not len(m):
        m = np.array([math.nan])
    p99_min = (float(np.percentile(np.min([p.times_us for p in passes], axis=0), 99))
               if len(passes) > 1 else math.nan)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mpc_median": float(np.median(m)),
            "mpc_p99": float(np.percentile(m, 99)), "p99_min": p99_min, "ticks": len(a),
            "alt_m": passes[0].alt_m, "telemetry": passes[0].telemetry}


@dataclasses.dataclass(frozen=True, slots=True)
class Flight:
    """One in-process flight: per-tick compute times and what the autopilot reported."""

    times_us: np.ndarray  # every airborne tick, from 0.1 s after the take-off command
    mpc_times_us: np.ndarray  # the ticks of those that ran an MPC step
    alt_m: float  # truth altitude at the end
    telemetry: dict[str, np.ndarray]  # TICK_US / QP_US sent while flying (as in a log)


def _flight(controller: str, solver: str, flight_s: float) -> Flight:
    sim = Simulator(VehicleParams.load().replace(payload_kg=0.0), seed=1)
    # TELEM_CTL_HZ 100 as the scenario runner has it: TICK_US of every tick, comparable
    ap = Autopilot(ParamStore({"MDL_PAYLOAD_KG": 0.0, "TELEM_CTL_HZ": 100.0,
                               "CTRL_TYPE": enum_index("CTRL_TYPE", controller),
                               "MPC_SOLVER": enum_index("MPC_SOLVER", solver)}))
    pending = [_cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
               _cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.8)]
    ts_s = ap.params["MPC_TS_S"]
    times, mpc_times = [], []
    telem: dict[str, list[float]] = {"TICK_US": [], "QP_US": []}
    n = int(round((0.5 + flight_s) * 100))
    for k in range(n):
        f = sim.sensors()
        mocap = [] if f.mocap is None else [(f.mocap.capture_t_s, np.array(f.mocap.pos_ned_m),
                                             np.array(f.mocap.quat))]
        ground = pending if k == 50 else []
        inp = TickInputs(gyro_rad_s=np.array(f.imu.gyro_frd_rad_s), mocap=mocap,
                         battery_v=f.battery.voltage_v, ground=ground)
        flying_before = ap.flying
        t0 = time.perf_counter()
        out = ap.tick(Now(f.t_s, f.t_s), inp)
        dt_us = (time.perf_counter() - t0) * 1e6
        if ap.flying and k > 60:  # airborne, past the one-off controller build
            times.append(dt_us)
            if abs(f.t_s / ts_s - round(f.t_s / ts_s)) < 1e-6:
                mpc_times.append(dt_us)
        if flying_before:  # the samples a log shows after the "takeoff" text (build included)
            for msg in out.to_ground:
                if msg.get_type() == "NAMED_VALUE_FLOAT":
                    name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
                    name = name.rstrip("\x00")
                    if name in telem:
                        telem[name].append(float(msg.value))
        assert out.duty is not None
        d0, d1, d2, d3 = (float(d) for d in out.duty)
        sim.step(ActuatorCommand((d0, d1, d2, d3), out.servo, out.armed))
    return Flight(np.array(times), np.array(mpc_times), sim.truth.alt_m,
                  {k: np.array(v) for k, v in telem.items()})


CHILD = r"""
import json, resource, sys, time
import numpy as np
from onboard.process import OnboardProcess, Options
from onboard.params import ParamStore
opts = Options(sys.argv[1], (sys.argv[2],), float(sys.argv[3]), False, None, float(sys.argv[4]))
proc = OnboardProcess(opts, ParamStore({"MDL_PAYLOAD_KG": 0.0}))
if len(sys.argv) > 5:  # --rt-priority N as onboard's main() applies it
    import os
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[5])))
tick, times = proc.core.tick_control, []  # the part of a tick the actuators wait for
def timed(now, inputs):
    t0 = time.perf_counter()
    out = tick(now, inputs)
    if inputs.gyro_rad_s is not None and proc.core.flying:
        times.append((time.perf_counter() - t0) * 1e6)
    return out
proc.core.tick_control = timed
proc.run()
late = np.array(list(proc.lateness_us)[int(float(sys.argv[3])):])  # skip the first second
print(json.dumps({"late_p50": float(np.percentile(late, 50)),
                  "late_p99": float(np.percentile(late, 99)),
                  "late_max": float(late.max()), "overruns": proc.overruns,
                  "ticks": len(proc.lateness_us),
                  "tick_p99": float(np.percentile(times, 99)) if times else float("nan"),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def realtime(rate_hz: float, seconds: float, rt_priority: int | None = None) -> dict[str, float]:
    """One real-time run with the ground in this process; the onboard's own statistics."""
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    work = Path(tempfile.mkdtemp(prefix="bench-onboard-"))
    py = sys.executable
    procs: list[subprocess.Popen[bytes]] = []
    link = UdpLink(f"udpin:127.0.0.1:{gcs_port}", 255, 190)
    try:
        with open(work / "sim.log", "wb") as log:
            procs.append(subprocess.Popen(
                [py, "-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{sim_port}", "--realtime",
                 "--rate-hz", str(rate_hz), "--payload-kg", "0"],
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        onb = subprocess.Popen(
            [py, "-c", CHILD, f"udpout:127.0.0.1:{sim_port}", f"udpout:127.0.0.1:{gcs_port}",
             str(rate_hz), str(seconds), *([] if rt_priority is None else [str(rt_priority)])],
            stdout=subprocess.PIPE, stderr=open(work / "onboard.log", "wb"), start_new_session=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        procs.append(onb)
        link.open()
        client = GroundClient(link, timeout_s=0.5, retries=6)
        client.wait_heartbeat(15.0)
        client.spin(1.0)
        client.arm_when_ready()
        client.takeoff(0.8)
        while onb.poll() is None:
            client.pump(0.05)
        out = onb.stdout.read().decode() if onb.stdout else ""
        pos = client.position_ned()
        line = [x for x in out.splitlines() if x.startswith("{")]
        if not line:
            raise RuntimeError(f"onboard child printed no result; see {work}")
        res = json.loads(line[-1])
        res["alt_m"] = pos[2] if pos else math.nan
        return res
    finally:
        end_processes(procs)
        link.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flight-s", type=float, default=10.0, help="in-process flight per row (s)")
    ap.add_argument("--rt-seconds", type=float, default=10.0, help="each real-time run (s)")
    ap.add_argument("--rates", default="100,250,500", help="real-time loop rates Hz")
    ap.add_argument("--skip-rt", action="store_true", help="in-process part only")
    ap.add_argument("--repeat", type=int, default=3,
                    help="in-process flights per row: the headline is the first flight's; "
                         "the 'p99 min-of-N' column keeps each tick's fastest of N flights")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="also fly each rate under SCHED_FIFO priority N (onboard --rt-priority)")
    ns = ap.parse_args()
    rows = [("mpc", s) for s in SOLVERS] + [(c, "auto") for c in CONTROLLERS if c != "mpc"]
    n = ns.repeat
    print(f"## Tick compute time in process ({ns.flight_s:g} s take-off + hover, 100 Hz; "
          f"p50/p99/max over every airborne tick of one flight; p99 min-of-{n}: each tick's "
          f"fastest of {n} flights)\n")
    print(f"| controller | solver | ticks | p50 us | p99 us | max us | p99 min-of-{n} us | "
          "MPC-step p50 us | MPC-step p99 us | p99 / default |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    base = None
    for ctrl, solver in rows:
        r = _quiet(in_process, ctrl, solver, ns.flight_s, n)
        base = base or r["p99"]
        p99_min = "-" if math.isnan(r["p99_min"]) else f"{r['p99_min']:.0f}"
        print(f"| {ctrl} | {solver} | {r['ticks']} | {r['median']:.0f} | {r['p99']:.0f} | "
              f"{r['max']:.0f} | {p99_min} | {r['mpc_median']:.0f} | {r['mpc_p99']:.0f} | "
              f"{r['p99'] / base:.2f} |", flush=True)
        if (ctrl, solver) == ("mpc", "auto"):
            first = r
    print(f"\nissue 4 in process: default MPC tick p99 {first['p99']:.0f} us over one flight "
          f"({'met' if first['p99'] <= 300 else 'NOT met'}: <= 300 us); "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if ns.skip_rt:
        return
    print(f"\n## Real time ({ns.rt_seconds:g} s per rate; default MPC; first second skipped)\n")
    print("| rate Hz | scheduling | ticks | lateness p50 us | p99 us | max us | overruns | "
          "tick p99 us | peak RSS MB | alt at end m |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    prios = [None] if ns.rt_priority is None else [None, ns.rt_priority]
    for rate in (float(x) for x in ns.rates.split(",")):
        for prio in prios:  # alternating, so load drifts hit both alike
            r = realtime(rate, ns.rt_seconds, prio)
            sched = "normal" if prio is None else f"FIFO {prio}"
            print(f"| {rate:g} | {sched} | {r['ticks']} | {r['late_p50']:.0f} | "
                  f"{r['late_p99']:.0f} | {r['late_max']:.0f} | {r['overruns']} | "
                  f"{r['tick_p99']:.0f} | {r['rss_mb']:.0f} | {r['alt_m']:.3f} |", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
