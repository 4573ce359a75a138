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


def _floats(x: object, n: int) -> tuple[float, ...] | None:
    """``n`` finite Python floats from a sequence or array, or None if it is not that."""
    if isinstance(x, np.ndarray):
        x = x.reshape(-1).tolist()
    try:
        v = tuple(float(a) for a in x)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return None
    if len(v) != n:
        return None
    for a in v:
        if not math.isfinite(a):
            return None
    return v


class Estimator:
    """Complementary attitude filter + per-axis position/velocity Kalman filter.

    The gain is designed with scipy at construction; :meth:`predict` and
    :meth:`correct_mocap` (every tick) run on Python floats. Samples that are not finite
    (or have the wrong length) are dropped and counted in ``rejected_gyro`` /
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
        A = np.array([[1.0, dt_s], [0.0, 1.0]])
        C = np.array([[1.0, 0.0]])
        G = np.array([[0.5 * dt_s**2], [dt_s]])
        Q = G @ G.T * accel_noise_m_s2**2
        R = np.array([[pos_noise_m**2]])
        P = solve_discrete_are(A.T, C.T, Q, R)
        self._K = (P @ C.T / (C @ P @ C.T + R)).ravel()  # steady-state filter gain
        self._A = A
        self._k_pos, self._k_vel = (float(k) for k in self._K)
        self.rejected_gyro = 0
        self.rejected_mocap = 0
        self.reset()

    @property
    def gain(self) -> FloatArray:
        """Steady-state Kalman gain [position, velocity] of each axis filter."""
        return self._K.copy()

    def reset(self) -> None:
        # per axis [pos, vel], kept as Python floats
        self._pos = [0.0, 0.0, 0.0]
        self._vel = [0.0, 0.0, 0.0]
        self._euler = (0.0, 0.0, 0.0)
        self._rates = (0.0, 0.0, 0.0)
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
        pos, vel = self._pos, self._vel
        # constant-velocity model per axis: pos += dt vel
        pos[0] = pos[0] + dt * vel[0]
        pos[1] = pos[1] + dt * vel[1]
        pos[2] = pos[2] + dt * vel[2]
        g = _floats(gyro_rad_s, 3)
        if g is None:
            self.rejected_gyro += 1
            return
        self._rates = g
        p, q, r = g
        roll, pitch, yaw = self._euler
        cr, sr = math.cos(roll), math.sin(roll)
        cp = max(math.cos(pitch), 1e-3)
        tp = math.tan(pitch)
        # ZYX Euler kinematics
        qr = q * sr + r * cr
        self._euler = (
            roll + dt * (p + qr * tp), pitch + dt * (q * cr - r * sr), yaw + dt * (qr / cp)
        )

    def correct_mocap(self, t_s: float, pos_ned_m: FloatArray, quat: FloatArray) -> None:
        """Fuse one mocap sample (position NED m, attitude quaternion [w, x, y, z]) taken at
        ``t_s`` (s). A sample that is not 3 + 4 finite values is counted and dropped."""
        pos = _floats(pos_ned_m, 3)
        qt = _floats(quat, 4)
        if pos is None or qt is None:
            self.rejected_mocap += 1
            return
        euler = euler_from_quat(qt)
        if not self._have_mocap:
            self._pos = list(pos)
            self._vel = [0.0, 0.0, 0.0]
            self._euler = euler
            self._have_mocap = True
        else:
            kp, kv = self._k_pos, self._k_vel
            xp, xv = self._pos, self._vel
            for i in range(3):
                innov = pos[i] - xp[i]
                xp[i] = xp[i] + innov * kp
                xv[i] = xv[i] + innov * kv
            g = self.att_gain
            e0, e1, e2 = self._euler
            d2 = ((euler[2] - e2) + math.pi) % (2 * math.pi) - math.pi
            self._euler = (e0 + g * (euler[0] - e0), e1 + g * (euler[1] - e1), e2 + g * d2)
        self._last_mocap_s = t_s

    def estimate(self) -> Estimate:
        return Estimate(
            pos_ned_m=np.array(self._pos),
            vel_ned_m_s=np.array(self._vel),
            euler_rad=np.array(self._euler),
            rates_rad_s=np.array(self._rates),
            mocap_age_s=self._t_s - self._last_mocap_s,
            valid=self._have_mocap,
        )
