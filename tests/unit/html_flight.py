"""A small synthetic recording with every channel the HTML report draws (tests only)."""

from __future__ import annotations

import math
from pathlib import Path

from groundstation.recorder import McapRecorder
from qball_common.link import mavlink

T0_NS = 1_700_000_000_000_000_000


def _from(msg, comp: int):
    msg._header.srcSystem, msg._header.srcComponent = 1, comp
    return msg


def html_flight(path: Path, *, qp_it_peak: float = 40.0, solver: str = "hildreth",
                u_nor: float = 0.02, yaw_rad: float = 0.0, seconds: float = 6.0,
                mode_until_s: float = math.inf) -> None:
    """``seconds`` of flight at 20 Hz: truth and estimate, target, duties, the outer loops'
    commands, timing (one QP_IT sample at ``qp_it_peak``), battery, modes and events; the
    mode goes back to the first one at ``mode_until_s`` (a mode flown twice)."""
    n = int(seconds * 20)
    meta = {"scenario": {"name": "synthetic", "controller": "mpc", "solver": solver},
            "parameters": {"ENV_TILT_RAD": "0.2618"}}
    with McapRecorder(path, metadata=meta) as rec:
        for i in range(n):
            t = i / 20.0
            ms, log = int(round(t * 1000)), T0_NS + int(round(t * 1e9))
            alt = min(0.8, 0.2 * t)
            north = 0.5 * math.sin(0.5 * t)
            for comp, noise in ((25, 0.0), (1, 0.003)):
                rec.record(_from(mavlink.MAVLink_local_position_ned_message(
                    ms, north + noise, 0.1 * t, -alt, 0.25 * math.cos(0.5 * t), 0.1, -0.2), comp),
                    log)
                rec.record(_from(mavlink.MAVLink_attitude_message(
                    ms, 0.01 * math.sin(t), -math.asin(u_nor) + noise, yaw_rad, 0.01, 0.02,
                    0.0), comp), log)
            rec.record(_from(mavlink.MAVLink_position_target_local_ned_message(
                ms, 1, 0, 0.5, 0.0, -0.8, 0, 0, 0, 0, 0, 0, 0.0, 0), 1), log)
            rec.record(_from(mavlink.MAVLink_servo_output_raw_message(
                ms * 1000, 0, *[1770 + 10 * k for k in range(4)], 1500, 0, 0, 0), 1), log)
            it = qp_it_peak if i == n // 2 else 30.0
            for name, value in (("U_NOR", u_nor), ("U_EAS", 0.0), ("U_ALT", -1.5),
                                ("QP_US", 40.0 + i % 7), ("QP_IT", it),
                                ("TICK_US", 520.0 if i % 5 == 0 else 200.0 + i % 3),
                                ("OUT_US", 500.0 + 10 * (i % 3)), ("LATE_US", 20.0)):
                rec.record(_from(mavlink.MAVLink_named_value_float_message(
                    ms, name.encode(), value), 1), log)
            if i % 10 == 0:
                armed = 128 if t >= 1.0 else 0
                mode = 3 if 2.0 <= t < mode_until_s else 0
                rec.record(_from(mavlink.MAVLink_heartbeat_message(2, 0, 1 | armed, mode, 4, 3),
                                 1), log)
                rec.record(_from(mavlink.MAVLink_battery_status_message(
                    0, 0, 1, 32767, [12400 - i] + [65535] * 9, 820, -1, -1, 90, 0, 0,
                    [0, 0, 0, 0], 0, 0), 1), log)
            if i == 20:
                rec.record(_from(mavlink.MAVLink_statustext_message(6, b"takeoff to 0.80 m"),
                                 1), log)
            if i == 60:
                rec.record(_from(mavlink.MAVLink_statustext_message(
                    4, b"SIM: fault applied t=3.00 mask=15 eff=0.90"), 25), log)
