"""Session-wide setup of the suite, and the integration tests' shared fixture.

Under pytest-xdist (``make test`` runs the suite's CPU-bound part with ``-n CORES``) every
worker gets its own port lane (:func:`qball_common.link.free_port`): two workers never pick the
same free port in the moment between the pick and a child's bind, which the kernel alone does
not promise.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

from qball_common.link import PORT_LANE_ENV, worker_lane

if TYPE_CHECKING:
    from test_onboard_harness import Stack


def pytest_configure(config: pytest.Config) -> None:
    # an xdist worker only (a session started from inside a worker inherits its environment,
    # so the variables alone would make that session's controller take a lane too)
    worker = getattr(config, "workerinput", None)
    if worker is not None:  # nested in a lane the session was given, if any
        os.environ[PORT_LANE_ENV] = worker_lane(int(worker["workerid"][2:]),
                                                int(worker["workercount"]),
                                                os.environ.get(PORT_LANE_ENV))


@pytest.fixture
def stack() -> Iterator[Stack]:
    """A real sim-vehicle + onboard pair in lockstep with a ground client; both ended after."""
    # tests/integration is on sys.path once one of its modules is collected (rootdir imports)
    from test_onboard_harness import Stack

    s = Stack()
    try:
        s.start()
        yield s
    finally:
        s.close()
