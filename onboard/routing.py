"""The router between the links (an edge module): which ground message goes to the emulator,
to the core, or to both, and the ground link that batches its sends into few datagrams.

Ground messages for the emulator's component (compid 25) pass through to it; SETUP_SIGNING never
does (it carries the key); a broadcast PARAM_REQUEST_LIST goes to both components.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from qball_common.ids import SIM_COMPID, VEHICLE_SYSID
from qball_common.link import UdpLink

GROUND_DATAGRAM_BYTES = 1400  # batched ground output per datagram (fits an Ethernet MTU)
BROADCAST_TO_BOTH = ("PARAM_REQUEST_LIST",)  # broadcasts both components answer


@dataclasses.dataclass(frozen=True, slots=True)
class Route:
    to_core: bool
    to_sim: bool


def route_ground(msg: Any, gcs_sysid: int) -> Route:
    """Where one ground message goes. A stranger's message for the emulator goes to the core
    only, which refuses and counts it; the emulator's heartbeats reach the core too."""
    t = msg.get_type()
    if t == "SETUP_SIGNING":
        return Route(True, False)
    tc = getattr(msg, "target_component", None)  # pymavlink messages without one: None
    ts = getattr(msg, "target_system", None)
    if tc == SIM_COMPID and ts in (VEHICLE_SYSID, 0):
        if msg.get_srcSystem() != gcs_sysid:
            return Route(True, False)
        return Route(t == "HEARTBEAT", True)
    return Route(True, tc == 0 and t in BROADCAST_TO_BOTH)


class GroundLink(UdpLink):
    """A ground link whose sends can be held while ``corked`` and go out at :meth:`flush`
    as few datagrams (frames concatenated, each datagram at most ``GROUND_DATAGRAM_BYTES``)."""

    def __init__(self, *args: Any, truth: bool = True, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.truth = truth  # False: a stock ground station's link, no emulator truth on it
        self.corked = False
        self._out = bytearray()

    def send_bytes(self, buf: bytes) -> bool:
        if not self.corked:
            return super().send_bytes(buf)
        if self._sock is None or self.peer is None:
            return False
        if self._out and len(self._out) + len(buf) > GROUND_DATAGRAM_BYTES:
            self.flush()
        self._out += buf
        self.stats.messages_out += 1
        return True

    def send_all(self, msgs: list[Any]) -> None:
        """:meth:`send` each message (same bytes, same sequence numbers); unsigned and corked,
        packed straight into the held datagram (the telemetry of every tick goes here)."""
        if self.signing is not None or not self.corked or self._sock is None or \
                self.peer is None:
            for msg in msgs:
                self.send(msg)
            return
        enc = self._enc.encode_msg
        out = self._out
        for msg in msgs:
            buf = enc(msg)
            if out and len(out) + len(buf) > GROUND_DATAGRAM_BYTES:
                self.flush()
                out = self._out
            out += buf
        self.stats.messages_out += len(msgs)

    def flush(self) -> None:
        """Send what is held (one datagram per ``GROUND_DATAGRAM_BYTES``)."""
        if not self._out:
            return
        data, self._out = bytes(self._out), bytearray()
        if self._sock is None or self.peer is None:
            return
        try:
            self._sock.sendto(data, self.peer)
        except OSError:
            self.stats.send_errors += 1
