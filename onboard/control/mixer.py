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
import functools
import math
from typing import Any

import numpy as np

from onboard.control.types import FloatArray, Vector
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, G_M_S2, K_MOTOR_N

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
    deadband: float = DUTY_DEADBAND,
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
    deadband: float = DUTY_DEADBAND,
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
    mass_kg: float, k_motor_n: float = K_MOTOR_N, deadband: float = DUTY_DEADBAND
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


Float4 = tuple[float, float, float, float]


def _floats(x: Any, n: int, name: str) -> tuple[float, ...]:
    """``n`` finite Python floats from a sequence or array (any shape with ``n`` elements).

    Cheap edge check for the per-tick path: one ``tolist`` and ``math.isfinite`` per value,
    no numpy temporaries.
    """
    if isinstance(x, np.ndarray):
        x = x.reshape(-1).tolist()
    elif isinstance(x, (str, bytes)):
        raise ValueError(f"{name} must be {n} finite values, got {x!r}")
    try:
        v = tuple(map(float, x))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} finite values, got {x!r}") from None
    if len(v) != n:
        raise ValueError(f"{name} must have {n} elements, got {len(v)}")
    if not all(map(math.isfinite, v)):
        raise ValueError(f"{name} must be finite, got {list(v)}")
    return v


@dataclasses.dataclass(frozen=True, slots=True)
class MotorLimits:
    """Per-motor quantities of :func:`allocate` that only change with the configuration
    or a fault notice, precomputed once (Python floats, for the per-tick path).

    ``eff``: effectiveness in [0, 1]; ``eff_k_n``: eff_i * K_motor (N per unit duty);
    ``f_hi_n``: eff_i * K_motor * (duty_max - deadband), the largest actual thrust (N).
    """

    eff: Float4
    eff_k_n: Float4
    f_hi_n: Float4

    @staticmethod
    def build(
        effectiveness: object, k_motor_n: float, deadband: float, duty_max: float
    ) -> MotorLimits:
        """Validate ``effectiveness`` (4 values in [0, 1], or None for all 1) and precompute."""
        if not (math.isfinite(k_motor_n) and k_motor_n > 0.0):
            raise ValueError(f"k_motor_n must be > 0 and finite, got {k_motor_n}")
        if not (math.isfinite(duty_max) and math.isfinite(deadband) and deadband < duty_max):
            raise ValueError(f"need finite deadband < duty_max, got {deadband}, {duty_max}")
        eff = (1.0, 1.0, 1.0, 1.0) if effectiveness is None else _floats(
            effectiveness, 4, "effectiveness")
        for e in eff:
            if not 0.0 <= e <= 1.0:
                raise ValueError(f"effectiveness must be in [0, 1], got {list(eff)}")
        span = duty_max - deadband
        ek = tuple(e * k_motor_n for e in eff)
        # same evaluation order as eff * k_motor_n * (duty_max - deadband)
        return MotorLimits(eff, ek, tuple(x * span for x in ek))  # type: ignore[arg-type]


@functools.lru_cache(maxsize=32)
def _limits(
    eff: tuple[float, ...] | None, k_motor_n: float, deadband: float, duty_max: float
) -> MotorLimits:
    """:meth:`MotorLimits.build`, cached: the limits change only on a fault notice."""
    return MotorLimits.build(eff, k_motor_n, deadband, duty_max)


def allocate_fast(
    thrust_n: float,
    tau_roll: float,
    tau_pitch: float,
    tau_yaw: float,
    arm_m: float,
    c: float,
    deadband: float,
    duty_max: float,
    lim: MotorLimits,
) -> tuple[Float4, Float4, bool, float, float]:
    """The arithmetic of :func:`allocate` on Python floats, without validation.

    For the per-tick path; the caller guarantees finite inputs and a validated ``lim``.
    Returns ``(thrust_n (4,), duty (4,), saturated, rp_scale, yaw_scale)``. Bit for bit the
    same sequence of float operations as the documented algorithm of :func:`allocate`.
    """
    h0, h1, h2, h3 = lim.f_hi_n
    # Eq. (3.8) inputs u2 (pitch), u3 (roll), u4 (yaw) from the FRD torques
    u2 = -tau_pitch / arm_m
    u3 = tau_roll / arm_m
    u4 = -tau_yaw / c
    # Per-motor differentials (unmix of Eq. 3.8, written out), split by axis.
    r0 = 0.0 - 0.5 * u3
    r1 = 0.0 - 0.5 * u2
    r2 = 0.0 + 0.5 * u3
    r3 = 0.0 + 0.5 * u2
    y13 = 0.25 * (0.0 + u4)
    y24 = 0.25 * (0.0 - u4)

    # (1) roll/pitch scale: s (d_j - d_i) <= hi_j - 0 for all pairs; the binding i for each j
    # is the smallest d_i (float subtraction and division are monotone, so this equals the
    # min over all 16 pairs exactly).
    rmin = min(r0, r1, r2, r3)
    rp_scale = 1.0
    g = r0 - rmin
    if g > 1e-15 and h0 / g < rp_scale:
        rp_scale = h0 / g
    g = r1 - rmin
    if g > 1e-15 and h1 / g < rp_scale:
        rp_scale = h1 / g
    g = r2 - rmin
    if g > 1e-15 and h2 / g < rp_scale:
        rp_scale = h2 / g
    g = r3 - rmin
    if g > 1e-15 and h3 / g < rp_scale:
        rp_scale = h3 / g
    # (h_j >= 0 and gap > 0, so the scale is already >= 0)
    p0 = rp_scale * r0
    p1 = rp_scale * r1
    p2 = rp_scale * r2
    p3 = rp_scale * r3
    # (2) collective per motor t, moved into the feasible interval
    t_lo = max(0.0 - p0, 0.0 - p1, 0.0 - p2, 0.0 - p3)
    t_hi = min(h0 - p0, h1 - p1, h2 - p2, h3 - p3)
    t_req = 0.25 * thrust_n
    if t_lo <= t_hi:
        t = t_hi if t_req > t_hi else (t_lo if t_req < t_lo else t_req)
    else:
        t = t_lo
    b0 = t + p0
    b1 = t + p1
    b2 = t + p2
    b3 = t + p3
    # (3) yaw into the remaining headroom: motors 1, 3 move by y13, motors 2, 4 by
    # y24 = -y13 (exactly), so one sign test picks which bound each motor meets.
    if y13 > 1e-15:
        yaw_scale = min(1.0, (h0 - b0) / y13, (0.0 - b1) / y24, (h2 - b2) / y13, (0.0 - b3) / y24)
    elif y13 < -1e-15:
        yaw_scale = min(1.0, (0.0 - b0) / y13, (h1 - b1) / y24, (0.0 - b2) / y13, (h3 - b3) / y24)
    else:
        yaw_scale = 1.0
    if yaw_scale < 0.0:
        yaw_scale = 0.0
    f0 = b0 + yaw_scale * y13
    f1 = b1 + yaw_scale * y24
    f2 = b2 + yaw_scale * y13
    f3 = b3 + yaw_scale * y24
    f0 = h0 if f0 > h0 else (0.0 if f0 < 0.0 else f0)
    f1 = h1 if f1 > h1 else (0.0 if f1 < 0.0 else f1)
    f2 = h2 if f2 > h2 else (0.0 if f2 < 0.0 else f2)
    f3 = h3 if f3 > h3 else (0.0 if f3 < 0.0 else f3)

    k0, k1, k2, k3 = lim.eff_k_n
    d0 = deadband + f0 / k0 if k0 > 0.0 else deadband
    d1 = deadband + f1 / k1 if k1 > 0.0 else deadband
    d2 = deadband + f2 / k2 if k2 > 0.0 else deadband
    d3 = deadband + f3 / k3 if k3 > 0.0 else deadband
    d0 = duty_max if d0 > duty_max else (deadband if d0 < deadband else d0)
    d1 = duty_max if d1 > duty_max else (deadband if d1 < deadband else d1)
    d2 = duty_max if d2 > duty_max else (deadband if d2 < deadband else d2)
    d3 = duty_max if d3 > duty_max else (deadband if d3 < deadband else d3)
    saturated = rp_scale < 1.0 - 1e-12 or yaw_scale < 1.0 - 1e-12 or abs(t - t_req) > 1e-12
    return (f0, f1, f2, f3), (d0, d1, d2, d3), saturated, rp_scale, yaw_scale


def allocate_yaw_first(
    thrust_n: float,
    tau_roll: float,
    tau_pitch: float,
    tau_yaw: float,
    arm_m: float,
    c: float,
    deadband: float,
    duty_max: float,
    lim: MotorLimits,
) -> tuple[Float4, Float4, bool, float, float]:
    """:func:`allocate_fast` with yaw before the collective: roll/pitch, then yaw, then thrust.

    For a vehicle that has lost thrust authority (``onboard.health``): the weakest motor then
    sits at its bound, and with the collective allocated first the yaw differential has no
    headroom left in one direction, so a yaw disturbance that way spins the vehicle up
    unopposed (with Table 3.1's c = 1 and K6 = 0.001 N m s/rad there is nothing else to stop
    it). Yaw costs little thrust (|tau_yaw| / c N), so it goes first: (1) roll/pitch scaled to
    fit as in :func:`allocate_fast`; (2) the largest yaw scale s in [0, 1] for which some
    common collective t keeps every motor in [0, h_i], i.e. for every pair (i, j)
    ``p_j + s y_j - h_j <= p_i + s y_i``; (3) the collective moved into what remains.
    Same return values as :func:`allocate_fast`.
    """
    h = lim.f_hi_n
    u2, u3, u4 = -tau_pitch / arm_m, tau_roll / arm_m, -tau_yaw / c
    r = (-0.5 * u3, -0.5 * u2, 0.5 * u3, 0.5 * u2)
    y = (0.25 * u4, -0.25 * u4, 0.25 * u4, -0.25 * u4)
    rmin = min(r)
    rp_scale = 1.0
    for j in range(4):
        g = r[j] - rmin
        if g > 1e-15 and h[j] / g < rp_scale:
            rp_scale = h[j] / g
    p = [rp_scale * v for v in r]
    yaw_scale = 1.0
    for i in range(4):
        for j in range(4):
            # t <= h_j - p_j - s y_j and t >= -p_i - s y_i: need s (y_j - y_i) <= h_j - p_j + p_i
            gy = y[j] - y[i]
            if gy > 1e-15:
                yaw_scale = min(yaw_scale, (h[j] - p[j] + p[i]) / gy)
    yaw_scale = max(0.0, yaw_scale)
    b = [pv + yaw_scale * yv for pv, yv in zip(p, y, strict=True)]
    t_lo = max(-v for v in b)
    t_hi = min(hv - v for hv, v in zip(h, b, strict=True))
    t_req = 0.25 * thrust_n
    t = t_lo if t_lo > t_hi else min(t_hi, max(t_lo, t_req))
    f = [min(hv, max(0.0, t + v)) for hv, v in zip(h, b, strict=True)]
    duty = [min(duty_max, max(deadband, deadband + fv / k)) if k > 0.0 else deadband
            for fv, k in zip(f, lim.eff_k_n, strict=True)]
    saturated = rp_scale < 1.0 - 1e-12 or yaw_scale < 1.0 - 1e-12 or abs(t - t_req) > 1e-12
    return ((f[0], f[1], f[2], f[3]), (duty[0], duty[1], duty[2], duty[3]), saturated,
            rp_scale, yaw_scale)


def torques_fast(f: tuple[float, ...], arm_m: float, c: float) -> tuple[float, float, float]:
    """:func:`torques_from_thrusts` on four Python floats (no validation): FRD torques (N m)."""
    f0, f1, f2, f3 = f
    # Eq. (3.8): roll = l u3, pitch = -l u2, yaw = -c u4
    return arm_m * (f2 - f0), -arm_m * (f3 - f1), -c * (f0 - f1 + f2 - f3)


def allocate(
    thrust_n: float,
    torque_frd_n_m: Vector,
    arm_m: float = ARM_M,
    c: float = YAW_C,
    k_motor_n: float = K_MOTOR_N,
    deadband: float = DUTY_DEADBAND,
    duty_max: float = DUTY_MAX,
    effectiveness: Vector | None = None,
) -> Allocation:
    """Motor thrusts and duties for a collective thrust and FRD torques, saturating gracefully.

    Priority (documented choice): **roll/pitch torque first, then collective thrust, then
    yaw**. (1) If the roll/pitch differential alone does not fit in the per-motor range
    [0, eff_i * K_motor * (duty_max - deadband)], it is scaled down (direction kept) to the
    largest scale that fits; (2) the collective thrust is then moved as little as needed so
    that every motor is within range (so altitude gives way before attitude); (3) the yaw
    differential is scaled into the headroom that is left (the thesis holds yaw at zero and
    treats it as the least important axis). With the thrust authority lost the attitude loop
    uses :func:`allocate_yaw_first` instead (yaw before the collective).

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

    Notes
    -----
    The arithmetic is :func:`allocate_fast` on Python floats (numpy on 4-vectors costs more
    in call overhead than in math); callers that already hold a :class:`MotorLimits` and
    validated floats can call that directly.
    """
    try:
        if isinstance(thrust_n, (str, bytes)):
            raise TypeError
        thrust = float(thrust_n)
    except (TypeError, ValueError):
        raise ValueError(f"thrust_n must be a finite number, got {thrust_n!r}") from None
    if not math.isfinite(thrust):
        raise ValueError(f"thrust_n must be finite, got {thrust_n}")
    try:
        tr, tp, ty = _floats(torque_frd_n_m, 3, "torque_frd_n_m")
    except ValueError:
        raise ValueError(f"torque_frd_n_m must be 3 finite values, got {torque_frd_n_m}") from None
    eff = None if effectiveness is None else _floats(effectiveness, 4, "effectiveness")
    lim = _limits(eff, k_motor_n, deadband, duty_max)
    f, duty, saturated, rp_scale, yaw_scale = allocate_fast(
        thrust, tr, tp, ty, arm_m, c, deadband, duty_max, lim
    )
    out = np.array((*f, *duty, *torques_fast(f, arm_m, c)))  # one allocation, three views
    # positional: thrust_n, duty, saturated, rp_scale, yaw_scale, thrust_total_n, torque_frd_n_m
    return Allocation(out[0:4], out[4:8], saturated, rp_scale, yaw_scale,
                      f[0] + f[1] + f[2] + f[3], out[8:11])
