"""The one module that relies on mcap's internals: :class:`FastWriter`, mcap's ``Writer``
with a leaner ``add_message`` (1.8 us per message against the library's 4.9 us, measured
with zstd chunks on this project's VM).

It drives the name-mangled private state of ``mcap.writer.Writer`` (``__statistics``,
``__chunk_builder``, ``__chunk_size``, ``__finalize_chunk``), the attributes of the chunk
builder and statistics objects, and the chunk's ``RecordBuilder._buffer``. :func:`problems`
lists what the installed mcap no longer offers; ``tests/unit/test_mcap_internals.py`` fails
on it, naming the version. The version range it was written against is bounded in
``pyproject.toml``. It lives in the ground station, not in ``qball_common``: only the ground
station records, and the autopilot and the emulator must not need mcap.
"""

from __future__ import annotations

import importlib.metadata
import io
import struct
from typing import Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

__all__ = ["MCAP_VERSION", "FastWriter", "problems"]

MCAP_VERSION = importlib.metadata.version("mcap")
_MSG_RECORD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_CHUNK_ATTRS = ("record_writer", "message_indices", "num_messages", "message_start_time",
                "message_end_time")
_STAT_ATTRS = ("message_count", "message_start_time", "message_end_time",
               "channel_message_counts")


class FastWriter(Writer):
    """mcap's Writer with a leaner ``add_message`` that writes the same bytes.

    The library builds a ``Message`` object and writes it field by field through a
    ``BytesIO`` with seeks; here the record is one ``struct.pack`` into the current chunk and
    the statistics / chunk index are kept exactly as ``Writer.add_message`` keeps them. It
    needs the Writer's private state (looked up at start, ``fast`` says whether it was found);
    without it, or without chunking, the library's own method runs.
    """

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        # the Writer's private state, the same objects for the writer's whole life
        self._st = getattr(self, "_Writer__statistics", None)
        self._cb = getattr(self, "_Writer__chunk_builder", None)
        self._chunk_size = getattr(self, "_Writer__chunk_size", None)
        self._finalize = getattr(self, "_Writer__finalize_chunk", None)
        self.fast = (
            None not in (self._st, self._cb, self._chunk_size, self._finalize)
            and all(hasattr(self._cb, a) for a in _CHUNK_ATTRS)
            and all(hasattr(self._st, a) for a in _STAT_ATTRS)
        )

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        if not self.fast:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        st: Any = self._st
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb: Any = self._cb
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                  records=[])
        buf = cb.record_writer._buffer  # replaced at each chunk end: fetched every time
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(_MSG_RECORD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence,
                                   log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()  # type: ignore[misc]



def problems() -> list[str]:
    """What :class:`FastWriter` relies on and the installed mcap no longer offers ([] = all).

    Beyond the attributes, writes one chunk with each writer and compares the bytes.
    """
    w = FastWriter(io.BytesIO())
    out = [f"Writer has no {n}" for n, v in (
        ("_Writer__statistics", w._st), ("_Writer__chunk_builder", w._cb),
        ("_Writer__chunk_size", w._chunk_size), ("_Writer__finalize_chunk", w._finalize))
        if v is None]
    if w._cb is not None:
        out += [f"ChunkBuilder has no {a}" for a in _CHUNK_ATTRS if not hasattr(w._cb, a)]
        buf = getattr(getattr(w._cb, "record_writer", None), "_buffer", None)
        if not (hasattr(buf, "tell") and hasattr(buf, "write")):
            out.append("the chunk's RecordBuilder has no _buffer file")
    if w._st is not None:
        out += [f"Statistics has no {a}" for a in _STAT_ATTRS if not hasattr(w._st, a)]
    if out:
        return out
    files = []
    for cls in (Writer, FastWriter):
        f = io.BytesIO()
        wr = cls(f, chunk_size=200)
        wr.start(profile="", library="check")
        sid = wr.register_schema("s", "jsonschema", b"{}")
        cid = wr.register_channel("/c", "json", sid)
        for k in (5, 3, 9, 9, 1):
            wr.add_message(cid, k * 1000, b'{"k":%d}' % k, k * 1000 + 1, k)
        wr.finish()
        files.append(f.getvalue())
    if files[0] != files[1]:
        out.append("FastWriter's file differs from Writer's")
    return out
