"""Estimator: float fast path against a numpy reference, Kalman gain, bad samples dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.estimator import Estimator
from qball_common.frames import euler_from_quat, quat_from_euler

DT = 0.01


class _RefEstimator:
    """Straightforward numpy version written here: complementary attitude filter on ZYX
    Euler kinematics, per-axis constant-velocity filter x += K (y - x_pos)."""

    def __init__(self, K: np.ndarray, gain: float = 0.2) -> None:
        self.A = np.array([[1.0, DT], [0.0, 1.0]])
        self.K, self.gain = K, gain
        self.x = np.zeros((3, 2))
        self.euler = np.zeros(3)
        self.rates = np.zeros(3)
        self.have = False

    def predict(self, gyro: np.ndarray) -> None:
        self.x = self.x @ self.A.T
        if not np.all(np.isfinite(gyro)):
            return
        self.rates = np.asarray(gyro, dtype=float)
        roll, pitch = self.euler[0], self.euler[1]
        p, q, r = self.rates
        # ZYX Euler angle rates from body rates
        T = np.array([
            [1.0, math.sin(roll) * math.tan(pitch), math.cos(roll) * math.tan(pitch)],
            [0.0, math.cos(roll), -math.sin(roll)],
            [0.0, math.sin(roll) / math.cos(pitch), math.cos(roll) / math.cos(pitch)],
        ])
        self.euler = self.euler + DT * (T @ np.array([p, q, r]))
        self.euler[2] = math.remainder(self.euler[2], 2 * math.pi)  # yaw reported in [-pi, pi]

    def correct(self, pos: np.ndarray, quat: np.ndarray) -> None:
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            return
        e = np.array(euler_from_quat(quat))
        if not self.have:
            self.x = np.stack([pos, np.zeros(3)], axis=1)
            self.euler, self.have = e, True
            return
        self.x = self.x + np.outer(pos - self.x[:, 0], self.K)
        d = e - self.euler
        d[2] = math.remainder(d[2], 2 * math.pi)
        self.euler = self.euler + self.gain * d
        self.euler[2] = math.remainder(self.euler[2], 2 * math.pi)


def _riccati_gain(q_acc: float = 2.0, r_pos: float = 0.001) -> np.ndarray:
    """Steady-state filter gain by iterating the Riccati recursion (not scipy's DARE)."""
    A = np.array([[1.0, DT], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    G = np.array([[0.5 * DT**2], [DT]])
    Q, R = G @ G.T * q_acc**2, r_pos**2
    P = np.eye(2)
    for _ in range(20000):
        Pp = A @ P @ A.T + Q
        K = Pp @ C.T / (C @ Pp @ C.T + R)
        P = (np.eye(2) - K @ C) @ Pp
    return (Pp @ C.T / (C @ Pp @ C.T + R)).ravel()


def test_kalman_gain_matches_iterated_riccati() -> None:
    est = Estimator(DT)
    np.testing.assert_allclose(est.gain, _riccati_gain(), rtol=1e-9)


def test_fast_path_matches_numpy_reference_on_random_flight() -> None:
    rng = np.random.default_rng(3)
    est = Estimator(DT)
    ref = _RefEstimator(est.gain)
    truth = np.array([0.0, 0.0, 3.05])  # yaw near +pi, so the wrap is exercised
    pos = np.array([1.0, -2.0, -1.0])
    vel = rng.normal(0.0, 0.5, 3)
    worst = yaw_max = 0.0
    for k in range(3000):
        gyro = rng.normal(0.0, 0.4, 3)
        truth = truth + DT * gyro * np.array([1.0, 1.0, 3.0])
        truth[2] = math.remainder(truth[2], 2 * math.pi)
        pos = pos + DT * vel
        t = k * DT
        est.predict(t, gyro)
        ref.predict(gyro)
        if rng.uniform() < 0.8:  # dropouts
            e_meas = truth + rng.normal(0.0, 0.01, 3)
            q = np.array(quat_from_euler(*e_meas))
            p_meas = pos + rng.normal(0.0, 0.001, 3)
            est.correct_mocap(t, p_meas, q)
            ref.correct(p_meas, q)
        s = est.estimate()
        d_euler = s.euler_rad - ref.euler
        d_euler[2] = math.remainder(d_euler[2], 2 * math.pi)  # -pi and +pi are one yaw
        for d in (s.pos_ned_m - ref.x[:, 0], s.vel_ned_m_s - ref.x[:, 1], d_euler,
                  s.rates_rad_s - ref.rates):
            worst = max(worst, float(np.max(np.abs(d))))
        yaw_max = max(yaw_max, abs(float(s.euler_rad[2])))
    assert worst < 1e-12
    assert yaw_max <= math.pi  # the estimate's yaw never leaves [-pi, pi] (ATTITUDE's range)
    assert est.rejected_gyro == 0 and est.rejected_mocap == 0
    # and the filter tracks: velocity error small, yaw wrapped into (-pi, pi]
    s = est.estimate()
    assert np.max(np.abs(s.vel_ned_m_s - vel)) < 0.05
    assert abs(math.remainder(s.euler_rad[2] - truth[2], 2 * math.pi)) < 0.02


def test_first_mocap_sets_state_and_age() -> None:
    est = Estimator(DT)
    assert not est.estimate().valid
    e = (0.1, -0.2, 2.5)
    est.predict(1.0, np.zeros(3))
    est.correct_mocap(0.98, [1.0, 2.0, -3.0], quat_from_euler(*e))
    s = est.estimate()
    assert s.valid and s.mocap_age_s == pytest.approx(0.02, abs=1e-12)
    np.testing.assert_allclose(s.euler_rad, euler_from_quat(quat_from_euler(*e)), atol=1e-15)
    np.testing.assert_allclose(s.euler_rad, e, atol=1e-12)
    np.testing.assert_array_equal(s.pos_ned_m, [1.0, 2.0, -3.0])
    assert s.alt_m == 3.0
    np.testing.assert_array_equal(s.vel_ned_m_s, np.zeros(3))
    # the returned arrays are the caller's: writing to them changes nothing inside
    s.pos_ned_m[:] = 99.0
    s.euler_rad[:] = 99.0
    np.testing.assert_array_equal(est.estimate().pos_ned_m, [1.0, 2.0, -3.0])


def test_constant_velocity_is_learned_from_mocap_alone() -> None:
    est = Estimator(DT)
    v = np.array([0.3, -0.2, 0.1])
    for k in range(400):
        est.predict(k * DT, np.zeros(3))
        est.correct_mocap(k * DT, v * k * DT, (1.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(est.estimate().vel_ned_m_s, v, atol=1e-6)


def test_bad_samples_are_counted_and_dropped() -> None:
    est = Estimator(DT)
    est.predict(0.0, np.array([0.1, 0.0, 0.0]))
    est.correct_mocap(0.0, [0.0, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0])
    before = est.estimate()
    nan = float("nan")
    for bad in ([nan, 0.0, 0.0], [0.0, math.inf, 0.0], [0.0, 0.0], None, "abc"):
        est.predict(0.01, bad)  # type: ignore[arg-type]
    assert est.rejected_gyro == 5
    bad_mocap = [([nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [1.0, 0.0, nan, 0.0]),
                 ([0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
                 ("xyz", [1.0, 0.0, 0.0, 0.0]), (np.zeros((3, 2)), [1.0, 0.0, 0.0, 0.0])]
    for p, q in bad_mocap:
        est.correct_mocap(0.01, p, q)  # type: ignore[arg-type]
    assert est.rejected_mocap == len(bad_mocap)
    after = est.estimate()
    # attitude and rates held, nothing poisoned; age counts from the last good sample
    np.testing.assert_array_equal(after.euler_rad, before.euler_rad)
    np.testing.assert_array_equal(after.rates_rad_s, before.rates_rad_s)
    assert np.all(np.isfinite(after.pos_ned_m)) and after.mocap_age_s == pytest.approx(0.01)


@pytest.mark.parametrize(("kw", "field"), [
    ({"dt_s": 0.0}, "dt_s"), ({"dt_s": math.nan}, "dt_s"), ({"att_gain": 1.5}, "att_gain"),
    ({"pos_noise_m": 0.0}, "pos_noise_m"), ({"accel_noise_m_s2": -1.0}, "accel_noise_m_s2"),
])
def test_bad_configuration_raises_named_field(kw: dict, field: str) -> None:
    args = {"dt_s": DT} | kw
    with pytest.raises(ValueError, match=field):
        Estimator(**args)
