"""Flight metrics computed only from an MCAP recording.

:func:`load_flight` turns the recording into arrays (:class:`FlightArrays`); the metric
functions below are pure numpy over those arrays, so tests can check them against an
independent computation. :func:`compute_metrics` glues the two.

Time axis: vehicle time in s (``time_boot_ms`` / ``time_usec`` of each message; in
lockstep the emulator's simulation time, which the autopilot also stamps with). Messages
without a vehicle time (``STATUSTEXT``) get one by interpolating their receive time on the
(receive time, vehicle time) pairs of the truth ``LOCAL_POSITION_NED``; emulator events that
say ``t=...`` use that time. Altitude is ``-z_ned``.

Definitions (all in the module so the scenario runner and the report agree):

- tracking error: 3-D distance between truth (1/25 ``LOCAL_POSITION_NED``) and the reference
  in effect (last 1/1 ``POSITION_TARGET_LOCAL_NED`` at or before the sample, zero-order
  hold), over samples with a full position reference, altitude above ``airborne_alt_m`` and
  inside the caller's ``window_s``.
- payload overshoot: ``100 * (peak alt in [t_rel, t_rel + payload_window_s] - sp) / sp``,
  ``sp`` = altitude set-point in effect at release.
- fault altitude loss: largest ``sp_alt - alt`` in ``[t_fault, t_fault + fault_window_s]``
  (0 if it never drops below the set-point).
- fault recovery: time from the fault to the first instant after which ``|sp_alt - alt| <=
  recovery_band_m`` (5 cm) holds for ``recovery_hold_s`` (2 s) without a break; None if it
  never does inside the data.
- steady-state offset: ``|mean(sp_alt - alt)|`` over the last ``steady_window_s`` seconds of
  the tracking window (or ending at ``hold_end_s``): the bias that stays, not the noise around it.
- tilt: ``arccos(cos(roll) cos(pitch))`` of truth ``ATTITUDE`` (angle of the thrust axis
  from vertical).
- constraint violations: truth ``ATTITUDE`` samples with ``|roll|`` or ``|pitch|`` above
  ``tilt_limit_rad``, plus armed ``SERVO_OUTPUT_RAW`` samples with any motor duty outside
  ``[0.06 - tol, 0.1 + tol]``.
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

from groundstation.logio import read_messages

__all__ = [
    "FlightArrays",
    "compute_metrics",
    "fault_alt_loss_m",
    "fault_recovery_s",
    "flight_from_messages",
    "load_flight",
    "payload_overshoot_pct",
    "pwm_stats",
    "tilt_rad",
    "tracking_errors_m",
    "wanted_topic",
    "zoh",
]

F = NDArray[np.float64]
DUTY_MIN = 0.06  # Eq. (3.7): HiQ dead band ends here
DUTY_MAX = 0.1
US_PER_DUTY = 20000.0  # servoN_raw = round(duty * 20000)
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_IGNORE_POS = 0b111  # POSITION_TARGET_TYPEMASK_X/Y/Z_IGNORE
_T_RE = re.compile(r"t=([-+0-9.eE]+)")
TRUTH = (1, 25)
AUTOPILOT = (1, 1)


@dataclasses.dataclass(frozen=True, slots=True)
class FlightArrays:
    """Arrays loaded from one recording (times in s of vehicle time, NED in m)."""

    truth_t_s: F
    truth_ned_m: F  # (n, 3)
    ref_t_s: F
    ref_ned_m: F  # (m, 3), NaN where the type_mask ignores the axis
    att_t_s: F
    roll_rad: F
    pitch_rad: F
    pwm_t_s: F
    pwm_duty: F  # (k, 4), motors 1..4
    pwm_armed: NDArray[np.bool_]
    qp_us: F
    tick_us: F
    events: tuple[tuple[float, str, str], ...]  # (t_s, "sysid/compid", text)
    messages_recorded: int

    def __post_init__(self) -> None:
        for a, b in (("truth_t_s", "truth_ned_m"), ("ref_t_s", "ref_ned_m"),
                     ("pwm_t_s", "pwm_duty")):
            if len(getattr(self, a)) != len(getattr(self, b)):
                raise ValueError(f"{a} and {b} differ in length")


def _arr(rows: list[Any], cols: int | None = None) -> F:
    if cols is None:
        return np.asarray(rows, dtype=float).reshape(-1)
    return np.asarray(rows, dtype=float).reshape(-1, cols)


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


# The channels load_flight reads: (source, name) per topic, and every STATUSTEXT.
_WANTED = {
    (TRUTH, "LOCAL_POSITION_NED"), (AUTOPILOT, "POSITION_TARGET_LOCAL_NED"),
    (TRUTH, "ATTITUDE"), (AUTOPILOT, "SERVO_OUTPUT_RAW"), (AUTOPILOT, "HEARTBEAT"),
}
_WANTED_NAMED = {"QP_US", "TICK_US"}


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
    truth_t, truth_p, truth_log = [], [], []
    ref_t, ref_p = [], []
    att_t, roll, pitch = [], [], []
    pwm_t, pwm, pwm_log = [], [], []
    hb_log, hb_armed = [], []
    qp, tick = [], []
    raw_events: list[tuple[int, str, str]] = []
    n_mav = 0
    for topic, log_ns, _seq, d in messages:
        if not topic.startswith("/mavlink/"):
            continue
        n_mav += 1
        parts = topic.split("/")
        src = (int(parts[2]), int(parts[3]))
        name = parts[4]
        if name == "LOCAL_POSITION_NED" and src == TRUTH:
            truth_t.append(d["time_boot_ms"] / 1e3)
            truth_p.append((_f(d["x"]), _f(d["y"]), _f(d["z"])))
            truth_log.append(log_ns)
        elif name == "POSITION_TARGET_LOCAL_NED" and src == AUTOPILOT:
            mask = int(d["type_mask"])
            p = [_f(d[k]) for k in ("x", "y", "z")]
            p = [math.nan if mask & (1 << i) else v for i, v in enumerate(p)]
            ref_t.append(d["time_boot_ms"] / 1e3)
            ref_p.append(p)
        elif name == "ATTITUDE" and src == TRUTH:
            att_t.append(d["time_boot_ms"] / 1e3)
            roll.append(_f(d["roll"]))
            pitch.append(_f(d["pitch"]))
        elif name == "SERVO_OUTPUT_RAW" and src == AUTOPILOT:
            pwm_t.append(d["time_usec"] / 1e6)
            pwm.append([d[f"servo{i}_raw"] / US_PER_DUTY for i in range(1, 5)])
            pwm_log.append(log_ns)
        elif name == "HEARTBEAT" and src == AUTOPILOT:
            hb_log.append(log_ns)
            hb_armed.append(bool(int(d["base_mode"]) & ARMED_FLAG))
        elif name == "NAMED_VALUE_FLOAT" and src == AUTOPILOT and len(parts) > 5:
            if parts[5] == "QP_US":
                qp.append(_f(d["value"]))
            elif parts[5] == "TICK_US":
                tick.append(_f(d["value"]))
        elif name == "STATUSTEXT":
            raw_events.append((log_ns, f"{src[0]}/{src[1]}", str(d["text"])))
    tl = np.asarray(truth_log, dtype=float)
    tt = np.asarray(truth_t, dtype=float)

    def vehicle_time(log_ns: float) -> float:
        if len(tl) == 0:
            return math.nan
        return float(np.interp(log_ns, tl, tt))

    events = []
    for log_ns, src_s, text in raw_events:
        m = _T_RE.search(text) if text.startswith("SIM: ") else None
        t = float(m.group(1)) if m else vehicle_time(log_ns)
        events.append((t, src_s, text))
    # armed flag of each PWM sample: last heartbeat at or before it (no heartbeat: armed)
    if hb_log:
        idx = np.searchsorted(np.asarray(hb_log, dtype=float), np.asarray(pwm_log, float), "right")
        armed_hb = np.asarray(hb_armed, dtype=bool)
        armed = np.where(idx > 0, armed_hb[np.maximum(idx - 1, 0)], False)
    else:
        armed = np.ones(len(pwm_log), dtype=bool)
    return FlightArrays(
        truth_t_s=tt,
        truth_ned_m=_arr(truth_p, 3),
        ref_t_s=_arr(ref_t),
        ref_ned_m=_arr(ref_p, 3),
        att_t_s=_arr(att_t),
        roll_rad=_arr(roll),
        pitch_rad=_arr(pitch),
        pwm_t_s=_arr(pwm_t),
        pwm_duty=_arr(pwm, 4),
        pwm_armed=np.asarray(armed, dtype=bool),
        qp_us=_arr(qp),
        tick_us=_arr(tick),
        events=tuple(events),
        messages_recorded=n_mav,
    )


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
    airborne_alt_m: float = 0.05,
    window_s: tuple[float, float] | None = None,
) -> tuple[F, F]:
    """(times, 3-D error norms) of the samples in the tracking window (module docstring)."""
    r = zoh(t_s, ref_t_s, ref_ned_m)
    ok = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(pos_ned_m), axis=1)
    ok &= -pos_ned_m[:, 2] > airborne_alt_m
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
    bad = np.any((d < DUTY_MIN - tol) | (d > DUTY_MAX + tol), axis=1)
    return float(d.min()), float(d.max()), int(bad.sum())


def _pct(v: F, q: float) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if len(v) else None


def _clean(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def compute_metrics(
    path: str | Path,
    *,
    takeoff_alt_m: float | None = None,
    window_s: tuple[float, float] | None = None,
    airborne_alt_m: float = 0.05,
    tilt_limit_rad: float = 0.2618,
    pwm_tol_duty: float = 1e-4,
    payload_window_s: float = 15.0,
    fault_window_s: float = 15.0,
    recovery_band_m: float = 0.05,
    recovery_hold_s: float = 2.0,
    steady_window_s: float = 5.0,
    hold_end_s: float | None = None,
    arrays: FlightArrays | None = None,
) -> dict[str, Any]:
    """Metrics of one recording (definitions in the module docstring).

    Parameters
    ----------
    path : str or Path
        The MCAP recording.
    takeoff_alt_m : float, optional
        If given, ``airborne_alt_m`` becomes ``0.5 * takeoff_alt_m`` (m) unless that is lower.
    window_s : (float, float), optional
        Vehicle-time window (s) for tracking error, tilt and steady state.

    Returns
    -------
    dict
        Every key of the scenario table; values not derivable from the log are None.
    """
    fa = arrays if arrays is not None else load_flight(path)
    if takeoff_alt_m is not None:
        airborne_alt_m = max(airborne_alt_m, 0.5 * takeoff_alt_m)
    out: dict[str, Any] = dict.fromkeys(
        ["rms_tracking_error_m", "max_tracking_error_m", "payload_overshoot_pct",
         "fault_max_alt_loss_m", "fault_recovery_s", "steady_state_offset_m", "max_tilt_rad",
         "pwm_min", "pwm_max", "constraint_violations", "floor_contacts_in_flight",
         "qp_solve_us_p50", "qp_solve_us_p99", "tick_us_p99", "messages_recorded",
         "sim_time_s"]
    )
    out["messages_recorded"] = fa.messages_recorded
    t, p = fa.truth_t_s, fa.truth_ned_m
    if len(t):
        out["sim_time_s"] = float(t[-1])
    if len(t) and len(fa.ref_t_s):
        te, err = tracking_errors_m(t, p, fa.ref_t_s, fa.ref_ned_m,
                                    airborne_alt_m=airborne_alt_m, window_s=window_s)
        if len(err):
            out["rms_tracking_error_m"] = float(np.sqrt(np.mean(err**2)))
            out["max_tracking_error_m"] = float(np.max(err))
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
            out["fault_recovery_s"] = fault_recovery_s(t, ealt, tf, recovery_band_m,
                                                       recovery_hold_s)
        if len(te):
            end = hold_end_s if hold_end_s is not None else float(te[-1])
            sel = (t <= end) & (t >= end - steady_window_s) & np.isfinite(ealt)
            sel &= alt > airborne_alt_m
            if np.any(sel):
                out["steady_state_offset_m"] = float(abs(np.mean(ealt[sel])))
    if len(fa.att_t_s):
        sel = np.ones(len(fa.att_t_s), dtype=bool)
        if window_s is not None:
            sel = (fa.att_t_s >= window_s[0]) & (fa.att_t_s <= window_s[1])
        tilt = tilt_rad(fa.roll_rad[sel], fa.pitch_rad[sel])
        if len(tilt):
            out["max_tilt_rad"] = _clean(float(np.nanmax(tilt)))
        ang_bad = int(np.sum((np.abs(fa.roll_rad) > tilt_limit_rad)
                             | (np.abs(fa.pitch_rad) > tilt_limit_rad)))
    else:
        ang_bad = 0
    pmin, pmax, pwm_bad = pwm_stats(fa.pwm_duty, fa.pwm_armed, pwm_tol_duty)
    out["pwm_min"], out["pwm_max"] = _clean(pmin), _clean(pmax)
    out["constraint_violations"] = ang_bad + pwm_bad
    out["floor_contacts_in_flight"] = sum(
        1 for e in fa.events if e[2].startswith("SIM: floor contact"))
    out["qp_solve_us_p50"] = _pct(fa.qp_us, 50)
    out["qp_solve_us_p99"] = _pct(fa.qp_us, 99)
    out["tick_us_p99"] = _pct(fa.tick_us, 99)
    return out
