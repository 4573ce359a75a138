"""MAVLink 2 signing on UdpLink: key files, accept/reject rules, replay across a restart."""

from __future__ import annotations

import hashlib
import os
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from qball_common.link import UdpLink, free_udp_port, mavlink
from qball_common.signing import (
    SigningConfig,
    SigningKeyError,
    generate_key_file,
    load_key,
    now_timestamp,
    ts_path,
)

TRIALS = 200


@pytest.fixture()
def key_file(tmp_path: Path) -> Path:
    return generate_key_file(tmp_path / "gcs.key")


def _cmd(i: int) -> mavlink.MAVLink_command_long_message:
    return mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, i % 256,
                                                1.0, 0, 0, 0, 0, 0, float(i))


class Pair:
    """A signed receiver (the vehicle side) and a raw UDP socket to inject frames into it."""

    def __init__(self, key_file: Path) -> None:
        self.key_file = key_file
        self.port = free_udp_port()
        self.rx = self._open_rx()
        self.raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def _open_rx(self) -> UdpLink:
        return UdpLink(f"udpin:127.0.0.1:{self.port}", 1, 1,
                       signing=SigningConfig.from_key_file(self.key_file)).open()

    def restart(self) -> None:
        self.rx.close()
        self.rx = self._open_rx()

    def inject(self, frames: list[bytes]) -> list[object]:
        for f in frames:
            self.raw.sendto(f, ("127.0.0.1", self.port))
        out: list[object] = []
        end = time.monotonic() + 2.0
        while self.rx.stats.datagrams_in < self._want and time.monotonic() < end:
            self.rx.wait(0.05)
            out.extend(self.rx.poll())
        return out

    def send_all(self, frames: list[bytes]) -> list[object]:
        self._want = self.rx.stats.datagrams_in + len(frames)
        return self.inject(frames)

    def close(self) -> None:
        self.rx.close()
        self.raw.close()


@pytest.fixture()
def pair(key_file: Path) -> Iterator[Pair]:
    p = Pair(key_file)
    try:
        yield p
    finally:
        p.close()


def _packer(key: bytes | None, sysid: int = 255, link_id: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = now_timestamp()
        mav.signing.sign_outgoing = True
    return mav


def test_key_file_format_and_mode(key_file: Path) -> None:
    text = key_file.read_text()
    assert len(text) == 65 and text.endswith("\n")
    assert all(c in "0123456789abcdef" for c in text[:64])
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert load_key(key_file) == bytes.fromhex(text.strip())
    with pytest.raises(SigningKeyError, match="exists"):
        generate_key_file(key_file)


def test_world_readable_and_malformed_keys_refused(tmp_path: Path, key_file: Path) -> None:
    os.chmod(key_file, 0o644)
    with pytest.raises(SigningKeyError, match=r"mode 0644 is readable by group/others.*chmod 600"):
        load_key(key_file)
    os.chmod(key_file, 0o640)
    with pytest.raises(SigningKeyError, match="0640"):
        load_key(key_file)
    bad = tmp_path / "bad.key"
    bad.write_text("abc\n")
    os.chmod(bad, 0o600)
    with pytest.raises(SigningKeyError, match="64 hex characters"):
        load_key(bad)
    with pytest.raises(SigningKeyError, match="No such file"):
        load_key(tmp_path / "missing.key")


def test_key_never_in_repr_or_errors(key_file: Path) -> None:
    key = load_key(key_file)
    cfg = SigningConfig.from_key_file(key_file)
    for text in (repr(cfg), str(cfg)):
        assert key.hex() not in text.lower() and repr(key) not in text
    os.chmod(key_file, 0o666)
    with pytest.raises(SigningKeyError) as info:
        load_key(key_file)
    assert key.hex() not in str(info.value)


def test_signature_matches_an_independent_sha256(key_file: Path) -> None:
    key = load_key(key_file)
    link = UdpLink("udpout:127.0.0.1:9", 255, 190, signing=SigningConfig(key, link_id=7))
    frame = _cmd(1).pack(link.mav)
    assert frame[2] & 0x01  # MAVLINK_IFLAG_SIGNED
    body, block = frame[:-13], frame[-13:]
    assert block[0] == 7
    digest = hashlib.sha256(key + body + block[:7]).digest()[:6]
    assert block[7:] == digest


def test_unsigned_commands_rejected_heartbeat_and_radio_status_pass(pair: Pair) -> None:
    mav = _packer(None)
    frames = [_cmd(i).pack(mav) for i in range(TRIALS)]
    got = pair.send_all(frames)
    assert [m.get_type() for m in got] == []  # type: ignore[attr-defined]
    assert pair.rx.stats.rejected_unsigned == TRIALS
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    radio = mavlink.MAVLink_radio_status_message(200, 190, 100, 50, 40, 0, 0).pack(mav)
    got = pair.send_all([hb, radio])
    assert sorted(m.get_type() for m in got) == ["HEARTBEAT", "RADIO_STATUS"]  # type: ignore[attr-defined]
    assert pair.rx.stats.bad_frames == 0


def test_wrongly_signed_rejected_and_signed_pass(pair: Pair, key_file: Path) -> None:
    rng = np.random.default_rng(7)
    wrong = [_packer(rng.bytes(32)) for _ in range(4)]
    frames = [_cmd(i).pack(wrong[i % 4]) for i in range(TRIALS)]
    # and tampered frames: a right signature over a changed payload byte
    good = _packer(load_key(key_file))
    for i in range(TRIALS):
        f = bytearray(_cmd(i).pack(good))
        f[10 + int(rng.integers(0, 5))] ^= 0x01 + int(rng.integers(0, 254))
        # fix the CRC so only the signature can catch it
        crc = mavlink.x25crc(bytes(f[1:-15]))
        crc.accumulate(bytes([mavlink.MAVLink_command_long_message.crc_extra]))
        f[-15:-13] = crc.crc.to_bytes(2, "little")
        frames.append(bytes(f))
    assert pair.send_all(frames) == []
    assert pair.rx.stats.rejected_bad_signature == 2 * TRIALS
    signed = [_cmd(i).pack(good) for i in range(TRIALS)]
    got = pair.send_all(signed)
    assert len(got) == TRIALS
    assert [int(m.param7) for m in got] == list(range(TRIALS))  # type: ignore[attr-defined]


def test_replayed_frames_rejected(pair: Pair, key_file: Path) -> None:
    good = _packer(load_key(key_file))
    frames = [_cmd(i).pack(good) for i in range(TRIALS)]
    assert len(pair.send_all(frames)) == TRIALS
    rng = np.random.default_rng(3)
    replays = [frames[int(k)] for k in rng.integers(0, TRIALS, TRIALS)]
    assert pair.send_all(replays) == []
    assert pair.rx.stats.rejected_replay == TRIALS
    # a forged frame with a huge timestamp must not lock the stream out
    forged = bytearray(frames[0])
    forged[-12:-6] = (2**48 - 1).to_bytes(6, "little")
    assert pair.send_all([bytes(forged)]) == []
    assert len(pair.send_all([_cmd(999).pack(good)])) == 1


def test_replay_after_restart_rejected(pair: Pair, key_file: Path) -> None:
    good = _packer(load_key(key_file))
    frames = [_cmd(i).pack(good) for i in range(TRIALS)]
    assert len(pair.send_all(frames)) == TRIALS
    pair.restart()  # close persists FILE.ts; the new link starts above it
    assert int(ts_path(key_file).read_text()) >= int.from_bytes(frames[-1][-12:-6], "little")
    assert pair.send_all(frames) == []
    assert pair.rx.stats.rejected_replay == TRIALS
    fresh = _packer(load_key(key_file))  # a new session of the ground station
    assert len(pair.send_all([_cmd(5).pack(fresh)])) == 1


def test_timestamp_persists_for_the_sender(key_file: Path) -> None:
    far = now_timestamp() + 10 * 100_000 * 3600  # a stored timestamp 10 h ahead of the clock
    ts_path(key_file).write_text(f"{far}\n")
    link = UdpLink("udpout:127.0.0.1:9", 255, 190, signing=SigningConfig.from_key_file(key_file))
    frame = _cmd(0).pack(link.mav)
    assert int.from_bytes(frame[-12:-6], "little") == far + 1
    link.close()
    assert int(ts_path(key_file).read_text()) >= far + 2


def test_signed_links_talk_both_ways(key_file: Path) -> None:
    port = free_udp_port()
    cfg = SigningConfig.from_key_file(key_file)
    with UdpLink(f"udpin:127.0.0.1:{port}", 1, 1, signing=cfg) as veh, \
            UdpLink(f"udpout:127.0.0.1:{port}", 255, 190, signing=cfg) as gcs:
        gcs.send(_cmd(1))
        veh.wait(1.0)
        assert [m.get_type() for m in veh.poll()] == ["COMMAND_LONG"]
        veh.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190))
        veh.forward(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        gcs.wait(1.0)
        time.sleep(0.02)
        assert [m.get_type() for m in gcs.poll()] == ["COMMAND_ACK", "HEARTBEAT"]
        assert gcs.stats.signed_in == 2 and gcs.stats.rejected_signing == 0


def test_last_timestamp_again_is_a_replay(pair: Pair, key_file: Path) -> None:
    """A frame at the stream's last timestamp is refused: the spec wants it strictly above."""
    key = load_key(key_file)
    good = _packer(key)
    frames = [_cmd(i).pack(good) for i in range(3)]
    assert len(pair.send_all(frames)) == 3
    # the last frame again, byte for byte
    assert pair.send_all([frames[-1]]) == []
    assert pair.rx.stats.rejected_replay == 1
    # another command, validly signed at the same timestamp as that last frame
    same_ts = _packer(key)
    same_ts.signing.timestamp = int.from_bytes(frames[-1][-12:-6], "little")
    other = _cmd(77).pack(same_ts)
    assert other[-12:-6] == frames[-1][-12:-6] and other != frames[-1]
    assert pair.send_all([other]) == []
    assert pair.rx.stats.rejected_replay == 2
    assert pair.rx.stats.rejected_bad_signature == 0 and pair.rx.stats.signed_in == 3
    # one tick later is accepted
    later = _packer(key)
    later.signing.timestamp = int.from_bytes(frames[-1][-12:-6], "little") + 1
    got = pair.send_all([_cmd(78).pack(later)])
    assert [int(m.param7) for m in got] == [78]  # type: ignore[attr-defined]
