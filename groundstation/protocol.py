"""The ground station's protocol exchanges: their errors and the :class:`Transaction` base.

Each protocol exchange (command/ack in :mod:`~groundstation.command_protocol`, parameter
read/set/list in :mod:`~groundstation.param_protocol`, mission upload/download/clear in
:mod:`~groundstation.mission_protocol`) is a small :class:`Transaction`: ``start(now)``,
``on_message(msg, now)`` and ``on_tick(now)`` each return the messages to send, and the
transaction says when it is ``done`` and with what ``result`` or ``error``. They hold no socket
and no clock, so unit tests drive them with pymavlink's codec alone;
:class:`~groundstation.client.GroundClient` runs them on a link.

Retries follow the MAVLink conventions: COMMAND_LONG re-sent with ``confirmation`` + 1,
PARAM_SET / PARAM_REQUEST_READ re-sent, missing PARAM_VALUE indices re-requested by index,
MISSION_COUNT / MISSION_REQUEST_LIST / MISSION_REQUEST_INT re-sent on timeout.
"""

from __future__ import annotations

import abc
import math
from typing import Any

from qball_common.link import mavlink

__all__ = ["ClientError", "ClientTimeout", "CommandRefused", "MissionError", "ParamError",
           "Transaction", "command_name", "mission_result_name", "result_name"]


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

    def _per_item(self, given: int | None) -> int:
        """Tries of one item of a list exchange: ``given``, by default ``2 * retries`` (a long
        list on a lossy link loses some item four times in a row too often)."""
        return max(1, 2 * self.retries) if given is None else given

    def _give_up(self, text: str) -> list[Any]:
        return self._fail(ClientTimeout(text))

    @abc.abstractmethod
    def start(self, now_s: float) -> list[Any]:
        """The first messages of the exchange."""

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        return []
