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
import hashlib
import random
import select
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from qball_common.signing import (
    NEW_STREAM_WINDOW_TICKS,
    SigningConfig,
    now_timestamp,
    read_timestamp,
    write_timestamp,
)

__all__ = ["Endpoint", "EndpointError", "LinkStats", "PortInUseError", "SigningConfig", "UdpLink",
           "LANE_PORTS", "PORT_LANE_ENV", "endpoint_arg", "free_port", "free_udp_port", "mavlink",
           "parse_endpoint", "port_lane", "worker_lane"]

_SCHEMES = ("udpin", "udpout")
MAX_DATAGRAM = 65535
# udpin: a new address takes over as the peer only with a valid frame, and only once the
# current peer has been silent this long (a stray or hostile datagram cannot hijack the link).
PEER_STALE_S = 0.5


class EndpointError(ValueError):
    """An endpoint string that is not ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``."""


class PortInUseError(EndpointError):
    """A ``udpin`` port that another socket already holds (the CLIs exit 2 with its text)."""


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
        raise EndpointError(
            f"endpoint {text!r}: expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14550")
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


def endpoint_arg(error: Callable[[str], Exception]) -> Callable[[str], str]:
    """A command-line check of an endpoint argument: the text when :func:`parse_endpoint`
    takes it, else ``error(reason)`` (the argument parser's own error type)."""

    def check(text: str) -> str:
        try:
            parse_endpoint(text)
        except EndpointError as exc:
            raise error(str(exc)) from None
        return text

    return check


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
    # MAVLink 2 signing (only with a key): frames rejected, by reason
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0
    signed_in: int = 0
    # frames from an address or (sysid, compid) that may not use this link: dropped
    rejected_foreign: int = 0

    @property
    def rejected_signing(self) -> int:
        """Every frame dropped by the signing rules."""
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay


class UdpLink:
    """One UDP socket carrying MAVLink 2, non-blocking.

    Parameters
    ----------
    endpoint : Endpoint or str
        Where to bind (``udpin``) or send (``udpout``).
    sysid, compid : int
        Our identity: the header of every message we send.
    signing : SigningConfig, optional
        MAVLink 2 signing: every frame we send is signed; a received frame is accepted only
        with a valid signature and a timestamp above its stream's last one (HEARTBEAT and
        RADIO_STATUS may come unsigned); rejections are counted in :attr:`stats`. The
        timestamp starts at ``max(stored + 1, now)`` and persists on close (and every second).

    Nothing happens until :meth:`open`; use it as a context manager so the socket closes.
    """

    def __init__(self, endpoint: Endpoint | str, sysid: int, compid: int,
                 signing: SigningConfig | None = None) -> None:
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self.sysid = sysid
        self.compid = compid
        self.stats = LinkStats()
        self.peer: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self._poller: Any = None  # select.poll of the socket, while open
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        from qball_common.mavraw import FastEncoder  # (mavraw imports this module)

        self._enc = FastEncoder(self.mav)
        self.signing: SigningConfig | None = None
        self._floor_ts = 0
        self._sig_fail: str | None = None
        self._next_ts_save = 0.0
        self._rx_addr: tuple[str, int] | None = None
        self._peer_rx_s = 0.0
        # Sender of the datagram recv_datagrams() yielded last (compare with ``peer`` after
        # decode() to know whether it came from the current peer).
        self.last_rx_addr: tuple[str, int] | None = None
        if signing is not None:
            self.set_signing(signing)

    # -- signing ---------------------------------------------------------------------------
    def set_signing(self, signing: SigningConfig | None, initial_timestamp: int = 0) -> None:
        """Start (or, with None, stop) signing on this link; callable while open."""
        if self.signing is not None:
            self.save_timestamp()
        sg = self.mav.signing
        self.signing = signing
        if signing is None:
            sg.secret_key = None
            sg.sign_outgoing = False
            sg.allow_unsigned_callback = None
            sg.stream_timestamps = {}
            return
        stored = read_timestamp(signing.timestamp_path)
        now = now_timestamp()
        # Frames signed or accepted before a restart sit at or below max(stored, now): replays.
        self._floor_ts = max(stored, now)
        sg.secret_key = signing.key
        sg.link_id = signing.link_id
        sg.timestamp = max(stored + 1, now, int(initial_timestamp))
        sg.sign_outgoing = True
        sg.stream_timestamps = {}
        sg.allow_unsigned_callback = self._allow_unsigned
        # pymavlink records a stream's timestamp before it checks the signature, so one forged
        # frame with a huge timestamp would lock the stream out: check the signature first.
        self.mav.check_signature = self._check_signature

    def _check_signature(self, msgbuf: bytearray, src_sys: int, src_comp: int) -> bool:
        sg = self.mav.signing
        key = sg.secret_key
        h = hashlib.sha256()
        h.update(key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            self._sig_fail = "bad"
            return False
        ts = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (msgbuf[-13], src_sys, src_comp)
        last = sg.stream_timestamps.get(stream)
        if last is not None:
            if ts <= last:
                self._sig_fail = "replay"
                return False
        elif ts <= self._floor_ts or ts + NEW_STREAM_WINDOW_TICKS < sg.timestamp:
            self._sig_fail = "replay"  # older than our restart or a minute behind our clock
            return False
        sg.stream_timestamps[stream] = ts
        sg.timestamp = max(sg.timestamp, ts)
        self.stats.signed_in += 1
        return True

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        assert self.signing is not None
        reason, self._sig_fail = self._sig_fail, None
        if msg_id in self.signing.allow_unsigned_ids:
            return True
        if reason == "bad":
            self.stats.rejected_bad_signature += 1
        elif reason == "replay":
            self.stats.rejected_replay += 1
        else:
            self.stats.rejected_unsigned += 1
        return False

    def save_timestamp(self) -> None:
        """Persist the signing timestamp (``FILE.ts``) so a restart starts above it."""
        if self.signing is not None:
            write_timestamp(self.signing.timestamp_path, self.mav.signing.timestamp)

    def _maybe_save_timestamp(self) -> None:
        now = time.monotonic()
        if now >= self._next_ts_save:
            self._next_ts_save = now + 1.0
            self.save_timestamp()

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> UdpLink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        if self.endpoint.scheme == "udpin":
            # No SO_REUSEADDR: on Linux it lets a second UDP socket bind the same port and take
            # its unicast datagrams (a gcs port typo stole the autopilot's motor frames).
            try:
                sock.bind((self.endpoint.host, self.endpoint.port))
            except OSError as exc:
                sock.close()
                if exc.errno == errno.EADDRINUSE:
                    raise PortInUseError(
                        f"port {self.endpoint.port} in use by another program (udpin:"
                        f"{self.endpoint.host}:{self.endpoint.port}; is the emulator, onboard "
                        "or another gcs on it?)") from None
                raise
        else:
            sock.bind(("0.0.0.0" if self.endpoint.host != "127.0.0.1" else "127.0.0.1", 0))
            self.peer = (self.endpoint.host, self.endpoint.port)
        sock.setblocking(False)
        self._sock = sock
        self._poller = select.poll()  # registered once: wait() is called every frame
        self._poller.register(sock.fileno(), select.POLLIN)
        return self

    def close(self) -> None:
        self.save_timestamp()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            self._poller = None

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
        assert self._poller is not None, "link not open"
        return bool(self._poller.poll(max(0.0, timeout_s) * 1000.0))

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
            self.last_rx_addr = addr
            if self.endpoint.scheme == "udpin":
                if addr == self.peer or self.peer is None:
                    self.peer = addr
                    self._peer_rx_s = time.monotonic()
                    self._rx_addr = None
                else:
                    self._rx_addr = addr  # candidate: decode() adopts it if valid and stale
            yield data

    def decode(self, data: bytes) -> list[Any]:
        """Decode one datagram into valid messages; bad bytes are counted, not raised."""
        rejected_before = self.stats.rejected_signing
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed payloads despite robust mode
            self.stats.bad_datagrams += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return []
        good = []
        # Signing rejections surface as BAD_DATA too; they are counted on their own.
        sig_rejects = self.stats.rejected_signing - rejected_before
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                if sig_rejects > 0:
                    sig_rejects -= 1
                else:
                    self.stats.bad_frames += 1
            else:
                good.append(msg)
        if self.signing is not None:
            self._maybe_save_timestamp()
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
        cand, self._rx_addr = self._rx_addr, None
        if good and cand is not None and time.monotonic() - self._peer_rx_s > PEER_STALE_S:
            self.peer = cand
            self._peer_rx_s = time.monotonic()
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
        if self.signing is not None:
            # The timestamp follows the wall clock, so a peer that restarts accepts us.
            mav.signing.timestamp = max(mav.signing.timestamp, now_timestamp())
            self._maybe_save_timestamp()
        saved = (mav.srcSystem, mav.srcComponent)
        if as_sysid is not None:
            mav.srcSystem = as_sysid
        if as_compid is not None:
            mav.srcComponent = as_compid
        try:
            # unsigned: the fast packer (same bytes; it advances seq); signed: pymavlink adds
            # the signature
            if self.signing is None:
                buf = self._enc.encode_msg(msg)
            else:
                buf = msg.pack(mav)
                mav.seq = (mav.seq + 1) % 256
        finally:
            mav.srcSystem, mav.srcComponent = saved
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
        """Send a received message on unchanged (its own header, seq and CRC).

        On a signed link the message is re-packed under its own source ids and signed with
        our key (an unsigned frame would be rejected by the peer).
        """
        if self.signing is not None:
            try:
                return self.send(msg, as_sysid=msg.get_srcSystem(),
                                 as_compid=msg.get_srcComponent())
            except Exception:  # a message pymavlink cannot re-pack (unknown id): dropped
                self.stats.send_errors += 1
                return False
        return self.send_bytes(bytes(msg.get_msgbuf()))


# Processes that pick free ports side by side (a parallel test session's workers, say) can
# each be given a lane, "k/n": their ports are then the ones with port % n == k, so no two of
# them can pick the same port in the moment between the pick and a child's bind. A lane's ports
# are drawn at random from LANE_PORTS, below Linux's default ephemeral range (32768-60999), where
# the kernel does not hand one out on its own unless ip_local_port_range was lowered (its own
# bind(0) pick cannot be filtered into lanes: it gives TCP odd-numbered ports).
PORT_LANE_ENV = "QBALL_PORT_LANE"
LANE_PORTS = range(10240, 32768)
_RECENT = 64  # ports this process handed out lately and does not hand out again
_MAX_LANES = len(LANE_PORTS) // (2 * _RECENT)  # a lane keeps twice that many ports
_recent: list[int] = []


def port_lane(value: str | None = None) -> tuple[int, int] | None:
    """(k, n) of ``QBALL_PORT_LANE`` (or ``value``), None when unset; a malformed lane raises
    ValueError naming the variable."""
    raw = os.environ.get(PORT_LANE_ENV) if value is None else value
    if not raw:
        return None
    try:
        k_s, n_s = raw.split("/")
        k, n = int(k_s), int(n_s)
    except ValueError:
        k, n = -1, 0
    if not 0 <= k < n <= _MAX_LANES:
        raise ValueError(f"{PORT_LANE_ENV}={raw!r}: expected k/n with 0 <= k < n <= "
                         f"{_MAX_LANES}, e.g. 0/2")
    return k, n


def worker_lane(index: int, count: int, outer: str | None = None) -> str:
    """The lane of worker ``index`` of ``count`` (a replacement worker's index wraps), nested
    in ``outer`` (a lane the whole session was given) so that sessions stay apart too."""
    k, n = (port_lane(outer) if outer else None) or (0, 1)
    lane = f"{k + n * (index % count)}/{n * count}"
    port_lane(lane)  # too many lanes for LANE_PORTS: said here, not at the first pick
    return lane


def free_port(kind: int = socket.SOCK_DGRAM, host: str = "127.0.0.1") -> int:
    """A port of ``kind`` (UDP or TCP) free on ``host`` right now: the kernel's pick, or with a
    lane (``QBALL_PORT_LANE``) a random free port of the lane in :data:`LANE_PORTS`, never one
    of the last ones this process handed out (a caller picks two before either is bound)."""
    lane = port_lane()
    if lane is None:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, 0))
            return int(s.getsockname()[1])
    k, n = lane
    first = LANE_PORTS.start + (k - LANE_PORTS.start) % n
    for _ in range(1000):
        port = random.randrange(first, LANE_PORTS.stop, n)
        if port in _recent:
            continue
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((host, port))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    continue  # taken: another one
                raise
        _recent.append(port)
        del _recent[:-_RECENT]
        return port
    raise OSError(f"no free port in lane {k}/{n} of {LANE_PORTS.start}-{LANE_PORTS.stop - 1} "
                  f"on {host}")


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free on ``host`` right now (for tests and scenario runs)."""
    return free_port(socket.SOCK_DGRAM, host)
