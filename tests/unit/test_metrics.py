"""Metrics from an MCAP match an independent computation over the raw generated signals."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.metrics import compute_metrics, fault_recovery_s, load_flight, zoh
from groundstation.recorder import McapRecorder
from qball_common.link import mavlink

T0_NS = 1_700_000_000_000_000_000


def make_flight(path: Path, seed: int = 5) -> dict:
    """A 40 s synthetic flight at 100 Hz; returns the raw signals for independent checks."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 4000) / 100.0
    alt = np.clip((t - 5) * 0.2, 0, 0.8) + 0.002 * rng.normal(size=t.size)
    alt += np.where(t >= 20, 0.12 * np.sin(np.pi * np.clip(t - 20, 0, 2) / 2), 0)  # release bump
    alt -= np.where(t >= 30, 0.3 * np.exp(-np.clip(t - 30, 0, None) / 1.0), 0)  # fault dip
    north = np.where(t > 10, 0.1 * np.sin(t), 0.0) + 0.01 * rng.normal(size=t.size)
    east = 0.01 * rng.normal(size=t.size)
    roll = 0.05 * rng.normal(size=t.size)
    roll[2500] = 0.3  # one envelope violation
    pitch = 0.05 * rng.normal(size=t.size)
    duty = 0.085 + 0.002 * rng.normal(size=(t.size, 4))
    duty[3000, 2] = 0.11  # one PWM violation
    qp = rng.gamma(4.0, 20.0, size=t.size)
    ref_t, ref = [], []
    with McapRecorder(path) as rec:
        for i, ti in enumerate(t):
            ms, log = int(round(ti * 1000)), T0_NS + int(round(ti * 1e9))
            lp = mavlink.MAVLink_local_position_ned_message(ms, north[i], east[i], -alt[i], 0, 0, 0)
            lp._header.srcSystem, lp._header.srcComponent = 1, 25  # truth is 1/25
            rec.record(lp, log)
            m = mavlink.MAVLink_attitude_message(ms, roll[i], pitch[i], 0, 0, 0, 0)
            m._header.srcSystem, m._header.srcComponent = 1, 25
            rec.record(m, log)
            s = mavlink.MAVLink_servo_output_raw_message(
                ms * 1000, 0, *[int(round(d * 20000)) for d in duty[i]], *([0] * 4))
            s._header.srcSystem, s._header.srcComponent = 1, 1
            rec.record(s, log)
            q = mavlink.MAVLink_named_value_float_message(ms, b"QP_US", qp[i])
            q._header.srcSystem, q._header.srcComponent = 1, 1
            rec.record(q, log)
            if i % 10 == 0:
                hb = mavlink.MAVLink_heartbeat_message(2, 0, 129 if ti >= 1 else 1, 4, 4, 3)
                hb._header.srcSystem, hb._header.srcComponent = 1, 1
                rec.record(hb, log)
                mask = 0 if ti >= 5 else 0b111
                sp = mavlink.MAVLink_position_target_local_ned_message(
                    ms, 1, mask, 0.1 * math.sin(ti) if ti > 10 else 0.0, 0, -0.8,
                    0, 0, 0, 0, 0, 0, 0, 0)
                sp._header.srcSystem, sp._header.srcComponent = 1, 1
                rec.record(sp, log)
                ref_t.append(ti)
                ref.append((np.nan, np.nan, np.nan) if mask else (sp.x, 0.0, -0.8))
            if abs(ti - 5.0) < 1e-9:
                e = mavlink.MAVLink_statustext_message(6, b"takeoff to 0.80 m (mission)")
                e._header.srcSystem, e._header.srcComponent = 1, 1
                rec.record(e, log)
            for at, text in ((20.0, "SIM: payload released t=20.00"),
                             (30.0, "SIM: fault applied t=30.00 mask=15 eff=0.90"),
                             (12.0, "SIM: floor contact t=12.00")):
                if abs(ti - at) < 1e-9:
                    e = mavlink.MAVLink_statustext_message(4, text.encode())
                    e._header.srcSystem, e._header.srcComponent = 1, 25
                    rec.record(e, log + 5_000_000)
    n_rec = rec.stats["recorded"]
    f32 = np.float32
    return {"t": t, "n": north.astype(f32), "e": east.astype(f32), "alt": alt.astype(f32),
            "roll": roll.astype(f32), "pitch": pitch.astype(f32), "duty": duty,
            "qp": qp.astype(f32),
            "ref_t": np.array(ref_t), "ref": np.array(ref), "recorded": n_rec}


HOLDS = ((12.0, 19.0), (35.0, 40.0))


def test_metrics_match_independent_computation(tmp_path: Path) -> None:
    p = tmp_path / "flight.mcap"
    raw = make_flight(p)
    m = compute_metrics(p, hold_windows_s=HOLDS)
    t = raw["t"]
    assert m["takeoff_command_s"] == pytest.approx(5.0)
    # tracking error over every sample from the take-off command (5 s) on, reference in effect
    # via an explicit pointer walk
    errs, j = [], -1
    for i, ti in enumerate(t):
        while j + 1 < len(raw["ref_t"]) and raw["ref_t"][j + 1] <= ti + 1e-12:
            j += 1
        if ti < 5.0:
            continue
        r = raw["ref"][j]
        d = (raw["n"][i] - np.float32(r[0]), raw["e"][i] - r[1], -raw["alt"][i] - np.float32(r[2]))
        errs.append(math.sqrt(sum(float(x) ** 2 for x in d)))
    assert len(errs) == int(np.sum(t >= 5.0))  # every sample, none dropped
    assert m["rms_tracking_error_m"] == pytest.approx(math.sqrt(np.mean(np.square(errs))), rel=1e-6)
    assert m["max_tracking_error_m"] == pytest.approx(max(errs), rel=1e-6)
    sel = (t >= 20) & (t <= 35)
    assert m["payload_overshoot_pct"] == pytest.approx(
        100 * (raw["alt"][sel].max() - 0.8) / 0.8, rel=1e-5)
    after = (t >= 30) & (t <= 45)
    assert m["fault_max_alt_loss_m"] == pytest.approx(float((0.8 - raw["alt"][after]).max()),
                                                      rel=1e-5)
    # recovery: scan backwards for the last sample outside the 5 cm band after the fault
    e = np.abs(0.8 - raw["alt"].astype(float))
    ta, ea = t[t >= 30], e[t >= 30]
    outside = np.nonzero(ea > 0.05)[0]
    t_back = ta[outside[-1] + 1] - 30.0
    assert ta[-1] - ta[outside[-1] + 1] >= 2.0
    assert m["fault_recovery_s"] == pytest.approx(t_back, abs=1e-9)
    hold = ((t >= 12) & (t <= 19)) | ((t >= 35) & (t <= 40))
    assert m["steady_state_offset_m"] == pytest.approx(
        abs(float(np.mean(0.8 - raw["alt"][hold].astype(float)))), abs=1e-8)  # JSON float32 digits
    tilt = np.arccos(np.cos(raw["roll"].astype(float)) * np.cos(raw["pitch"].astype(float)))
    assert m["max_tilt_rad"] == pytest.approx(float(tilt[t >= 5.0].max()), rel=1e-6)
    assert m["hover_max_tilt_rad"] == pytest.approx(float(tilt[hold].max()), rel=1e-6)
    duty_us = np.round(raw["duty"] * 20000) / 20000
    thrust = np.sum(120.0 * np.maximum(0.0, duty_us - 0.06), axis=1)
    stds = [float(np.std(thrust[(t >= a) & (t <= b)])) for a, b in HOLDS]
    assert m["hover_thrust_std_n"] == pytest.approx(max(stds), rel=1e-9)
    armed = t >= 1.0
    assert m["pwm_min"] == pytest.approx(duty_us[armed].min())
    assert m["pwm_max"] == pytest.approx(0.11)
    viol_ang = int(np.sum((np.abs(raw["roll"]) > 0.2618) | (np.abs(raw["pitch"]) > 0.2618)))
    assert viol_ang == 1
    assert m["constraint_violations"] == viol_ang  # the envelope only (duties are clamped)
    assert m["duty_saturation_pct"] is None  # no counters in this log
    assert m["floor_contacts_in_flight"] == 1
    assert m["qp_solve_us_p50"] == pytest.approx(float(np.percentile(raw["qp"], 50)), rel=1e-6)
    assert m["qp_solve_us_p99"] == pytest.approx(float(np.percentile(raw["qp"], 99)), rel=1e-6)
    assert m["tick_us_p99"] is None  # not in this log
    assert m["messages_recorded"] == raw["recorded"]
    assert m["sim_time_s"] == pytest.approx(39.99)


def test_pure_helpers() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(zoh(t, np.array([0.5, 2.0]), np.array([10.0, 20.0])),
                                  [np.nan, 10.0, 20.0, 20.0])
    tt = np.arange(0, 10, 0.5)
    err = np.where(tt < 3, 0.2, 0.01)
    assert fault_recovery_s(tt, err, 1.0) == pytest.approx(2.0)
    assert fault_recovery_s(tt, np.full(tt.size, 0.2), 1.0) is None


def test_empty_log_gives_nones(tmp_path: Path) -> None:
    p = tmp_path / "e.mcap"
    with McapRecorder(p):
        pass
    m = compute_metrics(p)
    assert m["rms_tracking_error_m"] is None and m["messages_recorded"] == 0
    assert load_flight(p).truth_ned_m.shape == (0, 3)
