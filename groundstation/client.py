"""The ground station's MAVLink client: one reader that runs the protocol exchanges.

:class:`GroundClient` is the thin shell around the protocols (:mod:`groundstation.protocol`
and the ``*_protocol`` modules): it owns the :class:`~qball_common.link.UdpLink`, polls it,
dispatches *every* received message into :class:`~groundstation.status.TelemetryState`, the
``on_message`` listeners and the running transaction, sends the ground heartbeat at 1 Hz and
runs periodic tasks (setpoint streams). Plain datagrams are decoded by the stack's frame codec
(:class:`qball_common.mavraw.FrameDecoder`) into :class:`~qball_common.mavraw.WireMessage` s,
which read as pymavlink's messages and build one only when read beyond their header and fields.
The protocol names are importable from here too.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from groundstation.command_protocol import CommandTransaction
from groundstation.mission_protocol import (
    MissionClearTransaction,
    MissionDownloadTransaction,
    MissionUploadTransaction,
    item_from_msg,
    item_to_msg,
)
from groundstation.missions import MissionItem
from groundstation.param_protocol import (
    ParamEntry,
    ParamListTransaction,
    ParamReadTransaction,
    ParamSetTransaction,
    format_param_value,
)
from groundstation.protocol import (
    ClientError,
    ClientTimeout,
    CommandRefused,
    MissionError,
    ParamError,
    Transaction,
    command_name,
    mission_result_name,
    result_name,
)
from groundstation.status import TelemetryState
from qball_common.ids import MODES
from qball_common.link import UdpLink, mavlink
from qball_common.mavraw import FrameDecoder
from qball_common.statustext import TextJoiner

__all__ = [
    "ClientError",
    "ClientTimeout",
    "CommandRefused",
    "CommandTransaction",
    "FrameDecoder",
    "GroundClient",
    "MissionClearTransaction",
    "MissionDownloadTransaction",
    "MissionError",
    "MissionUploadTransaction",
    "POLL_DATAGRAMS",
    "ParamEntry",
    "ParamError",
    "ParamListTransaction",
    "ParamReadTransaction",
    "ParamSetTransaction",
    "Transaction",
    "command_name",
    "format_param_value",
    "item_from_msg",
    "item_to_msg",
    "mission_result_name",
    "result_name",
]

Listener = Callable[[Any, int], object]
# datagrams read per poll (about 10 messages each from the autopilot, ~30 us each: tens of ms
# of CPU); the link's own cap, 10 000, is a whole lockstep flight
POLL_DATAGRAMS = 256


@dataclasses.dataclass(slots=True)
class _Periodic:
    period_s: float
    fn: Callable[[], object]
    next_s: float


class GroundClient:
    """The ground station's side of the link: one reader, protocols, periodic sends.

    Parameters
    ----------
    link : UdpLink
        An open link (the client never opens or closes it).
    target_sysid, target_compid : int
        The autopilot (1/1). Emulator parameters are reached with ``component=25``.
    clock : callable
        Wall clock in seconds (``time.monotonic``): link timeouts are a network property.
    heartbeat_period_s : float
        Ground heartbeat period (the autopilot's ground-link failsafe watches it); 0 = none.
    fast_decode : bool
        Decode plain datagrams from the current peer with :meth:`FrameDecoder.decode_lazy`
        (the same messages as the link's pymavlink parser, as :class:`WireMessage` s, at a
        fraction of the CPU: most of a flight's messages are only counted and filed by their
        header); anything else, and every datagram on a signed link, still goes through
        :meth:`UdpLink.decode`.

    ``on_message`` is a list of ``fn(msg, rx_time_ns)`` called for every message received
    (``rx_time_ns`` from ``time.time_ns()``, the MCAP log time); ``state`` holds the latest
    telemetry.
    """

    def __init__(
        self,
        link: UdpLink,
        target_sysid: int = 1,
        target_compid: int = 1,
        *,
        clock: Callable[[], float] = time.monotonic,
        heartbeat_period_s: float = 1.0,
        timeout_s: float = 1.0,
        retries: int = 3,
        fast_decode: bool = True,
    ) -> None:
        self.link = link
        self.decoder: FrameDecoder | None = FrameDecoder() if fast_decode else None
        self.target_sysid = target_sysid
        self.target_compid = target_compid
        self.clock = clock
        self.timeout_s = timeout_s
        self.retries = retries
        self.state = TelemetryState()
        self.on_message: list[Listener] = []
        self._periodic: dict[str, _Periodic] = {}
        self._active: Transaction | None = None
        # The target system's STATUSTEXTs, chunks joined: (compid, text); a failed exchange
        # quotes those that arrived during it (the vehicle's reason, not just "DENIED").
        self.texts: list[tuple[int, str]] = []
        self._joiners: dict[int, TextJoiner] = {}
        self._t0 = clock()
        if heartbeat_period_s > 0:
            self.add_periodic("heartbeat", heartbeat_period_s, self.send_heartbeat)

    # -- plumbing ------------------------------------------------------------------------
    def add_listener(self, fn: Listener) -> None:
        self.on_message.append(fn)

    def add_periodic(self, name: str, period_s: float, fn: Callable[[], object]) -> None:
        """Call ``fn`` every ``period_s`` from the pump loop (first call at once)."""
        if not period_s > 0:
            raise ValueError(f"period_s = {period_s!r}: must be > 0")
        self._periodic[name] = _Periodic(period_s, fn, self.clock())

    def remove_periodic(self, name: str) -> None:
        self._periodic.pop(name, None)

    def send(self, msg: Any) -> bool:
        return self.link.send(msg)

    def send_heartbeat(self) -> None:
        self.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3
            )
        )

    def _run_periodic(self, now_s: float) -> float:
        next_due = math.inf
        for task in list(self._periodic.values()):
            if now_s >= task.next_s:
                task.fn()
                # Keep the phase; skip missed periods rather than bursting.
                missed = math.ceil((now_s - task.next_s) / task.period_s)
                task.next_s += task.period_s * max(1, missed)
            next_due = min(next_due, task.next_s)
        return next_due

    def dispatch(self, msg: Any, now_s: float, rx_ns: int) -> None:
        """Feed one received message into the state, the listeners and the transaction."""
        self.state.update(msg, now_s)
        if msg.get_type() == "STATUSTEXT" and msg.get_srcSystem() == self.target_sysid:
            comp = msg.get_srcComponent()
            text = self._joiners.setdefault(comp, TextJoiner()).add(msg)
            if text is not None:
                self.texts.append((comp, text))
                on_text = getattr(self._active, "on_text", None)
                if on_text is not None:
                    on_text(comp, text)
        for fn in self.on_message:
            fn(msg, rx_ns)
        if self._active is not None and not self._active.done:
            for out in self._active.on_message(msg, now_s):
                self.send(out)

    def pump(self, timeout_s: float = 0.02) -> list[Any]:
        """Wait up to ``timeout_s`` for input, dispatch what :meth:`poll` reads of it (at most
        :data:`POLL_DATAGRAMS` datagrams; the rest on the next call), run periodic tasks."""
        now = self.clock()
        next_due = self._run_periodic(now)
        wait_s = max(0.0, min(timeout_s, next_due - now))
        if self.link.wait(wait_s):
            msgs = self.poll()
        else:
            msgs = []
        rx_ns = time.time_ns()
        now = self.clock()
        for msg in msgs:
            self.dispatch(msg, now, rx_ns)
        self._run_periodic(now)
        return msgs

    def poll(self) -> list[Any]:
        """The messages of the next :data:`POLL_DATAGRAMS` datagrams waiting on the link
        (non-blocking), as :meth:`UdpLink.poll` gives them.

        At most that many a call, so :meth:`pump` runs its periodic tasks (the ground heartbeat)
        between batches however far behind it reads: a ground starved of CPU that drained a
        whole flight's backlog in one call went quiet for longer than the autopilot's
        ground-link failsafe.

        With the fast decoder, a datagram from the current peer on an unsigned link is split
        and decoded by :class:`FrameDecoder` (CRCs checked, payloads unpacked when read);
        everything else goes to the link's parser, which
        also counts bad input and adopts a new peer.
        """
        link, dec = self.link, self.decoder
        if dec is None or link.signing is not None:
            return link.poll(POLL_DATAGRAMS)
        out: list[Any] = []
        stats = link.stats
        for data in link.recv_datagrams(POLL_DATAGRAMS):
            msgs = dec.decode_lazy(data) if link.last_rx_addr == link.peer else None
            if msgs is None:
                out.extend(link.decode(data))
            else:
                stats.messages_in += len(msgs)
                out.extend(msgs)
        return out

    def texts_since(self, mark: int) -> list[str]:
        """The vehicle's texts received after ``len(self.texts)`` was ``mark``, once each."""
        return list(dict.fromkeys(t for _, t in self.texts[mark:]))

    def with_reason(self, exc: ClientError, mark: int) -> ClientError:
        """``exc`` with the vehicle's texts since ``mark`` appended (waits 0.1 s for them:
        a text may trail its ACK)."""
        if not self.texts_since(mark):
            self.spin(0.1)
        texts = [t for t in self.texts_since(mark) if t not in str(exc)]
        if texts and not getattr(exc, "vehicle_texts", None):
            exc.vehicle_texts = texts  # type: ignore[attr-defined]
            exc.args = (f"{exc} (vehicle: {'; '.join(texts)})",)
        return exc

    def run(self, txn: Transaction) -> Any:
        """Drive ``txn`` to its end; return its result or raise its error (with the vehicle's
        texts of the exchange)."""
        mark = len(self.texts)
        self._active = txn
        try:
            for out in txn.start(self.clock()):
                self.send(out)
            while not txn.done:
                self.pump(min(0.02, txn.timeout_s / 4))
                for out in txn.on_tick(self.clock()):
                    self.send(out)
        finally:
            self._active = None
        if txn.error is not None:
            err = txn.error
            raise self.with_reason(err, mark) if isinstance(err, ClientError) else err
        return txn.result

    def spin(self, duration_s: float) -> None:
        """Pump for ``duration_s`` (keeps heartbeats and streams going)."""
        end = self.clock() + duration_s
        while self.clock() < end:
            self.pump(min(0.05, max(0.0, end - self.clock())))

    def heartbeat(self) -> Any:
        return self.state.get(self.target_sysid, self.target_compid, "HEARTBEAT")

    def wait_heartbeat(self, timeout_s: float = 3.0) -> Any:
        """Wait for a HEARTBEAT from the target; raise :class:`ClientTimeout` if none."""
        key = (self.target_sysid, self.target_compid, "HEARTBEAT")
        before = self.state.rx_time_s.get(key)
        end = self.clock() + timeout_s
        while True:
            t = self.state.rx_time_s.get(key)
            if t is not None and t != before:
                return self.state.latest[key]
            remaining = end - self.clock()
            if remaining <= 0:
                raise ClientTimeout(
                    f"no HEARTBEAT from vehicle {self.target_sysid}/{self.target_compid} on "
                    f"{self.link.endpoint} within {timeout_s:g} s (is the autopilot running?)"
                )
            self.pump(min(0.05, remaining))

    # -- commands --------------------------------------------------------------------------
    def command_long(
        self,
        cmd: int,
        params: Sequence[float] = (),
        target_compid: int | None = None,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> int:
        """Send COMMAND_LONG, wait for its COMMAND_ACK, retry; return the MAV_RESULT.

        Raises :class:`ClientTimeout` when no ACK comes after all tries. ``timeout_s`` is per
        attempt.
        """
        txn = CommandTransaction(
            self.target_sysid,
            self.target_compid if target_compid is None else target_compid,
            cmd,
            params,
            own_sysid=self.link.sysid,
            timeout_s=self.timeout_s if timeout_s is None else timeout_s,
            retries=self.retries if retries is None else retries,
        )
        return int(self.run(txn))

    def command_ok(self, cmd: int, params: Sequence[float] = (), **kw: Any) -> int:
        """:meth:`command_long`, raising :class:`CommandRefused` unless ACCEPTED."""
        mark = len(self.texts)
        result = self.command_long(cmd, params, **kw)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self.with_reason(CommandRefused(cmd, result), mark)
        return result

    def set_mode(self, name: str) -> int:
        """DO_SET_MODE with the ArduCopter custom mode of ``name`` (e.g. ``GUIDED``)."""
        key = name.strip().upper()
        if key not in MODES:
            raise ValueError(f"mode {name!r}: unknown, expected one of {', '.join(MODES)}")
        return self.command_ok(
            mavlink.MAV_CMD_DO_SET_MODE,
            [mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[key]],
        )

    def arm(self, armed: bool = True, force: bool = False) -> int:
        """COMPONENT_ARM_DISARM (param2 21196 forces, as ArduPilot/PX4)."""
        return self.command_ok(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if armed else 0.0, 21196.0 if force else 0.0]
        )

    def arm_when_ready(self, wait_s: float = 3.0) -> int:
        """Arm; a TEMPORARILY_REJECTED (the autopilot has no position estimate yet, e.g. just
        started) is retried for ``wait_s``, any other refusal raises at once."""
        deadline = time.monotonic() + wait_s
        while True:
            try:
                return self.arm(True)
            except CommandRefused as exc:
                if exc.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or \
                        time.monotonic() > deadline:
                    raise
                self.pump(0.05)

    def takeoff(self, alt_m: float) -> int:
        """NAV_TAKEOFF with param7 = altitude m."""
        if not math.isfinite(alt_m) or alt_m <= 0:
            raise ValueError(f"alt_m = {alt_m!r}: must be a positive number of metres")
        return self.command_ok(mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, 0, 0, alt_m])

    def land(self) -> int:
        return self.command_ok(mavlink.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, 0, 0, 0])

    def gripper(self, release: bool = True, instance: int = 1) -> int:
        """DO_GRIPPER: param1 instance, param2 0 = release, 1 = grab."""
        return self.command_ok(mavlink.MAV_CMD_DO_GRIPPER, [instance, 0.0 if release else 1.0])

    # -- parameters ------------------------------------------------------------------------
    def _comp(self, component: int | None) -> int:
        return self.target_compid if component is None else component

    def param_list(self, component: int | None = None) -> dict[str, float]:
        """All parameters of ``component`` as ``{name: value}`` in index order."""
        return {e.name: e.value for e in self.param_list_entries(component)}

    def param_list_entries(self, component: int | None = None) -> list[ParamEntry]:
        txn = ParamListTransaction(
            self.target_sysid, self._comp(component), timeout_s=self.timeout_s, retries=self.retries
        )
        return list(self.run(txn))

    def param_get(self, name: str, component: int | None = None) -> float:
        return float(self.param_read(name, component)[1])

    def param_read(
        self, name: str, component: int | None = None
    ) -> tuple[str, float, int, int, int]:
        """``(name, value, param_type, index, count)`` of one parameter."""
        txn = ParamReadTransaction(
            self.target_sysid, self._comp(component), name=name,
            timeout_s=self.timeout_s, retries=self.retries,
        )
        return tuple(self.run(txn))

    def param_set(
        self,
        name: str,
        value: float,
        component: int | None = None,
        param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
    ) -> float:
        """PARAM_SET, verified by the echoed PARAM_VALUE; returns the echoed value."""
        txn = ParamSetTransaction(
            self.target_sysid, self._comp(component), name, value, param_type,
            timeout_s=self.timeout_s, retries=self.retries,
        )
        return float(self.run(txn))

    # -- missions --------------------------------------------------------------------------
    def mission_upload(self, items: Sequence[MissionItem]) -> int:
        txn = MissionUploadTransaction(
            self.target_sysid, self.target_compid, items, self.timeout_s, self.retries
        )
        return int(self.run(txn))

    def mission_download(self) -> list[MissionItem]:
        txn = MissionDownloadTransaction(
            self.target_sysid, self.target_compid, self.timeout_s, self.retries
        )
        return list(self.run(txn))

    def mission_clear(self) -> None:
        self.run(
            MissionClearTransaction(
                self.target_sysid, self.target_compid, self.timeout_s, self.retries
            )
        )

    # -- setpoints -------------------------------------------------------------------------
    def send_position_target(
        self,
        north_m: float,
        east_m: float,
        alt_m: float,
        yaw_rad: float | None = 0.0,
        vel_ned_m_s: tuple[float, float, float] | None = None,
    ) -> bool:
        """One SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED; z = -alt_m).

        Position only unless ``vel_ned_m_s`` is given (then velocity feed-forward too);
        acceleration and yaw rate ignored; yaw ignored when ``yaw_rad`` is None.
        """
        for name, v in (("north_m", north_m), ("east_m", east_m), ("alt_m", alt_m)):
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r}: must be finite")
        m = mavlink
        mask = (
            m.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | m.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        vx = vy = vz = 0.0
        if vel_ned_m_s is None:
            mask |= (
                m.POSITION_TARGET_TYPEMASK_VX_IGNORE
                | m.POSITION_TARGET_TYPEMASK_VY_IGNORE
                | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE
            )
        else:
            vx, vy, vz = (float(v) for v in vel_ned_m_s)
        if yaw_rad is None:
            mask |= m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        boot_ms = int((self.clock() - self._t0) * 1000) & 0xFFFFFFFF
        msg = m.MAVLink_set_position_target_local_ned_message(
            boot_ms, self.target_sysid, self.target_compid, m.MAV_FRAME_LOCAL_NED, mask,
            north_m, east_m, -alt_m, vx, vy, vz, 0.0, 0.0, 0.0,
            0.0 if yaw_rad is None else yaw_rad, 0.0,
        )
        return self.send(msg)

    def vehicle_time_s(self, wait_s: float = 1.0) -> float | None:
        """The vehicle time (s) of the target's latest LOCAL_POSITION_NED (the autopilot stamps
        its telemetry with it), waiting up to ``wait_s`` for one; None if none came."""
        end = self.clock() + wait_s
        while True:
            pos = self.state.get(self.target_sysid, self.target_compid, "LOCAL_POSITION_NED")
            if pos is not None:
                return float(pos.time_boot_ms) / 1000.0
            remaining = end - self.clock()
            if remaining <= 0:
                return None
            self.pump(min(0.05, remaining))

    def position_ned(self) -> tuple[float, float, float] | None:
        """Latest LOCAL_POSITION_NED of the target (the autopilot's estimate, never the
        emulator's forwarded truth) as (north_m, east_m, alt_m)."""
        pos = self.state.get(self.target_sysid, self.target_compid, "LOCAL_POSITION_NED")
        return None if pos is None else (float(pos.x), float(pos.y), -float(pos.z))
