"""Actuator health: what the IMU says about the mass and the motors, and what the stack does.

Two monitors watch every control tick while the vehicle is airborne (``MIN_ALT_M`` above the
floor, whose contact forces are not thrust), both on the thrust the commanded duties make
through the motor model (Eq. 3.7's lag, with the motor effectiveness accommodated so far):

* ``ThrustRatioMonitor`` (``onboard.control.thrust_ratio``): the specific force over that
  thrust, a step of it found on its first sample (5 %, no hold). With ``MDL_MASS_EST`` 1 a
  step makes the outer loops' model mass ``m / ratio``: a released payload (lighter, never
  below ``MDL_MASS_KG``) or, with ``FTC_EST_EN`` 0, a collective thrust loss (the altitude loop
  cannot tell it from a heavier vehicle, and needs the same: more hover thrust at once);
  announced as "mass change 1.70 -> 1.40 kg t=30.10".
* ``MotorFaultEstimator`` (``onboard.control.fault_estimator``): each motor's thrust measured
  from the gyro and the specific force. With ``FTC_EST_EN`` 1 a loss (5 points for 0.1 s) is
  accommodated in the attitude loop and the allocation, whose duties rise by 1/e_i so every
  thrust is as asked (the outer loops' model gain and the hover thrust then need nothing: the
  ground's notice ``FTC_EFF``, which the allocation does not know, is the one that scales them);
  announced once ("motor 3 at 90.1 %, found in 0.19 s t=35.20": the time from where the
  change began, by the estimator's reckoning, to its first detection, at t). The estimator keeps
  its baseline through the accommodation (``accommodate``), so the part of a large loss the
  first finding missed (its filtered e lags the step) is found and added next: a 28 % loss is
  accommodated at 79 %, then at 73 %. Findings of the same motor (or of all four) within
  ``ANNOUNCE_S`` of the first are one fault: each is accommodated at once, and the fault is
  announced when that window closes (or earlier, when the authority is lost or the vehicle
  lands) with the effectiveness reached then and the first finding's delay and time.

Thrust authority (``AUTH_EN``, ``onboard.control.authority``): every airborne tick, with the
motors' effectiveness as accommodated (the estimator's, times a ground notice ``FTC_EFF``) and the
model mass, the margin mu = 4 min(h_i) / (m g) - 1; below ``AUTH_MARGIN`` the authority is lost
("authority lost: motor 1 at 70 %, max thrust 13.4 N < 13.7 N weight: descending", once per
flight) and the core starts the controlled descent (``Modes.controlled_descent``).

Each change rebuilds the outer loops from the current estimate, and the altitude loop is told
the lift the motors still make (``AxisController.note_input_offset``). GS-PID schedules on the
payload it commands and is left alone by the mass policy. Pure: numbers in, events out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from onboard.control.authority import Authority, authority_loss, thrust_authority
from onboard.control.fault_estimator import MotorChange, MotorFaultEstimator
from onboard.control.thrust_ratio import RatioChange, ThrustRatioMonitor
from onboard.control_stack import MIN_ALT_M, ControlStack
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Severity
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX

# below MIN_ALT_M the floor may carry the vehicle: the monitors rest (control_stack's too)
THRESHOLD = 0.05  # a 5 % step of the ratio, 5 points of a motor's effectiveness
ANNOUNCE_S = 0.5  # a finding's refinements within it are one fault, announced once


@dataclass(frozen=True, slots=True)
class _Finding:
    """A fault found and accommodated, not yet announced: motor 1-4, 0 for all four."""

    motor: int
    t_s: float  # its first finding
    delay_s: float  # from the change's onset to the first finding


class ActuatorHealth:
    """The two monitors and the policy of the module docstring."""

    def __init__(self, state: FlightState, params: ParamStore, events: Events,
                 stack: ControlStack, dt_s: float) -> None:
        self.state, self.params, self.events, self.stack = state, params, events, stack
        v = stack.vehicle
        self.ratio = ThrustRatioMonitor(v["k_motor_n"], v["w_motor_rad_s"], DUTY_DEADBAND, dt_s,
                                        threshold=THRESHOLD, hold_s=0.0)
        self.faults = MotorFaultEstimator((v["ixx"], v["iyy"], v["izz"]), v["arm_m"], v["c"],
                                          dt_s, threshold=THRESHOLD)
        self.motor_eff = (1.0, 1.0, 1.0, 1.0)
        self._mass_seen = stack.model_mass()
        self._auth_key: tuple[tuple[float, ...], float, float] | None = None
        self._auth: Authority | None = None
        self.detections = 0  # changes acted on (mass or fault), for telemetry and tests
        self._finding: _Finding | None = None  # accommodated, announced when ANNOUNCE_S is up

    def update(self, t_s: float, gyro_rad_s: Sequence[float], accel_m_s2: Sequence[float] | None,
               duty_applied: Sequence[float], alt_m: float) -> None:
        """One control tick: ``duty_applied`` the duties the motors held since the last one."""
        s = self.state
        f = self._finding
        if f is not None and (not s.flying or t_s - f.t_s >= ANNOUNCE_S):
            self._announce()
        if not s.flying and self.motor_eff != (1.0, 1.0, 1.0, 1.0):
            self._set_motor_eff((1.0, 1.0, 1.0, 1.0))  # a new flight starts healthy
            self.faults.reset()
        self.ratio.propagate(duty_applied)
        active = s.armed and s.flying and accel_m_s2 is not None and alt_m > MIN_ALT_M
        f_z = float(accel_m_s2[2]) if accel_m_s2 is not None else float("nan")
        rc = self.ratio.update(t_s, f_z, active)
        m = self.stack.model_mass()
        if m != self._mass_seen:  # a payload schedule or a parameter moved it: a new baseline
            self._mass_seen = m
            self.faults.reset()  # its collective row is on the model mass
        mc = self.faults.update(t_s, gyro_rad_s, f_z, m,
                                self.ratio.motor_thrusts_n, active)
        # both may fire on one tick (a large collective loss): a ratio step the mass policy
        # leaves alone must not swallow the estimator's finding (its baseline has moved on)
        if not (rc is not None and self._ratio_change(t_s, rc)) and mc is not None:
            self._motor_change(t_s, mc)

    def authority(self, alt_m: float) -> str | None:
        """The reason, once, when the thrust authority is lost in flight (module docstring);
        the caller starts the descent. None while it holds, off (AUTH_EN 0), on the ground
        or already lost this flight. Once lost, every airborne tick tells the outer loops the
        lift they still have (``ControlStack.cap_lift``), as the estimate is refined."""
        s, p = self.state, self.params
        if not p.get_int("AUTH_EN") or not s.flying or alt_m <= MIN_ALT_M:
            return None
        a = self._authority()
        if s.authority_lost is not None:
            self.stack.cap_lift(a.level_n - a.weight_n)
            return None
        why = authority_loss(a, p["AUTH_MARGIN"])
        if why is not None:
            self._announce()  # the fault before what it leads to
            s.authority_lost = why
            self.stack.cap_lift(a.level_n - a.weight_n)
        return why

    def _authority(self) -> Authority:
        """The authority of the motors as accommodated, computed again only when what it is
        made of moves (the effectiveness, a notice, the model mass): not on every tick."""
        key = (self.motor_eff, self.stack.effectiveness, self.stack.model_mass())
        if key != self._auth_key:
            motor_eff, notice, mass = key  # notice: FTC_EFF, the ground's collective notice
            eff = [min(1.0, max(0.0, e * notice)) for e in motor_eff]
            v = self.stack.vehicle
            self._auth = thrust_authority(eff, mass, v["k_motor_n"] * (DUTY_MAX - DUTY_DEADBAND))
            self._auth_key = key
        assert self._auth is not None
        return self._auth

    def _ratio_change(self, t_s: float, rc: RatioChange) -> bool:
        """The mass policy on a ratio step; True when it changed the model mass."""
        p = self.params
        if not p.get_int("MDL_MASS_EST") or p.enum("CTRL_TYPE") == "gs-pid":
            return False
        if rc.ratio < 1.0 and p.get_int("FTC_EST_EN"):
            return False  # a loss of thrust: the motor fault estimator isolates and measures it
        stack = self.stack
        m_old = stack.model_mass()
        m_new = max(p["MDL_MASS_KG"], m_old / rc.ratio)
        if abs(m_new - m_old) < 1e-3:
            return False  # lighter than the empty vehicle cannot be: a fault that went away
        self.detections += 1
        # one STATUSTEXT is 50 characters: the text and its time must fit
        self.events.note(Severity.INFO, f"mass change {m_old:.2f} -> {m_new:.2f} kg t={t_s:.2f}")
        stack.adapt(stack.mass_change_kg + m_new - m_old, stack.est_effectiveness, self.motor_eff)
        self.faults.reset()  # its collective row is on the model mass: learn it again
        self._mass_seen = stack.model_mass()
        return True

    def _motor_change(self, t_s: float, mc: MotorChange) -> None:
        if not self.params.get_int("FTC_EST_EN") or mc.effectiveness >= 1.0:
            return  # a gain of thrust is a lighter vehicle: the mass policy's
        e = list(self.motor_eff)
        motor = mc.motor if mc.kind == "single" else 0
        if motor:
            e[motor - 1] *= mc.effectiveness
        else:
            e = [v * mc.effectiveness for v in e]
        self.detections += 1
        f = self._finding
        if f is None or f.motor != motor or t_s - f.t_s >= ANNOUNCE_S:
            self._announce()  # another fault: the one before is told first
            self._finding = _Finding(motor, t_s, t_s - mc.onset_s)
        self._set_motor_eff((e[0], e[1], e[2], e[3]))

    def _announce(self) -> None:
        """The pending fault, once, with the effectiveness accommodated so far."""
        f, self._finding = self._finding, None
        if f is None:
            return
        e = self.motor_eff
        what = (f"motor {f.motor} at {100.0 * e[f.motor - 1]:.1f} %" if f.motor
                else f"all motors at {100.0 * sum(e) / 4.0:.1f} %")
        self.events.note(Severity.WARNING, f"{what}, found in {f.delay_s:.2f} s t={f.t_s:.2f}")

    def _set_motor_eff(self, e: tuple[float, float, float, float]) -> None:
        old = self.motor_eff
        self.motor_eff = e
        self.ratio.set_effectiveness(e)
        self.stack.adapt(self.stack.mass_change_kg, sum(e) / 4.0, e)
        # the estimator keeps its baseline: what the finding missed of a large loss is found next
        self.faults.accommodate([n / o for n, o in zip(e, old, strict=True)])
