"""Shared fixtures of the integration tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from test_onboard_harness import Stack


@pytest.fixture
def stack() -> Iterator[Stack]:
    """A real sim-vehicle + onboard pair in lockstep with a ground client; both ended after."""
    s = Stack()
    try:
        s.start()
        yield s
    finally:
        s.close()

