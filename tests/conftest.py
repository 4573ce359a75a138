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
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1", ... in a worker only
    count = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if worker and count:  # nested in a lane the session was given, if any
        os.environ[PORT_LANE_ENV] = worker_lane(int(worker[2:]), int(count),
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
