"""qball_common.quick_exit: the end the emulator, the autopilot and a campaign's flight process
take (atexit callbacks run, buffered output kept, the exit code given)."""

from __future__ import annotations

import subprocess
import sys

import pytest

_PROGRAM = """
import atexit, sys
from qball_common.quick_exit import quick_exit
atexit.register(lambda: print("atexit ran"))
print("buffered", end=" ")  # a pipe: block-buffered until flushed
sys.stderr.write("to stderr")
quick_exit({code})
print("never")
"""


@pytest.mark.parametrize(("code", "rc"), [(3, 3), (0, 0), (None, 0)])
def test_atexit_runs_output_is_kept_and_the_code_given(code: int | None, rc: int) -> None:
    p = subprocess.run([sys.executable, "-c", _PROGRAM.format(code=code)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == rc
    assert p.stdout == "buffered atexit ran\n"
    assert p.stderr == "to stderr"


def test_a_usage_error_still_ends_the_usual_way() -> None:
    """argparse's SystemExit(2) never reaches quick_exit: the message and the code stand."""
    p = subprocess.run([sys.executable, "-m", "sim_vehicle", "--rate-hz", "fast"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--rate-hz" in p.stderr
