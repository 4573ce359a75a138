"""The onboard process: sockets, the loop and the clocks around the pure ``Autopilot.tick``.

Lockstep: one tick per HIL_SENSOR frame from the emulator, answered by exactly one
HIL_ACTUATOR_CONTROLS carrying the frame's ``time_usec``. Real time: ticks on absolute deadlines
of ``time.monotonic_ns()`` (no drift) with the latest sensors; lateness and overruns counted.
Routing: ground messages addressed to the emulator's component pass through unchanged; the
emulator's truth, events and parameter replies are forwarded to the ground.

Fast path (lockstep at 20x+ real time): emulator datagrams are split into frames without the
pymavlink parser (``qball_common.mavraw``); only the sensor frames and COMMAND_ACK are
unpacked, every other frame is CRC-checked and forwarded as its own bytes (a bad CRC or an
unknown id is counted in the link's ``bad_frames``); a datagram that is not a clean run of
unsigned MAVLink 2 frames takes the full parser. What goes to the ground in one loop turn
leaves as few datagrams (<= ``GROUND_DATAGRAM_BYTES``), after the actuator reply.
"""

from __future__ import annotations

import collections
import gc
import os
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from onboard.console import exit_line, start_line
from onboard.console import write_lateness_log as write_lateness_log  # re-exported
from onboard.core import Autopilot, Battery, Now, TickInputs
from onboard.options import LATENESS_KEEP, Options, parse_args
from onboard.params import ParamError, ParamStore
from onboard.routing import GROUND_DATAGRAM_BYTES as GROUND_DATAGRAM_BYTES  # re-exported
from onboard.routing import GroundLink, route_ground
from onboard.state import Severity
from qball_common import mavraw
from qball_common.ids import AUTOPILOT_COMPID, SIM_COMPID, VEHICLE_SYSID
from qball_common.link import PortInUseError, UdpLink, mavlink
from qball_common.signing import SigningConfig, ts_path

# Emulator messages the controller consumes and does not forward (sensors).
SENSOR_TYPES = {"HIL_SENSOR", "ATT_POS_MOCAP", "BATTERY_STATUS"}  # see _drain / _from_sim
HOUSEKEEPING_S = 0.02
# What of the emulator's (compid 25) reaches a stock ground link: replies and texts, no truth
# (HIL_STATE_QUATERNION, LOCAL_POSITION_NED, ATTITUDE, SIM_MASS) and no heartbeat: a
# third-party station (MAVSDK takes telemetry from any component) sees the autopilot only.
STOCK_LINK_SIM_IDS = frozenset({mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
                                mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
                                mavlink.MAVLINK_MSG_ID_STATUSTEXT})
FRAME_HOLD_S = 0.03  # real time: run control on the latest sensors for at most this long
DGRAM_COST_CAP_NS = 1_000_000  # the largest one-datagram cost the reader plans for, ns
GROUND_BUDGET = 32  # ground datagrams read per tick (3200/s at 100 Hz): a flood cannot stall it
RT_GUARD_S = 0.0003  # real time: the last 0.3 ms before a deadline is spun, not slept ...
RT_GUARD_MIN_NS = 100_000  # ... then, by default, 1.5 x the p99 of the measured wake-up delay
RT_GUARD_WINDOW = 200  # timed sleeps per guard update (2 s at 100 Hz)
LOCKSTEP_FLUSH_S = 0.005  # lockstep: ground output held at most this long (wall)

_HIL_SENSOR = mavlink.MAVLink_hil_sensor_message
_MOCAP = mavlink.MAVLink_att_pos_mocap_message
_BATTERY = mavlink.MAVLink_battery_status_message
_ACK = mavlink.MAVLink_command_ack_message
_HS_IX = mavraw.field_index(_HIL_SENSOR, ["time_usec", "xacc", "xgyro"])
_MC_IX = mavraw.field_index(_MOCAP, ["time_usec", "q", "x"])
_BAT_IX = mavraw.field_index(
    _BATTERY, ["voltages", "current_battery", "current_consumed", "battery_remaining"])
_DECODED_IDS = {_ACK.id}  # unpacked by pymavlink (rare); sensors are unpacked inline


class OnboardProcess:
    """Owns the links and runs the loop; ``run()`` returns when stopped."""

    def __init__(self, opts: Options, params: ParamStore) -> None:
        self.opts = opts
        self.core = Autopilot(params, rate_hz=opts.rate_hz, lockstep=opts.lockstep)
        self.sim = UdpLink(opts.sim_link, VEHICLE_SYSID, AUTOPILOT_COMPID)
        self._key_path = opts.signing_key
        links = (*opts.gcs_links, *opts.stock_gcs_links)
        self.gcs = [GroundLink(g, VEHICLE_SYSID, AUTOPILOT_COMPID, signing=self._signing(i),
                               truth=i < len(opts.gcs_links))
                    for i, g in enumerate(links)]
        self.stop = False
        self.stop_reason = ""  # why run() returned, for the exit line ("SIGTERM", ...)
        self._inputs = TickInputs()
        self._latest_gyro = np.zeros(3)
        self._have_sensor = False
        self._frame_wall = 0.0
        self._ground_read = 0
        self._frame_usec = 0
        self._ticked_usec = -1
        self._last_actuator: Any = None
        self._vehicle_s = 0.0
        # real time: lateness of the most recent ticks (bounded: ~80 min at 100 Hz) and when
        # each tick started (monotonic ns), for --lateness-log and the benches
        self.lateness_us: collections.deque[float] = collections.deque(maxlen=LATENESS_KEEP)
        self.tick_ns: collections.deque[int] = collections.deque(maxlen=LATENESS_KEEP)
        self.overruns = 0
        self._last_tick_wall = 0.0
        self._last_flush = 0.0
        self._raw_out: list[tuple[int, bytes]] = []  # emulator (msgid, frame) for the ground
        self._next_refuse_note = 0.0
        self._dgram_ns = 50_000  # decaying max of one ground datagram's handling, ns
        self.rt_guard_us = RT_GUARD_S * 1e6  # the spin before each deadline now (real time)
        self._wall_start: float | None = None  # when the links were open (the exit line)

    # ---------------------------------------------------------------- I/O helpers
    def _drain(self) -> bool:
        """Read every waiting datagram; True when a new sensor frame is complete."""
        self._drain_ground()
        frame = self._drain_sim()
        self._forward_raw()
        return frame

    def _drain_ground(self, stop_at_ns: int | None = None) -> bool:
        """Ground datagrams (a bounded bite per tick) into the next tick's inputs.

        With ``stop_at_ns`` (real time) they are read one at a time and reading stops at that
        instant, so no datagram is still being parsed when the control deadline comes. True
        when reading stopped for want of time (datagrams may still wait).
        """
        out_of_time = False
        for link in self.gcs:
            # A bounded bite per call: a flood waits in the socket buffer (bounded by the
            # kernel), never in front of the next control deadline.
            budget = GROUND_BUDGET - self._ground_read
            if budget <= 0:
                continue
            before = link.stats.datagrams_in
            if stop_at_ns is None:
                msgs = link.poll(budget)
            else:
                msgs = []
                # a datagram is started only if the slowest recent one would still end in time
                cost = self._dgram_ns
                t = time.monotonic_ns()
                while budget > 0:
                    if t + cost >= stop_at_ns:
                        out_of_time = True
                        break
                    n0 = link.stats.datagrams_in
                    msgs.extend(link.poll(1))
                    t1 = time.monotonic_ns()
                    if link.stats.datagrams_in == n0:
                        break  # nothing waiting
                    # decaying maximum of the cost of one datagram (a burst of garbage or
                    # extreme frames costs up to a millisecond each to parse), capped: one
                    # read stalled by a preemption must not make every later one "too long"
                    # (the cost decays only as datagrams are read: it locked the ground out)
                    cost = min(DGRAM_COST_CAP_NS, max(t1 - t, cost - (cost >> 6)))
                    t = t1
                    budget -= 1
                self._dgram_ns = cost
            self._ground_read += link.stats.datagrams_in - before
            if not msgs:
                continue
            gcs_sysid = self.core.params.get_int("GCS_SYSID")
            for msg in msgs:
                route = route_ground(msg, gcs_sysid)
                if route.to_sim:
                    self.sim.forward(msg)
                if route.to_core:
                    self._inputs.ground.append(msg)
        return out_of_time

    def _drain_sim(self, max_datagrams: int = 10_000) -> bool:
        """Emulator datagrams (up to ``max_datagrams``): sensors into the next tick's inputs,
        the rest held for :meth:`_forward_raw`; True when a new sensor frame is complete."""
        frame = False
        sim = self.sim
        for data in sim.recv_datagrams(max_datagrams):
            from_peer = sim.last_rx_addr == sim.peer
            if not from_peer and sim.endpoint.scheme != "udpin":
                self._refuse_sim(1)  # a stranger's datagram: not even parsed
                continue
            frames = mavraw.split_frames(data) if from_peer else None
            if frames is None:  # not a clean run of unsigned v2 frames: the full parser
                msgs = sim.decode(data)  # (an udpin link may adopt a new peer here)
                if sim.last_rx_addr != sim.peer:
                    self._refuse_sim(max(1, len(msgs)))
                    continue
                for msg in msgs:
                    if msg.get_srcSystem() != VEHICLE_SYSID or msg.get_srcComponent() != SIM_COMPID:
                        self._refuse_sim(1)
                        continue
                    frame = self._from_sim(msg) or frame
                continue
            stats, crc_ok = sim.stats, mavraw.crc_ok
            for fr in frames:
                if not crc_ok(data, fr):
                    stats.bad_frames += 1
                    continue
                mid, sysid, compid = fr.msgid, fr.sysid, fr.compid
                if sysid != VEHICLE_SYSID or compid != SIM_COMPID:
                    self._refuse_sim(1)
                    continue
                stats.messages_in += 1
                if mid == _HIL_SENSOR.id:
                    v = mavraw.payload_fields(data, fr)
                    t_us, a, g = v[_HS_IX[0]], _HS_IX[1], _HS_IX[2]
                    self._sensor(int(t_us), v[a:a + 3], v[g:g + 3])
                    frame = True
                elif mid == _MOCAP.id:
                    v = mavraw.payload_fields(data, fr)
                    t_us, q, x = v[_MC_IX[0]], _MC_IX[1], _MC_IX[2]
                    self._inputs.mocap.append((t_us * 1e-6, np.array(v[x:x + 3], dtype=float),
                                               np.array(v[q:q + 4], dtype=float)))
                elif mid == _BATTERY.id:
                    v = mavraw.payload_fields(data, fr)
                    iv, ic, im, ir = _BAT_IX
                    self._battery(v[iv:iv + 10], v[ic], v[im], v[ir])
                elif mid in _DECODED_IDS or self._ground_signed():
                    try:  # CRC already checked; the codec builds the message object
                        msg = sim.mav.decode(bytearray(data[fr.start:fr.end]))
                    except Exception:  # noqa: BLE001 - a payload pymavlink cannot unpack
                        sim.stats.bad_frames += 1
                        continue
                    self._from_sim(msg)
                else:
                    self._raw_out.append((mid, data[fr.start:fr.end]))
        return frame

    def _ground_signed(self) -> bool:
        """A signed ground link: emulator frames go to it re-packed (and signed), not raw."""
        for g in self.gcs:
            if g.signing is not None:
                return True
        return False

    def _refuse_sim(self, n: int) -> None:
        """Frames on the vehicle link that are not the emulator's (another address, or ids
        other than sysid 1 / compid 25): dropped, counted, one STATUSTEXT per second."""
        self.sim.stats.rejected_foreign += n
        now = time.monotonic()
        if now >= self._next_refuse_note:
            self._next_refuse_note = now + 1.0
            addr = self.sim.last_rx_addr
            where = f"{addr[0]}:{addr[1]}" if addr else "?"
            self.core.events.note(Severity.WARNING, f"refused vehicle data from {where}"[:50])

    def _forward_raw(self) -> None:
        """Send the held emulator frames (truth, parameters, texts) on to the ground: all of
        them on the project's links, only replies and texts on a stock link (no truth)."""
        if self._raw_out:
            for mid, raw in self._raw_out:
                for g in self.gcs:
                    if g.truth or mid in STOCK_LINK_SIM_IDS:
                        g.send_bytes(raw)
            self._raw_out.clear()

    def _sensor(self, time_usec: int, accel: Sequence[float], gyro: Sequence[float]) -> None:
        self._latest_gyro = np.array(gyro, dtype=float)
        self._inputs.accel_m_s2 = np.array(accel, dtype=float)
        self._frame_usec = time_usec
        self._vehicle_s = time_usec * 1e-6
        self._have_sensor = True
        self._frame_wall = time.monotonic()

    def _battery(self, voltages: Sequence[int], current_ca: int, consumed_mah: int,
                 remaining_pct: int) -> None:
        """The emulator's BATTERY_STATUS: cells in mV (UINT16_MAX unused; a total in cell 0
        when the cells are not measured), current in cA, -1 where unknown."""
        cells = tuple(int(v) for v in voltages if v != 65535)
        if cells:
            self._inputs.battery = Battery(
                sum(cells) / 1000.0,
                current_ca / 100.0 if current_ca >= 0 else None,
                float(consumed_mah) if consumed_mah >= 0 else None,
                int(remaining_pct) if 0 <= remaining_pct <= 100 else None,
                cells,
            )

    def _from_sim(self, msg: Any) -> bool:
        """One decoded emulator message (the slow path); True for a sensor frame."""
        t = msg.get_type()
        if t == "HIL_SENSOR":
            self._sensor(int(msg.time_usec), (msg.xacc, msg.yacc, msg.zacc),
                         (msg.xgyro, msg.ygyro, msg.zgyro))
            return True
        if t == "ATT_POS_MOCAP":
            q = np.array(msg.q, dtype=float)
            pos = np.array([msg.x, msg.y, msg.z], dtype=float)
            self._inputs.mocap.append((msg.time_usec * 1e-6, pos, q))
        elif t == "BATTERY_STATUS":
            self._battery(msg.voltages, msg.current_battery, msg.current_consumed,
                          msg.battery_remaining)
        elif t == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_INJECT_FAILURE and \
                msg.target_component == AUTOPILOT_COMPID:
            pass  # the ground got its ACK from us
        else:
            mid = msg.get_msgId()
            for link in self.gcs:
                if link.truth or mid in STOCK_LINK_SIM_IDS:
                    link.forward(msg)
        return False

    def _emit(self, out: Any) -> None:
        """Finish the tick (telemetry, heartbeats, texts) and send its messages."""
        self.core.tick_finish(out)
        if out.to_ground:
            for link in self.gcs:
                link.send_all(out.to_ground)
        for msg in out.to_sim:
            self.sim.send(msg)

    def _tick(self, control: bool, late_us: float = 0.0) -> Any:
        inputs = self._inputs
        self._inputs = TickInputs()
        self._ground_read = 0
        if control:
            inputs.gyro_rad_s = self._latest_gyro
        inputs.late_us = late_us
        wall = time.monotonic()
        self._last_tick_wall = wall
        out = self.core.tick_control(Now(self._vehicle_s, wall), inputs)
        signing = self.core.take_signing_request()
        if signing is not None:
            self._apply_signing(*signing)
        return out

    # ---------------------------------------------------------------- signing
    def _signing(self, link_id: int, key: bytes | None = None) -> SigningConfig | None:
        if key is None:
            if self._key_path is None:
                return None
            return SigningConfig.from_key_file(self._key_path, link_id)
        ts = ts_path(self._key_path) if self._key_path is not None else None
        return SigningConfig(key, link_id, ts)

    def _apply_signing(self, key: bytes, initial_timestamp: int) -> None:
        """SETUP_SIGNING accepted by the core: the new key on every ground link (zero = off)."""
        for i, link in enumerate(self.gcs):
            link.set_signing(self._signing(i, key) if any(key) else None, initial_timestamp)

    # ---------------------------------------------------------------- loops
    def run(self, started: Callable[[], None] | None = None) -> int:
        """The loop until stopped; ``started`` is called once every link is open."""
        # Everything built so far (modules, controllers, parameter tables: ~10^5 objects) is
        # moved out of the collector's reach: a full collection then scans only what the loop
        # allocates, instead of pausing a tick for milliseconds now and then.
        gc.collect()
        gc.freeze()
        with self.sim:
            for link in self.gcs:
                link.open()
            self._wall_start = time.monotonic()
            if started is not None:
                started()
            try:
                return self._run_lockstep() if self.opts.lockstep else self._run_realtime()
            finally:
                for link in self.gcs:
                    link.close()

    def _deadline_passed(self, t_end: float | None) -> bool:
        if t_end is not None and not self.stop and time.monotonic() >= t_end:
            self.stop_reason = self.stop_reason or "--duration-s reached"
            return True
        return self.stop

    def _flush_ground(self) -> None:
        self._last_flush = time.monotonic()
        for link in self.gcs:
            link.flush()

    def _poller(self) -> Any:
        """One poll object for all links, registered once (no per-turn select() lists)."""
        poller = select.poll()
        for link in (self.sim, *self.gcs):
            poller.register(link.fileno(), select.POLLIN)
        for link in self.gcs:
            link.corked = True
        return poller

    def _run_lockstep(self) -> int:
        t_end = None if self.opts.duration_s is None else time.monotonic() + self.opts.duration_s
        poller = self._poller()
        wait_ms = HOUSEKEEPING_S * 1000.0
        # Announce ourselves so the emulator knows its peer and sends the first frame.
        out = self._tick(control=False)
        self._emit(out)
        self._flush_ground()
        last_hello = time.monotonic()
        sim_fd = self.sim.fileno()
        while not self._deadline_passed(t_end):
            ready = poller.poll(wait_ms)
            # What the poll saw is read, one emulator datagram per turn (in lockstep its frame
            # is the one datagram there is): no recvfrom that finds a socket empty, two a frame
            # before. A datagram that comes after the poll is seen by the next one, at once.
            sim_ready = ground_ready = False
            for fd, _ in ready:
                if fd == sim_fd:
                    sim_ready = True
                else:
                    ground_ready = True
            # The emulator first: it waits for our reply, so everything else (the ground's
            # datagrams, forwarding, telemetry) is done after the actuator message is out.
            if sim_ready and self._drain_sim(1):
                if self._frame_usec == self._ticked_usec and self._last_actuator is not None:
                    # A re-sent frame (our reply was lost, or the emulator is held): answer it
                    # again without ticking, so vehicle time is never counted twice.
                    self.sim.send(self._last_actuator)
                    self._inputs.frame_seen = True
                    out = self._tick(control=False)
                else:
                    out = self._tick(control=True)
                    self._ticked_usec = self._frame_usec
                    self._last_actuator = out.actuator_message(self._frame_usec, lockstep=True)
                    # The actuator reply first (the emulator waits for it), then the ground.
                    self.sim.send(self._last_actuator)
                self._forward_raw()
                if ground_ready:
                    self._drain_ground()  # for the next tick
                self._emit(out)
            elif time.monotonic() - self._last_tick_wall >= HOUSEKEEPING_S:
                self._forward_raw()
                self._drain_ground()
                out = self._tick(control=False)
                self._emit(out)
                if not self._have_sensor and time.monotonic() - last_hello > 0.2:
                    self.sim.send(self.core.telemetry.heartbeat())
                    last_hello = time.monotonic()
            else:
                self._forward_raw()
                self._drain_ground()
                if self._inputs.ground:  # a request between frames (e.g. held): answer now
                    out = self._tick(control=False)
                    self._emit(out)
                self._flush_ground()  # idle: what there is (answers, forwarded frames) goes now
            # Ground output goes out in full datagrams, or at least every FLUSH_S of wall time:
            # at 15-20x real time a tick's telemetry is a fifth of a datagram, and every
            # datagram wakes the ground process on a machine whose cores the chain needs.
            if time.monotonic() - self._last_flush >= LOCKSTEP_FLUSH_S:
                self._flush_ground()
        return 0

    def _run_realtime(self) -> int:
        """Ticks on absolute deadlines ``start + k period``.

        Until ``RT_GUARD_S`` before a deadline the loop sleeps in select() and handles what
        arrives (emulator frames first, then the ground's datagrams one at a time, stopping
        at the guard); the guard itself is spent spinning on the clock, so the tick starts on
        the deadline instead of a scheduler wake-up later, and no datagram is being parsed
        when it comes. A deadline missed by more than a period is skipped (no catch-up burst).
        """
        gc.disable()  # collected explicitly after each tick, see below
        try:
            return self._realtime_loop()
        finally:
            gc.enable()

    def _realtime_loop(self) -> int:
        t_end = None if self.opts.duration_s is None else time.monotonic() + self.opts.duration_s
        period_ns = int(round(1e9 / self.opts.rate_hz))
        guard_cap_ns = period_ns // 4
        fixed = self.opts.rt_guard_us
        guard_ns = min(int((RT_GUARD_S * 1e6 if fixed is None else fixed) * 1e3), guard_cap_ns)
        self.rt_guard_us = guard_ns / 1e3
        overshoot_ns: list[int] = []  # how late select() came back from a timed sleep
        start_ns = time.monotonic_ns()
        k = 0
        self.sim.send(self.core.telemetry.heartbeat())
        while not self._deadline_passed(t_end):
            k += 1
            deadline = start_ns + k * period_ns
            wake = deadline - guard_ns
            ground_done = False  # the ground's bite of this period is taken
            while True:
                remaining = (wake - time.monotonic_ns()) / 1e9
                if remaining <= 0:
                    break
                # Ground budget spent, or no time left for one more datagram before the guard:
                # wait on the vehicle only (a flooded ground socket stays readable and would
                # turn this wait into a busy loop that starves the others).
                spent = ground_done or self._ground_read >= GROUND_BUDGET
                ready, _, _ = select.select([self.sim] if spent else [self.sim, *self.gcs], [],
                                            [], remaining)
                if not ready and fixed is None:  # a timed-out sleep: how late did it end?
                    overshoot_ns.append(time.monotonic_ns() - wake)
                    if len(overshoot_ns) >= RT_GUARD_WINDOW:
                        # auto guard: 1.5 x the 99th percentile of recent wake-up delays
                        p99 = sorted(overshoot_ns)[int(0.99 * (len(overshoot_ns) - 1))]
                        guard_ns = max(RT_GUARD_MIN_NS, min(guard_cap_ns, int(1.5 * p99)))
                        self.rt_guard_us = guard_ns / 1e3
                        overshoot_ns.clear()
                self._drain_sim()
                self._forward_raw()
                if not spent:
                    ground_done = self._drain_ground(stop_at_ns=wake)
            while time.monotonic_ns() < deadline:
                pass  # the guard: spin to the deadline
            self._drain_sim()  # the latest sensors
            now_ns = time.monotonic_ns()
            late_us = (now_ns - deadline) / 1e3
            if now_ns - deadline > period_ns:
                self.overruns += 1
                self.core.counters["overruns"] += 1
                skipped = (now_ns - deadline) // period_ns
                k += int(skipped)  # skip missed deadlines: no catch-up burst, no drift
            self.lateness_us.append(late_us)
            self.tick_ns.append(now_ns)
            # Control ticks only while frames flow (the core's vehicle-link failsafe watches them).
            if self._have_sensor and time.monotonic() - self._frame_wall < FRAME_HOLD_S:
                out = self._tick(control=True, late_us=late_us)
                self.sim.send(out.actuator_message(self._frame_usec, lockstep=False))
            else:
                out = self._tick(control=False, late_us=late_us)
            self._emit(out)
            self._forward_raw()
            self._flush_ground()
            # The collector runs here, right after a tick (the slack of the period), never by
            # itself near a deadline: the youngest generation every tick, older ones rarely.
            gc.collect(2 if k % 3000 == 0 else 1 if k % 50 == 0 else 0)
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    opts = parse_args(argv)
    try:
        params = ParamStore.from_toml(opts.params) if opts.params else ParamStore()
    except (ParamError, OSError, ValueError) as exc:
        print(f"onboard: {exc}", file=sys.stderr)
        return 2
    if opts.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.rt_priority))
        except (OSError, AttributeError) as exc:
            print(f"onboard: --rt-priority {opts.rt_priority}: SCHED_FIFO refused ({exc}); "
                  "it needs root or CAP_SYS_NICE", file=sys.stderr)
            return 2
    proc = OnboardProcess(opts, params)

    def _stop(signum: int, frame: Any) -> None:
        proc.stop = True
        proc.stop_reason = proc.stop_reason or signal.Signals(signum).name

    def _started() -> None:
        print(start_line(proc), file=sys.stderr, flush=True)

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        return proc.run(_started)
    except PortInUseError as exc:
        print(f"onboard: error: {exc}", file=sys.stderr)
        proc.stop_reason = "error: " + str(exc).split(" (", 1)[0]  # the line above has the rest
        return 2
    except OSError as exc:
        print(f"onboard: {exc}", file=sys.stderr)
        proc.stop_reason = f"error: {exc}"
        return 1
    except BaseException as exc:  # a bug: the exit line says so, the traceback follows it
        proc.stop_reason = f"crashed: {type(exc).__name__}"
        raise
    finally:
        if opts.lateness_log is not None:
            write_lateness_log(proc, opts.lateness_log)
        print(exit_line(proc), file=sys.stderr, flush=True)
