"""Command-line declarations both programs share: the ``--lockstep`` / ``--realtime`` pair.

The emulator and the autopilot run in the same clock mode (DESIGN: lockstep by default), so the
pair is declared once: the same flags, the same ``lockstep`` destination and default; only the
help texts say what each program does in that mode.
"""

from __future__ import annotations

import argparse

__all__ = ["add_clock_mode"]


def add_clock_mode(ap: argparse.ArgumentParser, lockstep_help: str, realtime_help: str) -> None:
    """``--lockstep`` (default) or ``--realtime``, mutually exclusive, into ``args.lockstep``."""
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help=lockstep_help)
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help=realtime_help)
