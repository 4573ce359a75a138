"""tools/mutate.py (``make mutate``): its mutants compile, change one place, keep their ids
across edits elsewhere, and include the replay mutant that once passed every signing test."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("mutate_tool", ROOT / "tools" / "mutate.py")
assert _spec is not None and _spec.loader is not None
mutate = importlib.util.module_from_spec(_spec)
sys.modules["mutate_tool"] = mutate
_spec.loader.exec_module(mutate)

SOURCE = '''\
class Gate:
    def check(self, ts, last, n):
        """Docstring: not mutated."""
        if last is not None and ts <= last:
            self.rejected += 1
            return False
        self.events.append(f"ok {n + 1}")
        self.last = ts * 2
        return not self.closed
'''


def _mutants(source: str) -> list:
    fn = mutate.functions_of(ast.parse(source))["Gate.check"]
    return mutate.mutants_of("x.py", "Gate.check", fn, source)


def test_each_mutant_compiles_and_changes_one_place() -> None:
    ms = _mutants(SOURCE)
    changes = {m.change for m in ms}
    assert {"is not -> is", "<= -> <", "and -> or", "remove update", "+= -> -=", "1 -> 2",
            "return -> pass", "False -> True", "* -> /", "2 -> 3", "drop not"} <= changes
    assert "remove call" in changes  # self.events.append(...)
    assert len({m.id for m in ms}) == len(ms)
    for m in ms:
        new = mutate.apply(SOURCE.encode(), m).decode()
        compile(new, "x.py", "exec")
        assert new != SOURCE
        old_lines, new_lines = SOURCE.splitlines(), new.splitlines()
        assert len(old_lines) == len(new_lines)
        assert sum(a != b for a, b in zip(old_lines, new_lines, strict=True)) == 1, m.id
    # the docstring and the f-string's insides are left alone
    assert not [m for m in ms if "Docstring" in m.code or m.code.startswith('f"')]


def test_ids_survive_edits_elsewhere_in_the_file() -> None:
    shifted = "import os\n\n\ndef helper():\n    return 1 < 2\n\n\n" + SOURCE
    before = [m.id for m in _mutants(SOURCE)]
    after = [m.id for m in _mutants(shifted)]
    assert before == after
    assert [m.line for m in _mutants(shifted)][0] == [m.line for m in _mutants(SOURCE)][0] + 7


def test_the_replay_mutant_of_the_link_is_generated() -> None:
    notes: list[str] = []
    link = [t for t in mutate.TARGETS if t.path == "qball_common/link.py"]
    plans = mutate.plan(tuple(link), 80, notes)
    ids = {m.id for p in plans for m in p.mutants}
    assert "qball_common/link.py::UdpLink._check_signature::ts <= last [<= -> <]" in ids
    assert "tests/unit/test_sec_signing.py" in plans[0].tests


def test_a_missing_target_file_is_a_note_not_an_error() -> None:
    notes: list[str] = []
    t = mutate.Target("groundstation/not_written_yet.py", None, ("tests/unit/test_x.py",))
    assert mutate.plan((t,), 80, notes) == []
    assert notes == ["groundstation/not_written_yet.py: skipped, the file does not exist yet"]
