"""Read, inspect and recover MCAP recordings.

A finished file (footer and closing magic present) is read with the mcap library, CRCs
validated. An unfinished one (the recorder was killed) is scanned record by record from the
start until the first record that is incomplete or fails its CRC; everything before it is
usable, and :func:`recover` writes it to a new, finished file with summary and index.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import zstandard as _zstd  # a dependency of this project (the recorder's compression)
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

try:  # optional, as for the mcap reader
    import lz4.frame as _lz4
except ImportError:  # pragma: no cover
    _lz4 = None

__all__ = ["LogError", "log_info", "read_messages", "recover", "scan_records"]

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_MAX_RECORD = 1 << 30


class LogError(ValueError):
    """A file that is not MCAP, or one too damaged to read."""


def _check_magic(path: Path) -> int:
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise LogError(f"{path}: cannot open ({exc.strerror})") from exc
    if head != MAGIC:
        raise LogError(
            f"{path}: not an MCAP file (starts with {head[:8]!r}, expected the MCAP magic "
            f"{MAGIC!r})"
        )
    return size


def _is_finished(path: Path, size: int) -> bool:
    if size < 16 + 8 + 9:
        return False
    with open(path, "rb") as f:
        f.seek(size - 8)
        return f.read(8) == MAGIC


def unfinished(path: str | Path) -> str | None:
    """None for a finished recording; else why it is not one, in a phrase for a warning (its
    messages are read up to the last complete record). Raises LogError if not an MCAP file."""
    path = Path(path)
    size = _check_magic(path)
    if _is_finished(path, size):
        return None
    return (f"{path} has no MCAP footer ({size} bytes): an unfinished or truncated recording, "
            "read up to its last complete record")


def scan_records(path: str | Path) -> tuple[list[Any], dict[str, Any]]:
    """Read the records of ``path`` from the start until the first incomplete/corrupt one.

    Chunks are opened (CRC checked); their Schema, Channel and Message records are returned
    in file order together with Metadata records. Returns ``(records, report)`` where
    ``report`` has ``bytes_total``, ``bytes_good`` (offset of the first bad record or the
    data end), ``clean`` and ``reason``.
    """
    path = Path(path)
    size = _check_magic(path)
    out: list[Any] = []
    reason = "end of file"
    clean = False
    with open(path, "rb") as f:
        f.seek(8)
        good = 8
        while True:
            head = f.read(9)
            if len(head) == 0:
                reason = "file ends without a footer (unfinished recording)"
                break
            if len(head) < 9:
                reason = f"truncated record header at offset {good}"
                break
            opcode, length = struct.unpack("<BQ", head)
            if length > _MAX_RECORD or good + 9 + length > size:
                reason = f"truncated record (opcode 0x{opcode:02x}) at offset {good}"
                break
            body = f.read(length)
            try:
                recs = _parse(opcode, body)
            except Exception as exc:  # any decode/CRC failure ends the good part
                reason = f"corrupt record (opcode 0x{opcode:02x}) at offset {good}: {exc}"
                break
            good += 9 + length
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                clean = True
                reason = "finished file"
                break
            out.extend(recs)
    return out, {"bytes_total": size, "bytes_good": good, "clean": clean, "reason": reason}


def _parse(opcode: int, body: bytes) -> list[Any]:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(stream)
        return [r for r in breakup_chunk(chunk, validate_crc=True)
                if isinstance(r, Schema | Channel | Message)]
    if opcode == Opcode.SCHEMA:
        return [Schema.read(stream)]
    if opcode == Opcode.CHANNEL:
        return [Channel.read(stream)]
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == Opcode.METADATA:
        return [Metadata.read(stream)]
    return []  # indexes, attachments, header: not needed to rebuild


TopicFilter = Callable[[str], bool]


def _iter_scanned(
    path: Path, topics: set[str] | None, where: TopicFilter | None, counts: dict[str, int] | None
) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
    records, _ = scan_records(path)
    channels: dict[int, str] = {}
    for r in records:
        if isinstance(r, Channel):
            channels[r.id] = r.topic
        elif isinstance(r, Message):
            topic = channels.get(r.channel_id)
            if topic is None:
                continue
            if counts is not None:
                counts[topic] = counts.get(topic, 0) + 1
            if (topics is not None and topic not in topics) or (
                    where is not None and not where(topic)):
                continue
            yield topic, r.log_time, r.sequence, json.loads(r.data)


_REC = struct.Struct("<BQ")  # record opcode, length
_MSG = struct.Struct("<HIQ")  # Message: channel_id, sequence, log_time (publish_time follows)
_MSG_HEAD = 2 + 4 + 8 + 8


def _chunk_bytes(f: Any, chunk_start: int) -> bytes:
    """The decompressed records of the Chunk record at ``chunk_start``, CRC checked."""
    f.seek(chunk_start)
    head = f.read(9)
    if len(head) != 9:
        raise LogError(f"truncated chunk record at offset {chunk_start}")
    opcode, length = _REC.unpack(head)
    if opcode != Opcode.CHUNK:
        raise LogError(f"chunk index points at opcode 0x{opcode:02x}, offset {chunk_start}")
    body = f.read(length)
    if len(body) != length:
        raise LogError(f"truncated chunk at offset {chunk_start}")
    # Chunk: start u64, end u64, uncompressed_size u64, uncompressed_crc u32, compression str,
    # records (u64-prefixed bytes)
    usize, ucrc, clen = struct.unpack_from("<QII", body, 16)
    comp = body[32:32 + clen].decode()
    (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
    raw = body[40 + clen:40 + clen + rlen]
    try:
        if comp == "zstd":
            data = _zstd.decompress(raw, usize)
        elif comp == "lz4" and _lz4 is not None:
            data = _lz4.decompress(raw)
        elif comp == "":
            data = bytes(raw)
        else:
            raise LogError(f"chunk at offset {chunk_start}: cannot decompress {comp!r}")
    except LogError:
        raise
    except Exception as exc:  # zstd / lz4 errors are their own classes
        raise LogError(f"chunk at offset {chunk_start}: {type(exc).__name__}: {exc}") from exc
    if ucrc != 0 and zlib.crc32(data) != ucrc:
        raise LogError(f"chunk at offset {chunk_start}: CRC mismatch")
    return data


def _iter_indexed(
    f: Any, topics: set[str] | None, where: TopicFilter | None, counts: dict[str, int] | None
) -> Iterator[tuple[str, int, int, dict[str, Any]]] | None:
    """File-order messages of a finished file from its chunk index; None if it has none.

    The same messages as the mcap reader's ``iter_messages(log_time_order=False)`` (it too
    reads only the indexed chunks), but a record whose channel is not wanted is skipped by
    its length, without building a record object or decoding its JSON.
    """
    summary = make_reader(f, validate_crcs=True).get_summary()
    if summary is None or not summary.chunk_indexes:
        return None
    topic_of = {cid: ch.topic for cid, ch in summary.channels.items()}
    wanted = {cid for cid, t in topic_of.items()
              if (topics is None or t in topics) and (where is None or where(t))}
    starts = sorted(ci.chunk_start_offset for ci in summary.chunk_indexes)

    def gen() -> Iterator[tuple[str, int, int, dict[str, Any]]]:
        per_channel: dict[int, int] = {}
        msg_op = Opcode.MESSAGE
        for start in starts:
            data = _chunk_bytes(f, start)
            n = len(data)
            i = 0
            while i < n:
                opcode, length = _REC.unpack_from(data, i)
                i += 9
                if opcode == msg_op:
                    cid, seq, log_ns = _MSG.unpack_from(data, i)
                    if counts is not None:
                        per_channel[cid] = per_channel.get(cid, 0) + 1
                    if cid in wanted:
                        yield (topic_of[cid], log_ns, seq,
                               json.loads(data[i + _MSG_HEAD:i + length]))
                i += length
            if i != n:
                raise LogError(f"chunk at offset {start}: records overrun the chunk")
        if counts is not None:
            for cid, k in per_channel.items():
                t = topic_of.get(cid)
                if t is not None:
                    counts[t] = counts.get(t, 0) + k

    return gen()


def read_messages(
    path: str | Path,
    topics: list[str] | None = None,
    *,
    where: TopicFilter | None = None,
    counts: dict[str, int] | None = None,
) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
    """Every message of a recording as ``(topic, log_time_ns, sequence, fields)``.

    File order (= receive order for our recorder). Finished files are read with CRC
    validation; unfinished ones are scanned up to the first bad record.

    Parameters
    ----------
    path : str or Path
        The recording.
    topics : list of str, optional
        Only these topics.
    where : callable, optional
        Only topics for which ``where(topic)`` is true (with ``topics``: both must hold).
        Messages of other topics are skipped without decoding their JSON.
    counts : dict, optional
        Filled, once the iterator is exhausted, with ``{topic: messages}`` over every topic
        (selected or not).

    Raises
    ------
    LogError
        Not an MCAP file, or a finished file whose CRCs or records are corrupt.
    """
    path = Path(path)
    size = _check_magic(path)
    wanted = set(topics) if topics is not None else None
    if not _is_finished(path, size):
        yield from _iter_scanned(path, wanted, where, counts)
        return
    try:
        with open(path, "rb") as f:
            fast = _iter_indexed(f, wanted, where, counts)
            if fast is not None:
                yield from fast
                return
            reader = make_reader(f, validate_crcs=True)
            pre = list(wanted) if wanted is not None and counts is None else None
            for _schema, channel, message in reader.iter_messages(
                topics=pre, log_time_order=False
            ):
                if counts is not None:
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if (wanted is not None and channel.topic not in wanted) or (
                        where is not None and not where(channel.topic)):
                    continue
                yield channel.topic, message.log_time, message.sequence, json.loads(message.data)
    except (McapError, ValueError, struct.error, EOFError) as exc:
        if isinstance(exc, LogError):
            raise
        raise LogError(f"{path}: corrupt MCAP ({type(exc).__name__}: {exc})") from exc


def log_info(path: str | Path) -> dict[str, Any]:
    """Summary of a recording, by scanning (works on unfinished files).

    Returns a dict with ``finished``, ``start_ns``, ``end_ns``, ``duration_s``,
    ``message_count``, ``topics`` ({topic: count}), ``schemas`` ({topic: schema name}),
    ``metadata`` (names, in order), ``metadata_records`` ({name: dict}, last wins),
    ``bytes`` and ``reason`` (why the scan stopped).
    """
    path = Path(path)
    records, rep = scan_records(path)
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    meta_names: list[str] = []
    meta: dict[str, dict[str, str]] = {}
    start = end = None
    for r in records:
        if isinstance(r, Schema):
            schemas[r.id] = r.name
        elif isinstance(r, Channel):
            channels[r.id] = r
            counts.setdefault(r.topic, 0)
        elif isinstance(r, Message):
            ch = channels.get(r.channel_id)
            if ch is None:
                continue
            counts[ch.topic] += 1
            start = r.log_time if start is None else min(start, r.log_time)
            end = r.log_time if end is None else max(end, r.log_time)
        elif isinstance(r, Metadata):
            meta_names.append(r.name)
            meta[r.name] = dict(r.metadata)
    return {
        "path": str(path),
        "finished": rep["clean"],
        "reason": rep["reason"],
        "bytes": rep["bytes_total"],
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "message_count": sum(counts.values()),
        "topics": counts,
        "schemas": {c.topic: schemas.get(c.schema_id, "") for c in channels.values()},
        "metadata": meta_names,
        "metadata_records": meta,
    }


def recover(path: str | Path, out_path: str | Path) -> dict[str, Any]:
    """Rebuild a finished MCAP (summary, indexes) from an unfinished or truncated one.

    Everything up to the first incomplete or corrupt record is kept. Returns a report:
    ``messages``, ``channels``, ``schemas``, ``metadata``, ``orphans`` (messages whose
    channel was lost), ``bytes_good``, ``bytes_total``, ``reason``, ``out``.

    Raises
    ------
    LogError
        ``path`` is not an MCAP file, or ``out_path`` is the same file.
    """
    path, out_path = Path(path), Path(out_path)
    if path.resolve() == out_path.resolve():
        raise LogError(f"{out_path}: recover needs a different output file")
    records, rep = scan_records(path)
    schema_map: dict[int, int] = {0: 0}
    channel_map: dict[int, int] = {}
    n_msg = n_meta = orphans = 0
    with open(out_path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="qball-mpc groundstation recover")
        for r in records:
            if isinstance(r, Schema):
                if r.id not in schema_map:
                    schema_map[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                if r.id not in channel_map:
                    channel_map[r.id] = w.register_channel(
                        r.topic, r.message_encoding, schema_map.get(r.schema_id, 0), r.metadata
                    )
            elif isinstance(r, Message):
                cid = channel_map.get(r.channel_id)
                if cid is None:
                    orphans += 1
                    continue
                w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
                n_msg += 1
            elif isinstance(r, Metadata):
                w.add_metadata(r.name, dict(r.metadata))
                n_meta += 1
        w.finish()
    return {
        "out": str(out_path),
        "messages": n_msg,
        "channels": len(channel_map),
        "schemas": len(schema_map) - 1,
        "metadata": n_meta,
        "orphans": orphans,
        "bytes_good": rep["bytes_good"],
        "bytes_total": rep["bytes_total"],
        "reason": rep["reason"],
    }
