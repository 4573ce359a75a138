"""COMMAND_LONG and its COMMAND_ACK as a :class:`~groundstation.protocol.Transaction`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from groundstation.protocol import Transaction, command_name
from qball_common.link import mavlink

__all__ = ["CommandTransaction"]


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
