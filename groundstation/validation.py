"""Did the flight do what its scenario says? Checks a recording against the scenario's ``[expect]``.

A flight is a result only if it flew its scenario: the take-off altitude reached in time, the
waypoints visited in order, the events recorded, the mission's last item reached, the vehicle
where the mission leaves it. :func:`check_flight` answers from the recording's arrays
(:class:`groundstation.metrics.FlightArrays`) with ``(mission_completed, invalid_reasons)``;
an empty list of reasons is a valid flight. Pure functions over numpy, no I/O.

The ``[expect]`` table of a scenario TOML (every key optional)::

    takeoff = { alt_m = 0.8, by_s = 12.0, tol_m = 0.05 }  # truth within tol_m of alt_m by by_s
    visit_radius_m = 0.1
    visit = [[1.0, 0.0, 0.8], [1.0, 1.0, 0.8]]  # [north, east, alt]: target set, truth within
                                                # visit_radius_m before the next target, in order
    end = { n = 0.0, e = 0.0, alt_m = 0.8, tol_m = 0.05 }  # truth at the last sample
    events = [{ text = "SIM: fault applied", after_s = 24.0, by_s = 26.0 }]  # STATUSTEXT prefix
    mission_completed = true                    # MISSION_ITEM_REACHED of the last item
    descent = { max_rate_m_s = 0.5, touchdown_rate_m_s = 0.4, touchdown_tilt_rad = 0.05 }
        # a lost authority (``authority lost:`` STATUSTEXT) and a controlled descent after it:
        # a touchdown, the rates and the touchdown tilt within these (metrics.descent_metrics),
        # and no "crash detected" from the autopilot

Besides what a scenario declares, an autopilot STATUSTEXT that starts with ``failsafe`` or ends
with ``aborted`` makes a flight invalid (the autopilot's own words become the reason).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from groundstation.metrics import FlightArrays, descent_metrics, tilt_rad

TARGET_TOL_M = 1e-3  # the published target "is" a waypoint within float32 rounding


class ExpectError(ValueError):
    """A malformed ``[expect]`` table (the message names the key)."""


@dataclasses.dataclass(frozen=True, slots=True)
class EventExpect:
    text: str  # STATUSTEXT prefix
    after_s: float = -math.inf
    by_s: float = math.inf


@dataclasses.dataclass(frozen=True, slots=True)
class Expectations:
    """What a flight must do to be valid (see the module docstring)."""

    takeoff_alt_m: float | None = None
    takeoff_by_s: float = math.inf
    takeoff_tol_m: float = 0.05
    visit: tuple[tuple[float, float, float], ...] = ()  # (north, east, alt) m
    visit_radius_m: float = 0.1
    end: tuple[float, float, float] | None = None
    end_tol_m: float = 0.05
    events: tuple[EventExpect, ...] = ()
    mission_completed: bool = False
    # the controlled descent's bounds: max rate m/s, touchdown rate m/s, touchdown tilt rad
    descent: tuple[float, float, float] | None = None

    @classmethod
    def from_toml(cls, doc: dict[str, Any]) -> Expectations:
        """From the ``[expect]`` table; raises ExpectError naming the bad key."""
        known = {"takeoff", "visit", "visit_radius_m", "end", "events", "mission_completed",
                 "descent"}
        unknown = set(doc) - known
        if unknown:
            raise ExpectError(
                f"[expect]: unknown key(s) {sorted(unknown)} (known: {sorted(known)})"
            )
        kw: dict[str, Any] = {}
        if "takeoff" in doc:
            tk = _table(doc["takeoff"], "takeoff", {"alt_m", "by_s", "tol_m"})
            kw["takeoff_alt_m"] = _pos(tk, "alt_m", "takeoff")
            kw["takeoff_by_s"] = _num(tk, "by_s", "takeoff", math.inf)
            kw["takeoff_tol_m"] = _pos(tk, "tol_m", "takeoff", 0.05)
        if "visit" in doc:
            pts = doc["visit"]
            if not isinstance(pts, list) or not all(
                isinstance(p, list) and len(p) == 3 and all(_is_num(v) for v in p) for p in pts
            ):
                raise ExpectError("[expect] visit: a list of [north, east, alt] numbers")
            kw["visit"] = tuple((float(p[0]), float(p[1]), float(p[2])) for p in pts)
        if "visit_radius_m" in doc:
            kw["visit_radius_m"] = _pos(doc, "visit_radius_m", "")
        if "end" in doc:
            en = _table(doc["end"], "end", {"n", "e", "alt_m", "tol_m"})
            kw["end"] = (_num(en, "n", "end"), _num(en, "e", "end"), _num(en, "alt_m", "end"))
            kw["end_tol_m"] = _pos(en, "tol_m", "end", 0.05)
        if "events" in doc:
            evs = doc["events"]
            if not isinstance(evs, list):
                raise ExpectError("[expect] events: a list of { text, after_s, by_s } tables")
            out = []
            for i, ev in enumerate(evs):
                tb = _table(ev, f"events[{i}]", {"text", "after_s", "by_s"})
                if not isinstance(tb.get("text"), str) or not tb["text"]:
                    raise ExpectError(f"[expect] events[{i}]: text must be a non-empty string")
                out.append(EventExpect(tb["text"], _num(tb, "after_s", f"events[{i}]", -math.inf),
                                       _num(tb, "by_s", f"events[{i}]", math.inf)))
            kw["events"] = tuple(out)
        if "mission_completed" in doc:
            if not isinstance(doc["mission_completed"], bool):
                raise ExpectError("[expect] mission_completed: true or false")
            kw["mission_completed"] = doc["mission_completed"]
        if "descent" in doc:
            keys = ("max_rate_m_s", "touchdown_rate_m_s", "touchdown_tilt_rad")
            dc = _table(doc["descent"], "descent", set(keys))
            kw["descent"] = tuple(_pos(dc, k, "descent") for k in keys)
        return cls(**kw)


def _is_num(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _table(v: Any, name: str, keys: set[str]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ExpectError(f"[expect] {name}: a table {{ {', '.join(sorted(keys))} }}")
    bad = set(v) - keys
    if bad:
        raise ExpectError(f"[expect] {name}: unknown key(s) {sorted(bad)}")
    return v


def _num(tb: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in tb and default is not None:
        return default
    v = tb.get(key)
    if not _is_num(v):
        raise ExpectError(f"[expect] {where} {key}: a finite number".replace("  ", " "))
    assert isinstance(v, int | float)  # _is_num: a finite int or float
    return float(v)


def _pos(tb: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    v = _num(tb, key, where, default)
    if not v > 0:
        raise ExpectError(f"[expect] {where} {key}: must be > 0, got {v}".replace("  ", " "))
    return v


def mission_completed(fa: FlightArrays, mission_count: int) -> bool:
    """True if the autopilot reported the mission's last item reached (MISSION_ITEM_REACHED)."""
    return mission_count > 0 and any(seq == mission_count - 1 for _, seq in fa.reached)


def check_flight(
    fa: FlightArrays, exp: Expectations, mission_count: int
) -> tuple[bool, list[str]]:
    """``(mission_completed, invalid_reasons)`` of a recording against ``exp``."""
    reasons: list[str] = []
    t, pos = fa.truth_t_s, fa.truth_ned_m
    alt = -pos[:, 2] if len(pos) else np.zeros(0)
    if exp.takeoff_alt_m is not None:
        goal, by = exp.takeoff_alt_m, exp.takeoff_by_s
        sel = t <= by
        ok = sel & (np.abs(alt - goal) <= exp.takeoff_tol_m)
        if not np.any(ok):
            best = max(0.0, float(np.max(alt[sel]))) if np.any(sel) else 0.0  # not "-0.00"
            reasons.append(f"take-off not reached: {best:.2f} of {goal:.2f} m by {by:.1f} s")
    if exp.visit:
        reasons += _check_visits(fa, exp)
    for ev in exp.events:
        hits = [e for e in fa.events if e[2].startswith(ev.text)]
        if not any(ev.after_s <= e[0] <= ev.by_s for e in hits):
            when = ""
            if math.isfinite(ev.after_s) or math.isfinite(ev.by_s):
                when = f" between {ev.after_s:.1f} and {ev.by_s:.1f} s"
            seen = f" (seen at {hits[0][0]:.1f} s)" if hits else ""
            reasons.append(f"event '{ev.text}' not recorded{when}{seen}")
    done = mission_completed(fa, mission_count)
    if exp.mission_completed and not done:
        last = max((seq for _, seq in fa.reached), default=-1)
        reasons.append(
            f"mission not completed: last item reached {last + 1} of {mission_count}"
        )
    if exp.end is not None:
        if len(t) == 0:
            reasons.append("no truth recorded")
        else:
            n, e, a = exp.end
            d = float(np.linalg.norm(pos[-1] - np.array([n, e, -a])))
            if d > exp.end_tol_m:
                reasons.append(
                    f"ended {d:.3f} m from ({n:.2f}, {e:.2f}, {a:.2f}), more than "
                    f"{exp.end_tol_m:.3f} m"
                )
    if exp.descent is not None:
        reasons += _check_descent(fa, exp.descent)
    for _, src, text in fa.events:
        if src == "1/1" and (text.startswith("failsafe") or text.endswith("aborted")):
            reasons.append(f"autopilot: {text}")
    return done, reasons


def _check_descent(fa: FlightArrays, bounds: tuple[float, float, float]) -> list[str]:
    """The controlled descent after a lost authority, within ``bounds`` (max rate m/s,
    touchdown rate m/s, touchdown tilt rad), with no crash declared."""
    alt = -fa.truth_ned_m[:, 2]  # (0, 3) when nothing was recorded: no samples, no touchdown
    tilt = tilt_rad(fa.roll_rad, fa.pitch_rad)
    d = descent_metrics(fa.events, fa.truth_t_s, alt, fa.att_t_s, tilt)
    if d["authority_losses"] == 0:
        return ["no lost authority announced ('authority lost:')"]
    reasons = [f"autopilot: {text}" for _, src, text in fa.events
               if src == "1/1" and text.startswith("crash detected")]
    got = (d["descent_max_rate_m_s"], d["touchdown_rate_m_s"], d["touchdown_tilt_rad"])
    if got[2] is None:  # the tilt is measured whenever there is a touchdown (and attitude)
        return reasons + ["no touchdown after the lost authority"]
    names = ("descent rate", "touchdown rate", "touchdown tilt")
    units = ("m/s", "m/s", "rad")
    for name, unit, v, bound in zip(names, units, got, bounds, strict=True):
        if v is None or v > bound:
            shown = "none" if v is None else f"{v:.2f}"
            reasons.append(f"{name} {shown} {unit} beyond {bound:.2f} {unit}")
    return reasons


def _check_visits(fa: FlightArrays, exp: Expectations) -> list[str]:
    """Each point: the published target becomes it, then truth comes within the radius before
    the next point's target is published; in order."""
    t, pos = fa.truth_t_s, fa.truth_ned_m
    rt, ref = fa.ref_t_s, fa.ref_ned_m
    n_pts = len(exp.visit)
    set_at: list[float] = []
    k0 = 0
    for i, (n, e, a) in enumerate(exp.visit):
        goal = np.array([n, e, -a])
        hit = np.all(np.abs(ref[k0:] - goal) <= TARGET_TOL_M, axis=1) if len(ref) else []
        idx = np.flatnonzero(hit)
        if len(idx) == 0:
            return [f"waypoint {i + 1} of {n_pts} ({n:.2f}, {e:.2f}, {a:.2f}): the autopilot's "
                    "target never went there"]
        k0 += int(idx[0])
        set_at.append(float(rt[k0]))
    reasons = []
    for i, (n, e, a) in enumerate(exp.visit):
        start = set_at[i]
        stop = set_at[i + 1] if i + 1 < n_pts else math.inf
        sel = (t >= start) & (t <= stop)
        if not np.any(sel):
            reasons.append(f"waypoint {i + 1} of {n_pts} ({n:.2f}, {e:.2f}, {a:.2f}): no truth "
                           "while it was the target")
            continue
        goal = np.array([n, e, -a])
        dmin = float(np.min(np.linalg.norm(pos[sel] - goal, axis=1)))
        if dmin > exp.visit_radius_m:
            reasons.append(f"waypoint {i + 1} of {n_pts} ({n:.2f}, {e:.2f}, {a:.2f}) not visited: "
                           f"closest {dmin:.2f} m (radius {exp.visit_radius_m:.2f} m)")
    return reasons


__all__ = [
    "EventExpect",
    "ExpectError",
    "Expectations",
    "check_flight",
    "mission_completed",
]
