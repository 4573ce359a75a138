"""Flood bench: 10x the normal message rate into ``onboard`` during a real-time hover (loopback).

Starts ``sim-vehicle`` and ``onboard`` in real time on free loopback ports (``bench/fuzz.py``'s
``Stack``), takes off to 0.5 m, then alternates quiet and flooded blocks of ``--block-s``
seconds until each phase has lasted ``--seconds`` (alternating cancels slow drifts of the
machine's load, which a quiet-then-flood run would book as the flood's effect):

- quiet: the normal ground traffic, a set-point stream holding the hover at the control rate
  (100 Hz, the loop rate: a demanding "normal") plus a heartbeat at 2 Hz;
- flooded: the same mix at ``--factor`` (10) times the rate into the ground port, 10 % of it
  replaced by COMMAND_LONGs from a foreign sysid (each one DENIED: an ACK back, a note at most
  once a second), and ``--factor`` times the emulator's 100 datagrams/s into the autopilot's
  sim port from a foreign address: frame bundles the size of a real one with broken CRCs
  (full parse cost, all dropped) and 1 in 10 a valid foreign HEARTBEAT (forwarded).

The first ``settle`` of every block is not scored in either phase. Reports ``LATE_US`` (the
autopilot's own loop lateness, max over each telemetry window) p50/p99 per phase and their
ratio, the lateness of every tick per phase (from ``onboard --lateness-log``: ~20x more
samples than the windows, so its p99 is the steadier figure), the onboard process's RSS
(``/proc/PID/status``) before and after the flood, the largest receive queue of its sockets
(``/proc/net/udp``) and the kernel's drops, the hover's excursion per phase, and whether a
PARAM_REQUEST_READ is answered afterwards and how fast.
``python bench/flood.py --seconds 30``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from qball_common.constants import G_M_S2
from qball_common.ids import SIM_COMPID
from qball_common.link import mavlink


def _load_fuzz() -> Any:
    """bench/fuzz.py (its ``Stack``), loaded by path so this runs as a script and in tests."""
    for name in ("sec_fuzz", "fuzz"):
        mod = sys.modules.get(name)
        if mod is not None and hasattr(mod, "Stack"):
            return mod
    spec = importlib.util.spec_from_file_location("sec_fuzz", Path(__file__).with_name("fuzz.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sec_fuzz"] = mod
    spec.loader.exec_module(mod)
    return mod


fuzz = _load_fuzz()
FOREIGN_SYSID = 77


# ------------------------------------------------------------------ /proc readings
def rss_mb(pid: int) -> float:
    """Resident set size of ``pid`` in MB (``VmRSS`` of ``/proc/PID/status``)."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


cpu_s = fuzz.cpu_s  # user + system CPU time of a pid so far, s
udp_sockets = fuzz.udp_sockets  # a pid's UDP sockets: port, rx_queue bytes, kernel drops


# ------------------------------------------------------------------ traffic
def _sim_bundle(rng: np.random.Generator) -> bytes:
    """A frame bundle shaped like the emulator's datagram, every frame with a broken CRC."""
    m = mavlink
    mav = m.MAVLink(None, srcSystem=1, srcComponent=SIM_COMPID)
    t = int(rng.integers(1, 1 << 40))
    msgs = [
        m.MAVLink_hil_state_quaternion_message(t, [1, 0, 0, 0], 0, 0, 0, 0, 0, -500, 0, 0, 0,
                                              0, 0, 0, 0, 0),
        m.MAVLink_local_position_ned_message(t // 1000, 0, 0, -0.5, 0, 0, 0),
        m.MAVLink_attitude_message(t // 1000, 0, 0, 0, 0, 0, 0),
        m.MAVLink_att_pos_mocap_message(t, [1, 0, 0, 0], 0, 0, -0.5),
        m.MAVLink_hil_sensor_message(t, 0, 0, -G_M_S2, 0, 0, 0, 0, 0, 0, 1013, 0, 0, 0, 0),
    ]
    out = bytearray()
    for msg in msgs:
        f = bytearray(msg.pack(mav))
        f[-1] ^= 0x5A  # CRC broken: parsed in full, then dropped
        out += f
    return bytes(out)


class Traffic:
    """Pre-built datagrams: the ground's normal mix and the foreign floods."""

    def __init__(self, target_ned: tuple[float, float, float], seed: int) -> None:
        m = mavlink
        rng = np.random.default_rng(seed)
        x, y, z = target_ned
        self.setpoint = m.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110111111000, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)
        self.heartbeat = m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID,
                                                     0, 0, 4, 3)
        foreign = m.MAVLink(None, srcSystem=FOREIGN_SYSID, srcComponent=190)
        self.foreign_cmd = [
            bytes(m.MAVLink_command_long_message(
                1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(foreign))
            for _ in range(4)]
        self.sim_bad = [_sim_bundle(rng) for _ in range(16)]
        fsim = m.MAVLink(None, srcSystem=FOREIGN_SYSID, srcComponent=SIM_COMPID)
        self.sim_hb = bytes(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(fsim))


p = fuzz.percentile  # p(values, q): the q th percentile, nan when empty


# ------------------------------------------------------------------ the run
def run_flood(
    seconds: float = 30.0,
    block_s: float = 2.0,
    factor: float = 10.0,
    normal_ground_hz: float = 100.0,
    normal_sim_hz: float = 100.0,
    settle_s: float = 0.3,
    seed: int = 0,
    workdir: Path | None = None,
    onboard_args: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Hover, alternate quiet and flooded blocks for ``seconds`` each, then check the vehicle.

    Parameters
    ----------
    seconds : float
        Length of each phase, s (quiet and flooded alike; the run lasts twice this + ~10 s).
    block_s : float
        Length of one block, s; phases alternate quiet, flooded, quiet, ...
    factor : float
        Flood rate over the normal one (the issue: 10).
    normal_ground_hz, normal_sim_hz : float
        Normal ground set-point stream, messages/s, and the emulator's datagrams/s.
    settle_s : float
        Unscored start of every block, s.
    """
    for name, v in (("seconds", seconds), ("block_s", block_s), ("factor", factor),
                    ("normal_ground_hz", normal_ground_hz), ("normal_sim_hz", normal_sim_hz)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r}: must be finite and > 0")
    if not 0 <= settle_s < block_s:
        raise ValueError(f"settle_s = {settle_s!r}: must be in [0, block_s)")
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    wd = Path(tmp.name) if tmp is not None else Path(workdir)  # type: ignore[arg-type]
    late: dict[str, list[float]] = {"quiet": [], "flood": [], "settle": []}
    pos: dict[str, list[tuple[float, float, float]]] = {"quiet": [], "flood": [], "settle": []}
    target: list[tuple[float, float, float]] = []
    phase = ["settle"]

    def listen(m: Any) -> None:
        if m.get_srcComponent() == 1 and m.get_type() == "NAMED_VALUE_FLOAT" and \
                m.name == "LATE_US":
            late[phase[0]].append(float(m.value))
        elif m.get_srcComponent() == 1 and m.get_type() == "POSITION_TARGET_LOCAL_NED":
            target.append((float(m.x), float(m.y), float(m.z)))
        q = fuzz.truth_ned(m)
        if q is not None:
            pos[phase[0]].append(q)

    report: dict[str, Any] = {"seconds": seconds, "factor": factor}
    late_log = wd / "lateness.log"
    scored: list[tuple[str, int, int]] = []  # (phase, start ns, end ns) of each scored block
    tick_late: dict[str, list[float]] = {"quiet": [], "flood": []}
    try:
        with fuzz.Stack(wd, seed, onboard_args=(*onboard_args, "--lateness-log",
                                                str(late_log))) as st:
            st.listeners.append(listen)
            fuzz.require_hover(st)
            if not target:
                raise RuntimeError("no POSITION_TARGET_LOCAL_NED from the autopilot")
            st.heartbeat = False  # from here our schedule sends the ground's heartbeats
            tr = Traffic(target[-1], seed)
            pid = st.procs["onboard"].pid
            gaddr = st.onboard_addr()
            assert gaddr is not None
            socks = udp_sockets(pid)
            sim_ports = [s["port"] for s in socks if s["port"] != gaddr[1]]
            if len(sim_ports) != 1:
                raise RuntimeError(f"cannot tell onboard's sim socket from {socks}")
            saddr = ("127.0.0.1", sim_ports[0])
            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            raw.bind(("127.0.0.1", 0))  # the foreign address
            counts = {"ground_sent": 0, "sim_sent": 0, "flood_wall_s": 0.0, "quiet_wall_s": 0.0,
                      "flood_cpu_s": 0.0, "quiet_cpu_s": 0.0}
            rss_before = rss_mb(pid)
            rx_max, rss_max = 0, rss_before
            n_blocks = 2 * max(1, int(math.ceil(seconds / block_s)))
            try:
                for b in range(n_blocks):
                    flooded = b % 2 == 1
                    mult = factor if flooded else 1.0
                    g_hz = normal_ground_hz * mult
                    s_hz = normal_sim_hz * factor if flooded else 0.0
                    t0 = time.monotonic()
                    c0 = cpu_s(pid)
                    ng = ns = 0
                    next_probe = t0
                    phase[0] = "settle"
                    while (now := time.monotonic()) - t0 < block_s:
                        if now - t0 >= settle_s:
                            phase[0] = "flood" if flooded else "quiet"
                        due_g = int((now - t0) * g_hz) + 1
                        while ng < due_g:
                            ng += 1
                            if ng % 50 == 1:  # 2 Hz at the normal rate
                                st.send(tr.heartbeat)
                            elif flooded and ng % 10 == 0:
                                raw.sendto(tr.foreign_cmd[ng % 4], gaddr)
                            else:
                                st.send(tr.setpoint)
                        due_s = int((now - t0) * s_hz) + 1 if s_hz > 0 else 0
                        while ns < due_s:
                            ns += 1
                            d = tr.sim_hb if ns % 10 == 0 else tr.sim_bad[ns % 16]
                            try:
                                raw.sendto(d, saddr)
                            except OSError:
                                pass
                        st.pump(0.002)
                        if flooded and now >= next_probe:
                            next_probe = now + 0.25
                            rx_max = max(rx_max, *(s["rx_queue"] for s in udp_sockets(pid)))
                            rss_max = max(rss_max, rss_mb(pid))
                    scored.append(("flood" if flooded else "quiet",
                                   int((t0 + settle_s) * 1e9), time.monotonic_ns()))
                    counts["ground_sent"] += ng
                    counts["sim_sent"] += ns
                    key = "flood_wall_s" if flooded else "quiet_wall_s"
                    counts[key] += time.monotonic() - t0
                    counts[key.replace("wall", "cpu")] += cpu_s(pid) - c0
            finally:
                raw.close()
            phase[0] = "settle"
            rss_after = rss_mb(pid)
            socks = udp_sockets(pid)
            # set-points keep flowing at the normal rate while we check (no set-point loss)
            t_req = time.monotonic()
            answered = st.param_read("TELEM_RATE_HZ", 1, timeout_s=3.0)
            param_s = time.monotonic() - t_req if answered is not None else math.nan
            hb = st.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                             2.0)
            crashed = [n for n, pr in st.procs.items() if pr.poll() is not None]
            logs = {n: st.log_text(n) for n in st.procs}
        # the onboard wrote its per-tick lateness when the stack ended it
        if late_log.exists():
            for line in late_log.read_text().splitlines():
                t_ns, us = line.split()
                t = int(t_ns)
                for name, a, b in scored:
                    if a <= t < b:
                        tick_late[name].append(float(us))
                        break
    finally:
        if tmp is not None:
            tmp.cleanup()
    hover_alt_m, excursion = fuzz.excursions(pos)
    lq, lf = p(late["quiet"], 99), p(late["flood"], 99)
    tq, tf = p(tick_late["quiet"], 99), p(tick_late["flood"], 99)
    report.update({
        "tick_n_quiet": len(tick_late["quiet"]),
        "tick_n_flood": len(tick_late["flood"]),
        "tick_late_p50_quiet_us": p(tick_late["quiet"], 50),
        "tick_late_p50_flood_us": p(tick_late["flood"], 50),
        "tick_late_p99_quiet_us": tq,
        "tick_late_p99_flood_us": tf,
        "tick_late_p99_ratio": tf / tq if tq else math.nan,
        **counts,
        "ground_rate_flood_hz": normal_ground_hz * factor,
        "sim_rate_flood_hz": normal_sim_hz * factor,
        "late_n_quiet": len(late["quiet"]),
        "late_n_flood": len(late["flood"]),
        "late_p50_quiet_us": p(late["quiet"], 50),
        "late_p50_flood_us": p(late["flood"], 50),
        "late_p99_quiet_us": lq,
        "late_p99_flood_us": lf,
        "late_p99_ratio": lf / lq if lq > 0 else math.nan,
        "cpu_quiet_pct": 100 * counts["quiet_cpu_s"] / counts["quiet_wall_s"],
        "cpu_flood_pct": 100 * counts["flood_cpu_s"] / counts["flood_wall_s"],
        "rss_before_mb": rss_before,
        "rss_after_mb": rss_after,
        "rss_max_mb": max(rss_max, rss_after),
        "rss_growth_mb": max(rss_max, rss_after) - rss_before,
        "rx_queue_max_bytes": rx_max,
        "kernel_drops": sum(s["drops"] for s in socks),
        "hover_alt_m": hover_alt_m,
        "excursion_quiet_m": excursion["quiet"],
        "excursion_flood_m": excursion["flood"],
        "param_answered": answered is not None,
        "param_reply_s": param_s,
        "armed_after": bool(hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        "mode_after": None if hb is None else int(hb.custom_mode),
        "crashes": len(crashed),
        "exceptions": sum(t.count("Traceback") for t in logs.values()),
        "logs_tail": {n: t[-1500:] for n, t in logs.items()},
    })
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/flood.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each phase, s")
    ap.add_argument("--block-s", type=float, default=2.0, help="quiet/flood block length, s")
    ap.add_argument("--factor", type=float, default=10.0, help="flood rate / normal rate")
    fuzz.add_stack_args(ap)
    ns = ap.parse_args(argv)
    if not 0 < ns.seconds <= 600 or not 1 <= ns.factor <= 100:
        ap.error("--seconds must be in (0, 600] and --factor in 1..100")
    extra = fuzz.onboard_extra(ns)
    r = run_flood(ns.seconds, ns.block_s, ns.factor, seed=ns.seed, onboard_args=extra)
    print(f"flood: {r['factor']:g}x for {r['flood_wall_s']:.1f} s "
          f"(ground {r['ground_rate_flood_hz']:.0f}/s, sim port {r['sim_rate_flood_hz']:.0f}/s "
          f"from a foreign address) vs quiet {r['quiet_wall_s']:.1f} s, alternating "
          f"{ns.block_s:g} s blocks; LATE_US samples {r['late_n_quiet']} quiet, "
          f"{r['late_n_flood']} flooded")
    print("| measure | quiet | flooded | flooded/quiet |")
    print("|---|---|---|---|")
    for label, a, b in (("LATE_US p50 (us)", "late_p50_quiet_us", "late_p50_flood_us"),
                        ("LATE_US p99 (us)", "late_p99_quiet_us", "late_p99_flood_us"),
                        ("per-tick lateness p50 (us)", "tick_late_p50_quiet_us",
                         "tick_late_p50_flood_us"),
                        ("per-tick lateness p99 (us)", "tick_late_p99_quiet_us",
                         "tick_late_p99_flood_us"),
                        ("hover excursion (m)", "excursion_quiet_m", "excursion_flood_m"),
                        ("onboard CPU (% of a core)", "cpu_quiet_pct", "cpu_flood_pct")):
        ratio = r[b] / r[a] if r[a] else math.nan
        print(f"| {label} | {r[a]:.4g} | {r[b]:.4g} | {ratio:.2f} |")
    print(f"| onboard RSS (MB) | {r['rss_before_mb']:.1f} | {r['rss_after_mb']:.1f} "
          f"(max {r['rss_max_mb']:.1f}) | growth {r['rss_growth_mb']:+.1f} MB |")
    print(f"socket rx queue max {r['rx_queue_max_bytes']} B, kernel drops {r['kernel_drops']}; "
          f"PARAM answered after: {r['param_answered']} in {r['param_reply_s']:.3f} s; "
          f"armed {r['armed_after']}, mode {r['mode_after']}; crashes {r['crashes']}, "
          f"tracebacks {r['exceptions']}")
    if r["crashes"] or r["exceptions"]:
        print(r["logs_tail"])
    return 1 if r["crashes"] else 0


if __name__ == "__main__":
    sys.exit(main())
