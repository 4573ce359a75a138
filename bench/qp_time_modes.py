"""Where the modes of the QP-time and tick-time histograms come from (issue 15).

    .venv/bin/python bench/qp_time_modes.py [--mcap FILE ...] [--solver auto] [--flight-s 60]

Part 1, in process (no sockets): ``Autopilot.tick`` on the emulator's physics flies the
square as ``gcs scenario run square`` does (take-off at 5 s to 0.8 m, GUIDED corners (1, 0),
(1, 1), (0, 1), (0, 0) at 20, 30, 40, 50 s), every control tick timed. Each tick is put in one
class by what it did: ``outer`` (the three MPC steps ran), ``telem`` (the TELEM_RATE_HZ
telemetry went out, one tick after an outer step), ``inner`` (attitude loop and mixer only).
For the outer ticks, per axis: the solver path (``solver_name``), QP time, iterations, how
many constraint rows were active; and a garbage collection inside the tick (``gc.callbacks``)
is counted apart. Prints the p50/p99 of each class and the QP_US as the telemetry reports it
(sum of the axes' solve times).

Part 2, each ``--mcap`` (a scenario recording): the autopilot's QP_US, TICK_US and OUT_US
(the time of the ticks that ran the MPC steps, the same measurement as their TICK_US), their
percentiles and fullest histogram bins, and how many TICK_US samples fall in OUT_US's band.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from onboard.core import Autopilot, Now, TickInputs
from onboard.params import ParamStore
from qball_common.constants import enum_index
from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
CORNERS = ((20.0, 1.0, 0.0), (30.0, 1.0, 1.0), (40.0, 0.0, 1.0), (50.0, 0.0, 0.0))


def _ground(msg: Any) -> Any:
    return mavlink.MAVLink(None).parse_buffer(msg.pack(_GCS))[0]


def _cmd(cmd: int, *p: float) -> Any:
    q = list(p) + [0.0] * (7 - len(p))
    return _ground(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *q))


def _setpoint(t_s: float, n: float, e: float) -> Any:
    mask = 0b0000_1111_1111_1000  # position only
    return _ground(mavlink.MAVLink_set_position_target_local_ned_message(
        int(t_s * 1000), 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, n, e, -0.8,
        0, 0, 0, 0, 0, 0, 0, 0))


def _pct(v: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(v, q)) if len(v) else math.nan


def in_process(solver: str, flight_s: float) -> None:
    sim = Simulator(VehicleParams.load().replace(payload_kg=0.0), seed=1)
    ap = Autopilot(ParamStore({"MDL_PAYLOAD_KG": 0.0, "TELEM_CTL_HZ": 100.0,
                               "MPC_SOLVER": enum_index("MPC_SOLVER", solver)}))
    gc_s: list[float] = []
    gc_t0 = [0.0]

    def _gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            gc_t0[0] = time.perf_counter()
        else:
            gc_s.append(time.perf_counter() - gc_t0[0])

    gc.callbacks.append(_gc)
    rows: dict[str, list[float]] = {"outer": [], "telem": [], "telem+horizon": [], "inner": [],
                                    "gc": []}
    update_us: dict[str, list[float]] = {}
    wrapped: set[int] = set()  # the controllers are built at the take-off, wrapped then

    def _wrap() -> None:
        for axis, ctrl in ap.stack.controllers.items():
            if id(ctrl) in wrapped:
                continue
            wrapped.add(id(ctrl))
            inner_update = ctrl.update

            def timed(t_s: float, y: float, ref: Any, _f: Any = inner_update,
                      _axis: str = axis) -> Any:
                t0 = time.perf_counter()
                cmd = _f(t_s, y, ref)
                update_us.setdefault(_axis, []).append((time.perf_counter() - t0) * 1e6)
                return cmd

            setattr(ctrl, "update", timed)  # noqa: B010  (an instance attribute, for timing)
    qp_us: list[float] = []
    axis_rows: dict[str, list[tuple[str, float, int, int]]] = {}
    n = int(round(flight_s * 100))
    for k in range(n):
        f = sim.sensors()
        t = f.t_s
        mocap = [] if f.mocap is None else [(f.mocap.capture_t_s, np.array(f.mocap.pos_ned_m),
                                             np.array(f.mocap.quat))]
        ground: list[Any] = []
        if k == 50:
            ground = [_cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)]
        elif k == 500:  # take off at 5 s
            ground = [_cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.8)]
        elif k == 1900:
            ground = [_cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)]  # GUIDED
        if k >= 1900 and k % 10 == 0:  # a 10 Hz set-point stream, the corner of the time
            corner = [c for c in CORNERS if t + 1e-9 >= c[0]]
            n_m, e_m = (corner[-1][1], corner[-1][2]) if corner else (0.0, 0.0)
            ground.append(_setpoint(t, n_m, e_m))
        inp = TickInputs(gyro_rad_s=np.array(f.imu.gyro_frd_rad_s), mocap=mocap,
                         accel_m_s2=np.array(f.imu.accel_frd_m_s2),
                         battery_v=f.battery.voltage_v, ground=ground)
        n_gc = len(gc_s)
        telem_before = ap.telemetry._next_telem_s
        slow_before = ap.telemetry._next_slow_s
        if ap.flying:
            _wrap()
        t0 = time.perf_counter()
        out = ap.tick(Now(t, t), inp)
        dt_us = (time.perf_counter() - t0) * 1e6
        if ap.flying and t > 5.6:  # airborne, past the tick that builds the controllers
            if len(gc_s) > n_gc:
                rows["gc"].append(dt_us)
            elif ap.stack.outer_ran:
                rows["outer"].append(dt_us)
                qp_us.append(ap.stack.qp_us)
                for axis, cmd in ap.stack.last_cmd.items():
                    sol = cmd.solution
                    if sol is not None:
                        name = getattr(ap.stack.controllers[axis], "solver_name", "?")
                        axis_rows.setdefault(axis, []).append(
                            (name, sol.solve_time_s * 1e6, sol.iterations, len(sol.active_set)))
            elif ap.telemetry._next_slow_s != slow_before:
                rows["telem+horizon"].append(dt_us)
            elif ap.telemetry._next_telem_s != telem_before:
                rows["telem"].append(dt_us)
            else:
                rows["inner"].append(dt_us)
        assert out.duty is not None
        d0, d1, d2, d3 = (float(d) for d in out.duty)
        sim.step(ActuatorCommand((d0, d1, d2, d3), out.servo, out.armed))
    gc.callbacks.remove(_gc)
    print(f"## In process: square by GUIDED set-points, solver {solver}, "
          f"end at n {sim.truth.pos_ned_m[0]:.2f} e {sim.truth.pos_ned_m[1]:.2f} "
          f"alt {sim.truth.alt_m:.2f} m\n")
    print("| tick class | ticks | p50 us | p90 us | p99 us | max us |")
    print("|---|---|---|---|---|---|")
    for name, v in rows.items():
        print(f"| {name} | {len(v)} | {_pct(v, 50):.0f} | {_pct(v, 90):.0f} | {_pct(v, 99):.0f} "
              f"| {max(v) if v else math.nan:.0f} |")
    print(f"\ngc inside a tick: {len(rows['gc'])} ticks; collections "
          f"{len(gc_s)}, p50 {_pct(np.array(gc_s) * 1e6, 50):.0f} us, "
          f"max {max(gc_s, default=0) * 1e6:.0f} us")
    print(f"\nQP_US (sum of the axes) over {len(qp_us)} outer steps: p50 {_pct(qp_us, 50):.0f}, "
          f"p99 {_pct(qp_us, 99):.0f}, max {max(qp_us, default=math.nan):.0f} us\n")
    print("| axis | solver path | steps | QP p50 us | QP p99 us | iterations "
          "| active rows (share > 0) | update p50 us (QP included) |")
    print("|---|---|---|---|---|---|---|---|")
    for axis, r in axis_rows.items():
        names = sorted({x[0] for x in r})
        tq = [x[1] for x in r]
        its = sorted({x[2] for x in r})
        act = np.array([x[3] for x in r])
        print(f"| {axis} | {','.join(names)} | {len(r)} | {_pct(tq, 50):.1f} | {_pct(tq, 99):.1f} "
              f"| {its} | {act.max()} ({100 * np.mean(act > 0):.0f} %) "
              f"| {_pct(update_us.get(axis, []), 50):.1f} |")


def from_mcap(path: Path) -> None:
    from groundstation.logio import read_messages

    d: dict[str, list[tuple[int, float]]] = {"QP_US": [], "TICK_US": [], "OUT_US": []}
    for topic, _lt, _seq, fields in read_messages(
            path, where=lambda tp: tp.startswith("/mavlink/1/1/NAMED_VALUE_FLOAT/")):
        name = topic.rsplit("/", 1)[1]
        if name in d and fields["value"] is not None:
            d[name].append((int(fields["time_boot_ms"]), float(fields["value"])))
    print(f"\n## {path.name}\n")
    print("| signal | samples (> 0) | p50 us | p90 us | p99 us | max us | fullest of 50 bins "
          "(range to p99.5) |")
    print("|---|---|---|---|---|---|---|")
    vals: dict[str, np.ndarray] = {}
    for name, rows in d.items():
        v = np.array([x for _t, x in rows])
        v = v[v > 0]
        vals[name] = v
        if not len(v):
            print(f"| {name} | 0 | | | | | |")
            continue
        counts, edges = np.histogram(np.minimum(v, np.percentile(v, 99.5)), bins=50)
        top = np.argsort(counts)[::-1][:3]
        bins = ", ".join(f"{edges[i]:.0f}-{edges[i + 1]:.0f}: {counts[i]}" for i in top)
        print(f"| {name} | {len(v)} | {_pct(v, 50):.0f} | {_pct(v, 90):.0f} | {_pct(v, 99):.0f} "
              f"| {v.max():.0f} | {bins} |")
    tick, out = vals["TICK_US"], vals["OUT_US"]
    if len(tick) and len(out):
        lo, hi = np.percentile(out, [10, 90])
        band = int(np.sum((tick >= lo) & (tick <= hi)))
        print(f"\nTICK_US samples within OUT_US's p10-p90 ({lo:.0f}-{hi:.0f} us): {band} "
              f"({len(out)} outer-step ticks, {len(tick) - len(out)} others); TICK_US p50 of "
              f"all {_pct(tick, 50):.0f} us")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mcap", type=Path, action="append", default=[])
    ap.add_argument("--solver", default="auto")
    ap.add_argument("--flight-s", type=float, default=60.0)
    ap.add_argument("--skip-in-process", action="store_true")
    ns = ap.parse_args(argv)
    if not ns.skip_in_process:
        in_process(ns.solver, ns.flight_s)
    for p in ns.mcap:
        from_mcap(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
