"""``sim-vehicle`` / ``python -m sim_vehicle``: the Qball-X4 HIL emulator process."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from qball_common.cli_args import add_clock_mode
from qball_common.link import PortInUseError, endpoint_arg
from qball_common.quick_exit import quick_exit


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return v


def _payload(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} outside 0..1 kg")
    return v


_endpoint = endpoint_arg(argparse.ArgumentTypeError)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sim-vehicle",
        description="Qball-X4 vehicle emulator: a MAVLink HIL simulator (lockstep by default).",
        allow_abbrev=False,
    )
    ap.add_argument("--link", type=_endpoint, default="udpin:127.0.0.1:14560",
                    help="HIL endpoint (default udpin:127.0.0.1:14560)")
    add_clock_mode(ap,
                   lockstep_help="advance one frame per matching HIL_ACTUATOR_CONTROLS (default)",
                   realtime_help="pace by the wall clock times --speed")
    ap.add_argument("--rate-hz", type=_positive, default=100.0, help="frame rate (default 100)")
    ap.add_argument("--truth-hz", type=_positive, default=50.0,
                    help="rate of the truth messages HIL_STATE_QUATERNION, LOCAL_POSITION_NED "
                         "and ATTITUDE, Hz (default 50; at most --rate-hz)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument("--payload-kg", type=_payload, default=None,
                    help="payload mass, kg (default from the params file: 0.3)")
    ap.add_argument("--params", default=None, metavar="FILE", help="vehicle parameter TOML")
    ap.add_argument("--hold", action="store_true",
                    help="lockstep: hold time at 0 until the SIM_HOLD parameter is set to 0 "
                         "(configure, then run: deterministic start)")
    ap.add_argument("--speed", type=_positive, default=None,
                    help="x real time (real time: default 1; lockstep: cap, default none)")
    return ap


class _Stopped(BaseException):
    """SIGTERM or SIGINT while the loop runs (a BaseException: no handler of bad input takes it)."""


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sim_vehicle.hil import HilConfig, HilServer

    try:
        config = HilConfig(link=args.link, lockstep=args.lockstep, rate_hz=args.rate_hz,
                           seed=args.seed, payload_kg=args.payload_kg,
                           params_path=args.params, speed=args.speed,
                           truth_hz=args.truth_hz, hold=args.hold)
        server = HilServer(config)
        server.sim.hold = bool(args.hold and args.lockstep)
    except ValueError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 2
    stopping = False
    running = False  # in server.run: a stop signal leaves the loop at once

    def _stop(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        if running:
            # out of the loop's wait now: Python retries an interrupted poll for the rest of
            # its timeout (up to 0.1 s) when the handler returns, and a runner ending its
            # flight waits for this process meanwhile
            raise _Stopped

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        server.link.open()
    except PortInUseError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sim-vehicle: error: cannot open {args.link}: {exc}", file=sys.stderr)
        return 1
    mode = "lockstep" if config.lockstep else "real time"
    print(f"sim-vehicle: {mode} on {args.link}, {config.rate_hz:g} Hz, seed {config.seed}",
          file=sys.stderr, flush=True)
    try:
        running = True
        server.run(lambda: stopping)
    except _Stopped:
        pass
    finally:
        running = False
        server.link.close()
    print(f"sim-vehicle: stopped at t={server.sim.t_s:.2f} s, {server.stats}", file=sys.stderr)
    return 0


def run() -> None:
    """The ``sim-vehicle`` program: :func:`main`, then the process ends without the
    interpreter's teardown (:mod:`qball_common.quick_exit`)."""
    quick_exit(main())


if __name__ == "__main__":
    run()
