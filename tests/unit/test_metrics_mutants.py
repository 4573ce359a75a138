"""Edges of the flight metrics that `make mutate` (tools/mutate.py) found untested.

Inclusive windows and thresholds, empty inputs, time units, the armed flag of each PWM sample,
and the keys of compute_metrics that the synthetic flight of test_metrics.py leaves at their
defaults. Each expected value is written out by hand or computed here with numpy, not taken
from groundstation.metrics.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from groundstation.metrics import (
    FlightArrays,
    _clean,
    compute_metrics,
    fault_alt_loss_m,
    fault_recovery_s,
    flight_from_messages,
    payload_overshoot_pct,
    pwm_stats,
    tilt_rad,
    tracking_errors_m,
    wanted_topic,
    zoh,
)


def _arrays(**kw: Any) -> FlightArrays:
    return FlightArrays.empty(**kw)


def _metrics(**kw: Any) -> dict[str, Any]:
    opts = {k: kw.pop(k) for k in list(kw) if k in ("hold_windows_s", "window_s")}
    return compute_metrics("unused.mcap", arrays=_arrays(**kw), **opts)


# -- wanted_topic ----------------------------------------------------------------------------------
def test_wanted_topic_is_a_bool_and_needs_a_named_value_name() -> None:
    assert wanted_topic("/other/1/1/HEARTBEAT") is False
    assert wanted_topic("/mavlink/1/1/NAMED_VALUE_FLOAT") is False  # no name part
    assert wanted_topic("/mavlink/1/1/NAMED_VALUE_FLOAT/TICK_US") is True


# -- flight_from_messages ---------------------------------------------------------------------
def _row(topic: str, log_s: float, **d: Any) -> tuple[str, int, int, dict[str, Any]]:
    return (topic, int(round(log_s * 1e9)), 0, d)


def _hb(log_s: float, armed: bool, src: str = "1/1") -> tuple[str, int, int, dict[str, Any]]:
    return _row(f"/mavlink/{src}/HEARTBEAT", log_s, base_mode=129 if armed else 1)


def _pwm(log_s: float, t_usec: int) -> tuple[str, int, int, dict[str, Any]]:
    return _row("/mavlink/1/1/SERVO_OUTPUT_RAW", log_s, time_usec=t_usec,
                **{f"servo{i}_raw": 1700 for i in range(1, 5)})


def test_flight_from_messages_units_masks_named_values_and_count() -> None:
    rows = [
        _row("/other/topic", 0.5, x=1),  # not MAVLink: not counted
        _row("/mavlink/1/25/ATTITUDE", 1.0, time_boot_ms=1500, roll=0.1, pitch=-0.2),
        _pwm(1.0, 2_500_000),
        _row("/mavlink/1/1/POSITION_TARGET_LOCAL_NED", 1.0, time_boot_ms=1000, type_mask=0b001,
             x=1.0, y=2.0, z=-3.0),
        _row("/mavlink/1/1/POSITION_TARGET_LOCAL_NED", 1.1, time_boot_ms=1100, type_mask=0b100,
             x=1.0, y=2.0, z=-3.0),
        _row("/mavlink/1/1/NAMED_VALUE_FLOAT/TICK_US", 1.2, value=250.0),
        _row("/mavlink/1/1/NAMED_VALUE_FLOAT/QP_US", 1.2, value=40.0),
        _row("/mavlink/1/1/NAMED_VALUE_FLOAT/LATE_US", 1.2, value=9.0),
        _row("/mavlink/9/9/NAMED_VALUE_FLOAT/QP_US", 1.2, value=77.0),  # another source
        _row("/mavlink/1/1/SYS_STATUS", 1.3, load=5),  # an autopilot message nobody reads
        _row("/mavlink/1/1/NAMED_VALUE_FLOAT", 1.3, value=1.0),  # no name in the topic
        _row("/mavlink/1/1", 1.3, text="x"),  # no message name: counted, nothing read
    ]
    fa = flight_from_messages(rows)
    assert fa.messages_recorded == 11
    np.testing.assert_array_equal(fa.att_t_s, [1.5])
    np.testing.assert_array_equal(fa.pwm_t_s, [2.5])
    np.testing.assert_array_equal(fa.ref_ned_m, [[np.nan, 2.0, -3.0], [1.0, 2.0, np.nan]])
    np.testing.assert_array_equal(fa.tick_us, [250.0])
    np.testing.assert_array_equal(fa.qp_us, [40.0])


def test_each_pwm_sample_takes_the_autopilots_last_heartbeat_before_it() -> None:
    rows = [
        _pwm(0.5, 1),  # before any heartbeat: not armed
        _hb(1.0, armed=True),
        _pwm(1.5, 2),  # armed
        _hb(1.6, armed=False, src="255/190"),  # the ground station's heartbeat: ignored
        _pwm(1.7, 3),  # still armed
        _hb(2.0, armed=False),
        _pwm(2.5, 4),  # disarmed
    ]
    np.testing.assert_array_equal(flight_from_messages(rows).pwm_armed,
                                  [False, True, True, False])
    # no heartbeat at all: every sample counts as armed
    assert flight_from_messages([_pwm(0.5, 1)]).pwm_armed.tolist() == [True]


def test_statustext_times_from_the_truth_clock_or_nan_without_it() -> None:
    truth = [_row("/mavlink/1/25/LOCAL_POSITION_NED", s, time_boot_ms=ms, x=0, y=0, z=-1)
             for s, ms in ((1.0, 10_000), (2.0, 20_000))]
    text = _row("/mavlink/1/1/STATUSTEXT", 1.5, text="armed")
    sim = _row("/mavlink/1/25/STATUSTEXT", 1.5, text="SIM: fault applied t=33.50 mask=15")
    fa = flight_from_messages([*truth, text, sim])
    assert fa.events == ((15.0, "1/1", "armed"), (33.5, "1/25", sim[3]["text"]))
    (t, src, _), = flight_from_messages([text]).events
    assert math.isnan(t) and src == "1/1"


# -- pure functions --------------------------------------------------------------------------------
def test_zoh_with_one_reference_and_with_none() -> None:
    np.testing.assert_array_equal(zoh(np.array([0.0, 1.0, 2.0]), np.array([1.0]),
                                      np.array([[5.0, 6.0, 7.0]])),
                                  [[np.nan] * 3, [5.0, 6.0, 7.0], [5.0, 6.0, 7.0]])
    out = zoh(np.array([0.0, 1.0]), np.zeros(0), np.zeros((0, 3)))
    assert out.shape == (2, 3) and np.isnan(out).all()


def test_tracking_error_window_is_inclusive_keeps_low_samples_and_nan_rows_drop() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    pos = np.array([[0.1, 0, -1.0], [0.2, 0, -1.0], [0.3, 0, -0.05], [0.4, 0, -1.0],
                    [np.nan, 0, -1.0], [0.6, 0, -1.0], [0.7, 0, -1.0]])
    ref = np.array([[0.0, 0.0, -1.0]])
    tt, err = tracking_errors_m(t, pos, np.array([0.0]), ref, window_s=(1.0, 5.0))
    np.testing.assert_array_equal(tt, [1.0, 2.0, 3.0, 5.0])  # 2.0 near the floor counts
    np.testing.assert_allclose(err, [0.2, math.hypot(0.3, 0.95), 0.4, 0.6])


def test_payload_overshoot_window_is_inclusive_and_needs_a_positive_setpoint() -> None:
    t = np.array([0.0, 10.0, 15.0, 25.0, 26.0])
    alt = np.array([0.5, 0.9, 0.7, 1.0, 2.0])
    assert payload_overshoot_pct(t, alt, 10.0, 0.8, 15.0) == pytest.approx(25.0)  # t = 25 in
    assert payload_overshoot_pct(t, alt, 10.0, 0.8, 14.0) == pytest.approx(12.5)  # t = 10 in
    assert math.isnan(payload_overshoot_pct(t, alt, 30.0, 0.8))
    for sp in (0.0, -0.5):
        with pytest.raises(ValueError, match="setpoint_alt_m must be > 0"):
            payload_overshoot_pct(t, alt, 10.0, sp)


def test_fault_loss_window_end_is_inclusive_and_empty_is_nan() -> None:
    t = np.array([9.0, 10.0, 12.0, 25.0, 26.0])
    err = np.array([0.9, 0.1, 0.2, 0.3, 0.8])
    assert fault_alt_loss_m(t, err, 10.0, 15.0) == pytest.approx(0.3)
    assert math.isnan(fault_alt_loss_m(t, err, 30.0))


def test_recovery_counts_the_fault_sample_the_band_edge_and_an_exact_hold() -> None:
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    assert fault_recovery_s(t, np.full(5, 0.05), 0.0, band_m=0.05, hold_s=2.0) == 0.0
    err = np.array([0.2, 0.05, 0.05, 0.05, 0.05])
    assert fault_recovery_s(t, err, 0.0, band_m=0.05, hold_s=1.5) == 0.5
    assert fault_recovery_s(t, err, 0.0, band_m=0.05, hold_s=2.0) is None  # data ends first


def test_tilt_of_roll_and_pitch() -> None:
    roll, pitch = np.array([0.0, 0.3, 0.0, 0.2]), np.array([0.0, 0.0, -0.4, 0.1])
    want = np.arccos(np.cos(roll) * np.cos(pitch))
    np.testing.assert_allclose(tilt_rad(roll, pitch), want, atol=1e-12)


def test_pwm_band_edges_are_inside_and_no_armed_row_is_nan_nan_0() -> None:
    tol = 1e-4
    edge = np.array([[0.06 - tol, 0.1 + tol, 0.06, 0.1]])
    assert pwm_stats(edge, np.array([True]), tol) == (0.06 - tol, 0.1 + tol, 0)
    out = np.array([[0.06 - tol - 1e-6, 0.08, 0.08, 0.08], [0.08, 0.1 + tol + 1e-6, 0.08, 0.08]])
    assert pwm_stats(out, np.array([True, True]), tol)[2] == 2
    lo, hi, n = pwm_stats(out, np.array([False, False]), tol)
    assert math.isnan(lo) and math.isnan(hi) and n == 0


def test_clean_turns_none_nan_and_inf_into_none() -> None:
    assert [_clean(v) for v in (None, math.nan, math.inf, -math.inf)] == [None] * 4
    assert _clean(2) == 2.0 and isinstance(_clean(2), float)


# -- compute_metrics on arrays ----------------------------------------------------------------
def test_the_flight_window_starts_at_the_take_off_command() -> None:
    t = np.arange(6.0)
    alt = np.array([0.3, 0.3, 0.5, 0.5, 0.7, 0.7])
    north = np.array([9.0, 9.0, 0.1, 0.1, 0.2, 0.2])
    pos = np.column_stack([north, np.zeros(6), -alt])
    ref = np.array([[0.0, 0.0, -0.5]])
    m = _metrics(truth_t_s=t, truth_ned_m=pos, ref_t_s=np.array([0.0]), ref_ned_m=ref,
                 events=((0.5, "1/1", "mode GUIDED"),
                         (2.0, "1/1", "takeoff to 0.50 m (mission) t=2.00")))
    errs = np.hypot(north[2:], alt[2:] - 0.5)  # from t = 2.0 inclusive, every sample
    assert m["takeoff_command_s"] == 2.0
    assert m["rms_tracking_error_m"] == pytest.approx(float(np.sqrt(np.mean(errs ** 2))))


def test_a_release_with_the_setpoint_on_the_floor_has_no_overshoot() -> None:
    t = np.arange(5.0)
    pos = np.column_stack([np.zeros(5), np.zeros(5), -np.full(5, 0.3)])
    m = _metrics(truth_t_s=t, truth_ned_m=pos, ref_t_s=np.array([0.0]),
                 ref_ned_m=np.array([[0.0, 0.0, 0.0]]),
                 events=((2.0, "1/25", "SIM: payload released t=2.00"),))
    assert m["payload_overshoot_pct"] is None


def test_steady_state_counts_every_sample_of_the_hold_windows() -> None:
    t = np.arange(4.0)
    alt = np.array([0.8, 0.8, 0.05, 0.8])
    pos = np.column_stack([np.zeros(4), np.zeros(4), -alt])
    m = _metrics(truth_t_s=t, truth_ned_m=pos, ref_t_s=np.array([0.0]),
                 ref_ned_m=np.array([[0.0, 0.0, -0.9]]), hold_windows_s=[(1.0, 3.0)])
    assert m["steady_state_offset_m"] == pytest.approx((0.1 + 0.85 + 0.1) / 3)


def test_tilt_window_is_inclusive_and_violations_count_strictly_above_the_limit() -> None:
    t = np.arange(6.0)
    roll = np.array([0.5, 0.1, 0.3, 0.2, 0.25, 0.6])
    for window, peak in (((2.0, 4.0), 0.3), ((0.5, 2.0), 0.3), ((3.0, 4.0), 0.25)):
        m = _metrics(att_t_s=t, roll_rad=roll, pitch_rad=np.zeros(6), window_s=window)
        assert m["max_tilt_rad"] == pytest.approx(peak), window
    lim = 0.2618
    m = _metrics(att_t_s=np.arange(3.0), roll_rad=np.array([lim, 0.0, lim + 1e-6]),
                 pitch_rad=np.array([0.0, -lim, 0.0]))
    assert m["constraint_violations"] == 1


def test_no_attitude_no_violations_and_tick_p99_reported() -> None:
    tick = np.arange(1.0, 201.0)
    m = _metrics(tick_us=tick, qp_us=np.array([np.nan, 3.0]))
    assert m["constraint_violations"] == 0 and m["max_tilt_rad"] is None
    assert m["tick_us_p99"] == pytest.approx(float(np.percentile(tick, 99)))
    assert m["qp_solve_us_p50"] == 3.0


def test_qp_percentiles_start_at_the_first_mpc_step_and_keep_every_later_sample() -> None:
    # before the first MPC step QP_US is 0 (no QP ran): not a QP time
    m = _metrics(qp_us=np.array([0.0] * 50 + [2.0, 4.0]))
    assert m["qp_solve_us_p50"] == 3.0
    assert m["qp_solve_us_p99"] == pytest.approx(float(np.percentile([2.0, 4.0], 99)))
    m = _metrics(qp_us=np.array([0.0, 2.0, 0.0, 4.0]))  # a later 0 is a sample of the window
    assert m["qp_solve_us_p50"] == 2.0
    m = _metrics(qp_us=np.array([0.0, 0.0, 0.5, 4.0]))  # any time above 0 is a QP's, 0.5 us too
    assert m["qp_solve_us_p50"] == 2.25
    m = _metrics(qp_us=np.zeros(40))  # PID / LQR: no QP at all
    assert m["qp_solve_us_p50"] is None and m["qp_solve_us_p99"] is None


def test_every_metric_key_has_a_definition_the_reports_print() -> None:
    from groundstation.metric_definitions import DEFINITIONS

    m = _metrics(qp_us=np.array([1.0, 2.0]))
    assert set(m) <= set(DEFINITIONS), sorted(set(m) - set(DEFINITIONS))
