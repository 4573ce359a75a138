"""Thrust authority: can the motors that are left hold the vehicle level, in altitude and yaw?

With per-motor effectiveness e_i (what the fault estimator or a notice says), motor i makes at
most h_i = e_i K_motor (duty_max - deadband) (Eq. 3.7; 4.8 N for a healthy Table 3.1 motor).
The "+" frame's moments (Eq. 3.8, FRD, motors 1 right, 2 front, 3 left, 4 rear)::

    roll = l (F3 - F1),  pitch = l (F2 - F4),  yaw = c (F2 + F4 - F1 - F3)

are all zero only when F1 = F3, F2 = F4 and F1 + F3 = F2 + F4, i.e. all four equal: the
largest collective thrust held level with the yaw moment balanced is

    T_level = 4 min_i h_i

and with the yaw moment given up (roll and pitch still balanced) it is
``T_yaw_free = 2 min(h1, h3) + 2 min(h2, h4)``. The authority margin is

    mu = T_level / (m g) - 1

(m the outer loops' model mass, which follows the IMU's mass finding). At hover each motor
makes m g / 4, so the weakest motor's headroom h_min - m g / 4 = mu m g / 4 is at once the
headroom of the thrust, the roll, the pitch and the yaw: one number says whether all four axes
can still be held. ``authority_loss`` says why the authority is lost when mu is below the
required margin, else None. Pure: no I/O, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from qball_common.constants import G_M_S2


@dataclasses.dataclass(frozen=True, slots=True)
class Authority:
    """The thrust authority of the module docstring (N)."""

    level_n: float  # T_level: all moments balanced
    yaw_free_n: float  # T_yaw_free: roll and pitch balanced, yaw given up
    weight_n: float  # m g
    weakest: int  # the motor (1..4) with the least h_i
    eff: tuple[float, float, float, float]

    @property
    def margin(self) -> float:
        """mu = T_level / (m g) - 1 (negative: it cannot hold its altitude level)."""
        return self.level_n / self.weight_n - 1.0


def thrust_authority(eff4: Sequence[float], mass_kg: float, motor_max_n: float) -> Authority:
    """The authority of motors with effectiveness ``eff4`` carrying ``mass_kg`` (kg), a healthy
    motor making at most ``motor_max_n`` (N: K_motor (duty_max - deadband))."""
    e = [float(v) for v in eff4]
    if len(e) != 4 or not all(0.0 <= v <= 1.0 for v in e):
        raise ValueError(f"eff4 must be 4 values in [0, 1], got {eff4}")
    if not (math.isfinite(mass_kg) and mass_kg > 0 and math.isfinite(motor_max_n)
            and motor_max_n > 0):
        raise ValueError(f"mass_kg and motor_max_n must be > 0, got {mass_kg}, {motor_max_n}")
    h = [v * motor_max_n for v in e]
    weakest = h.index(min(h))
    return Authority(4.0 * h[weakest], 2.0 * min(h[0], h[2]) + 2.0 * min(h[1], h[3]),
                     mass_kg * G_M_S2, weakest + 1, (e[0], e[1], e[2], e[3]))


def authority_loss(a: Authority, min_margin: float) -> str | None:
    """Why the authority is lost (``a.margin < min_margin``), or None.

    The reason names what is weak (one motor, or all four when they are within a point of each
    other), the level thrust and what it had to reach: the weight when it is short of it, else
    the weight with the required margin.
    """
    if not a.margin < min_margin:
        return None
    e = a.eff
    if max(e) - min(e) <= 0.01:
        what = f"all motors at {100.0 * sum(e) / 4.0:.0f} %"
    else:
        what = f"motor {a.weakest} at {100.0 * e[a.weakest - 1]:.0f} %"
    if a.level_n < a.weight_n:
        need = f"{a.weight_n:.1f} N weight"
    else:
        need = f"{a.weight_n * (1.0 + min_margin):.1f} N (weight + {100.0 * min_margin:.0f} %)"
    return f"{what}, max thrust {a.level_n:.1f} N < {need}"


__all__ = ["Authority", "authority_loss", "thrust_authority"]
