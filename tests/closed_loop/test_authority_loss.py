"""A fault beyond the thrust authority, in process (issues 12 and 14): motor 1 left at 72 % makes
at most 4 x 0.72 x 4.8 = 13.8 N level with the yaw balanced, 0.7 % above the 13.7 N weight. With
``AUTH_EN`` 1 (default) the autopilot finds the loss (``FTC_EST_EN`` 1), announces the lost
authority once, descends at a bounded rate, lands level and disarms without a crash; with
``AUTH_EN`` 0 the same fault spins the vehicle in yaw and drops it (a crash is declared)."""

from __future__ import annotations

import math
import re

import numpy as np
from loop import Loop, command

from qball_common.ids import MODES
from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams

FAULT_S = 9.5  # vehicle time of the fault: 9 s after the take-off command, hovering at 0.8 m
LOST = re.compile(r"^authority lost: motor 1 at (\d+) %, max thrust ([\d.]+) N < 15\.1 N "
                  r"\(weight \+ 10 %\): descending$")  # 1.1 x 1.4 kg x g
TOUCH_M = 0.05  # the landing's "on the floor" (Modes.landed)


def _fly(eff: float, mask: int = 1, **params: float) -> tuple[Loop, float]:
    vehicle = VehicleParams.load().replace(batt_enabled=False)
    L = Loop({"FTC_EST_EN": 1, **params}, vehicle=vehicle)
    L.arm_and_takeoff(0.8)
    L.run(FAULT_S - L.sim.t_s)
    assert abs(L.sim.truth.alt_m - 0.8) < 0.05
    for m in range(4):
        if mask & (1 << m):
            L.sim.set_motor_effectiveness(m + 1, eff)
    return L, L.sim.t_s


def _descent(L: Loop, t0: float) -> tuple[float, float, float, float]:
    """(max descent rate m/s above the floor, touchdown rate m/s, truth tilt deg in the second
    after touchdown, largest |yaw| deg) from the fault on."""
    t, pos, eul, _ = L.arrays()
    k = t >= t0
    t, alt, eul = t[k], -pos[k, 2], eul[k]
    down = np.flatnonzero(alt < TOUCH_M)
    assert len(down), "never reached the floor"
    i = int(down[0])
    rate = -np.diff(alt[: i + 1]) / np.diff(t[: i + 1])
    after = (t >= t[i]) & (t <= t[i] + 1.0)
    tilt = np.degrees(np.arccos(np.cos(eul[after, 0]) * np.cos(eul[after, 1])))
    return float(rate.max()), float(rate[-5:].mean()), float(tilt.max()), \
        float(np.degrees(np.abs(eul[:, 2]).max()))


def test_beyond_authority_descends_at_a_bounded_rate_lands_level_and_disarms() -> None:
    L, t0 = _fly(0.72)
    L.run(1.0)
    lost = [m for m in map(LOST.match, L.events) if m is not None]
    assert len(lost) == 1, L.events[-8:]
    pct, thrust = float(lost[0].group(1)), float(lost[0].group(2))
    assert abs(pct - 72.0) <= 3.0  # as the estimator measured it by then
    assert abs(thrust - 4 * pct / 100 * 4.8) <= 0.25  # 4 min(h_i), h = e K (0.1 - 0.06)
    assert L.ap.mode == MODES["LAND"] and L.ap.state.authority_lost is not None
    # while it descends: no take-off, no other mode (each refused with the reason)
    L.send(command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.8))
    L.set_mode("GUIDED")
    L.run(0.05)
    assert [a.result for a in L.acks[-2:]] == [mavlink.MAV_RESULT_DENIED] * 2
    assert "takeoff refused: authority lost, disarm and arm again" in L.events
    assert "mode GUIDED refused: authority lost, landing" in L.events
    for _ in range(600):  # 6 s at most
        L.run(0.01)
        if not L.ap.armed:
            break
    assert not L.ap.armed and "landed" in L.events, L.events[-6:]
    assert not any("crash" in e for e in L.events)
    top, touch, tilt, yaw = _descent(L, t0)
    assert top <= 0.5, f"descent {top:.2f} m/s"  # AUTH_DSC_MS 0.3 and the lag of the MPC
    assert touch <= 0.4, f"touchdown {touch:.2f} m/s"
    assert tilt <= 3.0, f"touchdown tilt {tilt:.1f} deg"
    assert yaw <= 90.0, f"yaw {yaw:.0f} deg"  # yaw kept before the collective: no spin
    assert len([e for e in L.events if e.startswith("authority lost:")]) == 1
    # the fault is told once, before what it leads to
    found = [i for i, e in enumerate(L.events) if e.startswith("motor 1 at")]
    lost_i = [i for i, e in enumerate(L.events) if e.startswith("authority lost:")]
    assert len(found) == 1 and found[0] < lost_i[0], L.events
    # a new arm is a new flight: the take-off is accepted again
    L.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    L.send(command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 0.8))
    L.run(0.05)
    assert L.acks[-1].result == mavlink.MAV_RESULT_ACCEPTED and L.ap.state.authority_lost is None


def test_without_the_feature_the_same_fault_spins_and_drops_it() -> None:
    L, t0 = _fly(0.72, AUTH_EN=0)
    for _ in range(1000):
        L.run(0.01)
        if not L.ap.armed:
            break
    assert not any(e.startswith("authority lost") for e in L.events)
    assert any(e.startswith("crash detected:") for e in L.events), L.events[-6:]
    _, _, _, yaw = _descent(L, t0)
    assert yaw > 170.0  # the spin the yaw-first allocation prevents


def test_a_fault_within_authority_flies_on() -> None:
    L, _ = _fly(0.9)  # 17.3 N level, 26 % above the weight
    L.run(5.0)
    assert any(e.startswith("motor 1 at") for e in L.events)
    assert not any(e.startswith("authority lost") for e in L.events)
    assert L.ap.armed and L.ap.mode != MODES["LAND"] and abs(L.sim.truth.alt_m - 0.8) < 0.05


def test_a_collective_loss_below_the_margin_lands_too() -> None:
    L, t0 = _fly(0.74, mask=15)  # 14.2 N for 13.7 N
    for _ in range(800):
        L.run(0.01)
        if not L.ap.armed:
            break
    lost = [e for e in L.events if e.startswith("authority lost:")]
    assert len(lost) == 1 and lost[0].startswith("authority lost: all motors at 7"), lost
    assert "landed" in L.events and not any("crash" in e for e in L.events)
    top, touch, tilt, _ = _descent(L, t0)
    assert top <= 0.5 and touch <= 0.4 and tilt <= 3.0, (top, touch, tilt)


def test_a_large_loss_is_sized_right_and_not_counted_twice() -> None:
    """The first finding of a large loss lags it (the filtered e has not caught up); the rest is
    found next against the baseline kept (MotorFaultEstimator.accommodate), so the last finding
    is the loss. The allocation alone makes up for it: in hover afterwards the altitude loop
    holds Lift ~ 0 (counted twice, it held m g (1 - 1/e) = -3.7 N at e = 0.79)."""
    L, _ = _fly(0.79, mask=15, AUTH_MARGIN=0.0)  # 15.2 N level: within authority with 0
    L.run(4.0)
    found = [float(e.split(" at ")[1].split(" %")[0]) for e in L.events
             if e.startswith("all motors at")]
    assert len(found) == 1 and abs(found[0] - 79.0) <= 1.5, found  # announced once, refined
    assert L.ap.health.detections >= 2  # ... though found (and accommodated) more than once
    assert not any(e.startswith("authority lost") for e in L.events)
    assert abs(L.ap.stack.u["alt"]) < 1.0, L.ap.stack.u
    assert abs(L.sim.truth.alt_m - 0.8) < 0.05


def test_a_hard_touchdown_is_a_crash_however_level() -> None:
    """Motor 1 at 55 %: 10.6 N level for 13.7 N, nothing can stop the sink (about 1.9 m/s at
    the floor from 0.8 m). Level but faster than AUTH_TD_MS (1 m/s) it is no landing: the crash
    watch declares it. With AUTH_TD_MS 3 the same touchdown counts as a landing."""
    for td_ms, landed in ((1.0, False), (3.0, True)):
        L, _ = _fly(0.55, AUTH_TD_MS=td_ms)
        for _ in range(600):
            L.run(0.01)
            if not L.ap.armed:
                break
        assert any(e.startswith("authority lost: motor 1 at") for e in L.events)
        assert not L.ap.armed
        assert ("landed" in L.events) is landed, L.events[-4:]
        assert any(e.startswith("crash detected:") for e in L.events) is not landed
        touch = L.ap.modes.touchdown_m_s
        assert touch is not None and 1.2 < touch < 3.0, touch
