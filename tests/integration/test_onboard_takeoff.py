"""Issue 4, test 1: arm and take off to 0.8 m with the real processes (lockstep)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from test_onboard_harness import ARMED, Stack

from qball_common.ids import MODES
from qball_common.link import mavlink

ALT_M = 0.8
PWM_LO, PWM_HI = 1200, 2000  # SERVO_OUTPUT_RAW carries duty * 20000: 0.06 .. 0.1


@pytest.fixture
def stack() -> Iterator[Stack]:
    # Telemetry at the tick rate: SERVO_OUTPUT_RAW then shows every duty the loop sent.
    s = Stack(params={"TELEM_RATE_HZ": 100, "TELEM_CTL_HZ": 100})
    try:
        s.start()
        yield s
    finally:
        s.close()


def test_takeoff_settles_within_2_cm_with_duties_in_working_range(stack: Stack) -> None:
    client = stack.client
    assert client is not None
    stack.spin_vt(0.5)
    t_cmd = stack.vt_s  # vehicle time before the arm command left: disarmed until then
    assert client.arm(True) == mavlink.MAV_RESULT_ACCEPTED
    t_arm = stack.vt_s
    stack.spin_vt(0.5)  # armed on the floor: idle, no lift-off
    assert max(a for _, _, _, a in stack.truth_between(t_arm, stack.vt_s)) < 0.005
    assert client.takeoff(ALT_M) == mavlink.MAV_RESULT_ACCEPTED
    t_to = stack.vt_s
    stack.spin_vt(ALT_M / 0.16 + 10.0)  # 5 s ramp (thesis: 0.8 m in 5 s), then settle
    hb = stack.heartbeats[-1].msg
    assert hb.base_mode & ARMED and hb.custom_mode == MODES["GUIDED"]
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    # Settled: the truth altitude over the last 3 s within 2 cm of 0.8 m, no drift sideways.
    tail = stack.truth_between(stack.vt_s - 3.0, stack.vt_s)
    assert len(tail) > 250
    alt_err = max(abs(a - ALT_M) for _, _, _, a in tail)
    xy_err = max(max(abs(n), abs(e)) for _, n, e, _ in tail)
    assert alt_err < 0.02, f"altitude error {alt_err:.4f} m"
    assert xy_err < 0.05, f"horizontal drift {xy_err:.4f} m"
    # Duties: disarmed at the stop (<= 0.06), armed always within 0.06 .. 0.1.
    before = [r for r in stack.servo if r.vt_s < t_cmd]
    after = [r for r in stack.servo if r.vt_s > t_arm + 0.05]
    assert before and all(max(_pwm(r.msg)) <= PWM_LO for r in before)
    pwm = [p for r in after for p in _pwm(r.msg)]
    assert min(pwm) >= PWM_LO and max(pwm) <= PWM_HI, (min(pwm), max(pwm))
    # One SERVO_OUTPUT_RAW per tick seen (>= 95 % after the climb started: every duty checked).
    n_ticks = int(round((stack.vt_s - t_to) * 100))
    n_seen = len([r for r in stack.servo if r.vt_s > t_to])
    assert n_seen >= 0.95 * n_ticks, (n_seen, n_ticks)
    # Eq. (3.7) at hover: duty = 0.06 + m g / (4 K_motor) = 0.06 + 1.4 * 9.81 / 480 = 0.0886.
    hover = [sum(_pwm(r.msg)) / 4 / 20000 for r in after if r.vt_s > stack.vt_s - 3.0]
    assert abs(sum(hover) / len(hover) - 0.0886) < 0.002


def _pwm(msg: object) -> list[int]:
    return [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw]  # type: ignore[attr-defined]
