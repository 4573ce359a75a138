"""MAVLink 2 over UDP: strict endpoint parsing and one non-blocking datagram link.

Every program of the stack talks through :class:`UdpLink`. It owns one socket and one
pymavlink codec; :meth:`UdpLink.poll` returns every message in the datagrams that are
waiting, so each process has exactly one reader per link that dispatches by type.
Malformed datagrams are counted in :attr:`UdpLink.stats`, never raised.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import dataclasses
import errno
import select
import socket
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["Endpoint", "EndpointError", "LinkStats", "UdpLink", "mavlink", "parse_endpoint"]

_SCHEMES = ("udpin", "udpout")
MAX_DATAGRAM = 65535


class EndpointError(ValueError):
    """An endpoint string that is not ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``."""


@dataclasses.dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed endpoint.

    ``udpin`` binds HOST:PORT and answers whoever sent last; ``udpout`` sends to HOST:PORT
    from an ephemeral port and receives the replies.
    """

    scheme: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` strictly.

    Unknown schemes, missing parts, ports outside 0..65535 and names that do not resolve
    raise :class:`EndpointError` with a message naming the problem (pymavlink would fall
    through to opening a serial port on a typo; we refuse instead).
    """
    parts = text.strip().split(":")
    if len(parts) != 3:
        raise EndpointError(f"endpoint {text!r}: expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14550")
    scheme, host, port_text = parts
    if scheme not in _SCHEMES:
        raise EndpointError(f"endpoint {text!r}: unknown scheme {scheme!r} (use udpin or udpout)")
    if not host:
        raise EndpointError(f"endpoint {text!r}: empty host")
    if not port_text.isdigit():
        raise EndpointError(f"endpoint {text!r}: port {port_text!r} is not a number")
    port = int(port_text)
    if not 0 <= port <= 65535:
        raise EndpointError(f"endpoint {text!r}: port {port} outside 0..65535")
    if scheme == "udpout" and port == 0:
        raise EndpointError(f"endpoint {text!r}: udpout needs a destination port")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise EndpointError(f"endpoint {text!r}: host {host!r} does not resolve ({exc})") from exc
    return Endpoint(scheme, host, port)


@dataclasses.dataclass(slots=True)
class LinkStats:
    """Counters of one link; ``bad_*`` count input that was dropped."""

    datagrams_in: int = 0
    messages_in: int = 0
    messages_out: int = 0
    bad_datagrams: int = 0
    bad_frames: int = 0
    send_errors: int = 0
    last_rx_monotonic: float = 0.0


class UdpLink:
    """One UDP socket carrying MAVLink 2, non-blocking.

    Parameters
    ----------
    endpoint : Endpoint or str
        Where to bind (``udpin``) or send (``udpout``).
    sysid, compid : int
        Our identity: the header of every message we send.
    signing : optional
        Reserved for MAVLink 2 signing (see issue 7).

    Nothing happens until :meth:`open`; use it as a context manager so the socket closes.
    """

    def __init__(self, endpoint: Endpoint | str, sysid: int, compid: int) -> None:
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self.sysid = sysid
        self.compid = compid
        self.stats = LinkStats()
        self.peer: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> UdpLink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        if self.endpoint.scheme == "udpin":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.endpoint.host, self.endpoint.port))
        else:
            sock.bind(("0.0.0.0" if self.endpoint.host != "127.0.0.1" else "127.0.0.1", 0))
            self.peer = (self.endpoint.host, self.endpoint.port)
        sock.setblocking(False)
        self._sock = sock
        return self

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpLink:
        return self.open() if self._sock is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_port(self) -> int:
        assert self._sock is not None, "link not open"
        return int(self._sock.getsockname()[1])

    def fileno(self) -> int:
        assert self._sock is not None, "link not open"
        return self._sock.fileno()

    # -- receive ---------------------------------------------------------------------------
    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for a datagram; True if one is waiting."""
        assert self._sock is not None, "link not open"
        ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        return bool(ready)

    def recv_datagrams(self, max_count: int = 10_000) -> Iterator[bytes]:
        assert self._sock is not None, "link not open"
        for _ in range(max_count):
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                return
            except OSError as exc:  # ICMP port unreachable from a dead peer, on Linux
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                    continue
                raise
            self.stats.datagrams_in += 1
            if self.endpoint.scheme == "udpin":
                self.peer = addr
            yield data

    def decode(self, data: bytes) -> list[Any]:
        """Decode one datagram into valid messages; bad bytes are counted, not raised."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed payloads despite robust mode
            self.stats.bad_datagrams += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return []
        good = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
            else:
                good.append(msg)
        if not msgs and data:
            # Bytes that never formed a frame: keep the parser from holding a partial frame
            # that would swallow the next valid datagram.
            if self.mav.buf_len() > 0 and len(data) > 0 and data[0] not in (0xFD, 0xFE):
                self.stats.bad_datagrams += 1
        # A datagram carries whole frames: drop any tail so the next datagram parses clean.
        if self.mav.buf_len() > 0:
            self.stats.bad_datagrams += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
        self.stats.messages_in += len(good)
        return good

    def poll(self, max_datagrams: int = 10_000) -> list[Any]:
        """Every valid message waiting on the socket, in arrival order (non-blocking)."""
        out: list[Any] = []
        for data in self.recv_datagrams(max_datagrams):
            out.extend(self.decode(data))
        return out

    # -- send ------------------------------------------------------------------------------
    def send(self, msg: Any, *, as_sysid: int | None = None, as_compid: int | None = None) -> bool:
        """Pack and send one message with our identity (or ``as_*`` when routing for another).

        Returns False when there is no peer yet or the socket refused.
        """
        mav = self.mav
        saved = (mav.srcSystem, mav.srcComponent)
        if as_sysid is not None:
            mav.srcSystem = as_sysid
        if as_compid is not None:
            mav.srcComponent = as_compid
        try:
            buf = msg.pack(mav)
        finally:
            mav.srcSystem, mav.srcComponent = saved
        mav.seq = (mav.seq + 1) % 256
        return self.send_bytes(buf)

    def send_bytes(self, buf: bytes) -> bool:
        if self._sock is None or self.peer is None:
            return False
        try:
            self._sock.sendto(buf, self.peer)
        except OSError:
            self.stats.send_errors += 1
            return False
        self.stats.messages_out += 1
        return True

    def forward(self, msg: Any) -> bool:
        """Send a received message on unchanged (its own header, seq and CRC)."""
        return self.send_bytes(bytes(msg.get_msgbuf()))


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free on ``host`` right now (for tests and scenario runs)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
