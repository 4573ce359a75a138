"""The controlled descent's metrics (groundstation.metrics.descent_metrics) and the scenario check
that uses them (``[expect] descent``, groundstation.validation). Every expected number is worked
out by hand from a made-up flight: truth at 100 Hz, 0.8 m until 25 s, then down at a constant
rate to the floor."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.metrics import FlightArrays, compute_metrics, descent_metrics, tilt_rad
from groundstation.validation import Expectations, ExpectError, check_flight

LOST = (25.2, "1/1", "authority lost: motor 1 at 72 %, max thrust 13.8 N < 15.1 N: descending")


def _flight(rate: float = 0.3, start_s: float = 25.2, tilt_rad: float = 0.02,
            spike: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, alt, tilt): 0.8 m until ``start_s``, then down at ``rate`` m/s to 0 and on the floor
    until 40 s; ``tilt_rad`` from the touchdown on; one sample ``spike`` m lower at 26 s."""
    t = np.arange(4001) / 100.0
    alt = np.clip(0.8 - rate * np.maximum(0.0, t - start_s), 0.0, None)
    alt[2600] -= spike
    td = start_s + 0.8 / rate
    tilt = np.where(t >= td, tilt_rad, 0.0)
    return t, alt, tilt


def test_a_constant_rate_descent() -> None:
    t, alt, tilt = _flight()
    d = descent_metrics([LOST], t, alt, t, tilt)
    assert d["authority_losses"] == 1
    assert d["descent_max_rate_m_s"] == pytest.approx(0.3)
    assert d["touchdown_rate_m_s"] == pytest.approx(0.3)
    assert d["touchdown_tilt_rad"] == pytest.approx(0.02)


def test_the_fastest_step_counts_and_the_touchdown_is_the_first_sample_at_5_cm() -> None:
    t, alt, tilt = _flight(spike=0.01)  # 1 cm lower for one sample: 1.3 m/s into it
    d = descent_metrics([LOST], t, alt, t, tilt)
    assert d["descent_max_rate_m_s"] == pytest.approx(0.003 / 0.01 + 1.0)
    # touchdown at 0.05 m: 25.2 + 0.75 / 0.3 = 27.7 s; its last 0.1 s at 0.3 m/s
    t2, alt2, _ = _flight()
    alt2[2770] = 0.05  # the touchdown sample (0.8 - 0.3 x 2.5 in floats may be a hair above)
    alt2[2771:] = 0.0  # a drop from 0.05 m after the touchdown (motors cut) does not count
    tilt2 = np.where(t2 >= 27.7, 0.04, 0.0)
    tilt2[2871:] = 0.5  # a bounce over 1 s after the touchdown is outside its second
    d2 = descent_metrics([LOST], t2, alt2, t2, tilt2)
    assert d2["descent_max_rate_m_s"] == pytest.approx(0.3)
    assert d2["touchdown_tilt_rad"] == pytest.approx(0.04)


def test_the_touchdown_rate_is_the_last_tenth_of_a_second() -> None:
    t, alt, tilt = _flight()
    # slower in the last 0.1 s before the touchdown at 27.7 s: 0.1 m/s
    k = (t > 27.6) & (t <= 27.7)
    alt[k] = alt[2760] - 0.1 * (t[k] - 27.6)
    alt[2770] = 0.05
    d = descent_metrics([LOST], t, alt, t, tilt)
    assert d["touchdown_rate_m_s"] == pytest.approx((alt[2760] - 0.05) / 0.1)


def test_nothing_without_an_announcement_or_a_touchdown() -> None:
    t, alt, tilt = _flight()
    none = descent_metrics([(25.2, "1/25", LOST[2]), (25.2, "1/1", "motor 1 at 72 %")],
                           t, alt, t, tilt)
    assert none == {"authority_losses": 0, "descent_max_rate_m_s": None,
                    "touchdown_rate_m_s": None, "touchdown_tilt_rad": None}
    hover = np.full_like(t, 0.8)
    d = descent_metrics([LOST, LOST], t, hover, t, tilt)
    assert d["authority_losses"] == 2 and d["descent_max_rate_m_s"] is None
    late = descent_metrics([(41.0, "1/1", LOST[2])], t, alt, t, tilt)
    assert late["authority_losses"] == 1 and late["touchdown_tilt_rad"] is None
    # announced on the floor already: a touchdown at once, no descent to measure
    floor = descent_metrics([(35.0, "1/1", LOST[2])], t, alt, t, tilt)
    assert floor["descent_max_rate_m_s"] is None and floor["touchdown_rate_m_s"] is None
    assert floor["touchdown_tilt_rad"] == pytest.approx(0.02)


def test_from_the_first_announcement_on() -> None:
    t, alt, tilt = _flight()
    alt[1000] = 0.75  # a dip at 10 s, before the announcement: not the descent
    d = descent_metrics([LOST], t, alt, t, tilt)
    assert d["descent_max_rate_m_s"] == pytest.approx(0.3)


def _arrays(t: np.ndarray, alt: np.ndarray, tilt: np.ndarray,
            events: tuple[tuple[float, str, str], ...]) -> FlightArrays:
    pos = np.zeros((t.size, 3))
    pos[:, 2] = -alt
    return FlightArrays.empty(truth_t_s=t, truth_ned_m=pos, att_t_s=t, roll_rad=tilt,
                              pitch_rad=np.zeros(t.size), events=events)


def test_compute_metrics_reports_them() -> None:
    t, alt, tilt = _flight()
    m = compute_metrics("unused", arrays=_arrays(t, alt, tilt, (LOST,)))
    assert m["authority_losses"] == 1
    assert m["descent_max_rate_m_s"] == pytest.approx(0.3)
    assert m["touchdown_tilt_rad"] == pytest.approx(0.02)  # the tilt of roll 0.02, pitch 0
    empty = compute_metrics("unused", arrays=FlightArrays.empty(events=(LOST,)))
    assert empty["authority_losses"] == 1 and empty["touchdown_tilt_rad"] is None


# ---------------------------------------------------------------- [expect] descent
DESCENT = {"descent": {"max_rate_m_s": 0.5, "touchdown_rate_m_s": 0.4,
                       "touchdown_tilt_rad": 0.05}}


def _check(fa: FlightArrays) -> list[str]:
    return check_flight(fa, Expectations.from_toml(DESCENT), 0)[1]


def test_a_controlled_descent_is_valid() -> None:
    t, alt, tilt = _flight()
    assert _check(_arrays(t, alt, tilt, (LOST,))) == []


@pytest.mark.parametrize(("kw", "reason"), [
    ({"rate": 0.6}, "descent rate 0.60 m/s beyond 0.50 m/s"),
    ({"tilt_rad": 0.06}, "touchdown tilt 0.06 rad beyond 0.05 rad"),
])
def test_each_bound_can_fail(kw: dict[str, float], reason: str) -> None:
    t, alt, tilt = _flight(**kw)
    reasons = _check(_arrays(t, alt, tilt, (LOST,)))
    assert reason in reasons, reasons


def test_the_touchdown_rate_bound_fails_alone() -> None:
    t, alt, tilt = _flight()
    k = (t > 27.6) & (t <= 27.7)  # the last 0.1 s at 0.45 m/s, the rest at 0.3
    alt[k] = alt[2760] - 0.45 * (t[k] - 27.6)
    alt[2770] = min(alt[2770], 0.05)
    alt[2771:] = np.minimum(alt[2771:], 0.0)
    reasons = _check(_arrays(t, alt, tilt, (LOST,)))
    assert len(reasons) == 1 and reasons[0].startswith("touchdown rate 0.4"), reasons


def test_no_announcement_no_touchdown_or_a_crash_is_invalid() -> None:
    t, alt, tilt = _flight()
    assert _check(_arrays(t, alt, tilt, ())) == [
        "no lost authority announced ('authority lost:')"]
    hover = np.full_like(t, 0.8)
    assert _check(_arrays(t, hover, tilt, (LOST,))) == [
        "no touchdown after the lost authority"]
    crash = (30.0, "1/1", "crash detected: alt error 0.80 m on the floor t=30.00, disarmed")
    assert _check(_arrays(t, alt, tilt, (LOST, crash))) == [f"autopilot: {crash[2]}"]
    other = (30.0, "1/25", crash[2])  # only the autopilot's own words count
    assert _check(_arrays(t, alt, tilt, (LOST, other))) == []


@pytest.mark.parametrize("bad", [{"max_rate_m_s": 0.5}, {"max_rate_m_s": 0.5,
                                 "touchdown_rate_m_s": 0.4, "touchdown_tilt_rad": 0.0},
                                 {"max_rate_m_s": 0.5, "touchdown_rate_m_s": 0.4,
                                  "touchdown_tilt_rad": 0.05, "x": 1}, 3])
def test_a_malformed_descent_table_names_the_key(bad: object) -> None:
    with pytest.raises(ExpectError, match="descent"):
        Expectations.from_toml({"descent": bad})


def test_the_bounds_are_read_in_order() -> None:
    exp = Expectations.from_toml({"descent": {"touchdown_tilt_rad": 0.1, "max_rate_m_s": 0.5,
                                              "touchdown_rate_m_s": 0.4}})
    assert exp.descent == (0.5, 0.4, 0.1)
    assert Expectations.from_toml({}).descent is None


# ---------------------------------------------------------------- edges, on exact binary times
def _steps() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples every 0.25 s; announced at 1.0 s (sample 4), 0.1 m down per sample from 0.8 m:
    the floor (0.0 m) at sample 12, 3.0 s; no tilt."""
    t = np.arange(40) * 0.25
    alt = np.clip(0.8 - 0.1 * np.maximum(0, np.arange(40) - 4), 0.0, None)
    return t, alt, np.zeros(40)


ANNOUNCED = [(1.0, "1/1", "authority lost: all motors at 70 %, max thrust 13.4 N < 13.7 N")]


def test_the_step_right_after_the_announcement_counts() -> None:
    t, alt, tilt = _steps()
    alt[5] = 0.6  # 0.8 -> 0.6 in the first step: 0.8 m/s
    d = descent_metrics(ANNOUNCED, t, alt, t, tilt)
    assert d["descent_max_rate_m_s"] == pytest.approx(0.8)


def test_the_touchdown_second_includes_both_of_its_ends() -> None:
    t, alt, tilt = _steps()
    tilt[12] = 0.3  # at the touchdown itself
    assert descent_metrics(ANNOUNCED, t, alt, t, tilt)["touchdown_tilt_rad"] == 0.3
    tilt[12], tilt[11], tilt[16], tilt[17] = 0.1, 0.5, 0.2, 0.6  # 1.0 s after it; before/after
    assert descent_metrics(ANNOUNCED, t, alt, t, tilt)["touchdown_tilt_rad"] == 0.2


def test_a_window_shorter_than_a_sample_takes_the_last_step() -> None:
    t, alt, tilt = _steps()
    alt[11] = 0.15  # the last step 0.15 -> 0.0 in 0.25 s: 0.6 m/s (two steps: 0.4 m/s)
    d = descent_metrics(ANNOUNCED, t, alt, t, tilt, rate_window_s=0.01)
    assert d["touchdown_rate_m_s"] == pytest.approx(0.6)
    d = descent_metrics(ANNOUNCED, t, alt, t, tilt, rate_window_s=0.5)
    assert d["touchdown_rate_m_s"] == pytest.approx(0.4)


def test_a_re_sent_sample_of_the_same_instant_is_no_step() -> None:
    t, alt, tilt = _steps()
    t, alt, tilt = np.insert(t, 8, t[7]), np.insert(alt, 8, alt[7]), np.insert(tilt, 8, 0.0)
    d = descent_metrics(ANNOUNCED, t, alt, t, tilt)
    assert d["descent_max_rate_m_s"] == pytest.approx(0.4)
    # the touchdown instant sent twice (above, then at the floor): no rate over zero time
    t2, alt2, tilt2 = _steps()
    t2, tilt2 = np.insert(t2, 12, 3.0), np.insert(tilt2, 12, 0.0)
    alt2 = np.insert(alt2, 12, 0.06)
    d2 = descent_metrics(ANNOUNCED, t2, alt2, t2, tilt2, rate_window_s=0.01)
    assert d2["touchdown_rate_m_s"] is None
    assert d2["descent_max_rate_m_s"] == pytest.approx(0.4)


def test_a_metric_on_its_bound_is_within_it_and_none_is_beyond_it() -> None:
    t, alt, tilt = _flight()
    fa = _arrays(t, alt, tilt, (LOST,))
    d = descent_metrics(fa.events, t, alt, t, tilt_rad(tilt, np.zeros(t.size)))  # as checked
    exact = {"descent": {"max_rate_m_s": d["descent_max_rate_m_s"],
                         "touchdown_rate_m_s": d["touchdown_rate_m_s"],
                         "touchdown_tilt_rad": d["touchdown_tilt_rad"]}}
    assert check_flight(fa, Expectations.from_toml(exact), 0)[1] == []
    # announced on the floor: a touchdown at once, no descent rates to bound
    floor = _arrays(t, alt, tilt, ((35.0, "1/1", LOST[2]),))
    assert _check(floor) == ["descent rate none m/s beyond 0.50 m/s",
                             "touchdown rate none m/s beyond 0.40 m/s"]
    assert _check(FlightArrays.empty(events=(LOST,))) == ["no touchdown after the lost authority"]
