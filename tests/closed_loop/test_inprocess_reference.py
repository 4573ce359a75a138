"""bench/inprocess.py: the stack's in-process reference flies its scenario and says so, and a
flight that did not fly it is reported invalid with the runner's reasons."""

from __future__ import annotations

import sys
from pathlib import Path

import loop
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import inprocess  # noqa: E402 - bench/ scripts are top-level modules, as bench/ imports them


def test_the_square_flown_in_process_is_valid_and_timed() -> None:
    r = inprocess.fly("square", "pid")
    assert r["valid"], r["reason"]
    assert r["reason"] == ""
    assert r["frames"] == 6000  # 0.5 s before arming + 59.5 s flown, every 10 ms frame
    assert r["x_realtime"] > 0 and r["cpu_s"] > 0
    # a 1 m square, a corner every 10 s: the tracking error is tens of cm, not zero or metres
    assert 0.05 < r["rms_m"] < 0.6


def test_a_flight_that_never_enters_auto_is_invalid_with_the_reasons(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(loop.Loop, "set_mode", lambda self, name: None)
    r = inprocess.fly("square", "pid")
    assert not r["valid"]
    assert "take-off not reached" in r["reason"]
    assert "mission not completed" in r["reason"]
