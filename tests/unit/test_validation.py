"""A flight is valid only if it did what its scenario says: each check fails on a flight that
violates it, with a reason a user can read, and passes on one that does not."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.metrics import FlightArrays
from groundstation.validation import Expectations, ExpectError, check_flight

CORNERS = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]


def square(
    legs: int = 4,
    lag_s: float = 3.0,
    events: tuple[tuple[float, str, str], ...] = (),
    reached_last: bool = True,
    climb_to: float = 0.8,
) -> FlightArrays:
    """A 60 s square at 0.8 m: target steps at 20, 30, 40, 50 s; truth follows ``lag_s`` late
    (first-order, 1 s). ``legs`` < 4 leaves the target at the earlier corner (the old bug)."""
    t = np.arange(6000) / 100.0
    tgt = np.zeros((t.size, 3))
    tgt[:, 2] = -np.clip((t - 5.0) * 0.16, 0.0, 0.8)
    for i, (n, e) in enumerate(CORNERS[:legs]):
        sel = t >= 20.0 + 10.0 * i
        tgt[sel, 0], tgt[sel, 1] = n, e
    pos = np.zeros_like(tgt)
    for k in range(1, t.size):  # 1 s time constant
        pos[k] = pos[k - 1] + (tgt[k - 1] - pos[k - 1]) * 0.01
    pos[:, 2] = np.maximum(pos[:, 2], -climb_to)
    reached = tuple((50.0 + 5.0, s) for s in range(10 if reached_last else 9))
    return FlightArrays(
        truth_t_s=t, truth_ned_m=pos, ref_t_s=t, ref_ned_m=tgt, att_t_s=t,
        roll_rad=np.zeros(t.size), pitch_rad=np.zeros(t.size), pwm_t_s=np.zeros(0),
        pwm_duty=np.zeros((0, 4)), pwm_armed=np.zeros(0, bool), qp_us=np.zeros(0),
        tick_us=np.zeros(0), events=events, messages_recorded=0, reached=reached,
    )


EXP = Expectations.from_toml({
    "takeoff": {"alt_m": 0.8, "by_s": 12.0, "tol_m": 0.05},
    "visit_radius_m": 0.1,
    "visit": [[n, e, 0.8] for n, e in CORNERS],
    "end": {"n": 0.0, "e": 0.0, "alt_m": 0.8, "tol_m": 0.05},
    "events": [{"text": "SIM: fault applied", "after_s": 24.0, "by_s": 26.0}],
    "mission_completed": True,
})
FAULT = ((25.0, "1/25", "SIM: fault applied t=25.00"),)


def test_a_flight_that_flew_its_square_is_valid() -> None:
    done, reasons = check_flight(square(events=FAULT), EXP, 10)
    assert (done, reasons) == (True, [])


def test_three_legs_are_not_a_square() -> None:
    done, reasons = check_flight(square(legs=3, events=FAULT, reached_last=False), EXP, 10)
    assert not done
    assert any("waypoint 4 of 4 (0.00, 0.00, 0.80): the autopilot's target never went there"
               in r for r in reasons), reasons
    assert "mission not completed: last item reached 9 of 10" in reasons
    assert any(r.startswith("ended 1.000 m from (0.00, 0.00, 0.80)") for r in reasons), reasons


def test_a_take_off_that_stays_low_is_named_with_its_altitude() -> None:
    _, reasons = check_flight(square(events=FAULT, climb_to=0.46), EXP, 10)
    assert "take-off not reached: 0.46 of 0.80 m by 12.0 s" in reasons


def test_a_waypoint_not_reached_within_the_radius() -> None:
    fa = square(events=FAULT)
    pos = fa.truth_ned_m.copy()
    pos[(fa.truth_t_s >= 30) & (fa.truth_t_s <= 40.05), 1] *= 0.5  # the (1, 1) leg stops half way
    fa2 = FlightArrays(**{**{f: getattr(fa, f) for f in fa.__slots__}, "truth_ned_m": pos})
    _, reasons = check_flight(fa2, EXP, 10)
    bad = [r for r in reasons if r.startswith("waypoint 2 of 4 (1.00, 1.00, 0.80) not visited")]
    assert bad and "closest 0.5" in bad[0], reasons


def test_waypoints_out_of_order_fail() -> None:
    exp = Expectations.from_toml({"visit": [[0.0, 1.0, 0.8], [1.0, 0.0, 0.8]]})
    _, reasons = check_flight(square(), exp, 10)
    assert reasons == ["waypoint 2 of 2 (1.00, 0.00, 0.80): the autopilot's target never went "
                       "there"]


def test_a_missing_or_late_event_fails() -> None:
    _, reasons = check_flight(square(), EXP, 10)
    assert reasons == ["event 'SIM: fault applied' not recorded between 24.0 and 26.0 s"]
    late = ((30.0, "1/25", "SIM: fault applied t=30.00"),)
    _, reasons = check_flight(square(events=late), EXP, 10)
    assert reasons == ["event 'SIM: fault applied' not recorded between 24.0 and 26.0 s "
                       "(seen at 30.0 s)"]


def test_the_autopilots_own_abort_and_failsafe_are_reasons() -> None:
    ev = FAULT + ((15.0, "1/1", "takeoff not reached: 0.46 of 0.80 m, aborted"),
                  (40.0, "1/1", "failsafe: geofence -> LOITER"))
    _, reasons = check_flight(square(events=ev), EXP, 10)
    assert reasons == ["autopilot: takeoff not reached: 0.46 of 0.80 m, aborted",
                       "autopilot: failsafe: geofence -> LOITER"]


def test_bad_expect_tables_name_the_key() -> None:
    with pytest.raises(ExpectError, match="unknown key"):
        Expectations.from_toml({"takeof": {}})
    with pytest.raises(ExpectError, match="takeoff alt_m: a finite number"):
        Expectations.from_toml({"takeoff": {"by_s": 3}})
    with pytest.raises(ExpectError, match="visit: a list of"):
        Expectations.from_toml({"visit": [[1, 2]]})
    with pytest.raises(ExpectError, match="tol_m: must be > 0"):
        Expectations.from_toml({"end": {"n": 0, "e": 0, "alt_m": 1, "tol_m": 0}})
    with pytest.raises(ExpectError, match="events\\[0\\]: text"):
        Expectations.from_toml({"events": [{"after_s": 1}]})
