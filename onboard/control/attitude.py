"""Attitude inner loop: per-axis LQR with the motor lag of Eq. (3.7) in its model, then the
mixer of Eq. (3.8).

For each of roll, pitch, yaw (NED Euler angles, FRD body rates, FRD torques) the model is
the small-angle rotational dynamics of Eq. (3.4)-(3.6) (the thesis's I_z under phi-double-dot
is read as I_x, see DESIGN.md) with the torque produced through the first-order motor lag of
Eq. (3.7); since every motor has the same lag w, each torque (a fixed combination of the four
thrusts, Eq. 3.8) has it too::

    angle' = rate,   rate' = tau / I,   tau' = w (tau_cmd - tau)

discretised with a zero-order hold at the loop rate; the gain comes from ``dlqr`` on
Q = diag(q_angle, q_rate, q_torque), R = r. The torque is not measured: the controller keeps
an estimate by running the motor-lag model (Eq. 3.7, exact ZOH) on the duties it actually
commanded, times the per-motor effectiveness it was told of, and reads the torques through
Eq. (3.8). The torque command then goes through :func:`~onboard.control.mixer.allocate`
(roll/pitch first, then thrust, then yaw) to four duties within [0.06, 0.1].
Pure math: numpy/scipy only, no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from onboard.control.lqr import dlqr
from onboard.control.mixer import MotorLimits, allocate_fast, allocate_yaw_first, torques_fast
from onboard.control.models import discretise
from onboard.control.types import FloatArray, Vector
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, K_MOTOR_N


def _triple(name: str, v: tuple[float, float, float], positive: bool) -> None:
    if len(v) != 3:
        raise ValueError(f"{name} must have 3 values (roll, pitch, yaw), got {v}")
    for x in v:
        if not math.isfinite(x) or (x <= 0 if positive else x < 0):
            raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} and finite, got {v}")


@dataclasses.dataclass(frozen=True, slots=True)
class AttitudeConfig:
    """Vehicle constants (Table 3.1) and LQR weights of the attitude loop.

    Parameters
    ----------
    inertia_kg_m2 : (I_x, I_y, I_z)
        Moments of inertia (kg m^2), Table 3.1: (0.03, 0.04, 0.03).
    arm_m : float
        l, centre to rotor (m), 0.2.
    c : float
        Thrust-to-moment factor (m), 1.
    k_motor_n : float
        K_motor of Eq. (3.7) (N per unit duty), 120.
    w_motor_rad_s : float
        Motor bandwidth w of Eq. (3.7) (rad/s), 15.
    rate_hz : float
        Loop rate (Hz), the discretisation rate of the LQR and of the torque estimate.
    deadband, duty_max : float
        HiQ duty range: 0.06 (stop) .. 0.1 (full).
    q_angle, q_rate, q_torque : (roll, pitch, yaw)
        State weights on angle (1/rad^2), rate (s^2/rad^2), torque (1/(N m)^2).
    r_torque : (roll, pitch, yaw)
        Input weight on the torque command (1/(N m)^2), > 0.
    ki_angle : (roll, pitch, yaw)
        Integral gain on the angle error (N m / (rad s)), >= 0; 0 = the pure LQR. It removes the
        steady tilt that a torque disturbance the model does not know (a weak motor, an offset
        payload) leaves against the proportional LQR.
    int_limit_n_m : (roll, pitch, yaw)
        Bound on the integral torque (N m), >= 0: anti-windup. Yaw 2.0: a motor that has lost
        20 % of its thrust without the loop being told needs 1.7 N m of it in hover (the
        torque estimate still counts that motor whole); 0.15 before held 10 % only to a
        standing 16 deg yaw error and 20 % to 41 deg.
    int_band_rad, int_rest_rad_s : (roll, pitch, yaw)
        Conditional integration: the integral runs while the wrapped angle error is within
        ``int_band_rad`` (rad) or the body rate within ``int_rest_rad_s`` (rad/s); both > 0,
        inf allowed. Yaw 0.1 and 0.1: a yaw set-point step (45 deg) wound the integral up during
        the turn and left a 2.3 deg overshoot that took > 10 s to bleed off; an error that
        persists at rest (a weak motor's yaw torque) is still integrated away.
    """

    inertia_kg_m2: tuple[float, float, float] = (0.03, 0.04, 0.03)
    arm_m: float = 0.2
    c: float = 1.0
    k_motor_n: float = K_MOTOR_N
    w_motor_rad_s: float = 15.0
    rate_hz: float = 100.0
    deadband: float = DUTY_DEADBAND
    duty_max: float = DUTY_MAX
    q_angle: tuple[float, float, float] = (400.0, 400.0, 100.0)
    q_rate: tuple[float, float, float] = (4.0, 4.0, 4.0)
    q_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    r_torque: tuple[float, float, float] = (16.0, 16.0, 16.0)
    ki_angle: tuple[float, float, float] = (0.0, 0.0, 0.0)
    int_limit_n_m: tuple[float, float, float] = (0.3, 0.3, 2.0)
    int_band_rad: tuple[float, float, float] = (math.inf, math.inf, 0.1)
    int_rest_rad_s: tuple[float, float, float] = (math.inf, math.inf, 0.1)

    def __post_init__(self) -> None:
        _triple("inertia_kg_m2", self.inertia_kg_m2, positive=True)
        for name in ("arm_m", "c", "k_motor_n", "w_motor_rad_s", "rate_hz", "duty_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 and finite, got {v}")
        if not (math.isfinite(self.deadband) and 0 <= self.deadband < self.duty_max):
            raise ValueError(f"deadband must be in [0, duty_max), got {self.deadband}")
        _triple("q_angle", self.q_angle, positive=False)
        _triple("q_rate", self.q_rate, positive=False)
        _triple("q_torque", self.q_torque, positive=False)
        _triple("r_torque", self.r_torque, positive=True)
        _triple("ki_angle", self.ki_angle, positive=False)
        _triple("int_limit_n_m", self.int_limit_n_m, positive=False)
        for name in ("int_band_rad", "int_rest_rad_s"):
            v = getattr(self, name)
            if len(v) != 3 or not all(b > 0 for b in v):
                raise ValueError(f"{name} must be 3 values > 0 (inf allowed), got {v}")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclasses.dataclass(frozen=True, slots=True)
class MotorCommand:
    """Output of the attitude loop: per-motor ``duty`` (0.06..0.1) and the steady-state
    ``thrust_n`` they ask for (N, actual thrust), ``saturated`` if the allocation cut
    anything, and the FRD torque command actually allocated (N m)."""

    duty: FloatArray
    thrust_n: FloatArray
    saturated: bool
    torque_frd_n_m: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(3))


def attitude_axis_model(
    inertia_kg_m2: float, w_motor_rad_s: float, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """ZOH (A, B) of [angle, rate, torque] with input torque command (one axis)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / inertia_kg_m2], [0.0, 0.0, -w_motor_rad_s]])
    B = np.array([[0.0], [0.0], [w_motor_rad_s]])
    m = discretise(A, B, np.eye(3), dt_s)
    return m.A, m.B


def _vec3(v: Any, name: str) -> tuple[float, float, float]:
    """Three finite Python floats from a 3-sequence or array (the per-tick edge check)."""
    if isinstance(v, np.ndarray):
        v = (v if v.ndim == 1 else v.reshape(-1)).tolist()
    try:
        if isinstance(v, (str, bytes)):
            raise TypeError
        va, vb, vc = v
        a, b, c = float(va), float(vb), float(vc)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite values, got {v!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"{name} must be 3 finite values, got {[a, b, c]}")
    return a, b, c


class AttitudeController:
    """Roll/pitch/yaw LQR with motor-lag model, Eq. (3.4)-(3.8).

    Build it from an :class:`AttitudeConfig` or from its fields as keywords, e.g.
    ``AttitudeController(inertia_kg_m2=(0.03, 0.04, 0.03), arm_m=0.2, rate_hz=100)``.

    The gains come from ``dlqr`` (numpy) at construction; the per-tick :meth:`update` runs on
    Python floats (gains, limits and the thrust estimate held as tuples), which on 3- and
    4-vectors is several times cheaper than numpy's per-call overhead.
    """

    def __init__(self, config: AttitudeConfig | None = None, **overrides: Any) -> None:
        cfg = config if config is not None else AttitudeConfig()
        if overrides:
            cfg = dataclasses.replace(cfg, **overrides)
        self.config = cfg
        K = np.zeros((3, 3))
        for i in range(3):
            A, B = attitude_axis_model(cfg.inertia_kg_m2[i], cfg.w_motor_rad_s, cfg.dt_s)
            Q = np.diag([cfg.q_angle[i], cfg.q_rate[i], cfg.q_torque[i]])
            K[i] = dlqr(A, B, Q, np.array([[cfg.r_torque[i]]]))[0]
        self._K = K
        # rows of K as float tuples for the per-tick path
        self._k_rows: tuple[tuple[float, ...], ...] = tuple(tuple(r) for r in K.tolist())
        self._lag = math.exp(-cfg.w_motor_rad_s * cfg.dt_s)  # exact ZOH of Eq. (3.7)
        self._one_minus_lag = 1.0 - self._lag
        self._consts = (cfg.arm_m, cfg.c, cfg.k_motor_n, cfg.deadband, cfg.duty_max)
        self._lim = MotorLimits.build(None, cfg.k_motor_n, cfg.deadband, cfg.duty_max)
        self._thrust_hat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._int = [0.0, 0.0, 0.0]  # integral torque (N m) per axis
        # whether an error outside int_band_rad integrates at rest (int_rest_rad_s): not on the
        # floor, where a heading the vehicle cannot turn to (yaw held by the ground) would wind
        # the integral up to its bound (the onboard's control stack clears it below 0.1 m)
        self.rest_integration = True
        # the allocation's priority: roll/pitch, thrust, yaw (False); roll/pitch, yaw, thrust
        # (True: authority lost, see mixer.allocate_yaw_first)
        self.yaw_first = False

    @property
    def gains(self) -> FloatArray:
        """K (3, 3): rows roll, pitch, yaw; columns angle, rate, torque."""
        return self._K.copy()

    @property
    def thrust_estimate_n(self) -> FloatArray:
        """Internal estimate of the four motor thrusts (N)."""
        return np.array(self._thrust_hat)

    @property
    def torque_estimate_n_m(self) -> FloatArray:
        """Estimated FRD torques (N m) from the thrust estimate, Eq. (3.8)."""
        return np.array(torques_fast(self._thrust_hat, self.config.arm_m, self.config.c))

    @property
    def effectiveness(self) -> FloatArray:
        """Per-motor effectiveness in use (4,), as last set by :meth:`set_effectiveness`."""
        return np.array(self._lim.eff)

    def set_effectiveness(self, eff4: Vector) -> None:
        """Per-motor effectiveness in [0, 1] (fault notice, section 4.4.2)."""
        cfg = self.config
        try:
            self._lim = MotorLimits.build(eff4, cfg.k_motor_n, cfg.deadband, cfg.duty_max)
        except ValueError:
            raise ValueError(f"eff4 must be 4 values in [0, 1], got {eff4}") from None

    def reset(self, thrust_n: Vector | None = None) -> None:
        """Forget the thrust estimate: motors at rest, or at ``thrust_n`` (4, N)."""
        self._int = [0.0, 0.0, 0.0]
        if thrust_n is None:
            self._thrust_hat = (0.0, 0.0, 0.0, 0.0)
            return
        f = np.asarray(thrust_n, dtype=float).reshape(-1)
        if f.shape != (4,) or not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError(f"thrust_n must be 4 finite values >= 0, got {thrust_n}")
        f0, f1, f2, f3 = f.tolist()
        self._thrust_hat = (f0, f1, f2, f3)

    def update(
        self,
        euler_rad: Vector,
        rates_rad_s: Vector,
        cmd_euler_rad: Vector,
        thrust_n: float,
    ) -> MotorCommand:
        """One loop step.

        Parameters
        ----------
        euler_rad : (roll, pitch, yaw)
            Measured NED Euler angles (rad).
        rates_rad_s : (p, q, r)
            Measured FRD body rates (rad/s).
        cmd_euler_rad : (roll, pitch, yaw)
            Commanded angles (rad); yaw normally 0.
        thrust_n : float
            Collective thrust u1 wanted (N), >= 0.
        """
        a0, a1, a2 = _vec3(euler_rad, "euler_rad")
        w0, w1, w2 = _vec3(rates_rad_s, "rates_rad_s")
        c0, c1, c2 = _vec3(cmd_euler_rad, "cmd_euler_rad")
        try:
            if isinstance(thrust_n, (str, bytes)):
                raise TypeError
            thrust = float(thrust_n)
        except (TypeError, ValueError):
            raise ValueError(f"thrust_n must be finite and >= 0, got {thrust_n!r}") from None
        if not (math.isfinite(thrust) and thrust >= 0):
            raise ValueError(f"thrust_n must be finite and >= 0, got {thrust_n}")
        arm, c, k_motor, deadband, duty_max = self._consts
        # torque estimate from the thrust estimate, Eq. (3.8)
        t0, t1, t2 = torques_fast(self._thrust_hat, arm, c)
        (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = self._k_rows
        two_pi = 2.0 * math.pi
        # u = -K x per axis, x = [wrapped angle error, rate, torque]
        e_r = (a0 - c0 + math.pi) % two_pi - math.pi
        e_p = (a1 - c1 + math.pi) % two_pi - math.pi
        e_y = (a2 - c2 + math.pi) % two_pi - math.pi
        tau_r = -(k00 * e_r + k01 * w0 + k02 * t0)
        tau_p = -(k10 * e_p + k11 * w1 + k12 * t1)
        tau_y = -(k20 * e_y + k21 * w2 + k22 * t2)
        ki = self.config.ki_angle
        if ki[0] or ki[1] or ki[2]:
            dt, lim_i, acc = self.config.dt_s, self.config.int_limit_n_m, self._int
            band, rest = self.config.int_band_rad, self.config.int_rest_rad_s
            at_rest_ok = self.rest_integration
            for i, (e, w) in enumerate(((e_r, w0), (e_p, w1), (e_y, w2))):
                if -band[i] <= e <= band[i] or (at_rest_ok and -rest[i] <= w <= rest[i]):
                    acc[i] = max(-lim_i[i], min(lim_i[i], acc[i] - ki[i] * e * dt))
            tau_r += acc[0]
            tau_p += acc[1]
            tau_y += acc[2]
        lim = self._lim
        alloc = allocate_yaw_first if self.yaw_first else allocate_fast
        f, duty, saturated, _, _ = alloc(
            thrust, tau_r, tau_p, tau_y, arm, c, deadband, duty_max, lim
        )
        # Eq. (3.7), exact ZOH, on the duties actually commanded. The steady-state thrust
        # is eff K max(0, clip(duty, 0, duty_max) - deadband); the allocated duties already
        # lie in [deadband, duty_max], so that is exactly eff K (duty - deadband).
        lag, gain = self._lag, self._one_minus_lag
        e0, e1, e2, e3 = lim.eff
        h0, h1, h2, h3 = self._thrust_hat
        d0, d1, d2, d3 = duty
        self._thrust_hat = (
            lag * h0 + gain * (e0 * (k_motor * (d0 - deadband))),
            lag * h1 + gain * (e1 * (k_motor * (d1 - deadband))),
            lag * h2 + gain * (e2 * (k_motor * (d2 - deadband))),
            lag * h3 + gain * (e3 * (k_motor * (d3 - deadband))),
        )
        out = np.array((*duty, *f, *torques_fast(f, arm, c)))  # one allocation, three views
        # positional: duty, thrust_n, saturated, torque_frd_n_m
        return MotorCommand(out[0:4], out[4:8], saturated, out[8:11])
