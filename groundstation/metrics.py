"""Flight metrics computed only from an MCAP recording.

:func:`load_flight` turns the recording into arrays (:class:`FlightArrays`); the metric
functions below are pure numpy over those arrays, so tests can check them against an
independent computation. :func:`compute_metrics` glues the two.

Time axis: vehicle time in s (``time_boot_ms`` / ``time_usec`` of each message; in
lockstep the emulator's simulation time, which the autopilot also stamps with). Messages
without a vehicle time (``STATUSTEXT``, ``MISSION_ITEM_REACHED``) get one in this order: the
``t=...`` the text says (the emulator's events, the autopilot's take-off); else the vehicle
time of the sender's last stamped message before it in the file (the autopilot sends a tick's
``SERVO_OUTPUT_RAW`` before its texts, the emulator its truth before its texts: one link, in
order); else, before any, its receive time interpolated on the (receive time, vehicle time)
pairs of the truth ``LOCAL_POSITION_NED``. Receive times alone misplace events on a loaded
machine: a ground that reads late stamps seconds of vehicle time with one receive time (an
envelope flight's "mission complete" at ~100 s read as 150 s). Altitude is ``-z_ned``.

Definitions (all in the module so the scenario runner, the report and the README agree).
Every metric uses **every sample** of its window; nothing is dropped for being bad. A sample is
one instant of vehicle time: a frame the held emulator re-sends (at the scenario's end) with the
time of the last one is that same instant, counted once.

- flight window: from the take-off command (the autopilot's first ``takeoff to`` STATUSTEXT)
  to the last truth sample. Without a take-off command there is no flight window and the
  tracking metrics are None.
- tracking error: 3-D distance between truth (1/25 ``LOCAL_POSITION_NED``) and the reference
  in effect (last 1/1 ``POSITION_TARGET_LOCAL_NED`` at or before the sample, zero-order
  hold), over every truth sample of the flight window (RMS and max).
- payload overshoot: ``100 * (peak alt in [t_rel, t_rel + payload_window_s] - sp) / sp``,
  ``sp`` = altitude set-point in effect at release.
- fault altitude loss: largest ``sp_alt - alt`` in ``[t_fault, t_fault + fault_window_s]``
  (0 if it never drops below the set-point).
- fault findings (``FTC_EST_EN``): the autopilot's "motor N at P %, found in ..." and "all motors
  at P %, ..." STATUSTEXTs, one a fault (its refinements within 0.5 s of the first finding are
  accommodated at once and announced together when that window closes). ``fault_detections``
  counts them (in a scenario without a fault each is a false alarm); the first gives
  ``fault_detected_delay_s`` (its ``t=``, the first finding, minus the ``t=`` of the emulator's
  first ``SIM: fault applied``; the receipt times where a text has none),
  ``fault_motor_isolated`` (N, 0 for all four) and ``fault_effectiveness_est`` (P / 100).
- controlled descent (``AUTH_EN``): ``authority_losses`` counts the autopilot's ``authority
  lost:`` STATUSTEXTs (in a scenario without such a fault each is a false alarm). From the first
  of them to the touchdown (the first truth sample with altitude <= 0.05 m, the autopilot's
  landing threshold): ``descent_max_rate_m_s`` the largest ``-(alt_k+1 - alt_k) / (t_k+1 -
  t_k)`` over successive truth samples, ``touchdown_rate_m_s`` the mean descent rate over the
  0.1 s before the touchdown (from the truth sample at or after its start), and
  ``touchdown_tilt_rad`` the largest truth tilt in ``[touchdown, touchdown + 1 s]``; None
  without an announcement or a touchdown after it.
- fault recovery: time from the fault to the first instant after which ``|sp_alt - alt| <=
  recovery_band_m`` (5 cm) holds for ``recovery_hold_s`` (2 s) without a break; None if the
  band was never left after the fault (nothing to recover from) or it never holds again.
- hold windows: vehicle-time windows the scenario declares as hover holds
  (``hold_windows_s``). Steady-state offset = ``|mean(sp_alt - alt)|`` over every truth
  sample in them (the bias that stays, not the noise around it); hover thrust std = the
  largest, over the windows, of the standard deviation of the total commanded thrust
  ``sum_i K_motor max(0, duty_i - 0.06)`` (Eq. 3.7, Table 3.1's K_motor, the duty of every
  1/1 ``SERVO_OUTPUT_RAW`` in the window: every tick when the telemetry runs at the control
  rate, as in the scenarios); hover tilt = the largest truth tilt in them.
- tilt: ``arccos(cos(roll) cos(pitch))`` of truth ``ATTITUDE`` (angle of the thrust axis
  from vertical); max tilt over the flight window.
- constraint violations: truth ``ATTITUDE`` samples with ``|roll|`` or ``|pitch|`` above
  ``tilt_limit_rad`` (the envelope, per axis), over the whole recording.
- duty saturation: ``100 * SAT_N / CTL_N`` from the autopilot's counters (NAMED_VALUE_FLOAT):
  the share of flying ticks whose motor allocation cut the request or left a motor at a duty
  bound (0.06 or 0.1), counted before the output clamp, over the flight window.
- soft fallback: ``100 * SOFT_N / OUT_N``: the share of outer-loop steps of the flight window
  whose hard output bounds were infeasible, so the step was solved with them soft (Eq. 2.35).
- PWM min/max: over the armed ``SERVO_OUTPUT_RAW`` samples (the clamp keeps them in
  0.06..0.1 by construction; saturation is what ``duty_saturation_pct`` counts).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.event_metrics import FOUND_RE as FOUND_RE  # re-exported
from groundstation.event_metrics import descent_metrics, fault_findings
from groundstation.flight import F, FlightArrays
from groundstation.flight_columns import (
    HEARTBEAT,
    NAMED,
    REACHED,
    SERVO,
    TARGET,
    TRUTH_ATT,
    TRUTH_POS,
    FlightColumns,
    columns_from_rows,
)
from groundstation.logio import read_messages
from groundstation.metric_definitions import DEFINITIONS as DEFINITIONS  # re-exported
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, K_MOTOR_N, US_PER_DUTY
from qball_common.ids import AUTOPILOT_COMPID, SIM_COMPID, VEHICLE_SYSID

__all__ = [
    "FlightArrays",
    "compute_metrics",
    "counter_share_pct",
    "descent_metrics",
    "fault_alt_loss_m",
    "fault_findings",
    "fault_recovery_s",
    "flight_from_columns",
    "flight_from_messages",
    "hover_thrust_std_n",
    "in_windows",
    "load_flight",
    "payload_overshoot_pct",
    "pwm_stats",
    "qp_samples_us",
    "takeoff_command_s",
    "thrust_from_duty_n",
    "tilt_rad",
    "tracking_errors_m",
    "wanted_topic",
    "zoh",
]

ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_IGNORE_POS = 0b111  # POSITION_TARGET_TYPEMASK_X/Y/Z_IGNORE
_T_RE = re.compile(r"t=([-+0-9.eE]+)")
TRUTH = (VEHICLE_SYSID, SIM_COMPID)  # the emulator's truth, forwarded by the autopilot
AUTOPILOT = (VEHICLE_SYSID, AUTOPILOT_COMPID)


# The channels load_flight reads: (source, name) per topic, and every STATUSTEXT.
_WANTED = {
    (TRUTH, "LOCAL_POSITION_NED"), (AUTOPILOT, "POSITION_TARGET_LOCAL_NED"),
    (TRUTH, "ATTITUDE"), (AUTOPILOT, "SERVO_OUTPUT_RAW"), (AUTOPILOT, "HEARTBEAT"),
    (AUTOPILOT, "MISSION_ITEM_REACHED"),
}
_WANTED_NAMED = {"QP_US", "TICK_US", "CTL_N", "SAT_N", "OUT_N", "SOFT_N"}


def wanted_topic(topic: str) -> bool:
    """True for the topics :func:`load_flight` uses (the rest is skipped undecoded)."""
    if not topic.startswith("/mavlink/"):
        return False
    parts = topic.split("/")
    if len(parts) < 5 or not (parts[2].isdigit() and parts[3].isdigit()):
        return False
    src, name = (int(parts[2]), int(parts[3])), parts[4]
    if name == "STATUSTEXT":
        return True
    if name == "NAMED_VALUE_FLOAT":
        return src == AUTOPILOT and len(parts) > 5 and parts[5] in _WANTED_NAMED
    return (src, name) in _WANTED


def load_flight(path: str | Path) -> FlightArrays:
    """Read the channels the metrics need from ``path`` (see the module docstring).

    Only the topics of :func:`wanted_topic` are decoded; ``messages_recorded`` counts every
    ``/mavlink/`` message of the file.
    """
    counts: dict[str, int] = {}
    fa = flight_from_messages(read_messages(path, where=wanted_topic, counts=counts))
    n_mav = sum(n for t, n in counts.items() if t.startswith("/mavlink/"))
    return dataclasses.replace(fa, messages_recorded=n_mav)


def flight_from_messages(
    messages: Iterable[tuple[str, int, int, dict[str, Any]]],
) -> FlightArrays:
    """:class:`FlightArrays` from ``(topic, log_time_ns, sequence, fields)`` rows in file order.

    ``messages_recorded`` is the number of ``/mavlink/`` rows given.
    """
    return flight_from_columns(columns_from_rows(messages))


def _last_before(order: NDArray[np.int64], at: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index into ``order`` (increasing) of the last entry before each of ``at``; -1 if none."""
    return np.searchsorted(order, at, side="left").astype(np.int64) - 1


def flight_from_columns(fc: FlightColumns) -> FlightArrays:
    """:class:`FlightArrays` from a flight's channels (:mod:`groundstation.flight_columns`)."""
    truth = fc.get(TRUTH_POS)
    tt = truth.fields["time_boot_ms"] / 1e3
    tl = np.asarray(truth.log_ns, dtype=float)
    target = fc.get(TARGET)
    ref_p = np.column_stack([target.fields[k] for k in ("x", "y", "z")])
    mask = target.fields["type_mask"].astype(np.int64)
    for i in range(3):
        ref_p[(mask & (1 << i)) != 0, i] = math.nan
    att = fc.get(TRUTH_ATT)
    att_t = att.fields["time_boot_ms"] / 1e3
    servo = fc.get(SERVO)
    pwm_t = servo.fields["time_usec"] / 1e6
    pwm = np.column_stack([servo.fields[f"servo{i}_raw"] for i in range(1, 5)]) / US_PER_DUTY
    hb = fc.get(HEARTBEAT)
    # armed flag of each PWM sample: the last heartbeat before it in the log's order (the
    # autopilot sends a tick's heartbeat before its telemetry); no heartbeat at all: armed
    if len(hb):
        hb_armed = (hb.fields["base_mode"].astype(np.int64) & ARMED_FLAG) != 0
        k = _last_before(hb.order, servo.order)
        armed = np.where(k >= 0, hb_armed[np.maximum(k, 0)], False)
    else:
        armed = np.ones(len(servo), dtype=bool)
    named = {n: fc.get(NAMED + n) for n in ("QP_US", "TICK_US", "CTL_N", "SAT_N", "OUT_N",
                                            "SOFT_N")}
    stamp_order, stamp_t = fc.stamps

    def anchors(order: NDArray[np.int64], stamps: tuple[NDArray[np.int64], F]) -> list[
            float | None]:
        """The time of the last stamp before each row of ``order``; None before any."""
        k = _last_before(stamps[0], order)
        return [float(stamps[1][j]) if j >= 0 else None for j in k]

    def vehicle_time(log_ns: float, anchor: float | None = None) -> float:
        if anchor is not None:  # the sender's last stamped message before it: its tick
            return anchor
        if len(tl) == 0:
            return math.nan
        return float(np.interp(log_ns, tl, tt))

    text_order = np.array([t[0] for t in fc.texts], dtype=np.int64)
    ap_anchor = anchors(text_order, (stamp_order, stamp_t))
    truth_anchor = anchors(text_order, (truth.order, tt))
    events = []
    for (_i, log_ns, src_s, text), a_ap, a_tr in zip(fc.texts, ap_anchor, truth_anchor,
                                                      strict=True):
        # an event that carries its vehicle time (the emulator's, the autopilot's take-off)
        m = _T_RE.search(text) if text.startswith("SIM: ") or src_s == "1/1" else None
        anchor = a_ap if src_s == "1/1" else a_tr if src_s == "1/25" else None
        t = float(m.group(1)) if m else vehicle_time(log_ns, anchor)
        events.append((t, src_s, text))
    reached_ch = fc.get(REACHED)
    reached = tuple(
        (vehicle_time(float(ns), a), int(seq)) for ns, seq, a in zip(
            reached_ch.log_ns, reached_ch.fields["seq"],
            anchors(reached_ch.order, (stamp_order, stamp_t)), strict=True))
    ctl, sat = named["CTL_N"].fields["value"], named["SAT_N"].fields["value"]
    outer, soft = named["OUT_N"].fields["value"], named["SOFT_N"].fields["value"]
    cnt_t = named["CTL_N"].fields["time_boot_ms"] / 1e3
    n_cnt = min(len(ctl), len(sat))  # CTL_N and SAT_N go out together, CTL_N first
    n_out = min(len(outer), len(soft), len(cnt_t))  # OUT_N, SOFT_N: same message group
    # one sample per instant of vehicle time: a held emulator re-sends its last frame (the
    # scenario's end, SIM_HOLD_AT_S), and those copies are not more flight
    k_tr, k_att, k_pwm = _later(tt), _later(att_t), _later(pwm_t)
    return FlightArrays(
        truth_t_s=tt[k_tr],
        truth_ned_m=np.column_stack([truth.fields[k] for k in ("x", "y", "z")])[k_tr],
        ref_t_s=target.fields["time_boot_ms"] / 1e3,
        ref_ned_m=ref_p,
        att_t_s=att_t[k_att],
        roll_rad=att.fields["roll"][k_att],
        pitch_rad=att.fields["pitch"][k_att],
        pwm_t_s=pwm_t[k_pwm],
        pwm_duty=pwm[k_pwm],
        pwm_armed=np.asarray(armed, dtype=bool)[k_pwm],
        qp_us=named["QP_US"].fields["value"],
        tick_us=named["TICK_US"].fields["value"],
        events=tuple(events),
        messages_recorded=fc.mavlink_rows,
        reached=reached,
        counters_t_s=cnt_t[:n_cnt],
        ctl_n=ctl[:n_cnt],
        sat_n=sat[:n_cnt],
        out_n=outer[:n_out],
        soft_n=soft[:n_out],
    )


def _later(t_s: F) -> NDArray[np.bool_]:
    """True for each sample later than every sample before it (a re-sent instant is False)."""
    before = np.concatenate(([-np.inf], np.maximum.accumulate(t_s)[:-1]))
    return np.asarray(t_s > before, dtype=bool)


# -- pure functions --------------------------------------------------------------------------
def zoh(t_s: F, ref_t_s: F, ref: F) -> F:
    """Reference in effect at each ``t_s``: last ``ref`` row at or before it (NaN before any).

    ``ref_t_s`` must be non-decreasing; ``ref`` has one row per ``ref_t_s``.
    """
    ref = np.asarray(ref, dtype=float)
    out_shape = (len(t_s),) + ref.shape[1:]
    if len(ref_t_s) == 0:
        return np.full(out_shape, np.nan)
    idx = np.searchsorted(ref_t_s, t_s, side="right") - 1
    out = ref[np.maximum(idx, 0)].astype(float)
    out[idx < 0] = np.nan
    return out


def tracking_errors_m(
    t_s: F,
    pos_ned_m: F,
    ref_t_s: F,
    ref_ned_m: F,
    *,
    window_s: tuple[float, float] | None = None,
) -> tuple[F, F]:
    """(times, 3-D error norms) of every sample in ``window_s`` with a position reference.

    Only samples without a full position reference (before the first target, or a GUIDED
    velocity set-point that ignores the position axes) have no error to count.
    """
    r = zoh(t_s, ref_t_s, ref_ned_m)
    ok = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(pos_ned_m), axis=1)
    if window_s is not None:
        ok &= (t_s >= window_s[0]) & (t_s <= window_s[1])
    err = np.linalg.norm(pos_ned_m[ok] - r[ok], axis=1)
    return t_s[ok], err


def alt_error_m(t_s: F, pos_ned_m: F, ref_t_s: F, ref_ned_m: F) -> F:
    """Altitude error ``sp_alt - alt`` (m, > 0 below the set-point); NaN without a reference."""
    r = zoh(t_s, ref_t_s, ref_ned_m[:, 2] if len(ref_ned_m) else np.zeros(0))
    return -r - (-pos_ned_m[:, 2])


def payload_overshoot_pct(
    t_s: F, alt_m: F, t_release_s: float, setpoint_alt_m: float, window_s: float = 15.0
) -> float:
    """``100 * (peak alt after release - setpoint) / setpoint`` over ``window_s`` (s)."""
    if not setpoint_alt_m > 0:
        raise ValueError(f"setpoint_alt_m must be > 0, got {setpoint_alt_m}")
    sel = (t_s >= t_release_s) & (t_s <= t_release_s + window_s)
    if not np.any(sel):
        return math.nan
    return float(100.0 * (np.nanmax(alt_m[sel]) - setpoint_alt_m) / setpoint_alt_m)


def fault_alt_loss_m(t_s: F, err_m: F, t_fault_s: float, window_s: float = 15.0) -> float:
    """Largest drop below the altitude set-point (m) in ``[t_fault, t_fault + window_s]``."""
    sel = (t_s >= t_fault_s) & (t_s <= t_fault_s + window_s) & np.isfinite(err_m)
    if not np.any(sel):
        return math.nan
    return float(max(0.0, np.max(err_m[sel])))


def fault_recovery_s(
    t_s: F, err_m: F, t_fault_s: float, band_m: float = 0.05, hold_s: float = 2.0
) -> float | None:
    """Time (s) from the fault until ``|err| <= band_m`` holds for ``hold_s``; None if never."""
    sel = t_s >= t_fault_s
    t, e = t_s[sel], np.abs(err_m[sel])
    inside = np.isfinite(e) & (e <= band_m)
    start: float | None = None
    for ti, ok in zip(t, inside, strict=True):
        if not ok:
            start = None
            continue
        if start is None:
            start = float(ti)
        if ti - start >= hold_s:
            return start - t_fault_s
    return None


def tilt_rad(roll_rad: F, pitch_rad: F) -> F:
    """Angle of the body z axis from vertical, ``arccos(cos roll cos pitch)`` (rad)."""
    return np.arccos(np.clip(np.cos(roll_rad) * np.cos(pitch_rad), -1.0, 1.0))


def pwm_stats(duty: F, armed: NDArray[np.bool_], tol: float = 1e-4) -> tuple[float, float, int]:
    """(min, max, samples with any motor outside [0.06 - tol, 0.1 + tol]) over armed rows."""
    d = duty[armed]
    if len(d) == 0:
        return math.nan, math.nan, 0
    bad = np.any((d < DUTY_DEADBAND - tol) | (d > DUTY_MAX + tol), axis=1)
    return float(d.min()), float(d.max()), int(bad.sum())


def qp_samples_us(qp_us: F) -> F:
    """The QP_US samples from the first MPC step on (every one, zeros included): before that
    step the value is 0 because no QP has run, and a controller without a QP (PID, LQR) sends
    0 throughout, so it has none."""
    ran = np.flatnonzero(qp_us > 0)
    return qp_us[int(ran[0]):] if len(ran) else qp_us[:0]


def _pct(v: F, q: float) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if len(v) else None


def _clean(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def takeoff_command_s(events: Iterable[tuple[float, str, str]]) -> float | None:
    """Vehicle time (s) of the autopilot's first take-off command, or None."""
    for t, src, text in events:
        if src == "1/1" and text.startswith("takeoff to"):
            return float(t)
    return None


def in_windows(t_s: F, windows: Iterable[tuple[float, float]]) -> NDArray[np.bool_]:
    """True for the samples inside any of the closed ``[start, end]`` windows."""
    sel = np.zeros(len(t_s), dtype=bool)
    for a, b in windows:
        sel |= (t_s >= a) & (t_s <= b)
    return sel


def thrust_from_duty_n(duty: F, k_motor_n: float = K_MOTOR_N) -> F:
    """Total steady-state thrust (N) the duties command, ``sum K max(0, d - 0.06)`` (Eq. 3.7)."""
    above = np.maximum(0.0, np.asarray(duty, dtype=float) - DUTY_DEADBAND)
    return np.sum(k_motor_n * above, axis=1)


def hover_thrust_std_n(
    t_s: F, duty: F, windows: Iterable[tuple[float, float]]
) -> float | None:
    """Largest per-window standard deviation of the commanded total thrust (N); None if no
    window holds two samples."""
    thrust = thrust_from_duty_n(duty) if len(duty) else np.zeros(0)
    worst: float | None = None
    for a, b in windows:
        sel = (t_s >= a) & (t_s <= b)
        if np.count_nonzero(sel) >= 2:
            sd = float(np.std(thrust[sel]))
            worst = sd if worst is None else max(worst, sd)
    return worst


def counter_share_pct(
    t_s: F, ctl_n: F, sat_n: F, window_s: tuple[float, float] | None = None
) -> float | None:
    """``100 * (sat_n gained) / (ctl_n gained)`` over ``window_s`` (the whole log if None):
    duty saturation (SAT_N of CTL_N), soft fallback (SOFT_N of OUT_N).

    The counters are cumulative, so the window's share is exact between its first and last
    samples; the counter value before the window is the last one before its start (0 if none).
    """
    if len(t_s) == 0:
        return None
    if window_s is None:
        i0, i1 = -1, len(t_s) - 1
    else:
        i0 = int(np.searchsorted(t_s, window_s[0], side="left")) - 1
        i1 = int(np.searchsorted(t_s, window_s[1], side="right")) - 1
    if i1 < 0:
        return None
    c0, s0 = (0.0, 0.0) if i0 < 0 else (float(ctl_n[i0]), float(sat_n[i0]))
    dc = float(ctl_n[i1]) - c0
    if dc <= 0:
        return None
    return 100.0 * (float(sat_n[i1]) - s0) / dc


def compute_metrics(
    path: str | Path,
    *,
    window_s: tuple[float, float] | None = None,
    hold_windows_s: Iterable[tuple[float, float]] = (),
    tilt_limit_rad: float = 0.2618,
    payload_window_s: float = 15.0,
    fault_window_s: float = 15.0,
    recovery_band_m: float = 0.05,
    recovery_hold_s: float = 2.0,
    arrays: FlightArrays | None = None,
) -> dict[str, Any]:
    """Metrics of one recording (definitions in the module docstring).

    Parameters
    ----------
    path : str or Path
        The MCAP recording.
    window_s : (float, float), optional
        Vehicle-time flight window (s) for tracking error, max tilt and duty saturation;
        default: from the take-off command to the end.
    hold_windows_s : sequence of (float, float)
        Hover holds (s) for the steady-state offset, hover thrust std and hover tilt.

    Returns
    -------
    dict
        Every metric key of the scenario table; values not derivable from the log are None.
    """
    fa = arrays if arrays is not None else load_flight(path)
    holds = [(float(a), float(b)) for a, b in hold_windows_s]
    out: dict[str, Any] = dict.fromkeys(
        ["rms_tracking_error_m", "max_tracking_error_m", "payload_overshoot_pct",
         "fault_max_alt_loss_m", "fault_recovery_s", "steady_state_offset_m", "max_tilt_rad",
         "hover_max_tilt_rad", "pwm_min", "pwm_max", "duty_saturation_pct",
         "hover_thrust_std_n", "soft_fallback_pct", "constraint_violations",
         "floor_contacts_in_flight", "fault_detections", "fault_detected_delay_s",
         "fault_motor_isolated", "fault_effectiveness_est", "authority_losses",
         "descent_max_rate_m_s", "touchdown_rate_m_s", "touchdown_tilt_rad",
         "qp_solve_us_p50", "qp_solve_us_p99", "tick_us_p99", "messages_recorded",
         "sim_time_s", "takeoff_command_s"]
    )
    out["messages_recorded"] = fa.messages_recorded
    t, p = fa.truth_t_s, fa.truth_ned_m
    if len(t):
        out["sim_time_s"] = float(t[-1])
    t_cmd = takeoff_command_s(fa.events)
    out["takeoff_command_s"] = t_cmd
    flight = window_s
    if flight is None and t_cmd is not None and len(t):
        flight = (t_cmd, float(t[-1]))
    if len(t) and len(fa.ref_t_s) and flight is not None:
        _, err = tracking_errors_m(t, p, fa.ref_t_s, fa.ref_ned_m, window_s=flight)
        if len(err):
            out["rms_tracking_error_m"] = float(np.sqrt(np.mean(err**2)))
            out["max_tracking_error_m"] = float(np.max(err))
    if len(t) and len(fa.ref_t_s):
        ealt = alt_error_m(t, p, fa.ref_t_s, fa.ref_ned_m)
        alt = -p[:, 2]
        rel = [e for e in fa.events if e[2].startswith("SIM: payload released")]
        if rel:
            tr = rel[0][0]
            sp = float(-zoh(np.array([tr]), fa.ref_t_s, fa.ref_ned_m[:, 2])[0])
            if math.isfinite(sp) and sp > 0:
                out["payload_overshoot_pct"] = _clean(
                    payload_overshoot_pct(t, alt, tr, sp, payload_window_s))
        flt = [e for e in fa.events if e[2].startswith("SIM: fault applied")]
        if flt:
            tf = flt[0][0]
            out["fault_max_alt_loss_m"] = _clean(fault_alt_loss_m(t, ealt, tf, fault_window_s))
            after = (t >= tf) & np.isfinite(ealt)
            if np.any(np.abs(ealt[after]) > recovery_band_m):  # the band was left: recovery
                out["fault_recovery_s"] = fault_recovery_s(t, ealt, tf, recovery_band_m,
                                                           recovery_hold_s)
        if holds:
            sel = in_windows(t, holds) & np.isfinite(ealt)
            if np.any(sel):
                out["steady_state_offset_m"] = float(abs(np.mean(ealt[sel])))
    if len(fa.att_t_s):
        tilt_all = tilt_rad(fa.roll_rad, fa.pitch_rad)
        if flight is not None:
            sel = (fa.att_t_s >= flight[0]) & (fa.att_t_s <= flight[1])
            if np.any(sel):
                out["max_tilt_rad"] = _clean(float(np.nanmax(tilt_all[sel])))
        if holds:
            sel = in_windows(fa.att_t_s, holds)
            if np.any(sel):
                out["hover_max_tilt_rad"] = _clean(float(np.nanmax(tilt_all[sel])))
        ang_bad = int(np.sum((np.abs(fa.roll_rad) > tilt_limit_rad)
                             | (np.abs(fa.pitch_rad) > tilt_limit_rad)))
    else:
        ang_bad = 0
    pmin, pmax, _ = pwm_stats(fa.pwm_duty, fa.pwm_armed)
    out["pwm_min"], out["pwm_max"] = _clean(pmin), _clean(pmax)
    out["constraint_violations"] = ang_bad
    if holds and len(fa.pwm_t_s):
        out["hover_thrust_std_n"] = hover_thrust_std_n(fa.pwm_t_s, fa.pwm_duty, holds)
    out["duty_saturation_pct"] = counter_share_pct(fa.counters_t_s, fa.ctl_n, fa.sat_n, flight)
    n_out = len(fa.out_n)
    out["soft_fallback_pct"] = counter_share_pct(fa.counters_t_s[:n_out], fa.out_n, fa.soft_n,
                                                 flight)
    out.update(fault_findings(fa.events))
    # (empty arrays when nothing was recorded: then no touchdown, the metrics None)
    out.update(descent_metrics(fa.events, t, -p[:, 2], fa.att_t_s,
                               tilt_rad(fa.roll_rad, fa.pitch_rad)))
    out["floor_contacts_in_flight"] = sum(
        1 for e in fa.events if e[2].startswith("SIM: floor contact"))
    qp = qp_samples_us(fa.qp_us)
    out["qp_solve_us_p50"] = _pct(qp, 50)
    out["qp_solve_us_p99"] = _pct(qp, 99)
    out["tick_us_p99"] = _pct(fa.tick_us, 99)
    return out
