"""Recorder benchmark: sustained rate with 0 lost, file size per minute, memory, replay speed.

Run: .venv/bin/python bench/recorder.py [--quick]
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from groundstation.recorder import McapRecorder
from groundstation.replay import replay
from qball_common.link import UdpLink, free_udp_port, mavlink

SENDER = textwrap.dedent(
    """
    import socket, sys, time
    from qball_common.link import mavlink
    port, rate, dur = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for i in range(256):
        frames.append(mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n, batch = int(rate * dur), max(1, int(rate / 1000))
    t0 = time.monotonic()
    for k in range(0, n, batch):
        for j in range(min(batch, n - k)):
            s.sendto(frames[(k + j) % 256], ("127.0.0.1", port))
        d = t0 + (k + batch) / rate - time.monotonic()
        if d > 0:
            time.sleep(d)
    print(n, flush=True)
    """
)


def sustained(rate: float, dur_s: float, out: Path) -> tuple[int, int, int, float]:
    port = free_udp_port()
    with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190) as link, McapRecorder(out) as rec:
        proc = subprocess.Popen([sys.executable, "-c", SENDER, str(port), str(rate), str(dur_s)],
                                stdout=subprocess.PIPE)
        got = 0
        try:
            end = time.monotonic() + dur_s + 3.0
            while time.monotonic() < end:
                if link.wait(0.05):
                    now = time.time_ns()
                    for m in link.poll():
                        rec.record(m, now)
                        got += 1
                elif proc.poll() is not None:
                    break
            sent = int(proc.stdout.read() or 0)  # type: ignore[union-attr]
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        t0 = time.monotonic()
    drain_s = time.monotonic() - t0
    return sent, got, rec.stats["dropped"], drain_s


def normal_stream(minutes: float):
    """Messages at the stack's normal rates (100 Hz loop, 20 Hz MPC, 1 Hz status)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def rx(m, comp):
        mav.srcComponent = comp
        b = m.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return mavlink.MAVLink(None).parse_buffer(b)[0]

    n = int(minutes * 60 * 100)
    for i in range(n):
        t_ms, log = 10 * i, 1_700_000_000_000_000_000 + i * 10_000_000
        s = math.sin(i / 100)
        batch = [
            (mavlink.MAVLink_local_position_ned_message(t_ms, s, 0.1, -0.8, 0, 0, 0), 1),
            (mavlink.MAVLink_local_position_ned_message(t_ms, s, 0.1, -0.8, 0, 0, 0), 25),
            (mavlink.MAVLink_attitude_message(t_ms, 0.01 * s, 0.02, 0, 0, 0, 0), 1),
            (mavlink.MAVLink_attitude_message(t_ms, 0.01 * s, 0.02, 0, 0, 0, 0), 25),
            (mavlink.MAVLink_attitude_quaternion_message(t_ms, 1, 0, 0, 0, 0, 0, 0), 1),
            (mavlink.MAVLink_hil_state_quaternion_message(
                t_ms * 1000, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), 25),
            (mavlink.MAVLink_servo_output_raw_message(t_ms * 1000, 0, 1770, 1771, 1772, 1773,
                                                      0, 0, 0, 0), 1),
            (mavlink.MAVLink_position_target_local_ned_message(
                t_ms, 1, 0, s, 0, -0.8, 0, 0, 0, 0, 0, 0, 0, 0), 1),
        ]
        for name in (b"TICK_US", b"QP_US", b"QP_IT", b"LATE_US"):
            batch.append((mavlink.MAVLink_named_value_float_message(t_ms, name, 100 + s), 1))
        if i % 5 == 0:
            for k, name in enumerate((b"HZN_N", b"HZN_E", b"HZN_A")):
                batch.append((mavlink.MAVLink_debug_float_array_message(
                    t_ms * 1000, name, k, [0.05] + [s] * 20 + [math.nan] * 37), 1))
        if i % 100 == 0:
            batch.append((mavlink.MAVLink_heartbeat_message(2, 0, 129, 4, 4, 3), 1))
            batch.append((mavlink.MAVLink_sys_status_message(0, 0, 0, 500, 11100, 5000, 80, 0,
                                                             0, 0, 0, 0, 0), 1))
        for m, comp in batch:
            yield rx(m, comp), log


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return math.nan


def main() -> None:
    quick = "--quick" in sys.argv
    tmp = Path(tempfile.mkdtemp(prefix="bench-rec-"))
    print("== sustained UDP -> UdpLink -> McapRecorder (one process receiving) ==")
    print(f"{'rate msg/s':>10} {'sent':>8} {'recorded':>9} {'lost':>6} {'dropped':>8} "
          f"{'ratio':>6} {'drain s':>8}")
    for rate in (5000, 10000, 20000) if quick else (5000, 10000, 20000, 30000, 40000):
        sent, got, dropped, drain = sustained(rate, 2.0, tmp / f"s{rate}.mcap")
        print(f"{rate:>10} {sent:>8} {got:>9} {sent - got:>6} {dropped:>8} "
              f"{got / max(sent, 1):>6.3f} {drain:>8.2f}")

    print("\n== file size and writer throughput at normal stack rates (1 min) ==")
    one = tmp / "minute.mcap"
    t0 = time.perf_counter()
    n = 0
    with McapRecorder(one) as rec:
        for m, log in normal_stream(1.0):
            rec.record(m, log)
            n += 1
    wall = time.perf_counter() - t0
    print(f"{'messages':>10} {'msg/s (1 min)':>14} {'MB/min':>8} {'write s':>8} {'x realtime':>10}")
    print(f"{n:>10} {n / 60:>14.0f} {one.stat().st_size / 1e6:>8.2f} {wall:>8.2f} "
          f"{60 / wall:>10.1f}")

    print("\n== memory over a long recording (normal rates, fed as fast as the writer takes) ==")
    minutes = 3 if quick else 10
    print(f"{'sim min':>8} {'RSS MB':>8} {'queue hw':>9} {'dropped':>8}")
    with McapRecorder(tmp / "long.mcap") as rec:
        per_min = int(60 * 100)
        for k, (m, log) in enumerate(normal_stream(minutes)):
            while len(rec._queue) > 20000:  # pace the producer to the writer, as a live link is
                time.sleep(0.001)
            rec.record(m, log)
            if k % (per_min * 13) == 0:
                print(f"{k / (per_min * 13):>8.0f} {rss_mb():>8.1f} "
                      f"{rec.stats['queue_high_water']:>9} {rec.stats['dropped']:>8}")
    print(f"{'end':>8} {rss_mb():>8.1f} {rec.stats['queue_high_water']:>9} "
          f"{rec.stats['dropped']:>8}")

    print("\n== replay at rate 0 of the 1-minute file ==")
    port = free_udp_port()
    with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190):
        t0 = time.perf_counter()
        res = replay(one, f"udpout:127.0.0.1:{port}", rate=0)
        wall = time.perf_counter() - t0
    print(f"{'sent':>8} {'wall s':>8} {'msg/s':>8} {'x realtime':>10}")
    print(f"{res['sent']:>8} {wall:>8.2f} {res['sent'] / wall:>8.0f} {60 / wall:>10.1f}")
    for f in tmp.iterdir():
        f.unlink()
    os.rmdir(tmp)


if __name__ == "__main__":
    main()
