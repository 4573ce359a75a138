"""MAVLink 2 message signing: key files, persistent timestamps, the accept/reject rules.

A key file holds the 32-byte secret as 64 hex characters and a newline, mode 0600 (a key
readable by group or others is refused). Next to it, ``FILE.ts`` keeps the last signing
timestamp used or accepted, so a process that restarts starts above every frame it signed or
accepted before; a frame captured before the restart is then a replay.

Signing timestamps count 10 microseconds since 2015-01-01 00:00:00 UTC (MAVLink 2 spec).
This module does no socket I/O; :class:`qball_common.link.UdpLink` applies it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import secrets
import stat
import time
from pathlib import Path

__all__ = [
    "ALLOWED_UNSIGNED_IDS",
    "KEY_BYTES",
    "SigningConfig",
    "SigningKeyError",
    "generate_key_file",
    "load_key",
    "now_timestamp",
    "read_timestamp",
    "sign_frame",
    "write_timestamp",
]

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # 10 us units
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # a new stream may lag our clock by at most 1 min
# Only these may pass unsigned when a key is set: HEARTBEAT (0) and RADIO_STATUS (109).
ALLOWED_UNSIGNED_IDS = frozenset({0, 109})


class SigningKeyError(ValueError):
    """A key file that is missing, malformed or readable by group/others."""


def now_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of ``unix_s`` (default now): 10 us ticks since 2015-01-01 UTC."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def generate_key_file(path: str | Path, *, overwrite: bool = False) -> Path:
    """Write 32 random bytes as 64 hex characters + newline to ``path``, mode 0600.

    Refuses to overwrite an existing file unless ``overwrite``. Returns the path.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise SigningKeyError(f"key file {p}: exists (refusing to overwrite)")
    key = secrets.token_bytes(KEY_BYTES)
    tmp = p.with_name(p.name + ".tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, (key.hex() + "\n").encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, 0o600)  # umask could only remove bits; be explicit
    os.replace(tmp, p)
    ts_path(p).unlink(missing_ok=True)  # a new key starts a new timestamp history
    return p


def load_key(path: str | Path) -> bytes:
    """Read and check a key file; the error names the file, never the key."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningKeyError(f"key file {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"key file {p}: not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise SigningKeyError(
            f"key file {p}: mode {mode:04o} is readable by group/others; run: chmod 600 {p}")
    try:
        text = p.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"key file {p}: cannot read ({type(exc).__name__})") from None
    if len(text) != 2 * KEY_BYTES or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise SigningKeyError(f"key file {p}: expected {2 * KEY_BYTES} hex characters on one line")
    return bytes.fromhex(text)


def ts_path(key_path: str | Path) -> Path:
    """Where the timestamp of ``key_path`` persists: ``FILE.ts`` next to it."""
    p = Path(key_path)
    return p.with_name(p.name + ".ts")


def read_timestamp(path: str | Path | None) -> int:
    """The stored timestamp, 0 when absent or unreadable (a bad file is never trusted up)."""
    if path is None:
        return 0
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return 0
    return int(text) if text.isdigit() and len(text) < 20 else 0


def write_timestamp(path: str | Path | None, timestamp: int) -> None:
    """Store ``max(stored, timestamp)`` atomically (several processes may share one key)."""
    if path is None:
        return
    p = Path(path)
    value = max(read_timestamp(p), int(timestamp))
    tmp = p.with_name(f"{p.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, f"{value}\n".encode("ascii"))
        finally:
            os.close(fd)
        os.replace(tmp, p)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()


def sign_frame(key: bytes, frame_without_signature: bytes, link_id: int, timestamp: int) -> bytes:
    """The 13-byte signature block of a frame whose header has the signed flag set.

    ``link_id`` (1 byte), ``timestamp`` (6 bytes LE), then the first 6 bytes of
    SHA-256(key + frame + link_id + timestamp), as the MAVLink 2 spec.
    """
    tail = bytes([link_id & 0xFF]) + int(timestamp).to_bytes(6, "little")
    digest = hashlib.sha256(key + bytes(frame_without_signature) + tail).digest()[:6]
    return tail + digest


@dataclasses.dataclass(frozen=True, slots=True)
class SigningConfig:
    """Signing on one link.

    Parameters
    ----------
    key : bytes
        The 32-byte secret (never printed: excluded from ``repr``).
    link_id : int
        Our link id in the signature block, 0..255.
    timestamp_path : Path or None
        Where the last timestamp persists (``FILE.ts``); None keeps it in memory only.
    allow_unsigned_ids : frozenset of int
        Message ids accepted without a valid signature (HEARTBEAT, RADIO_STATUS).
    """

    key: bytes = dataclasses.field(repr=False)
    link_id: int = 0
    timestamp_path: Path | None = None
    allow_unsigned_ids: frozenset[int] = ALLOWED_UNSIGNED_IDS

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != KEY_BYTES:
            raise ValueError(f"key: must be {KEY_BYTES} bytes")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id = {self.link_id}: must be in 0..255")

    @classmethod
    def from_key_file(cls, path: str | Path, link_id: int = 0) -> SigningConfig:
        """Load ``path`` (checked by :func:`load_key`); timestamps persist in ``FILE.ts``."""
        return cls(load_key(path), link_id, ts_path(path))
