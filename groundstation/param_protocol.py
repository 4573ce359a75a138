"""The PARAM protocol, ground side: read, set (verified by the echo) and list transactions."""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

from groundstation.protocol import ParamError, Transaction
from qball_common.ids import param_id
from qball_common.link import mavlink

__all__ = ["ParamEntry", "ParamListTransaction", "ParamReadTransaction", "ParamSetTransaction",
           "format_param_value"]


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

    def on_text(self, compid: int, text: str) -> None:
        """A STATUSTEXT of the target's system: a refusal of this name after a different echo
        ends the exchange at once with the vehicle's reason (no more retries)."""
        if self.done or compid != self.target_compid or self.echoed is None:
            return
        if "refused" in text and self.name in text:
            self._fail(ParamError(f"{self.name} not set: {text}"))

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
        self.index_retries = self._per_item(index_retries)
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
