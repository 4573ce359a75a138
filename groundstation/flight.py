"""The arrays of one recorded flight, as :func:`groundstation.metrics.load_flight` reads them.

Plain data (numpy arrays and tuples, vehicle time in s, NED in m); the metrics, the validation
and the report compute from it. No I/O.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["F", "FlightArrays"]

F = NDArray[np.float64]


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
    reached: tuple[tuple[float, int], ...] = ()  # (t_s, seq): MISSION_ITEM_REACHED
    counters_t_s: F = dataclasses.field(default_factory=lambda: np.zeros(0))
    ctl_n: F = dataclasses.field(default_factory=lambda: np.zeros(0))  # CTL_N at counters_t_s
    sat_n: F = dataclasses.field(default_factory=lambda: np.zeros(0))  # SAT_N, same samples
    out_n: F = dataclasses.field(default_factory=lambda: np.zeros(0))  # OUT_N, same samples
    soft_n: F = dataclasses.field(default_factory=lambda: np.zeros(0))  # SOFT_N, same samples

    @classmethod
    def empty(cls, **fields: Any) -> FlightArrays:
        """The arrays of a recording with no samples, with ``fields`` set (tests, empty logs)."""
        e = np.zeros(0)
        base: dict[str, Any] = dict(
            truth_t_s=e, truth_ned_m=np.zeros((0, 3)), ref_t_s=e, ref_ned_m=np.zeros((0, 3)),
            att_t_s=e, roll_rad=e, pitch_rad=e, pwm_t_s=e, pwm_duty=np.zeros((0, 4)),
            pwm_armed=np.zeros(0, dtype=bool), qp_us=e, tick_us=e, events=(),
            messages_recorded=0)
        base.update(fields)
        return cls(**base)

    def __post_init__(self) -> None:
        for a, b in (("truth_t_s", "truth_ned_m"), ("ref_t_s", "ref_ned_m"),
                     ("pwm_t_s", "pwm_duty")):
            if len(getattr(self, a)) != len(getattr(self, b)):
                raise ValueError(f"{a} and {b} differ in length")
