"""State estimation from the HiQ gyro and the OptiTrack mocap, without the emulator's truth.

Attitude: a complementary filter that integrates the gyro every tick and pulls toward the mocap
attitude when a sample arrives (mocap latency and dropouts are bridged by the gyro). Position
and velocity: a per-axis constant-velocity Kalman filter (steady-state gain) on mocap position,
used for telemetry, fences and failsafes; the outer-loop controllers run their own observers on
the raw mocap position (Eq. 2.52).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import solve_discrete_are

from qball_common.frames import FloatArray, euler_from_quat


@dataclasses.dataclass(slots=True)
class Estimate:
    """What the autopilot believes: NED position/velocity, ZYX Euler attitude, body rates."""

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    euler_rad: FloatArray  # roll, pitch, yaw
    rates_rad_s: FloatArray  # p, q, r (FRD)
    mocap_age_s: float
    valid: bool

    @property
    def alt_m(self) -> float:
        return -float(self.pos_ned_m[2])


class Estimator:
    """Complementary attitude filter + per-axis position/velocity Kalman filter.

    Parameters
    ----------
    dt_s : float
        Tick period (s).
    att_gain : float
        Fraction of the mocap-minus-gyro attitude error corrected per mocap sample.
    pos_noise_m, accel_noise_m_s2 : float
        Measurement and process noise of the position filter.
    """

    def __init__(self, dt_s: float, att_gain: float = 0.2, pos_noise_m: float = 0.001,
                 accel_noise_m_s2: float = 2.0) -> None:
        self.dt_s = dt_s
        self.att_gain = att_gain
        A = np.array([[1.0, dt_s], [0.0, 1.0]])
        C = np.array([[1.0, 0.0]])
        G = np.array([[0.5 * dt_s**2], [dt_s]])
        Q = G @ G.T * accel_noise_m_s2**2
        R = np.array([[pos_noise_m**2]])
        P = solve_discrete_are(A.T, C.T, Q, R)
        self._K = (P @ C.T / (C @ P @ C.T + R)).ravel()  # steady-state filter gain
        self._A = A
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros((3, 2))  # per axis [pos, vel]
        self._euler = np.zeros(3)
        self._rates = np.zeros(3)
        self._have_mocap = False
        self._last_mocap_s = -math.inf
        self._t_s = 0.0

    def predict(self, t_s: float, gyro_rad_s: FloatArray) -> None:
        """Advance one tick with the gyro (body rates FRD)."""
        self._t_s = t_s
        self._rates = np.asarray(gyro_rad_s, dtype=float)
        roll, pitch, _ = self._euler
        p, q, r = self._rates
        cr, sr = math.cos(roll), math.sin(roll)
        cp = max(math.cos(pitch), 1e-3)
        tp = math.tan(pitch)
        # ZYX Euler kinematics
        self._euler += self.dt_s * np.array(
            [p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp]
        )
        self._x = self._x @ self._A.T

    def correct_mocap(self, t_s: float, pos_ned_m: FloatArray, quat: FloatArray) -> None:
        """Fuse one mocap sample (position NED m, attitude quaternion [w, x, y, z])."""
        pos = np.asarray(pos_ned_m, dtype=float)
        euler = np.array(euler_from_quat(np.asarray(quat, dtype=float)))
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(euler))):
            return
        if not self._have_mocap:
            self._x[:, 0] = pos
            self._x[:, 1] = 0.0
            self._euler = euler
            self._have_mocap = True
        else:
            innov = pos - self._x[:, 0]
            self._x += np.outer(innov, self._K)
            d = euler - self._euler
            d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
            self._euler += self.att_gain * d
        self._last_mocap_s = t_s

    def estimate(self) -> Estimate:
        return Estimate(
            pos_ned_m=self._x[:, 0].copy(),
            vel_ned_m_s=self._x[:, 1].copy(),
            euler_rad=self._euler.copy(),
            rates_rad_s=self._rates.copy(),
            mocap_age_s=self._t_s - self._last_mocap_s,
            valid=self._have_mocap,
        )
