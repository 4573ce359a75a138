"""Motor fault detection, isolation and estimation from the gyro and the specific force.

The thrusts the four motors really make are measured, not assumed: the rigid-body equations
give the collective thrust and the three torques,

    F_z = -m f_z                      (specific force along body z, FRD)
    tau = I w_dot + w x (I w)         (w_dot from successive gyro samples),

and Eq. (3.8) maps thrusts to [F_z, tau] with an invertible matrix W (``+`` frame, motors 1
right, 2 front, 3 left, 4 rear; arm l, thrust-to-moment c)::

    [F_z, tau_roll, tau_pitch, tau_yaw] = W F,   W = [[ 1,  1,  1,  1],
                                                       [-l,  0,  l,  0],
                                                       [ 0,  l,  0, -l],
                                                       [-c,  c, -c,  c]]

so F_meas = W^-1 [F_z, tau]. The motor model (Eq. 3.7's lag, from the commanded duties) gives
the thrusts a healthy motor makes, T_i; the per-motor effectiveness is e_i = F_meas_i / T_i
(EWMA-filtered numerator and denominator). Like :mod:`onboard.control.thrust_ratio`, changes
are judged against a baseline learnt in flight (a constant model error is not a fault):
d_i = e_i / e_base_i, a change when max |d_i - 1| > threshold for ``hold_s``; it began at the
first sample of that run beyond a fifth of the threshold (the filtered e lags a step). Its kind:

* ``collective`` when the four d_i agree within ``threshold / 2`` (effectiveness their mean);
* ``single`` otherwise: the motor with the largest |d_i - 1|, effectiveness its d_i.

The torque is measured over the tick between two gyro samples, so it is compared with the
mean modelled thrust of that tick. No I/O; the caller decides what to do with a change.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from onboard.control.types import FloatArray

FaultKind = Literal["collective", "single"]


@dataclasses.dataclass(frozen=True, slots=True)
class MotorChange:
    """A change of motor effectiveness, relative to the baseline before it."""

    t_s: float  # declared (vehicle time)
    onset_s: float  # where it began: the run's first sample beyond a fifth of the threshold
    kind: FaultKind
    motor: int  # 1..4 for a single motor, 0 for all four
    effectiveness: float  # the motor's (or the four's mean) d_i
    ratios: tuple[float, float, float, float]  # d_1..d_4


def thrust_torque_matrix(arm_m: float, c: float) -> FloatArray:
    """W of the module docstring: [F_z, tau_roll, tau_pitch, tau_yaw] = W F (FRD, N and N m)."""
    return np.array([
        [1.0, 1.0, 1.0, 1.0],
        [-arm_m, 0.0, arm_m, 0.0],
        [0.0, arm_m, 0.0, -arm_m],
        [-c, c, -c, c],
    ])


class MotorFaultEstimator:
    """Per-motor effectiveness from the IMU (see the module docstring).

    Parameters
    ----------
    inertia_kg_m2 : (3,) diagonal inertia (kg m^2)
    arm_m, c : Table 3.1's l and c
    dt_s : tick period (s)
    tau_s : time constant of the EWMA on measured and modelled thrusts (s)
    tau_base_s : time constant of the baseline (s)
    threshold : relative change that counts (0.05: 5 points)
    hold_s : how long a change must last (s)
    warmup_s : after activation, how long the baseline learns before changes are judged (s)
    """

    def __init__(
        self,
        inertia_kg_m2: Sequence[float],
        arm_m: float,
        c: float,
        dt_s: float,
        tau_s: float = 0.05,
        tau_base_s: float = 2.0,
        threshold: float = 0.05,
        hold_s: float = 0.1,
        warmup_s: float = 1.0,
    ) -> None:
        inertia = [float(v) for v in inertia_kg_m2]
        if len(inertia) != 3 or not all(math.isfinite(v) and v > 0 for v in inertia):
            raise ValueError(f"inertia_kg_m2 must be 3 values > 0, got {inertia_kg_m2}")
        for name, v in (("arm_m", arm_m), ("c", c), ("dt_s", dt_s), ("tau_s", tau_s),
                        ("tau_base_s", tau_base_s), ("threshold", threshold)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 and finite, got {v}")
        if not (math.isfinite(hold_s) and hold_s >= 0 and math.isfinite(warmup_s)
                and warmup_s >= 0):
            raise ValueError(f"hold_s and warmup_s must be >= 0, got {hold_s}, {warmup_s}")
        self._inertia = (inertia[0], inertia[1], inertia[2])
        self._inv_l, self._inv_c = 1.0 / arm_m, 1.0 / c
        self.dt_s = dt_s
        self._a = 1.0 - math.exp(-dt_s / tau_s)
        self._a_base = 1.0 - math.exp(-dt_s / tau_base_s)
        self.threshold = threshold
        self.hold_s = hold_s
        self.warmup_s = warmup_s
        self.reset()

    def reset(self) -> None:
        """Forget everything measured (a new warm-up follows)."""
        self._prev: tuple[float, float, float, list[float]] | None = None  # gyro, thrusts
        self._f_meas: list[float] | None = None
        self._f_model: list[float] | None = None
        self.e_base: list[float] | None = None
        self._active_s = 0.0
        self._onset_s: float | None = None
        self._early_s: float | None = None  # the run's first sample beyond a fifth of it

    def accommodate(self, scale4: Sequence[float]) -> None:
        """The modelled thrusts of motor i are now ``scale4[i]`` times what they were (a
        change found and accommodated: the model carries it from now on).

        What was measured stays, rescaled into the new model's units: the filtered modelled
        thrusts by ``scale4``, the baseline by its inverse. So the baseline is still the one
        learnt before the change, and a part of the change the finding missed (its filtered
        e still lagged a large step) is a change against it and is found and added next,
        instead of being learnt as the new baseline by a fresh warm-up.
        """
        s = [float(v) for v in scale4]
        if len(s) != 4 or not all(math.isfinite(v) and v > 0 for v in s):
            raise ValueError(f"scale4 must be 4 values > 0, got {scale4}")
        if self._prev is not None:
            wx, wy, wz, t_prev = self._prev
            self._prev = (wx, wy, wz, [t * k for t, k in zip(t_prev, s, strict=True)])
        if self._f_model is not None:
            self._f_model = [t * k for t, k in zip(self._f_model, s, strict=True)]
        if self.e_base is not None:
            self.e_base = [b / k for b, k in zip(self.e_base, s, strict=True)]
        self._onset_s = self._early_s = None

    @property
    def effectiveness(self) -> tuple[float, ...] | None:
        """The filtered e_i (measured over modelled thrust), None before the first sample."""
        if self._f_meas is None or self._f_model is None:
            return None
        return tuple(m / max(t, 1e-6) for m, t in zip(self._f_meas, self._f_model, strict=True))

    def thrusts_measured(self, f_z_n: float, tau: Sequence[float]) -> list[float]:
        """F = W^-1 [F_z, tau] (N), written out: S13 = F1 + F3, S24 = F2 + F4."""
        inv_l, inv_c = self._inv_l, self._inv_c
        s24 = 0.5 * (f_z_n + tau[2] * inv_c)
        s13 = 0.5 * (f_z_n - tau[2] * inv_c)
        r, p = tau[0] * inv_l, tau[1] * inv_l
        return [0.5 * (s13 - r), 0.5 * (s24 + p), 0.5 * (s13 + r), 0.5 * (s24 - p)]

    def update(
        self,
        t_s: float,
        gyro_rad_s: Sequence[float],
        f_z_m_s2: float,
        mass_kg: float,
        thrust_model_n: Sequence[float],
        active: bool,
    ) -> MotorChange | None:
        """One IMU sample with the modelled motor thrusts at its time (N, motors 1..4)."""
        wx, wy, wz = (float(v) for v in gyro_rad_s)
        thrust = [float(v) for v in thrust_model_n]
        if not active or not math.isfinite(wx + wy + wz + f_z_m_s2):
            self.reset()
            return None
        prev = self._prev
        self._prev = (wx, wy, wz, thrust)
        if prev is None:
            return None
        px, py, pz, t_prev = prev
        ix, iy, iz = self._inertia
        k = 1.0 / self.dt_s
        mx, my, mz = 0.5 * (wx + px), 0.5 * (wy + py), 0.5 * (wz + pz)
        # tau = I w_dot + w x (I w), at the middle of the tick
        tau = (ix * (wx - px) * k + (iz - iy) * my * mz,
               iy * (wy - py) * k + (ix - iz) * mz * mx,
               iz * (wz - pz) * k + (iy - ix) * mx * my)
        f_meas = self.thrusts_measured(-mass_kg * f_z_m_s2, tau)
        f_model = [0.5 * (a + b) for a, b in zip(thrust, t_prev, strict=True)]
        if self._f_meas is None or self._f_model is None:
            self._f_meas, self._f_model = f_meas, f_model
        else:
            a = self._a
            self._f_meas = [x + a * (y - x) for x, y in zip(self._f_meas, f_meas, strict=True)]
            self._f_model = [x + a * (y - x) for x, y in zip(self._f_model, f_model, strict=True)]
        e = [m / max(t, 1e-6) for m, t in zip(self._f_meas, self._f_model, strict=True)]
        self._active_s += self.dt_s
        if self._active_s < self.warmup_s or self.e_base is None:
            self.e_base = e
            return None
        d = [x / b for x, b in zip(e, self.e_base, strict=True)]
        dev = [abs(x - 1.0) for x in d]
        worst = max(dev)
        if worst <= 0.2 * self.threshold:
            self._early_s = None
        elif self._early_s is None:
            self._early_s = t_s
        if worst <= self.threshold:
            self._onset_s = None
            ab = self._a_base
            self.e_base = [b + ab * (x - b) for b, x in zip(self.e_base, e, strict=True)]
            return None
        if self._onset_s is None:
            self._onset_s = t_s
        if t_s - self._onset_s + 1e-9 < self.hold_s:
            return None
        ratios = (d[0], d[1], d[2], d[3])
        onset = self._early_s if self._early_s is not None else self._onset_s
        self._onset_s = self._early_s = None
        self.e_base = e
        if max(d) - min(d) <= 0.5 * self.threshold:
            return MotorChange(t_s, onset, "collective", 0, sum(d) / 4.0, ratios)
        i = dev.index(worst)
        return MotorChange(t_s, onset, "single", i + 1, d[i], ratios)
