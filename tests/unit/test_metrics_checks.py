"""Every metric can fail: for each, a synthetic flight that violates it gives the bad number.

Flights are built as :class:`FlightArrays` directly (100 Hz, vehicle time in s); expected values
are computed here from the signals, not by the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.metrics import FlightArrays, compute_metrics

RATE = 100.0


def flight(
    seconds: float = 30.0,
    alt: np.ndarray | None = None,
    ref_alt: float = 0.8,
    roll: np.ndarray | None = None,
    duty: np.ndarray | None = None,
    events: tuple[tuple[float, str, str], ...] = ((5.0, "1/1", "takeoff to 0.80 m (mission)"),),
    counters: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> FlightArrays:
    t = np.arange(int(seconds * RATE)) / RATE
    a = np.full(t.size, ref_alt) if alt is None else alt
    pos = np.column_stack([np.zeros(t.size), np.zeros(t.size), -a])
    ref = np.tile([0.0, 0.0, -ref_alt], (t.size, 1))
    r = np.zeros(t.size) if roll is None else roll
    d = np.full((t.size, 4), 0.0886) if duty is None else duty
    ct, cn, sn = counters if counters is not None else (np.zeros(0),) * 3
    return FlightArrays(
        truth_t_s=t, truth_ned_m=pos, ref_t_s=t, ref_ned_m=ref, att_t_s=t, roll_rad=r,
        pitch_rad=np.zeros(t.size), pwm_t_s=t, pwm_duty=d, pwm_armed=np.ones(t.size, bool),
        qp_us=np.zeros(0), tick_us=np.zeros(0), events=events, messages_recorded=0,
        counters_t_s=ct, ctl_n=cn, sat_n=sn,
    )


def metrics(fa: FlightArrays, **kw: object) -> dict:
    return compute_metrics("unused.mcap", arrays=fa, **kw)  # type: ignore[arg-type]


def test_tracking_error_counts_a_vehicle_that_never_left_the_floor() -> None:
    # on the floor after the take-off command: every sample is 0.8 m off (the old metric
    # dropped samples below half the take-off altitude and read None)
    m = metrics(flight(alt=np.zeros(3000)))
    assert m["rms_tracking_error_m"] == pytest.approx(0.8)
    assert m["max_tracking_error_m"] == pytest.approx(0.8)


def test_tracking_error_keeps_the_worst_samples() -> None:
    alt = np.full(3000, 0.8)
    alt[1000:1010] = 0.1  # a 10-sample dip of 0.7 m
    m = metrics(flight(alt=alt))
    n = 3000 - 500  # samples from the take-off command at 5 s
    assert m["rms_tracking_error_m"] == pytest.approx(math.sqrt(10 * 0.7**2 / n))
    assert m["max_tracking_error_m"] == pytest.approx(0.7)


def test_no_take_off_command_no_tracking_window() -> None:
    m = metrics(flight(events=()))
    assert m["rms_tracking_error_m"] is None and m["takeoff_command_s"] is None


def test_steady_state_offset_is_the_bias_in_the_hold_windows() -> None:
    alt = np.full(3000, 0.8)
    alt[1000:2000] = 0.75  # 5 cm low in [10, 20)
    m = metrics(flight(alt=alt), hold_windows_s=[(12.0, 18.0)])
    assert m["steady_state_offset_m"] == pytest.approx(0.05)
    assert metrics(flight(alt=alt), hold_windows_s=[(22.0, 28.0)])["steady_state_offset_m"] == (
        pytest.approx(0.0))
    assert metrics(flight(alt=alt))["steady_state_offset_m"] is None  # no hold declared


def test_hover_thrust_std_sees_chatter() -> None:
    d = np.full((3000, 4), 0.0886)
    d[1000:2000:2] += 0.002  # every other tick +0.002 duty per motor: +-0.48 N total
    m = metrics(flight(duty=d), hold_windows_s=[(10.0, 19.99), (22.0, 28.0)])
    thrust = 4 * 120.0 * (d[1000:2000, 0] - 0.06)
    assert m["hover_thrust_std_n"] == pytest.approx(float(np.std(thrust)))
    assert m["hover_thrust_std_n"] == pytest.approx(0.48, rel=1e-6)
    quiet = metrics(flight(duty=d), hold_windows_s=[(22.0, 28.0)])
    assert quiet["hover_thrust_std_n"] == pytest.approx(0.0, abs=1e-12)


def test_constraint_violations_count_truth_beyond_the_envelope() -> None:
    roll = np.zeros(3000)
    roll[[100, 2000, 2001]] = [0.27, -0.3, 0.2]  # two beyond 0.2618 rad, one inside
    m = metrics(flight(roll=roll))
    assert m["constraint_violations"] == 2
    assert metrics(flight())["constraint_violations"] == 0
    # max tilt is over the flight window only (from the take-off command): 0.3, not the 0.27
    # at 1 s
    assert m["max_tilt_rad"] == pytest.approx(0.3)


def test_hover_tilt_over_the_hold_windows() -> None:
    roll = np.zeros(3000)
    roll[1500] = 0.1
    assert metrics(flight(roll=roll), hold_windows_s=[(10.0, 20.0)])["hover_max_tilt_rad"] == (
        pytest.approx(0.1))
    assert metrics(flight(roll=roll), hold_windows_s=[(20.0, 30.0)])["hover_max_tilt_rad"] == 0.0


def test_duty_saturation_from_the_counters_over_the_flight_window() -> None:
    ct = np.arange(0, 30, 0.05)
    ctl = np.maximum(0.0, (ct - 5.0) * 100).round()  # flying ticks from 5 s
    sat = np.where(ct >= 20.0, ctl - ctl[ct >= 20.0][0], 0.0)  # saturated every tick from 20 s
    m = metrics(flight(counters=(ct, ctl, sat)))
    assert m["duty_saturation_pct"] == pytest.approx(100 * sat[-1] / ctl[-1])
    assert 35 < m["duty_saturation_pct"] < 40  # ~9.95 of ~24.95 s
    none = metrics(flight(counters=(ct, ctl, np.zeros(ct.size))))
    assert none["duty_saturation_pct"] == 0.0


def test_fault_recovery_none_when_the_band_was_never_left() -> None:
    ev = ((5.0, "1/1", "takeoff to 0.80 m (mission)"), (15.0, "1/25", "SIM: fault applied t=15"))
    alt = np.full(3000, 0.8)
    alt[1500:1600] = 0.77  # a 3 cm dip: inside the 5 cm band
    m = metrics(flight(alt=alt, events=ev))
    assert m["fault_max_alt_loss_m"] == pytest.approx(0.03)
    assert m["fault_recovery_s"] is None
    alt[1500:1600] = 0.6  # 20 cm for 1 s: left the band, back at 16 s
    m = metrics(flight(alt=alt, events=ev))
    assert m["fault_max_alt_loss_m"] == pytest.approx(0.2)
    assert m["fault_recovery_s"] == pytest.approx(1.0)


def test_payload_overshoot_is_the_peak_after_release() -> None:
    ev = ((5.0, "1/1", "takeoff to 0.80 m (mission)"), (15.0, "1/25", "SIM: payload released"))
    alt = np.full(3000, 0.8)
    alt[1600] = 0.96  # 20 % above the set-point after the release
    alt[1400] = 1.2  # before the release: not counted
    m = metrics(flight(alt=alt, events=ev))
    assert m["payload_overshoot_pct"] == pytest.approx(20.0)


def test_soft_fallback_share_from_the_outer_step_counters() -> None:
    ct = np.arange(0, 30, 0.05)
    outer = np.maximum(0.0, (ct - 5.0) * 20).round()  # 20 Hz outer steps from 5 s
    soft = np.minimum(outer, np.maximum(0.0, (ct - 15.0) * 20).round())  # all soft from 15 s
    fa = flight(counters=(ct, np.zeros(ct.size), np.zeros(ct.size)))
    fa = FlightArrays(**{**{f: getattr(fa, f) for f in fa.__slots__}, "out_n": outer,
                         "soft_n": soft})
    m = metrics(fa)
    assert m["soft_fallback_pct"] == pytest.approx(100 * soft[-1] / outer[-1])
    assert 55 < m["soft_fallback_pct"] < 60  # ~14.95 of ~24.95 s


def test_a_re_sent_instant_counts_once() -> None:
    from groundstation.metrics import flight_from_messages

    def row(topic: str, i: int, **d: object) -> tuple[str, int, int, dict]:
        return (topic, 1_000_000 * i, 0, d)

    rows = []
    for i, (ms, z) in enumerate([(10, -0.5), (20, -0.6), (30, -0.7), (30, -0.7), (30, -0.7)]):
        rows.append(row("/mavlink/1/25/LOCAL_POSITION_NED", i, time_boot_ms=ms, x=0.0, y=0.0,
                        z=z))
        rows.append(row("/mavlink/1/25/ATTITUDE", i, time_boot_ms=ms, roll=0.1 * i, pitch=0.0))
    fa = flight_from_messages(rows)
    np.testing.assert_array_equal(fa.truth_t_s, [0.01, 0.02, 0.03])  # the held copies dropped
    np.testing.assert_array_equal(fa.truth_ned_m[:, 2], [-0.5, -0.6, -0.7])
    np.testing.assert_allclose(fa.roll_rad, [0.0, 0.1, 0.2])


def test_fault_findings_count_only_the_autopilots_texts_and_read_the_first() -> None:
    from groundstation.metrics import fault_findings

    none = fault_findings([(5.0, "1/1", "takeoff to 0.80 m t=5.00")])
    assert none == {"fault_detections": 0, "fault_detected_delay_s": None,
                    "fault_motor_isolated": None, "fault_effectiveness_est": None}
    events = [
        (35.0, "1/25", "SIM: fault applied t=35.000 motors 1 eff=0.900"),
        (35.2, "1/1", "motor 1 at 91.3 %, found in 0.17 s t=35.20"),
        (36.0, "1/25", "motor 2 at 50.0 %, found in 0.10 s t=36.00"),  # not the autopilot's
        (37.0, "1/1", "motor 3 at 80 % found"),  # not the finding's form
        (40.0, "1/1", "all motors at 95.0 %, found in 0.20 s t=40.00"),
    ]
    got = fault_findings(events)
    assert got["fault_detections"] == 2
    assert got["fault_motor_isolated"] == 1
    assert abs(got["fault_effectiveness_est"] - 0.913) < 1e-12
    assert abs(got["fault_detected_delay_s"] - 0.2) < 1e-9
    # a collective finding names motor 0; without a fault event there is no delay
    coll = fault_findings([(25.2, "1/1", "all motors at 91.4 %, found in 0.17 s t=25.20")])
    assert coll["fault_motor_isolated"] == 0 and coll["fault_detected_delay_s"] is None
    # the delay is between the event times, which load_flight takes from the texts' own t=
    # (the autopilot announces a fault once its refinements settle, 0.5 s after finding it)
    late = fault_findings([(25.0, "1/25", "SIM: fault applied t=25.000 motors 1 eff=0.720"),
                           (25.15, "1/1", "motor 1 at 72.9 %, found in 0.15 s t=25.15")])
    assert abs(late["fault_detected_delay_s"] - 0.15) < 1e-9
