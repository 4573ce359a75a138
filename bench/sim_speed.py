"""Benchmark of the vehicle emulator: accuracy of the default RK4 step and speed.

Prints one table, side by side:

1. accuracy of the default step, open loop: a pre-defined excitation of the four motor
   duties (computed before either run, no feedback) drives the rigid body + motor model from
   hover at 1.5 m, integrated at the default step and at a 10x finer step (itself checked
   against a 100x finer one); the maximum
   deviation over every frame of the trajectory, position (mm) and attitude (mrad, angle
   between the two attitudes), must be <= 1 mm / 1 mrad, the emulator's own mocap noise
   (1 sigma), so the integration error stays below what the autopilot can see. This
   justifies the default step;
2. physics frames/s in process, as x real time;
3. lockstep frames/s over loopback UDP against a minimal pymavlink client, as x real time,
   once decoding every message (as an autopilot must) and once decoding only HIL_SENSOR,
   with truth at the default ``--truth-hz 50`` and, side by side, at 100 Hz (every frame).

The excitation (``excitation_duties``): roll, pitch, yaw and altitude each follow a planned
wave ``a (sin(2 w t)/2 - sin(w t))`` (zero at t = 0 with its first two derivatives, zero mean,
so the vehicle neither flips nor runs away; the table prints the duty range, tilt, body rates,
altitude range and excursion reached), turned into duties once through the model's own
equations (torques and collective thrust of Eq. 3.1-3.8, motor lag inverted,
hover battery sag), plus a seeded frame-to-frame dither of the duties like the autopilot's
frame-rate commands. Being open loop, nothing corrects the integration error: a deviation
grows as it would. Exit 1 if the deviation is above the target or the vehicle touches the
floor (a contact would reset the state and void the comparison).

Run: ``.venv/bin/python bench/sim_speed.py [--frames-udp 2000] [--trials 3]``
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import subprocess
import sys
import time

from qball_common.link import UdpLink, free_udp_port, mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import CELL_FULL_V, Simulator, cell_ocv_v
from sim_vehicle.types import ActuatorCommand, Truth

EXCITATION_S = 5.0
START_ALT_M = 1.5
# (amplitude rad or m, frequency Hz) of each planned wave
PLAN = {"roll": (0.12, 0.5), "pitch": (0.1, 0.4), "yaw": (0.1, 0.25), "alt": (-0.15, 0.3)}
DITHER_DUTY = 1e-4  # std of the per-frame duty dither


def _wave(amp: float, f_hz: float, t: float) -> tuple[float, float, float]:
    """a (sin(2wt)/2 - sin(wt)) and its first two time derivatives."""
    w = 2 * math.pi * f_hz
    return (amp * (math.sin(2 * w * t) / 2 - math.sin(w * t)),
            amp * w * (math.cos(2 * w * t) - math.cos(w * t)),
            amp * w * w * (math.sin(w * t) - 2 * math.sin(2 * w * t)))


def _planned_thrusts_n(p: VehicleParams, t: float) -> tuple[float, float, float, float]:
    """Motor thrusts (N) that give the planned waves at time t (small-angle model inverse)."""
    roll, roll_d, roll_dd = _wave(*PLAN["roll"], t)
    pitch, pitch_d, pitch_dd = _wave(*PLAN["pitch"], t)
    _, yaw_d, yaw_dd = _wave(*PLAN["yaw"], t)
    _, up_d, up_dd = _wave(*PLAN["alt"], t)
    k = p.drag
    tx = p.ixx_kg_m2 * roll_dd + k[3] * roll_d  # Eq. (3.4)-(3.6) with the rate drag
    ty = p.iyy_kg_m2 * pitch_dd + k[4] * pitch_d
    tz = p.izz_kg_m2 * yaw_dd + k[5] * yaw_d
    thrust = (p.mass_kg * (p.g_m_s2 + up_dd) + k[2] * up_d) / (math.cos(roll) * math.cos(pitch))
    l, c = p.arm_m, p.yaw_coeff_c
    return (thrust / 4 - tx / (2 * l) - tz / (4 * c), thrust / 4 + ty / (2 * l) + tz / (4 * c),
            thrust / 4 + tx / (2 * l) - tz / (4 * c), thrust / 4 - ty / (2 * l) + tz / (4 * c))


def excitation_duties(p: VehicleParams, seconds: float = EXCITATION_S, seed: int = 1
                      ) -> list[tuple[float, float, float, float]]:
    """The open-loop duty sequence, one 4-tuple per frame (computed once, before any run)."""
    # thrust = K_motor * battery factor * (duty - dead band) at the hover current (Eq. 3.7)
    i_hover_a = p.batt_idle_a + p.batt_a_per_n * p.mass_kg * p.g_m_s2
    v_hover = p.batt_cells * cell_ocv_v(p.batt_soc_init) - i_hover_a * p.batt_r_pack_ohm \
        / p.batt_packs
    gain = p.k_motor_n * (v_hover / (p.batt_cells * CELL_FULL_V) if p.batt_enabled else 1.0)
    rng = random.Random(seed)
    dt, h = p.frame_dt_s, 1e-4
    out = []
    for k in range(round(seconds / dt)):
        tm = (k + 0.5) * dt  # the duty is held over the frame: aim at its middle
        f0, fa, fb = (_planned_thrusts_n(p, tm + d) for d in (0.0, h, -h))
        # Eq. (3.7) inverted: target = F + F' / w_motor, so the lagged thrust follows the plan
        out.append(tuple(p.pwm_deadband + rng.gauss(0.0, DITHER_DUTY)
                         + (f + (a - b) / (2 * h) / p.w_motor_rad_s) / gain
                         for f, a, b in zip(f0, fa, fb, strict=True)))
    return out  # type: ignore[return-value]


def run_open_loop(substeps: int, duties: list[tuple[float, float, float, float]]) -> list[Truth]:
    """Truth after every frame of the duty sequence, at ``substeps`` RK4 steps per frame."""
    params = VehicleParams.load(substeps=substeps).replace(payload_kg=0.0)
    sim = Simulator(params, seed=1, pos_ned_m=(0.0, 0.0, -START_ALT_M), hover_motors=True)
    traj = []
    for d in duties:
        sim.step(ActuatorCommand(d, 1.0, True))
        traj.append(sim.truth)
    return traj


def attitude_angle_rad(qa: tuple[float, ...], qb: tuple[float, ...]) -> float:
    """Rotation angle (rad) between two unit quaternions.

    4 atan2(|qa - qb|, |qa + qb|) (qb's sign matched to qa): exact down to rounding, where
    2 acos(|qa . qb|) cannot resolve angles below ~3e-8 rad.
    """
    sign = 1.0 if sum(i * j for i, j in zip(qa, qb, strict=True)) >= 0 else -1.0
    d = math.sqrt(sum((i - sign * j) ** 2 for i, j in zip(qa, qb, strict=True)))
    s = math.sqrt(sum((i + sign * j) ** 2 for i, j in zip(qa, qb, strict=True)))
    return 4.0 * math.atan2(d, s)


def max_deviation(a: list[Truth], b: list[Truth]) -> tuple[float, float, float]:
    """(max position distance m, max attitude angle rad, end-point distance m) frame by frame."""
    dp = max(math.dist(x.pos_ned_m, y.pos_ned_m) for x, y in zip(a, b, strict=True))
    dq = max(attitude_angle_rad(x.quat, y.quat) for x, y in zip(a, b, strict=True))
    return dp, dq, math.dist(a[-1].pos_ned_m, b[-1].pos_ned_m)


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
    duties = excitation_duties(default)
    traj_a = run_open_loop(default.substeps, duties)
    traj_b = run_open_loop(default.substeps * 10, duties)
    dp_m, dq_rad, end_m = max_deviation(traj_a, traj_b)
    # the 10x finer reference itself against 100x finer: it must have converged
    ref_dp_m, ref_dq_rad, _ = max_deviation(traj_b, run_open_loop(default.substeps * 100, duties))
    pos_tol_m, att_tol_rad = default.mocap_pos_noise_m, default.mocap_att_noise_rad
    floor = any(x.on_ground for x in traj_a + traj_b)
    tilt = max(math.acos(max(-1.0, min(1.0, 1 - 2 * (x.quat[1] ** 2 + x.quat[2] ** 2))))
               for x in traj_a)
    max_rate = max(max(abs(w) for w in x.rates_frd_rad_s) for x in traj_a)
    alts = [x.alt_m for x in traj_a]
    horiz = max(math.hypot(x.pos_ned_m[0], x.pos_ned_m[1]) for x in traj_a)
    speed = max(math.hypot(*x.vel_ned_m_s) for x in traj_a)
    dmin, dmax = min(min(d) for d in duties), max(max(d) for d in duties)
    accuracy_ok = dp_m <= pos_tol_m and dq_rad <= att_tol_rad and not floor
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
    print(f"{'open-loop excitation (s, frames)':44s} {EXCITATION_S:14g} {len(duties):14d}")
    print(f"{'  duty range':44s} {dmin:14.4f} {dmax:14.4f}")
    print(f"{'  max tilt (deg), max body rate (rad/s)':44s} {math.degrees(tilt):14.1f} "
          f"{max_rate:14.2f}")
    print(f"{'  altitude range (m)':44s} {min(alts):14.3f} {max(alts):14.3f}")
    print(f"{'  max horizontal excursion (m), speed (m/s)':44s} {horiz:14.2f} {speed:14.2f}")
    print(f"{'  floor contact':44s} {'yes' if floor else 'no':>14s}")
    print(f"{f'max position deviation (mm, need <= {pos_tol_m * 1e3:g})':44s} {dp_m * 1e3:14.2e} "
          f"{'(reference)':>14s} {'PASS' if dp_m <= pos_tol_m else 'FAIL':>8s}")
    print(f"{f'max attitude deviation (mrad, need <= {att_tol_rad * 1e3:g})':44s} "
          f"{dq_rad * 1e3:14.2e} {'(reference)':>14s} "
          f"{'PASS' if dq_rad <= att_tol_rad else 'FAIL':>8s}")
    print(f"{'end-point position deviation (mm)':44s} {end_m * 1e3:14.2e}")
    print(f"{'reference 10x vs 100x finer: max mm, mrad':44s} {ref_dp_m * 1e3:14.2e} "
          f"{ref_dq_rad * 1e3:14.2e}")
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
    if not accuracy_ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
