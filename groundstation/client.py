"""The ground station's MAVLink client: one reader, and the protocols as state machines.

Each protocol exchange (command/ack, parameter read/set/list, mission upload/download/clear)
is a small :class:`Transaction`: ``start(now)``, ``on_message(msg, now)`` and ``on_tick(now)``
each return the messages to send, and the transaction says when it is ``done`` and with what
``result`` or ``error``. They hold no socket and no clock, so unit tests drive them with
pymavlink's codec alone. :class:`GroundClient` is the thin shell: it owns the
:class:`~qball_common.link.UdpLink`, polls it, dispatches *every* received message into
:class:`~groundstation.status.TelemetryState`, the ``on_message`` listeners and the running
transaction, sends the ground heartbeat at 1 Hz and runs periodic tasks (setpoint streams).

Retries follow the MAVLink conventions: COMMAND_LONG re-sent with ``confirmation`` + 1,
PARAM_SET / PARAM_REQUEST_READ re-sent, missing PARAM_VALUE indices re-requested by index,
MISSION_COUNT / MISSION_REQUEST_LIST / MISSION_REQUEST_INT re-sent on timeout.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import operator
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

from groundstation.missions import MissionItem, is_local_frame
from groundstation.status import TelemetryState
from qball_common.ids import MODES, param_id
from qball_common.link import UdpLink, mavlink
from qball_common.mavraw import HEADER_LEN, crc_ok, split_frames

__all__ = [
    "ClientError",
    "ClientTimeout",
    "CommandRefused",
    "FrameDecoder",
    "CommandTransaction",
    "GroundClient",
    "MissionClearTransaction",
    "MissionDownloadTransaction",
    "MissionError",
    "MissionUploadTransaction",
    "ParamError",
    "ParamListTransaction",
    "ParamReadTransaction",
    "ParamSetTransaction",
    "Transaction",
    "item_from_msg",
    "item_to_msg",
    "mission_result_name",
    "result_name",
]

INT32_MAX = 2**31 - 1


class ClientError(Exception):
    """A protocol exchange that did not succeed; the message is one line for the user."""


class ClientTimeout(ClientError):
    """No answer within the timeout and retries."""


class CommandRefused(ClientError):
    """A COMMAND_ACK with a result other than ACCEPTED."""

    def __init__(self, command: int, result: int) -> None:
        self.command = command
        self.result = result
        super().__init__(f"{command_name(command)} refused: {result_name(result)}")


class ParamError(ClientError):
    """A parameter that was not set, or a list that could not be completed."""


class MissionError(ClientError):
    """A mission transfer refused or broken off."""


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None:
        return f"{value}"
    return entry.name.removeprefix(prefix)


def result_name(result: int) -> str:
    """``MAV_RESULT`` name without the prefix, e.g. ``DENIED``."""
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def mission_result_name(result: int) -> str:
    """``MAV_MISSION_RESULT`` name without the prefix, e.g. ``ACCEPTED``."""
    return _enum_name("MAV_MISSION_RESULT", result, "MAV_MISSION_")


def command_name(command: int) -> str:
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


def _src(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _f32(value: float) -> float:
    """``value`` rounded to float32, as a PARAM_VALUE carries it."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def format_param_value(value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> str:
    """Shortest text for a parameter value (integers as integers, floats at float32 precision)."""
    if param_type != mavlink.MAV_PARAM_TYPE_REAL32 and param_type != mavlink.MAV_PARAM_TYPE_REAL64:
        if math.isfinite(value) and float(value).is_integer():
            return str(int(value))
    if not math.isfinite(value):
        return repr(float(value))
    target = _f32(value)
    for digits in range(1, 10):
        short = float(f"{target:.{digits}g}")
        if _f32(short) == target:
            text = repr(short)  # positional for ordinary magnitudes: 100.0, not 1e+02
            return text[:-2] if text.endswith(".0") else text
    return repr(target)


# --- mission item <-> MISSION_ITEM_INT ----------------------------------------------------


def _scale_xy(frame: int) -> float:
    # MAVLink: local frames carry x/y as metres * 1e4, global frames degrees * 1e7.
    if is_local_frame(frame):
        return 1e4
    if frame == mavlink.MAV_FRAME_MISSION:
        return 1.0
    return 1e7


def item_to_msg(
    item: MissionItem, target_sysid: int, target_compid: int, mission_type: int = 0
) -> Any:
    """The MISSION_ITEM_INT of ``item`` (x/y scaled to int32 per the frame)."""
    scale = _scale_xy(item.frame)
    x, y = round(item.x * scale), round(item.y * scale)
    for name, value in (("x", x), ("y", y)):
        if not -INT32_MAX - 1 <= value <= INT32_MAX:
            raise MissionError(f"mission item {item.seq}: {name} = {value} overflows int32")
    return mavlink.MAVLink_mission_item_int_message(
        target_sysid,
        target_compid,
        item.seq,
        item.frame,
        item.command,
        item.current,
        item.autocontinue,
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        x,
        y,
        item.z,
        mission_type,
    )


def item_from_msg(msg: Any) -> MissionItem:
    """A :class:`MissionItem` from a received MISSION_ITEM_INT (or legacy MISSION_ITEM)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        scale = _scale_xy(msg.frame)
        x, y = msg.x / scale, msg.y / scale
    else:
        x, y = float(msg.x), float(msg.y)
    return MissionItem(
        seq=int(msg.seq),
        frame=int(msg.frame),
        command=int(msg.command),
        current=min(1, int(msg.current)),
        autocontinue=min(1, int(msg.autocontinue)),
        param1=_short(msg.param1),
        param2=_short(msg.param2),
        param3=_short(msg.param3),
        param4=_short(msg.param4),
        x=float(x),
        y=float(y),
        z=_short(msg.z) if math.isfinite(msg.z) else 0.0,
    )


def _short(value: float) -> float:
    """A float32 from the wire as the shortest decimal that maps to it (-0.8, not -0.80000001)."""
    value = float(value)
    return float(format_param_value(value)) if math.isfinite(value) else value


# --- transactions ---------------------------------------------------------------------------


class Transaction(abc.ABC):
    """One protocol exchange as a state machine (no socket, no clock).

    ``start``, ``on_message`` and ``on_tick`` return the messages to send. When ``done`` is
    True, ``error`` is None and ``result`` holds the answer, or ``error`` says what failed.
    """

    what = "transaction"

    def __init__(self, target_sysid: int, target_compid: int, timeout_s: float, retries: int):
        if not timeout_s > 0:
            raise ValueError(f"timeout_s = {timeout_s!r}: must be > 0")
        if retries < 0:
            raise ValueError(f"retries = {retries!r}: must be >= 0")
        self.target_sysid = target_sysid
        self.target_compid = target_compid
        self.timeout_s = timeout_s
        self.retries = retries
        self.done = False
        self.result: Any = None
        self.error: ClientError | None = None
        self.sent = 0  # messages sent, retries included (for tests and stats)
        self.deadline = math.inf

    def _from_target(self, msg: Any) -> bool:
        return _src(msg) == (self.target_sysid, self.target_compid)

    def _finish(self, result: Any = None) -> list[Any]:
        self.done, self.result = True, result
        return []

    def _fail(self, error: ClientError) -> list[Any]:
        self.done, self.error = True, error
        return []

    def _out(self, msgs: list[Any]) -> list[Any]:
        self.sent += len(msgs)
        return msgs

    # The retry/timeout plumbing every exchange shares: a reply is awaited for ``timeout_s``
    # from each send; ``on_tick`` acts once that deadline has passed.
    def _is_reply(self, msg: Any, kind: str) -> bool:
        """``msg`` is a ``kind`` from the target and the exchange is still running."""
        return not (self.done or msg.get_type() != kind or not self._from_target(msg))

    def _due(self, now_s: float) -> bool:
        """The exchange is running and its deadline has passed (time to resend or give up)."""
        return not (self.done or now_s < self.deadline)

    def _send_timed(self, now_s: float, *msgs: Any) -> list[Any]:
        """Send ``msgs`` (may be none) and wait ``timeout_s`` from ``now_s`` for the answer."""
        self.deadline = now_s + self.timeout_s
        return self._out(list(msgs))

    def _send_first(self, now_s: float, *msgs: Any) -> list[Any]:
        """:meth:`_send_timed` as try 1 (``tries`` counts the sends of one request)."""
        self.tries = 1
        return self._send_timed(now_s, *msgs)

    def _resend(self, now_s: float, *msgs: Any) -> list[Any]:
        """:meth:`_send_timed` as the next try."""
        self.tries += 1
        return self._send_timed(now_s, *msgs)

    def _give_up(self, text: str) -> list[Any]:
        return self._fail(ClientTimeout(text))

    @abc.abstractmethod
    def start(self, now_s: float) -> list[Any]:
        """The first messages of the exchange."""

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        return []


class CommandTransaction(Transaction):
    """COMMAND_LONG until its COMMAND_ACK; re-sent with ``confirmation`` + 1 on timeout.

    ``result`` is the MAV_RESULT (int). IN_PROGRESS restarts the wait without a re-send.
    ``timeout_s`` is per attempt; there are ``1 + retries`` attempts.
    """

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        command: int,
        params: Sequence[float],
        own_sysid: int,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        params = [float(p) for p in params]
        if len(params) > 7:
            raise ValueError(f"params: {len(params)} values, COMMAND_LONG takes at most 7")
        self.params = params + [0.0] * (7 - len(params))
        self.command = int(command)
        self.own_sysid = own_sysid
        self.confirmation = 0
        self.what = command_name(self.command)

    def _msg(self) -> Any:
        return mavlink.MAVLink_command_long_message(
            self.target_sysid, self.target_compid, self.command, self.confirmation, *self.params
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_timed(now_s, self._msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._is_reply(msg, "COMMAND_ACK"):
            return []
        if msg.command != self.command or msg.target_system not in (0, self.own_sysid):
            return []
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self.deadline = now_s + self.timeout_s
            return []
        return self._finish(int(msg.result))

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.confirmation >= self.retries:
            return self._give_up(
                f"no COMMAND_ACK for {self.what} from {self.target_sysid}/{self.target_compid} "
                f"after {self.confirmation + 1} tries ({self.timeout_s:.2f} s each)"
            )
        self.confirmation += 1
        return self._send_timed(now_s, self._msg())


class ParamReadTransaction(Transaction):
    """PARAM_REQUEST_READ by name (or index) until the matching PARAM_VALUE.

    ``result`` is ``(name, value, param_type, index, count)``.
    """

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        name: str | None = None,
        index: int = -1,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        if name is None and index < 0:
            raise ValueError("param read needs a name or an index >= 0")
        if name is not None:
            _check_param_name(name)
        self.name = name
        self.index = index if name is None else -1
        self.tries = 0
        self.what = f"PARAM_REQUEST_READ {name if name is not None else index}"

    def _msg(self) -> Any:
        pid = (self.name or "").encode("ascii")
        return mavlink.MAVLink_param_request_read_message(
            self.target_sysid, self.target_compid, pid, self.index
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._is_reply(msg, "PARAM_VALUE"):
            return []
        pid = param_id(msg.param_id)
        if (self.name is not None and pid == self.name) or (
            self.name is None and msg.param_index == self.index
        ):
            return self._finish(
                (pid, float(msg.param_value), int(msg.param_type), msg.param_index, msg.param_count)
            )
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.tries > self.retries:
            return self._give_up(
                f"no PARAM_VALUE for {self.name if self.name is not None else self.index} "
                f"from {self.target_sysid}/{self.target_compid} after {self.tries} tries "
                "(unknown parameter?)"
            )
        return self._resend(now_s, self._msg())


def _check_param_name(name: str) -> None:
    if not name or len(name) > 16 or not name.isascii() or not name.isprintable():
        raise ValueError(f"parameter name {name!r}: expected 1..16 printable ASCII characters")


class ParamSetTransaction(Transaction):
    """PARAM_SET until a PARAM_VALUE echoes the name with the value (float32-equal).

    A PARAM_VALUE of the name with another value may be a stale broadcast, so the wait goes
    on; if the retries run out after such an echo, the error names the value the vehicle kept.
    ``result`` is the echoed value.
    """

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        name: str,
        value: float,
        param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        _check_param_name(name)
        if not math.isfinite(value):
            raise ValueError(f"parameter {name}: value {value!r} is not finite")
        self.name = name
        self.value = float(value)
        self.param_type = int(param_type)
        self.tries = 0
        self.echoed: float | None = None
        self.what = f"PARAM_SET {name}"

    def _msg(self) -> Any:
        return mavlink.MAVLink_param_set_message(
            self.target_sysid,
            self.target_compid,
            self.name.encode("ascii"),
            self.value,
            self.param_type,
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._is_reply(msg, "PARAM_VALUE"):
            return []
        if param_id(msg.param_id) != self.name:
            return []
        echoed = float(msg.param_value)
        self.echoed = echoed
        if _f32(echoed) == _f32(self.value):
            return self._finish(echoed)
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.tries > self.retries:
            if self.echoed is not None:
                return self._fail(
                    ParamError(
                        f"{self.name} not set: vehicle kept {format_param_value(self.echoed)} "
                        f"(asked {format_param_value(self.value)})"
                    )
                )
            return self._give_up(
                f"no PARAM_VALUE echo for {self.name} from {self.target_sysid}/"
                f"{self.target_compid} after {self.tries} tries (unknown parameter?)"
            )
        return self._resend(now_s, self._msg())


@dataclasses.dataclass(frozen=True, slots=True)
class ParamEntry:
    """One parameter as listed: name, value, MAV_PARAM_TYPE and index."""

    name: str
    value: float
    param_type: int
    index: int


class ParamListTransaction(Transaction):
    """PARAM_REQUEST_LIST, then every index 0..count-1 from the PARAM_VALUE stream.

    When the stream has been quiet for ``gap_s``, missing indices are re-requested one by one
    with PARAM_REQUEST_READ (``param_index``), ``batch`` at a time, each up to
    ``index_retries`` times (default ``2 * retries``: a long list on a lossy link loses some
    index four times in a row too often, see bench/gcs_protocols.py). If no value arrives at
    all, the list request itself is re-sent ``retries`` times. ``result`` is a list of
    :class:`ParamEntry` in index order.
    """

    what = "PARAM_REQUEST_LIST"

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        timeout_s: float = 1.0,
        retries: int = 3,
        gap_s: float = 0.3,
        batch: int = 10,
        index_retries: int | None = None,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        self.index_retries = max(1, 2 * retries) if index_retries is None else index_retries
        self.gap_s = min(gap_s, timeout_s)
        self.batch = batch
        self.count: int | None = None
        self.entries: dict[int, ParamEntry] = {}
        self.index_tries: dict[int, int] = {}
        self.list_tries = 0
        self.last_rx = 0.0
        self.rerequested = 0

    def _list_msg(self) -> Any:
        return mavlink.MAVLink_param_request_list_message(self.target_sysid, self.target_compid)

    def start(self, now_s: float) -> list[Any]:
        self.list_tries = 1
        return self._send_timed(now_s, self._list_msg())

    def missing(self) -> list[int]:
        return [] if self.count is None else [i for i in range(self.count) if i not in self.entries]

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._is_reply(msg, "PARAM_VALUE"):
            return []
        count, index = int(msg.param_count), int(msg.param_index)
        if self.count is None:
            self.count = count
        self.last_rx = now_s
        self.deadline = now_s + self.gap_s
        if 0 <= index < self.count:
            self.entries[index] = ParamEntry(
                param_id(msg.param_id), float(msg.param_value), int(msg.param_type), index
            )
        if self.count is not None and len(self.entries) == self.count:
            ordered = [self.entries[i] for i in range(self.count)]
            return self._finish(ordered)
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.count is None:
            if self.list_tries > self.retries:
                return self._give_up(
                    f"no PARAM_VALUE from {self.target_sysid}/{self.target_compid} after "
                    f"{self.list_tries} PARAM_REQUEST_LIST"
                )
            self.list_tries += 1
            return self._send_timed(now_s, self._list_msg())
        missing = self.missing()
        exhausted = [i for i in missing if self.index_tries.get(i, 0) >= self.index_retries]
        if exhausted:
            return self._fail(
                ParamError(
                    f"parameter list incomplete: {len(missing)} of {self.count} missing after "
                    f"{self.index_retries} re-requests (indices {exhausted[:10]})"
                )
            )
        out = []
        for i in missing[: self.batch]:
            self.index_tries[i] = self.index_tries.get(i, 0) + 1
            self.rerequested += 1
            out.append(
                mavlink.MAVLink_param_request_read_message(
                    self.target_sysid, self.target_compid, b"", i
                )
            )
        return self._send_timed(now_s, *out)


class MissionUploadTransaction(Transaction):
    """MISSION_COUNT, then each MISSION_ITEM_INT the vehicle requests, until MISSION_ACK.

    MISSION_COUNT is re-sent while no request has come. Once items flow, the vehicle owns the
    re-requests (MAVLink mission protocol); we answer any request in range, again if asked
    again, and give up after ``retries`` silent timeouts. ``result`` is the item count.
    """

    what = "mission upload"

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        items: Sequence[MissionItem],
        timeout_s: float = 1.0,
        retries: int = 3,
        mission_type: int = 0,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        for i, item in enumerate(items):
            if item.seq != i:
                raise ValueError(f"mission item {i} has seq {item.seq}: items must be 0..n-1")
        self.items = list(items)
        self.mission_type = mission_type
        self.msgs = [item_to_msg(it, target_sysid, target_compid, mission_type) for it in items]
        self.requested: set[int] = set()
        self.tries = 0
        self.item_requests = 0

    def _count_msg(self) -> Any:
        return mavlink.MAVLink_mission_count_message(
            self.target_sysid, self.target_compid, len(self.items), self.mission_type
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._count_msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        kind = msg.get_type()
        if self.done or not self._from_target(msg):
            return []
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return []
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.items):
                return []
            self.requested.add(int(msg.seq))
            self.item_requests += 1
            self.tries = 0
            return self._send_timed(now_s, self.msgs[msg.seq])
        if kind == "MISSION_ACK":
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if len(self.requested) < len(self.items):
                    return self._fail(
                        MissionError(
                            f"vehicle accepted after {len(self.requested)} of "
                            f"{len(self.items)} items"
                        )
                    )
                return self._finish(len(self.items))
            why = mission_result_name(msg.type)
            return self._fail(MissionError(f"mission upload refused: {why}"))
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.tries > self.retries:
            where = (
                "no MISSION_REQUEST_INT after MISSION_COUNT"
                if not self.requested
                else f"vehicle stopped after requesting {len(self.requested)} of {len(self.items)}"
            )
            return self._give_up(f"mission upload timed out: {where}")
        if not self.requested:
            return self._resend(now_s, self._count_msg())
        if len(self.requested) == len(self.items):
            # All sent, no ACK: the ACK (or our last item) was lost; a vehicle answers a
            # repeated last item with its MISSION_ACK again.
            return self._resend(now_s, self.msgs[-1])
        return self._resend(now_s)  # the vehicle owns the item re-requests: just wait again


class MissionDownloadTransaction(Transaction):
    """MISSION_REQUEST_LIST, MISSION_COUNT, then MISSION_REQUEST_INT for each seq; ACK at the end.

    MISSION_REQUEST_LIST is re-sent up to ``retries`` times, each MISSION_REQUEST_INT up to
    ``item_retries`` (default ``2 * retries``) times. ``result`` is the list of
    :class:`MissionItem`.
    """

    what = "mission download"

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        timeout_s: float = 1.0,
        retries: int = 3,
        mission_type: int = 0,
        item_retries: int | None = None,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        self.item_retries = max(1, 2 * retries) if item_retries is None else item_retries
        self.mission_type = mission_type
        self.count: int | None = None
        self.items: list[MissionItem] = []
        self.tries = 0
        self.rerequests = 0

    def _list_msg(self) -> Any:
        return mavlink.MAVLink_mission_request_list_message(
            self.target_sysid, self.target_compid, self.mission_type
        )

    def _request_msg(self) -> Any:
        return mavlink.MAVLink_mission_request_int_message(
            self.target_sysid, self.target_compid, len(self.items), self.mission_type
        )

    def _ack_msg(self, result: int) -> Any:
        return mavlink.MAVLink_mission_ack_message(
            self.target_sysid, self.target_compid, result, self.mission_type
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._list_msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        kind = msg.get_type()
        if self.done or not self._from_target(msg):
            return []
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return []
        if kind == "MISSION_COUNT" and self.count is None:
            self.count = int(msg.count)
            if self.count == 0:
                self._finish([])
                return self._send_first(now_s, self._ack_msg(mavlink.MAV_MISSION_ACCEPTED))
            return self._send_first(now_s, self._request_msg())
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.count is not None:
            if msg.seq != len(self.items):
                return []  # a duplicate of one we have, or out of order: wait for ours
            try:
                self.items.append(item_from_msg(msg))
            except ValueError as exc:
                self._fail(MissionError(f"mission item {msg.seq} is invalid: {exc}"))
                return self._out([self._ack_msg(mavlink.MAV_MISSION_ERROR)])
            if len(self.items) == self.count:
                self._finish(list(self.items))
                return self._send_first(now_s, self._ack_msg(mavlink.MAV_MISSION_ACCEPTED))
            return self._send_first(now_s, self._request_msg())
        if kind == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
            why = mission_result_name(msg.type)
            return self._fail(MissionError(f"mission download refused: {why}"))
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.tries > (self.retries if self.count is None else self.item_retries):
            where = (
                "no MISSION_COUNT"
                if self.count is None
                else f"no MISSION_ITEM_INT {len(self.items)} of {self.count}"
            )
            return self._give_up(f"mission download timed out: {where}")
        self.rerequests += 1
        return self._resend(now_s, self._list_msg() if self.count is None else self._request_msg())


class MissionClearTransaction(Transaction):
    """MISSION_CLEAR_ALL until MISSION_ACK (re-sent on timeout)."""

    what = "mission clear"

    def __init__(
        self,
        target_sysid: int,
        target_compid: int,
        timeout_s: float = 1.0,
        retries: int = 3,
        mission_type: int = 0,
    ) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        self.mission_type = mission_type
        self.tries = 0

    def _msg(self) -> Any:
        return mavlink.MAVLink_mission_clear_all_message(
            self.target_sysid, self.target_compid, self.mission_type
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._is_reply(msg, "MISSION_ACK"):
            return []
        if msg.type == mavlink.MAV_MISSION_ACCEPTED:
            return self._finish(0)
        return self._fail(MissionError(f"mission clear refused: {mission_result_name(msg.type)}"))

    def on_tick(self, now_s: float) -> list[Any]:
        if not self._due(now_s):
            return []
        if self.tries > self.retries:
            return self._give_up(f"no MISSION_ACK to MISSION_CLEAR_ALL after {self.tries} tries")
        return self._resend(now_s, self._msg())


# --- fast receive ----------------------------------------------------------------------------

_Plan = tuple[Any, Any, int, Callable[[tuple[Any, ...]], list[Any]]]


def _arg_builder(cls: Any) -> Callable[[tuple[Any, ...]], Any]:
    """Wire-order unpacked values -> constructor arguments, as pymavlink's decode builds them.

    ``cls.orders[i]`` is the wire position of constructor field ``i``; ``cls.lengths`` are the
    wire-order array lengths (a ``char[n]`` is one bytes item, NULs stripped at the end).
    """
    lengths = list(cls.lengths)
    start = [sum(lengths[:k]) for k in range(len(lengths))]
    steps: list[tuple[int, int]] = [(start[o], lengths[o]) for o in cls.orders]
    chars = [i for i, (f, t) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True))
             if t == "char"]
    if len(steps) > 1 and all(n == 1 for _, n in steps):  # no arrays (a char[n] counts 1)
        pick = operator.itemgetter(*[tip for tip, _ in steps])
        if not chars:
            return pick  # scalars only: one C call

        def build_chars(t: tuple[Any, ...]) -> list[Any]:
            out = list(pick(t))
            for i in chars:
                out[i] = out[i].rstrip(b"\x00")
            return out

        return build_chars

    def build(t: tuple[Any, ...]) -> list[Any]:
        out: list[Any] = []
        for tip, n in steps:
            v = t[tip]
            if isinstance(v, bytes):
                out.append(v.rstrip(b"\x00"))
            elif n == 1:
                out.append(v)
            else:
                out.append(list(t[tip:tip + n]))
        return out

    return build


class FrameDecoder:
    """Datagram -> pymavlink message objects without pymavlink's byte-by-byte parser.

    Handles a datagram made only of unsigned MAVLink 2 frames of known ids with good CRCs
    (what the stack sends); :meth:`decode` returns None for anything else (MAVLink 1, signed,
    unknown id, bad CRC, truncated, stray bytes), and the caller hands that datagram to the
    full parser, which counts what is bad. A message is built as pymavlink's ``decode`` builds
    it (same constructor arguments, ``_msgbuf``, ``_payload``, ``_crc``, ``_header``) and
    also carries ``_gs_wire``, the payload unpacked in wire order, which the recorder turns
    into JSON without reading the attributes back.
    """

    def __init__(self) -> None:
        self._plans: dict[int, _Plan | None] = {}
        self.decoded = 0
        self.refused = 0

    def _plan(self, msgid: int) -> _Plan | None:
        cls = mavlink.mavlink_map.get(msgid)
        plan = None if cls is None else (cls, cls.unpacker, cls.unpacker.size, _arg_builder(cls))
        self._plans[msgid] = plan
        return plan

    def decode(self, data: bytes) -> list[Any] | None:
        """The messages of ``data``, or None when it needs the full parser."""
        frames = split_frames(data)
        if not frames:
            self.refused += 1
            return None
        out: list[Any] = []
        plans = self._plans
        try:
            for fr in frames:
                plan = plans[fr.msgid] if fr.msgid in plans else self._plan(fr.msgid)
                if plan is None or not crc_ok(data, fr):
                    self.refused += 1
                    return None
                cls, unpacker, size, build = plan
                i = fr.start
                mlen = data[i + 1]
                if mlen >= size:
                    t = unpacker.unpack_from(data, i + HEADER_LEN)
                else:  # MAVLink 2 trailing-zero truncation
                    t = unpacker.unpack(data[i + HEADER_LEN:i + HEADER_LEN + mlen]
                                        + bytes(size - mlen))
                m = cls(*build(t))
                buf = bytearray(data[i:fr.end])
                m._msgbuf = buf
                m._payload = buf[6:-2]  # as pymavlink's decode slices it
                m._crc = buf[-2] | buf[-1] << 8
                h = m._header  # pymavlink: MAVLink_header(id, 0, compat, len, seq, sys, comp)
                h.compat_flags, h.mlen, h.seq = data[i + 3], mlen, data[i + 4]
                h.srcSystem, h.srcComponent = fr.sysid, fr.compid
                m._gs_wire = t
                out.append(m)
        except Exception:  # a value a constructor refuses: let the full parser judge it
            self.refused += 1
            return None
        self.decoded += len(out)
        return out


# --- the client -------------------------------------------------------------------------------

Listener = Callable[[Any, int], object]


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
        Decode plain datagrams from the current peer with :class:`FrameDecoder` (the same
        messages as the link's pymavlink parser, at a fraction of the CPU); anything else,
        and every datagram on a signed link, still goes through :meth:`UdpLink.decode`.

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
        for fn in self.on_message:
            fn(msg, rx_ns)
        if self._active is not None and not self._active.done:
            for out in self._active.on_message(msg, now_s):
                self.send(out)

    def pump(self, timeout_s: float = 0.02) -> list[Any]:
        """Wait up to ``timeout_s`` for input, dispatch all of it, run periodic tasks."""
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
        """Every message waiting on the link (non-blocking), as :meth:`UdpLink.poll` gives them.

        With the fast decoder, a datagram from the current peer on an unsigned link is split
        and decoded by :class:`FrameDecoder`; everything else goes to the link's parser, which
        also counts bad input and adopts a new peer.
        """
        link, dec = self.link, self.decoder
        if dec is None or link.signing is not None:
            return link.poll()
        out: list[Any] = []
        stats = link.stats
        for data in link.recv_datagrams():
            msgs = dec.decode(data) if link.last_rx_addr == link.peer else None
            if msgs is None:
                out.extend(link.decode(data))
            else:
                stats.messages_in += len(msgs)
                out.extend(msgs)
        return out

    def run(self, txn: Transaction) -> Any:
        """Drive ``txn`` to its end; return its result or raise its error."""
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
            raise txn.error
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
        result = self.command_long(cmd, params, **kw)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(cmd, result)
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

    def position_ned(self) -> tuple[float, float, float] | None:
        """Latest LOCAL_POSITION_NED of the target (the autopilot's estimate, never the
        emulator's forwarded truth) as (north_m, east_m, alt_m)."""
        pos = self.state.get(self.target_sysid, self.target_compid, "LOCAL_POSITION_NED")
        return None if pos is None else (float(pos.x), float(pos.y), -float(pos.z))
