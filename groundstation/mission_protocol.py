"""The mission protocol, ground side: upload, download and clear transactions, and the
conversion between :class:`~groundstation.missions.MissionItem` and MISSION_ITEM_INT (through
the shared codec :mod:`qball_common.mission_items`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from groundstation.missions import MissionItem
from groundstation.param_protocol import format_param_value
from groundstation.protocol import MissionError, Transaction, mission_result_name
from qball_common.link import mavlink
from qball_common.mission_items import WireItem, decode_item, encode_item

__all__ = ["MissionClearTransaction", "MissionDownloadTransaction", "MissionUploadTransaction",
           "item_from_msg", "item_to_msg"]


def item_to_msg(
    item: MissionItem, target_sysid: int, target_compid: int, mission_type: int = 0
) -> Any:
    """The MISSION_ITEM_INT of ``item`` (x/y scaled to int32 per the frame)."""
    wire = WireItem(item.seq, item.frame, item.command, item.current, item.autocontinue,
                    item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                    mission_type)
    try:
        return encode_item(wire, target_sysid, target_compid)
    except ValueError as exc:  # x or y beyond int32
        raise MissionError(str(exc)) from None


def item_from_msg(msg: Any) -> MissionItem:
    """A :class:`MissionItem` from a received MISSION_ITEM_INT (or legacy MISSION_ITEM)."""
    w = decode_item(msg)
    return MissionItem(
        seq=w.seq,
        frame=w.frame,
        command=w.command,
        current=min(1, w.current),
        autocontinue=min(1, w.autocontinue),
        param1=_short(w.param1),
        param2=_short(w.param2),
        param3=_short(w.param3),
        param4=_short(w.param4),
        x=w.x,
        y=w.y,
        z=_short(w.z) if math.isfinite(w.z) else 0.0,
    )


def _short(value: float) -> float:
    """A float32 from the wire as the shortest decimal that maps to it (-0.8, not -0.80000001)."""
    value = float(value)
    return float(format_param_value(value)) if math.isfinite(value) else value


class _MissionTransaction(Transaction):
    """What the three mission exchanges share: one ``mission_type``, replies from the target."""

    def __init__(self, target_sysid: int, target_compid: int, timeout_s: float = 1.0,
                 retries: int = 3, mission_type: int = 0) -> None:
        super().__init__(target_sysid, target_compid, timeout_s, retries)
        self.mission_type = mission_type
        self.tries = 0

    def _ours(self, msg: Any) -> bool:
        """``msg`` is a MISSION_* message from the target about our mission type, and the
        exchange is running (the type first: the flight's other messages are not read)."""
        return not self.done and msg.get_type().startswith("MISSION_") and (
            self._from_target(msg)) and getattr(msg, "mission_type", 0) == self.mission_type


class MissionUploadTransaction(_MissionTransaction):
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
        super().__init__(target_sysid, target_compid, timeout_s, retries, mission_type)
        for i, item in enumerate(items):
            if item.seq != i:
                raise ValueError(f"mission item {i} has seq {item.seq}: items must be 0..n-1")
        self.items = list(items)
        self.msgs = [item_to_msg(it, target_sysid, target_compid, mission_type) for it in items]
        self.requested: set[int] = set()
        self.item_requests = 0

    def _count_msg(self) -> Any:
        return mavlink.MAVLink_mission_count_message(
            self.target_sysid, self.target_compid, len(self.items), self.mission_type
        )

    def start(self, now_s: float) -> list[Any]:
        return self._send_first(now_s, self._count_msg())

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if not self._ours(msg):
            return []
        kind = msg.get_type()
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


class MissionDownloadTransaction(_MissionTransaction):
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
        super().__init__(target_sysid, target_compid, timeout_s, retries, mission_type)
        self.item_retries = self._per_item(item_retries)
        self.count: int | None = None
        self.items: list[MissionItem] = []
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
        if not self._ours(msg):
            return []
        kind = msg.get_type()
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


class MissionClearTransaction(_MissionTransaction):
    """MISSION_CLEAR_ALL until MISSION_ACK (re-sent on timeout)."""

    what = "mission clear"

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
