"""The autopilot core: one synchronous, pure ``tick(now, inputs) -> outputs``.

Everything the autopilot decides lives here: estimation, modes, commands with their
COMMAND_ACKs, set-points, missions, parameters, failsafes, outer loops at the MPC sample time,
the attitude loop and the mixer at the tick rate, and telemetry. It owns no socket and reads no
clock: the process around it (``onboard.process``) moves bytes and passes both clocks in.

Two clocks (DESIGN section 2): ``now.vehicle_s`` (the emulator's simulation time in lockstep)
drives control, missions, hold times and telemetry timestamps; ``now.wall_s``
(``time.monotonic``) drives link liveness: ground heartbeats, the set-point stream, the
emulator link.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from typing import Any

import numpy as np

from onboard.control.types import AXES, AxisCommand, AxisController, AxisReference, FloatArray
from onboard.estimator import Estimate, Estimator
from onboard.mission import MissionProtocol
from onboard.outer import build_axis_controller, output_limits
from onboard.params import SPECS, ParamError, ParamStore
from qball_common.constants import (
    DUTY_DEADBAND,
    DUTY_IDLE,
    DUTY_MAX,
    G_M_S2,
    K_MOTOR_N,
    US_PER_DUTY,
)
from qball_common.frames import quat_from_euler
from qball_common.ids import (
    GCS_COMPID,
    HIL_FLAG_LOCKSTEP,
    HIL_MODE_ARMED,
    MODE_NAMES,
    MODES,
    SIM_COMPID,
    param_id,
)
from qball_common.link import mavlink

SERVO_HOLD = 1.0
SERVO_RELEASE = -1.0
PAYLOAD_SERVO_CHANNEL = 5  # DO_SET_SERVO instance of the payload servo
MIN_STREAM_HZ = 2.0
BATTERY_PERIOD_S = 0.5  # BATTERY_STATUS to the ground at 2 Hz of vehicle time
UINT16_MAX = 65535
INT16_MAX = 32767
OUTER_PREFIXES = ("CTRL_", "MPC_", "EMPC_", "MDL_", "FTC_")  # parameters of the outer loops
FORCE_DISARM_MAGIC = 21196
# POSITION_TARGET_LOCAL_NED telemetry: position, velocity (zero without a feed-forward) and
# yaw in use; acceleration and yaw rate ignored.
TARGET_MASK_POS_VEL_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE

CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@dataclasses.dataclass(frozen=True, slots=True)
class Now:
    vehicle_s: float
    wall_s: float


@dataclasses.dataclass(frozen=True, slots=True)
class Battery:
    """The pack as the vehicle's battery monitor reports it (the emulator's BATTERY_STATUS).

    ``voltage_v`` pack voltage (V); ``current_a`` (A), ``consumed_mah`` (mAh) and
    ``remaining_pct`` (0..100) None where unknown; ``cells_mv`` the cell voltages (mV) as
    measured, () when only the total is known.
    """

    voltage_v: float
    current_a: float | None = None
    consumed_mah: float | None = None
    remaining_pct: int | None = None
    cells_mv: tuple[int, ...] = ()


@dataclasses.dataclass(slots=True)
class TickInputs:
    """What arrived since the last tick.

    ``gyro_rad_s`` is set when a new HIL_SENSOR frame arrived (a control tick); None for a
    housekeeping tick (messages and link failsafes only, no actuator output). ``battery`` is
    the latest battery report; ``battery_v`` a bare pack voltage (V) when that is all there is.
    """

    gyro_rad_s: np.ndarray | None = None
    accel_m_s2: np.ndarray | None = None
    mocap: list[tuple[float, np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)
    battery_v: float | None = None
    battery: Battery | None = None
    ground: list[Any] = dataclasses.field(default_factory=list)
    late_us: float = 0.0
    frame_seen: bool = False  # a re-sent frame arrived: the vehicle link is alive


@dataclasses.dataclass(slots=True)
class TickOutputs:
    duty: np.ndarray | None  # 4 motor duties (0..0.1) or None on a housekeeping tick
    servo: float
    armed: bool
    to_ground: list[Any]
    to_sim: list[Any]

    def actuator_message(self, time_usec: int, lockstep: bool) -> Any:
        controls = [0.0] * 16
        duty = self.duty if self.duty is not None else np.full(4, DUTY_DEADBAND)
        for i in range(4):
            controls[i] = float(duty[i]) / DUTY_MAX
        controls[4] = self.servo
        return mavlink.MAVLink_hil_actuator_controls_message(
            time_usec,
            controls,
            HIL_MODE_ARMED if self.armed else 0,
            HIL_FLAG_LOCKSTEP if lockstep else 0,
        )


@dataclasses.dataclass(slots=True)
class Target:
    """The position set-point in NED, with an optional velocity feed-forward and yaw.

    ``yaw_rad`` is a NED yaw set-point (clockwise seen from above, 0 = north); None keeps the
    yaw set-point in effect (``Autopilot.yaw_sp_rad``): take-off, mission items, LOITER, LAND
    and RTL hold the yaw the vehicle was last given.
    """

    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None


class Autopilot:
    """The pure core. See the module docstring.

    Parameters
    ----------
    params : ParamStore
        The live parameter table.
    rate_hz : float
        Tick rate (Hz); the MPCs run every ``MPC_TS_S`` inside it.
    inner : attitude controller
        Built from ``vehicle`` when None.
    vehicle : dict
        Model constants: mass_kg, inertia, arm_m, c, k_motor_n, w_motor_rad_s.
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
        from onboard.control.attitude import AttitudeController

        self.params = params
        self.rate_hz = rate_hz
        self.lockstep = lockstep
        self.dt_s = 1.0 / rate_hz
        self.sysid, self.compid = sysid, compid
        v = {
            "ixx": 0.03,
            "iyy": 0.04,
            "izz": 0.03,
            "arm_m": 0.2,
            "c": 1.0,
            "k_motor_n": K_MOTOR_N,
            "w_motor_rad_s": 15.0,
        }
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
        self.estimator = Estimator(self.dt_s)
        self.missions = MissionProtocol()
        # Import every outer-loop module now: a first import inside a tick (scipy.signal, ~1 s)
        # stalled the loop at take-off and at a live CTRL_TYPE switch.
        for mod in ("mpc", "efficient", "pid", "lqr", "baselines_config", "models", "config"):
            importlib.import_module(f"onboard.control.{mod}")
        # state
        self.armed = False
        self.mode = MODES["STABILIZE"]
        self.flying = False
        self.payload_attached = params["MDL_PAYLOAD_KG"] > 0
        self.servo = SERVO_HOLD
        self.target = Target()
        self.yaw_sp_rad = 0.0  # NED yaw set-point in effect (rad, [-pi, pi)); 0 from arming
        self.home = (0.0, 0.0)
        self.ramp: tuple[float, float] | None = None  # (alt target, rate m/s) for take-off/land
        self.ref_alt_m = 0.0
        self.controllers: dict[str, AxisController] = {}
        self.u = {"north": 0.0, "east": 0.0, "alt": 0.0}
        self.last_cmd: dict[str, AxisCommand] = {}
        self._bound_sp: dict[str, float | None] = {}
        self._params_version = params.version
        self._outer_values = self._outer_params()
        self._next_mpc_s = 0.0
        self._vehicle_s = 0.0
        self._duty = np.full(4, DUTY_DEADBAND)
        self._events: list[tuple[int, str]] = []
        self._last_gcs_hb_wall: float | None = None
        self._last_sp_wall: float | None = None
        self._sp_stream_started = False
        self._pending_sp: Target | None = None
        self._last_frame_wall: float | None = None
        self._sim_link_lost = False
        self._next_telem_s = 0.0
        self._next_ctl_telem_s = 0.0
        self._next_hb_wall = -math.inf
        self._hb_state: tuple[bool, int] | None = None  # (armed, mode) of the last heartbeat
        self._next_slow_s = 0.0
        self._mission_seq = -1
        self._mission_hold_until: float | None = None
        self._mission_reached_sent = -1
        self._mission_reached = -1
        self._mission_item_started = False
        self._mission_item_t0 = 0.0
        self._recovering = False
        self._effectiveness = 1.0
        self._qp_us = 0.0
        self._qp_it = 0
        self._tick_us = 0.0
        self._ctl_ticks = 0  # flying ticks (attitude loop + allocation ran)
        self._sat_ticks = 0  # ... of which the allocation saturated (SAT_N / CTL_N telemetry)
        self._outer_steps = 0  # outer-loop steps (OUT_N)
        self._soft_steps = 0  # ... whose hard output bounds were infeasible: solved soft (SOFT_N)
        self._outer_ran = False  # this tick ran the outer loops (telemetry waits a tick)
        self._refs_key: tuple[Any, ...] | None = None
        self._refs: dict[str, AxisReference] = {}
        self._horizon_fn: dict[str, Any] = {}  # axis -> predicted_horizon of the last stepper
        self._late_us_max = 0.0
        self._fence_breached = False
        self._batt_low = False
        self._battery_v = math.nan
        self._battery: Battery | None = None
        self._next_batt_s = 0.0
        self._last_command: tuple[tuple[Any, ...], int] | None = None
        self._u_mean: dict[str, float] = {}
        self.counters = {
            "ticks": 0,
            "refused_setpoints": 0,
            "foreign_commands": 0,
            "overruns": 0,
            "setup_signing_refused": 0,
            "bad_ground": 0,
        }
        self._next_foreign_note_wall = -math.inf
        # A SETUP_SIGNING accepted by the core: (key, initial timestamp) for the process to apply.
        self.signing_request: tuple[bytes, int] | None = None
        # (now, estimate or None, control seconds) of a tick whose tick_finish is still due
        self._pending_finish: tuple[Now, Estimate | None, float] | None = None

    # ------------------------------------------------------------------ public API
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
        self._late_us_max = max(self._late_us_max, inputs.late_us)
        control_tick = inputs.gyro_rad_s is not None
        if inputs.frame_seen and not control_tick:
            self._last_frame_wall = now.wall_s
        if control_tick:
            self._vehicle_s = now.vehicle_s
            self._last_frame_wall = now.wall_s
            if self._sim_link_lost:
                self._sim_link_lost = False
                self._event(mavlink.MAV_SEVERITY_INFO, "vehicle link restored")
        for msg in inputs.ground:
            try:
                self._handle_ground(msg, now, to_ground, to_sim)
            except (ValueError, OverflowError, TypeError, KeyError, IndexError) as exc:
                # A field no handler expected (int(inf), a NaN index...): drop and count it;
                # a command still gets its ACK. Bad input never stops the loop.
                self.counters["bad_ground"] += 1
                self._event(
                    mavlink.MAV_SEVERITY_WARNING, f"bad {msg.get_type()[:20]}: {type(exc).__name__}"
                )
                if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                    to_ground.append(self._ack(msg, mavlink.MAV_RESULT_FAILED))
        to_ground.extend(self.missions.service(now.wall_s))
        if inputs.battery is not None:
            self._battery = inputs.battery
            self._battery_v = inputs.battery.voltage_v
        elif inputs.battery_v is not None:
            self._battery = Battery(inputs.battery_v)
            self._battery_v = inputs.battery_v
        self._check_link_failsafes(now)
        duty = None
        est: Estimate | None = None
        if inputs.gyro_rad_s is not None:  # a control tick
            self.estimator.predict(now.vehicle_s, inputs.gyro_rad_s)
            for t_s, pos, quat in inputs.mocap:
                self.estimator.correct_mocap(t_s, pos, quat)
            est = self.estimator.estimate()
            self._apply_param_changes(est)
            self._check_vehicle_failsafes(est)
            self._run_mission(est)
            self._outer_ran = False
            duty = self._control(now.vehicle_s, est)
            self._duty = duty
            self.counters["ticks"] += 1
        self._pending_finish = (now, est, time.perf_counter() - t0)
        return TickOutputs(duty, self.servo, self.armed, to_ground, to_sim)

    def tick_finish(self, out: TickOutputs) -> None:
        """Complete the tick that :meth:`tick_control` returned ``out`` for (once)."""
        pending, self._pending_finish = self._pending_finish, None
        if pending is None:
            return
        now, est, control_s = pending
        t0 = time.perf_counter()
        to_ground, to_sim = out.to_ground, out.to_sim
        control_tick = est is not None
        # 1 Hz of wall time, and at once when armed or mode changes: in lockstep a second of
        # wall time is 20 s of flight, and a log would otherwise date the change that late.
        # Before this tick's telemetry: its SERVO_OUTPUT_RAW already has the new state's
        # outputs (e.g. the stop duty of the tick that disarmed), so a log read in order
        # attributes it to that state.
        state = (self.armed, self.mode)
        if now.wall_s >= self._next_hb_wall or state != self._hb_state:
            self._next_hb_wall = now.wall_s + 1.0
            self._hb_state = state
            to_ground.append(self._heartbeat())
            to_ground.append(self._sys_status())
            to_sim.append(self._heartbeat())
        if est is not None:  # a control tick
            self._telemetry(now, est, to_ground)
        for severity, text in self._events:
            to_ground.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))
        self._events.clear()
        if control_tick:
            # TICK_US: the whole tick (both parts), telemetry included; reported in the next
            # telemetry period
            self._tick_us = max(self._tick_us, (control_s + time.perf_counter() - t0) * 1e6)

    # ------------------------------------------------------------------ events
    def _event(self, severity: int, text: str) -> None:
        self._events.append((severity, text))

    # ------------------------------------------------------------------ ground messages
    def _handle_ground(self, msg: Any, now: Now, to_ground: list[Any], to_sim: list[Any]) -> None:
        t = msg.get_type()
        src_sys = msg.get_srcSystem()
        allowed = src_sys == self.params.get_int("GCS_SYSID")
        if t == "HEARTBEAT":
            if allowed:
                self._last_gcs_hb_wall = now.wall_s
            return
        target_sys = getattr(msg, "target_system", self.sysid)
        if target_sys not in (0, self.sysid):
            return
        if not allowed:
            self.counters["foreign_commands"] += 1
            if now.wall_s >= self._next_foreign_note_wall:  # one note per second at most
                self._next_foreign_note_wall = now.wall_s + 1.0
                self._event(mavlink.MAV_SEVERITY_WARNING, f"refused {t[:20]} from sysid {src_sys}")
            if t in ("COMMAND_LONG", "COMMAND_INT"):
                to_ground.append(self._ack(msg, mavlink.MAV_RESULT_DENIED))
            return
        if t == "SETUP_SIGNING":
            self._setup_signing(msg)
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            to_ground.append(self._command_once(msg, now, to_sim))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg, now)
        elif t.startswith("MISSION_"):
            to_ground.extend(self.missions.handle(msg, now.wall_s))
        elif t == "PARAM_REQUEST_LIST":
            n = len(SPECS)
            for i, (name, value) in enumerate(self.params.items()):
                to_ground.append(self._param_value(name, value, i, n))
        elif t == "PARAM_REQUEST_READ":
            try:
                if msg.param_index >= 0:
                    name, value = self.params.by_index(msg.param_index)
                else:
                    name = param_id(msg.param_id)
                    value = self.params[name]
                to_ground.append(
                    self._param_value(name, value, self.params.index_of(name), len(SPECS))
                )
            except (ParamError, KeyError):
                self._event(
                    mavlink.MAV_SEVERITY_WARNING, f"param read: no {param_id(msg.param_id)!r}"
                )
        elif t == "PARAM_SET":
            name = param_id(msg.param_id)
            try:
                self.params.set(name, float(msg.param_value))
            except ParamError as exc:
                self._event(mavlink.MAV_SEVERITY_WARNING, f"param refused: {exc}"[:50])
                if name not in self._param_names():
                    return
            to_ground.append(
                self._param_value(name, self.params[name], self.params.index_of(name), len(SPECS))
            )

    def _setup_signing(self, msg: Any) -> None:
        """SETUP_SIGNING: a new key (all zero = signing off), refused while armed.

        The key is handed to the process (``signing_request``) and never written to an event.
        """
        if self.armed:
            self.counters["setup_signing_refused"] += 1
            self._event(mavlink.MAV_SEVERITY_WARNING, "signing setup refused: armed")
            return
        key = bytes(msg.secret_key)
        self.signing_request = (key, int(msg.initial_timestamp))
        self._event(
            mavlink.MAV_SEVERITY_INFO, "signing disabled" if not any(key) else "signing key updated"
        )

    def _param_names(self) -> set[str]:
        return {s.name for s in SPECS}

    def _param_value(self, name: str, value: float, index: int, count: int) -> Any:
        return mavlink.MAVLink_param_value_message(
            name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, count, index
        )

    def _ack(self, msg: Any, result: int) -> Any:
        return mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    # ------------------------------------------------------------------ commands
    def _command_once(self, msg: Any, now: Now, to_sim: list[Any]) -> Any:
        """A retry (``confirmation`` > 0) of the command just answered gets the same answer.

        MAVLink retries re-send the same command with the confirmation counter raised; the
        first copy may have been executed and only its ACK lost, so executing again could give
        another answer (a take-off retried after its ramp ended would be "rejected").
        """
        key = (
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            msg.get_type(),
            msg.command,
            tuple(
                repr(getattr(msg, f))
                for f in msg.get_fieldnames()  # repr: NaN == NaN
                if f.startswith("param") or f in ("x", "y", "z")
            ),
        )
        last = self._last_command
        if last is not None and getattr(msg, "confirmation", 0) > 0 and last[0] == key:
            return self._ack(msg, last[1])
        ack = self._command(msg, now, to_sim)
        self._last_command = (key, ack.result)
        return ack

    def _command(self, msg: Any, now: Now, to_sim: list[Any]) -> Any:
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        R = mavlink
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return self._ack(msg, self._arm())
            if p[0] == 0.0:
                return self._ack(msg, self._disarm(force=int(p[1]) == FORCE_DISARM_MAGIC))
            return self._ack(msg, R.MAV_RESULT_DENIED)
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & CUSTOM:
                return self._ack(msg, R.MAV_RESULT_UNSUPPORTED)
            return self._ack(msg, self._set_mode(int(p[1]), "command"))
        if cmd == R.MAV_CMD_NAV_TAKEOFF:
            return self._ack(msg, self._takeoff(p[6]))
        if cmd == R.MAV_CMD_NAV_LAND:
            if not self.armed:
                return self._ack(msg, R.MAV_RESULT_TEMPORARILY_REJECTED)
            return self._ack(msg, self._set_mode(MODES["LAND"], "command"))
        if cmd == R.MAV_CMD_MISSION_START:
            return self._ack(msg, self._set_mode(MODES["AUTO"], "command"))
        if cmd == R.MAV_CMD_DO_GRIPPER:
            if p[1] not in (0.0, 1.0):
                return self._ack(msg, R.MAV_RESULT_DENIED)
            self._gripper(p[1] == 1.0)
            return self._ack(msg, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_DO_SET_SERVO:
            if int(p[0]) != PAYLOAD_SERVO_CHANNEL or not (
                math.isfinite(p[1]) and 800 <= p[1] <= 2200
            ):
                return self._ack(msg, R.MAV_RESULT_DENIED)
            self.servo = max(-1.0, min(1.0, (p[1] - 1500.0) / 500.0))
            return self._ack(msg, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_INJECT_FAILURE:
            if self.params.get_int("SYS_FAILURE_EN") != 1 or not self.armed:
                return self._ack(msg, R.MAV_RESULT_DENIED)
            if (
                int(p[0]) != R.FAILURE_UNIT_SYSTEM_MOTOR
                or int(p[1]) not in (R.FAILURE_TYPE_OK, R.FAILURE_TYPE_OFF)
                or not 0 <= int(p[2]) <= 4
            ):
                return self._ack(msg, R.MAV_RESULT_UNSUPPORTED)
            to_sim.append(
                mavlink.MAVLink_command_long_message(
                    self.sysid, SIM_COMPID, cmd, 0, *[float(v) for v in p]
                )
            )
            self._event(
                R.MAV_SEVERITY_WARNING, f"failure injected: motor {int(p[2])} type {int(p[1])}"
            )
            return self._ack(msg, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._ack(msg, R.MAV_RESULT_UNSUPPORTED)
        return self._ack(msg, R.MAV_RESULT_UNSUPPORTED)

    def _arm(self) -> int:
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        est = self.estimator.estimate()
        if not est.valid or est.mocap_age_s > 0.5:
            self._event(mavlink.MAV_SEVERITY_WARNING, "arm refused: no position estimate")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if est.alt_m > 0.1:
            return mavlink.MAV_RESULT_DENIED
        self.armed = True
        self.flying = False
        self.home = (float(est.pos_ned_m[0]), float(est.pos_ned_m[1]))
        self.target = Target(self.home[0], self.home[1], 0.0)
        self.yaw_sp_rad = 0.0
        self._event(mavlink.MAV_SEVERITY_INFO, "armed")
        return mavlink.MAV_RESULT_ACCEPTED

    def _disarm(self, force: bool) -> int:
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if self.flying and not force:
            self._event(mavlink.MAV_SEVERITY_WARNING, "disarm refused: in flight")
            return mavlink.MAV_RESULT_DENIED
        self._do_disarm("command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _do_disarm(self, why: str) -> None:
        self.armed = False
        self.flying = False
        self.ramp = None
        self.controllers = {}
        self._event(mavlink.MAV_SEVERITY_INFO, f"disarmed ({why})")

    def _set_mode(self, mode: int, why: str, keep_target: bool = False) -> int:
        """Change mode; LOITER/GUIDED/LAND hold here unless ``keep_target`` (a mission's end)."""
        if mode not in MODE_NAMES:
            return mavlink.MAV_RESULT_DENIED
        if mode == self.mode:
            return mavlink.MAV_RESULT_ACCEPTED
        est = self.estimator.estimate()
        if mode == MODES["AUTO"]:
            if not self.missions.items:
                self._event(mavlink.MAV_SEVERITY_WARNING, "AUTO refused: no mission")
                return mavlink.MAV_RESULT_DENIED
            if not self.armed:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._mission_seq = 0
            self._mission_hold_until = None
            self._mission_item_started = False
            self._mission_item_t0 = self._vehicle_s
        elif mode == MODES["STABILIZE"]:
            if self.flying:
                return mavlink.MAV_RESULT_DENIED  # no pilot sticks: STABILIZE only on the ground
        elif mode in (MODES["LOITER"], MODES["GUIDED"]):
            if self.flying and not keep_target:
                self._hold_here(est)
            self._sp_stream_started = False
            self._pending_sp = None
        elif mode == MODES["LAND"]:
            if self.flying:
                self._hold_here(est)
                self.ramp = (0.0, self.params["LAND_RATE_MS"])
        elif mode == MODES["RTL"]:
            if self.flying:
                self.target = Target(self.home[0], self.home[1], self.ref_alt_m)
        self.mode = mode
        self._event(mavlink.MAV_SEVERITY_INFO, f"mode {MODE_NAMES[mode]} ({why})")
        return mavlink.MAV_RESULT_ACCEPTED

    def _hold_here(self, est: Estimate) -> None:
        self.target = Target(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]), self.ref_alt_m)
        self.ramp = None

    def _takeoff(self, alt_m: float) -> int:
        if not math.isfinite(alt_m) or not 0.1 <= alt_m <= self.params["FENCE_ALT_M"]:
            return mavlink.MAV_RESULT_DENIED
        if not self.armed:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if self.flying:
            if self.ramp is not None and abs(self.ramp[0] - alt_m) < 1e-6:
                return mavlink.MAV_RESULT_ACCEPTED  # a retry of the same take-off
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode not in (MODES["GUIDED"], MODES["AUTO"]):
            self.mode = MODES["GUIDED"]
            self._event(mavlink.MAV_SEVERITY_INFO, "mode GUIDED (takeoff)")
        self._start_flight()
        self.ramp = (alt_m, self.params["TKOFF_RATE_MS"])
        self._event(mavlink.MAV_SEVERITY_INFO, f"takeoff to {alt_m:.2f} m t={self._vehicle_s:.2f}")
        return mavlink.MAV_RESULT_ACCEPTED

    def _start_flight(self) -> None:
        est = self.estimator.estimate()
        self.flying = True
        self.ref_alt_m = max(0.0, est.alt_m)
        self.target = Target(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]), self.ref_alt_m)
        self._build_controllers(est, fresh=True)
        self._next_mpc_s = self._vehicle_s

    def _gripper(self, grab: bool) -> None:
        self.servo = SERVO_HOLD if grab else SERVO_RELEASE
        if not grab and self.payload_attached:
            self.payload_attached = False
            self._event(
                mavlink.MAV_SEVERITY_INFO, f"payload release commanded t={self._vehicle_s:.2f}"
            )
            alt = self.controllers.get("alt")
            if hasattr(alt, "set_payload"):
                for ctrl in self.controllers.values():
                    ctrl.set_payload(False)  # type: ignore[attr-defined]
            elif self.params.get_int("MDL_PLD_UPD"):
                self._rebuild_controllers()

    # ------------------------------------------------------------------ set-points
    def _setpoint(self, msg: Any, now: Now) -> None:
        if self.mode != MODES["GUIDED"] or not self.flying:
            self.counters["refused_setpoints"] += 1
            return
        mask = msg.type_mask
        ignore_pos = mask & 0b111 == 0b111
        ignore_vel = mask & 0b111000 == 0b111000
        ignore_yaw = bool(mask & YAW_IGNORE)
        if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED,):
            self.counters["refused_setpoints"] += 1
            self._event(mavlink.MAV_SEVERITY_WARNING, "setpoint refused: frame")
            return
        vals = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz]
        if (
            (not ignore_pos and not all(math.isfinite(v) for v in vals[:3]))
            or (not ignore_vel and not all(math.isfinite(v) for v in vals[3:]))
            or (not ignore_yaw and not math.isfinite(msg.yaw))
            or (ignore_pos and ignore_vel)
        ):
            self.counters["refused_setpoints"] += 1
            self._event(mavlink.MAV_SEVERITY_WARNING, "setpoint refused: not finite")
            return
        if not ignore_pos:
            fence = self.params["FENCE_XY_M"]
            if (
                abs(msg.x - self.home[0]) > fence
                or abs(msg.y - self.home[1]) > fence
                or not 0.0 <= -msg.z <= self.params["FENCE_ALT_M"]
            ):
                self.counters["refused_setpoints"] += 1
                self._event(mavlink.MAV_SEVERITY_WARNING, "setpoint refused: outside fence")
                return
        yaw = None if ignore_yaw else float(msg.yaw)
        if ignore_pos:
            est = self.estimator.estimate()
            tgt = Target(
                float(est.pos_ned_m[0]),
                float(est.pos_ned_m[1]),
                est.alt_m,
                (msg.vx, msg.vy, msg.vz),
                yaw,
            )
        else:
            vel = (0.0, 0.0, 0.0) if ignore_vel else (msg.vx, msg.vy, msg.vz)
            tgt = Target(msg.x, msg.y, -msg.z, vel, yaw)
        # A stream slower than 2 Hz is refused: a set-point applies once the one before it
        # came within 0.5 s (wall clock).
        prev = self._last_sp_wall
        self._last_sp_wall = now.wall_s
        if prev is None or now.wall_s - prev > 1.0 / MIN_STREAM_HZ:
            self._pending_sp = tgt
            return
        self._sp_stream_started = True
        self._pending_sp = None
        self.target = tgt
        self.ramp = None

    # ------------------------------------------------------------------ failsafes
    def _check_link_failsafes(self, now: Now) -> None:
        p = self.params
        if (
            self._last_frame_wall is not None
            and not self._sim_link_lost
            and now.wall_s - self._last_frame_wall > p["FS_SIM_TMO_S"]
        ):
            self._sim_link_lost = True
            self._event(mavlink.MAV_SEVERITY_CRITICAL, "vehicle link lost")
            # Real time: no sensors, no control: outputs to motor stop. Lockstep: the vehicle's
            # time stands still with its frames (a loaded machine can stall the emulator), so
            # the loss is reported and the flight resumes with the next frame.
            if self.armed and not self.lockstep:
                self._duty = np.full(4, DUTY_DEADBAND)
                self._do_disarm("vehicle link lost")
        if not (self.armed and self.flying):
            return
        if (
            self.mode == MODES["GUIDED"]
            and self._sp_stream_started
            and self._last_sp_wall is not None
            and now.wall_s - self._last_sp_wall > p["FS_SP_TMO_S"]
        ):
            self._sp_stream_started = False
            self._event(mavlink.MAV_SEVERITY_WARNING, "failsafe: setpoint stream lost -> LOITER")
            self._set_mode(MODES["LOITER"], "failsafe")
        if (
            p.get_int("FS_GCS_ENABLE")
            and self._last_gcs_hb_wall is not None
            and now.wall_s - self._last_gcs_hb_wall > p["FS_GCS_TMO_S"]
            and self.mode != MODES["LAND"]
        ):
            self._event(mavlink.MAV_SEVERITY_CRITICAL, "failsafe: ground link lost -> LAND")
            self._set_mode(MODES["LAND"], "failsafe")

    def _check_vehicle_failsafes(self, est: Estimate) -> None:
        p = self.params
        if not (self.armed and self.flying):
            return
        tilt = max(abs(est.euler_rad[0]), abs(est.euler_rad[1]))
        if not self._recovering and tilt > p["FS_TILT_RAD"]:
            self._recovering = True
            self._event(
                mavlink.MAV_SEVERITY_CRITICAL, f"failsafe: tilt {tilt:.2f} rad -> attitude recovery"
            )
        elif self._recovering and tilt < 0.5 * p["ENV_TILT_RAD"]:
            self._recovering = False
            self._event(mavlink.MAV_SEVERITY_INFO, "attitude recovered")
            self._rebuild_controllers()
        if p.get_int("FENCE_ENABLE"):
            fence = p["FENCE_XY_M"]
            n, e = est.pos_ned_m[0] - self.home[0], est.pos_ned_m[1] - self.home[1]
            out = abs(n) > fence or abs(e) > fence or est.alt_m > p["FENCE_ALT_M"]
            if out and not self._fence_breached:
                self._fence_breached = True
                self._event(mavlink.MAV_SEVERITY_CRITICAL, "failsafe: geofence -> LOITER")
                self._set_mode(MODES["LOITER"], "fence")
                clip = lambda v: max(-fence, min(fence, v))  # noqa: E731
                self.target = Target(
                    self.home[0] + clip(n),
                    self.home[1] + clip(e),
                    min(self.ref_alt_m, p["FENCE_ALT_M"]),
                )
            elif not out:
                self._fence_breached = False
        vmin = p["FS_BATT_V"]
        if (
            vmin > 0
            and math.isfinite(self._battery_v)
            and self._battery_v < vmin
            and not self._batt_low
        ):
            self._batt_low = True
            self._event(
                mavlink.MAV_SEVERITY_CRITICAL, f"failsafe: battery {self._battery_v:.2f} V -> LAND"
            )
            self._set_mode(MODES["LAND"], "battery")

    # ------------------------------------------------------------------ missions
    def _run_mission(self, est: Estimate) -> None:
        if self.mode != MODES["AUTO"] or not self.armed:
            return
        items = self.missions.items
        if not 0 <= self._mission_seq < len(items):
            return
        item = items[self._mission_seq]
        R = mavlink
        t = self._vehicle_s
        if not self._mission_item_started:
            self._mission_item_started = True
            self._mission_item_t0 = t
            if item.command == R.MAV_CMD_NAV_TAKEOFF:
                if not self.flying:
                    self._start_flight()
                self.target = Target(self.target.north_m, self.target.east_m, self.ref_alt_m)
                self.ramp = (item.alt_m, self.params["TKOFF_RATE_MS"])
                self._event(
                    R.MAV_SEVERITY_INFO, f"takeoff to {item.alt_m:.2f} m (mission) t={t:.2f}"
                )
            elif item.command == R.MAV_CMD_NAV_WAYPOINT:
                self.target = Target(item.north_m, item.east_m, item.alt_m)
                self.ramp = None
            elif item.command == R.MAV_CMD_NAV_LAND:
                self.target = Target(item.north_m, item.east_m, self.ref_alt_m)
                self.ramp = (0.0, self.params["LAND_RATE_MS"])
            elif item.command == R.MAV_CMD_NAV_DELAY:
                self._mission_hold_until = item.delay_until_s(t)
            elif item.command == R.MAV_CMD_DO_GRIPPER:
                self._gripper(item.param2 == 1.0)
                self._advance_mission()
                return
        if item.command == R.MAV_CMD_NAV_TAKEOFF:
            if self.ramp is None and abs(est.alt_m - item.alt_m) < self.params["WP_RADIUS_M"]:
                self._advance_mission()
            elif self.ramp is not None:
                self._mission_item_t0 = t  # the time-out counts once the climb reference is there
            elif t - self._mission_item_t0 >= self.params["MIS_TKOFF_TMO_S"]:
                alt = max(0.0, est.alt_m)  # resting on the floor reads 0.00, not -0.00
                self._abort_mission(f"takeoff not reached: {alt:.2f} of {item.alt_m:.2f} m")
        elif item.command == R.MAV_CMD_NAV_WAYPOINT:
            if self._mission_hold_until is None:
                d = math.dist(
                    (est.pos_ned_m[0], est.pos_ned_m[1], est.alt_m),
                    (item.north_m, item.east_m, item.alt_m),
                )
                radius = (
                    item.param2 if item.param2 > 0 else self.params["WP_RADIUS_M"]
                )  # p2: acceptance radius
                if d < radius:
                    self._mission_hold_until = t + item.param1
            elif t >= self._mission_hold_until:
                self._advance_mission()
        elif item.command == R.MAV_CMD_NAV_LAND:
            if not self.flying:
                self._advance_mission()
        elif item.command == R.MAV_CMD_NAV_DELAY:
            if self._mission_hold_until is not None and t + 1e-9 >= self._mission_hold_until:
                self._advance_mission()

    def _advance_mission(self) -> None:
        self._mission_reached = self._mission_seq
        self._mission_seq += 1
        self._mission_hold_until = None
        self._mission_item_started = False
        if self._mission_seq >= len(self.missions.items):
            self._event(mavlink.MAV_SEVERITY_INFO, "mission complete")
            if self.flying:  # hold the last item's position (the target in effect), not "here"
                self._set_mode(MODES["LOITER"], "mission complete", keep_target=True)

    def _abort_mission(self, why: str) -> None:
        """End the mission short of its last item: say why, hold the target in effect."""
        self._event(mavlink.MAV_SEVERITY_WARNING, f"{why}, aborted")  # STATUSTEXT: 50 chars
        self._mission_seq = len(self.missions.items)
        self._mission_hold_until = None
        self._mission_item_started = False
        self.ramp = None
        self._set_mode(MODES["LOITER"], "mission aborted", keep_target=True)

    # ------------------------------------------------------------------ control
    def _model_mass(self) -> float:
        """The mass the outer loops are designed for (kg)."""
        m = self.params["MDL_MASS_KG"]
        if self.params.enum("CTRL_TYPE") == "gs-pid":
            # Scheduled on the payload state the autopilot knows (it commands the gripper).
            return m + (self.params["MDL_PAYLOAD_KG"] if self.payload_attached else 0.0)
        if self.payload_attached or not self.params.get_int("MDL_PLD_UPD"):
            m += self.params["MDL_PAYLOAD_KG"]
        return m

    def _lift_base_mass(self) -> float:
        """The mass that Lift = 4T - m g is referenced to (kg): the hover thrust feed-forward."""
        if self.params.enum("CTRL_TYPE") == "gs-pid":
            return self.params[
                "MDL_MASS_KG"
            ]  # the loaded schedule entry carries the payload as trim
        return self._model_mass()

    def _build_controllers(self, est: Estimate, fresh: bool) -> None:
        mass = self._model_mass()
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
                _carry_observer(old, ctrl)
            if self._effectiveness < 1.0:
                ctrl.set_effectiveness(self._effectiveness, bool(self.params.get_int("FTC_RELAX")))
            if hasattr(ctrl, "predict_horizon"):
                ctrl.predict_horizon = False  # computed on demand, only when HZN_* is sent
            self.controllers[axis] = ctrl
        self._bound_sp = {}

    def _rebuild_controllers(self) -> None:
        if self.flying:
            self._build_controllers(self.estimator.estimate(), fresh=False)

    def _apply_param_changes(self, est: Estimate) -> None:
        if self.params.version == self._params_version:
            return
        self._params_version = self.params.version
        eff = self.params["FTC_EFF"]
        if eff != self._effectiveness:
            self._effectiveness = eff
            self._event(mavlink.MAV_SEVERITY_WARNING, f"fault notice: effectiveness {eff:.2f}")
        outer = self._outer_params()
        if outer == self._outer_values:
            return  # e.g. telemetry rate or a failsafe timeout: the outer loops stay as they are
        self._outer_values = outer
        if self.flying:
            self._build_controllers(est, fresh=False)

    def _outer_params(self) -> tuple[float, ...]:
        """The values the outer loops are built from (a change rebuilds them live)."""
        return tuple(v for n, v in self.params.items() if n.startswith(OUTER_PREFIXES))

    def _references(self, t_s: float) -> dict[str, AxisReference]:
        ctrl = self.controllers["alt"]
        ts = ctrl.ts_s
        n_h = 80
        tgt = self.target
        key = (tgt.north_m, tgt.east_m, tgt.vel_ned_m_s, self.ref_alt_m, self.ramp, ts)
        if key == self._refs_key:
            return self._refs  # same set-points as the last outer step (a hover): reuse them
        alt_traj: FloatArray | None = None
        if self.ramp is not None:
            goal, rate = self.ramp
            step = rate * ts * (1 if goal > self.ref_alt_m else -1)
            k = np.arange(1, n_h + 1)
            traj = self.ref_alt_m + step * k
            alt_traj = (np.minimum(traj, goal) if step > 0 else np.maximum(traj, goal)).astype(
                np.float64, copy=False
            )
        self._refs_key = key
        self._refs = {
            "north": AxisReference(tgt.north_m, None, tgt.vel_ned_m_s[0]),
            "east": AxisReference(tgt.east_m, None, tgt.vel_ned_m_s[1]),
            "alt": AxisReference(self.ref_alt_m, alt_traj, -tgt.vel_ned_m_s[2]),
        }
        return self._refs

    def _advance_reference(self, ts: float) -> None:
        if self.ramp is not None:
            goal, rate = self.ramp
            if goal > self.ref_alt_m:
                self.ref_alt_m = min(goal, self.ref_alt_m + rate * ts)
            else:
                self.ref_alt_m = max(goal, self.ref_alt_m - rate * ts)
            if self.ref_alt_m == goal and goal > 0.0:  # a landing ramp stays until touch-down
                self.ramp = None
            self.target = dataclasses.replace(self.target, alt_m=self.ref_alt_m)
        else:
            self.ref_alt_m = self.target.alt_m
            if any(self.target.vel_ned_m_s):
                vn, ve, vd = self.target.vel_ned_m_s
                tg = self.target
                self.target = dataclasses.replace(
                    tg,
                    north_m=tg.north_m + vn * ts,
                    east_m=tg.east_m + ve * ts,
                    alt_m=tg.alt_m - vd * ts,
                )
                self.ref_alt_m = self.target.alt_m

    def _control(self, t_s: float, est: Estimate) -> np.ndarray:
        if self.target.yaw_rad is not None:  # a target with a yaw: it becomes the set-point
            self.yaw_sp_rad = _wrap_pi(self.target.yaw_rad)
        if not self.armed:
            return np.full(4, DUTY_DEADBAND)
        if not self.flying:
            return np.full(4, DUTY_IDLE)
        # Landing complete: near the floor with the reference at the floor.
        if (
            self.ramp is not None
            and self.ramp[0] == 0.0
            and self.ref_alt_m <= 0.0
            and est.alt_m < 0.05
        ):
            self.flying = False
            self.ramp = None
            self._event(mavlink.MAV_SEVERITY_INFO, "landed")
            self._do_disarm("landed")
            if self.mode == MODES["AUTO"]:
                self._advance_mission()
            return np.full(4, DUTY_DEADBAND)
        if t_s + 1e-9 >= self._next_mpc_s:
            ts = self.controllers["alt"].ts_s
            self._next_mpc_s += ts
            if self._next_mpc_s < t_s:  # fell behind (e.g. a rate change): no catch-up burst
                self._next_mpc_s = t_s + ts
            self._advance_reference(ts)
            refs = self._references(t_s)
            y = {
                "north": float(est.pos_ned_m[0]),
                "east": float(est.pos_ned_m[1]),
                "alt": est.alt_m,
            }
            qp_s, qp_it = 0.0, 0
            self._output_bounds(refs)
            self._outer_ran = True
            self._outer_steps += 1
            fell_back = False
            for axis in AXES:
                ctrl = self.controllers[axis]
                cmd = ctrl.update(t_s, y[axis], refs[axis])
                self.u[axis] = cmd.u
                m = self._u_mean.get(axis, cmd.u)
                self._u_mean[axis] = m + 0.1 * (cmd.u - m)  # ~0.5 s mean at 20 Hz
                self.last_cmd[axis] = cmd
                self._horizon_fn[axis] = getattr(ctrl, "predicted_horizon", None)
                if cmd.solution is not None:
                    qp_s += cmd.solution.solve_time_s
                    qp_it += cmd.solution.iterations
                    fell_back |= cmd.solution.status == "infeasible"  # hard bounds made soft
            self._soft_steps += fell_back
            self._qp_us, self._qp_it = qp_s * 1e6, qp_it
        return self._inner(est)

    def _output_bounds(self, refs: dict[str, AxisReference]) -> None:
        """Output constraints (Eq. 2.35) as a band around the set-point, re-applied when it moves.

        Not during take-off and landing ramps: the band is for holding a set-point.
        """
        for axis in AXES:
            ctrl = self.controllers[axis]
            if not hasattr(ctrl, "set_limits"):
                continue
            want = None if self.ramp is not None else refs[axis].setpoint
            if self._bound_sp.get(axis, "unset") == want:
                continue
            self._bound_sp[axis] = want
            ctrl.set_limits(output_limits(self.params, axis, want))

    def _inner(self, est: Estimate) -> np.ndarray:
        mass = self._lift_base_mass()
        env = self.params["ENV_TILT_RAD"]
        if self._recovering:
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
        # No 1/effectiveness here: the outer controllers carry a fault notice in their model
        # gain (set_effectiveness in _build_controllers), so their Lift already makes up for it.
        thrust_n = (mass * G_M_S2 + self.u["alt"]) / tilt_comp
        # The yaw command is the NED yaw set-point; the attitude loop wraps its error to
        # [-pi, pi), so the vehicle turns the short way.
        mc = self.attitude.update(
            est.euler_rad, est.rates_rad_s, (roll_c, pitch_c, self.yaw_sp_rad), thrust_n
        )
        d = mc.duty.tolist() if isinstance(mc.duty, np.ndarray) else [float(x) for x in mc.duty]
        # duty saturation: the allocation cut the request, or a motor sits at a duty bound
        self._ctl_ticks += 1
        if mc.saturated or min(d) <= DUTY_DEADBAND + 1e-9 or max(d) >= DUTY_MAX - 1e-9:
            self._sat_ticks += 1
        lo, hi = DUTY_DEADBAND, DUTY_MAX
        return np.array([lo if x < lo else hi if x > hi else x for x in d])

    # ------------------------------------------------------------------ telemetry
    def _heartbeat(self) -> Any:
        base = CUSTOM | (ARMED_FLAG if self.armed else 0)
        if self._sim_link_lost or self._recovering:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, self.mode, status, 3
        )

    def _sys_status(self) -> Any:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        )
        healthy = 0 if self._sim_link_lost else sensors
        if self._battery is not None:  # the same numbers as BATTERY_STATUS
            sensors |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            if not self._batt_low and not self._sim_link_lost:
                healthy |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        volt = (
            min(UINT16_MAX - 1, max(0, int(self._battery_v * 1000)))
            if math.isfinite(self._battery_v)
            else UINT16_MAX
        )
        _, current_ca, _, remaining = self._battery_fields()
        return mavlink.MAVLink_sys_status_message(
            sensors,
            sensors,
            healthy,
            int(min(1000, self._tick_us / 10)),
            volt,
            current_ca,
            remaining,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _control_telemetry(self, t: float, out: list[Any]) -> None:
        """SERVO_OUTPUT_RAW and TICK_US at TELEM_CTL_HZ (the scenarios: every tick)."""
        if t + 1e-9 < self._next_ctl_telem_s:
            return
        period_s = 1.0 / self.params["TELEM_CTL_HZ"]
        if self._outer_ran and period_s >= 2.0 * self.dt_s - 1e-9:
            return  # as the rest of the telemetry: not on a tick that ran the outer loops
        self._next_ctl_telem_s = max(self._next_ctl_telem_s + period_s, t)
        pwm = [int(round(d * US_PER_DUTY)) for d in _floats(self._duty)]
        pwm += [int(round(1500 + 500 * self.servo))] + [0] * 3
        out.append(
            mavlink.MAVLink_servo_output_raw_message(int(t * 1e6) & 0xFFFFFFFF, 0, *pwm, *([0] * 8))
        )
        out.append(
            mavlink.MAVLink_named_value_float_message(
                int(round(t * 1000)), b"TICK_US", float(self._tick_us)
            )
        )
        self._tick_us = 0.0  # TICK_US is the slowest tick of each of its periods

    def _battery_fields(self) -> tuple[list[int], int, int, int]:
        """(voltages[10] mV, current cA, consumed mAh, remaining %) as BATTERY_STATUS has them,
        the MAVLink "unknown" value (UINT16_MAX, -1) where the battery monitor gave none."""
        b = self._battery
        if b is None or not math.isfinite(b.voltage_v):
            return [UINT16_MAX] * 10, -1, -1, -1
        if b.cells_mv:
            volts = [min(UINT16_MAX - 1, max(1, int(v))) for v in b.cells_mv[:10]]
        else:  # total only: cell 0, spilling (UINT16_MAX - 1) at a time into the next cells
            mv = max(0, int(round(b.voltage_v * 1000.0)))
            volts = []
            while mv > UINT16_MAX - 1 and len(volts) < 9:
                volts.append(UINT16_MAX - 1)
                mv -= UINT16_MAX - 1
            volts.append(min(mv, UINT16_MAX - 1))
        volts += [UINT16_MAX] * (10 - len(volts))
        current = -1
        if b.current_a is not None and math.isfinite(b.current_a):
            current = min(32767, max(0, int(round(b.current_a * 100.0))))
        consumed = -1
        if b.consumed_mah is not None and math.isfinite(b.consumed_mah):
            consumed = min(2**31 - 1, max(0, int(round(b.consumed_mah))))
        remaining = -1 if b.remaining_pct is None else min(100, max(0, int(b.remaining_pct)))
        return volts, current, consumed, remaining

    def _battery_status(self) -> Any:
        volts, current, consumed, remaining = self._battery_fields()
        if self._battery is None:
            state = mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        elif self._batt_low:  # below FS_BATT_V: the failsafe is landing
            state = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        else:
            state = mavlink.MAV_BATTERY_CHARGE_STATE_OK
        return mavlink.MAVLink_battery_status_message(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            INT16_MAX,  # temperature not measured
            volts,
            current,
            consumed,
            -1,  # energy consumed: not estimated
            remaining,
            0,  # time remaining: not estimated
            state,
            [0, 0, 0, 0],  # no cells 11-14
            0,
            0,
        )

    def _telemetry(self, now: Now, est: Estimate, out: list[Any]) -> None:
        t = now.vehicle_s
        self._control_telemetry(t, out)
        if t + 1e-9 < self._next_telem_s:
            return
        period_s = 1.0 / self.params["TELEM_RATE_HZ"]
        if self._outer_ran and period_s >= 2.0 * self.dt_s - 1e-9:
            # Due on a tick that ran the outer loops: sent on the next tick instead (same
            # messages, same rate), which keeps the slowest tick short.
            return
        self._next_telem_s = max(self._next_telem_s + period_s, t)
        ms = int(round(t * 1000))
        p, v, e, w = (
            _floats(est.pos_ned_m),
            _floats(est.vel_ned_m_s),
            _floats(est.euler_rad),
            _floats(est.rates_rad_s),
        )
        out.append(mavlink.MAVLink_local_position_ned_message(ms, *p, *v))
        out.append(mavlink.MAVLink_attitude_message(ms, *e, *w))
        q = quat_from_euler(*e)
        out.append(mavlink.MAVLink_attitude_quaternion_message(ms, *map(float, q), *w, [0.0] * 4))
        tg = self.target
        out.append(
            mavlink.MAVLink_position_target_local_ned_message(
                ms,
                mavlink.MAV_FRAME_LOCAL_NED,
                TARGET_MASK_POS_VEL_YAW,
                tg.north_m,
                tg.east_m,
                -self.ref_alt_m,
                *tg.vel_ned_m_s,
                0.0,
                0.0,
                0.0,
                self.yaw_sp_rad,
                0.0,
            )
        )
        for name, value in (
            ("QP_US", self._qp_us),
            ("QP_IT", float(self._qp_it)),
            ("LATE_US", self._late_us_max),
            ("CTL_N", float(self._ctl_ticks)),
            ("SAT_N", float(self._sat_ticks)),
            ("OUT_N", float(self._outer_steps)),
            ("SOFT_N", float(self._soft_steps)),
        ):
            out.append(mavlink.MAVLink_named_value_float_message(ms, name.encode(), float(value)))
        self._late_us_max = 0.0
        if self.flying:
            for i, axis in enumerate(AXES):
                cmd = self.last_cmd.get(axis)
                if cmd is None:
                    continue
                out.append(
                    mavlink.MAVLink_named_value_float_message(
                        ms, f"U_{axis[:3].upper()}".encode(), cmd.u
                    )
                )
                if t + 1e-9 < self._next_slow_s:
                    continue
                pred = cmd.predicted
                if pred is None:  # the MPCs compute their horizon on demand (predict_horizon off)
                    fn = self._horizon_fn.get(axis)
                    pred = fn() if fn is not None else None
                if pred is not None:
                    data = [float(self.controllers[axis].ts_s)]
                    data += np.asarray(pred[:57], dtype=float).tolist()
                    data += [0.0] * (58 - len(data))
                    out.append(
                        mavlink.MAVLink_debug_float_array_message(
                            int(t * 1e6), f"HZN_{'NEA'[i]}".encode(), i, data
                        )
                    )
        if t + 1e-9 >= self._next_batt_s:
            self._next_batt_s = t + BATTERY_PERIOD_S
            out.append(self._battery_status())
        if t + 1e-9 >= self._next_slow_s:
            self._next_slow_s = t + 0.2
            if self.missions.items and self.mode == MODES["AUTO"]:
                out.append(
                    mavlink.MAVLink_mission_current_message(
                        max(0, self._mission_seq), len(self.missions.items), 0, 0
                    )
                )
        reached = self._mission_reached
        if reached >= 0 and reached != self._mission_reached_sent:
            self._mission_reached_sent = reached
            out.append(mavlink.MAVLink_mission_item_reached_message(reached))


def _wrap_pi(angle_rad: float) -> float:
    """An angle in [-pi, pi) (rad)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _floats(a: Any) -> list[float]:
    """A small vector as plain floats (one call, not one float() per element)."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(x) for x in a]


def _carry_observer(old: Any, new: Any) -> None:
    """Keep the observer's estimate across a live rebuild of the same kind of controller.

    A rebuild from rest (dx_m = 0) dropped the estimated increments and bumped the vehicle
    (1-5 cm in altitude) on every parameter change, even a solver switch.
    """
    x_old, x_new = getattr(old, "x_hat", None), getattr(new, "x_hat", None)
    if (
        type(old) is type(new)
        and x_old is not None
        and x_new is not None
        and np.shape(x_old) == np.shape(x_new)
    ):
        new.x_hat = np.array(x_old, dtype=float)


__all__ = ["Autopilot", "Battery", "Now", "TickInputs", "TickOutputs", "GCS_COMPID"]
