"""The autopilot core: one synchronous, pure ``tick(now, inputs) -> outputs``.

It owns no socket and reads no clock: the process around it (``onboard.process``) moves bytes
and passes both clocks in. The core composes the rooms, each a module of its own:

* ``ground`` / ``commands``: ground messages in (the edge), COMMAND_* into the rooms, ACKs out;
* ``modes``: arming and the mode state machine; ``failsafes``: the failsafe rule table;
* ``guidance``: the target, ramps, references and GUIDED set-points;
* ``mission_exec``: mission execution (``mission``: the protocol);
* ``control_stack``: the outer loops' lifecycle and step, the attitude loop and mixer;
* ``health``: what the IMU says of the mass and the motors, and its accommodation;
* ``telemetry``: everything the ground sees (the edge).

Two clocks (DESIGN section 2): ``now.vehicle_s`` (the emulator's simulation time in lockstep)
drives control, missions, hold times and telemetry timestamps; ``now.wall_s``
(``time.monotonic``) drives link liveness: ground heartbeats, the set-point stream, the
emulator link.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from onboard.commands import Commands
from onboard.control_stack import ControlStack
from onboard.estimator import Estimate, Estimator
from onboard.failsafes import (
    Action,
    CrashWatch,
    FailsafeMonitor,
    Phase,
    Transition,
    VehicleLinkWatch,
    fence_margin_m,
    fence_violation,
    link_signals,
    vehicle_signals,
)
from onboard.fence import MissionFence
from onboard.ground import GroundInput
from onboard.guidance import Guidance
from onboard.health import ActuatorHealth
from onboard.mission import MissionProtocol
from onboard.mission_exec import MissionExec
from onboard.modes import Modes
from onboard.params import ParamStore, geo_origin
from onboard.state import (
    SERVO_HOLD,
    SERVO_RELEASE,
    Battery,
    Events,
    FlightState,
    Now,
    Result,
    Severity,
    Target,
    TickInputs,
)
from onboard.telemetry import Telemetry as TelemetryOut
from onboard.telemetry import actuator_message
from qball_common.constants import DUTY_DEADBAND, DUTY_IDLE
from qball_common.ids import GCS_COMPID, MODE_NAMES, MODES


@dataclasses.dataclass(slots=True)
class TickOutputs:
    duty: np.ndarray | None  # 4 motor duties (0..0.1) or None on a housekeeping tick
    servo: float
    armed: bool
    to_ground: list[Any]
    to_sim: list[Any]

    def actuator_message(self, time_usec: int, lockstep: bool) -> Any:
        return actuator_message(self.duty, self.servo, self.armed, time_usec, lockstep)


class Autopilot:
    """The pure core. See the module docstring.

    Parameters
    ----------
    params : ParamStore
        The live parameter table.
    rate_hz : float
        Tick rate (Hz); the MPCs run every ``MPC_TS_S`` inside it.
    vehicle : dict
        Model constants (see ``control_stack.VEHICLE_DEFAULTS``).
    lockstep : bool
        The emulator owns time: a vehicle-link loss then disarms nothing (time stands still).
    """

    def __init__(
        self,
        params: ParamStore,
        rate_hz: float = 100.0,
        vehicle: dict[str, float] | None = None,
        sysid: int = 1,
        compid: int = 1,
        lockstep: bool = False,
    ) -> None:
        self.params = params
        self.rate_hz = rate_hz
        self.lockstep = lockstep
        self.dt_s = 1.0 / rate_hz
        self.sysid, self.compid = sysid, compid
        self.state = FlightState(payload_attached=params["MDL_PAYLOAD_KG"] > 0)
        self.events = Events()
        self.counters = {
            "ticks": 0,
            "refused_setpoints": 0,
            "foreign_commands": 0,
            "overruns": 0,
            "setup_signing_refused": 0,
            "bad_ground": 0,
        }
        s, ev = self.state, self.events
        self.estimator = Estimator(self.dt_s)
        self.missions = MissionProtocol()
        self.fence = MissionFence(s, params, self.estimator)
        self.missions.check_item = self.fence.item_refusal
        self.missions.note = lambda text: self.events.note(Severity.WARNING, text)
        self.missions.origin = lambda: geo_origin(self.params)
        self.stack = ControlStack(s, params, self.estimator, ev, rate_hz, vehicle)
        self.health = ActuatorHealth(s, params, ev, self.stack, self.dt_s)
        self.guidance = Guidance(s, params, self.estimator, ev, self.counters)
        self.mission = MissionExec(s, params, ev, self.missions, actions=self)
        self.link = VehicleLinkWatch()
        self.modes = Modes(s, params, ev, self.estimator, self.guidance, self.stack, self.mission,
                           self.link)
        self.commands = Commands(s, params, ev, self.modes, payload=self, sysid=sysid)
        self.ground = GroundInput(
            s, params, ev, self.counters, self.commands, self.guidance, self.missions, sysid
        )
        self.failsafes = FailsafeMonitor()
        self.crash = CrashWatch()
        self.telemetry = TelemetryOut(
            s, params, ev, self.stack, self.failsafes, self.link, self.missions, self.mission
        )
        self.telemetry.prearm_ok = lambda: (self.state.armed
                                            or self.modes.arm_check()[1] is None)
        self.commands.home_message = self.telemetry.home_position
        self.commands.request_message = self.telemetry.requested
        self.commands.set_interval = self.telemetry.rates.set_interval
        self.commands.get_interval = self.telemetry.rates.interval_us
        self._duty = np.full(4, DUTY_DEADBAND)
        # (now, estimate or None, control seconds) of a tick whose tick_finish is still due
        self._pending_finish: tuple[Now, Estimate | None, float] | None = None

    # ------------------------------------------------------------------ the shared state
    @property
    def armed(self) -> bool:
        return self.state.armed

    @property
    def mode(self) -> int:
        return self.state.mode

    @property
    def flying(self) -> bool:
        return self.state.flying

    @property
    def target(self) -> Target:
        return self.state.target

    @property
    def home(self) -> tuple[float, float]:
        return self.state.home

    # ------------------------------------------------------------------ tick
    def tick(self, now: Now, inputs: TickInputs) -> TickOutputs:
        """One tick: :meth:`tick_control` then :meth:`tick_finish`."""
        out = self.tick_control(now, inputs)
        self.tick_finish(out)
        return out

    def tick_control(self, now: Now, inputs: TickInputs) -> TickOutputs:
        """The part of a tick the actuators wait for: inputs, failsafes, control.

        Its outputs carry the duties; the telemetry, heartbeats and event texts of the tick
        are added by :meth:`tick_finish`, which the process calls after it has sent the
        actuator message (so the emulator steps while the telemetry is built).
        """
        t0 = time.perf_counter()  # measures compute time for telemetry only; drives no logic
        to_ground: list[Any] = []
        to_sim: list[Any] = []
        tm = self.telemetry
        tm.late_us_max = max(tm.late_us_max, inputs.late_us)
        control_tick = inputs.gyro_rad_s is not None
        if inputs.frame_seen and not control_tick:
            self.link.seen(now.wall_s)
        if control_tick:
            self.state.vehicle_s = now.vehicle_s
            if self.link.frame(now.wall_s):
                self.events.note(Severity.INFO, "vehicle link restored")
        for msg in inputs.ground:
            self.ground.handle(msg, now.wall_s, to_ground, to_sim)
        to_ground.extend(self.missions.service(now.wall_s))
        if inputs.battery is not None:
            self.state.battery = inputs.battery
            self.state.battery_v = inputs.battery.voltage_v
        elif inputs.battery_v is not None:
            self.state.battery = Battery(inputs.battery_v)
            self.state.battery_v = inputs.battery_v
        self._link_failsafes(now)
        duty = None
        est: Estimate | None = None
        if inputs.gyro_rad_s is not None:  # a control tick
            self.estimator.predict(now.vehicle_s, inputs.gyro_rad_s)
            for t_s, pos, quat in inputs.mocap:
                self.estimator.correct_mocap(t_s, pos, quat)
            est = self.estimator.estimate()
            accel = None if inputs.accel_m_s2 is None else inputs.accel_m_s2.tolist()
            self.health.update(now.vehicle_s, inputs.gyro_rad_s.tolist(), accel,
                               self._duty.tolist(), est.alt_m)
            self.stack.apply_param_changes(est)
            self._vehicle_failsafes(est)
            self.modes.rtl_step(est)
            why = self.health.authority(est.alt_m)  # a fault beyond the thrust authority
            if why is not None:
                self.modes.controlled_descent(why)
            self.mission.run(est)
            self.stack.outer_ran = False
            duty = self._control(now.vehicle_s, est)
            self._duty = duty
            self.counters["ticks"] += 1
        self._pending_finish = (now, est, time.perf_counter() - t0)
        return TickOutputs(duty, self.state.servo, self.state.armed, to_ground, to_sim)

    def tick_finish(self, out: TickOutputs) -> None:
        """Complete the tick that :meth:`tick_control` returned ``out`` for (once)."""
        pending, self._pending_finish = self._pending_finish, None
        if pending is None:
            return
        now, est, control_s = pending
        t0 = time.perf_counter()
        self.telemetry.finish(now, est, self._duty, out.to_ground, out.to_sim)
        if est is not None:
            # TICK_US: the whole tick (both parts), telemetry included; reported in the next
            # telemetry period
            tm = self.telemetry
            tick_us = (control_s + time.perf_counter() - t0) * 1e6
            tm.tick_us = max(tm.tick_us, tick_us)
            if self.stack.outer_ran:  # OUT_US: the same time, of the ticks with the MPC steps
                tm.outer_tick_us = max(tm.outer_tick_us, tick_us)

    def take_signing_request(self) -> tuple[bytes, int] | None:
        """A SETUP_SIGNING accepted since the last call: (key, initial timestamp), once."""
        req, self.ground.signing_request = self.ground.signing_request, None
        return req

    # ------------------------------------------------------------------ failsafes
    def _link_failsafes(self, now: Now) -> None:
        if self.link.expired(now.wall_s, self.params["FS_SIM_TMO_S"]):
            self.events.note(Severity.CRITICAL, "vehicle link lost")
            # Real time: no sensors, no control: motors stop. Lockstep: the vehicle's time
            # stands still with its frames (a loaded machine can stall the emulator), so the
            # loss is reported and the flight resumes with the next frame.
            if self.state.armed and not self.lockstep:
                self.modes.do_disarm("vehicle link lost")
        if not (self.state.armed and self.state.flying):
            return
        g = self.guidance
        streaming = self.state.mode == MODES["GUIDED"] and g.stream_started
        signals = link_signals(
            now.wall_s, g.last_sp_wall if streaming else None, self.ground.last_heartbeat_wall
        )
        self.failsafes.check(Phase.LINK, signals, self.params, self._mode, self._apply)

    def _vehicle_failsafes(self, est: Estimate) -> None:
        if not (self.state.armed and self.state.flying):
            self.crash.reset()
            return
        s = self.state
        signals = vehicle_signals(est, s.home, s.battery_v, self.params)
        tilt = signals["tilt_rad"]
        assert tilt is not None
        crash = self.crash.update(s.vehicle_s, tilt, est.alt_m, s.ref_alt_m, self.params)
        if crash is not None:
            # Disarmed and on the ground: a fault cleared later finds nothing to fly back to;
            # only a new arm and take-off fly again.
            self.events.note(Severity.CRITICAL, f"crash detected: {crash}, disarmed")
            self.modes.do_disarm("crash")
            self.modes.set_mode(MODES["STABILIZE"], "crash")
            return
        self.failsafes.check(
            Phase.VEHICLE, signals, self.params, self._mode, lambda t: self._apply(t, est)
        )
        self._keep_target_inside()

    def _mode(self) -> int:
        return self.state.mode

    def _apply(self, t: Transition, est: Estimate | None = None) -> None:
        """A failsafe fired or cleared: say so, then act (``est``: a vehicle-phase rule's)."""
        rule = t.rule
        if (rule.action is Action.LOITER_AT_FENCE and not t.cleared
                and self.state.mode in (MODES["LAND"], MODES["RTL"])):
            # LAND and RTL already bring it down or home: a breach never overrides them
            keep = MODE_NAMES[self.state.mode]
            self.events.note(rule.severity, f"failsafe: geofence, keeping {keep}")
            return
        self.events.note(Severity.INFO if t.cleared else rule.severity, t.text)
        if rule.action is Action.LEVEL:
            if t.cleared:
                self.stack.rebuild()  # the outer loops take over again from here
        elif rule.action is Action.LAND:
            self.modes.set_mode(MODES["LAND"], rule.why)
        elif rule.action is Action.LOITER:
            self.modes.set_mode(MODES["LOITER"], rule.why)
        elif not t.cleared:
            assert rule.action is Action.LOITER_AT_FENCE and est is not None
            self.modes.set_mode(MODES["LOITER"], rule.why)
            self._hold_at_fence(est.pos_ned_m[0], est.pos_ned_m[1])

    def _hold_at_fence(self, north_m: float, east_m: float) -> None:
        """The target nearest (north, east) inside the fence by 1.5 margins, from home; the
        altitude as low as the reference and the inset ceiling."""
        s, fence = self.state, self.params["FENCE_XY_M"]
        inset = 1.5 * fence_margin_m(self.params)
        lim = max(0.0, fence - inset)
        n, e = north_m - s.home[0], east_m - s.home[1]
        clip = lambda v: max(-lim, min(lim, v))  # noqa: E731
        s.target = Target(
            s.home[0] + clip(n), s.home[1] + clip(e),
            min(s.target.alt_m, s.ref_alt_m, self.params["FENCE_ALT_M"] - inset),
        )

    def _keep_target_inside(self) -> None:
        """During a breach (outside LAND/RTL) a target outside the fence is pulled inside: a
        mode change's "hold here" must not hold the vehicle outside."""
        s = self.state
        if (not self.failsafes.active("geofence") or s.mode in (MODES["LAND"], MODES["RTL"])
                or not self.params.get_int("FENCE_ENABLE")):
            return
        t = s.target
        if fence_violation(t.north_m, t.east_m, t.alt_m, s.home, self.params) is not None:
            self._hold_at_fence(t.north_m, t.east_m)

    # ------------------------------------------------------------------ actions of the rooms
    def start_flight(self) -> None:
        self.modes.start_flight()

    def set_mode(self, mode: int, why: str, keep_target: bool = False) -> Result:
        return self.modes.set_mode(mode, why, keep_target)

    def gripper(self, grab: bool) -> None:
        """DO_GRIPPER: hold or release the payload; a release changes the outer loops' mass."""
        s = self.state
        s.servo = SERVO_HOLD if grab else SERVO_RELEASE
        if not grab and s.payload_attached:
            s.payload_attached = False
            self.events.note(Severity.INFO, f"payload release commanded t={s.vehicle_s:.2f}")
            self.stack.payload_released()

    # ------------------------------------------------------------------ control
    def _control(self, t_s: float, est: Estimate) -> np.ndarray:
        s = self.state
        self.guidance.take_yaw()
        if not s.armed:
            return np.full(4, DUTY_DEADBAND)
        if not s.flying:
            return np.full(4, DUTY_IDLE)
        if self.modes.landed(est):
            return np.full(4, DUTY_DEADBAND)
        ts = self.stack.outer_due(t_s)
        if ts is not None:
            self.guidance.advance(ts)
            self.stack.outer_step(t_s, est, self.guidance.references(ts))
        return self.stack.inner(est, self.failsafes.active("tilt"))


__all__ = [
    "Autopilot",
    "Battery",
    "GCS_COMPID",
    "Now",
    "Target",
    "TickInputs",
    "TickOutputs",
]
