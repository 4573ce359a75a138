"""Motor mixer and the HiQ PWM-duty <-> thrust map, Eq. (3.7)-(3.8).

Motor places in the body frame FRD, a "+" frame (see ``shared/DESIGN.md`` section 3):
motor 1 right, motor 2 front, motor 3 left, motor 4 rear. Front/rear spin one way,
left/right the other. Eq. (3.8) with that numbering::

    u1 = F1 + F2 + F3 + F4        (collective thrust, N)
    u2 = F4 - F2                  (pitch input, N)
    u3 = F3 - F1                  (roll input, N)
    u4 = F1 - F2 + F3 - F4        (yaw input, N)

and the physical torques about the FRD axes (N m)::

    roll_frd  =  l * u3 = l * (F3 - F1)
    pitch_frd = -l * u2 = l * (F2 - F4)
    yaw_frd   = -c * u4 = c * (F2 + F4 - F1 - F3)

Eq. (3.7) in steady state: F = K_motor * max(0, duty - 0.06), duty limited to [0, 0.1]; the
dead band makes 0.06..0.1 the working range. Pure math: numpy only, no I/O.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from onboard.control.types import FloatArray

G_M_S2 = 9.81
K_MOTOR_N = 120.0  # Table 3.1
DEADBAND_DUTY = 0.06  # HiQ: 0.06 is motor stop
DUTY_MAX = 0.1  # HiQ full scale
ARM_M = 0.2  # Table 3.1, l
YAW_C = 1.0  # Table 3.1, c (thrust-to-moment factor)

# Eq. (3.8): u = M F with motors (1 right, 2 front, 3 left, 4 rear)
MIX_MATRIX: FloatArray = np.array(
    [
        [1.0, 1.0, 1.0, 1.0],
        [0.0, -1.0, 0.0, 1.0],
        [-1.0, 0.0, 1.0, 0.0],
        [1.0, -1.0, 1.0, -1.0],
    ]
)


def _as_vec4(x: FloatArray | list[float] | tuple[float, ...], name: str) -> FloatArray:
    raw = np.asarray(x, dtype=float)
    a = raw.reshape(-1)
    if a.shape != (4,):
        raise ValueError(f"{name} must have 4 elements, got shape {raw.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def mix(thrust_n: FloatArray) -> FloatArray:
    """Eq. (3.8): inputs u = [u1, u2, u3, u4] (N) from the four motor thrusts F (N)."""
    return MIX_MATRIX @ _as_vec4(thrust_n, "thrust_n")


def unmix(u: FloatArray) -> FloatArray:
    """Exact inverse of Eq. (3.8): motor thrusts F (N) from u = [u1, u2, u3, u4] (N).

    Written out so the inverse is exact in floating point up to rounding:
    F1 = (u1+u4)/4 - u3/2, F3 = (u1+u4)/4 + u3/2, F2 = (u1-u4)/4 - u2/2, F4 = (u1-u4)/4 + u2/2.
    """
    u1, u2, u3, u4 = _as_vec4(u, "u")
    s13 = 0.25 * (u1 + u4)  # (F1 + F3) / 2
    s24 = 0.25 * (u1 - u4)  # (F2 + F4) / 2
    return np.array([s13 - 0.5 * u3, s24 - 0.5 * u2, s13 + 0.5 * u3, s24 + 0.5 * u2])


def torques_from_thrusts(
    thrust_n: FloatArray, arm_m: float = ARM_M, c: float = YAW_C
) -> FloatArray:
    """Physical torques [roll, pitch, yaw] about the FRD axes (N m) from motor thrusts (N)."""
    u = mix(thrust_n)
    return np.array([arm_m * u[2], -arm_m * u[1], -c * u[3]])


def u_from_thrust_torque(
    thrust_n: float, torque_frd_n_m: FloatArray, arm_m: float = ARM_M, c: float = YAW_C
) -> FloatArray:
    """Eq. (3.8) inputs u from collective thrust (N) and FRD torques (N m)."""
    tau = np.asarray(torque_frd_n_m, dtype=float).reshape(-1)
    if tau.shape != (3,):
        raise ValueError(f"torque_frd_n_m must have 3 elements, got shape {tau.shape}")
    return np.array([float(thrust_n), -tau[1] / arm_m, tau[0] / arm_m, -tau[2] / c])


def thrust_from_duty(
    duty: FloatArray | float,
    k_motor_n: float = K_MOTOR_N,
    deadband: float = DEADBAND_DUTY,
    duty_max: float = DUTY_MAX,
) -> FloatArray:
    """Steady state of Eq. (3.7): F = K_motor * max(0, duty - deadband) (N).

    ``duty`` is clipped to the HiQ's physical range [0, duty_max] first (the card cannot
    output more). Non-finite duty raises ``ValueError``.
    """
    d = np.asarray(duty, dtype=float)
    if not np.all(np.isfinite(d)):
        raise ValueError(f"duty must be finite, got {d}")
    if k_motor_n <= 0:
        raise ValueError(f"k_motor_n must be > 0, got {k_motor_n}")
    d = np.clip(d, 0.0, duty_max)
    return k_motor_n * np.maximum(0.0, d - deadband)


def duty_from_thrust(
    thrust_n: FloatArray | float,
    k_motor_n: float = K_MOTOR_N,
    deadband: float = DEADBAND_DUTY,
    duty_max: float = DUTY_MAX,
) -> FloatArray:
    """Steady-state inverse of Eq. (3.7): duty = deadband + F / K_motor, saturated to
    [deadband, duty_max] (0.06..0.1). Non-finite thrust raises ``ValueError``."""
    f = np.asarray(thrust_n, dtype=float)
    if not np.all(np.isfinite(f)):
        raise ValueError(f"thrust_n must be finite, got {f}")
    if k_motor_n <= 0:
        raise ValueError(f"k_motor_n must be > 0, got {k_motor_n}")
    return np.clip(deadband + f / k_motor_n, deadband, duty_max)


def hover_duty(
    mass_kg: float, k_motor_n: float = K_MOTOR_N, deadband: float = DEADBAND_DUTY
) -> float:
    """Duty of each motor at hover: deadband + m g / (4 K_motor) (~0.0886 for 1.4 kg)."""
    if mass_kg <= 0:
        raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
    if k_motor_n <= 0:
        raise ValueError(f"k_motor_n must be > 0, got {k_motor_n}")
    return deadband + mass_kg * G_M_S2 / (4.0 * k_motor_n)


@dataclasses.dataclass(frozen=True, slots=True)
class Allocation:
    """Result of :func:`allocate`.

    ``thrust_n``: the four motor thrusts the allocation asks for (N, actual thrust, after
    effectiveness); ``duty``: the PWM duties that produce them in steady state (0.06..0.1);
    ``saturated``: any of the requests below was cut; ``rp_scale`` / ``yaw_scale``: factor
    in [0, 1] applied to the roll/pitch and yaw torques; ``thrust_total_n``: collective thrust
    actually allocated (N); ``torque_frd_n_m``: torques actually allocated (N m).
    """

    thrust_n: FloatArray
    duty: FloatArray
    saturated: bool
    rp_scale: float
    yaw_scale: float
    thrust_total_n: float
    torque_frd_n_m: FloatArray


def _max_scale(base: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    """Largest s in [0, 1] with lo <= base + s d <= hi elementwise (base within bounds)."""
    s = 1.0
    for bi, di, li, hi_i in zip(base, d, lo, hi, strict=True):
        if di > 1e-15:
            s = min(s, max(0.0, (hi_i - bi) / di))
        elif di < -1e-15:
            s = min(s, max(0.0, (li - bi) / di))
    return s


def allocate(
    thrust_n: float,
    torque_frd_n_m: FloatArray,
    arm_m: float = ARM_M,
    c: float = YAW_C,
    k_motor_n: float = K_MOTOR_N,
    deadband: float = DEADBAND_DUTY,
    duty_max: float = DUTY_MAX,
    effectiveness: FloatArray | None = None,
) -> Allocation:
    """Motor thrusts and duties for a collective thrust and FRD torques, saturating gracefully.

    Priority (documented choice): **roll/pitch torque first, then collective thrust, then
    yaw**. (1) If the roll/pitch differential alone does not fit in the per-motor range
    [0, eff_i * K_motor * (duty_max - deadband)], it is scaled down (direction kept) to the
    largest scale that fits; (2) the collective thrust is then moved as little as needed so
    that every motor is within range (so altitude gives way before attitude); (3) the yaw
    differential is scaled into the headroom that is left (the thesis holds yaw at zero and
    treats it as the least important axis).

    Parameters
    ----------
    thrust_n : float
        Requested collective thrust u1 (N).
    torque_frd_n_m : array (3,)
        Requested torques [roll, pitch, yaw] about FRD axes (N m).
    arm_m, c : float
        Arm length l (m) and thrust-to-moment factor c (m), Table 3.1.
    k_motor_n, deadband, duty_max : float
        Eq. (3.7) motor gain (N per unit duty) and the HiQ duty range.
    effectiveness : array (4,), optional
        Per-motor effectiveness in [0, 1] (section 4.4.2); duty is raised by 1/eff so the
        actual thrust is as asked. A motor with effectiveness 0 gets duty ``deadband``.
    """
    if not np.isfinite(thrust_n):
        raise ValueError(f"thrust_n must be finite, got {thrust_n}")
    tau = np.asarray(torque_frd_n_m, dtype=float).reshape(-1)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"torque_frd_n_m must be 3 finite values, got {torque_frd_n_m}")
    eff = np.ones(4) if effectiveness is None else _as_vec4(effectiveness, "effectiveness")
    if np.any(eff < 0.0) or np.any(eff > 1.0):
        raise ValueError(f"effectiveness must be in [0, 1], got {eff.tolist()}")
    f_hi = eff * k_motor_n * (duty_max - deadband)
    f_lo = np.zeros(4)

    u = u_from_thrust_torque(thrust_n, tau, arm_m, c)
    # Per-motor differentials of the unmix (Eq. 3.8 inverse), split by axis.
    d_rp = unmix(np.array([0.0, u[1], u[2], 0.0]))
    d_yaw = unmix(np.array([0.0, 0.0, 0.0, u[3]]))

    # (1) roll/pitch scale: exists t with lo <= t + s d_rp <= hi  <=>  s (d_j - d_i) <= hi_j - lo_i
    rp_scale = 1.0
    for i, j in itertools.product(range(4), range(4)):
        gap = d_rp[j] - d_rp[i]
        if gap > 1e-15:
            rp_scale = min(rp_scale, max(0.0, (f_hi[j] - f_lo[i]) / gap))
    rp = rp_scale * d_rp
    # (2) collective per motor t, moved into the feasible interval
    t_lo = float(np.max(f_lo - rp))
    t_hi = float(np.min(f_hi - rp))
    t_req = 0.25 * float(thrust_n)
    t = min(max(t_req, t_lo), t_hi) if t_lo <= t_hi else t_lo
    base = t + rp
    # (3) yaw into the remaining headroom
    yaw_scale = _max_scale(base, d_yaw, f_lo, f_hi)
    f = np.clip(base + yaw_scale * d_yaw, f_lo, f_hi)

    duty = np.full(4, deadband)
    live = eff > 0.0
    duty[live] = deadband + f[live] / (eff[live] * k_motor_n)
    duty = np.clip(duty, deadband, duty_max)
    saturated = bool(rp_scale < 1.0 - 1e-12 or yaw_scale < 1.0 - 1e-12 or abs(t - t_req) > 1e-12)
    return Allocation(
        thrust_n=f,
        duty=duty,
        saturated=saturated,
        rp_scale=float(rp_scale),
        yaw_scale=float(yaw_scale),
        thrust_total_n=float(np.sum(f)),
        torque_frd_n_m=torques_from_thrusts(f, arm_m, c),
    )
