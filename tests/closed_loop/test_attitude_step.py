"""Attitude loop + mixer against a rigid-body and motor-lag model written here.

Plant (independent of the code under test): small-angle rotational dynamics Eq. (3.4)-(3.6)
with FRD torques roll = l (F3 - F1), pitch = l (F2 - F4), yaw = c (F2 + F4 - F1 - F3), and the
four motors of Eq. (3.7), F_i' = w (K max(0, duty - 0.06) - F_i), integrated by RK4 with 10
sub-steps per 10 ms control period.
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.attitude import AttitudeController

INERTIA = np.array([0.03, 0.04, 0.03])  # Table 3.1
ARM, CM, KM, WM = 0.2, 1.0, 120.0, 15.0
MASS, G = 1.4, 9.81


def _deriv(rate, thrust, u_ss):
    tau = np.array(
        [
            ARM * (thrust[2] - thrust[0]),
            ARM * (thrust[1] - thrust[3]),
            CM * (thrust[1] + thrust[3] - thrust[0] - thrust[2]),
        ]
    )
    return rate, tau / INERTIA, WM * (u_ss - thrust)


def _plant_step(ang, rate, thrust, duty, dt, eff, n_sub=10):
    u_ss = eff * KM * np.maximum(0.0, np.clip(duty, 0.0, 0.1) - 0.06)
    h = dt / n_sub
    for _ in range(n_sub):
        k1 = _deriv(rate, thrust, u_ss)
        k2 = _deriv(rate + h / 2 * k1[1], thrust + h / 2 * k1[2], u_ss)
        k3 = _deriv(rate + h / 2 * k2[1], thrust + h / 2 * k2[2], u_ss)
        k4 = _deriv(rate + h * k3[1], thrust + h * k3[2], u_ss)
        ang = ang + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        rate = rate + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        thrust = thrust + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return ang, rate, thrust


def _fly(cmd_deg, total_s=2.0, eff=None, tell_eff=True):
    eff = np.ones(4) if eff is None else eff
    ctl = AttitudeController(rate_hz=100.0)
    if tell_eff:
        ctl.set_effectiveness(eff)
    dt = ctl.config.dt_s
    thrust = np.full(4, MASS * G / 4)
    ctl.reset(thrust * 1.0)
    ang, rate = np.zeros(3), np.zeros(3)
    cmd = np.radians(cmd_deg)
    angs, duties, sums = [], [], []
    for _ in range(int(round(total_s / dt))):
        mc = ctl.update(ang, rate, cmd, MASS * G)
        duties.append(mc.duty)
        sums.append(mc.thrust_n.sum())
        ang, rate, thrust = _plant_step(ang, rate, thrust, mc.duty, dt, eff)
        angs.append(ang)
    return np.array(angs), np.array(duties), np.array(sums), thrust, ctl


@pytest.mark.parametrize("axis", [0, 1])
def test_5deg_roll_and_pitch_step_settles_within_1s(axis: int) -> None:
    angs, duties, sums, thrust, _ = _fly([5.0, 5.0, 0.0])
    t = (np.arange(len(angs)) + 1) * 0.01
    y = angs[:, axis] / np.radians(5.0)
    overshoot = y.max() - 1.0
    outside = np.nonzero(np.abs(y - 1.0) > 0.05)[0]
    settle_s = t[outside[-1]] if len(outside) else 0.0
    assert overshoot < 0.20
    assert settle_s < 1.0
    assert np.all(duties >= 0.06) and np.all(duties <= 0.1)
    # hover thrust preserved: commanded and actual collective equal m g
    np.testing.assert_allclose(sums, MASS * G, atol=1e-9)
    assert thrust.sum() == pytest.approx(MASS * G, rel=1e-4)
    assert abs(angs[-1, 2]) < np.radians(0.1)  # yaw held at zero


def test_big_step_saturates_but_stays_in_duty_range() -> None:
    angs, duties, _, _, _ = _fly([15.0, -15.0, 0.0], total_s=2.0)
    assert np.all(duties >= 0.06) and np.all(duties <= 0.1)
    assert angs[-1, 0] == pytest.approx(np.radians(15.0), abs=np.radians(0.5))
    assert angs[-1, 1] == pytest.approx(np.radians(-15.0), abs=np.radians(0.5))


def test_told_effectiveness_keeps_level_with_a_weak_motor() -> None:
    eff = np.array([1.0, 0.9, 1.0, 1.0])
    angs_told, *_ = _fly([0.0, 0.0, 0.0], total_s=3.0, eff=eff, tell_eff=True)
    angs_blind, *_ = _fly([0.0, 0.0, 0.0], total_s=3.0, eff=eff, tell_eff=False)
    # told: the weak front motor is compensated in duty, the vehicle stays level
    assert np.max(np.abs(angs_told[:, 1])) < np.radians(0.05)
    # not told: a steady pitch error remains (no integrator in the inner loop)
    assert abs(angs_blind[-1, 1]) > np.radians(0.5)
