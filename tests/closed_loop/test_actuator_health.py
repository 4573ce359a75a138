"""What the IMU finds in flight and what the autopilot does with it (onboard.health), in process.

Targets of issue 14: the unannounced 0.3 kg payload drop with <= 5 % overshoot while the hover
thrust std stays <= 0.15 N; a 10 % loss of one motor found within 0.5 s, the right motor, its
effectiveness within 3 points; a collective 10 % loss costing <= 0.10 m; no false alarm.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from loop import Loop, command

from onboard.mission import Item
from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams

LOCAL = mavlink.MAV_FRAME_LOCAL_NED
K_MOTOR_N, DUTY_STOP = 120.0, 0.06
FOUND = re.compile(r"^(?:motor (\d)|all motors) at ([\d.]+) %, found in ([\d.]+) s t=([\d.]+)$")


def _fly(params: dict[str, float], seconds: float = 40.0, payload_kg: float = 0.0,
         release_s: float | None = None, fault: tuple[float, float, int] | None = None,
         seed: int = 1, alt_m: float = 0.8, square_m: float = 0.0) -> Loop:
    vehicle = VehicleParams.load().replace(batt_enabled=False)
    loop = Loop({"MDL_PAYLOAD_KG": payload_kg, **params}, payload_kg=payload_kg, seed=seed,
                vehicle=vehicle)
    if fault is not None:
        loop.sim.schedule_fault(*fault)
    items = [Item(0, mavlink.MAV_CMD_NAV_TAKEOFF, LOCAL, 0, 0, 0, 0, 0, 0, -alt_m),
             Item(1, mavlink.MAV_CMD_NAV_DELAY, LOCAL, 12.0, 0, 0, 0, 0, 0, 0)]
    for i, (n, e) in enumerate(((square_m, 0), (square_m, square_m), (0, square_m), (0, 0))):
        if square_m:
            items.append(Item(2 + i, mavlink.MAV_CMD_NAV_WAYPOINT, LOCAL, 2.0, 0.1, 0, 0, n, e,
                              -alt_m))
    items.append(Item(len(items), mavlink.MAV_CMD_NAV_DELAY, LOCAL, 600.0, 0, 0, 0, 0, 0, 0))
    loop.ap.missions.items = items
    loop.run(0.5)
    loop.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    loop.run(0.05)
    loop.set_mode("AUTO")
    if release_s is None:
        loop.run(seconds)
    else:
        loop.run(release_s - loop.sim.t_s)
        loop.send(command(mavlink.MAV_CMD_DO_GRIPPER, 1, 0))
        loop.run(seconds - release_s)
    return loop


def _texts(loop: Loop, start: str) -> list[str]:
    return [e for e in loop.events if e.startswith(start)]


def test_unannounced_payload_drop_is_found_and_barely_overshoots() -> None:
    loop = _fly({}, seconds=45.0, payload_kg=0.3, release_s=30.0, alt_m=0.7)
    t, pos, _, duty = loop.arrays()
    alt = -pos[:, 2]
    (mass,) = _texts(loop, "mass change")
    assert mass.startswith("mass change 1.70 -> 1.40 kg t=")
    assert 30.0 < float(mass.rsplit("t=", 1)[1]) < 30.3  # the servo lets go ~0.1 s after
    overshoot = 100.0 * (alt[t >= 30.0].max() - 0.7) / 0.7
    thrust = np.sum(K_MOTOR_N * np.maximum(0.0, duty - DUTY_STOP), axis=1)
    hover_std = max(float(np.std(thrust[(t >= w0) & (t < w1)])) for w0, w1 in ((15, 30), (38, 45)))
    assert overshoot <= 5.0
    assert hover_std <= 0.15
    # the thesis's setting, the same flight: the check can fail
    thesis = _fly({"MDL_MASS_EST": 0}, seconds=40.0, payload_kg=0.3, release_s=30.0, alt_m=0.7)
    t2, pos2, _, _ = thesis.arrays()
    assert 100.0 * (float((-pos2[t2 >= 30.0, 2]).max()) - 0.7) / 0.7 > 10.0
    assert _texts(thesis, "mass change") == []


@pytest.mark.parametrize("motor", [1, 4])
def test_a_single_motor_loss_is_found_isolated_measured_and_accommodated(motor: int) -> None:
    loop = _fly({"FTC_EST_EN": 1}, seconds=32.0, fault=(25.0, 0.9, 1 << (motor - 1)))
    (text,) = [e for e in loop.events if FOUND.match(e)]
    m = FOUND.match(text)
    assert m is not None and m.group(1) == str(motor)
    t_found = float(m.group(4))
    assert 25.0 < t_found <= 25.5
    assert abs(float(m.group(2)) - 90.0) <= 3.0
    eff = loop.ap.health.motor_eff
    assert eff[motor - 1] == pytest.approx(0.9, abs=0.03)
    assert all(e == 1.0 for i, e in enumerate(eff) if i != motor - 1)


def test_a_collective_loss_is_told_from_a_single_one_and_costs_little_altitude() -> None:
    loop = _fly({"FTC_EST_EN": 1}, seconds=35.0, fault=(25.0, 0.9, 15))
    (text,) = [e for e in loop.events if FOUND.match(e)]
    assert text.startswith("all motors at")
    t, pos, _, _ = loop.arrays()
    loss = 0.8 - float(-pos[(t >= 25.0), 2].min())
    assert loss <= 0.10


def test_without_ftc_est_en_nothing_is_announced_or_changed_for_a_single_motor() -> None:
    loop = _fly({"FTC_EST_EN": 0}, seconds=30.0, fault=(25.0, 0.9, 2))
    assert not [e for e in loop.events if FOUND.match(e)]
    assert loop.ap.health.motor_eff == (1.0, 1.0, 1.0, 1.0)


@pytest.mark.parametrize("ctrl,seed", [(0, 1), (0, 2), (2, 3), (4, 4)])
def test_no_false_alarm_flying_a_square(ctrl: int, seed: int) -> None:
    loop = _fly({"FTC_EST_EN": 1, "CTRL_TYPE": ctrl}, seconds=45.0, seed=seed, square_m=1.0)
    assert loop.ap.health.detections == 0, loop.events
    _, pos, _, _ = loop.arrays()
    assert float(np.max(pos[:, 0])) > 0.9  # it flew the square


@pytest.mark.parametrize("params", [{"MDL_PLD_UPD": 1}, {"CTRL_TYPE": 3}])
def test_a_payload_schedule_is_no_fault(params: dict[str, float]) -> None:
    """The model mass follows the release command (MDL_PLD_UPD 1, or GS-PID's schedule) 0.1 s
    before the payload falls: the thrust per model kilogram drops, which is not a motor fault
    (the false alarm the false-alarms campaign found)."""
    loop = _fly({"FTC_EST_EN": 1, **params}, seconds=34.0, payload_kg=0.3, release_s=30.0,
                alt_m=0.7)
    assert not [e for e in loop.events if FOUND.match(e)], loop.events
    assert loop.ap.health.motor_eff == (1.0, 1.0, 1.0, 1.0)
