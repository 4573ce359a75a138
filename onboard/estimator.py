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
from typing import Any

import numpy as np

from onboard.control.linalg import solve_discrete_are
from onboard.control.types import Vector
from qball_common.frames import FloatArray

_TWO_PI = 2.0 * math.pi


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


def _finite3(x: Any) -> tuple[float, float, float] | None:
    """Three finite Python floats from a 3-sequence or array, or None if it is not that."""
    if isinstance(x, np.ndarray):
        x = (x if x.ndim == 1 else x.reshape(-1)).tolist()
    elif isinstance(x, (str, bytes)):
        return None
    try:
        xa, xb, xc = x
        a, b, c = float(xa), float(xb), float(xc)
    except (TypeError, ValueError):
        return None
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
        return a, b, c
    return None


def _finite4(x: Any) -> tuple[float, float, float, float] | None:
    """Four finite Python floats from a 4-sequence or array, or None if it is not that."""
    if isinstance(x, np.ndarray):
        x = (x if x.ndim == 1 else x.reshape(-1)).tolist()
    elif isinstance(x, (str, bytes)):
        return None
    try:
        xa, xb, xc, xd = x
        a, b, c, d = float(xa), float(xb), float(xc), float(xd)
    except (TypeError, ValueError):
        return None
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d):
        return a, b, c, d
    return None



def position_filter(dt_s: float, pos_noise_m: float,
                    accel_noise_m_s2: float) -> tuple[FloatArray, FloatArray]:
    """The per-axis constant-velocity model A and its steady-state Kalman gain K (pos, vel).

    Process noise: a white acceleration of ``accel_noise_m_s2`` entering through
    G = [dt^2/2, dt]; measurement: the position with noise ``pos_noise_m``.
    """
    A = np.array([[1.0, dt_s], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    G = np.array([[0.5 * dt_s**2], [dt_s]])
    Q = G @ G.T * accel_noise_m_s2**2
    R = np.array([[pos_noise_m**2]])
    P = solve_discrete_are(A.T, C.T, Q, R)
    return A, (P @ C.T / (C @ P @ C.T + R)).ravel()


class Estimator:
    """Complementary attitude filter + per-axis position/velocity Kalman filter.

    The gain is designed at construction (numpy DARE, ``onboard.control.linalg``);
    :meth:`predict` and :meth:`correct_mocap` (every tick) run on Python floats. Samples that
    are not finite (or have the wrong length) are dropped and counted in ``rejected_gyro`` /
    ``rejected_mocap``; they never poison the state.

    Parameters
    ----------
    dt_s : float
        Tick period (s), > 0.
    att_gain : float
        Fraction of the mocap-minus-gyro attitude error corrected per mocap sample, [0, 1].
    pos_noise_m, accel_noise_m_s2 : float
        Measurement (m) and process (m/s^2) noise of the position filter, > 0.
    """

    def __init__(self, dt_s: float, att_gain: float = 0.2, pos_noise_m: float = 0.001,
                 accel_noise_m_s2: float = 2.0) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be > 0 and finite, got {dt_s}")
        if not (math.isfinite(att_gain) and 0.0 <= att_gain <= 1.0):
            raise ValueError(f"att_gain must be in [0, 1], got {att_gain}")
        for name, v in (("pos_noise_m", pos_noise_m), ("accel_noise_m_s2", accel_noise_m_s2)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 and finite, got {v}")
        self.dt_s = dt_s
        self.att_gain = att_gain
        self._A, self._K = position_filter(dt_s, pos_noise_m, accel_noise_m_s2)
        self._k_pos, self._k_vel = (float(k) for k in self._K)
        self.rejected_gyro = 0
        self.rejected_mocap = 0
        self.reset()

    @property
    def gain(self) -> FloatArray:
        """Steady-state Kalman gain [position, velocity] of each axis filter."""
        return self._K.copy()

    def reset(self) -> None:
        # the whole state as one list of Python floats:
        # [pos N, E, D (m), vel N, E, D (m/s), roll, pitch, yaw (rad), p, q, r (rad/s)]
        self._s = [0.0] * 12
        self._have_mocap = False
        self._last_mocap_s = -math.inf
        self._t_s = 0.0

    def predict(self, t_s: float, gyro_rad_s: FloatArray) -> None:
        """Advance one tick with the gyro (body rates FRD, rad/s) at time ``t_s`` (s).

        A non-finite gyro sample is counted and skipped for the attitude (rates and Euler
        angles are held); position still advances.
        """
        self._t_s = t_s
        dt = self.dt_s
        x = self._s
        # constant-velocity model per axis: pos += dt vel
        x[0] += dt * x[3]
        x[1] += dt * x[4]
        x[2] += dt * x[5]
        g = _finite3(gyro_rad_s)
        if g is None:
            self.rejected_gyro += 1
            return
        p, q, r = g
        x[9], x[10], x[11] = g
        roll, pitch = x[6], x[7]
        cr, sr = math.cos(roll), math.sin(roll)
        cp = max(math.cos(pitch), 1e-3)
        tp = math.tan(pitch)
        # ZYX Euler kinematics
        qr = q * sr + r * cr
        x[6] = roll + dt * (p + qr * tp)
        x[7] = pitch + dt * (q * cr - r * sr)
        x[8] = (x[8] + dt * (qr / cp) + math.pi) % _TWO_PI - math.pi  # yaw kept in [-pi, pi)

    def correct_mocap(self, t_s: float, pos_ned_m: Vector, quat: Vector) -> None:
        """Fuse one mocap sample (position NED m, attitude quaternion [w, x, y, z]) taken at
        ``t_s`` (s). A sample that is not 3 + 4 finite values is counted and dropped."""
        pos = _finite3(pos_ned_m)
        qt = _finite4(quat)
        if pos is None or qt is None:
            self.rejected_mocap += 1
            return
        # qball_common.frames.euler_from_quat written out on floats (ZYX, q = [w, x, y, z])
        qw, qx, qy, qz = qt
        sp = 2.0 * (qw * qy - qz * qx)
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(-1.0 if sp < -1.0 else (1.0 if sp > 1.0 else sp))
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        x = self._s
        if not self._have_mocap:
            x[0], x[1], x[2] = pos
            x[3] = x[4] = x[5] = 0.0
            x[6], x[7], x[8] = roll, pitch, yaw
            self._have_mocap = True
        else:
            kp, kv = self._k_pos, self._k_vel
            # steady-state Kalman update per axis: [pos, vel] += K (y - pos)
            i0, i1, i2 = pos[0] - x[0], pos[1] - x[1], pos[2] - x[2]
            x[0] += i0 * kp
            x[1] += i1 * kp
            x[2] += i2 * kp
            x[3] += i0 * kv
            x[4] += i1 * kv
            x[5] += i2 * kv
            # complementary filter toward the mocap attitude (yaw error wrapped)
            g = self.att_gain
            x[6] += g * (roll - x[6])
            x[7] += g * (pitch - x[7])
            y8 = x[8] + g * (((yaw - x[8]) + math.pi) % _TWO_PI - math.pi)
            x[8] = (y8 + math.pi) % _TWO_PI - math.pi
        self._last_mocap_s = t_s

    def estimate(self) -> Estimate:
        """The current estimate; its arrays are fresh (views of one new 12-array)."""
        a = np.array(self._s)
        # positional: pos_ned_m, vel_ned_m_s, euler_rad, rates_rad_s, mocap_age_s, valid
        return Estimate(a[0:3], a[3:6], a[6:9], a[9:12], self._t_s - self._last_mocap_s,
                        self._have_mocap)
