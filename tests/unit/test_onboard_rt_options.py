"""onboard's real-time options: bad values are usage errors (exit 2, one line naming the flag),
and --lateness-log writes one "start_ns lateness_us" line per kept tick."""

from __future__ import annotations

import collections
import types

import pytest

from onboard.process import parse_args, write_lateness_log


@pytest.mark.parametrize(("argv", "needle"), [
    (["--rt-priority", "10"], "--rt-priority: only with --realtime"),
    (["--realtime", "--rt-priority", "0"], "--rt-priority 0: must be within 1..99"),
    (["--realtime", "--rt-priority", "100"], "--rt-priority 100: must be within 1..99"),
    (["--realtime", "--rt-guard-us", "-5"], "--rt-guard-us -5.0: must be within 0..100000"),
    (["--realtime", "--rt-guard-us", "nan"], "--rt-guard-us nan: must be within 0..100000"),
])
def test_bad_real_time_options_are_usage_errors(argv: list[str], needle: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parse_args(argv)
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_good_real_time_options_parse() -> None:
    o = parse_args(["--realtime", "--rt-priority", "20", "--rt-guard-us", "250",
                    "--lateness-log", "/tmp/x.log"])
    assert (o.lockstep, o.rt_priority, o.rt_guard_us, o.lateness_log) == (
        False, 20, 250.0, "/tmp/x.log")


def test_lateness_log_lines(tmp_path) -> None:
    proc = types.SimpleNamespace(tick_ns=collections.deque([10, 20, 30]),
                                 lateness_us=collections.deque([1.25, 50.0, 7.0]))
    path = tmp_path / "late.log"
    write_lateness_log(proc, str(path))  # type: ignore[arg-type]
    assert path.read_text().splitlines() == ["10 1.2", "20 50.0", "30 7.0"]
