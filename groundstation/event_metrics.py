"""The metrics read from the autopilot's announcements: fault findings and the controlled
descent after a lost thrust authority (definitions in ``groundstation.metrics``' docstring and
``DEFINITIONS``). Pure: events (vehicle time, "sysid/compid", text) and truth arrays in, a dict
of metrics out.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from groundstation.flight import F

__all__ = ["FOUND_RE", "LOST_PREFIX", "TOUCH_M", "descent_metrics", "fault_findings"]

# the autopilot's onboard fault finding (onboard.health): motor N (or all four) and its percent
FOUND_RE = re.compile(r"^(?:motor (\d)|all motors) at ([0-9.]+) %, found in ")


def fault_findings(events: Sequence[tuple[float, str, str]]) -> dict[str, Any]:
    """The fault metrics of the autopilot's findings: count, and of the first one the delay
    after the emulator's first ``SIM: fault applied``, the motor (0 = all) and the estimate.
    Event times are those ``load_flight`` gives: a text's own ``t=`` where it has one (the
    autopilot announces a fault up to 0.5 s after it first found it, at the ``t=`` it names)."""
    found = [(t, FOUND_RE.match(text)) for t, src, text in events if src == "1/1"]
    hits = [(t, m) for t, m in found if m is not None]
    out: dict[str, Any] = {"fault_detections": len(hits), "fault_detected_delay_s": None,
                           "fault_motor_isolated": None, "fault_effectiveness_est": None}
    if hits:
        t, m = hits[0]
        out["fault_motor_isolated"] = int(m.group(1)) if m.group(1) else 0
        out["fault_effectiveness_est"] = float(m.group(2)) / 100.0
        applied = [te for te, _, text in events if text.startswith("SIM: fault applied")]
        if applied:
            out["fault_detected_delay_s"] = t - applied[0]
    return out


LOST_PREFIX = "authority lost:"  # the autopilot's announcement (onboard.health, AUTH_EN)
TOUCH_M = 0.05  # "on the floor": the autopilot's landing threshold (onboard.modes.landed)


def descent_metrics(
    events: Sequence[tuple[float, str, str]], t_s: F, alt_m: F, att_t_s: F, tilt: F,
    touch_m: float = TOUCH_M, rate_window_s: float = 0.1, tilt_window_s: float = 1.0,
) -> dict[str, Any]:
    """The controlled descent after a lost authority (module docstring): the number of the
    autopilot's ``authority lost:`` texts, and from the first of them to the touchdown (the
    first truth sample at or below ``touch_m``) the largest descent rate between successive
    truth samples, the mean descent rate over the last ``rate_window_s`` before the touchdown
    and the largest truth tilt in ``[touchdown, touchdown + tilt_window_s]``. None where there
    is no announcement or no touchdown after it."""
    lost = [t for t, src, text in events if src == "1/1" and text.startswith(LOST_PREFIX)]
    out: dict[str, Any] = {"authority_losses": len(lost), "descent_max_rate_m_s": None,
                           "touchdown_rate_m_s": None, "touchdown_tilt_rad": None}
    if not lost:
        return out
    after = np.flatnonzero(t_s >= lost[0])
    if len(after) == 0:
        return out
    i0 = int(after[0])
    down = np.flatnonzero(alt_m[i0:] <= touch_m)
    if len(down) == 0:
        return out
    i1 = i0 + int(down[0])
    if i1 > i0:
        tt, aa = t_s[i0:i1 + 1], alt_m[i0:i1 + 1]
        dt = np.diff(tt)
        ok = dt > 0
        rate = -np.diff(aa)[ok] / dt[ok]
        if len(rate):
            out["descent_max_rate_m_s"] = float(np.max(rate))
        t_td = float(t_s[i1])
        j = int(np.searchsorted(t_s, t_td - rate_window_s, side="left"))
        j = min(max(j, i0), i1 - 1)
        if t_s[i1] > t_s[j]:
            out["touchdown_rate_m_s"] = float((alt_m[j] - alt_m[i1]) / (t_s[i1] - t_s[j]))
    t_td = float(t_s[i1])
    sel = (att_t_s >= t_td) & (att_t_s <= t_td + tilt_window_s)
    if np.any(sel):
        out["touchdown_tilt_rad"] = float(np.max(tilt[sel]))
    return out
