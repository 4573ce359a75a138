"""Long STATUSTEXTs: split into 50-byte chunks and joined again (the ground's client, the
flight's columns)."""

from __future__ import annotations

from qball_common.statustext import CHUNK, TextJoiner, statustext_chunks


def test_chunks_join_back_to_the_text_and_a_short_one_is_whole_at_once() -> None:
    text = b"param refused: FS_GCS_TMO_S: value -5.0 outside [0.5, 600.0] (a long reason)"
    msgs = statustext_chunks(4, text, 7)
    assert [m.chunk_seq for m in msgs] == [0, 1] and {m.id for m in msgs} == {7}
    j = TextJoiner()
    assert j.add(msgs[0]) is None
    assert j.so_far(7) == text[:CHUNK].decode()
    assert j.add(msgs[1]) == text.decode()
    assert j.so_far(7) == ""  # complete: nothing held
    (short,) = statustext_chunks(6, b"mission complete", 8)
    assert short.id == 0 and j.add(short) == "mission complete"
    assert j.add_chunk("x" * CHUNK, 0, 0) == "x" * CHUNK  # id 0: whole, whatever its length


def test_a_chunk_0_starts_its_id_again_and_a_multiple_of_50_ends_with_an_empty_chunk() -> None:
    j = TextJoiner()
    assert j.add_chunk("a" * CHUNK, 3, 0) is None
    assert j.add_chunk("b" * CHUNK, 3, 0) is None  # the first never ended: dropped
    assert j.add_chunk("c", 3, 1) == "b" * CHUNK + "c"
    msgs = statustext_chunks(6, b"d" * (2 * CHUNK), 4)
    assert [m.text for m in msgs][-1] in (b"", "")
    assert [j.add(m) for m in msgs] == [None, None, "d" * (2 * CHUNK)]
