"""The autopilot's plain values and the decision state its rooms share (no MAVLink, no clock).

``FlightState`` holds only what more than one room reads or writes (armed, mode, flying, the
target in effect, the altitude reference and its ramp, the payload, the last battery report);
each room keeps the rest of its state to itself. ``Result`` and ``Severity`` carry MAVLink's
``MAV_RESULT`` and ``MAV_SEVERITY`` numbers so the pure rooms answer without importing pymavlink
(a unit test pins them to the dialect); the edge modules encode them.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np

from qball_common.ids import MODES

SERVO_HOLD = 1.0
SERVO_RELEASE = -1.0


class Result(enum.IntEnum):
    """A command's answer, as MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(enum.IntEnum):
    """An event's STATUSTEXT severity, as MAV_SEVERITY."""

    CRITICAL = 2
    WARNING = 4
    INFO = 6


def travel(start: tuple[float, float, float], goal: tuple[float, float, float],
           speed_m_s: float | None, yaw_rad: float | None = None) -> Target:
    """The target that goes from ``start`` to ``goal`` (north, east, alt m) at ``speed_m_s``
    (m/s) and stops there; with no speed (or no distance) the goal itself."""
    d = [g - s0 for g, s0 in zip(goal, start, strict=True)]
    dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if speed_m_s is None or speed_m_s <= 0.0 or dist < 1e-6:
        return Target(*goal, yaw_rad=yaw_rad)
    k = speed_m_s / dist
    # NED velocity: north, east, down (altitude up)
    return Target(*start, (d[0] * k, d[1] * k, -d[2] * k), yaw_rad, stop_at=goal)


@dataclasses.dataclass(frozen=True, slots=True)
class Now:
    vehicle_s: float
    wall_s: float


@dataclasses.dataclass(frozen=True, slots=True)
class Battery:
    """The pack as the vehicle's battery monitor reports it (the emulator's BATTERY_STATUS).

    ``voltage_v`` pack voltage (V); ``current_a`` (A), ``consumed_mah`` (mAh) and
    ``remaining_pct`` (0..100) None where unknown; ``cells_mv`` the cell voltages (mV) as
    measured, () when only the total is known.
    """

    voltage_v: float
    current_a: float | None = None
    consumed_mah: float | None = None
    remaining_pct: int | None = None
    cells_mv: tuple[int, ...] = ()


@dataclasses.dataclass(slots=True)
class Target:
    """The position set-point in NED, with an optional velocity feed-forward and yaw.

    ``yaw_rad`` is a NED yaw set-point (clockwise seen from above, 0 = north); None keeps the
    yaw set-point in effect (``FlightState.yaw_sp_rad``): take-off, mission items, LOITER, LAND
    and RTL hold the yaw the vehicle was last given.

    ``stop_at`` (north, east, alt m): a travel at a set speed (DO_CHANGE_SPEED, DO_REPOSITION
    p1): the target moves with its velocity feed-forward and stops there (``Guidance.advance``).
    """

    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    stop_at: tuple[float, float, float] | None = None


class Events:
    """The tick's events, each sent as one STATUSTEXT by the telemetry at the end of the tick."""

    def __init__(self) -> None:
        self.pending: list[tuple[int, str]] = []

    def note(self, severity: Severity, text: str) -> None:
        self.pending.append((severity, text))


@dataclasses.dataclass(slots=True)
class FlightState:
    """What the rooms share. ``ramp`` is (goal altitude m, rate m/s) of a take-off or landing;
    ``ref_alt_m`` the altitude reference the outer loops track; ``home`` north/east at arming."""

    armed: bool = False
    mode: int = MODES["STABILIZE"]
    flying: bool = False
    home: tuple[float, float] = (0.0, 0.0)
    target: Target = dataclasses.field(default_factory=Target)
    yaw_sp_rad: float = 0.0  # NED yaw set-point in effect (rad, [-pi, pi)); 0 from arming
    ramp: tuple[float, float] | None = None
    ref_alt_m: float = 0.0
    payload_attached: bool = False
    servo: float = SERVO_HOLD  # payload servo -1..1
    vehicle_s: float = 0.0  # vehicle time of the last control tick (s)
    battery: Battery | None = None
    battery_v: float = math.nan
    speed_m_s: float | None = None  # DO_CHANGE_SPEED in effect (None: the controllers' own)
    # why the thrust authority was lost (onboard.health): a controlled descent, no take-off,
    # no other mode, until a new arm
    authority_lost: str | None = None


__all__ = [
    "Battery",
    "Events",
    "FlightState",
    "Now",
    "Result",
    "SERVO_HOLD",
    "SERVO_RELEASE",
    "Severity",
    "Target",
    "travel",
]


@dataclasses.dataclass(slots=True)
class TickInputs:
    """What arrived since the last tick.

    ``gyro_rad_s`` is set when a new HIL_SENSOR frame arrived (a control tick); None for a
    housekeeping tick (messages and link failsafes only, no actuator output). ``battery`` is
    the latest battery report; ``battery_v`` a bare pack voltage (V) when that is all there is.
    """

    gyro_rad_s: np.ndarray | None = None
    accel_m_s2: np.ndarray | None = None
    mocap: list[tuple[float, np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)
    battery_v: float | None = None
    battery: Battery | None = None
    ground: list[Any] = dataclasses.field(default_factory=list)
    late_us: float = 0.0
    frame_seen: bool = False  # a re-sent frame arrived: the vehicle link is alive
