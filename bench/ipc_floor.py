"""The floor of a lockstep hand-off: two Python processes that only ping-pong UDP datagrams.

    python bench/ipc_floor.py [--frames 6000] [--repeat 2] [--out-bytes 250] [--back-bytes 60]

What the stack's lockstep frame costs beyond the work itself, with no work: a "vehicle" process
sends a frame-sized datagram (``--out-bytes``, the emulator's sensor frame) and waits in
``poll`` for the reply; an "autopilot" process waits in ``poll``, reads it with ``recvfrom`` and
answers with an actuator-sized datagram (``--back-bytes``), as ``sim_vehicle.hil`` and
``onboard.process`` do, on non-blocking loopback sockets. Each round trip is one vehicle frame
of the stack: two process hand-offs, two ``sendto``, two ``recvfrom``, two ``poll``.

Two placements, alternating ``--repeat`` times so machine load hits both alike: both processes
on one core (the runner's ``cpu_plan`` for the chain) and one on each of two cores. Prints, per
placement, the raw p50 / p90 / p99 of one pass's round trips (wall, us) and the CPU per round
trip of each process, then the ratio of the medians; with ``--inprocess-us US`` (the in-process
flight's CPU per frame, ``bench/inprocess.py``: ``cpu_s`` / frames) also the fastest a stack
of these processes could fly: 10 ms / (US + the one-core p50), before any message is encoded or
decoded.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import statistics
import sys
import time

FRAME_S = 0.01  # one 100 Hz vehicle frame


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _wait(poller: select.poll) -> None:
    while not poller.poll(1000):
        raise TimeoutError("no datagram in 1 s: the other process is gone")


def _autopilot(sock: socket.socket, peer: tuple[str, int], frames: int, back: bytes,
               cpu: int, report: int) -> None:
    """The answering side (a forked child): ``frames`` datagrams read and answered."""
    os.sched_setaffinity(0, {cpu})
    poller = select.poll()
    poller.register(sock.fileno(), select.POLLIN)
    c0 = time.process_time()
    for _ in range(frames):
        _wait(poller)
        sock.recvfrom(65535)
        sock.sendto(back, peer)
    os.write(report, f"{time.process_time() - c0:.9f}".encode())
    os._exit(0)


def one_pass(frames: int, cpus: tuple[int, int], out_bytes: int,
             back_bytes: int) -> dict[str, float]:
    """Round-trip wall times (us) of one pass and each side's CPU per round trip (us)."""
    vehicle, autopilot = _socket(), _socket()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(r)
        try:
            _autopilot(autopilot, vehicle.getsockname(), frames + 1, b"b" * back_bytes,
                       cpus[1], w)
        finally:
            os._exit(1)
    autopilot_addr = autopilot.getsockname()
    autopilot.close()
    os.close(w)
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {cpus[0]})
        poller = select.poll()
        poller.register(vehicle.fileno(), select.POLLIN)
        frame = b"f" * out_bytes
        vehicle.sendto(frame, autopilot_addr)  # the first one wakes it, not timed
        _wait(poller)
        vehicle.recvfrom(65535)
        trips = []
        c0 = time.process_time()
        for _ in range(frames):
            t0 = time.perf_counter_ns()
            vehicle.sendto(frame, autopilot_addr)
            _wait(poller)
            vehicle.recvfrom(65535)
            trips.append((time.perf_counter_ns() - t0) / 1000.0)
        cpu_vehicle = time.process_time() - c0
        cpu_autopilot = float(os.read(r, 64).decode())
    finally:
        os.sched_setaffinity(0, before)
        os.waitpid(pid, 0)
        os.close(r)
        vehicle.close()
    q = statistics.quantiles(trips, n=100, method="inclusive")
    return {"p50": statistics.median(trips), "p90": q[89], "p99": q[98],
            "cpu_vehicle": cpu_vehicle / frames * 1e6,
            "cpu_autopilot": cpu_autopilot / (frames + 1) * 1e6}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6000, help="round trips per pass (6000: "
                    "the square's 60 s)")
    ap.add_argument("--repeat", type=int, default=2, help="passes per placement, alternating")
    ap.add_argument("--out-bytes", type=int, default=250, help="the frame datagram's size")
    ap.add_argument("--back-bytes", type=int, default=60, help="the reply datagram's size")
    ap.add_argument("--inprocess-us", type=float, default=None,
                    help="the in-process flight's CPU per frame, us (bench/inprocess.py)")
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        print("needs two cores", file=sys.stderr)
        return 2
    placements = {"one core": (cores[-1], cores[-1]), "two cores": (cores[0], cores[-1])}
    results: dict[str, list[dict[str, float]]] = {k: [] for k in placements}
    for _ in range(args.repeat):
        for name, cpus in placements.items():
            results[name].append(one_pass(args.frames, cpus, args.out_bytes, args.back_bytes))
    print("| placement | pass | p50 us | p90 us | p99 us | CPU vehicle us | CPU autopilot us |")
    print("|---|---|---|---|---|---|---|")
    for name, runs in results.items():
        for i, r in enumerate(runs, 1):
            print(f"| {name} | {i} | {r['p50']:.1f} | {r['p90']:.1f} | {r['p99']:.1f} | "
                  f"{r['cpu_vehicle']:.1f} | {r['cpu_autopilot']:.1f} |")
    med = {k: statistics.median(r["p50"] for r in v) for k, v in results.items()}
    print(f"\nround trip p50, two cores / one core: {med['two cores'] / med['one core']:.2f}x")
    if args.inprocess_us is not None:
        best = FRAME_S * 1e6 / (args.inprocess_us + med["one core"])
        print(f"in-process {args.inprocess_us:.0f} us a frame + the one-core floor "
              f"{med['one core']:.1f} us: at most {best:.1f}x real time for the flight, before "
              f"any message is encoded or decoded")
    return 0


if __name__ == "__main__":
    sys.exit(main())
