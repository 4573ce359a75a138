"""Edges of the scenario validation that `make mutate` (tools/mutate.py) found untested.

Inclusive bounds (take-off by_s and tolerance, event windows, end and visit radii, the published
target's tolerance, the truth window of a waypoint), the documented defaults of the [expect]
keys, the message of each malformed-table error, and the reasons' wording when nothing was
recorded. Every flight here is a handful of samples written out by hand, with distances that
are exact in binary floating point so an edge is really on the edge.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from groundstation.metrics import FlightArrays
from groundstation.validation import (
    Expectations,
    ExpectError,
    check_flight,
    mission_completed,
)


def _flight(
    t: list[float],
    ned: list[tuple[float, float, float]],
    ref_t: list[float] | None = None,
    ref: list[tuple[float, float, float]] | None = None,
    **kw: Any,
) -> FlightArrays:
    """Truth at ``t`` (NED, m); the published target ``ref`` at ``ref_t`` (default: none)."""
    e = np.zeros(0)
    tt = np.asarray(t, dtype=float)
    base: dict[str, Any] = dict(
        truth_t_s=tt, truth_ned_m=np.asarray(ned, dtype=float).reshape(-1, 3),
        ref_t_s=np.asarray(ref_t or [], dtype=float),
        ref_ned_m=np.asarray(ref or [], dtype=float).reshape(-1, 3),
        att_t_s=e, roll_rad=e, pitch_rad=e, pwm_t_s=e, pwm_duty=np.zeros((0, 4)),
        pwm_armed=np.zeros(0, dtype=bool), qp_us=e, tick_us=e, events=(), messages_recorded=0)
    base.update(kw)
    return FlightArrays(**base)


# -- Expectations.from_toml: defaults and values ---------------------------------------------------
def test_tolerances_default_to_the_documented_5_cm_and_given_ones_are_kept() -> None:
    exp = Expectations.from_toml({"takeoff": {"alt_m": 0.8},
                                  "end": {"n": 0.0, "e": 0.0, "alt_m": 0.8}})
    assert (exp.takeoff_alt_m, exp.takeoff_by_s, exp.takeoff_tol_m) == (0.8, math.inf, 0.05)
    assert (exp.end, exp.end_tol_m) == ((0.0, 0.0, 0.8), 0.05)
    exp = Expectations.from_toml({"takeoff": {"alt_m": 0.8, "by_s": 9, "tol_m": 0.2},
                                  "end": {"n": 1, "e": 2, "alt_m": 0.5, "tol_m": 0.3},
                                  "visit_radius_m": 0.3})
    assert (exp.takeoff_by_s, exp.takeoff_tol_m) == (9.0, 0.2)
    assert (exp.end, exp.end_tol_m) == ((1.0, 2.0, 0.5), 0.3)
    assert exp.visit_radius_m == 0.3


def test_an_event_without_a_window_is_open_on_both_sides() -> None:
    exp = Expectations.from_toml({"events": [{"text": "SIM: fault applied"}],
                                  "mission_completed": False})
    (ev,) = exp.events
    assert (ev.text, ev.after_s, ev.by_s) == ("SIM: fault applied", -math.inf, math.inf)
    assert exp.mission_completed is False


# -- Expectations.from_toml: malformed tables ------------------------------------------------------
@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"events": {"text": "SIM: fault applied"}},
         "[expect] events: a list of { text, after_s, by_s } tables"),
        ({"mission_completed": 1}, "[expect] mission_completed: true or false"),
        ({"mission_completed": "yes"}, "[expect] mission_completed: true or false"),
        ({"takeoff": 0.8}, "[expect] takeoff: a table { alt_m, by_s, tol_m }"),
        ({"end": [0.0, 0.0, 0.8]}, "[expect] end: a table { alt_m, e, n, tol_m }"),
        ({"events": ["SIM: fault applied"]},
         "[expect] events[0]: a table { after_s, by_s, text }"),
        ({"takeoff": {"alt_m": 0.8, "bys": 3.0}}, "[expect] takeoff: unknown key(s) ['bys']"),
        ({"end": {"n": 0, "e": 0, "alt_m": 1, "tolm": 0.1, "x": 1}},
         "[expect] end: unknown key(s) ['tolm', 'x']"),
        ({"events": [{"text": "a", "before_s": 3}]},
         "[expect] events[0]: unknown key(s) ['before_s']"),
    ],
)
def test_a_malformed_expect_table_is_an_error_that_names_it(
    doc: dict[str, Any], message: str
) -> None:
    with pytest.raises(ExpectError) as info:
        Expectations.from_toml(doc)
    assert str(info.value) == message


# -- mission_completed -----------------------------------------------------------------------------
def test_mission_completed_needs_the_last_item_of_a_non_empty_mission() -> None:
    fa = _flight([0.0], [(0.0, 0.0, 0.0)], reached=((3.0, 0),))
    assert mission_completed(fa, 1) is True  # one item: seq 0 is the last
    assert mission_completed(fa, 2) is False
    # an empty mission is never completed, whatever the recording says was reached
    assert mission_completed(_flight([0.0], [(0.0, 0.0, 0.0)], reached=((3.0, -1),)), 0) is False
    assert mission_completed(_flight([0.0], [(0.0, 0.0, 0.0)]), 0) is False


def test_the_last_item_reached_is_0_of_n_when_none_was() -> None:
    exp = Expectations(mission_completed=True)
    assert check_flight(_flight([0.0], [(0.0, 0.0, 0.0)]), exp, 4) == (
        False, ["mission not completed: last item reached 0 of 4"])


# -- take-off --------------------------------------------------------------------------------------
def test_take_off_reached_exactly_at_by_s_counts() -> None:
    fa = _flight([0.0, 6.0, 12.0, 13.0],
                 [(0, 0, 0.0), (0, 0, -0.25), (0, 0, -0.75), (0, 0, -0.75)])
    exp = Expectations(takeoff_alt_m=0.75, takeoff_by_s=12.0, takeoff_tol_m=0.125)
    assert check_flight(fa, exp, 0) == (False, [])
    early = Expectations(takeoff_alt_m=0.75, takeoff_by_s=11.5, takeoff_tol_m=0.125)
    assert check_flight(fa, early, 0)[1] == ["take-off not reached: 0.25 of 0.75 m by 11.5 s"]


def test_take_off_tolerance_is_inclusive() -> None:
    fa = _flight([0.0, 5.0], [(0, 0, 0.0), (0, 0, -0.5)])  # 0.5 m: 0.25 below 0.75
    assert check_flight(fa, Expectations(takeoff_alt_m=0.75, takeoff_tol_m=0.25), 0)[1] == []
    assert check_flight(fa, Expectations(takeoff_alt_m=0.75, takeoff_tol_m=0.125), 0)[1] == [
        "take-off not reached: 0.50 of 0.75 m by inf s"]


def test_no_truth_before_by_s_is_a_take_off_of_zero() -> None:
    fa = _flight([2.0, 3.0], [(0, 0, -0.8), (0, 0, -0.8)])
    exp = Expectations(takeoff_alt_m=0.8, takeoff_by_s=1.0)
    assert check_flight(fa, exp, 0)[1] == ["take-off not reached: 0.00 of 0.80 m by 1.0 s"]


# -- events ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("at", [24.0, 26.0])
def test_an_event_on_either_edge_of_its_window_counts(at: float) -> None:
    exp = Expectations.from_toml(
        {"events": [{"text": "SIM: fault applied", "after_s": 24.0, "by_s": 26.0}]})
    fa = _flight([0.0], [(0, 0, 0.0)], events=((at, "1/25", f"SIM: fault applied t={at}"),))
    assert check_flight(fa, exp, 0) == (False, [])


def test_a_missing_event_with_a_one_sided_window_says_the_window() -> None:
    fa = _flight([0.0], [(0, 0, 0.0)])
    by = Expectations.from_toml({"events": [{"text": "SIM: payload released", "by_s": 5}]})
    assert check_flight(fa, by, 0)[1] == [
        "event 'SIM: payload released' not recorded between -inf and 5.0 s"]
    after = Expectations.from_toml({"events": [{"text": "SIM: payload released", "after_s": 5}]})
    assert check_flight(fa, after, 0)[1] == [
        "event 'SIM: payload released' not recorded between 5.0 and inf s"]
    anytime = Expectations.from_toml({"events": [{"text": "SIM: payload released"}]})
    assert check_flight(fa, anytime, 0)[1] == ["event 'SIM: payload released' not recorded"]


def test_only_the_autopilots_failsafe_or_abort_makes_a_flight_invalid() -> None:
    ev = ((5.0, "1/25", "SIM: mission aborted"), (6.0, "1/25", "failsafe injected"),
          (7.0, "255/190", "failsafe test aborted"))
    assert check_flight(_flight([0.0], [(0, 0, 0.0)], events=ev), Expectations(), 0) == (
        False, [])


# -- end -------------------------------------------------------------------------------------------
def test_end_position_without_truth_is_a_reason() -> None:
    exp = Expectations(end=(0.0, 0.0, 0.8))
    assert check_flight(_flight([], []), exp, 0)[1] == ["no truth recorded"]


def test_end_is_the_last_sample_and_its_tolerance_is_inclusive() -> None:
    fa = _flight([0.0, 1.0, 2.0], [(0, 0, -0.75), (0, 0, -0.75), (0, 0, -0.75)])
    assert check_flight(fa, Expectations(end=(0.0, 0.0, 1.0), end_tol_m=0.25), 0)[1] == []
    # only the last sample is where the mission left the vehicle
    fa = _flight([0.0, 1.0, 2.0], [(0, 0, -1.0), (0, 0, -1.0), (0.5, 0, -1.0)])
    assert check_flight(fa, Expectations(end=(0.0, 0.0, 1.0), end_tol_m=0.25), 0)[1] == [
        "ended 0.500 m from (0.00, 0.00, 1.00), more than 0.250 m"]


# -- visits ----------------------------------------------------------------------------------------
WP1, WP2 = (1.0, 0.0, 0.5), (1.0, 1.0, 0.5)


def _ned(p: tuple[float, float, float], dn: float = 0.0) -> tuple[float, float, float]:
    return (p[0] + dn, p[1], -p[2])


def test_a_target_published_in_the_first_sample_only_is_found() -> None:
    exp = Expectations(visit=(WP1,))
    fa = _flight([0.0, 1.0], [_ned(WP1), (0, 0, 0)], [0.0, 1.0], [_ned(WP1), (0, 0, 0)])
    assert check_flight(fa, exp, 0)[1] == []


def test_the_published_target_may_be_off_by_the_tolerance() -> None:
    wp = (0.0, 1.0, 0.5)  # north 0: a target 1 mm north is off by exactly 1e-3
    fa = _flight([0.0, 1.0], [(0, 0, 0), _ned(wp)], [0.0, 1.0], [(0, 0, 0), _ned(wp, 1e-3)])
    assert check_flight(fa, Expectations(visit=(wp,)), 0)[1] == []
    fa = _flight([0.0, 1.0], [(0, 0, 0), _ned(wp)], [0.0, 1.0], [(0, 0, 0), _ned(wp, 2e-3)])
    assert check_flight(fa, Expectations(visit=(wp,)), 0)[1] == [
        "waypoint 1 of 1 (0.00, 1.00, 0.50): the autopilot's target never went there"]


def test_truth_at_the_instant_a_target_is_published_counts() -> None:
    # WP1's window is [1, 2] (WP2 published at 2): truth is at WP1 only at 1.0, then at 2.0
    fa = _flight([0.0, 1.0, 1.5, 2.0, 3.0],
                 [(0, 0, 0), _ned(WP1), (0, 0, 0), _ned(WP1), _ned(WP2)],
                 [0.0, 1.0, 2.0], [(0, 0, 0), _ned(WP1), _ned(WP2)])
    exp = Expectations(visit=(WP1, WP2))
    assert check_flight(fa, exp, 0)[1] == []
    late = _flight([0.0, 1.0, 1.5, 2.0, 3.0],
                   [(0, 0, 0), (0, 0, 0), (0, 0, 0), _ned(WP1), _ned(WP2)],
                   [0.0, 1.0, 2.0], [(0, 0, 0), _ned(WP1), _ned(WP2)])
    assert check_flight(late, exp, 0)[1] == []  # at WP1 exactly when WP2 is published
    first = _flight([0.0, 1.0, 1.5, 2.0, 3.0],
                    [(0, 0, 0), _ned(WP1), (0, 0, 0), (0, 0, 0), _ned(WP2)],
                    [0.0, 1.0, 2.0], [(0, 0, 0), _ned(WP1), _ned(WP2)])
    assert check_flight(first, exp, 0)[1] == []  # at WP1 exactly when it is published


def test_a_waypoint_reached_only_after_the_next_target_is_not_visited() -> None:
    fa = _flight([0.0, 1.0, 2.0, 3.0, 4.0],
                 [(0, 0, 0), (0, 0, 0), (0, 0, 0), _ned(WP1), _ned(WP2)],
                 [0.0, 1.0, 2.0], [(0, 0, 0), _ned(WP1), _ned(WP2)])
    # in WP1's window [1, 2] truth is on the floor at the origin: sqrt(1 + 0.25) m away
    assert check_flight(fa, Expectations(visit=(WP1, WP2)), 0)[1] == [
        "waypoint 1 of 2 (1.00, 0.00, 0.50) not visited: closest 1.12 m (radius 0.10 m)"]


def test_the_visit_radius_is_inclusive() -> None:
    fa = _flight([0.0, 1.0], [(0, 0, 0), _ned(WP1, 0.25)], [0.0, 1.0], [(0, 0, 0), _ned(WP1)])
    assert check_flight(fa, Expectations(visit=(WP1,), visit_radius_m=0.25), 0)[1] == []
    assert check_flight(fa, Expectations(visit=(WP1,), visit_radius_m=0.125), 0)[1] == [
        "waypoint 1 of 1 (1.00, 0.00, 0.50) not visited: closest 0.25 m (radius 0.12 m)"]
