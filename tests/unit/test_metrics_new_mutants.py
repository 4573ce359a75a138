"""Edges of the new flight metrics that `make mutate` (tools/mutate.py) found untested.

The counters (CTL_N/SAT_N, OUT_N/SOFT_N) as flight_from_messages reads them and as
counter_share_pct takes their share over a window (its edges, a window that starts after the
first sample, one that ends before it), the thrust of a duty (Eq. 3.7) and its per-window std,
which STATUSTEXTs carry their own time and which MISSION_ITEM_REACHED count, and when the
fault recovery is computed at all. Each expected value is written out by hand, not taken from
groundstation.metrics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from groundstation.metrics import (
    FlightArrays,
    compute_metrics,
    counter_share_pct,
    flight_from_messages,
    hover_thrust_std_n,
    takeoff_command_s,
    thrust_from_duty_n,
)


def _row(topic: str, log_s: float, **d: Any) -> tuple[str, int, int, dict[str, Any]]:
    return (topic, int(round(log_s * 1e9)), 0, d)


def _named(name: str, log_s: float, value: float, **d: Any) -> tuple[str, int, int, dict[str, Any]]:
    return _row(f"/mavlink/1/1/NAMED_VALUE_FLOAT/{name}", log_s, value=value, **d)


def _truth(log_s: float, ms: int) -> tuple[str, int, int, dict[str, Any]]:
    return _row("/mavlink/1/25/LOCAL_POSITION_NED", log_s, time_boot_ms=ms, x=0, y=0, z=-1)


def _arrays(**kw: Any) -> FlightArrays:
    return FlightArrays.empty(**kw)


# -- flight_from_messages --------------------------------------------------------------------------
def test_each_counter_goes_to_its_own_array_at_the_ctl_n_time_in_seconds() -> None:
    rows = [
        _named("CTL_N", 1.0, 10.0, time_boot_ms=2500),
        _named("SAT_N", 1.0, 3.0),
        _named("LATE_US", 1.0, 9.0),  # a named value nobody reads, before OUT_N and SOFT_N
        _named("OUT_N", 1.0, 4.0),
        _named("SOFT_N", 1.0, 1.0),
        _named("CTL_N", 2.0, 20.0, time_boot_ms=3500),
        _named("SAT_N", 2.0, 5.0),
        _named("OUT_N", 2.0, 6.0),
        _named("SOFT_N", 2.0, 2.0),
    ]
    fa = flight_from_messages(rows)
    assert fa.counters_t_s.tolist() == [2.5, 3.5]
    assert fa.ctl_n.tolist() == [10.0, 20.0]
    assert fa.sat_n.tolist() == [3.0, 5.0]
    assert fa.out_n.tolist() == [4.0, 6.0]
    assert fa.soft_n.tolist() == [1.0, 2.0]


def test_only_the_autopilots_mission_item_reached_counts() -> None:
    rows = [
        _truth(1.0, 10_000), _truth(2.0, 20_000),
        _row("/mavlink/1/1/MISSION_ITEM_REACHED", 1.5, seq=3),
        _row("/mavlink/1/25/MISSION_ITEM_REACHED", 1.5, seq=7),
        _row("/mavlink/255/190/MISSION_ITEM_REACHED", 1.6, seq=8),
    ]
    assert flight_from_messages(rows).reached == ((15.0, 3),)


def test_the_autopilots_and_the_emulators_sim_texts_carry_their_time_others_do_not() -> None:
    rows = [
        _truth(1.0, 10_000), _truth(2.0, 20_000),
        _row("/mavlink/1/1/STATUSTEXT", 1.5, text="takeoff to 0.50 m (mission) t=2.00"),
        _row("/mavlink/1/25/STATUSTEXT", 1.5, text="lockstep t=9.00"),  # not "SIM: "
        _row("/mavlink/255/190/STATUSTEXT", 1.5, text="ground t=4"),
    ]
    # the emulator's text without "SIM: " takes the vehicle time of its last truth sample
    # before it in the file; the ground's own, its receive time on the truth's
    assert [(t, src) for t, src, _ in flight_from_messages(rows).events] == [
        (2.0, "1/1"), (20.0, "1/25"), (15.0, "255/190")]


def test_a_text_without_t_takes_its_senders_last_stamped_tick_not_a_late_receive_time() -> None:
    """A ground that reads late stamps seconds of vehicle time with one receive time (stop 20's
    CI: an envelope flight's "mission complete" at ~100 s read as 150 s). The autopilot's text
    and MISSION_ITEM_REACHED take the time of its SERVO_OUTPUT_RAW / set-point / named value
    sent before them; the emulator's, its last truth sample."""
    late = 9.0  # everything below read in one batch at this receive time
    rows = [
        _truth(1.0, 10_000), _truth(2.0, 20_000),  # read in time
        _truth(late, 95_000),
        _row("/mavlink/1/1/SERVO_OUTPUT_RAW", late, time_usec=99_990_000,
             **{f"servo{i}_raw": 1700 for i in range(1, 5)}),
        _row("/mavlink/1/1/MISSION_ITEM_REACHED", late, seq=4),
        _row("/mavlink/1/1/STATUSTEXT", late, text="mission complete"),
        _row("/mavlink/1/1/POSITION_TARGET_LOCAL_NED", late, time_boot_ms=120_000, type_mask=0,
             x=0.0, y=0.0, z=-0.8),
        _row("/mavlink/1/1/STATUSTEXT", late, text="mode LOITER"),
        _named("CTL_N", late, 1.0, time_boot_ms=130_000),
        _row("/mavlink/1/1/STATUSTEXT", late, text="landed"),
        _truth(late, 150_000),
        _row("/mavlink/1/25/STATUSTEXT", late, text="lockstep held"),
    ]
    fa = flight_from_messages(rows)
    assert [(t, text) for t, _src, text in fa.events] == [
        (99.99, "mission complete"), (120.0, "mode LOITER"), (130.0, "landed"),
        (150.0, "lockstep held")]
    assert fa.reached == ((99.99, 4),)


# -- takeoff_command_s -----------------------------------------------------------------------------
def test_the_take_off_command_is_the_autopilots_first() -> None:
    ev = [(1.0, "1/25", "takeoff to 0.80 m"), (2.0, "1/1", "mode GUIDED"),
          (3.0, "1/1", "takeoff to 0.80 m (mission) t=3.00"), (4.0, "1/1", "takeoff to 1.0 m")]
    assert takeoff_command_s(ev) == 3.0
    assert takeoff_command_s(ev[:2]) is None
    assert takeoff_command_s([]) is None


# -- thrust ----------------------------------------------------------------------------------------
def test_thrust_of_a_duty_is_k_motor_times_the_duty_above_the_dead_band() -> None:
    duty = np.array([[0.07, 0.06, 0.05, 0.1], [0.08, 0.08, 0.08, 0.08]])
    # 120 N * (0.01 + 0 + 0 + 0.04) and 120 N * 4 * 0.02
    np.testing.assert_allclose(thrust_from_duty_n(duty), [6.0, 9.6], rtol=1e-12)
    np.testing.assert_allclose(thrust_from_duty_n(duty, 100.0), [5.0, 8.0], rtol=1e-12)


def test_hover_thrust_std_needs_two_samples_in_a_window_and_counts_exactly_two() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    duty = np.repeat(np.array([[0.07], [0.07], [0.08], [0.09]]), 4, axis=1)  # 4.8, 4.8, 9.6, 14.4
    assert hover_thrust_std_n(t, duty, [(1.0, 2.0)]) == pytest.approx(2.4)  # std(4.8, 9.6)
    assert hover_thrust_std_n(t, duty, [(0.0, 0.5), (2.5, 3.0)]) is None  # one sample each
    assert hover_thrust_std_n(t, duty, [(0.0, 1.0), (1.0, 2.0)]) == pytest.approx(2.4)
    assert hover_thrust_std_n(t[:0], duty[:0], [(0.0, 3.0)]) is None


# -- counter_share_pct -----------------------------------------------------------------------------
def test_counter_share_over_the_whole_log() -> None:
    t = np.array([0.0, 1.0, 2.0])
    ctl, sat = np.array([10.0, 20.0, 40.0]), np.array([3.0, 5.0, 11.0])
    assert counter_share_pct(t, ctl, sat) == 27.5  # 11 of 40 from 0
    assert counter_share_pct(t[:1], ctl[:1], sat[:1]) == 30.0  # one sample: 3 of 10 from 0
    assert counter_share_pct(t[:0], ctl[:0], sat[:0]) is None
    assert counter_share_pct(t[:0], ctl[:0], sat[:0], (0.0, 5.0)) is None


def test_counter_share_of_a_window_that_starts_after_the_first_sample() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    ctl, sat = np.array([10.0, 20.0, 40.0, 80.0]), np.array([1.0, 3.0, 9.0, 19.0])
    # before the window: the last sample before its start (t = 1: 20, 3)
    assert counter_share_pct(t, ctl, sat, (2.0, 3.0)) == pytest.approx(100 * 16 / 60)
    assert counter_share_pct(t, ctl, sat, (1.5, 3.0)) == pytest.approx(100 * 16 / 60)
    # a start on the second sample: the first sample (10, 1) is before the window
    assert counter_share_pct(t, ctl, sat, (1.0, 3.0)) == pytest.approx(100 * 18 / 70)
    assert counter_share_pct(t, ctl, sat, (0.5, 2.5)) == pytest.approx(100 * 8 / 30)
    # a start on the first sample: nothing before it, counted from 0
    assert counter_share_pct(t, ctl, sat, (0.0, 3.0)) == pytest.approx(100 * 19 / 80)


def test_counter_share_window_ending_on_or_before_the_first_sample() -> None:
    t = np.array([1.0, 2.0, 3.0])
    ctl, sat = np.array([4.0, 8.0, 12.0]), np.array([1.0, 2.0, 6.0])
    assert counter_share_pct(t, ctl, sat, (0.0, 1.0)) == 25.0  # the end is inclusive
    assert counter_share_pct(t, ctl, sat, (0.0, 0.5)) is None  # no sample yet
    assert counter_share_pct(t, ctl, sat, (0.0, 2.0)) == 25.0


def test_counter_share_of_a_single_tick_and_of_none() -> None:
    t = np.array([0.0, 1.0])
    assert counter_share_pct(t, np.array([5.0, 6.0]), np.array([2.0, 3.0]), (1.0, 1.0)) == 100.0
    assert counter_share_pct(t, np.array([5.0, 6.0]), np.array([2.0, 2.0]), (1.0, 1.0)) == 0.0
    assert counter_share_pct(t, np.array([5.0, 5.0]), np.array([2.0, 2.0]), (1.0, 1.0)) is None


# -- compute_metrics: when the fault recovery is computed ------------------------------------------
def _fault_flight(alt: list[float], sp_alt: float, t_fault: float) -> FlightArrays:
    t = np.arange(float(len(alt)))
    pos = np.column_stack([np.zeros(t.size), np.zeros(t.size), -np.asarray(alt)])
    return _arrays(truth_t_s=t, truth_ned_m=pos, ref_t_s=np.array([0.0]),
                   ref_ned_m=np.array([[0.0, 0.0, -sp_alt]]),
                   events=((t_fault, "1/25", f"SIM: fault applied t={t_fault:.2f}"),))


def test_the_fault_sample_itself_can_leave_the_band() -> None:
    fa = _fault_flight([1.0, 0.5, 1.0, 1.0, 1.0, 1.0], 1.0, 1.0)  # 50 cm low at the fault only
    m = compute_metrics("unused.mcap", arrays=fa)
    assert m["fault_recovery_s"] == 1.0  # back in the band at 2 s, held 2 s by 4 s


def test_before_the_fault_the_band_does_not_count() -> None:
    fa = _fault_flight([0.0, 0.0, 1.0, 1.0, 1.0, 1.0], 1.0, 2.0)  # on the floor before it
    m = compute_metrics("unused.mcap", arrays=fa)
    assert m["fault_recovery_s"] is None
    assert m["fault_max_alt_loss_m"] == 0.0


def test_an_error_on_the_band_edge_has_not_left_the_band() -> None:
    # sp 0.05 m, truth on the floor once after the fault: the error is the 5 cm band exactly
    fa = _fault_flight([0.05, 0.05, 0.0, 0.05, 0.05, 0.05], 0.05, 1.0)
    assert compute_metrics("unused.mcap", arrays=fa)["fault_recovery_s"] is None
    fa = _fault_flight([1.0, 1.0, 0.75, 1.0, 1.0, 1.0], 1.0, 1.0)  # 25 cm, exact in binary
    m = compute_metrics("unused.mcap", arrays=fa, recovery_band_m=0.25, recovery_hold_s=2.0)
    assert m["fault_recovery_s"] is None
    m = compute_metrics("unused.mcap", arrays=fa, recovery_band_m=0.125, recovery_hold_s=2.0)
    assert m["fault_recovery_s"] == 2.0  # back at 3 s, held until 5 s
