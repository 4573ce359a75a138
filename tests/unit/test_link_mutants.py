"""Signing, replay and peer rules that `make mutate` (tools/mutate.py) found no test for.

Each test pins a number or a behaviour of ``qball_common.signing`` or ``UdpLink`` that a
one-token change of the code would alter; the mutants each one kills are named in its
docstring. ``UdpLink.decode`` needs no socket, so most of these feed it bytes directly.
"""

from __future__ import annotations

import os
import socket
import stat
import time
from pathlib import Path

import pytest

import qball_common.link as link_mod
from qball_common.link import UdpLink, free_udp_port, mavlink
from qball_common.signing import (
    NEW_STREAM_WINDOW_TICKS,
    SIGNING_EPOCH_UNIX_S,
    SigningConfig,
    SigningKeyError,
    generate_key_file,
    load_key,
    now_timestamp,
    read_timestamp,
    sign_frame,
    ts_path,
    write_timestamp,
)

KEY = bytes(range(32))


def _cmd(i: int) -> mavlink.MAVLink_command_long_message:
    return mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1.0, 0, 0, 0, 0, 0, float(i))


def _packer(key: bytes | None = KEY, timestamp: int | None = None, link_id: int = 0,
            sysid: int = 255) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = now_timestamp() if timestamp is None else timestamp
        mav.signing.sign_outgoing = True
    return mav


def _rx(tmp_path: Path | None = None, stored: int | None = None) -> UdpLink:
    """A signed receiver that is never opened (decode() needs no socket)."""
    ts_file = None
    if tmp_path is not None:
        ts_file = tmp_path / "k.key.ts"
        if stored is not None:
            ts_file.write_text(f"{stored}\n")
    return UdpLink("udpin:127.0.0.1:0", 1, 1, signing=SigningConfig(KEY, 0, ts_file))


# -- qball_common.signing ------------------------------------------------------------------------
def test_now_timestamp_counts_10_us_ticks_from_2015_and_never_below_zero() -> None:
    """Kills ``max(0, ...)`` 0 -> 1 and the tick arithmetic."""
    assert now_timestamp(SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    assert now_timestamp(SIGNING_EPOCH_UNIX_S - 10.0) == 0
    assert abs(now_timestamp() - (time.time() - SIGNING_EPOCH_UNIX_S) * 1e5) < 1e5


def test_sign_frame_equals_pymavlink_signature_block() -> None:
    """An independent signer (pymavlink) gives the same 13 bytes: kills every sign_frame mutant
    (link id mask, timestamp width, hash input, digest length, the return)."""
    ts = 0x0102_0304_0506
    for link_id in (0, 7, 255):
        frame = _cmd(3).pack(_packer(KEY, ts, link_id))
        assert sign_frame(KEY, frame[:-13], link_id, ts) == frame[-13:]


def test_load_key_names_a_directory_and_an_unreadable_file(tmp_path: Path) -> None:
    """Kills the two ``raise -> pass`` in load_key (not a regular file; cannot read)."""
    d = tmp_path / "dir.key"
    d.mkdir(mode=0o700)
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_key(d)
    bad = tmp_path / "latin.key"
    bad.write_bytes(b"\xe9" * 64 + b"\n")
    os.chmod(bad, 0o600)
    with pytest.raises(SigningKeyError, match=r"cannot read \(UnicodeDecodeError\)"):
        load_key(bad)


def test_read_timestamp_trusts_only_short_digit_strings(tmp_path: Path) -> None:
    """Kills 0 -> 1 on each fallback, ``and -> or`` and the 20-digit bound (< 20, not <= 20)."""
    p = tmp_path / "k.ts"
    assert read_timestamp(None) == 0
    assert read_timestamp(p) == 0  # absent
    for text, want in (("12345\n", 12345), ("9" * 19, int("9" * 19)), ("1" * 20, 0),
                       ("-5", 0), ("12a", 0), ("", 0)):
        p.write_text(text)
        assert read_timestamp(p) == want, text
    p.write_bytes(b"\xff\xfe")
    assert read_timestamp(p) == 0  # not ASCII


def test_write_timestamp_keeps_the_maximum_mode_0600_and_none_is_a_no_op(tmp_path: Path) -> None:
    """Kills ``return -> pass`` for a None path and the file mode 0o600 -> 0o601."""
    write_timestamp(None, 5)  # a None path writes nothing (and does not raise)
    p = tmp_path / "k.ts"
    write_timestamp(p, 500)
    write_timestamp(p, 300)  # never down
    assert p.read_text() == "500\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert [x.name for x in tmp_path.iterdir()] == ["k.ts"]  # no temporary left


def test_generate_key_file_starts_a_new_timestamp_history(tmp_path: Path) -> None:
    """A regenerated key drops the old key's FILE.ts (``overwrite`` path)."""
    k = generate_key_file(tmp_path / "a.key")
    ts_path(k).write_text("999\n")
    generate_key_file(k, overwrite=True)
    assert not ts_path(k).exists()
    assert stat.S_IMODE(k.stat().st_mode) == 0o600


def test_signing_config_bounds() -> None:
    """Kills ``or -> and`` on the key check, both raises, and the 0..255 link id bounds."""
    for key in (KEY[:31], bytearray(KEY), KEY + b"x"):
        with pytest.raises(ValueError, match="key: must be 32 bytes"):
            SigningConfig(key)  # type: ignore[arg-type]
    assert SigningConfig(KEY, 0).link_id == 0 and SigningConfig(KEY, 255).link_id == 255
    for bad in (-1, 256):
        with pytest.raises(ValueError, match=f"link_id = {bad}: must be in 0..255"):
            SigningConfig(KEY, bad)


# -- UdpLink: a fake socket and a fake clock ------------------------------------------------------
class FakeClock:
    """Stands in for the ``time`` module inside qball_common.link (only monotonic() is used)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def monotonic(self) -> float:
        return self.t


class FakeSock:
    """recvfrom() returns the queued (data, addr) pairs or raises the queued exceptions."""

    def __init__(self) -> None:
        self.items: list[object] = []

    def recvfrom(self, _n: int) -> tuple[bytes, tuple[str, int]]:
        if not self.items:
            raise BlockingIOError
        x = self.items.pop(0)
        if isinstance(x, BaseException):
            raise x
        return x  # type: ignore[return-value]


@pytest.fixture()
def clock(monkeypatch: pytest.MonkeyPatch) -> FakeClock:
    c = FakeClock()
    monkeypatch.setattr(link_mod, "time", c)
    return c


A, B, C = ("10.0.0.1", 5001), ("10.0.0.2", 5002), ("10.0.0.3", 5003)
HB = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_packer(None))


def _udpin() -> tuple[UdpLink, FakeSock]:
    link = UdpLink("udpin:127.0.0.1:0", 1, 1)
    sock = FakeSock()
    link._sock = sock  # type: ignore[assignment]
    return link, sock


def _from(link: UdpLink, sock: FakeSock, addr: tuple[str, int], data: bytes = HB) -> list[object]:
    sock.items.append((data, addr))
    return link.poll()


def test_udpin_peer_changes_only_to_a_valid_sender_after_half_a_second_of_silence(
        clock: FakeClock) -> None:
    """Kills the peer rules: ``addr == peer`` / ``peer is None`` / ``or`` in recv_datagrams,
    the refresh of the peer's time, the candidate, and in decode ``cand is not None``, the
    staleness sign and bound (> 0.5 s, not >=), the adoption and its time stamp."""
    link, sock = _udpin()
    assert len(_from(link, sock, A)) == 1 and link.peer == A and link.last_rx_addr == A
    clock.t = 100.1
    assert len(_from(link, sock, B)) == 1  # decoded, but the peer stays
    assert link.peer == A and link.last_rx_addr == B
    for t in (100.3, 100.5):  # the peer keeps talking
        clock.t = t
        _from(link, sock, A)
    clock.t = 100.7  # 0.6 s after the first frame, 0.2 s after the last one
    _from(link, sock, B)
    assert link.peer == A
    clock.t = 101.0  # exactly 0.5 s of silence: not yet
    _from(link, sock, B)
    assert link.peer == A
    clock.t = 101.25
    assert _from(link, sock, B, b"garbage!") == []  # not a valid frame: no take-over
    assert link.peer == A
    _from(link, sock, B)
    assert link.peer == B
    clock.t = 101.3  # the new peer just spoke: a third sender is refused
    _from(link, sock, C)
    assert link.peer == B
    assert link.stats.datagrams_in == 9 and link.stats.messages_in == 8
    assert link.stats.bad_frames == 1 and link.stats.bad_datagrams == 0


def test_icmp_refusal_is_skipped_other_socket_errors_raise() -> None:
    """Kills ``errno in (...)`` -> ``not in`` and ``raise`` -> ``pass`` in recv_datagrams."""
    import errno

    link, sock = _udpin()
    sock.items += [ConnectionRefusedError(errno.ECONNREFUSED, "refused"), (HB, A)]
    assert [m.get_type() for m in link.poll()] == ["HEARTBEAT"]
    assert link.stats.datagrams_in == 1
    sock.items.append(OSError(errno.EIO, "i/o"))
    with pytest.raises(OSError, match="i/o"):
        link.poll()


# -- UdpLink.decode: what each bad datagram counts -------------------------------------------------
def test_decode_counts_each_kind_of_bad_datagram_once() -> None:
    """Kills the counting and parser-reset mutants of decode (bad_frames, bad_datagrams,
    messages_in, the buffer reset after a partial frame, ``buf_len() > 0``)."""
    bad_crc = HB[:-1] + bytes([HB[-1] ^ 0xFF])
    cases = [  # datagram, (messages, bad_frames, bad_datagrams)
        (HB, (1, 0, 0)),
        (b"hello world", (0, 1, 0)),  # no magic: one BAD_DATA
        (bad_crc, (0, 1, 0)),
        (HB + bad_crc, (1, 1, 0)),
        (HB[:1], (0, 0, 1)),  # a lone v2 magic byte: a partial frame
        (HB[:8], (0, 0, 1)),
        (b"\xfe\x09\x00\x01", (0, 0, 1)),  # the start of a v1 frame
        (HB + HB[:8], (1, 0, 1)),
        (b"x" + HB[:8], (0, 1, 1)),  # junk, then a partial frame
        (b"", (0, 0, 0)),
    ]
    for data, (n, frames, dgrams) in cases:
        link = UdpLink("udpin:127.0.0.1:0", 1, 1)
        got = link.decode(data)
        s = link.stats
        assert (len(got), s.bad_frames, s.bad_datagrams, s.messages_in) == (n, frames, dgrams, n), \
            data.hex()
        # the parser holds nothing back: the next clean datagram decodes alone
        assert [m.get_type() for m in link.decode(HB)] == ["HEARTBEAT"], data.hex()
        assert (s.bad_frames, s.bad_datagrams, s.messages_in) == (frames, dgrams, n + 1)


def test_a_parser_exception_is_one_bad_datagram_and_the_next_one_parses(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """pymavlink can raise on malformed input despite robust parsing: counted, buffer cleared.
    Kills the counter, the buffer reset and ``return []`` of that branch."""
    link = UdpLink("udpin:127.0.0.1:0", 1, 1)
    real = link.mav.parse_buffer

    def boom(data: bytes) -> list[object]:
        link.mav.buf.extend(data)  # what pymavlink had taken in before it raised
        link.mav.buf_index = 3
        raise ValueError("unpack")

    monkeypatch.setattr(link.mav, "parse_buffer", boom)
    assert link.decode(HB[:9]) == []
    assert (link.stats.bad_datagrams, link.stats.bad_frames, link.stats.messages_in) == (1, 0, 0)
    monkeypatch.setattr(link.mav, "parse_buffer", real)
    assert [m.get_type() for m in link.decode(HB)] == ["HEARTBEAT"]
    assert link.stats.bad_datagrams == 1 and link.stats.bad_frames == 0


def test_signing_rejections_are_not_also_counted_as_bad_frames() -> None:
    """A datagram with two unsigned commands and a bad-CRC frame on a signed link: 2 rejected
    for signing, exactly 1 bad frame, also after earlier rejections. Kills ``sig_rejects``
    arithmetic (``- -> +``, ``> 0 -> >= 0``, ``-= 1 -> += 1``, ``1 -> 2``)."""
    rx = _rx()
    unsigned = _packer(None)
    bad_crc = HB[:-1] + bytes([HB[-1] ^ 0xFF])
    dgram = _cmd(1).pack(unsigned) + _cmd(2).pack(unsigned) + bad_crc
    for k in (1, 2):
        assert rx.decode(dgram) == []
        assert rx.stats.rejected_unsigned == 2 * k and rx.stats.bad_frames == k
    assert rx.decode(bad_crc) == [] and rx.stats.bad_frames == 3
    assert rx.stats.rejected_signing == 4


def test_rejected_signing_is_the_sum_of_its_reasons() -> None:
    s = link_mod.LinkStats(rejected_unsigned=1, rejected_bad_signature=2, rejected_replay=4)
    assert s.rejected_signing == 7


# -- UdpLink signing state -------------------------------------------------------------------------
def test_accepted_timestamps_move_our_clock_exactly() -> None:
    """A valid frame ahead of our clock sets our signing timestamp to its own (6 bytes at
    [-12:-6], not 7): kills ``12 -> 13`` in _check_signature."""
    rx = _rx()
    ahead = now_timestamp() + 30 * 100_000
    assert len(rx.decode(_cmd(1).pack(_packer(KEY, ahead, link_id=9)))) == 1
    assert rx.mav.signing.timestamp == ahead
    assert rx.mav.signing.stream_timestamps == {(9, 255, 190): ahead}


def test_new_stream_bounds_floor_and_one_minute_window(tmp_path: Path) -> None:
    """A new stream's first frame must be above max(stored, now) and at most 60 s behind our
    clock. Kills ``ts <= floor`` -> ``<`` and ``ts + window < clock`` -> ``<=``."""
    stored = now_timestamp() + 3600 * 100_000  # an hour ahead: the floor is the stored value
    rx = _rx(tmp_path, stored)
    assert rx.decode(_cmd(1).pack(_packer(KEY, stored))) == []
    assert rx.stats.rejected_replay == 1
    assert len(rx.decode(_cmd(2).pack(_packer(KEY, stored + 1)))) == 1
    # our clock 10 minutes ahead (a SETUP_SIGNING's initial timestamp): the window binds
    rx2 = _rx()
    clock = now_timestamp() + 600 * 100_000
    rx2.set_signing(SigningConfig(KEY), initial_timestamp=clock)
    edge = clock - NEW_STREAM_WINDOW_TICKS
    assert rx2.decode(_cmd(3).pack(_packer(KEY, edge - 1, sysid=7))) == []
    assert rx2.stats.rejected_replay == 1
    assert len(rx2.decode(_cmd(4).pack(_packer(KEY, edge, sysid=8)))) == 1


def test_stop_signing_saves_the_timestamp_and_takes_unsigned_frames(tmp_path: Path) -> None:
    """set_signing(None): the old timestamp persists, the codec neither signs nor checks.
    Kills the save on switch (``is not -> is``, removed call) and each cleared field."""
    rx = _rx(tmp_path)
    ts_file = tmp_path / "k.key.ts"
    far = now_timestamp() + 7200 * 100_000
    rx.mav.signing.timestamp = far
    rx.set_signing(None)
    assert int(ts_file.read_text()) == far
    assert [m.get_type() for m in rx.decode(_cmd(1).pack(_packer(None)))] == ["COMMAND_LONG"]
    assert _cmd(2).pack(rx.mav)[2] & 0x01 == 0  # MAVLINK_IFLAG_SIGNED clear
    assert rx.stats.rejected_signing == 0 and rx.stats.bad_datagrams == 0


def test_a_new_key_starts_new_stream_histories() -> None:
    """After set_signing with another key, a stream's old last timestamp no longer applies
    (frames under the new key cannot be replays). Kills the removed ``stream_timestamps = {}``."""
    rx = _rx()
    ahead = now_timestamp() + 20 * 100_000
    assert len(rx.decode(_cmd(1).pack(_packer(KEY, ahead)))) == 1
    key2 = bytes(range(1, 33))
    rx.set_signing(SigningConfig(key2))
    assert len(rx.decode(_cmd(2).pack(_packer(key2, ahead - 10 * 100_000)))) == 1


def test_timestamp_saved_once_a_second_on_receive_and_send(tmp_path: Path,
                                                           clock: FakeClock) -> None:
    """README: FILE.ts is written on close and once a second. Kills ``now >= next`` -> ``>``,
    the removed ``next = now + 1.0``, ``+ -> -``, ``1.0 -> 2.0``, the removed saves in
    _maybe_save_timestamp, decode and send."""
    rx = _rx(tmp_path)
    ts_file = tmp_path / "k.key.ts"
    base = now_timestamp() + 60 * 100_000

    def frame(k: int) -> bytes:
        return _cmd(k).pack(_packer(KEY, base + k))

    assert len(rx.decode(frame(1))) == 1  # first datagram: saved at once
    assert int(ts_file.read_text()) == base + 1
    clock.t = 100.5
    rx.decode(frame(2))
    assert int(ts_file.read_text()) == base + 1  # within the second: not yet
    clock.t = 101.0
    rx.decode(frame(3))
    assert int(ts_file.read_text()) == base + 3  # the second is up
    tx_file = tmp_path / "tx.key.ts"
    tx = UdpLink("udpout:127.0.0.1:9", 255, 190, signing=SigningConfig(KEY, 0, tx_file))
    tx.mav.signing.timestamp = base + 500
    assert tx.send(_cmd(4)) is False  # not open: nothing sent, but the timestamp persists
    assert int(tx_file.read_text()) == base + 500


def test_send_as_other_ids_and_seq_wraps(tmp_path: Path) -> None:
    """Signed send under another sysid/compid restores ours; seq counts mod 256 on the signed
    path. Kills the removed ``srcSystem``/``srcComponent`` updates and the seq arithmetic."""
    port = free_udp_port()
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", port))
    raw.settimeout(2.0)
    try:
        with UdpLink(f"udpout:127.0.0.1:{port}", 255, 190, signing=SigningConfig(KEY)) as tx:
            parser = mavlink.MAVLink(None)
            assert tx.send(_cmd(0), as_sysid=42, as_compid=7)
            m = parser.parse_buffer(raw.recv(2048))[0]
            assert (m.get_srcSystem(), m.get_srcComponent()) == (42, 7)
            assert (tx.mav.srcSystem, tx.mav.srcComponent) == (255, 190)
            seqs = [m.get_seq()]
            for i in range(299):
                tx.send(_cmd(i))
                seqs.append(parser.parse_buffer(raw.recv(2048))[0].get_seq())
            assert seqs == [i % 256 for i in range(300)]
    finally:
        raw.close()

