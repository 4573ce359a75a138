"""Issue 4, test 4: DO_GRIPPER release drops the emulator's payload; altitude comes back."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from test_onboard_harness import Stack

from qball_common.link import mavlink

ALT_M = 0.8
PAYLOAD_KG = 0.3
BODY_KG = 1.4  # Table 3.1


@pytest.fixture
def stack() -> Iterator[Stack]:
    s = Stack(payload_kg=PAYLOAD_KG)
    try:
        s.start()
        yield s
    finally:
        s.close()


def test_gripper_release_drops_payload_and_altitude_returns_within_5_cm(stack: Stack) -> None:
    client = stack.client
    assert client is not None
    stack.takeoff(ALT_M, settle_s=6.0)
    assert stack.sim_mass and abs(stack.sim_mass[-1][1] - (BODY_KG + PAYLOAD_KG)) < 1e-6
    before = stack.truth_between(stack.vt_s - 2.0, stack.vt_s)
    assert max(abs(a - ALT_M) for *_, a in before) < 0.03  # carrying 0.3 kg, settled
    assert client.gripper(release=True) == mavlink.MAV_RESULT_ACCEPTED
    t_cmd = stack.vt_s
    stack.spin_vt(12.0)
    # Truth: the emulator says the payload fell and its mass is the body's alone.
    released = stack.texts_matching("payload released")
    assert released and released[0].vt_s - t_cmd < 0.5
    assert abs(stack.sim_mass[-1][1] - BODY_KG) < 1e-6
    after = stack.truth_between(t_cmd, stack.vt_s)
    peak = max(a for *_, a in after)
    assert peak > ALT_M + 0.01  # the jump is real (Fig. 4.18-4.21): the test sees the event
    # Back within 5 cm and staying there: the last 4 s of the 12 s after the release.
    tail = stack.truth_between(stack.vt_s - 4.0, stack.vt_s)
    worst = max(abs(a - ALT_M) for *_, a in tail)
    assert worst < 0.05, f"altitude {worst:.3f} m off 8-12 s after release (peak {peak:.3f} m)"
