"""In-flight tick compute time (the autopilot's own TICK_US) beside the in-process bench.

    .venv/bin/python bench/inflight_tick.py [--scenarios square] [--controllers mpc,pid,lqr]
                                            [--flight-s 55]

For each controller, in one run (so the figures are comparable):

1. in process, ``bench/onboard_tick.py``'s figure: ``Autopilot.tick`` on the emulator's physics
   without sockets (take-off and hover, ``--flight-s``, by default as long as the square's 55 s
   in the air), compute time of every airborne tick of one flight (from 0.1 s after the take-off
   command), p50/p99/max;
2. the same in-process flight, the TICK_US and QP_US values the autopilot itself sent;
3. each scenario flown by ``groundstation.scenario.run_scenario`` (lockstep, ``report=False``,
   into a temporary directory): every TICK_US and QP_US NAMED_VALUE_FLOAT of the autopilot
   (sysid 1, compid 1) in its MCAP, while flying (after its "takeoff to" text, until
   "landed"/"disarmed"), p50/p99/max.

TICK_US goes out at ``TELEM_CTL_HZ`` (vehicle time), each value the slowest tick since the
previous one; the scenario runner and the in-process flight here set 100 Hz, every tick. The
script measures which every-Nth tick it is from the recording (spacing of the samples'
``time_boot_ms`` against the loop period) and prints it. Row 1 is the loop's own timing of the
tick, rows 2 and 3 what the autopilot reports (its TICK_US also counts the telemetry part).
QP_US is the QP solve time of the last MPC step (the three axes summed), sent with the same
telemetry (0 for controllers without a QP).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from groundstation.logio import read_messages
from groundstation.scenario import FlightFailed, RunOptions, run_scenario
from onboard.process import parse_args as onboard_args
from qball_common.ids import AUTOPILOT_COMPID, VEHICLE_SYSID

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mpc_solve import _quiet  # noqa: E402
from onboard_tick import in_process  # noqa: E402

AUTOPILOT = (VEHICLE_SYSID, AUTOPILOT_COMPID)
NAMES = ("TICK_US", "QP_US")


def flight_samples(mcap: str | Path) -> dict[str, np.ndarray]:
    """TICK_US / QP_US values and their ``time_boot_ms`` of the autopilot while flying.

    "Flying" is in file order: after a STATUSTEXT "takeoff to ..." of the autopilot and
    before its "landed" or "disarmed ..." (the state the in-process bench selects as well).
    Returns ``{"TICK_US": values, "TICK_US_ms": times, "QP_US": ..., "QP_US_ms": ...}``.
    """
    src = f"/mavlink/{AUTOPILOT[0]}/{AUTOPILOT[1]}/"
    want = {src + "STATUSTEXT"} | {f"{src}NAMED_VALUE_FLOAT/{n}" for n in NAMES}
    out: dict[str, list[float]] = {k: [] for n in NAMES for k in (n, n + "_ms")}
    flying = False
    for topic, _log_ns, _seq, d in read_messages(mcap, where=lambda t: t in want):
        if topic.endswith("/STATUSTEXT"):
            text = str(d["text"])
            if text.startswith("takeoff to"):
                flying = True
            elif text == "landed" or text.startswith("disarmed"):
                flying = False
            continue
        if flying:
            name = topic.rsplit("/", 1)[1]
            out[name].append(float(d["value"]))
            out[name + "_ms"].append(float(d["time_boot_ms"]))
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


def _stats(v: np.ndarray) -> tuple[str, str, str]:
    if not len(v) or not np.any(v > 0):
        return "-", "-", "-"
    return (f"{np.median(v):.0f}", f"{np.percentile(v, 99):.0f}", f"{np.max(v):.0f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="square")
    ap.add_argument("--controllers", default="mpc,pid,lqr")
    ap.add_argument("--flight-s", type=float, default=55.0,
                    help="in-process take-off + hover (s); default: the square's time flying")
    ns = ap.parse_args(argv)
    scenarios = [s for s in ns.scenarios.split(",") if s]
    ctrls = [c for c in ns.controllers.split(",") if c]
    rate_hz = onboard_args([]).rate_hz  # the runner starts onboard with its default rate
    rows, every_n, failed = [], set(), []
    with tempfile.TemporaryDirectory(prefix="bench-inflight-") as tmp:
        for ctrl in ctrls:
            r = _quiet(in_process, ctrl, "auto", ns.flight_s, 1)
            tel = r["telemetry"]
            rows.append((ctrl, "in process, onboard_tick.py", "every airborne tick", r["ticks"],
                         (f"{r['median']:.0f}", f"{r['p99']:.0f}", f"{r['max']:.0f}"),
                         ("-", "-", "-"), r["p99"]))
            rows.append((ctrl, "in process, TICK_US sent", "telemetry", len(tel["TICK_US"]),
                         _stats(tel["TICK_US"]), _stats(tel["QP_US"]),
                         float(np.percentile(tel["TICK_US"], 99))))
            for sc in scenarios:
                try:
                    res = run_scenario(sc, RunOptions(controller=ctrl, out_dir=Path(tmp),
                                                      report=False))
                except FlightFailed as exc:
                    res = exc.result
                    failed.append(f"{sc}/{ctrl}: {str(exc).split(' (log')[0]}")
                fs = flight_samples(res["mcap_path"])
                ms = fs["TICK_US_ms"]
                if len(ms) > 1:
                    every_n.add(int(round(np.median(np.diff(ms)) / (1000.0 / rate_hz))))
                rows.append((ctrl, f"in flight, {sc} (lockstep)", "telemetry",
                             len(fs["TICK_US"]), _stats(fs["TICK_US"]), _stats(fs["QP_US"]),
                             float(np.percentile(fs["TICK_US"], 99)) if len(ms) else np.nan))
                print(f"{sc} with {ctrl}: {len(ms)} TICK_US samples while flying, "
                      f"{res.get('speed_x_realtime') or 0:.1f}x real time", file=sys.stderr,
                      flush=True)
    if not every_n:
        how, sampled = "no TICK_US samples in flight", "-"
    elif every_n == {1}:
        how, sampled = "sent every tick", "each tick"
    else:
        nn = "/".join(str(n) for n in sorted(every_n))
        how = (f"sent every {nn}th tick of the {rate_hz:g} Hz loop, each value the slowest "
               f"tick since the last")
        sampled = f"slowest of {nn} ticks"
    print(f"## Tick compute time, in process and in flight (one run; TICK_US {how})\n")
    print("| controller | source | sample | samples | tick p50 us | tick p99 us | tick max us |"
          " QP_US p50 | QP_US p99 | QP_US max | p99 / in-process TICK_US |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    base: dict[str, float] = {}
    for ctrl, source, kind, n, tick, qp, p99 in rows:
        ratio = ""
        if kind == "telemetry":
            kind = sampled
            base.setdefault(ctrl, p99)
            ratio = f"{p99 / base[ctrl]:.2f}"
        else:
            kind = "each tick"
        print(f"| {ctrl} | {source} | {kind} | {n} | {' | '.join(tick)} | {' | '.join(qp)} |"
              f" {ratio} |")
    print(f"\nload average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for f in failed:
        print(f"FAILED flight: {f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
