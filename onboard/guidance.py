"""Guidance: the target in effect, the take-off/landing ramps, the horizon references, and
GUIDED set-points (validation, geofence, the 2 Hz stream rule).

Pure: it reads the estimate and the parameters and writes the shared ``FlightState``; the
set-point arrives already decoded (``Setpoint``, from ``onboard.ground``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from onboard.control.types import AxisReference, FloatArray
from onboard.estimator import Estimate, Estimator
from onboard.failsafes import fence_violation
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Severity, Target
from qball_common.ids import MODES

MIN_STREAM_HZ = 2.0
HORIZON_STEPS = 80  # altitude ramp samples handed to the outer loops (>= the longest Np)


@dataclasses.dataclass(frozen=True, slots=True)
class Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED, decoded: a field None is ignored by its type_mask.

    ``pos_ned_m`` (m, NED, z down), ``vel_ned_m_s`` (m/s), ``yaw_rad`` (NED yaw);
    ``local_ned`` False for any other coordinate frame.
    """

    local_ned: bool
    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None


def wrap_pi(angle_rad: float) -> float:
    """An angle in [-pi, pi) (rad)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class Guidance:
    """The target, the ramps and the references of the outer loops; the GUIDED stream."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        estimator: Estimator,
        events: Events,
        counters: dict[str, int],
    ) -> None:
        self.state = state
        self.params = params
        self.estimator = estimator
        self.events = events
        self.counters = counters  # the core's: ``refused_setpoints`` counted here
        self.last_sp_wall: float | None = None
        self.stream_started = False  # a >= 2 Hz stream is flying the vehicle
        self.pending: Target | None = None  # the first set-point of a stream, not yet applied
        self._refs_key: tuple[Any, ...] | None = None
        self._refs: dict[str, AxisReference] = {}

    # -------------------------------------------------------------- targets
    def hold_here(self, est: Estimate) -> None:
        """Hold the estimated north/east at the altitude reference; any ramp ends."""
        s = self.state
        s.target = Target(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]), s.ref_alt_m)
        s.ramp = None

    def reset_stream(self) -> None:
        """A mode change: the next set-point starts a new stream."""
        self.stream_started = False
        self.pending = None

    def take_yaw(self) -> None:
        """A target with a yaw makes it the yaw set-point."""
        s = self.state
        if s.target.yaw_rad is not None:
            s.yaw_sp_rad = wrap_pi(s.target.yaw_rad)

    # -------------------------------------------------------------- set-points
    def setpoint(self, sp: Setpoint, wall_s: float) -> None:
        """A GUIDED set-point: applied once the one before it came within 0.5 s (wall clock)."""
        s = self.state
        if s.mode != MODES["GUIDED"] or not s.flying:
            self.counters["refused_setpoints"] += 1
            return
        if not sp.local_ned:
            self._refuse("frame")
            return
        pos, vel, yaw = sp.pos_ned_m, sp.vel_ned_m_s, sp.yaw_rad
        if (
            (pos is not None and not all(math.isfinite(v) for v in pos))
            or (vel is not None and not all(math.isfinite(v) for v in vel))
            or (yaw is not None and not math.isfinite(yaw))
            or (pos is None and vel is None)
        ):
            self._refuse("not finite")
            return
        if pos is not None:
            why = fence_violation(pos[0], pos[1], -pos[2], s.home, self.params, always=True)
            if why is not None:
                self._refuse(f"outside fence ({why})")
                return
        if pos is None:
            assert vel is not None
            est = self.estimator.estimate()
            tgt = Target(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]), est.alt_m, vel, yaw)
        else:
            tgt = Target(pos[0], pos[1], -pos[2], (0.0, 0.0, 0.0) if vel is None else vel, yaw)
        prev = self.last_sp_wall
        self.last_sp_wall = wall_s
        if prev is None or wall_s - prev > 1.0 / MIN_STREAM_HZ:
            self.pending = tgt
            return
        self.stream_started = True
        self.pending = None
        s.target = tgt
        s.ramp = None

    def _refuse(self, why: str) -> None:
        self.counters["refused_setpoints"] += 1
        self.events.note(Severity.WARNING, f"setpoint refused: {why}")

    # -------------------------------------------------------------- references
    def advance(self, ts_s: float) -> None:
        """One outer-loop step of the altitude ramp, or of the velocity feed-forward."""
        s = self.state
        if s.ramp is not None:
            goal, rate = s.ramp
            if goal > s.ref_alt_m:
                s.ref_alt_m = min(goal, s.ref_alt_m + rate * ts_s)
            else:
                s.ref_alt_m = max(goal, s.ref_alt_m - rate * ts_s)
            if s.ref_alt_m == goal and goal > 0.0:  # a landing ramp stays until touch-down
                s.ramp = None
            s.target = dataclasses.replace(s.target, alt_m=s.ref_alt_m)
        else:
            s.ref_alt_m = s.target.alt_m
            if any(s.target.vel_ned_m_s):
                vn, ve, vd = s.target.vel_ned_m_s
                tg = s.target
                s.target = dataclasses.replace(
                    tg,
                    north_m=tg.north_m + vn * ts_s,
                    east_m=tg.east_m + ve * ts_s,
                    alt_m=tg.alt_m - vd * ts_s,
                )
                stop = tg.stop_at
                if stop is not None:
                    # a travel at a set speed: it ends on the goal, never past it
                    left = ((stop[0] - s.target.north_m) * vn + (stop[1] - s.target.east_m) * ve
                            - (stop[2] - s.target.alt_m) * vd)
                    if left <= 0.0:
                        s.target = Target(*stop, yaw_rad=tg.yaw_rad)
                s.ref_alt_m = s.target.alt_m

    def references(self, ts_s: float) -> dict[str, AxisReference]:
        """The three axes' references; the altitude ramp as a trajectory over the horizon."""
        s = self.state
        tgt = s.target
        key = (tgt.north_m, tgt.east_m, tgt.vel_ned_m_s, s.ref_alt_m, s.ramp, ts_s)
        if key == self._refs_key:
            return self._refs  # same set-points as the last outer step (a hover): reuse them
        alt_traj: FloatArray | None = None
        if s.ramp is not None:
            goal, rate = s.ramp
            step = rate * ts_s * (1 if goal > s.ref_alt_m else -1)
            k = np.arange(1, HORIZON_STEPS + 1)
            traj = s.ref_alt_m + step * k
            alt_traj = (np.minimum(traj, goal) if step > 0 else np.maximum(traj, goal)).astype(
                np.float64, copy=False
            )
        self._refs_key = key
        self._refs = {
            "north": AxisReference(tgt.north_m, None, tgt.vel_ned_m_s[0]),
            "east": AxisReference(tgt.east_m, None, tgt.vel_ned_m_s[1]),
            "alt": AxisReference(s.ref_alt_m, alt_traj, -tgt.vel_ned_m_s[2]),
        }
        return self._refs
