"""Attitude LQR design, torque-state estimate (Eq. 3.7) and input checks."""

from __future__ import annotations

import dataclasses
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


MIX = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, -1.0, 0.0, 1.0], [-1.0, 0.0, 1.0, 0.0],
                [1.0, -1.0, 1.0, -1.0]])  # Eq. (3.8), written here


def _ref_allocate(thrust, tau, eff, arm=0.2, c=1.0, k=120.0, db=0.06, dmax=0.1):
    """Numpy allocation, roll/pitch then collective then yaw (same as in test_mixer.py)."""
    minv = np.linalg.inv(MIX)
    u = np.array([thrust, -tau[1] / arm, tau[0] / arm, -tau[2] / c])
    d_rp = minv @ np.array([0.0, u[1], u[2], 0.0])
    d_yaw = minv @ np.array([0.0, 0.0, 0.0, u[3]])
    hi = eff * k * (dmax - db)
    gap = d_rp[None, :] - d_rp[:, None]  # gap[i, j] = d_j - d_i, needs s gap <= hi_j
    pos = gap > 1e-15
    ratio = np.where(pos, np.broadcast_to(hi[None, :], gap.shape) / np.where(pos, gap, 1.0), 1.0)
    rp_scale = float(np.clip(ratio.min(), 0.0, 1.0))
    rp = rp_scale * d_rp
    t_lo, t_hi = np.max(-rp), np.min(hi - rp)
    t_req = thrust / 4.0
    t = float(np.clip(t_req, t_lo, t_hi)) if t_lo <= t_hi else float(t_lo)
    base = t + rp
    lim = np.where(d_yaw > 0, hi - base, -base)
    big = np.abs(d_yaw) > 1e-15
    ys = np.where(big, lim / np.where(big, d_yaw, 1.0), 1.0)
    yaw_scale = float(np.clip(ys.min(), 0.0, 1.0)) if big.any() else 1.0
    f = np.clip(base + yaw_scale * d_yaw, 0.0, hi)
    duty = np.clip(db + f / (eff * k), db, dmax)  # eff > 0 here
    u_f = MIX @ f
    torque = np.array([arm * u_f[2], -arm * u_f[1], -c * u_f[3]])
    sat = rp_scale < 1 - 1e-12 or yaw_scale < 1 - 1e-12 or abs(t - t_req) > 1e-12
    return f, duty, torque, rp_scale, yaw_scale, sat


class _RefAttitude:
    """Straightforward numpy inner loop written here: u = -K x per axis, the allocation of
    tests/unit/test_mixer.py, and the exact-ZOH motor lag of Eq. (3.7) on the duties."""

    def __init__(self, K: np.ndarray, eff: np.ndarray, thrust_hat: np.ndarray) -> None:
        self.K, self.eff, self.f_hat = K, eff.copy(), thrust_hat.copy()
        self.lag = math.exp(-15.0 * 0.01)

    def update(self, ang, rat, cmd, thrust):
        u = MIX @ self.f_hat
        tau_hat = np.array([0.2 * u[2], -0.2 * u[1], -1.0 * u[3]])
        e = (np.asarray(ang) - np.asarray(cmd) + math.pi) % (2 * math.pi) - math.pi
        x = np.stack([e, np.asarray(rat), tau_hat], axis=1)  # rows: axes; cols: angle, rate, tau
        tau_cmd = -np.sum(self.K * x, axis=1)
        f, duty, torque, _, _, sat = _ref_allocate(thrust, tau_cmd, self.eff)
        f_ss = self.eff * 120.0 * np.maximum(0.0, np.clip(duty, 0.0, 0.1) - 0.06)
        self.f_hat = self.lag * self.f_hat + (1 - self.lag) * f_ss
        return f, duty, torque, sat


def test_fast_update_matches_numpy_reference_on_random_sequences() -> None:
    rng = np.random.default_rng(11)
    n_sat = 0
    for run in range(12):
        ctl = AttitudeController()
        f0 = rng.uniform(0.0, 4.8, 4)
        ctl.reset(f0)
        eff = np.ones(4) if run % 3 == 0 else rng.uniform(0.3, 1.0, 4)
        ctl.set_effectiveness(eff)
        ref = _RefAttitude(ctl.gains, eff, f0)
        scale = [0.002, 0.02, 0.5][run % 3]  # small, large, saturating errors
        for _ in range(150):
            ang = rng.normal(0.0, scale, 3) + np.array([0.0, 0.0, rng.choice([0.0, 3.1, -3.1])])
            rat = rng.normal(0.0, 3 * scale, 3)
            cmd = (rng.normal(0.0, scale), rng.normal(0.0, scale), rng.choice([0.0, -3.1]))
            thrust = rng.uniform(4.0, 20.0) if run % 3 == 2 else rng.uniform(8.0, 15.0)
            mc = ctl.update(ang, rat, cmd, thrust)
            f, duty, torque, sat = ref.update(ang, rat, cmd, thrust)
            np.testing.assert_allclose(mc.duty, duty, rtol=0, atol=1e-12)
            np.testing.assert_allclose(mc.thrust_n, f, rtol=0, atol=1e-12)
            np.testing.assert_allclose(mc.torque_frd_n_m, torque, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ctl.thrust_estimate_n, ref.f_hat, rtol=0, atol=1e-12)
            assert mc.saturated == sat
            n_sat += sat
    # both saturated and unsaturated steps were compared, many of each
    assert 300 < n_sat < 12 * 150 - 300, n_sat


def test_update_accepts_arrays_tuples_lists_alike() -> None:
    outs = []
    for conv in (np.array, tuple, list, lambda v: np.array(v).reshape(3, 1)):
        ctl = AttitudeController()
        ctl.reset(np.full(4, 3.4))
        mc = ctl.update(conv([0.01, -0.02, 0.3]), conv([0.1, 0.0, -0.1]),
                        conv([0.0, 0.01, 0.0]), np.float64(13.7))
        outs.append(np.concatenate([mc.duty, mc.torque_frd_n_m]))
    for o in outs[1:]:
        np.testing.assert_array_equal(o, outs[0])
    assert isinstance(mc.duty, np.ndarray) and mc.duty.shape == (4,)


def test_update_rejects_bad_inputs_with_named_field() -> None:
    ctl = AttitudeController()
    ok = (0.0, 0.0, 0.0)
    cases = [
        ("euler_rad", ((0.0, 0.0), ok, ok, 12.0)),
        ("rates_rad_s", (ok, (0.0, float("inf"), 0.0), ok, 12.0)),
        ("cmd_euler_rad", (ok, ok, "abc", 12.0)),
        ("cmd_euler_rad", (ok, ok, (0.0, 0.0, float("nan")), 12.0)),
        ("thrust_n", (ok, ok, ok, float("nan"))),
        ("thrust_n", (ok, ok, ok, "12")),
    ]
    for field, args in cases:
        with pytest.raises(ValueError, match=field):
            ctl.update(*args)  # type: ignore[arg-type]  # bad inputs on purpose
    # a rejected call leaves the state alone
    np.testing.assert_array_equal(ctl.thrust_estimate_n, np.zeros(4))
    with pytest.raises(ValueError, match="eff4"):
        ctl.set_effectiveness([1.0, 1.0, 1.5, 1.0])
    np.testing.assert_array_equal(ctl.effectiveness, np.ones(4))


def test_yaw_integral_is_held_while_turning_far_from_the_command() -> None:
    """Conditional integration on yaw (int_band_rad 0.1, int_rest_rad_s 0.1): a 0.5 rad yaw
    error while turning at 1 rad/s (a set-point step) leaves the integral at zero, so the
    controller is the pure LQR; the same error at rest (a weak motor's yaw torque), or a
    0.05 rad error while turning, integrates at once."""
    f0 = np.full(4, 3.4)
    plain, with_i = AttitudeController(), AttitudeController(ki_angle=(1.0, 1.0, 0.5))
    assert with_i.config.int_band_rad == (math.inf, math.inf, 0.1)
    assert with_i.config.int_rest_rad_s == (math.inf, math.inf, 0.1)
    plain.reset(f0)
    with_i.reset(f0)
    for _ in range(50):
        a = plain.update((0.0, 0.0, 0.5), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 13.7)
        b = with_i.update((0.0, 0.0, 0.5), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 13.7)
        np.testing.assert_array_equal(a.torque_frd_n_m, b.torque_frd_n_m)
    for e, w in ((0.5, 0.0), (0.05, 1.0)):
        plain.reset(f0)
        with_i.reset(f0)
        a = plain.update((0.0, 0.0, e), (0.0, 0.0, w), (0.0, 0.0, 0.0), 13.7)
        b = with_i.update((0.0, 0.0, e), (0.0, 0.0, w), (0.0, 0.0, 0.0), 13.7)
        assert not a.saturated and not b.saturated
        # one step of -ki e dt on the yaw torque, nothing on roll and pitch
        assert b.torque_frd_n_m[2] - a.torque_frd_n_m[2] == pytest.approx(-0.5 * e * 0.01,
                                                                           abs=1e-12)
        np.testing.assert_allclose(b.torque_frd_n_m[:2], a.torque_frd_n_m[:2], atol=1e-15)
    with pytest.raises(ValueError, match="int_band_rad"):
        AttitudeController(int_band_rad=(1.0, 0.0, 0.1))
    with pytest.raises(ValueError, match="int_rest_rad_s"):
        AttitudeController(int_rest_rad_s=(1.0, 1.0, math.nan))


def test_on_the_floor_an_error_outside_the_band_does_not_integrate_at_rest() -> None:
    """rest_integration False (the onboard's stack below 0.1 m: the floor holds the yaw): a
    0.5 rad yaw error at rest leaves the integral alone, an error inside the band still
    integrates; with it True (airborne) the same error at rest integrates."""
    f0 = np.full(4, 3.4)
    c = AttitudeController(ki_angle=(1.0, 1.0, 0.5))
    c.reset(f0)
    c.rest_integration = False
    for _ in range(200):
        c.update((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 13.7)
    assert c._int[2] == 0.0
    c.update((0.0, 0.0, 0.05), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 13.7)
    assert c._int[2] == pytest.approx(-0.5 * 0.05 * 0.01)
    c.rest_integration = True
    c.update((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 13.7)
    assert c._int[2] == pytest.approx(-0.5 * 0.05 * 0.01 - 0.5 * 0.5 * 0.01)


def test_the_stack_stops_rest_integration_below_the_floor_height() -> None:
    """ControlStack.inner tells the attitude loop whether it is off the floor (MIN_ALT_M)."""
    from onboard.control_stack import MIN_ALT_M, ControlStack
    from onboard.estimator import Estimator
    from onboard.params import ParamStore
    from onboard.state import Events, FlightState

    est_src = Estimator(0.01)
    stack = ControlStack(FlightState(), ParamStore(), est_src, Events(), 100.0)
    est = est_src.estimate()
    for alt, expect in ((0.0, False), (MIN_ALT_M, False), (MIN_ALT_M + 0.01, True)):
        stack.inner(dataclasses.replace(est, pos_ned_m=np.array([0.0, 0.0, -alt])),
                    recovering=False)
        assert stack.attitude.rest_integration is expect, alt
