"""PID and gain-scheduled PID baselines of one axis (the Qball-X4's stock altitude hold,
section 4.3.3, Fig. 4.22-4.23).

The loop is a position PID on the measured output, in "parallel" form with the derivative
on the measurement (no derivative kick on set-point steps)::

    e  = r - y
    u  = u_trim + kp (beta r - y) + I + kd (r_rate - v_hat),     I(k+1) = I(k) + ki ts e
    v_hat: first-order filtered difference of y (time constant deriv_tau_s)

saturated to [u_min, u_max], with anti-windup by back-calculation (I += kb ts (u_sat - u_raw))
or by clamping (conditional integration). The velocity comes from the measurement only (no
truth). Pure math: numpy only, no I/O, no clock (time comes in as ``t_s``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Literal

from onboard.control.types import Axis, AxisCommand, AxisControllerBase, AxisReference

AntiWindup = Literal["back_calculation", "clamping", "none"]
_AXES = ("north", "east", "alt")


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")


@dataclasses.dataclass(frozen=True, slots=True)
class PidConfig:
    """Gains and limits of one axis PID.

    Parameters
    ----------
    kp : float
        Proportional gain (input unit per m), >= 0.
    ki : float
        Integral gain (input unit per m s), >= 0.
    kd : float
        Derivative gain (input unit per m/s), >= 0.
    ts_s : float
        Sample time (s), > 0.
    u_min, u_max : float
        Hard bounds of the output (sin of tilt for north/east, Lift N for alt), u_min < u_max.
    deriv_tau_s : float
        Time constant of the first-order filter on the differenced measurement (s), >= 0
        (0 = raw difference).
    anti_windup : {"back_calculation", "clamping", "none"}
        Integrator protection while the output saturates.
    kb : float
        Back-calculation gain (1/s), > 0; only used by ``"back_calculation"``: while the
        output saturates, the integral term moves toward the saturated output with time
        constant 1/kb (Astrom-Hagglund: 1/kb between T_d and T_i).
    setpoint_weight : float
        beta in [0, 1] on the set-point in the P term (1 = textbook PID).
    u_trim : float
        Feed-forward added to the output (same unit as u), e.g. a known payload weight.
    """

    kp: float
    ki: float
    kd: float
    ts_s: float
    u_min: float
    u_max: float
    deriv_tau_s: float = 0.1
    anti_windup: AntiWindup = "back_calculation"
    kb: float = 2.0
    setpoint_weight: float = 1.0
    u_trim: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "ts_s", "u_min", "u_max", "deriv_tau_s", "kb",
                     "setpoint_weight", "u_trim"):
            _finite(name, float(getattr(self, name)))
        for name in ("kp", "ki", "kd", "deriv_tau_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.ts_s <= 0:
            raise ValueError(f"ts_s must be > 0, got {self.ts_s}")
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min must be < u_max, got u_min={self.u_min}, u_max={self.u_max}")
        if self.kb <= 0:
            raise ValueError(f"kb must be > 0, got {self.kb}")
        if not 0.0 <= self.setpoint_weight <= 1.0:
            raise ValueError(f"setpoint_weight must be in [0, 1], got {self.setpoint_weight}")
        if self.anti_windup not in ("back_calculation", "clamping", "none"):
            raise ValueError(f"anti_windup must be back_calculation|clamping|none, "
                             f"got {self.anti_windup!r}")
        if not self.u_min <= self.u_trim <= self.u_max:
            raise ValueError(f"u_trim must be within [u_min, u_max], got {self.u_trim}")


class Pid(AxisControllerBase):
    """Position PID of one axis, an :class:`~onboard.control.types.AxisController`.

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    config : PidConfig
    """

    def __init__(self, axis: Axis, config: PidConfig) -> None:
        if axis not in _AXES:
            raise ValueError(f"axis must be one of {_AXES}, got {axis!r}")
        self.axis: Axis = axis
        self._cfg = config
        self._gain_scale = 1.0  # 1 / effectiveness
        self._integ = 0.0  # integral term, in output units (bumpless under gain changes)
        self._y_prev: float | None = None
        self._v_hat = 0.0
        self._u_prev = 0.0
        self._pending_u: float | None = None  # bumpless start: next output equals this
        self._last_p = 0.0  # last P and D contributions (for bumpless gain changes)
        self._last_e_p = 0.0
        self._last_e_d = 0.0

    @property
    def ts_s(self) -> float:
        return self._cfg.ts_s

    @property
    def config(self) -> PidConfig:
        return self._cfg

    @property
    def integral(self) -> float:
        """Integral term (output units)."""
        return self._integ

    def _gains(self, cfg: PidConfig) -> tuple[float, float, float]:
        g = self._gain_scale
        return cfg.kp * g, cfg.ki * g, cfg.kd * g

    def set_config(self, config: PidConfig) -> None:
        """Change gains/limits without a bump: the integral term is moved so that the raw
        output at the last operating point stays the same (the trim is not absorbed: a trim
        change is a deliberate feed-forward step)."""
        old_kp, _, old_kd = self._gains(self._cfg)
        old_u = old_kp * self._last_e_p + old_kd * self._last_e_d + self._integ
        self._cfg = config
        kp, _, kd = self._gains(config)
        self._integ = old_u - kp * self._last_e_p - kd * self._last_e_d

    def reset(self, y_meas: float, u_prev: float) -> None:
        """Bumpless start: the velocity filter starts at rest at ``y_meas`` and the integral is
        set at the next :meth:`update` so that its output equals ``u_prev`` (clipped to
        bounds)."""
        _finite("y_meas", float(y_meas))
        _finite("u_prev", float(u_prev))
        self._y_prev = float(y_meas)
        self._v_hat = 0.0
        self._u_prev = float(u_prev)
        self._pending_u = float(u_prev)

    def set_effectiveness(self, effectiveness: float, relax_du: bool = True) -> None:
        """Actuator effectiveness in (0, 1]: gains are divided by it (the loop gain is kept);
        bumpless. ``relax_du`` is accepted for the protocol; this PID has no du bound."""
        _finite("effectiveness", float(effectiveness))
        if not 0.0 < effectiveness <= 1.0:
            raise ValueError(f"effectiveness must be in (0, 1], got {effectiveness}")
        cfg = self._cfg
        old_kp, _, old_kd = self._gains(cfg)
        old_u = old_kp * self._last_e_p + old_kd * self._last_e_d + self._integ
        self._gain_scale = 1.0 / float(effectiveness)
        kp, _, kd = self._gains(cfg)
        self._integ = old_u - kp * self._last_e_p - kd * self._last_e_d

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        """One step: measured output ``y_meas`` (m) and set-point ``ref`` -> command.

        Raises ``ValueError`` on a non-finite measurement or set-point (the caller counts
        and drops bad samples before they get here).
        """
        y = float(y_meas)
        r = float(ref.setpoint)
        _finite("y_meas", y)
        _finite("ref.setpoint", r)
        _finite("ref.rate", float(ref.rate))
        cfg = self._cfg
        kp, ki, kd = self._gains(cfg)
        ts = cfg.ts_s
        # Filtered difference: v_hat += a (dy/ts - v_hat), a = ts / (tau + ts)
        if self._y_prev is None:
            self._y_prev = y
        a = ts / (cfg.deriv_tau_s + ts)
        self._v_hat += a * ((y - self._y_prev) / ts - self._v_hat)
        self._y_prev = y

        e = r - y
        e_p = cfg.setpoint_weight * r - y
        e_d = float(ref.rate) - self._v_hat
        p_d = kp * e_p + kd * e_d
        if self._pending_u is not None:
            # bumpless transfer: pick the integral so the output equals u_prev
            target = min(max(self._pending_u, cfg.u_min), cfg.u_max)
            self._integ = target - cfg.u_trim - p_d
            self._pending_u = None
        u_raw = cfg.u_trim + p_d + self._integ
        u = min(max(u_raw, cfg.u_min), cfg.u_max)

        # integrate for the next step, with anti-windup
        if cfg.anti_windup == "back_calculation":
            self._integ += ts * (ki * e + cfg.kb * (u - u_raw))
        elif cfg.anti_windup == "clamping":
            pushing_out = (u_raw > cfg.u_max and e > 0) or (u_raw < cfg.u_min and e < 0)
            if not pushing_out:
                self._integ += ts * ki * e
        else:
            self._integ += ts * ki * e

        self._last_e_p, self._last_e_d = e_p, e_d
        du = u - self._u_prev
        self._u_prev = u
        return AxisCommand(u=u, du=du, estimate=(y, self._v_hat))


class GainScheduledPid(AxisControllerBase):
    """PID whose config is scheduled on the vehicle mass (payload state), Fig. 4.23.

    Between the masses of ``configs_by_mass`` gains, limits and trim are interpolated
    linearly (outside: the nearest). A schedule change is bumpless in the gains (the integral
    absorbs them); the trim is *not* absorbed, so a known payload weight drops out of the
    output at release: that is what the schedule buys over a single PID.

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    configs_by_mass : mapping mass_kg -> PidConfig
        At least one entry; all with the same ``ts_s`` and ``anti_windup``.
    mass_kg : float, optional
        Initial mass (kg); default the heaviest entry (payload attached).
    """

    schedules_on_payload = True

    def __init__(
        self,
        axis: Axis,
        configs_by_mass: Mapping[float, PidConfig],
        mass_kg: float | None = None,
    ) -> None:
        if not configs_by_mass:
            raise ValueError("configs_by_mass must not be empty")
        items = sorted((float(m), c) for m, c in configs_by_mass.items())
        for m, c in items:
            if not (math.isfinite(m) and m > 0):
                raise ValueError(f"configs_by_mass keys must be masses > 0 kg, got {m}")
            if c.ts_s != items[0][1].ts_s or c.anti_windup != items[0][1].anti_windup:
                raise ValueError("configs_by_mass entries must share ts_s and anti_windup")
        self._masses = [m for m, _ in items]
        self._configs = [c for _, c in items]
        self._mass = self._masses[-1] if mass_kg is None else float(mass_kg)
        self._pid = Pid(axis, self._config_at(self._mass))
        self.axis: Axis = axis

    @property
    def ts_s(self) -> float:
        return self._pid.ts_s

    @property
    def mass_kg(self) -> float:
        return self._mass

    @property
    def config(self) -> PidConfig:
        return self._pid.config

    def _config_at(self, mass_kg: float) -> PidConfig:
        _finite("mass_kg", mass_kg)
        if mass_kg <= 0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        ms, cs = self._masses, self._configs
        if mass_kg <= ms[0]:
            return cs[0]
        if mass_kg >= ms[-1]:
            return cs[-1]
        for k in range(len(ms) - 1):
            if ms[k] <= mass_kg <= ms[k + 1]:
                w = (mass_kg - ms[k]) / (ms[k + 1] - ms[k])
                lo, hi = cs[k], cs[k + 1]
                vals = {
                    f: (1 - w) * getattr(lo, f) + w * getattr(hi, f)
                    for f in ("kp", "ki", "kd", "u_min", "u_max", "deriv_tau_s", "kb",
                              "setpoint_weight", "u_trim")
                }
                return dataclasses.replace(lo, **vals)
        raise AssertionError("unreachable")  # pragma: no cover

    def set_mass(self, mass_kg: float) -> None:
        """Schedule on a mass estimate (kg); bumpless in the gains."""
        cfg = self._config_at(float(mass_kg))
        self._mass = float(mass_kg)
        self._pid.set_config(cfg)

    def set_payload(self, attached: bool) -> None:
        """Schedule on the payload state: attached = heaviest entry, released = lightest."""
        self.set_mass(self._masses[-1] if attached else self._masses[0])

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        return self._pid.update(t_s, y_meas, ref)

    def reset(self, y_meas: float, u_prev: float) -> None:
        self._pid.reset(y_meas, u_prev)

    def set_effectiveness(self, effectiveness: float, relax_du: bool = True) -> None:
        self._pid.set_effectiveness(effectiveness, relax_du)
