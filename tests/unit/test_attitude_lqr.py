"""Attitude LQR design, torque-state estimate (Eq. 3.7) and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from onboard.control.attitude import AttitudeConfig, AttitudeController


def test_gains_match_independent_zoh_and_riccati() -> None:
    cfg = AttitudeConfig()
    ctl = AttitudeController(cfg)
    for i, inertia in enumerate(cfg.inertia_kg_m2):
        A = np.array([[0, 1, 0], [0, 0, 1 / inertia], [0, 0, -15.0]])
        B = np.array([[0], [0], [15.0]])
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), 0.01, method="zoh")
        Q = np.diag([cfg.q_angle[i], cfg.q_rate[i], cfg.q_torque[i]])
        R = np.array([[cfg.r_torque[i]]])
        P = solve_discrete_are(Ad, Bd, Q, R)
        K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        np.testing.assert_allclose(ctl.gains[i], K[0], rtol=1e-9)
        assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))) < 1.0


def test_torque_estimate_follows_motor_lag() -> None:
    ctl = AttitudeController()
    ctl.reset()
    level = np.zeros(3)
    n = 7
    for _ in range(n):
        mc = ctl.update(level, level, level, 12.0)  # level: equal thrusts 3 N each
    f_ss = 120.0 * (mc.duty - 0.06)
    # Eq. (3.7) from rest, sampled exactly: F(t) = F_ss (1 - exp(-w t))
    expected = f_ss * (1.0 - math.exp(-15.0 * n * 0.01))
    np.testing.assert_allclose(ctl.thrust_estimate_n, expected, rtol=1e-12)
    np.testing.assert_allclose(mc.thrust_n, 3.0, atol=1e-12)


def test_yaw_error_is_wrapped() -> None:
    ctl = AttitudeController()
    ctl.reset(np.full(4, 3.0))
    a = ctl.update((0, 0, math.pi - 0.01), (0, 0, 0), (0, 0, -math.pi + 0.01), 12.0)
    b = ctl.update((0, 0, -0.02), (0, 0, 0), (0, 0, 0), 12.0)
    # the 0.02 rad wrapped error gives the same yaw torque sign as a plain -0.02 rad error
    assert np.sign(a.torque_frd_n_m[2]) == np.sign(b.torque_frd_n_m[2]) != 0


def test_keyword_construction_and_validation() -> None:
    ctl = AttitudeController(inertia_kg_m2=(0.03, 0.04, 0.03), arm_m=0.2, rate_hz=50.0)
    assert ctl.config.dt_s == pytest.approx(0.02)
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        AttitudeConfig(inertia_kg_m2=(0.03, 0.0, 0.03))
    with pytest.raises(ValueError, match="w_motor_rad_s"):
        AttitudeConfig(w_motor_rad_s=-1.0)
    with pytest.raises(ValueError, match="r_torque"):
        AttitudeConfig(r_torque=(1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="euler_rad"):
        ctl.update((0.0, float("nan"), 0.0), (0, 0, 0), (0, 0, 0), 12.0)
    with pytest.raises(ValueError, match="thrust_n"):
        ctl.update((0, 0, 0), (0, 0, 0), (0, 0, 0), -1.0)
    with pytest.raises(ValueError, match="eff4"):
        ctl.set_effectiveness([1.0, 1.0, 1.0])
