"""STATUSTEXT longer than its 50-byte field: sent in chunks (``id``, ``chunk_seq``) and joined.

MAVLink's rule: a text of up to 50 bytes is one message with ``id`` 0; a longer one is several
with the same ``id`` != 0 and ``chunk_seq`` 0, 1, ..., the last chunk shorter than 50 bytes
(an empty one when the length is a multiple of 50). MAVProxy and QGC join them the same way.
"""

from __future__ import annotations

from typing import Any

from qball_common.link import mavlink

__all__ = ["TextJoiner", "statustext_chunks"]

CHUNK = 50


def statustext_chunks(severity: int, data: bytes, text_id: int) -> list[Any]:
    """The STATUSTEXT messages of ``data`` (``text_id`` 1..65535 used only when chunked)."""
    if len(data) <= CHUNK:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    parts = [data[i:i + CHUNK] for i in range(0, len(data), CHUNK)]
    if len(parts[-1]) == CHUNK:
        parts.append(b"")
    return [mavlink.MAVLink_statustext_message(severity, part, text_id, k)
            for k, part in enumerate(parts[:256])]


def _text(msg: Any) -> str:
    t = msg.text
    return (t.decode(errors="replace") if isinstance(t, bytes) else str(t)).rstrip("\x00")


class TextJoiner:
    """Feed STATUSTEXTs of one sender; ``add`` returns a complete text or None."""

    def __init__(self) -> None:
        self._parts: dict[int, list[str]] = {}

    def add(self, msg: Any) -> str | None:
        return self.add_chunk(_text(msg), int(getattr(msg, "id", 0) or 0),
                              int(getattr(msg, "chunk_seq", 0)))

    def add_chunk(self, text: str, text_id: int, chunk_seq: int) -> str | None:
        """One chunk's text: the whole text once complete (at once for ``text_id`` 0), else
        None; a chunk 0 starts its id's text again."""
        if text_id == 0:
            return text
        parts = self._parts.setdefault(text_id, [])
        if chunk_seq == 0:
            parts.clear()
        parts.append(text)
        if len(text.encode()) < CHUNK:
            return "".join(self._parts.pop(text_id))
        return None

    def so_far(self, text_id: int) -> str:
        """What came of ``text_id``'s text that is not complete yet ("" if nothing)."""
        return "".join(self._parts.get(text_id, ()))
