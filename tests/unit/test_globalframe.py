"""onboard.globalframe (the frames a global position arrives in) and the speed-paced target
(``state.travel`` + ``Guidance.advance``): pure, against numbers worked by hand."""

from __future__ import annotations

import math

import pytest

from onboard.estimator import Estimator
from onboard.globalframe import Frame, local_from_global
from onboard.guidance import Guidance
from onboard.params import ParamStore
from onboard.state import Events, FlightState, travel
from qball_common.geo import GeoOrigin, geodetic_from_ned
from qball_common.link import mavlink

LAB = GeoOrigin(45.4973, -73.579, 50.0)


def test_frame_numbers_are_the_dialect_s() -> None:
    for f in Frame:
        assert int(f) == getattr(mavlink, f"MAV_FRAME_{f.name}")


def test_amsl_and_relative_altitudes() -> None:
    lat, lon, _ = geodetic_from_ned(LAB, 2.0, -1.0, 0.0)
    for frame in (Frame.GLOBAL, Frame.GLOBAL_INT):  # z AMSL: 51 m is 1 m above the floor
        assert local_from_global(LAB, frame, lat, lon, 51.0) == pytest.approx((2.0, -1.0, -1.0))
    for frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):  # above home
        assert local_from_global(LAB, frame, lat, lon, 1.0) == pytest.approx((2.0, -1.0, -1.0))
    assert local_from_global(LAB, Frame.LOCAL_NED, 1.0, 2.0, 3.0) is None
    assert local_from_global(LAB, 10, lat, lon, 1.0) is None  # terrain: no terrain model
    assert local_from_global(LAB, Frame.GLOBAL, lat, lon, math.nan) is None


def test_travel_velocity_is_the_speed_along_the_leg() -> None:
    t = travel((0.0, 0.0, 1.0), (3.0, 4.0, 1.0), 0.5)
    assert t.vel_ned_m_s == pytest.approx((0.3, 0.4, 0.0)) and t.stop_at == (3.0, 4.0, 1.0)
    up = travel((0.0, 0.0, 1.0), (0.0, 0.0, 2.0), 0.2)
    assert up.vel_ned_m_s == pytest.approx((0.0, 0.0, -0.2))  # climbing: NED down negative
    assert travel((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), None).vel_ned_m_s == (0.0, 0.0, 0.0)
    assert travel((1.0, 0.0, 1.0), (1.0, 0.0, 1.0), 0.5).stop_at is None  # no distance


def test_the_travelling_target_stops_on_the_goal_never_past_it() -> None:
    s = FlightState()
    g = Guidance(s, ParamStore(), Estimator(0.01), Events(), {})
    s.target = travel((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), 0.3)
    s.ref_alt_m = 1.0
    norths = []
    for _ in range(100):  # 0.05 s steps: 0.015 m each
        g.advance(0.05)
        norths.append(s.target.north_m)
    assert norths[0] == pytest.approx(0.015)
    assert max(norths) == 1.0 and norths[-1] == 1.0  # exactly on the goal, not beyond
    k = next(i for i, n in enumerate(norths) if n == 1.0)
    assert k == 66  # 1 m at 0.015 m per step: step 67 would pass it
    assert s.target.vel_ned_m_s == (0.0, 0.0, 0.0) and s.target.stop_at is None
