"""A scenario flown in one process: the emulator's physics and the autopilot, no sockets.

    .venv/bin/python bench/inprocess.py [--scenario square] [--controller mpc] [--seed 1]

The reference the whole stack is measured against (``bench/stack_speed.py`` runs it beside the
stack in the same run): the scenario's vehicle (``[sim]``: payload, ``SIM_*`` parameters set as
the emulator sets them), the autopilot with the runner's parameters (``TELEM_CTL_HZ``, the
controller and solver, the scenario's ``[onboard]``), the mission converted through the same
MISSION_ITEM_INT the ground uploads, armed and in AUTO after 0.5 s of vehicle time (the
runner's configuration takes longer), then flown to the scenario's end frame by frame
(``tests/closed_loop/loop.py``: sensor frame -> ``Autopilot.tick`` -> duties -> physics step;
the tick builds its telemetry messages, nothing encodes or sends them).

Every frame's truth and every message the autopilot built go, stamped with the frame's vehicle
time, through the metrics' own reader (``groundstation.metrics.flight_from_messages``), so the
flight counts only if it did what the scenario says (``[expect]``, the runner's own
``groundstation.validation.check_flight``) and its RMS tracking error is the metric's (on 100 Hz
truth where a recording has the emulator's 50 Hz; building the rows is not timed). Prints one
JSON object: ``x_realtime`` (the vehicle time flown after arming over its wall time), ``cpu_s``
(its CPU), ``frames``, ``rms_m``, ``valid`` and ``reason``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "closed_loop"))
from qball_common.ids import AUTOPILOT_COMPID as AUTOPILOT  # noqa: E402
from qball_common.ids import SIM_COMPID as SIM  # noqa: E402
from qball_common.ids import VEHICLE_SYSID as VEHICLE  # noqa: E402

SETTLE_S = 0.5  # vehicle time before arming (the runner configures for longer than that)


def fly(scenario: str, controller: str = "mpc", solver: str = "closed-form",
        seed: int = 1) -> dict[str, Any]:
    """Fly ``scenario`` in this process; the figures of the module docstring."""
    from loop import Loop, command

    from groundstation.metrics import compute_metrics, flight_from_messages
    from groundstation.mission_protocol import item_to_msg
    from groundstation.scenario import RUNNER_ONBOARD_DEFAULTS, selection_params
    from groundstation.scenario_config import load_scenario
    from groundstation.validation import check_flight
    from onboard.mission import item_from_msg
    from qball_common.link import mavlink
    from sim_vehicle.params import VehicleParams
    from sim_vehicle.sim_params import set_param

    sc = load_scenario(scenario)
    params = {**RUNNER_ONBOARD_DEFAULTS, **selection_params(controller, solver),
              **sc.onboard_params}
    loop = Loop(params=params, payload_kg=sc.payload_kg, seed=seed,
                vehicle=VehicleParams.load())
    for name, value in sc.sim_params.items():
        set_param(loop.sim, name, value)
    items = []
    for it in sc.mission:
        item, _ = item_from_msg(item_to_msg(it, 1, 1))
        if item is None:
            raise ValueError(f"{scenario}: mission item {it.seq} not taken by the autopilot")
        items.append(item)
    loop.ap.missions.items = items
    settle, frames = round(SETTLE_S * 100), round(sc.duration_s * 100)
    ends = []  # len(loop.out_msgs) after each frame: which messages the frame built
    c0 = w0 = 0.0
    for i in range(frames):  # frame by frame, from vehicle time 0
        if i == settle:  # the estimator has its first mocap samples: arm, AUTO, timing on
            loop.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
            loop.set_mode("AUTO")
            c0, w0 = time.process_time(), time.perf_counter()
        loop.run(0.01)
        ends.append(len(loop.out_msgs))
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    rows: list[tuple[str, int, int, dict[str, Any]]] = []
    for i, end in enumerate(ends):  # after the timing: the flight alone is timed
        rows += _rows(loop.log[i], loop.out_msgs[ends[i - 1] if i else 0:end])
    fa = flight_from_messages(rows)
    _, reasons = check_flight(fa, sc.expect, len(sc.mission))
    m = compute_metrics("(in process)", arrays=fa, hold_windows_s=sc.hold_windows_s,
                        tilt_limit_rad=sc.tilt_limit_rad)
    flown_s = (frames - settle) / 100.0
    return {"x_realtime": flown_s / wall if wall > 0 else math.nan, "cpu_s": cpu, "wall_s": wall,
            "frames": len(loop.log), "rms_m": m["rms_tracking_error_m"],
            "valid": not reasons,
            "reason": "; ".join(reasons)}


def _rows(log: tuple[Any, ...], msgs: list[Any]) -> list[tuple[str, int, int, dict[str, Any]]]:
    """One frame as the metrics read a recording, ``(topic, log_time_ns, sequence, fields)``:
    the emulator's truth after the frame's step (its LOCAL_POSITION_NED and ATTITUDE, at the
    frame's time + 10 ms) and the messages the autopilot built in the frame (at its time)."""
    t, pos, euler, _ = log
    ms, ns = int(round((t + 0.01) * 1e3)), int(round(t * 1e9))
    truth = f"/mavlink/{VEHICLE}/{SIM}"
    rows = [(f"{truth}/LOCAL_POSITION_NED", ns, 0,
             {"time_boot_ms": ms, "x": pos[0], "y": pos[1], "z": pos[2]}),
            (f"{truth}/ATTITUDE", ns, 0,
             {"time_boot_ms": ms, "roll": euler[0], "pitch": euler[1], "yaw": euler[2]})]
    for msg in msgs:
        d = {k: v.decode() if isinstance(v, bytes) else v for k, v in msg.to_dict().items()}
        topic = f"/mavlink/{VEHICLE}/{AUTOPILOT}/{msg.get_type()}"
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            topic += f"/{d['name']}"
        rows.append((topic, ns, 0, d))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="square")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--solver", default="closed-form")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    r = fly(args.scenario, args.controller, args.solver, args.seed)
    print(json.dumps(r))
    return 0 if r["valid"] else 1


if __name__ == "__main__":
    sys.exit(main())
