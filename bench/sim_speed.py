"""Benchmark of the vehicle emulator: accuracy of the default RK4 step and speed.

Prints one table, side by side:

1. the same 60 s closed-loop excitation (take-off, figure-eight, 10 % collective fault at
   25 s, payload release at 30 s) integrated at the default step and at a 10x finer step,
   and the position difference at the end (must be <= 1 mm: this justifies the default);
2. physics frames/s in process, as x real time;
3. lockstep frames/s over loopback UDP against a minimal pymavlink client, as x real time,
   once decoding every message (as an autopilot must) and once decoding only HIL_SENSOR,
   with truth at the default ``--truth-hz 50`` and, side by side, at 100 Hz (every frame).

Run: ``.venv/bin/python bench/sim_speed.py [--frames-udp 2000] [--trials 3]``
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time

from qball_common.link import UdpLink, free_udp_port, mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand


def excitation_controller(sim: Simulator) -> ActuatorCommand:
    """A plain PD cascade on truth (bench only; not the autopilot) tracking a figure eight."""
    p = sim.params
    tr = sim.truth
    t = sim.t_s
    g = p.g_m_s2
    alt_ref = 0.0 if t < 2.0 else 0.8
    n_ref = 0.8 * math.sin(2 * math.pi * t / 12.0) if t > 8 else 0.0
    e_ref = 0.5 * math.sin(4 * math.pi * t / 12.0) if t > 8 else 0.0
    n, e, d = tr.pos_ned_m
    vn, ve, vd = tr.vel_ned_m_s
    roll, pitch, yaw = tr.euler_rad
    pr, qr, rr = tr.rates_frd_rad_s
    m = 1.4 + (0.3 if t < 30.0 else 0.0)
    a_up = 4.0 * (alt_ref + d) - 3.0 * (-vd) if t >= 2.0 else -1.0
    thrust = m * (g + a_up) / max(0.5, math.cos(roll) * math.cos(pitch))
    an = 1.0 * (n_ref - n) - 1.5 * vn
    ae = 1.0 * (e_ref - e) - 1.5 * ve
    pitch_des = max(-0.25, min(0.25, -an / g))
    roll_des = max(-0.25, min(0.25, ae / g))
    tx = p.ixx_kg_m2 * (25.0 * (roll_des - roll) - 8.0 * pr)
    ty = p.iyy_kg_m2 * (25.0 * (pitch_des - pitch) - 8.0 * qr)
    tz = p.izz_kg_m2 * (4.0 * (0.0 - yaw) - 3.0 * rr)
    l, c = p.arm_m, p.yaw_coeff_c
    f = (thrust / 4 - tx / (2 * l) - tz / (4 * c), thrust / 4 + ty / (2 * l) + tz / (4 * c),
         thrust / 4 + tx / (2 * l) - tz / (4 * c), thrust / 4 - ty / (2 * l) + tz / (4 * c))
    duty = tuple(min(0.1, max(0.06, 0.06 + fi / p.k_motor_n)) for fi in f)
    servo = 1.0 if t < 30.0 else -1.0
    return ActuatorCommand((duty[0], duty[1], duty[2], duty[3]), servo, True)


def run_excitation(substeps: int) -> tuple[tuple[float, float, float], float, float]:
    params = VehicleParams.load(substeps=substeps)
    sim = Simulator(params, seed=1)
    sim.schedule_fault(25.0, 0.9, 15)
    frames = round(60.0 / params.frame_dt_s)
    t0 = time.perf_counter()
    max_alt = 0.0
    for _ in range(frames):
        sim.step(excitation_controller(sim))
        max_alt = max(max_alt, sim.truth.alt_m)
    wall = time.perf_counter() - t0
    return sim.truth.pos_ned_m, wall, max_alt


def run_physics_only(frames: int) -> float:
    """Frames/s of Simulator.step (with sensors) under a constant command."""
    params = VehicleParams.load()
    sim = Simulator(params, seed=1, pos_ned_m=(0.0, 0.0, -1.0), hover_motors=True)
    cmd = ActuatorCommand.hover(params.hover_duty)
    t0 = time.perf_counter()
    for _ in range(frames):
        sim.step(cmd)
    return frames / (time.perf_counter() - t0)


def _last_frame(data: bytes) -> bytes:
    """The last MAVLink 2 frame of a datagram (HIL_SENSOR closes every sim frame)."""
    i = last = 0
    while i + 12 <= len(data) and data[i] == 0xFD:
        last = i
        i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
    return data[last:]


def run_udp(frames: int, decode_all: bool = True, truth_hz: float = 50.0) -> float:
    """Lockstep frames/s over UDP with a minimal pymavlink client.

    ``decode_all`` decodes every message as an autopilot must; otherwise only the closing
    HIL_SENSOR of each datagram is decoded (measures the emulator rather than the client).
    """
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sim_vehicle", "--link",
                             f"udpin:127.0.0.1:{port}", "--lockstep", "--truth-hz",
                             repr(truth_hz)],
                            stderr=subprocess.DEVNULL, env=dict(os.environ))
    link = UdpLink(f"udpout:127.0.0.1:{port}", 1, 1)
    try:
        link.open()
        got = None
        for _ in range(200):
            link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
            if link.wait(0.05):
                got = [m for m in link.poll() if m.get_type() == "HIL_SENSOR"]
                if got:
                    break
        if not got:
            raise RuntimeError("sim-vehicle did not answer")
        ctl = [0.9] * 4 + [1.0] + [0.0] * 11
        t_us = got[-1].time_usec
        t0 = time.perf_counter()
        n = 0
        while n < frames:
            link.send(mavlink.MAVLink_hil_actuator_controls_message(t_us, ctl, 128, 1))
            while True:
                if not link.wait(1.0):
                    raise RuntimeError("frame lost")
                if decode_all:
                    msgs = link.poll()
                else:
                    msgs = [m for d in link.recv_datagrams() for m in link.decode(_last_frame(d))]
                sensors = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
                if sensors and sensors[-1].time_usec != t_us:
                    t_us = sensors[-1].time_usec
                    break
            n += 1
        return n / (time.perf_counter() - t0)
    finally:
        link.close()
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames-udp", type=int, default=2000)
    ap.add_argument("--trials", type=int, default=3, help="alternating UDP trials (median)")
    ap.add_argument("--frames-physics", type=int, default=20000)
    args = ap.parse_args()
    default = VehicleParams.load()
    h = default.frame_dt_s / default.substeps
    pos_a, wall_a, alt_a = run_excitation(default.substeps)
    pos_b, wall_b, _ = run_excitation(default.substeps * 10)
    diff_mm = 1000 * math.dist(pos_a, pos_b)
    fps = run_physics_only(args.frames_physics)
    # The four UDP set-ups alternate, trial after trial, so a load burst on the shared
    # machine hits them alike; each figure is the median of the trials.
    configs = [(True, 50.0), (False, 50.0), (True, 100.0), (False, 100.0)]
    trials: dict[tuple[bool, float], list[float]] = {c: [] for c in configs}
    for _ in range(args.trials):
        for dec, th in configs:
            trials[(dec, th)].append(run_udp(args.frames_udp, decode_all=dec, truth_hz=th))
    udp_fps, udp_min_fps, udp100_fps, udp100_min_fps = (
        statistics.median(trials[c]) for c in configs)
    rate = 1.0 / default.frame_dt_s
    print(f"{'measurement':44s} {'default step':>14s} {'10x finer':>14s} {'ratio':>8s}")
    print(f"{'RK4 step (s)':44s} {h:14.4g} {h / 10:14.4g} {10.0:8.1f}")
    print(f"{'60 s excitation: wall time (s)':44s} {wall_a:14.3f} {wall_b:14.3f} "
          f"{wall_b / wall_a:8.2f}")
    print(f"{'60 s excitation: x real time':44s} {60 / wall_a:14.1f} {60 / wall_b:14.1f} "
          f"{wall_a / wall_b:8.2f}")
    print(f"{'final position difference (mm, need <= 1)':44s} {diff_mm:14.4f} {'(reference)':>14s}"
          f" {'PASS' if diff_mm <= 1.0 else 'FAIL':>8s}")
    print(f"{'max altitude reached (m)':44s} {alt_a:14.3f}")
    print(f"{'in-process physics, frames/s':44s} {fps:14.0f}")
    print(f"{'in-process physics, x real time (>= 100)':44s} {fps / rate:14.1f} {'':14s} "
          f"{'PASS' if fps / rate >= 100 else 'FAIL':>8s}")
    print(f"{'lockstep UDP, client decodes all: frames/s':44s} {udp_fps:14.0f}")
    print(f"{'lockstep UDP, client decodes all: x real time':44s} {udp_fps / rate:14.1f} {'':14s} "
          f"{'PASS' if udp_fps / rate >= 30 else 'FAIL':>8s}")
    print(f"{'lockstep UDP, HIL_SENSOR-only client: x rt':44s} {udp_min_fps / rate:14.1f} "
          f"{'':14s} {'PASS' if udp_min_fps / rate >= 30 else 'FAIL':>8s}")
    print(f"{'UDP lockstep / in-process physics':44s} {udp_fps / fps:14.2f}")
    print(f"{'lockstep UDP x real time':44s} {'truth 50 Hz':>14s} {'truth 100 Hz':>14s} "
          f"{'ratio':>8s}")
    print(f"{'  client decodes all':44s} {udp_fps / rate:14.1f} {udp100_fps / rate:14.1f} "
          f"{udp_fps / udp100_fps:8.2f}")
    print(f"{'  HIL_SENSOR-only client':44s} {udp_min_fps / rate:14.1f} "
          f"{udp100_min_fps / rate:14.1f} {udp_min_fps / udp100_min_fps:8.2f}")


if __name__ == "__main__":
    main()
