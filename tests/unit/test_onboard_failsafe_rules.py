"""The failsafe rule table and its evaluation, alone: no sockets, no autopilot, crafted signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.estimator import Estimate
from onboard.failsafes import (
    FAILSAFES,
    Action,
    FailsafeMonitor,
    Phase,
    Rearm,
    Rule,
    Transition,
    VehicleLinkWatch,
    link_signals,
    vehicle_signals,
)
from onboard.params import ParamStore
from qball_common.ids import MODES

RULES = {r.name: r for r in FAILSAFES}


def _est(n: float = 0.0, e: float = 0.0, alt: float = 1.0, roll: float = 0.0,
         pitch: float = 0.0, yaw: float = 0.0) -> Estimate:
    return Estimate(np.array([n, e, -alt]), np.zeros(3), np.array([roll, pitch, yaw]),
                    np.zeros(3), 0.0, True)


def test_the_table_names_trigger_threshold_and_action_of_each_failsafe() -> None:
    got = {r.name: (r.phase, r.signal, r.threshold, r.above, r.action, r.rearm) for r in FAILSAFES}
    assert got == {
        "setpoint stream": (Phase.LINK, "sp_age_s", "FS_SP_TMO_S", True, Action.LOITER,
                            Rearm.CLEAR),
        "ground link": (Phase.LINK, "gcs_age_s", "FS_GCS_TMO_S", True, Action.LAND, Rearm.MODE),
        "tilt": (Phase.VEHICLE, "tilt_rad", "FS_TILT_RAD", True, Action.LEVEL, Rearm.HYSTERESIS),
        "geofence": (Phase.VEHICLE, "fence_excess_m", None, True, Action.LOITER_AT_FENCE,
                     Rearm.HYSTERESIS),
        "battery": (Phase.VEHICLE, "battery_v", "FS_BATT_V", False, Action.LAND, Rearm.NEVER),
    }
    # the order is the order of evaluation (an earlier action may change the mode)
    assert [r.name for r in FAILSAFES] == ["setpoint stream", "ground link", "tilt", "geofence",
                                           "battery"]
    assert (RULES["tilt"].clear_param, RULES["tilt"].clear_factor) == ("ENV_TILT_RAD", 0.5)
    assert (RULES["ground link"].enable, RULES["geofence"].enable) == ("FS_GCS_ENABLE",
                                                                        "FENCE_ENABLE")
    assert RULES["battery"].off_at_zero and not RULES["tilt"].off_at_zero


def test_every_threshold_and_switch_is_a_served_parameter() -> None:
    p = ParamStore()
    for r in FAILSAFES:
        for name in (r.threshold, r.enable, r.clear_param):
            if name is not None:
                assert math.isfinite(p[name]), (r.name, name)


def test_clear_rule_fires_once_and_rearms_inside() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    sp = RULES["setpoint stream"]
    tmo = p["FS_SP_TMO_S"]
    assert m.evaluate(sp, tmo, p, MODES["GUIDED"]) is None  # strictly above the timeout
    t = m.evaluate(sp, tmo + 1e-9, p, MODES["GUIDED"])
    assert t == Transition(sp, tmo + 1e-9) and m.active("setpoint stream")
    assert m.evaluate(sp, tmo + 1.0, p, MODES["GUIDED"]) is None  # once
    assert m.evaluate(sp, None, p, MODES["LOITER"]) is None and not m.active("setpoint stream")
    assert m.evaluate(sp, tmo + 1.0, p, MODES["GUIDED"]) is not None  # re-armed


def test_mode_rule_fires_until_its_mode_is_in_effect_and_can_be_switched_off() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    gcs = RULES["ground link"]
    late = p["FS_GCS_TMO_S"] + 0.1
    assert m.evaluate(gcs, late, p, MODES["GUIDED"]) is not None
    assert m.evaluate(gcs, late, p, MODES["GUIDED"]) is not None  # not latched
    assert m.evaluate(gcs, late, p, MODES["LAND"]) is None
    assert m.evaluate(gcs, None, p, MODES["GUIDED"]) is None  # no heartbeat heard yet
    p.set("FS_GCS_ENABLE", 0)
    assert m.evaluate(gcs, late, p, MODES["GUIDED"]) is None


def test_hysteresis_rule_clears_below_half_the_envelope() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    tilt = RULES["tilt"]
    fs, env = p["FS_TILT_RAD"], p["ENV_TILT_RAD"]
    assert m.evaluate(tilt, fs, p, 0) is None
    fired = m.evaluate(tilt, fs + 0.01, p, 0)
    assert fired is not None
    assert fired.text == f"failsafe: tilt {fs + 0.01:.2f} rad -> attitude recovery"
    assert m.evaluate(tilt, 0.5 * env, p, 0) is None and m.active("tilt")  # strictly below
    cleared = m.evaluate(tilt, 0.5 * env - 1e-9, p, 0)
    assert cleared is not None and cleared.cleared and cleared.text == "attitude recovered"
    assert not m.active("tilt")


def test_never_rule_fires_once_below_and_is_off_at_zero() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    batt = RULES["battery"]
    vmin = p["FS_BATT_V"]
    assert m.evaluate(batt, vmin, p, 0) is None  # strictly below
    assert m.evaluate(batt, None, p, 0) is None  # no (finite) reading
    t = m.evaluate(batt, vmin - 0.1, p, 0)
    assert t is not None and t.text == f"failsafe: battery {vmin - 0.1:.2f} V -> LAND"
    assert m.evaluate(batt, vmin + 1.0, p, 0) is None and m.active("battery")  # never re-arms
    m2 = FailsafeMonitor()
    p.set("FS_BATT_V", 0.0)
    assert m2.evaluate(batt, -1.0, p, 0) is None


def test_a_switched_off_rule_keeps_its_latch() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    fence = RULES["geofence"]
    assert m.evaluate(fence, 0.1, p, 0) is not None
    p.set("FENCE_ENABLE", 0)
    assert m.evaluate(fence, -1.0, p, 0) is None and m.active("geofence")
    p.set("FENCE_ENABLE", 1)
    assert m.evaluate(fence, 0.1, p, 0) is None  # still the same breach


def test_check_applies_each_transition_before_the_next_rule() -> None:
    p, m = ParamStore(), FailsafeMonitor()
    mode = [MODES["GUIDED"]]
    seen: list[str] = []

    def apply(t: Transition) -> None:
        seen.append(t.rule.name)
        mode[0] = MODES["LAND"]  # as if the first action switched to LAND

    late = {"sp_age_s": 10.0, "gcs_age_s": 10.0}
    m.check(Phase.LINK, late, p, lambda: mode[0], apply)
    assert seen == ["setpoint stream"]  # ground link saw LAND already in effect


def test_signals() -> None:
    p = ParamStore()
    assert link_signals(10.0, 8.5, None) == {"sp_age_s": 1.5, "gcs_age_s": None}
    fence, ceiling = p["FENCE_XY_M"], p["FENCE_ALT_M"]
    home = (3.0, -2.0)
    s = vehicle_signals(_est(3.0 + fence, -2.0, 1.0, roll=0.1, pitch=-0.2), home, 11.0, p)
    assert s == {"tilt_rad": pytest.approx(0.2), "fence_excess_m": 0.0, "battery_v": 11.0}
    s = vehicle_signals(_est(3.0, -2.0 - fence - 0.5, ceiling + 1.0), home, math.nan, p)
    assert s["fence_excess_m"] == pytest.approx(1.0) and s["battery_v"] is None
    s = vehicle_signals(_est(math.nan, -2.0 + fence + 0.25, 0.0), home, 11.0, p)
    assert s["fence_excess_m"] == pytest.approx(0.25)  # a NaN axis does not hide the others


def test_tilt_is_the_larger_of_roll_and_pitch_and_never_yaw() -> None:
    p, home = ParamStore(), (0.0, 0.0)
    tilt = lambda **kw: vehicle_signals(_est(**kw), home, 11.0, p)["tilt_rad"]  # noqa: E731
    assert tilt(roll=-0.3, pitch=0.1) == pytest.approx(0.3)  # roll alone
    assert tilt(roll=0.1, pitch=-0.3) == pytest.approx(0.3)  # pitch alone (the crash check's)
    assert tilt(roll=0.05, pitch=0.0, yaw=3.0) == pytest.approx(0.05)  # yaw is no tilt


def test_vehicle_link_watch() -> None:
    w = VehicleLinkWatch()
    assert not w.expired(100.0, 0.5)  # no frame yet: nothing to lose
    assert not w.frame(1.0)
    assert not w.expired(1.5, 0.5) and w.expired(1.5 + 1e-9, 0.5) and w.lost
    assert not w.expired(3.0, 0.5)  # once
    w.seen(3.0)
    assert w.lost  # a re-sent frame does not end it
    assert w.frame(3.1) and not w.lost


def test_rule_is_frozen() -> None:
    with pytest.raises(AttributeError):
        RULES["tilt"].threshold = "X"  # type: ignore[misc]
    assert isinstance(RULES["tilt"], Rule)
