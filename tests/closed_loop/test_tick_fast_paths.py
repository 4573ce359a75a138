"""The fast tick (issue 4) keeps the telemetry: the same message set and rates, off the ticks
that run the outer loops, HZN_* equal to the controllers' horizons, TICK_US the whole tick."""

from __future__ import annotations

import collections
import types
from typing import Any

import numpy as np
import pytest
from loop import Loop

import onboard.core
from onboard.control.mpc import IntegralMpc
from onboard.control.types import AXES

PER_TELEMETRY = ["LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION",
                 "POSITION_TARGET_LOCAL_NED", "SERVO_OUTPUT_RAW", "NVF:TICK_US", "NVF:QP_US",
                 "NVF:QP_IT", "NVF:LATE_US", "NVF:U_NOR", "NVF:U_EAS", "NVF:U_ALT"]


def _name(m: Any) -> str:
    t = m.get_type()
    if t == "NAMED_VALUE_FLOAT":
        return "NVF:" + (m.name if isinstance(m.name, str) else m.name.decode())
    if t == "DEBUG_FLOAT_ARRAY":
        return "DFA:" + (m.name if isinstance(m.name, str) else m.name.decode())
    return t


def _fly(lp: Loop, seconds: float) -> list[tuple[float, bool, list[Any]]]:
    """Per tick: vehicle time, whether the outer loops ran, the messages to the ground."""
    ticks = []
    for _ in range(int(round(seconds * 100))):
        before = [lp.ap.stack.last_cmd.get(a) for a in AXES]
        n0 = len(lp.out_msgs)
        lp.run(0.01)
        ran = any(lp.ap.stack.last_cmd.get(a) is not b for a, b in zip(AXES, before, strict=True))
        ticks.append((lp.log[-1][0], ran, lp.out_msgs[n0:]))
    return ticks


@pytest.mark.parametrize("ctrl", [0, 1])  # mpc, mpc-efficient
def test_telemetry_set_and_rates_kept_off_outer_ticks(ctrl: int) -> None:
    lp = Loop({"CTRL_TYPE": ctrl})
    lp.arm_and_takeoff(0.8)
    _fly(lp, 2.5)  # take-off under way, airborne
    ticks = _fly(lp, 3.0)
    per_s: dict[int, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    outer_ticks = 0
    for t, ran, msgs in ticks:
        names = [_name(m) for m in msgs]
        if ran:
            outer_ticks += 1
            assert not set(names) & set(PER_TELEMETRY + ["DFA:HZN_N", "BATTERY_STATUS"]), (
                t, names)
        for n in names:
            per_s[int(t + 1e-6)][n] += 1
    assert outer_ticks == 60  # 20 Hz outer loops over 3 s
    n_ticks = collections.Counter(int(t + 1e-6) for t, _, _ in ticks)
    full = [s for s, n in n_ticks.items() if n == 100]  # whole seconds inside the window
    assert len(full) >= 2
    for s in full:
        for n in PER_TELEMETRY:
            assert per_s[s][n] == 20, (s, n, per_s[s][n])
        for n in ("DFA:HZN_N", "DFA:HZN_E", "DFA:HZN_A"):
            assert per_s[s][n] == 5, (s, n, per_s[s][n])
        assert per_s[s]["BATTERY_STATUS"] == 2, (s, per_s[s]["BATTERY_STATUS"])


def test_hzn_equals_controller_horizon() -> None:
    lp = Loop()
    lp.arm_and_takeoff(0.8)
    _fly(lp, 2.0)
    seen = 0
    for _ in range(150):
        ticks = _fly(lp, 0.01)
        for m in ticks[-1][2]:
            if _name(m).startswith("DFA:HZN_"):
                axis = AXES["NEA".index(_name(m)[-1])]
                ctrl = lp.ap.stack.controllers[axis]
                assert isinstance(ctrl, IntegralMpc)  # the default controller
                want = ctrl.predicted_horizon()
                assert want is not None
                assert m.data[0] == pytest.approx(ctrl.ts_s)
                k = min(57, len(want))
                assert np.allclose(np.array(m.data[1:1 + k]), want[:k], rtol=0, atol=1e-6)
                seen += 1
    assert seen >= 3 * 5  # 1.5 s of 5 Hz horizons on three axes


def test_tick_us_includes_telemetry(monkeypatch: pytest.MonkeyPatch) -> None:
    """A fake clock in the core that stands still except while telemetry is built (+500 us):
    TICK_US reports 500 us, so the telemetry is inside the measured tick."""
    clock = [0.0]
    monkeypatch.setattr(onboard.core, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    lp = Loop()
    real = lp.ap.telemetry.send

    def slow_telemetry(*a: Any) -> None:
        clock[0] += 500e-6
        real(*a)

    monkeypatch.setattr(lp.ap.telemetry, "send", slow_telemetry)
    lp.arm_and_takeoff(0.8)
    ticks = _fly(lp, 2.0)
    vals = [m.value for _, _, msgs in ticks for m in msgs if _name(m) == "NVF:TICK_US"]
    assert len(vals) >= 35
    assert vals[1:] == pytest.approx([500.0] * (len(vals) - 1), abs=1e-6)
