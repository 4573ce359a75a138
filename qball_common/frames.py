"""Frames and attitude conversions: NED/FRD inside, the thesis's frame only at the edges.

The thesis writes x north, y west, z up; its theta > 0 tips thrust toward +x (nose down),
its phi > 0 is NED roll right, its psi turns counter-clockwise seen from above. Hence
``theta_thesis = -pitch_ned``, ``phi_thesis = roll_ned``, ``psi_thesis = -yaw_ned`` and
``alt_m = -z_ned``. All conversions live here, with round-trip tests.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Hamilton quaternion [w, x, y, z] body FRD -> NED from ZYX Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: FloatArray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in rad from a quaternion [w, x, y, z]."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rot_from_quat(q: FloatArray) -> FloatArray:
    """Rotation matrix body -> NED from a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def thesis_from_ned(
    roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float, float]:
    """(phi, theta, psi) of the thesis from NED (roll, pitch, yaw)."""
    return roll_rad, -pitch_rad, -yaw_rad


def ned_from_thesis(phi_rad: float, theta_rad: float, psi_rad: float) -> tuple[float, float, float]:
    """NED (roll, pitch, yaw) from the thesis's (phi, theta, psi)."""
    return phi_rad, -theta_rad, -psi_rad


def thesis_pos_from_ned(pos_ned_m: FloatArray) -> FloatArray:
    """Thesis position (x north, y west, z up) from NED."""
    return np.array([pos_ned_m[0], -pos_ned_m[1], -pos_ned_m[2]])


def ned_from_thesis_pos(pos_thesis_m: FloatArray) -> FloatArray:
    """NED position from the thesis's (x north, y west, z up)."""
    return np.array([pos_thesis_m[0], -pos_thesis_m[1], -pos_thesis_m[2]])
