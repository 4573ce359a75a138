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
from onboard.control.mixer import allocate, thrust_from_duty, torques_from_thrusts
from onboard.control.models import discretise
from onboard.control.types import FloatArray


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
    """

    inertia_kg_m2: tuple[float, float, float] = (0.03, 0.04, 0.03)
    arm_m: float = 0.2
    c: float = 1.0
    k_motor_n: float = 120.0
    w_motor_rad_s: float = 15.0
    rate_hz: float = 100.0
    deadband: float = 0.06
    duty_max: float = 0.1
    q_angle: tuple[float, float, float] = (400.0, 400.0, 100.0)
    q_rate: tuple[float, float, float] = (4.0, 4.0, 4.0)
    q_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    r_torque: tuple[float, float, float] = (16.0, 16.0, 16.0)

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


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def attitude_axis_model(
    inertia_kg_m2: float, w_motor_rad_s: float, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """ZOH (A, B) of [angle, rate, torque] with input torque command (one axis)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / inertia_kg_m2], [0.0, 0.0, -w_motor_rad_s]])
    B = np.array([[0.0], [0.0], [w_motor_rad_s]])
    m = discretise(A, B, np.eye(3), dt_s)
    return m.A, m.B


class AttitudeController:
    """Roll/pitch/yaw LQR with motor-lag model, Eq. (3.4)-(3.8).

    Build it from an :class:`AttitudeConfig` or from its fields as keywords, e.g.
    ``AttitudeController(inertia_kg_m2=(0.03, 0.04, 0.03), arm_m=0.2, rate_hz=100)``.
    """

    def __init__(self, config: AttitudeConfig | None = None, **overrides: Any) -> None:
        cfg = config if config is not None else AttitudeConfig()
        if overrides:
            cfg = dataclasses.replace(cfg, **overrides)
        self.config = cfg
        self._K = np.zeros((3, 3))
        for i in range(3):
            A, B = attitude_axis_model(cfg.inertia_kg_m2[i], cfg.w_motor_rad_s, cfg.dt_s)
            Q = np.diag([cfg.q_angle[i], cfg.q_rate[i], cfg.q_torque[i]])
            self._K[i] = dlqr(A, B, Q, np.array([[cfg.r_torque[i]]]))[0]
        self._lag = math.exp(-cfg.w_motor_rad_s * cfg.dt_s)  # exact ZOH of Eq. (3.7)
        self._eff = np.ones(4)
        self._thrust_hat = np.zeros(4)

    @property
    def gains(self) -> FloatArray:
        """K (3, 3): rows roll, pitch, yaw; columns angle, rate, torque."""
        return self._K.copy()

    @property
    def thrust_estimate_n(self) -> FloatArray:
        """Internal estimate of the four motor thrusts (N)."""
        return self._thrust_hat.copy()

    @property
    def torque_estimate_n_m(self) -> FloatArray:
        """Estimated FRD torques (N m) from the thrust estimate, Eq. (3.8)."""
        return torques_from_thrusts(self._thrust_hat, self.config.arm_m, self.config.c)

    def set_effectiveness(self, eff4: FloatArray) -> None:
        """Per-motor effectiveness in [0, 1] (fault notice, section 4.4.2)."""
        e = np.asarray(eff4, dtype=float).reshape(-1)
        if e.shape != (4,) or not np.all(np.isfinite(e)) or np.any(e < 0) or np.any(e > 1):
            raise ValueError(f"eff4 must be 4 values in [0, 1], got {eff4}")
        self._eff = e.copy()

    def reset(self, thrust_n: FloatArray | None = None) -> None:
        """Forget the thrust estimate: motors at rest, or at ``thrust_n`` (4, N)."""
        if thrust_n is None:
            self._thrust_hat = np.zeros(4)
            return
        f = np.asarray(thrust_n, dtype=float).reshape(-1)
        if f.shape != (4,) or not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError(f"thrust_n must be 4 finite values >= 0, got {thrust_n}")
        self._thrust_hat = f.copy()

    def update(
        self,
        euler_rad: FloatArray | tuple[float, float, float],
        rates_rad_s: FloatArray | tuple[float, float, float],
        cmd_euler_rad: FloatArray | tuple[float, float, float],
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
        cfg = self.config
        ang = np.asarray(euler_rad, dtype=float).reshape(-1)
        rat = np.asarray(rates_rad_s, dtype=float).reshape(-1)
        cmd = np.asarray(cmd_euler_rad, dtype=float).reshape(-1)
        for name, v in (("euler_rad", ang), ("rates_rad_s", rat), ("cmd_euler_rad", cmd)):
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite values, got {v.tolist()}")
        if not (math.isfinite(thrust_n) and thrust_n >= 0):
            raise ValueError(f"thrust_n must be finite and >= 0, got {thrust_n}")
        tau_hat = self.torque_estimate_n_m
        tau_cmd = np.empty(3)
        for i in range(3):
            e_ang = _wrap_pi(ang[i] - cmd[i])
            tau_cmd[i] = -(self._K[i] @ np.array([e_ang, rat[i], tau_hat[i]]))
        alloc = allocate(
            thrust_n,
            tau_cmd,
            arm_m=cfg.arm_m,
            c=cfg.c,
            k_motor_n=cfg.k_motor_n,
            deadband=cfg.deadband,
            duty_max=cfg.duty_max,
            effectiveness=self._eff,
        )
        # Eq. (3.7), exact ZOH, on the duties actually commanded
        f_ss = self._eff * thrust_from_duty(alloc.duty, cfg.k_motor_n, cfg.deadband, cfg.duty_max)
        self._thrust_hat = self._lag * self._thrust_hat + (1.0 - self._lag) * f_ss
        return MotorCommand(
            duty=alloc.duty,
            thrust_n=alloc.thrust_n,
            saturated=alloc.saturated,
            torque_frd_n_m=alloc.torque_frd_n_m,
        )
