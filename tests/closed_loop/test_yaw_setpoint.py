"""GUIDED yaw set-point in process (emulator physics + autopilot core).

SET_POSITION_TARGET_LOCAL_NED's yaw (NED, clockwise seen from above; used unless the type_mask
has YAW_IGNORE, bit 10) becomes the attitude loop's yaw command; the position holds while the
vehicle turns; POSITION_TARGET_LOCAL_NED publishes the yaw target; the yaw error is wrapped
(the vehicle turns the short way across +-180 deg); a target without a yaw (YAW_IGNORE, LOITER)
keeps the yaw in effect.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from loop import Loop, command, ground

from qball_common.ids import MODES
from qball_common.link import mavlink

M = mavlink
POS_ONLY = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
ALT_M = 0.8


def _sp(north_m: float, east_m: float, yaw_rad: float, mask: int = POS_ONLY) -> Any:
    return ground(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, north_m, east_m, -ALT_M, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, yaw_rad, 0.0))


def _stream(L: Loop, north_m: float, east_m: float, yaw_rad: float, seconds: float,
            mask: int = POS_ONLY) -> int:
    """Stream the set-point at 10 Hz for ``seconds``; return the log index where it began."""
    start = len(L.log)
    for _ in range(int(round(seconds * 10))):
        L.send(_sp(north_m, east_m, yaw_rad, mask))
        L.run(0.1)
    return start


def _yaw_err_deg(yaw_rad: np.ndarray, want_rad: float) -> np.ndarray:
    return np.degrees(np.array([math.remainder(y - want_rad, 2 * math.pi) for y in yaw_rad]))


def _hover() -> Loop:
    L = Loop()
    L.arm_and_takeoff(ALT_M)
    L.run(7.0)
    assert abs(L.sim.truth.alt_m - ALT_M) < 0.02
    assert abs(math.degrees(L.sim.truth.euler_rad[2])) < 0.5  # yaw 0 by default
    return L


def _last_target(L: Loop) -> Any:
    return [m for m in L.out_msgs if m.get_type() == "POSITION_TARGET_LOCAL_NED"][-1]


def test_yaw_setpoint_45_deg_is_reached_and_the_position_holds() -> None:
    L = _hover()
    want = math.radians(45.0)
    start = _stream(L, 0.0, 0.0, want, 8.0)
    t, pos, euler, _ = L.arrays()
    t, pos, euler = t[start:] - t[start], pos[start:], euler[start:]
    err = _yaw_err_deg(euler[:, 2], want)
    # The turn: within 1 deg 2 s after the set-point, within 0.25 deg over the last 3 s.
    assert np.max(np.abs(err[t >= 2.0])) < 1.0, np.max(np.abs(err[t >= 2.0]))
    assert np.max(np.abs(err[t >= 5.0])) < 0.25, np.max(np.abs(err[t >= 5.0]))
    # Positive NED yaw is clockwise seen from above: the nose went from north toward east.
    assert err[0] < -40.0 and 40.0 < math.degrees(euler[-1, 2]) < 50.0
    # The position (the set-point's N 0 E 0, where it took off) holds while it turns.
    horiz = np.hypot(pos[:, 0], pos[:, 1])
    assert np.max(horiz) < 0.02, np.max(horiz)
    assert np.max(np.abs(-pos[:, 2] - ALT_M)) < 0.02
    # The estimate agrees with truth, and the telemetry publishes the yaw target.
    assert abs(_yaw_err_deg(np.array([L.ap.estimator.estimate().euler_rad[2]]), want)[0]) < 0.5
    tgt = _last_target(L)
    assert not tgt.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert tgt.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    assert abs(tgt.yaw - want) < 1e-6


def test_yaw_ignored_or_not_given_keeps_the_yaw_in_effect() -> None:
    L = _hover()
    want = math.radians(-30.0)
    _stream(L, 0.0, 0.0, want, 4.0)
    # YAW_IGNORE: the yaw field (here 1 rad) is not used; the new position is.
    start = _stream(L, 0.3, 0.0, 1.0, 5.0, POS_ONLY | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
    t, pos, euler, _ = L.arrays()
    assert np.max(np.abs(_yaw_err_deg(euler[start:, 2], want))) < 1.0
    assert abs(pos[-1, 0] - 0.3) < 0.03 and abs(pos[-1, 1]) < 0.03
    assert abs(_last_target(L).yaw - want) < 1e-6
    # A non-finite yaw (not ignored) refuses the whole set-point.
    refused = L.ap.counters["refused_setpoints"]
    L.send(_sp(0.0, 0.0, math.nan))
    L.run(0.1)
    assert L.ap.counters["refused_setpoints"] == refused + 1
    assert abs(L.ap.target.north_m - 0.3) < 1e-6  # the last accepted set-point (float32)
    # LOITER holds the position and the yaw it was flying.
    L.set_mode("LOITER")
    L.run(3.0)
    assert L.ap.mode == MODES["LOITER"]
    t, pos, euler, _ = L.arrays()
    assert np.max(np.abs(_yaw_err_deg(euler[-300:, 2], want))) < 1.0


def test_yaw_error_is_wrapped_the_vehicle_turns_the_short_way() -> None:
    L = _hover()
    _stream(L, 0.0, 0.0, math.radians(170.0), 4.0)
    assert abs(_yaw_err_deg(np.array([L.sim.truth.euler_rad[2]]), math.radians(170.0))[0]) < 1.0
    # 170 -> -170 deg: 20 deg through 180, not 340 deg through 0.
    start = _stream(L, 0.0, 0.0, math.radians(-170.0), 3.0)
    t, pos, euler, _ = L.arrays()
    yaw_deg = np.degrees(euler[start:, 2])
    assert np.min(np.abs(yaw_deg)) > 165.0, np.min(np.abs(yaw_deg))
    assert abs(_yaw_err_deg(euler[-1:, 2], math.radians(-170.0))[0]) < 1.0
    assert abs(math.degrees(L.ap.state.yaw_sp_rad) + 170.0) < 1e-4  # float32 on the wire
    # the estimate's yaw stayed in [-pi, pi] through the wrap
    assert abs(L.ap.estimator.estimate().euler_rad[2]) <= math.pi


@pytest.mark.parametrize(("effectiveness", "within_deg"), [(0.9, 1.5), (0.8, 4.0)])
def test_an_untold_motor_loss_leaves_no_standing_yaw_error(effectiveness: float,
                                                           within_deg: float) -> None:
    """One motor weaker than the loop knows (no fault estimator, no notice) turns the vehicle;
    the yaw integral brings it back. With the integral bounded at 0.15 N m (before) a 10 %
    loss stood at 16 deg and 20 % at 41 deg."""
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    L.sim.set_motor_effectiveness(1, effectiveness)
    L.run(15.0)
    t, pos, eul, _ = L.arrays()
    last = t >= t[-1] - 1.0
    yaw_deg = np.degrees(np.abs(eul[last, 2]))
    assert float(yaw_deg.max()) < within_deg, float(yaw_deg.max())
    assert float(np.abs(pos[last, 2] + 0.8).max()) < 0.05  # and the hover holds


def test_a_next_flight_starts_without_the_last_ones_integral() -> None:
    """After a flight whose yaw integral held a 20 % motor loss (1.7 N m), landed with the motor
    whole again: the disarm forgets the integral, and the next flight, which starts from the
    heading the landing left (about 34 deg off) and on the floor, turns to its set-point and
    holds it (the integral carried over, it stood 3.6 deg off)."""
    L = Loop()
    L.arm_and_takeoff(0.8)
    L.run(5.0)
    L.sim.set_motor_effectiveness(1, 0.8)
    L.run(15.0)
    assert L.ap.stack.attitude._int[2] < -1.5  # the loss is held by the integral
    L.send(command(mavlink.MAV_CMD_NAV_LAND))
    L.run(0.1)
    L.sim.set_motor_effectiveness(1, 1.0)
    L.run(12.0)
    assert not L.ap.armed and L.ap.stack.attitude._int == [0.0, 0.0, 0.0]
    n = len(L.log)
    L.arm_and_takeoff(0.8)
    L.run(10.0)
    _, _, eul, _ = L.arrays()
    yaw_deg = np.degrees(eul[n:, 2])
    assert abs(yaw_deg[0]) > 20.0  # it did start off its heading
    assert abs(yaw_deg[-100:]).max() < 1.0, yaw_deg[-1]
