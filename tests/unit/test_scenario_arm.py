"""GroundClient.arm_when_ready (the scenario runner and the benches arm with it): a
TEMPORARILY_REJECTED (no position estimate yet) is retried for a bounded time, any other
refusal raises at once."""

from __future__ import annotations

import time
from typing import Any

import pytest

from groundstation.client import CommandRefused, GroundClient
from qball_common.link import mavlink

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


class _Client(GroundClient):
    """The real arm_when_ready over a fake arm and pump (no link)."""

    def __init__(self, answers: list[int]) -> None:  # no GroundClient.__init__: no link
        self.answers = answers
        self.calls = 0
        self.pumped = 0

    def arm(self, armed: bool = True, force: bool = False) -> int:
        self.calls += 1
        r = self.answers.pop(0) if self.answers else mavlink.MAV_RESULT_ACCEPTED
        if r != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(ARM, r)
        return r

    def pump(self, timeout_s: float = 0.02) -> list[Any]:
        self.pumped += 1
        time.sleep(timeout_s)  # as the real pump waits for messages
        return []


def test_temporarily_rejected_is_retried_until_accepted() -> None:
    c = _Client([mavlink.MAV_RESULT_TEMPORARILY_REJECTED] * 3)
    c.arm_when_ready()
    assert c.calls == 4 and c.pumped == 3


def test_denied_raises_at_once_and_a_lasting_rejection_after_the_wait() -> None:
    c = _Client([mavlink.MAV_RESULT_DENIED])
    with pytest.raises(CommandRefused, match="DENIED"):
        c.arm_when_ready()
    assert c.calls == 1
    c = _Client([mavlink.MAV_RESULT_TEMPORARILY_REJECTED] * 1000)
    with pytest.raises(CommandRefused, match="TEMPORARILY_REJECTED"):
        c.arm_when_ready(wait_s=0.2)
    assert 2 <= c.calls <= 10
