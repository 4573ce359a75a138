"""groundstation.launch.raise_on_sigterm: a SIGTERM ends the flight even when its raise is lost.

The CI run of stop 20 caught the runner exiting 0 after a SIGTERM: the handler's raise landed
inside the link's decoder, whose ``except Exception`` drops a bad datagram, and the flight flew
on. These tests swallow the raise the same way and check the mark still ends the loop.
"""

from __future__ import annotations

import os
import signal

import pytest

from groundstation.launch import Terminated, raise_if_terminated, raise_on_sigterm


def _swallowed_sigterm() -> bool:
    """Deliver SIGTERM to this process inside an ``except Exception``; True if it raised."""
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        return False
    except Exception:  # noqa: BLE001 - the decoder's catch-all, on purpose
        return True


def test_a_swallowed_raise_still_ends_the_flight_loop() -> None:
    before = raise_on_sigterm()
    try:
        raise_if_terminated()  # nothing yet: the loop goes on
        assert _swallowed_sigterm()
        with pytest.raises(Terminated, match=r"terminated \(SIGTERM\)"):
            raise_if_terminated()
    finally:
        signal.signal(signal.SIGTERM, before)


def test_a_new_flight_starts_without_the_last_ones_mark() -> None:
    before = raise_on_sigterm()
    try:
        assert _swallowed_sigterm()
        signal.signal(signal.SIGTERM, before)
        before = raise_on_sigterm()  # the next flight in this process
        raise_if_terminated()
    finally:
        signal.signal(signal.SIGTERM, before)
