"""Thrust-to-mass ratio monitor: a change of mass or of thrust seen in the IMU within frames.

The accelerometer measures the specific force, whatever the vehicle's motion: along the body
z axis (FRD) ``-f_z = T / m + (drag, ~0 at these speeds)``. The thrust the motors make is known
from the duties the autopilot commanded through the motor model of Eq. (3.7),
``T_i' = w (K (d_i - d_0) - T_i)`` (first-order lag, discretised exactly for a duty held over a
tick), so the ratio

    r = -f_z / T_model   (1/kg: the inverse of the mass the thrust is carrying)

moves when the mass or the thrust changes: a 0.3 kg payload released from 1.7 kg multiplies
it by 1.21 at once, a collective loss of 10 % by 0.90. A constant model error (a 5 % weaker
motor gain) scales r by a constant, so changes are judged against a slow baseline learned in
flight, not against the model's 1/m:

    r_fast = EWMA(r, tau_fast),  r_base = EWMA(r, tau_base)   (both while active; during the
    first warmup_s after activation r_base = r_fast),
    a change: |r_fast / r_base - 1| > threshold for hold_s in a row.

The reported change is the mean raw ratio since the onset over ``r_base`` (the fast EWMA lags
a step); both ratios then restart from that mean. The monitor
is inactive (and forgets its state) on the ground and whenever the caller says so (the
contact forces of the floor are not thrust). No I/O: the caller decides what a change means.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence


@dataclasses.dataclass(frozen=True, slots=True)
class RatioChange:
    """A change of the thrust-to-mass ratio, relative to the ratio before it."""

    t_s: float  # when it was declared (vehicle time)
    onset_s: float  # the first sample of the run of samples beyond the threshold
    ratio: float  # r_fast / r_base: > 1 lighter (or stronger), < 1 heavier (or weaker)


class ThrustRatioMonitor:
    """Watches ``-f_z m / T_model`` and reports steps in it (see the module docstring).

    Parameters
    ----------
    k_motor_n, w_motor_rad_s, deadband : float
        The motor model of Eq. (3.7): thrust K (duty - deadband) at steady state, lag w.
    dt_s : float
        Tick period (s); one duty is held for one tick.
    tau_fast_s, tau_base_s : float
        Time constants of the fast and the baseline EWMA (s).
    threshold : float
        Relative step that counts as a change (0.05: 5 %).
    hold_s : float
        How long the fast ratio must stay beyond the threshold (s).
    warmup_s : float
        After activation, how long the baseline learns before changes are judged (s).
    """

    def __init__(
        self,
        k_motor_n: float,
        w_motor_rad_s: float,
        deadband: float,
        dt_s: float,
        tau_fast_s: float = 0.02,
        tau_base_s: float = 2.0,
        threshold: float = 0.05,
        hold_s: float = 0.02,
        warmup_s: float = 2.0,
    ) -> None:
        for name, v in (("k_motor_n", k_motor_n), ("w_motor_rad_s", w_motor_rad_s),
                        ("dt_s", dt_s), ("tau_fast_s", tau_fast_s), ("tau_base_s", tau_base_s),
                        ("threshold", threshold)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 and finite, got {v}")
        if not (math.isfinite(hold_s) and hold_s >= 0 and math.isfinite(warmup_s)
                and warmup_s >= 0):
            raise ValueError(f"hold_s and warmup_s must be >= 0, got {hold_s}, {warmup_s}")
        self.k_motor_n = k_motor_n
        self.deadband = deadband
        self.dt_s = dt_s
        self._lag = math.exp(-w_motor_rad_s * dt_s)  # exact ZOH of the first-order lag
        self._a_fast = 1.0 - math.exp(-dt_s / tau_fast_s)
        self._a_base = 1.0 - math.exp(-dt_s / tau_base_s)
        self.threshold = threshold
        self.hold_s = hold_s
        self.warmup_s = warmup_s
        self._thrust_n = [0.0, 0.0, 0.0, 0.0]
        self._eff = (1.0, 1.0, 1.0, 1.0)
        self.reset()

    def reset(self) -> None:
        """Forget the ratios (the modelled motor thrusts keep running)."""
        self.r_fast = math.nan
        self.r_base = math.nan
        self._active_s = 0.0
        self._onset_s: float | None = None
        self._run: list[float] = []  # the raw ratios since the onset

    @property
    def thrust_model_n(self) -> float:
        """The total thrust the model says the motors make now (N)."""
        return sum(self._thrust_n)

    @property
    def motor_thrusts_n(self) -> tuple[float, float, float, float]:
        """The thrust the model says each motor (1..4) makes now (N)."""
        t = self._thrust_n
        return (t[0], t[1], t[2], t[3])

    def set_effectiveness(self, eff4: Sequence[float]) -> None:
        """Per-motor effectiveness the model now assumes (a fault found and accommodated)."""
        e = tuple(float(v) for v in eff4)
        if len(e) != 4 or not all(0.0 < v <= 1.0 for v in e):
            raise ValueError(f"eff4 must be 4 values in (0, 1], got {eff4}")
        # The modelled thrusts so far were made with the old effectiveness: rescale them (the
        # lag is linear), and the ratios with their total, so the accommodation is no step.
        before = sum(self._thrust_n)
        self._thrust_n = [t * n / o for t, n, o in zip(self._thrust_n, e, self._eff, strict=True)]
        after = sum(self._thrust_n)
        if before > 0.0 and after > 0.0 and not math.isnan(self.r_fast):
            self.r_fast *= before / after
            self.r_base *= before / after
        self._eff = (e[0], e[1], e[2], e[3])

    def propagate(self, duty: Sequence[float]) -> None:
        """Advance the modelled motor thrusts by one tick with ``duty`` held."""
        k, d0, a = self.k_motor_n, self.deadband, self._lag
        self._thrust_n = [
            a * t + (1.0 - a) * e * k * max(0.0, d - d0)
            for t, d, e in zip(self._thrust_n, duty, self._eff, strict=True)
        ]

    def update(self, t_s: float, f_z_m_s2: float, active: bool) -> RatioChange | None:
        """One IMU sample (body z specific force, FRD) after :meth:`propagate`."""
        thrust = self.thrust_model_n
        if not active or thrust <= 0.0 or not math.isfinite(f_z_m_s2):
            self.reset()
            return None
        r = -f_z_m_s2 / thrust
        if math.isnan(self.r_fast):
            self.r_fast = self.r_base = r
        else:
            self.r_fast += self._a_fast * (r - self.r_fast)
        self._active_s += self.dt_s
        if self._active_s < self.warmup_s:
            self.r_base = self.r_fast  # whatever happened before the warm-up ends is the baseline
            return None
        rel = self.r_fast / self.r_base
        if abs(rel - 1.0) <= self.threshold:
            self._onset_s = None
            self._run.clear()
            self.r_base += self._a_base * (r - self.r_base)
            return None
        if self._onset_s is None:
            self._onset_s = t_s
        self._run.append(r)
        if t_s - self._onset_s + 1e-9 < self.hold_s:
            return None
        # the raw mean since the onset: the fast EWMA has not caught up with a step yet
        new = sum(self._run) / len(self._run)
        change = RatioChange(t_s, self._onset_s, new / self.r_base)
        self.r_base = self.r_fast = new
        self._onset_s = None
        self._run.clear()
        return change
