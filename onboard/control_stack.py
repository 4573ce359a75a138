"""The control stack: the outer loops' lifecycle, the mass and effectiveness policy, the
hand-over between controllers, the outer step at ``MPC_TS_S`` and the attitude loop and mixer at
the tick rate.

Pure: estimates and references in, motor duties out. Every axis controller is an
``AxisController`` (``onboard.control.types``); what only some of them can do (live bounds, a
payload schedule, a predicted horizon, an observer to hand over) is a member of that Protocol
with a documented no-op, so nothing here asks a controller what it is.
"""

from __future__ import annotations

import dataclasses
import importlib
import math

import numpy as np

from onboard.control.attitude import AttitudeController
from onboard.control.types import AXES, AxisCommand, AxisController, AxisReference
from onboard.estimator import Estimate, Estimator
from onboard.outer import build_axis_controller, output_limits
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Severity
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, G_M_S2, K_MOTOR_N

MIN_ALT_M = 0.1  # below it the floor may carry the vehicle (the monitors of onboard.health rest)
LIFT_CAP = 0.8  # share of the lift headroom the altitude loop may plan with, authority lost
OUTER_PREFIXES = ("CTRL_", "MPC_", "EMPC_", "MDL_", "FTC_")  # parameters of the outer loops
VEHICLE_DEFAULTS = {  # Table 3.1
    "ixx": 0.03,
    "iyy": 0.04,
    "izz": 0.03,
    "arm_m": 0.2,
    "c": 1.0,
    "k_motor_n": K_MOTOR_N,
    "w_motor_rad_s": 15.0,
}


class ControlStack:
    """Outer loops (one ``AxisController`` per axis) and the inner attitude loop.

    ``vehicle`` overrides model constants of ``VEHICLE_DEFAULTS`` (inertia kg m^2, arm m, c,
    k_motor_n N, w_motor_rad_s rad/s).
    """

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        estimator: Estimator,
        events: Events,
        rate_hz: float,
        vehicle: dict[str, float] | None = None,
    ) -> None:
        self.state = state
        self.params = params
        self.estimator = estimator
        self.events = events
        self.dt_s = 1.0 / rate_hz
        v = dict(VEHICLE_DEFAULTS)
        v.update(vehicle or {})
        self.vehicle = v
        self.attitude = AttitudeController(
            inertia_kg_m2=(v["ixx"], v["iyy"], v["izz"]),
            arm_m=v["arm_m"],
            c=v["c"],
            k_motor_n=v["k_motor_n"],
            w_motor_rad_s=v["w_motor_rad_s"],
            rate_hz=rate_hz,
            ki_angle=(params["ATT_KI"], params["ATT_KI"], 0.5 * params["ATT_KI"]),
        )
        # Import every outer-loop module now: a first import inside a tick (scipy.signal, ~1 s)
        # stalled the loop at take-off and at a live CTRL_TYPE switch.
        for mod in ("mpc", "efficient", "pid", "lqr", "baselines_config", "models", "config"):
            importlib.import_module(f"onboard.control.{mod}")
        self.controllers: dict[str, AxisController] = {}
        self.u = {"north": 0.0, "east": 0.0, "alt": 0.0}
        self.last_cmd: dict[str, AxisCommand] = {}
        # axis -> the controller that made the last step (its horizon, for telemetry)
        self.stepped: dict[str, AxisController] = {}
        self._u_mean: dict[str, float] = {}
        self._bound_sp: dict[str, float | None] = {}
        self._params_version = params.version
        self._outer_values = self._outer_params()
        self.next_outer_s = 0.0
        self.effectiveness = 1.0  # the ground's fault notice (FTC_EFF)
        # what the IMU found in flight (onboard.health): a mass change of the model (kg) and
        # the motors' collective effectiveness (their mean, in the outer loops and the lift)
        self.mass_change_kg = 0.0
        self.est_effectiveness = 1.0
        self.qp_us = 0.0
        self.qp_it = 0
        self.ctl_ticks = 0  # flying ticks (attitude loop + allocation ran)
        self.sat_ticks = 0  # ... of which the allocation saturated (SAT_N / CTL_N telemetry)
        self.outer_steps = 0  # outer-loop steps (OUT_N)
        self.soft_steps = 0  # ... whose hard output bounds were infeasible: solved soft (SOFT_N)
        self.outer_ran = False  # this tick ran the outer loops (telemetry waits a tick)
        # the authority lost (onboard.health): the real lift left above the weight (N), the
        # altitude loop's upper Lift bound while it lasts (None: MPC_LIFT_MAX alone)
        self.lift_headroom_n: float | None = None

    # -------------------------------------------------------------- mass policy
    def model_mass(self) -> float:
        """The mass the outer loops are designed for (kg)."""
        p = self.params
        m = p["MDL_MASS_KG"]
        if p.enum("CTRL_TYPE") == "gs-pid":
            # Scheduled on the payload state the autopilot knows (it commands the gripper).
            return m + (p["MDL_PAYLOAD_KG"] if self.state.payload_attached else 0.0)
        if self.state.payload_attached or not p.get_int("MDL_PLD_UPD"):
            m += p["MDL_PAYLOAD_KG"]
        return m + self.mass_change_kg

    def lift_base_mass(self) -> float:
        """The mass that Lift = 4T - m g is referenced to (kg): the hover thrust feed-forward."""
        if self.params.enum("CTRL_TYPE") == "gs-pid":
            return self.params["MDL_MASS_KG"]  # the loaded schedule entry carries the payload
        return self.model_mass()

    # -------------------------------------------------------------- lifecycle
    def start(self, est: Estimate, vehicle_s: float) -> None:
        """Take-off: fresh controllers from the hover thrust, the first outer step now."""
        self.mass_change_kg = 0.0
        self.est_effectiveness = 1.0
        self.attitude.set_effectiveness((1.0, 1.0, 1.0, 1.0))
        self.attitude.yaw_first = False  # a new flight: thrust before yaw again
        self.lift_headroom_n = None
        self.build(est, fresh=True)
        self.next_outer_s = vehicle_s

    def stop(self) -> None:
        """Disarmed: no controllers until the next take-off, and the attitude loop's integrals
        and thrust estimate forgotten (a next flight must not start with this one's torques:
        after a 20 % motor loss the yaw integral holds 1.7 N m)."""
        self.controllers = {}
        self.attitude.reset()

    def build(self, est: Estimate, fresh: bool) -> None:
        """Build the three axis controllers; ``fresh`` False hands over from the ones flying."""
        mass = self.model_mass()
        y = {"north": float(est.pos_ned_m[0]), "east": float(est.pos_ned_m[1]), "alt": est.alt_m}
        if fresh:
            self.u = {"north": 0.0, "east": 0.0, "alt": 0.0}  # spool up to the hover thrust
        for axis in AXES:
            old = self.controllers.get(axis)
            ctrl = build_axis_controller(self.params, axis, mass)
            u0 = self.u[axis]
            if not fresh and old is not None and type(old) is not type(ctrl):
                # Hand-over to another kind: start from the recent mean input, not the old
                # controller's last, transient move (the altitude MPC's Lift swings +-3 N step
                # to step; a PID took one swing as its integral and climbed 13 cm).
                u0 = self._u_mean.get(axis, u0)
            ctrl.reset(y[axis], u0)
            if not fresh and old is not None:
                ctrl.carry_observer(old)
            # only the ground's notice: a loss the IMU measured is in the allocation's per-motor
            # effectiveness, which raises the duties so the thrust is as asked (gain 1)
            eff = self.effectiveness
            if eff < 1.0:
                ctrl.set_effectiveness(eff, bool(self.params.get_int("FTC_RELAX")))
            ctrl.predict_horizon = False  # computed on demand, only when HZN_* is sent
            self.controllers[axis] = ctrl
        self._bound_sp = {}

    def rebuild(self) -> None:
        """Rebuild in flight from the current estimate, state carried (no-op on the ground)."""
        if self.state.flying:
            self.build(self.estimator.estimate(), fresh=False)

    def adapt(self, mass_change_kg: float, est_effectiveness: float,
              motor_eff: tuple[float, float, float, float]) -> None:
        """What the IMU found (``onboard.health``): rebuild for it, the altitude loop told the
        lift its motors still make (the old hover thrust against the new one: a mass change;
        an effectiveness change is the allocation's, see ``inner``)."""
        old = self.lift_base_mass() * G_M_S2
        self.mass_change_kg = mass_change_kg
        self.est_effectiveness = est_effectiveness
        self.attitude.set_effectiveness(motor_eff)
        if not self.state.flying:
            return
        self.rebuild()
        self.controllers["alt"].note_input_offset(
            old - self.lift_base_mass() * G_M_S2)

    def cap_lift(self, headroom_n: float) -> None:
        """The real lift the motors have left above the weight (N; < 0: short of it) bounds the
        altitude loop's Lift from above, so its QP plans a descent it can brake: in the outer
        loops' units (their model gain carries the effectiveness) Lift_max = CAP * headroom / e,
        CAP leaving the attitude loop its differentials. Re-applied at the next outer step
        when it moved by more than 0.05 N."""
        old = self.lift_headroom_n
        if old is not None and abs(old - headroom_n) <= 0.05:
            return
        self.lift_headroom_n = headroom_n
        self._bound_sp.pop("alt", None)

    def payload_released(self) -> None:
        """The gripper let go: reschedule a payload-scheduled stack, or rebuild if configured."""
        alt = self.controllers.get("alt")
        if alt is not None and alt.schedules_on_payload:
            for ctrl in self.controllers.values():
                ctrl.set_payload(False)
        elif self.params.get_int("MDL_PLD_UPD"):
            self.rebuild()

    def apply_param_changes(self, est: Estimate) -> None:
        """A fault notice (FTC_EFF) or an outer-loop parameter changed: apply it live."""
        if self.params.version == self._params_version:
            return
        self._params_version = self.params.version
        eff = self.params["FTC_EFF"]
        if eff != self.effectiveness:
            self.effectiveness = eff
            self.events.note(Severity.WARNING, f"fault notice: effectiveness {eff:.2f}")
        outer = self._outer_params()
        if outer == self._outer_values:
            return  # e.g. telemetry rate or a failsafe timeout: the outer loops stay as they are
        self._outer_values = outer
        if self.state.flying:
            self.build(est, fresh=False)

    def _outer_params(self) -> tuple[float, ...]:
        """The values the outer loops are built from (a change rebuilds them live)."""
        return tuple(v for n, v in self.params.items() if n.startswith(OUTER_PREFIXES))

    # -------------------------------------------------------------- stepping
    def outer_due(self, t_s: float) -> float | None:
        """The outer sample time (s) when an outer step is due at ``t_s``, else None."""
        if t_s + 1e-9 < self.next_outer_s:
            return None
        ts = self.controllers["alt"].ts_s
        self.next_outer_s += ts
        if self.next_outer_s < t_s:  # fell behind (e.g. a rate change): no catch-up burst
            self.next_outer_s = t_s + ts
        return ts

    def outer_step(self, t_s: float, est: Estimate, refs: dict[str, AxisReference]) -> None:
        """One step of the three outer loops."""
        y = {"north": float(est.pos_ned_m[0]), "east": float(est.pos_ned_m[1]), "alt": est.alt_m}
        qp_s, qp_it = 0.0, 0
        self._output_bounds(refs)
        self.outer_ran = True
        self.outer_steps += 1
        fell_back = False
        for axis in AXES:
            ctrl = self.controllers[axis]
            cmd = ctrl.update(t_s, y[axis], refs[axis])
            self.u[axis] = cmd.u
            m = self._u_mean.get(axis, cmd.u)
            self._u_mean[axis] = m + 0.1 * (cmd.u - m)  # ~0.5 s mean at 20 Hz
            self.last_cmd[axis] = cmd
            self.stepped[axis] = ctrl
            if cmd.solution is not None:
                qp_s += cmd.solution.solve_time_s
                qp_it += cmd.solution.iterations
                fell_back |= cmd.solution.status == "infeasible"  # hard bounds made soft
        self.soft_steps += fell_back
        self.qp_us, self.qp_it = qp_s * 1e6, qp_it

    def _output_bounds(self, refs: dict[str, AxisReference]) -> None:
        """Output constraints (Eq. 2.35) as a band around the set-point, re-applied when it moves.

        Not during take-off and landing ramps: the band is for holding a set-point.
        """
        for axis in AXES:
            want = None if self.state.ramp is not None else refs[axis].setpoint
            if self._bound_sp.get(axis, "unset") == want:
                continue
            self._bound_sp[axis] = want
            lim = output_limits(self.params, axis, want)
            if axis == "alt" and self.lift_headroom_n is not None:
                eff = self.effectiveness
                cap = max(lim.u_min + 0.5, LIFT_CAP * self.lift_headroom_n / eff)
                lim = dataclasses.replace(lim, u_max=min(lim.u_max, cap))
            self.controllers[axis].set_limits(lim)

    def inner(self, est: Estimate, recovering: bool) -> np.ndarray:
        """The attitude loop and the mixer: motor duties (0.06..0.1). ``recovering``: level."""
        mass = self.lift_base_mass()
        env = self.params["ENV_TILT_RAD"]
        if recovering:
            roll_c, pitch_c = 0.0, 0.0
        else:
            # Eq. (3.9)-(3.10): u_north = sin(theta_thesis) = -sin(pitch), u_east = sin(roll),
            # rotated from NED into the heading frame.
            yaw = float(est.euler_rad[2])
            un, ue = self.u["north"], self.u["east"]
            fwd = math.cos(yaw) * un + math.sin(yaw) * ue
            right = -math.sin(yaw) * un + math.cos(yaw) * ue
            pitch_c = -math.asin(max(-1.0, min(1.0, fwd)))
            roll_c = math.asin(max(-1.0, min(1.0, right)))
            pitch_c = max(-env, min(env, pitch_c))
            roll_c = max(-env, min(env, roll_c))
        roll, pitch = float(est.euler_rad[0]), float(est.euler_rad[1])
        tilt_comp = max(0.5, math.cos(roll) * math.cos(pitch))
        # No 1/effectiveness for a ground notice: the outer controllers carry it in their model
        # gain (set_effectiveness in build), so their Lift makes up for it (the thesis's way).
        # A loss the IMU measured is in the allocation's per-motor effectiveness, which raises
        # the duties by 1/e_i so the thrust is as asked: the hover thrust is known at once, and
        # dividing by e here as well would count it twice.
        thrust_n = (mass * G_M_S2 + self.u["alt"]) / tilt_comp
        # The yaw command is the NED yaw set-point; the attitude loop wraps its error to
        # [-pi, pi), so the vehicle turns the short way.
        # on the floor (below MIN_ALT_M) an error outside the integral's band does not wind it up
        self.attitude.rest_integration = est.alt_m > MIN_ALT_M
        mc = self.attitude.update(
            est.euler_rad, est.rates_rad_s, (roll_c, pitch_c, self.state.yaw_sp_rad), thrust_n
        )
        d = mc.duty.tolist() if isinstance(mc.duty, np.ndarray) else [float(x) for x in mc.duty]
        # duty saturation: the allocation cut the request, or a motor sits at a duty bound
        self.ctl_ticks += 1
        if mc.saturated or min(d) <= DUTY_DEADBAND + 1e-9 or max(d) >= DUTY_MAX - 1e-9:
            self.sat_ticks += 1
        lo, hi = DUTY_DEADBAND, DUTY_MAX
        return np.array([lo if x < lo else hi if x > hi else x for x in d])
