"""Rigid-body 6-DOF dynamics of the Qball-X4 with first-order motors, and a fixed-step RK4.

Pure math on plain float lists (faster than numpy for a 17-element state). State layout::

    [n, e, d,  vn, ve, vd,  qw, qx, qy, qz,  p, q, r,  F1, F2, F3, F4]

position NED m, velocity NED m/s, attitude quaternion body FRD -> NED, body rates FRD rad/s,
motor thrusts N. Motor places ("+" frame, FRD): 1 right (+y), 2 front (+x), 3 left (-y),
4 rear (-x). At small angles the equations reduce to Eq. (3.1)-(3.6) with the mixer (3.8).
"""

from __future__ import annotations

import dataclasses

STATE_LEN = 17
IDX_POS, IDX_VEL, IDX_QUAT, IDX_RATE, IDX_MOTOR = 0, 3, 6, 10, 13


@dataclasses.dataclass(frozen=True, slots=True)
class BodyConstants:
    """What the derivative needs for one frame (mass and inertia change at payload release).

    Parameters
    ----------
    mass_kg : total mass now, kg
    ixx_kg_m2, iyy_kg_m2, izz_kg_m2 : principal inertia now, kg m^2
    arm_m : motor arm l, m
    yaw_coeff_c : thrust-to-moment factor c, m
    g_m_s2 : gravity, m/s^2
    drag : K1..K3 (N s/m), K4..K6 (N m s/rad)
    w_motor_rad_s : motor bandwidth, rad/s (Eq. 3.7)
    """

    mass_kg: float
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    arm_m: float
    yaw_coeff_c: float
    g_m_s2: float
    drag: tuple[float, float, float, float, float, float]
    w_motor_rad_s: float


def body_torques(f1: float, f2: float, f3: float, f4: float, arm_m: float, c: float
                 ) -> tuple[float, float, float]:
    """Body FRD torques (N m) of the four motor thrusts (N), Eq. (3.4)-(3.6), (3.8).

    roll = l (F3 - F1) (thesis phi = NED roll), pitch = l (F2 - F4) (thesis theta = -pitch),
    yaw = c (F2 + F4 - F1 - F3) (thesis psi = -yaw).
    """
    return arm_m * (f3 - f1), arm_m * (f2 - f4), c * (f2 + f4 - f1 - f3)


def derivative(s: list[float], thrust_target_n: tuple[float, float, float, float],
               k: BodyConstants) -> list[float]:
    """Time derivative of the airborne state ``s`` under the motor thrust targets (N).

    ``thrust_target_n[i]`` = K_motor * eff_i * u_i, the static gain times input of Eq. (3.7);
    each thrust follows it with the first-order lag w_motor / (s + w_motor).
    """
    _, _, _, vn, ve, vd, qw, qx, qy, qz, p, q, r, f1, f2, f3, f4 = s
    k1, k2, k3, k4, k5, k6 = k.drag
    m = k.mass_kg
    thrust = f1 + f2 + f3 + f4
    # Thrust along -z body, rotated to NED: third column of R times -T.
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # Eq. (3.1)-(3.3) in NED: m a = R [0, 0, -T] - K v + m g e_d
    an = (-thrust * r02 - k1 * vn) / m
    ae = (-thrust * r12 - k2 * ve) / m
    ad = (-thrust * r22 - k3 * vd) / m + k.g_m_s2
    # Eq. (3.4)-(3.6) with Euler's rigid-body equation I w' = tau - w x I w
    tx, ty, tz = body_torques(f1, f2, f3, f4, k.arm_m, k.yaw_coeff_c)
    ix, iy, iz = k.ixx_kg_m2, k.iyy_kg_m2, k.izz_kg_m2
    dp = (tx - k4 * p - (iz - iy) * q * r) / ix
    dq = (ty - k5 * q - (ix - iz) * r * p) / iy
    dr = (tz - k6 * r - (iy - ix) * p * q) / iz
    # q' = 0.5 q (x) [0, w]
    dqw = 0.5 * (-qx * p - qy * q - qz * r)
    dqx = 0.5 * (qw * p + qy * r - qz * q)
    dqy = 0.5 * (qw * q + qz * p - qx * r)
    dqz = 0.5 * (qw * r + qx * q - qy * p)
    # Eq. (3.7): F' = w (K u - F)
    w = k.w_motor_rad_s
    t1, t2, t3, t4 = thrust_target_n
    return [vn, ve, vd, an, ae, ad, dqw, dqx, dqy, dqz, dp, dq, dr,
            w * (t1 - f1), w * (t2 - f2), w * (t3 - f3), w * (t4 - f4)]


def motor_derivative_only(s: list[float], thrust_target_n: tuple[float, float, float, float],
                          k: BodyConstants) -> list[float]:
    """Derivative while resting on the floor: only the motors move."""
    w = k.w_motor_rad_s
    t1, t2, t3, t4 = thrust_target_n
    return [0.0] * 13 + [w * (t1 - s[13]), w * (t2 - s[14]), w * (t3 - s[15]), w * (t4 - s[16])]


def rk4_step(s: list[float], thrust_target_n: tuple[float, float, float, float],
             k: BodyConstants, h_s: float, on_ground: bool = False) -> list[float]:
    """One classical RK4 step of length ``h_s`` (s); the quaternion is renormalised."""
    f = motor_derivative_only if on_ground else derivative
    k1 = f(s, thrust_target_n, k)
    hh = 0.5 * h_s
    s2 = [a + hh * b for a, b in zip(s, k1, strict=True)]
    k2 = f(s2, thrust_target_n, k)
    s3 = [a + hh * b for a, b in zip(s, k2, strict=True)]
    k3 = f(s3, thrust_target_n, k)
    s4 = [a + h_s * b for a, b in zip(s, k3, strict=True)]
    k4 = f(s4, thrust_target_n, k)
    h6 = h_s / 6.0
    out = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
           for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)]
    qw, qx, qy, qz = out[6:10]
    n = (qw * qw + qx * qx + qy * qy + qz * qz) ** 0.5
    out[6], out[7], out[8], out[9] = qw / n, qx / n, qy / n, qz / n
    return out
