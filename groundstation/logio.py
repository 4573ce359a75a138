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
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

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


def _iter_scanned(
    path: Path, topics: set[str] | None
) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
    records, _ = scan_records(path)
    channels: dict[int, str] = {}
    for r in records:
        if isinstance(r, Channel):
            channels[r.id] = r.topic
        elif isinstance(r, Message):
            topic = channels.get(r.channel_id)
            if topic is None or (topics is not None and topic not in topics):
                continue
            yield topic, r.log_time, r.sequence, json.loads(r.data)


def read_messages(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
    """Every message of a recording as ``(topic, log_time_ns, sequence, fields)``.

    File order (= receive order for our recorder). Finished files are read with CRC
    validation; unfinished ones are scanned up to the first bad record.

    Raises
    ------
    LogError
        Not an MCAP file, or a finished file whose CRCs or records are corrupt.
    """
    path = Path(path)
    size = _check_magic(path)
    wanted = set(topics) if topics is not None else None
    if not _is_finished(path, size):
        yield from _iter_scanned(path, wanted)
        return
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            for _schema, channel, message in reader.iter_messages(
                topics=list(wanted) if wanted is not None else None, log_time_order=False
            ):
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
