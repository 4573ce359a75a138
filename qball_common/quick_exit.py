"""A program's end without the interpreter's teardown: :func:`quick_exit`.

At exit Python frees every module and object one by one: about 50 ms of CPU for the emulator
after a flight (5 ms for an empty interpreter; numpy, pymavlink's dialect and the flight's state
make the rest), 20-30 ms for the autopilot, as long for a campaign's flight process. A scenario
runner ends both children on every flight and waits for them, and a campaign worker waits for
its flight process, so that teardown is time of every run. The programs finish their own work
first (files closed by ``with`` and ``finally``, their last lines on stderr); then
:func:`quick_exit` runs the ``atexit`` callbacks, flushes stdout and stderr and leaves with
``os._exit``. Only for processes without threads of their own (the emulator, the autopilot, the
campaign's flight process); a program's ``SystemExit`` (a usage error, ``--help``) and an
uncaught exception end it the usual way.
"""

from __future__ import annotations

import atexit
import os
import sys
from typing import NoReturn

__all__ = ["flush_stdio", "quick_exit"]


def flush_stdio() -> None:
    """Flush stdout and stderr (a stream closed, or replaced by None, is left)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass


def quick_exit(code: int | None) -> NoReturn:
    """Run the ``atexit`` callbacks, flush stdout and stderr, end the process with ``code``
    (None: 0) without the interpreter's teardown."""
    try:
        atexit._run_exitfuncs()
    finally:
        flush_stdio()
        os._exit(0 if code is None else int(code))
