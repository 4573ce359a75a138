"""The ``onboard`` command line: its flags, their checks (a bad value is one argparse error,
exit 2) and the :class:`Options` the process runs with.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

from qball_common.cli_args import add_clock_mode
from qball_common.link import EndpointError, parse_endpoint
from qball_common.signing import SigningKeyError, load_key

__all__ = ["LATENESS_KEEP", "Options", "parse_args"]

LATENESS_KEEP = 500_000  # real-time ticks whose lateness is kept


@dataclasses.dataclass(frozen=True, slots=True)
class Options:
    sim_link: str
    gcs_links: tuple[str, ...]
    rate_hz: float
    lockstep: bool
    params: str | None
    duration_s: float | None = None
    signing_key: str | None = None  # key file: MAVLink 2 signing on the ground links
    rt_priority: int | None = None  # real time: SCHED_FIFO priority of the loop (1..99)
    rt_guard_us: float | None = None  # real time: spin before a deadline (None: measured)
    lateness_log: str | None = None  # real time: write "tick_ns late_us" lines here at exit
    stock_gcs_links: tuple[str, ...] = ()  # ground links without the emulator's truth


def parse_args(argv: Sequence[str] | None = None) -> Options:
    ap = argparse.ArgumentParser(prog="onboard", description="Qball-X4 MPC autopilot (MAVLink)")
    ap.add_argument("--sim-link", default="udpout:127.0.0.1:14560",
                    help="link to the vehicle (HIL), e.g. udpout:127.0.0.1:14560")
    ap.add_argument("--gcs-link", action="append", default=None,
                    help="link to a ground station (repeatable), e.g. udpout:127.0.0.1:14550")
    ap.add_argument("--rate-hz", type=float, default=100.0,
                    help="control loop rate Hz (default 100)")
    add_clock_mode(ap, lockstep_help="tick once per emulator frame (default)",
                   realtime_help="tick on wall-clock deadlines with the latest sensors")
    ap.add_argument("--stock-gcs-link", action="append", default=None, metavar="ENDPOINT",
                    help="link to a third-party ground station (repeatable; MAVSDK, MAVProxy, "
                         "QGC): the emulator's truth (compid 25 telemetry) is not sent on it, "
                         "only its parameter replies, command ACKs and texts")
    ap.add_argument("--params", default=None, help="TOML file of parameter values")
    ap.add_argument("--duration-s", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing key file (mode 0600) for the ground links")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="real time: run the loop under SCHED_FIFO priority N (1..99; needs "
                         "root or CAP_SYS_NICE): other processes no longer delay its deadlines")
    ap.add_argument("--rt-guard-us", type=float, default=None, metavar="US",
                    help="real time: spin the last US microseconds before each deadline instead "
                         "of sleeping (default: measured, 1.5 x the p99 wake-up delay, "
                         "100 us .. a quarter period)")
    ap.add_argument("--lateness-log", default=None, metavar="FILE",
                    help="real time: at exit write one line per tick: start (monotonic ns) "
                         f"and lateness (us), the last {LATENESS_KEEP} ticks")
    ns = ap.parse_args(argv)
    if ns.rt_guard_us is not None and not (math.isfinite(ns.rt_guard_us)
                                           and 0.0 <= ns.rt_guard_us <= 100_000.0):
        ap.error(f"--rt-guard-us {ns.rt_guard_us}: must be within 0..100000")
    if ns.rt_priority is not None:
        if ns.lockstep:
            ap.error("--rt-priority: only with --realtime (lockstep has no deadlines)")
        if not 1 <= ns.rt_priority <= 99:
            ap.error(f"--rt-priority {ns.rt_priority}: must be within 1..99")
    if ns.signing_key is not None:
        try:
            load_key(ns.signing_key)
        except SigningKeyError as exc:
            ap.error(f"--signing-key: {exc}")
    stock = tuple(ns.stock_gcs_link or ())
    gcs = tuple(ns.gcs_link or ([] if stock else ["udpout:127.0.0.1:14550"]))
    try:
        parse_endpoint(ns.sim_link)
        for g in (*gcs, *stock):
            parse_endpoint(g)
    except EndpointError as exc:
        ap.error(str(exc))
    if not (math.isfinite(ns.rate_hz) and 10.0 <= ns.rate_hz <= 1000.0):
        ap.error(f"--rate-hz {ns.rate_hz}: must be within 10..1000")
    if ns.params is not None and not Path(ns.params).is_file():
        ap.error(f"--params {ns.params}: no such file")
    return Options(ns.sim_link, gcs, ns.rate_hz, ns.lockstep, ns.params, ns.duration_s,
                   ns.signing_key, ns.rt_priority, ns.rt_guard_us, ns.lateness_log, stock)
