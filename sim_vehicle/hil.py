"""The HIL shell around :class:`Simulator`: MAVLink over UDP, lockstep or real time.

This module is the only I/O of ``sim_vehicle``. Per frame it sends, in this order and in one
datagram: HIL_STATE_QUATERNION, LOCAL_POSITION_NED, ATTITUDE (truth, at ``truth_hz``: every
``rate_hz / truth_hz``-th frame, default 50 Hz), ATT_POS_MOCAP (unless dropped),
BATTERY_STATUS and NAMED_VALUE_FLOAT ``SIM_MASS`` (every 10th frame), STATUSTEXT for events,
then HIL_SENSOR last (it marks "frame complete"; its ``time_usec`` is the frame's time).

HIL_ACTUATOR_CONTROLS is obeyed only from the link's current peer (the address that sent the
first valid frame; another takes over only after the peer was silent ``PEER_STALE_S``) and only
from the autopilot's ids (sysid 1, compid 1); any other is counted and dropped.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

from qball_common.constants import DUTY_MAX
from qball_common.geo import GeoOrigin, geodetic_from_ned
from qball_common.ids import AUTOPILOT_COMPID, HIL_MODE_ARMED, SIM_COMPID, VEHICLE_SYSID, param_id
from qball_common.link import UdpLink, mavlink
from qball_common.mavraw import FastEncoder, field_index, mcrf4xx, one_payload
from qball_common.statustext import statustext_chunks
from sim_vehicle.params import VehicleParams
from sim_vehicle.sim_params import PARAM_INDEX, PARAMS, ParamError, set_param
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand, SensorFrame

FAILURE_UNIT_SYSTEM_MOTOR = 101
FAILURE_TYPE_OK = 0
FAILURE_TYPE_OFF = 1


@dataclasses.dataclass(frozen=True, slots=True)
class HilConfig:
    """Process options (see ``sim-vehicle --help``)."""

    link: str = "udpin:127.0.0.1:14560"
    lockstep: bool = True
    rate_hz: float = 100.0
    seed: int = 0
    payload_kg: float | None = None
    params_path: str | None = None
    speed: float | None = None  # None: lockstep as fast as possible, real time x1
    retransmit_s: float = 0.5
    esc_timeout_s: float = 0.2
    heartbeat_s: float = 1.0
    truth_hz: float = 50.0  # truth messages (HIL_STATE_QUATERNION, LOCAL_POSITION_NED, ATTITUDE)
    hold: bool = False  # lockstep: start with time held at 0 until SIM_HOLD is set to 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"rate_hz: {self.rate_hz!r} outside 1..1000")
        if not (math.isfinite(self.truth_hz) and 0.0 < self.truth_hz <= self.rate_hz):
            raise ValueError(f"truth_hz: {self.truth_hz!r} outside (0, rate_hz={self.rate_hz:g}]")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed: {self.speed!r} must be > 0")
        if self.payload_kg is not None and not (math.isfinite(self.payload_kg)
                                                and 0 <= self.payload_kg <= 1.0):
            raise ValueError(f"payload_kg: {self.payload_kg!r} outside 0..1")


@dataclasses.dataclass(slots=True)
class HilStats:
    """Counters of the process (dropped input is counted here and in the link's stats)."""

    frames_sent: int = 0
    retransmits: int = 0
    steps: int = 0
    actuators_ok: int = 0
    actuators_stale: int = 0
    actuators_bad: int = 0  # NaN/inf controls: ignored
    controls_clamped: int = 0
    params_refused: int = 0
    commands: int = 0
    esc_timeouts: int = 0
    bad_messages: int = 0  # messages whose fields broke a handler: dropped
    actuators_foreign: int = 0  # HIL_ACTUATOR_CONTROLS not from sysid 1 compid 1: dropped
    actuators_not_peer: int = 0  # HIL_ACTUATOR_CONTROLS from another address: dropped


def sanitize_controls(controls: Any, mode: int) -> tuple[ActuatorCommand | None, int]:
    """HIL_ACTUATOR_CONTROLS fields -> command, and the number of clamped channels.

    ``controls[0..3]`` = duty / 0.1 clamped to [0, 1]; ``controls[4]`` servo clamped to
    [-1, 1]; a non-finite value in channels 0..4 rejects the message (None).
    """
    try:
        c0, c1, c2, c3, c4 = (float(controls[0]), float(controls[1]), float(controls[2]),
                              float(controls[3]), float(controls[4]))
    except (TypeError, ValueError, IndexError):
        return None, 0
    isfinite = math.isfinite
    if not (isfinite(c0) and isfinite(c1) and isfinite(c2) and isfinite(c3) and isfinite(c4)):
        return None, 0
    d0, d1, d2, d3 = (min(1.0, max(0.0, c0)), min(1.0, max(0.0, c1)), min(1.0, max(0.0, c2)),
                      min(1.0, max(0.0, c3)))
    servo = min(1.0, max(-1.0, c4))
    clamped = (d0 != c0) + (d1 != c1) + (d2 != c2) + (d3 != c3) + (servo != c4)
    # every value is a finite float here: the command's own checks would find nothing
    cmd = ActuatorCommand.unchecked((d0 * DUTY_MAX, d1 * DUTY_MAX, d2 * DUTY_MAX, d3 * DUTY_MAX),
                                    servo, bool(int(mode) & HIL_MODE_ARMED))
    return cmd, clamped


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(v))))


def frame_messages(sim: Simulator, frame: SensorFrame, truth: bool = True) -> list[Any]:
    """The MAVLink messages of one frame, in the contract's order, HIL_SENSOR last.

    STATUSTEXTs for events are not included (the server adds them before HIL_SENSOR).
    """
    return [cls(*args) for cls, args in frame_fields(sim, frame, truth)]


def truth_every(rate_hz: float, truth_hz: float) -> int:
    """Truth goes with every n-th frame: ``n = max(1, round(rate_hz / truth_hz))``."""
    return max(1, round(rate_hz / truth_hz))


def frame_fields(sim: Simulator, frame: SensorFrame,
                 truth: bool = True) -> list[tuple[Any, tuple[Any, ...]]]:
    """(pymavlink message class, constructor arguments) of each message of one frame.

    ``truth`` False leaves out HIL_STATE_QUATERNION, LOCAL_POSITION_NED and ATTITUDE.
    """
    p = sim.params
    tr = frame.truth
    t_us = frame.time_usec
    t_ms = t_us // 1000
    n, e, d = tr.pos_ned_m
    vn, ve, vd = tr.vel_ned_m_s
    roll, pitch, yaw = tr.euler_rad
    # the same local tangent plane as the autopilot's global frame (qball_common.geo)
    lat, lon, _ = geodetic_from_ned(GeoOrigin(p.origin_lat_deg, p.origin_lon_deg,
                                              p.origin_alt_m), n, e, d)
    ax, ay, az = tr.accel_ned_m_s2
    mg = 1000.0 / p.g_m_s2
    out: list[tuple[Any, tuple[Any, ...]]] = [
        (mavlink.MAVLink_hil_state_quaternion_message, (
            t_us, list(tr.quat), *tr.rates_frd_rad_s, round(lat * 1e7), round(lon * 1e7),
            round((p.origin_alt_m - d) * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
            0, 0, _i16(ax * mg), _i16(ay * mg), _i16(az * mg))),
        (mavlink.MAVLink_local_position_ned_message, (t_ms, n, e, d, vn, ve, vd)),
        (mavlink.MAVLink_attitude_message, (t_ms, roll, pitch, yaw, *tr.rates_frd_rad_s)),
    ] if truth else []
    mc = frame.mocap
    if mc is not None:
        out.append((mavlink.MAVLink_att_pos_mocap_message, (
            round(mc.capture_t_s * 1e6), list(mc.quat), *mc.pos_ned_m, _NO_COVARIANCE)))
    if sim.frame % 10 == 0:
        b = frame.battery
        cell_mv = min(65534, round(b.voltage_v / b.cells * 1000))
        volts = [cell_mv] * b.cells + [65535] * (10 - b.cells)
        out.append((mavlink.MAVLink_battery_status_message, (
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            _i16(b.current_a * 100), round(b.consumed_mah), -1, round(b.soc * 100),
            0, mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)))
        out.append((mavlink.MAVLink_named_value_float_message, (t_ms, b"SIM_MASS", tr.mass_kg)))
    imu, baro = frame.imu, frame.baro
    out.append((mavlink.MAVLink_hil_sensor_message, (
        t_us, *imu.accel_frd_m_s2, *imu.gyro_frd_rad_s, *imu.mag_frd_gauss,
        baro.pressure_hpa, 0.0, baro.pressure_alt_m, baro.temperature_c, 0x1FFF, 0)))
    return out


_NO_COVARIANCE = [math.nan] + [0.0] * 20

__all__ = ["FastEncoder", "HilServer", "fast_actuator", "frame_fields", "frame_messages",
           "mcrf4xx", "sanitize_controls"]


_ACT_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_ACT_T, _ACT_C, _ACT_MODE = field_index(mavlink.MAVLink_hil_actuator_controls_message,
                                        ["time_usec", "controls", "mode"])


@dataclasses.dataclass(frozen=True, slots=True)
class ActuatorFrame:
    """The fields of HIL_ACTUATOR_CONTROLS the emulator uses (fast path of the reader)."""

    time_usec: int
    controls: tuple[float, ...]
    mode: int


def fast_actuator(data: bytes) -> ActuatorFrame | None:
    """Decode a datagram that is exactly one unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS with a
    good CRC; None for anything else (the caller falls back to the full pymavlink parser)."""
    fields = one_payload(data, _ACT_ID)
    if fields is None:
        return None
    return ActuatorFrame(fields[_ACT_T], fields[_ACT_C:_ACT_C + 16], fields[_ACT_MODE])


class HilServer:
    """The ``sim-vehicle`` process body. Open the link, then :meth:`run` until ``stop()``.

    Parameters
    ----------
    config : HilConfig
    clock : callable, optional
        Wall clock in s (``time.monotonic``); link liveness runs on it.
    """

    def __init__(self, config: HilConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        params = VehicleParams.load(config.params_path)
        changes: dict[str, Any] = {"frame_dt_s": 1.0 / config.rate_hz}
        if config.payload_kg is not None:
            changes["payload_kg"] = config.payload_kg
        params = params.replace(**changes)
        self.sim = Simulator(params, seed=config.seed)
        self.link = UdpLink(config.link, VEHICLE_SYSID, SIM_COMPID)
        self.stats = HilStats()
        self.clock = clock
        self._cmd = ActuatorCommand()
        self._started = False
        self._last_send = 0.0
        self._last_heartbeat = -math.inf
        self._last_bad_report = -math.inf
        self._reported_bad = 0
        self._last_actuator_wall: float | None = None
        self._esc_timed_out = False
        self._pending_text: list[tuple[int, str]] = []
        self._text_id = 0  # the last id of a chunked STATUSTEXT (1..65535)
        self._frame_buf = b""
        self._enc = FastEncoder(self.link.mav)
        self._truth_every = truth_every(config.rate_hz, config.truth_hz)

    # -- sending --------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        self.link.send(msg)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (sent with the next frame, or now if idle)."""
        self._pending_text.append((severity, text))

    def _event_texts(self) -> None:
        for ev in self.sim.pop_events():
            sev = (mavlink.MAV_SEVERITY_INFO if ev.kind in ("payload released", "param")
                   else mavlink.MAV_SEVERITY_WARNING)
            self.statustext(f"SIM: {ev.text}", sev)

    def _texts_bytes(self) -> bytes:
        enc = self._enc.encode_msg
        msgs = []
        for sev, t in self._pending_text:
            data = t.encode()
            if len(data) > 50:  # chunked (id, chunk_seq), not cut: the reason is the end
                self._text_id = self._text_id % 65535 + 1
            msgs.extend(statustext_chunks(sev, data, self._text_id))
        out = b"".join(enc(m) for m in msgs)
        self._pending_text.clear()
        return out

    def send_frame(self, retransmit: bool = False) -> None:
        """Send the current frame (one datagram); a retransmit re-sends the same bytes."""
        if retransmit and self._frame_buf:
            self.link.send_bytes(self._frame_buf)
            self.stats.retransmits += 1
        else:
            self._event_texts()
            truth = self.sim.frame % self._truth_every == 0
            fields = frame_fields(self.sim, self.sim.sensors(), truth)
            enc = self._enc.encode
            parts = [enc(cls, args) for cls, args in fields[:-1]]
            if self._pending_text:  # STATUSTEXTs go before HIL_SENSOR ("frame complete")
                parts.append(self._texts_bytes())
            parts.append(enc(*fields[-1]))  # packed last: its sequence number is the frame's last
            self._frame_buf = b"".join(parts)
            self.link.send_bytes(self._frame_buf)
            self.stats.frames_sent += 1
        self._last_send = self.clock()

    def _flush_texts(self) -> None:
        self._event_texts()
        if self._pending_text and self.link.peer is not None:
            self.link.send_bytes(self._texts_bytes())

    # -- receiving ------------------------------------------------------------------------
    def _addressed(self, msg: Any) -> bool:
        return (getattr(msg, "target_system", 0) in (0, VEHICLE_SYSID)
                and getattr(msg, "target_component", 0) in (0, SIM_COMPID))

    def _param_value(self, index: int) -> Any:
        spec = PARAMS[index]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode(), float(spec.get(self.sim)), mavlink.MAV_PARAM_TYPE_REAL32,
            len(PARAMS), index)

    def handle(self, msg: Any) -> None:
        """Dispatch one received message; one whose fields break a handler is counted, dropped."""
        try:
            self._handle(msg)
        except (ValueError, OverflowError, TypeError, KeyError, IndexError) as exc:
            self.stats.bad_messages += 1  # e.g. int(inf) in a command parameter (bench/fuzz.py)
            self.statustext(f"SIM: bad {msg.get_type()[:20]}: {type(exc).__name__}",
                            mavlink.MAV_SEVERITY_WARNING)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" and self._addressed(msg):
            for i in range(len(PARAMS)):
                self._send(self._param_value(i))
        elif kind == "PARAM_REQUEST_READ" and self._addressed(msg):
            idx = msg.param_index
            if idx < 0:
                idx = PARAM_INDEX.get(param_id(msg.param_id), -1)
            if 0 <= idx < len(PARAMS):
                self._send(self._param_value(idx))
        elif kind == "PARAM_SET" and self._addressed(msg):
            name = param_id(msg.param_id)
            if name not in PARAM_INDEX:
                self.stats.params_refused += 1
                self.statustext(f"SIM: unknown param {name[:30]}", mavlink.MAV_SEVERITY_WARNING)
                self._flush_texts()
                return
            try:
                set_param(self.sim, name, float(msg.param_value))
            except ParamError as exc:
                self.stats.params_refused += 1
                self.statustext(f"SIM: refused {exc}", mavlink.MAV_SEVERITY_WARNING)
            self._send(self._param_value(PARAM_INDEX[name]))
            self._flush_texts()
        elif kind == "COMMAND_LONG":
            self._command(msg)

    def _command(self, msg: Any) -> None:
        if msg.target_system not in (0, VEHICLE_SYSID):
            return
        inject = msg.command == mavlink.MAV_CMD_INJECT_FAILURE
        # Commands for other components reach us only when the router forwards a failure.
        if msg.target_component != SIM_COMPID and not inject:
            return
        self.stats.commands += 1
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if inject and int(msg.param1) == FAILURE_UNIT_SYSTEM_MOTOR and int(msg.param2) in (
                FAILURE_TYPE_OK, FAILURE_TYPE_OFF):
            inst = msg.param3
            if math.isfinite(inst) and inst == int(inst) and 0 <= inst <= 4:
                self.sim.set_motor_off(int(inst), int(msg.param2) == FAILURE_TYPE_OFF)
                result = mavlink.MAV_RESULT_ACCEPTED
            else:
                result = mavlink.MAV_RESULT_DENIED
        self._send(mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        self._flush_texts()

    def _report_bad(self, now: float) -> None:
        ls = self.link.stats
        st = self.stats
        bad = (ls.bad_datagrams + ls.bad_frames + st.actuators_bad + st.actuators_foreign
               + st.actuators_not_peer)
        clamped = self.stats.controls_clamped
        total = bad + clamped
        if total > self._reported_bad and now - self._last_bad_report >= 1.0:
            self._reported_bad = total
            self._last_bad_report = now
            self.statustext(f"SIM: dropped {bad} bad input, clamped {clamped} ctl",
                            mavlink.MAV_SEVERITY_WARNING)

    def _heartbeat(self, now: float) -> None:
        if now - self._last_heartbeat >= self.config.heartbeat_s and self.link.peer is not None:
            self._last_heartbeat = now
            self._send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))

    # -- loops ----------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool]) -> None:
        """Serve until ``stop()`` returns True (checked at least every 0.1 s)."""
        if self.config.lockstep:
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)

    def _read(self, max_datagrams: int = 10_000) -> list[Any]:
        """The messages of up to ``max_datagrams`` waiting datagrams; actuator frames take the
        fast decoder.

        HIL_ACTUATOR_CONTROLS counts only from the current peer and from the autopilot's ids
        (sysid 1, compid 1): anything else is counted and dropped, so a stranger sending to
        our port cannot fly (or stop) the vehicle.
        """
        link = self.link
        out: list[Any] = []
        for data in link.recv_datagrams(max_datagrams):
            addr = link.last_rx_addr
            if addr == link.peer:
                act = fast_actuator(data)
                if act is not None:
                    link.stats.messages_in += 1
                    if data[5] == VEHICLE_SYSID and data[6] == AUTOPILOT_COMPID:
                        out.append(act)
                    else:
                        self.stats.actuators_foreign += 1
                    continue
            msgs = link.decode(data)  # may adopt addr as the new peer (stale old peer)
            from_peer = addr == link.peer
            for msg in msgs:
                if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                    if not from_peer:
                        self.stats.actuators_not_peer += 1
                    elif (msg.get_srcSystem(), msg.get_srcComponent()) != (
                            VEHICLE_SYSID, AUTOPILOT_COMPID):
                        self.stats.actuators_foreign += 1
                    else:
                        out.append(ActuatorFrame(msg.time_usec, tuple(msg.controls), msg.mode))
                else:
                    out.append(msg)
        return out

    def _actuator(self, msg: ActuatorFrame) -> ActuatorCommand | None:
        cmd, clamped = sanitize_controls(msg.controls, msg.mode)
        if cmd is None:
            self.stats.actuators_bad += 1
            return None
        self.stats.controls_clamped += clamped
        return cmd

    def _run_lockstep(self, stop: Callable[[], bool]) -> None:
        link, cfg = self.link, self.config
        wall0: float | None = None
        send_due: float | None = None  # --speed pacing of the next frame
        while not stop():
            now = self.clock()
            timeout = 0.1
            if send_due is not None:
                timeout = max(0.0, min(timeout, send_due - now))
            # One datagram per wake-up: in lockstep one is all there is (the actuator reply),
            # and reading on until the socket is empty costs a failed recvfrom (and its
            # exception) every frame; anything queued behind it makes the next wait return
            # at once, in the same order.
            if link.wait(timeout):
                for msg in self._read(1):
                    if isinstance(msg, ActuatorFrame):
                        if not self._started or send_due is not None or self.sim.hold:
                            self.stats.actuators_stale += 1
                        elif msg.time_usec != self.sim.time_usec:
                            self.stats.actuators_stale += 1
                        else:
                            cmd = self._actuator(msg)
                            if cmd is not None:
                                self.stats.actuators_ok += 1
                                self.sim.step(cmd)
                                self.stats.steps += 1
                                end = self.sim.hold_at_s
                                if end is not None and self.sim.t_s + 1e-9 >= end:
                                    self.sim.hold = True  # the flight's end: time stands here
                                if cfg.speed is None:
                                    self.send_frame()
                                else:
                                    assert wall0 is not None
                                    send_due = wall0 + self.sim.t_s / cfg.speed
                    else:
                        held = self.sim.hold
                        self.handle(msg)
                        if held and not self.sim.hold and self._started and send_due is None:
                            # Released (SIM_HOLD 0): the frame again at once. The autopilot's
                            # replies while held were stale; waiting for the next re-send
                            # (retransmit_s, 0.5 s) stalled every scenario's start by 0.5 s of
                            # wall time, and the autopilot reported "vehicle link lost".
                            self.send_frame(retransmit=True)
                    if not self._started:
                        self._started = True
                        wall0 = self.clock()
                        self.send_frame()
            now = self.clock()
            if send_due is not None and now >= send_due:
                send_due = None
                self.send_frame()
            # Held (SIM_HOLD): time stands at the current frame, re-sent often so the autopilot
            # keeps seeing its vehicle while the ground configures it.
            every = min(cfg.retransmit_s, 0.05) if self.sim.hold else cfg.retransmit_s
            if self._started and send_due is None and now - self._last_send >= every:
                self.send_frame(retransmit=True)
            self._heartbeat(now)
            self._report_bad(now)
            if self._pending_text and self._started and send_due is None and \
                    now - self._last_send >= 0.1:
                self._flush_texts()

    def _run_realtime(self, stop: Callable[[], bool]) -> None:
        link, cfg = self.link, self.config
        period = self.sim.params.frame_dt_s
        speed = cfg.speed if cfg.speed is not None else 1.0
        wall0 = self.clock()
        frames0 = 0
        while not stop():
            due = wall0 + (self.sim.frame + 1 - frames0) * period / speed
            now = self.clock()
            if link.wait(max(0.0, min(0.1, due - now))):
                for msg in self._read():
                    if isinstance(msg, ActuatorFrame):
                        cmd = self._actuator(msg)
                        if cmd is not None:
                            self.stats.actuators_ok += 1
                            self._cmd = cmd
                            self._last_actuator_wall = self.clock()
                            self._esc_timed_out = False
                    else:
                        self.handle(msg)
            now = self.clock()
            if now < due:
                continue
            if now - due > 0.5:  # fell far behind (suspended): resync instead of racing
                wall0, frames0 = now, self.sim.frame
            cmd = self._cmd
            last = self._last_actuator_wall
            if last is not None and now - last > cfg.esc_timeout_s:
                if not self._esc_timed_out:
                    self._esc_timed_out = True
                    self.stats.esc_timeouts += 1
                    self.sim.emit_event("ESC timeout", "ESC timeout: no actuator msg, motors stop")
                cmd = ActuatorCommand(servo=cmd.servo, armed=False)
            self.sim.step(cmd)
            self.stats.steps += 1
            if link.peer is not None:
                self.send_frame()
            self._heartbeat(now)
            self._report_bad(now)
