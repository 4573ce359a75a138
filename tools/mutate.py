#!/usr/bin/env python3
"""Mutation testing of the safety and honesty code: ``make mutate``.

A mutant is one small change in one function of a target file: a comparison's bound or sense
(``<``/``<=``, ``>``/``>=``, ``==``/``!=``, ``is``/``is not``, ``in``/``not in``), ``and``/``or``,
a dropped ``not``, ``+``/``-``, ``*``/``/``, ``&``/``|``, a number (+1 for an int, x2 for a
float), ``True``/``False``, or ``pass`` in place of a ``return``, a ``raise``, a method call on
``self`` (an event, a save) or an assignment to an attribute or item (a state update, a
counter). Each mutant is written into a private copy of the tree (the working files are never
touched) and the target's own tests run against that copy with ``pytest -x``: a failing test
kills it. A mutant whose tests do not finish within the timeout also counts as killed (the
tests noticed it; the table says "timeout"). Two workers, each with its own copy and a server
process that has imported numpy/pytest/pymavlink once and forks one pytest run per mutant
(never the project's modules, which each run imports fresh from the mutated copy). At most
``--max-per-function`` (80) mutants of one function, evenly spaced; none has that many today.

Targets name their functions (``Class.method``), so edits elsewhere in a file leave the list
valid; a target file that does not exist yet is skipped with a note, and so is a listed
function that is gone. Mutants are identified by file, function, the code they change and the
change, not by line number, so ``tools/mutants_equivalent.toml`` (the reviewed survivors that
no test can kill, each with its reason) survives edits too.

Prints a table (file:line, function, mutation, result), then "N killed, M survived" and the
survivors. Exit status: 0 when every survivor is a listed equivalent, 1 when one is not (or a
mutant could not be run), 2 when the unmutated tests fail or the copy would not import its own
sources.

Why our own script and not mutmut: mutmut 3 chooses what to mutate by file (plus per-line
pragmas), so gating the failsafe functions of onboard/core.py would mean mutating the rest of the
core too (hundreds more mutants); it also mutates string literals (messages,
which no safety rule here depends on), and its run was not measured here. This file is stdlib
only and picks the tests per target file itself.

Run: ``.venv/bin/python tools/mutate.py [--jobs 2] [--target FILE]... [--list]``
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import copy
import dataclasses
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT_FILE = ROOT / "tools" / "mutants_equivalent.toml"

# Per target, the tests that judge its mutants; the fast, pointed ones first (pytest -x stops at
# the first failure, so a killed mutant costs little).
SIGNING_TESTS = ("tests/unit/test_link_mutants.py", "tests/unit/test_sec_signing.py")
FAILSAFE_TESTS = (
    "tests/unit/test_onboard_failsafe_rules.py",
    "tests/closed_loop/test_failsafe_mutants.py",
    "tests/closed_loop/test_sec_core.py",
    "tests/closed_loop/test_onboard_vehicle_failsafes.py",
    "tests/closed_loop/test_onboard_wallclock.py",
    "tests/closed_loop/test_crash.py",
    "tests/closed_loop/test_fence_trap.py",
)
METRICS_TESTS = (
    "tests/unit/test_metrics_new_mutants.py",
    "tests/unit/test_metrics_mutants.py",
    "tests/unit/test_metrics_checks.py",
    "tests/unit/test_metrics.py",
    "tests/unit/test_descent_metrics.py",
    # the rest of that file compares two loaders that both call the mutated code
    "tests/unit/test_ground_fast_metrics.py::test_wanted_topic_rejects_odd_names",
)


@dataclasses.dataclass(frozen=True)
class Target:
    """One file to mutate: which functions (None: all of them) and which tests judge them."""

    path: str
    functions: tuple[str, ...] | None
    tests: tuple[str, ...]


TARGETS = (
    Target("qball_common/signing.py", None, SIGNING_TESTS),
    # The signing, replay and peer parts of the link (endpoint parsing and sockets are not here).
    Target(
        "qball_common/link.py",
        (
            "UdpLink.set_signing",
            "UdpLink._check_signature",
            "UdpLink._allow_unsigned",
            "UdpLink.save_timestamp",
            "UdpLink._maybe_save_timestamp",
            "UdpLink.recv_datagrams",
            "UdpLink.decode",
            "UdpLink.send",
            "LinkStats.rejected_signing",
        ),
        SIGNING_TESTS,
    ),
    # The failsafe rule table's evaluation and signals, and where the core applies them.
    Target(
        "onboard/failsafes.py",
        (
            "FailsafeMonitor.check",
            "FailsafeMonitor.evaluate",
            "link_signals",
            "vehicle_signals",
            "VehicleLinkWatch.seen",
            "VehicleLinkWatch.frame",
            "VehicleLinkWatch.expired",
        ),
        FAILSAFE_TESTS,
    ),
    Target(
        "onboard/core.py",
        (
            "Autopilot._link_failsafes",
            "Autopilot._vehicle_failsafes",
            "Autopilot._apply",
            "Autopilot._hold_at_fence",
        ),
        FAILSAFE_TESTS,
    ),
    # By name: functions added to metrics.py later are reported as not mutated until listed.
    Target(
        "groundstation/metrics.py",
        (
            "wanted_topic",
            "load_flight",
            "flight_from_messages",
            "_last_before",
            "flight_from_columns",
            "_later",
            "zoh",
            "tracking_errors_m",
            "alt_error_m",
            "payload_overshoot_pct",
            "fault_alt_loss_m",
            "fault_recovery_s",
            "tilt_rad",
            "pwm_stats",
            "_pct",
            "_clean",
            "takeoff_command_s",
            "in_windows",
            "thrust_from_duty_n",
            "hover_thrust_std_n",
            "counter_share_pct",
            "qp_samples_us",
            "compute_metrics",
        ),
        METRICS_TESTS,
    ),
    # The metrics read from the autopilot's announcements: every function of the file.
    Target("groundstation/event_metrics.py", None, METRICS_TESTS),
    # The metrics' channels in columns, from a recording's rows: every function of the file
    # (the memory recorder's columns are compared with them by test_memory_recorder).
    Target("groundstation/flight_columns.py", None,
           (*METRICS_TESTS, "tests/unit/test_memory_recorder.py")),
    # The chunk rule of long STATUSTEXTs, which the columns' texts are joined by.
    Target("qball_common/statustext.py", ("TextJoiner.add_chunk", "TextJoiner.so_far"),
           ("tests/unit/test_statustext.py", "tests/unit/test_memory_recorder.py")),
    # Scenario validation: every function of the file.
    Target("groundstation/validation.py", None,
           ("tests/unit/test_validation_mutants.py", "tests/unit/test_validation.py",
            "tests/unit/test_descent_metrics.py")),
    # The runner's fault notice on the vehicle clock (the hold, the notice, the release).
    Target("groundstation/scenario.py", ("_give_fault_notice",),
           ("tests/unit/test_scenario_notice.py",)),
    Target("groundstation/scenario_config.py", ("Scenario.fault_notice_at_s",),
           ("tests/unit/test_scenario_notice.py",)),
)

_SWAP_CMP: dict[type, type] = {
    ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is,
    ast.In: ast.NotIn, ast.NotIn: ast.In,
}
_SWAP_BIN: dict[type, type] = {
    ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
    ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd,
}
_SYM = {
    ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=",
    ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in", ast.Add: "+",
    ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.BitAnd: "&", ast.BitOr: "|", ast.And: "and",
    ast.Or: "or",
}


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One change: bytes ``start..end`` of ``path`` become ``replacement``."""

    path: str
    function: str
    line: int
    code: str  # the original code it changes, whitespace collapsed
    change: str  # e.g. "<= -> <"
    start: tuple[int, int]  # (line, byte column) as ast gives them
    end: tuple[int, int]
    replacement: str
    ordinal: int = 0  # among mutants of the same function with the same code and change

    @property
    def id(self) -> str:
        n = f" #{self.ordinal + 1}" if self.ordinal else ""
        return f"{self.path}::{self.function}::{_short(self.code)} [{self.change}]{n}"


def _short(text: str, n: int = 60) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


def _is_str(node: ast.AST) -> bool:
    return isinstance(node, ast.JoinedStr) or (
        isinstance(node, ast.Constant) and isinstance(node.value, str | bytes))


def _on_self(node: ast.AST) -> bool:
    """True for ``self.a``, ``self.a.b(...)``, ``self.a[k]``: reached from ``self``."""
    while isinstance(node, ast.Attribute | ast.Subscript | ast.Call):
        node = node.func if isinstance(node, ast.Call) else node.value
    return isinstance(node, ast.Name) and node.id == "self"


def functions_of(tree: ast.Module) -> dict[str, ast.FunctionDef | ast.AsyncFunctionDef]:
    """Top-level functions and methods by qualified name (``Class.method``)."""
    out: dict[str, ast.FunctionDef | ast.AsyncFunctionDef] = {}

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                out[prefix + node.name] = node
            elif isinstance(node, ast.ClassDef):
                visit(node.body, prefix + node.name + ".")

    visit(tree.body, "")
    return out


def _children(node: ast.AST) -> Iterator[ast.AST]:
    """Child nodes worth mutating: no annotations, f-strings, asserts or docstrings."""
    for name, value in ast.iter_fields(node):
        if name in ("annotation", "returns", "decorator_list", "type_comment"):
            continue
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) and name == "args":
            continue  # default values are the caller's contract, not the function's logic
        items = value if isinstance(value, list) else [value]
        for i, item in enumerate(items):
            if not isinstance(item, ast.AST) or isinstance(item, ast.JoinedStr | ast.Assert):
                continue
            if (name == "body" and i == 0 and isinstance(item, ast.Expr)
                    and isinstance(item.value, ast.Constant) and isinstance(item.value.value, str)):
                continue  # docstring
            yield item


def mutants_of(path: str, qualname: str, fn: ast.AST, source: str) -> list[Mutant]:
    """Every mutant of one function, in source order."""
    found: list[Mutant] = []

    def add(node: ast.AST, change: str, replacement: str, context: ast.AST | None = None) -> None:
        shown = context if context is not None else node
        code = ast.get_source_segment(source, shown) or ast.unparse(shown)
        found.append(Mutant(path, qualname, node.lineno, " ".join(code.split()), change,
                            (node.lineno, node.col_offset),
                            (node.end_lineno or node.lineno, node.end_col_offset or 0),
                            replacement))

    def expr(node: ast.AST, new: ast.AST, change: str, context: ast.AST | None = None) -> None:
        add(node, change, "(" + ast.unparse(new) + ")", context)

    def walk(node: ast.AST, parents: tuple[ast.AST, ...]) -> None:
        # a number is named with the expression around it: "len(text) < 20 [20 -> 21]"
        around = next((p for p in reversed(parents) if isinstance(p, ast.expr)
                       and not isinstance(p, ast.UnaryOp | ast.Slice)),
                      parents[-1] if parents else None)
        if isinstance(node, ast.Compare):
            for k, op in enumerate(node.ops):
                if type(op) in _SWAP_CMP:
                    new = copy.deepcopy(node)
                    new.ops[k] = _SWAP_CMP[type(op)]()
                    expr(node, new, f"{_SYM[type(op)]} -> {_SYM[type(new.ops[k])]}")
        elif isinstance(node, ast.BoolOp):
            new = copy.deepcopy(node)
            new.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
            expr(node, new, f"{_SYM[type(node.op)]} -> {_SYM[type(new.op)]}")
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            expr(node, node.operand, "drop not")
        elif (isinstance(node, ast.BinOp) and type(node.op) in _SWAP_BIN
              and not (_is_str(node.left) or _is_str(node.right))):
            new = copy.deepcopy(node)
            new.op = _SWAP_BIN[type(node.op)]()
            expr(node, new, f"{_SYM[type(node.op)]} -> {_SYM[type(new.op)]}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, bool):
            expr(node, ast.Constant(not node.value), f"{node.value} -> {not node.value}", around)
        elif isinstance(node, ast.Constant) and isinstance(node.value, int | float):
            v = node.value
            nv = v + 1 if isinstance(v, int) else (v * 2 if v else 1.0)
            expr(node, ast.Constant(nv), f"{v!r} -> {nv!r}", around)
        elif isinstance(node, ast.Return):
            add(node, "return -> pass", "pass")
        elif isinstance(node, ast.Raise):
            add(node, "raise -> pass", "pass")
        elif (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
              and isinstance(node.value.func, ast.Attribute) and _on_self(node.value.func)):
            add(node, "remove call", "pass")  # an event or state change of the object
        elif isinstance(node, ast.Assign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if all(isinstance(t, ast.Attribute | ast.Subscript) for t in targets):
                add(node, "remove update", "pass")
            if isinstance(node, ast.AugAssign) and type(node.op) in _SWAP_BIN:
                new = copy.deepcopy(node)
                new.op = _SWAP_BIN[type(node.op)]()
                add(node, f"{_SYM[type(node.op)]}= -> {_SYM[type(new.op)]}=", ast.unparse(new))
        for child in _children(node):
            walk(child, (*parents, node))

    for child in _children(fn):
        walk(child, ())
    found.sort(key=lambda m: (m.start, m.end))
    seen: dict[tuple[str, str], int] = {}
    out = []
    for m in found:
        key = (m.code, m.change)
        out.append(dataclasses.replace(m, ordinal=seen.get(key, 0)))
        seen[key] = seen.get(key, 0) + 1
    return out


def apply(source: bytes, m: Mutant) -> bytes:
    """``source`` with the mutant's bytes replaced (ast columns are UTF-8 byte offsets)."""
    starts = [0]
    for line in source.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    a = starts[m.start[0] - 1] + m.start[1]
    b = starts[m.end[0] - 1] + m.end[1]
    return source[:a] + m.replacement.encode() + source[b:]


@dataclasses.dataclass
class Plan:
    target: Target
    tests: tuple[str, ...]
    mutants: list[Mutant]


def plan(targets: tuple[Target, ...], max_per_function: int, notes: list[str]) -> list[Plan]:
    """The mutants of each target that exists, with notes on what was skipped."""
    plans = []
    for t in targets:
        src_path = ROOT / t.path
        if not src_path.exists():
            notes.append(f"{t.path}: skipped, the file does not exist yet")
            continue
        tests = tuple(x for x in t.tests if (ROOT / x.split("::")[0]).exists())
        missing = sorted(set(t.tests) - set(tests))
        if missing:
            notes.append(f"{t.path}: test file(s) not there, not run: {', '.join(missing)}")
        if not tests:
            notes.append(f"{t.path}: skipped, none of its test files exists")
            continue
        source = src_path.read_text(encoding="utf-8")
        fns = functions_of(ast.parse(source))
        names = list(fns) if t.functions is None else [n for n in t.functions if n in fns]
        if t.functions is not None:
            gone = [n for n in t.functions if n not in fns]
            if gone:
                notes.append(f"{t.path}: listed but not in the file (skipped): {', '.join(gone)}")
            new = [n for n in fns if n not in t.functions and not n.startswith("_")
                   and "." not in n]
            if t.path.endswith("metrics.py") and new:
                notes.append(f"{t.path}: not mutated (add to TARGETS in tools/mutate.py if they "
                             f"compute a metric): {', '.join(new)}")
        ms: list[Mutant] = []
        for name in names:
            found = mutants_of(t.path, name, fns[name], source)
            if len(found) > max_per_function:
                k = max_per_function
                notes.append(f"{t.path}::{name}: {k} of {len(found)} mutants (evenly spaced)")
                found = [found[(i * len(found)) // k] for i in range(k)]
            ms.extend(found)
        plans.append(Plan(t, tests, ms))
    return plans


# -- running ---------------------------------------------------------------------------------
# What a worker's copy holds: the packages, the tests, this tool and the pytest config (not
# logs/, bench/ or anything else a working tree may have grown).
COPIED = ("qball_common", "onboard", "groundstation", "sim_vehicle", "tests", "tools",
          "pyproject.toml")


def _tree_files(root: Path) -> list[str]:
    """Tracked and new (not ignored) files of the working tree under COPIED."""
    out = subprocess.run(["git", "ls-files", "-z", "-co", "--exclude-standard"], cwd=root,
                         check=True, capture_output=True).stdout
    return [f for f in out.decode().split("\0") if f and f.split("/")[0] in COPIED]


# Imported once by each worker's server before it forks a pytest run per mutant (about 0.4 s
# saved per mutant); third-party only: the project's own modules must come fresh from the copy.
PRELOAD = ("numpy", "pytest", "pymavlink.dialects.v20.common", "mcap.reader", "mcap.writer",
           "zstandard")
PROJECT = ("qball_common", "onboard", "groundstation", "sim_vehicle")


def serve() -> int:
    """Worker side: read JSON requests on stdin, run each in a forked child, answer on stdout.

    Request ``{"args": [...], "out": FILE}``: the child runs ``pytest.main(args)`` with its
    output in FILE. Answers: ``{"pid": N}`` at once, ``{"rc": N}`` when the child ended.
    """
    import importlib
    import json

    for name in PRELOAD:
        importlib.import_module(name)
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in PROJECT)
    if leaked:
        print(json.dumps({"error": f"preloading imported project modules: {leaked}"}), flush=True)
        return 2
    import pytest

    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:  # child: its own session, so a timeout kills whatever it started
            os.setsid()
            fd = os.open(req["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            rc = 3
            try:
                rc = int(pytest.main(req["args"]))
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(rc)
        print(json.dumps({"pid": pid}), flush=True)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"rc": os.waitstatus_to_exitcode(status)}), flush=True)
    return 0


class Worker:
    """A private copy of the tree and a server process in it that runs one mutant at a time."""

    def __init__(self, base: Path, index: int, files: list[str]) -> None:
        self.dir = base / f"w{index}"
        for f in files:
            src = ROOT / f
            if src.is_file() and "__pycache__" not in src.parts:
                dst = self.dir / f
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
        # No bytecode: a mutant of the same size written within the same second as the
        # original would otherwise be read from a stale .pyc. One BLAS thread per worker.
        self.env = dict(os.environ, PYTHONPATH=str(self.dir), PYTHONDONTWRITEBYTECODE="1",
                        PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                        MKL_NUM_THREADS="1")
        self.env.pop("PYTEST_ADDOPTS", None)
        self.out = self.dir / ".mutate-out.txt"
        self.server: subprocess.Popen[str] | None = None
        self.answers: queue.Queue[dict[str, object]] = queue.Queue()

    def start(self) -> str | None:
        """Start the server; None if it runs and the copy imports its own sources."""
        code = ("import qball_common.link, onboard.core, groundstation.metrics as m;"
                "print(qball_common.link.__file__); print(onboard.core.__file__);"
                "print(m.__file__)")
        r = subprocess.run([sys.executable, "-c", code], cwd=self.dir, env=self.env,
                           capture_output=True, text=True, timeout=120)
        bad = [p for p in r.stdout.split() if not Path(p).is_relative_to(self.dir)]
        if r.returncode != 0:
            return (r.stderr.strip().splitlines() or ["?"])[-1]
        if bad:
            return f"imports {bad} instead of the copy in {self.dir}"
        self.server = subprocess.Popen(
            [sys.executable, str(self.dir / "tools" / "mutate.py"), "--serve"], cwd=self.dir,
            env=self.env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        threading.Thread(target=self._read, daemon=True).start()
        first = self.answers.get(timeout=120)
        return None if first.get("ready") else str(first.get("error", first))

    def _read(self) -> None:
        import json

        assert self.server is not None and self.server.stdout is not None
        for line in self.server.stdout:
            self.answers.put(json.loads(line))
        self.answers.put({"rc": -1, "gone": True})

    def stop(self) -> None:
        if self.server is not None and self.server.stdin is not None:
            self.server.stdin.close()
            try:
                self.server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()

    def _pytest(self, tests: tuple[str, ...], timeout_s: float) -> tuple[int | None, float]:
        """(pytest's exit code or None on timeout, seconds) of one forked run."""
        import json

        assert self.server is not None and self.server.stdin is not None
        args = ["-x", "-q", "-rfE", "-p", "no:cacheprovider", "-o", "addopts=",
                f"--basetemp={self.dir / '.pytest-tmp'}", *tests]
        t0 = time.monotonic()
        self.server.stdin.write(json.dumps({"args": args, "out": str(self.out)}) + "\n")
        self.server.stdin.flush()
        pid = int(self.answers.get(timeout=60)["pid"])  # type: ignore[call-overload]
        try:
            rc = int(self.answers.get(timeout=timeout_s)["rc"])  # type: ignore[call-overload]
            return rc, time.monotonic() - t0
        except queue.Empty:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)  # the forked run we started, and its children
            self.answers.get(timeout=60)  # the server reports the killed run
            return None, time.monotonic() - t0

    def run(self, tests: tuple[str, ...], timeout_s: float,
            m: Mutant | None = None) -> tuple[str, float, str]:
        """(result, seconds, detail): result is passed/failed/timeout/error."""
        path = self.dir / m.path if m is not None else None
        original = path.read_bytes() if path is not None else b""
        try:
            if m is not None and path is not None:
                mutated = apply(original, m)
                try:
                    compile(mutated, str(path), "exec")
                except SyntaxError as exc:
                    return "error", 0.0, f"mutant does not compile: {exc}"
                path.write_bytes(mutated)
            rc, dt = self._pytest(tests, timeout_s)
            if rc is None:
                return "timeout", dt, f"no result in {timeout_s:.0f} s"
            if rc == 0:
                return "passed", dt, ""
            text = self.out.read_text(errors="replace") if self.out.exists() else ""
            if rc in (1, 2):  # tests failed / collection broke (the mutant showed)
                hit = re.search(r"^(?:FAILED|ERROR) (\S+)", text, re.M)
                return "failed", dt, hit.group(1).split("::")[-1] if hit else "collection"
            if rc < 0:  # the test process died of a signal: the mutant showed too
                return "failed", dt, f"crash (signal {-rc})"
            return "error", dt, f"pytest exit {rc}: " + text.strip()[-300:]
        finally:
            if path is not None:
                path.write_bytes(original)


def load_equivalents(path: Path) -> dict[str, str]:
    if not path.exists():
        return {}
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    out = {}
    for e in data.get("equivalent", []):
        if not e.get("id") or not str(e.get("reason", "")).strip():
            raise SystemExit(f"{path}: every [[equivalent]] needs an id and a reason: {e}")
        out[str(e["id"])] = str(e["reason"])
    return out


def run_all(workers: list[Worker], plans: list[Plan],
            jobs: list[tuple[Plan, Mutant]]) -> list[tuple[str, float, str]] | None:
    """Every job's (result, seconds, detail), or None if the unmutated tests do not pass."""
    for w in workers:
        why = w.start()
        if why:
            print(f"error: the tree copy does not run its own sources: {why}")
            return None
    # The unmutated tests must pass; their time sets each target's per-mutant timeout.
    timeouts: dict[str, float] = {}
    for p in plans:
        res, dt, detail = workers[0].run(p.tests, 600.0)
        if res != "passed":
            print(f"error: the unmutated tests of {p.target.path} do not pass ({res}: "
                  f"{detail}): {' '.join(p.tests)}")
            return None
        timeouts[p.target.path] = max(20.0, 5.0 * dt)
        print(f"baseline {p.target.path}: {len(p.tests)} test files pass in {dt:.1f} s "
              f"(timeout per mutant {timeouts[p.target.path]:.0f} s)", flush=True)
    free: queue.Queue[Worker] = queue.Queue()
    for w in workers:
        free.put(w)
    lock = threading.Lock()
    done = [0]

    def one(job: tuple[Plan, Mutant]) -> tuple[str, float, str]:
        p, m = job
        w = free.get()
        try:
            res, dt, detail = w.run(p.tests, timeouts[m.path], m)
        finally:
            free.put(w)
        with lock:
            done[0] += 1
            print(f"[{done[0]}/{len(jobs)}] {res:7s} {dt:5.1f} s {m.path}:{m.line} "
                  f"{m.function}: {_short(m.code, 50)} [{m.change}]", flush=True)
        return res, dt, detail

    with ThreadPoolExecutor(max_workers=len(workers)) as pool:
        return list(pool.map(one, jobs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="parallel workers, each on its own copy of the tree (default 2)")
    ap.add_argument("--target", action="append", default=[],
                    help="only this target file (repeatable), e.g. qball_common/link.py")
    ap.add_argument("--function", action="append", default=[],
                    help="only functions whose name contains this (repeatable)")
    ap.add_argument("--max-per-function", type=int, default=80,
                    help="at most this many mutants of one function (evenly spaced)")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--equivalents", type=Path, default=EQUIVALENT_FILE,
                    help="the reviewed equivalent mutants (default tools/mutants_equivalent.toml)")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)  # a worker's server
    args = ap.parse_args(argv)
    if args.serve:
        return serve()

    t_start = time.monotonic()
    notes: list[str] = []
    targets = tuple(t for t in TARGETS if not args.target or t.path in args.target)
    unknown = set(args.target) - {t.path for t in TARGETS}
    if unknown:
        ap.error(f"not a target: {', '.join(sorted(unknown))}")
    plans = plan(targets, args.max_per_function, notes)
    if args.function:
        for p in plans:
            p.mutants = [m for m in p.mutants if any(s in m.function for s in args.function)]
    equivalents = load_equivalents(args.equivalents)
    total = sum(len(p.mutants) for p in plans)
    for n in notes:
        print(f"note: {n}")
    if args.list:
        for p in plans:
            for m in p.mutants:
                print(f"{m.path}:{m.line}  {m.id}")
        print(f"{total} mutants")
        return 0
    print(f"{total} mutants in {len(plans)} files, {args.jobs} workers", flush=True)

    jobs = [(p, m) for p in plans for m in p.mutants]
    with tempfile.TemporaryDirectory(prefix="qball-mutate-") as tmp:
        workers = [Worker(Path(tmp), i, _tree_files(ROOT)) for i in range(max(1, args.jobs))]
        try:
            results = run_all(workers, plans, jobs)
        finally:
            for w in workers:
                w.stop()
    if results is None:
        return 2
    rows = []
    killed = timeouts_n = errors = 0
    survivors: list[Mutant] = []
    for (_, m), (res, _dt, detail) in zip(jobs, results, strict=True):
        if res == "failed":
            killed += 1
            verdict = f"killed ({detail})"
        elif res == "timeout":
            killed += 1
            timeouts_n += 1
            verdict = "killed (timeout)"
        elif res == "passed":
            survivors.append(m)
            verdict = "SURVIVED (equivalent)" if m.id in equivalents else "SURVIVED"
        else:
            errors += 1
            verdict = f"error: {detail}"
        rows.append((f"{m.path}:{m.line}", m.function, f"{_short(m.code, 56)} [{m.change}]",
                     verdict))
    if rows:
        w0, w1, w2 = (max(len(r[i]) for r in rows) for i in range(3))
        print()
        print(f"{'file:line':{w0}}  {'function':{w1}}  {'mutation':{w2}}  result")
        for r in rows:
            print(f"{r[0]:{w0}}  {r[1]:{w1}}  {r[2]:{w2}}  {r[3]}")
    new = [m for m in survivors if m.id not in equivalents]
    ran = {m.id for _, m in jobs}
    surv_ids = {m.id for m in survivors}
    print()
    for n in notes:
        print(f"note: {n}")
    for eid in sorted(equivalents):
        if eid in ran and eid not in surv_ids:
            print(f"note: listed as equivalent but killed (remove it from "
                  f"{args.equivalents.name}): {eid}")
        elif eid not in ran and not args.target and not args.function:
            print(f"note: listed as equivalent but no longer generated (stale): {eid}")
    print(f"{killed} killed ({timeouts_n} by timeout), {len(survivors)} survived "
          f"({len(survivors) - len(new)} known equivalent, {len(new)} not), {errors} errors; "
          f"{total} mutants in {time.monotonic() - t_start:.0f} s")
    if survivors:
        print("survivors:")
        for m in survivors:
            tag = f"equivalent: {equivalents[m.id]}" if m.id in equivalents else "NOT REVIEWED"
            print(f"  {m.path}:{m.line}  {m.id}\n      {tag}")
    return 1 if new or errors else 0


if __name__ == "__main__":
    sys.exit(main())
