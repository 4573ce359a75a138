"""qball_common.cli_args: the clock-mode flags both programs declare through it."""

from __future__ import annotations

import argparse

import pytest

from onboard.process import parse_args
from qball_common.cli_args import add_clock_mode
from sim_vehicle.__main__ import build_parser


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="x")
    add_clock_mode(ap, lockstep_help="l", realtime_help="r")
    return ap


def test_lockstep_is_the_default_and_realtime_turns_it_off() -> None:
    assert _parser().parse_args([]).lockstep is True
    assert _parser().parse_args(["--lockstep"]).lockstep is True
    assert _parser().parse_args(["--realtime"]).lockstep is False


def test_both_at_once_is_a_usage_error() -> None:
    with pytest.raises(SystemExit) as e:
        _parser().parse_args(["--lockstep", "--realtime"])
    assert e.value.code == 2


def test_both_programs_read_the_same_flags() -> None:
    assert parse_args([]).lockstep is True and parse_args(["--realtime"]).lockstep is False
    ap = build_parser()
    assert ap.parse_args([]).lockstep is True and ap.parse_args(["--realtime"]).lockstep is False
