"""Guidance alone: GUIDED set-points (validation, fence, the 2 Hz rule), ramps and references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from onboard_rooms import Rooms

from onboard.guidance import HORIZON_STEPS, Setpoint, wrap_pi
from onboard.state import Target
from qball_common.ids import MODES


def _guided() -> Rooms:
    r = Rooms(start=(1.0, 2.0, 0.0))
    r.modes.arm()
    r.modes.takeoff(0.8)
    r.texts()
    return r


def _sp(n: float = 1.5, e: float = 2.0, alt: float = 0.8, vel: tuple[float, float, float] |
        None = None, yaw: float | None = None) -> Setpoint:
    return Setpoint(True, (n, e, -alt), vel, yaw)


def test_a_setpoint_applies_once_the_stream_runs_at_2_hz() -> None:
    r = _guided()
    g = r.guidance
    g.setpoint(_sp(), 10.0)
    assert g.pending == Target(1.5, 2.0, 0.8) and not g.stream_started  # the first: held
    g.setpoint(_sp(), 10.5 + 1e-6)
    assert not g.stream_started  # more than 0.5 s after the one before
    g.setpoint(_sp(1.6), 11.0)
    assert g.stream_started and g.pending is None and r.state.target == Target(1.6, 2.0, 0.8)
    assert r.state.ramp is None  # a set-point ends the climb


def test_refusals_are_counted_and_said() -> None:
    r = Rooms()
    r.guidance.setpoint(_sp(), 1.0)  # not flying
    assert r.counters["refused_setpoints"] == 1 and r.texts() == []
    r = _guided()
    fence, ceiling = r.params["FENCE_XY_M"], r.params["FENCE_ALT_M"]
    for sp, why in (
        (Setpoint(False, (1.0, 2.0, -0.8), None, None), "frame"),
        (_sp(math.nan), "not finite"),
        (_sp(vel=(0.0, math.inf, 0.0)), "not finite"),
        (_sp(yaw=math.nan), "not finite"),
        (Setpoint(True, None, None, 0.0), "not finite"),  # neither position nor velocity
        # measured from home (1, 2); the reason names the distance and the parameter
        (_sp(1.0 + fence + 0.01), f"outside fence (5.0 m from home > FENCE_XY_M {fence:g})"),
        (_sp(e=2.0 - fence - 1.0), f"outside fence (6.0 m from home > FENCE_XY_M {fence:g})"),
        (_sp(alt=ceiling + 0.1), f"outside fence (alt 3.1 m > FENCE_ALT_M {ceiling:g})"),
        (_sp(alt=-0.1), "outside fence (alt -0.1 m below the floor)"),
    ):
        r.guidance.setpoint(sp, 1.0)
        assert r.texts() == [f"setpoint refused: {why}"], sp
    assert r.counters["refused_setpoints"] == 9
    r.guidance.setpoint(_sp(1.0 + fence, 2.0 - fence, ceiling), 1.0)  # on the edges: accepted
    assert r.texts() == [] and r.guidance.pending is not None


def test_velocity_only_starts_from_here_and_yaw_is_kept() -> None:
    r = _guided()
    sp = Setpoint(True, None, (0.1, 0.0, 0.0), 0.5)
    r.guidance.setpoint(sp, 1.0)
    r.guidance.setpoint(sp, 1.1)
    t = r.state.target
    assert (t.north_m, t.east_m, t.vel_ned_m_s, t.yaw_rad) == (1.0, 2.0, (0.1, 0.0, 0.0), 0.5)
    r.guidance.take_yaw()
    assert r.state.yaw_sp_rad == 0.5
    r.state.target = Target(yaw_rad=math.pi)
    r.guidance.take_yaw()
    assert r.state.yaw_sp_rad == -math.pi and wrap_pi(3 * math.pi / 2) == -math.pi / 2


def test_ramp_and_feed_forward_advance() -> None:
    r = _guided()
    s = r.state
    s.ref_alt_m, s.ramp = 0.0, (0.1, 1.0)
    r.guidance.advance(0.05)
    assert s.ref_alt_m == 0.05 and s.ramp == (0.1, 1.0) and s.target.alt_m == 0.05
    r.guidance.advance(0.06)
    assert s.ref_alt_m == 0.1 and s.ramp is None  # a climb ends at its goal
    s.ramp = (0.0, 1.0)
    for _ in range(5):
        r.guidance.advance(0.05)
    assert s.ref_alt_m == 0.0 and s.ramp == (0.0, 1.0)  # a landing ramp stays to touch-down
    s.ramp, s.target = None, Target(0.0, 0.0, 1.0, (1.0, -2.0, 0.5))
    r.guidance.advance(0.1)
    assert (s.target.north_m, s.target.east_m, s.target.alt_m) == pytest.approx((0.1, -0.2, 0.95))
    assert s.ref_alt_m == s.target.alt_m


def test_references_carry_the_ramp_over_the_horizon() -> None:
    r = _guided()
    s = r.state
    s.ref_alt_m, s.ramp, s.target = 0.2, (0.5, 0.2), Target(1.0, 2.0, 0.2, (0.3, 0.4, -0.1))
    refs = r.guidance.references(0.05)
    traj = refs["alt"].trajectory
    assert traj is not None and len(traj) == HORIZON_STEPS
    assert traj[0] == pytest.approx(0.21) and traj[-1] == 0.5 and np.all(np.diff(traj) >= 0)
    assert (refs["north"].setpoint, refs["north"].rate) == (1.0, 0.3)
    assert (refs["east"].setpoint, refs["alt"].rate) == (2.0, 0.1)
    assert r.guidance.references(0.05) is refs  # unchanged set-points: the same references
    s.ramp = None
    assert r.guidance.references(0.05)["alt"].trajectory is None
    assert s.mode == MODES["GUIDED"]
