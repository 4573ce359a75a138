"""LQR set-point tracker with integral of error, Appendix A (Eq. A.5-A.10), and a ``dlqr``.

The thesis designs K = lqr(A~, B~, Q, R) in continuous time on the augmented model
(A.9)-(A.10): state x~ = [x; z_d] with z_d = integral of (y - y_d) (A.8). Here the same design
is done **in discrete time**: the axis model of Eq. (3.9)-(3.11) is discretised with a
zero-order hold at ``ts_s`` (``models.axis_discrete``), augmented with the forward-Euler
integrator z(k+1) = z(k) + ts (y(k) - r(k)) (the sampled A.8), and K comes from
``onboard.control.linalg.solve_discrete_are`` (numpy) on that pair (``dlqr``). Law (A.6)::

    u = -K [pos_hat - r, vel_hat - r_rate, z]

The integrator runs on the *measured* position, so any equilibrium of the closed loop has
zero offset, even with model error (a heavier plant, a constant disturbance). Position and
velocity come from a steady-state Kalman filter on the ZOH model driven by the applied u.
Anti-windup: conditional integration (z frozen while the output is saturated and the error
would drive it further). Pure math: numpy only, no I/O.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from onboard.control.linalg import solve_discrete_are
from onboard.control.models import axis_discrete
from onboard.control.types import Axis, AxisCommand, AxisControllerBase, AxisReference, FloatArray

_AXES = ("north", "east", "alt")


def dlqr(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray) -> FloatArray:
    """Discrete LQR gain K for x(k+1) = A x + B u, cost sum x'Qx + u'Ru, law u = -K x.

    K = (R + B'PB)^-1 B'PA with P the stabilising solution of the discrete algebraic
    Riccati equation (``onboard.control.linalg.solve_discrete_are``, doubling algorithm).

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) array, symmetric positive semi-definite
    R : (m, m) array, symmetric positive definite

    Returns
    -------
    K : (m, n) array
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    n, m = B.shape
    if A.shape != (n, n):
        raise ValueError(f"A must be ({n}, {n}), got {A.shape}")
    if Q.shape != (n, n):
        raise ValueError(f"Q must be ({n}, {n}), got {Q.shape}")
    if R.shape != (m, m):
        raise ValueError(f"R must be ({m}, {m}), got {R.shape}")
    for name, M in (("A", A), ("B", B), ("Q", Q), ("R", R)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name} must be finite")
    if np.any(np.linalg.eigvalsh(0.5 * (R + R.T)) <= 0):
        raise ValueError("R must be positive definite")
    P = solve_discrete_are(A, B, Q, R)
    return np.asarray(np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), dtype=np.float64)


def kalman_gain(A: FloatArray, C: FloatArray, Qn: FloatArray, Rn: FloatArray) -> FloatArray:
    """Steady-state Kalman *filter* gain L (correction x = x_pred + L (y - C x_pred))."""
    P = solve_discrete_are(A.T, C.T, Qn, Rn)  # a-priori covariance
    S = C @ P @ C.T + Rn
    return P @ C.T @ np.linalg.inv(S)


@dataclasses.dataclass(frozen=True, slots=True)
class LqrTrackerConfig:
    """Weights and limits of the App. A tracker of one axis.

    Parameters
    ----------
    q_pos : float
        Weight on position error (1/m^2), >= 0.
    q_vel : float
        Weight on velocity error (s^2/m^2), >= 0.
    q_int : float
        Weight on the integral of position error (1/(m s)^2), > 0.
    r : float
        Weight on the input (1/unit^2), > 0.
    ts_s : float
        Sample time (s), > 0.
    u_min, u_max : float
        Hard output bounds (sin of tilt, or Lift N), u_min < u_max.
    obs_accel_std : float
        Process noise of the observer: acceleration std (m/s^2), > 0.
    obs_meas_std_m : float
        Measurement noise of the observer: position std (m), > 0.
    """

    q_pos: float
    q_vel: float
    q_int: float
    r: float
    ts_s: float
    u_min: float
    u_max: float
    obs_accel_std: float = 1.0
    obs_meas_std_m: float = 0.002

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = float(getattr(self, f.name))
            if not math.isfinite(v):
                raise ValueError(f"{f.name} must be finite, got {v}")
        for name in ("q_pos", "q_vel"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("q_int", "r", "ts_s", "obs_accel_std", "obs_meas_std_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min must be < u_max, got u_min={self.u_min}, u_max={self.u_max}")


class LqrTracker(AxisControllerBase):
    """App. A tracker (A.7)-(A.10) of one axis, an ``AxisController``.

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    mass_kg : float
        Model mass (kg), > 0 (only the alt axis depends on it).
    config : LqrTrackerConfig
    """

    def __init__(self, axis: Axis, mass_kg: float, config: LqrTrackerConfig) -> None:
        if axis not in _AXES:
            raise ValueError(f"axis must be one of {_AXES}, got {axis!r}")
        if not (math.isfinite(mass_kg) and mass_kg > 0):
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        self.axis: Axis = axis
        self.mass_kg = float(mass_kg)
        self._cfg = config
        self._gain = 1.0
        self._design()
        self._x_hat = np.zeros(2)
        self._z = 0.0
        self._u_prev = 0.0
        self._pending_u: float | None = None
        self._started = False
        self._last_err = np.zeros(2)

    @property
    def ts_s(self) -> float:
        return self._cfg.ts_s

    @property
    def config(self) -> LqrTrackerConfig:
        return self._cfg

    @property
    def K(self) -> FloatArray:
        """Gain (1, 3) on [pos error, vel error, integral]."""
        return self._K.copy()

    @property
    def integral(self) -> float:
        return self._z

    def _design(self) -> None:
        cfg = self._cfg
        m = axis_discrete(self.axis, self.mass_kg, cfg.ts_s, gain=self._gain)
        self._model = m
        # Sampled (A.9): x~ = [pos, vel, z], z(k+1) = z(k) + ts (pos - r)
        Aa = np.zeros((3, 3))
        Aa[:2, :2] = m.A
        Aa[2, :2] = cfg.ts_s * m.C[0]
        Aa[2, 2] = 1.0
        Ba = np.vstack([m.B, [[0.0]]])
        self._K = dlqr(Aa, Ba, np.diag([cfg.q_pos, cfg.q_vel, cfg.q_int]), np.array([[cfg.r]]))
        # Observer noise: white acceleration on the ZOH model
        ts = cfg.ts_s
        G = np.array([[0.5 * ts * ts], [ts]])
        Qn = (cfg.obs_accel_std**2) * (G @ G.T) + 1e-12 * np.eye(2)
        Rn = np.array([[cfg.obs_meas_std_m**2]])
        self._L = kalman_gain(m.A, m.C, Qn, Rn)

    def reset(self, y_meas: float, u_prev: float) -> None:
        """Observer at rest at ``y_meas``; the integral is set at the next update so its
        output equals ``u_prev`` (clipped to bounds)."""
        for name, v in (("y_meas", y_meas), ("u_prev", u_prev)):
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v}")
        self._x_hat = np.array([float(y_meas), 0.0])
        self._u_prev = float(u_prev)
        self._pending_u = float(u_prev)
        self._started = True

    def set_effectiveness(self, effectiveness: float, relax_du: bool = True) -> None:
        """Input gain now ``effectiveness`` in (0, 1]: model and K are redesigned; the
        integral is moved so the output at the last operating point is unchanged.
        ``relax_du`` is accepted for the protocol (no du bound here)."""
        if not (math.isfinite(effectiveness) and 0.0 < effectiveness <= 1.0):
            raise ValueError(f"effectiveness must be in (0, 1], got {effectiveness}")
        k_old = self._K[0]
        u_old = -(k_old[0] * self._last_err[0] + k_old[1] * self._last_err[1] + k_old[2] * self._z)
        self._gain = float(effectiveness)
        self._design()
        k = self._K[0]
        if abs(k[2]) > 1e-15:
            self._z = -(u_old + k[0] * self._last_err[0] + k[1] * self._last_err[1]) / k[2]

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        """One step with the measured position ``y_meas`` (m). ``ValueError`` if non-finite."""
        y = float(y_meas)
        r = float(ref.setpoint)
        for name, v in (("y_meas", y), ("ref.setpoint", r), ("ref.rate", float(ref.rate))):
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        cfg, mdl = self._cfg, self._model
        if not self._started:
            self._x_hat = np.array([y, 0.0])
            self._started = True
        else:
            # Kalman filter: predict with the applied u, then correct with y
            x_pred = mdl.A @ self._x_hat + mdl.B[:, 0] * self._u_prev
            self._x_hat = x_pred + self._L[:, 0] * (y - x_pred[0])
        err = np.array([self._x_hat[0] - r, self._x_hat[1] - float(ref.rate)])
        k = self._K[0]
        if self._pending_u is not None:
            target = min(max(self._pending_u, cfg.u_min), cfg.u_max)
            self._z = -(target + k[0] * err[0] + k[1] * err[1]) / k[2]
            self._pending_u = None
        u_raw = -(k[0] * err[0] + k[1] * err[1] + k[2] * self._z)
        u = min(max(u_raw, cfg.u_min), cfg.u_max)
        # (A.8) sampled, with conditional integration as anti-windup; the integrator runs
        # on the measured output so the offset is zero at any equilibrium
        e_int = y - r
        dz = cfg.ts_s * e_int
        # -k[2]*dz is the change of u the integration would cause
        pushing_out = (u_raw >= cfg.u_max and -k[2] * dz > 0) or (
            u_raw <= cfg.u_min and -k[2] * dz < 0
        )
        if not pushing_out:
            self._z += dz
        self._last_err = err
        du = u - self._u_prev
        self._u_prev = u
        return AxisCommand(u=u, du=du, estimate=(float(self._x_hat[0]), float(self._x_hat[1])))
