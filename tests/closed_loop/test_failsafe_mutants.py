"""Failsafe and geofence rules of the autopilot core at their edges.

`make mutate` (tools/mutate.py) showed these untested: the strict timeouts, the fence measured
from home (not from the origin), the roll-or-pitch tilt trigger and its recovery hysteresis,
the battery threshold, each failsafe firing once, and none acting on the ground. Every test
starts from one hover at home (3, -2) (copied, not flown again); the vehicle-time checks are
called with crafted estimates so each edge is an exact float comparison.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from loop import Loop, command, ground  # tests/closed_loop on sys.path (rootdir import)

from onboard.core import Now, TickInputs
from onboard.estimator import Estimate
from qball_common.ids import MODES
from qball_common.link import mavlink
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

# its module-scoped flights are flown once: all of its tests on one xdist worker (loadgroup)
pytestmark = pytest.mark.xdist_group("test_failsafe_mutants")

HOME = (3.0, -2.0)


@pytest.fixture(scope="module")
def _hover_once() -> Loop:
    lp = Loop()
    lp.sim = Simulator(lp.sim.params, seed=1, pos_ned_m=(HOME[0], HOME[1], 0.0))
    lp.arm_and_takeoff(0.8)
    lp.run(5.0)
    assert lp.ap.armed and lp.ap.flying and lp.ap.mode == MODES["GUIDED"]
    assert abs(lp.ap.home[0] - HOME[0]) < 0.01 and abs(lp.ap.home[1] - HOME[1]) < 0.01
    return lp


@pytest.fixture()
def hover(_hover_once: Loop) -> Loop:
    lp = copy.deepcopy(_hover_once)
    lp.ap.state.home = HOME  # home as recorded at arming, rounded so the fence edges are exact
    lp.ap.events.pending.clear()
    return lp


def _est(lp: Loop, n: float = 0.0, e: float = 0.0, alt: float = 0.8, roll: float = 0.0,
         pitch: float = 0.0) -> Estimate:
    """The autopilot's estimate moved to (n, e) m from home at ``alt``, with roll/pitch (rad)."""
    est = lp.ap.estimator.estimate()
    return dataclasses.replace(est, pos_ned_m=np.array([HOME[0] + n, HOME[1] + e, -alt]),
                               euler_rad=np.array([roll, pitch, 0.0]))


def _texts(lp: Loop) -> list[str]:
    """Event texts raised since the last tick_finish (what the next STATUSTEXTs will say)."""
    return [t for _, t in lp.ap.events.pending]


def _control_tick(lp: Loop, wall_s: float) -> list[str]:
    """One sensor frame from the emulator at wall time ``wall_s``; returns its STATUSTEXTs."""
    f = lp.sim.sensors()
    mocap = [] if f.mocap is None else [(f.mocap.capture_t_s, np.array(f.mocap.pos_ned_m),
                                         np.array(f.mocap.quat))]
    out = lp.ap.tick(Now(f.t_s, wall_s), TickInputs(gyro_rad_s=np.array(f.imu.gyro_frd_rad_s),
                                                    mocap=mocap, battery_v=f.battery.voltage_v))
    assert out.duty is not None
    d0, d1, d2, d3 = (float(d) for d in out.duty)
    lp.sim.step(ActuatorCommand((d0, d1, d2, d3), out.servo, out.armed))
    return [m.text for m in out.to_ground if m.get_type() == "STATUSTEXT"]


def _housekeeping(lp: Loop, wall_s: float, **inputs: object) -> list[str]:
    out = lp.ap.tick(Now(lp.sim.t_s, wall_s), TickInputs(**inputs))  # type: ignore[arg-type]
    return [m.text for m in out.to_ground if m.get_type() == "STATUSTEXT"]


# -- geofence --------------------------------------------------------------------------------------
def test_fence_edges_are_inside_and_a_breach_is_held_at_the_fence_around_home(hover: Loop) -> None:
    ap = hover.ap
    fence, ceiling = ap.params["FENCE_XY_M"], ap.params["FENCE_ALT_M"]
    for n, e, alt in ((fence, 0.0, 0.8), (-fence, 0.0, 0.8), (0.0, fence, 0.8),
                      (0.0, -fence, 0.8), (fence, -fence, ceiling)):
        ap._vehicle_failsafes(_est(hover, n, e, alt))
        assert _texts(hover) == [], (n, e, alt)
    assert ap.mode == MODES["GUIDED"]
    out = _est(hover, fence + 1.0, -(fence + 2.0))
    for _ in range(3):  # staying outside: one breach, one event
        ap._vehicle_failsafes(out)
    assert [t for t in _texts(hover) if "geofence" in t] == ["failsafe: geofence -> LOITER"]
    assert ap.mode == MODES["LOITER"]
    # held 1.5 margins inside the fence, on the side of the breach, measured from home
    inset = 1.5 * ap.params["FENCE_MARGIN_M"]
    assert (ap.target.north_m, ap.target.east_m) == (HOME[0] + fence - inset,
                                                     HOME[1] - fence + inset)
    assert ap.target.alt_m == pytest.approx(0.8, abs=0.05)
    margin = ap.params["FENCE_MARGIN_M"]
    ap._vehicle_failsafes(_est(hover, fence - 0.9 * margin))  # inside, but not by the margin
    ap._vehicle_failsafes(_est(hover, fence + 0.01))  # out again: the same breach, no new one
    assert [t for t in _texts(hover) if "geofence" in t] == ["failsafe: geofence -> LOITER"]
    ap._vehicle_failsafes(_est(hover))  # back inside by more than the margin: the fence re-arms
    ap._vehicle_failsafes(_est(hover, 0.0, 0.0, ceiling + 0.5))
    assert [t for t in _texts(hover) if "geofence" in t] == [
        "failsafe: geofence -> LOITER", "geofence: back inside", "failsafe: geofence -> LOITER"]
    assert ap.target.alt_m == pytest.approx(0.8, abs=0.05)  # min(reference, inset ceiling)
    assert (ap.target.north_m, ap.target.east_m) == HOME  # inside north/east: held there


# -- crash ---------------------------------------------------------------------------------------
def test_the_crash_tick_disarms_and_no_other_rule_acts_on_it(hover: Loop) -> None:
    ap = hover.ap
    tmo, fence = ap.params["CRASH_TMO_S"], ap.params["FENCE_XY_M"]
    ap._vehicle_failsafes(_est(hover, alt=0.05))  # fell to the floor, level, at home: timing
    assert _texts(hover) == [] and ap.armed
    ap.state.vehicle_s += tmo  # still there CRASH_TMO_S later, and now outside the fence too
    ap._vehicle_failsafes(_est(hover, fence + 1.0, 0.0, alt=0.05))
    texts = _texts(hover)
    assert texts[0].startswith("crash detected: alt error") and texts[0].endswith(", disarmed")
    assert texts[1:] == ["disarmed (crash)", "mode STABILIZE (crash)"]
    assert not ap.armed and ap.mode == MODES["STABILIZE"]  # no geofence LOITER on a wreck


# -- tilt ----------------------------------------------------------------------------------------
def test_tilt_trigger_on_roll_or_pitch_and_recovery_below_half_the_envelope(hover: Loop) -> None:
    ap = hover.ap
    fs, env = ap.params["FS_TILT_RAD"], ap.params["ENV_TILT_RAD"]
    ap._vehicle_failsafes(_est(hover, roll=fs))
    ap._vehicle_failsafes(_est(hover, pitch=-fs))
    assert _texts(hover) == []  # at the bound: not beyond it
    ap._vehicle_failsafes(_est(hover, roll=fs + 0.01))
    assert _texts(hover) == [f"failsafe: tilt {fs + 0.01:.2f} rad -> attitude recovery"]
    assert ap.telemetry.heartbeat().system_status == mavlink.MAV_STATE_CRITICAL
    before = dict(ap.stack.controllers)
    for tilt in (0.2, 0.5 * env):  # inside the envelope but not below half of it: keep recovering
        ap._vehicle_failsafes(_est(hover, pitch=tilt))
    assert len(_texts(hover)) == 1
    ap._vehicle_failsafes(_est(hover, roll=0.5 * env - 1e-3))
    ap._vehicle_failsafes(_est(hover))
    assert _texts(hover)[1:] == ["attitude recovered"]  # once
    assert ap.telemetry.heartbeat().system_status == mavlink.MAV_STATE_ACTIVE
    # the outer loops restart from where the vehicle is: new controllers on every axis
    assert all(ap.stack.controllers[a] is not before[a] for a in before)
    ap._vehicle_failsafes(_est(hover, pitch=-(fs + 0.01)))  # pitch alone triggers too
    assert _texts(hover)[2:] == [f"failsafe: tilt {fs + 0.01:.2f} rad -> attitude recovery"]


# -- battery -------------------------------------------------------------------------------------
def test_battery_failsafe_strictly_below_the_threshold_once(hover: Loop) -> None:
    ap = hover.ap
    ap.params.set("FS_BATT_V", 10.5)
    ap.state.battery_v = 10.5
    ap._vehicle_failsafes(_est(hover))
    assert _texts(hover) == [] and ap.mode == MODES["GUIDED"]
    ap.state.battery_v = 10.4
    for _ in range(2):
        ap._vehicle_failsafes(_est(hover))
    assert _texts(hover) == ["failsafe: battery 10.40 V -> LAND", "mode LAND (battery)"]
    assert ap.mode == MODES["LAND"]


def test_battery_threshold_zero_is_off_and_any_positive_one_is_on(hover: Loop) -> None:
    low = copy.deepcopy(hover)
    hover.ap.params.set("FS_BATT_V", 0.0)
    hover.ap.state.battery_v = -1.0  # a broken reading: with the failsafe off, nothing happens
    hover.ap._vehicle_failsafes(_est(hover))
    assert _texts(hover) == [] and hover.ap.mode == MODES["GUIDED"]
    low.ap.params.set("FS_BATT_V", 0.5)
    low.ap.state.battery_v = 0.4
    low.ap._vehicle_failsafes(_est(low))
    assert _texts(low) == ["failsafe: battery 0.40 V -> LAND", "mode LAND (battery)"]


# -- on the ground -------------------------------------------------------------------------------
def test_no_failsafe_acts_disarmed_or_armed_on_the_ground() -> None:
    """Low battery and a silent ground station, disarmed and then armed before take-off:
    neither the battery nor the ground-loss failsafe may change the mode."""
    lp = Loop({"FS_BATT_V": 20.0, "FS_GCS_TMO_S": 1.0})
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                           0, 0, 4, 3)
    lp.send(ground(hb))  # once: the ground link is then stale after 1 s
    lp.run(2.0)
    mode = lp.ap.mode
    assert not lp.ap.armed
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    lp.run(2.0)
    assert lp.ap.armed and not lp.ap.flying
    assert not [e for e in lp.events if "failsafe" in e], lp.events
    assert lp.ap.mode == mode


# -- link timeouts (wall clock) ------------------------------------------------------------------
def test_vehicle_link_timeout_is_strict_and_named(hover: Loop) -> None:
    """Real time: lost only past FS_SIM_TMO_S (0.5 s), said by name, then disarmed."""
    _control_tick(hover, 50.0)
    assert _housekeeping(hover, 50.5) == []
    texts = _housekeeping(hover, 50.5 + 1e-6)
    assert texts == ["vehicle link lost", "disarmed (vehicle link lost)"]
    assert not hover.ap.armed


def test_lockstep_vehicle_link_loss_is_reported_and_the_flight_goes_on(hover: Loop) -> None:
    hover.ap.lockstep = True
    _control_tick(hover, 50.0)
    assert _housekeeping(hover, 50.6) == ["vehicle link lost"]
    assert hover.ap.armed and hover.ap.flying
    assert hover.ap.telemetry.heartbeat().system_status == mavlink.MAV_STATE_CRITICAL
    assert _control_tick(hover, 50.61) == ["vehicle link restored"]
    assert hover.ap.armed
    assert hover.ap.telemetry.heartbeat().system_status == mavlink.MAV_STATE_ACTIVE


def test_setpoint_stream_timeout_is_strict(hover: Loop) -> None:
    sp = ground(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, HOME[0], HOME[1], -0.8,
        0, 0, 0, 0, 0, 0, 0, 0))
    for w in (60.0, 60.25):  # two within 0.5 s: the stream has started
        assert _housekeeping(hover, w, ground=[sp], frame_seen=True) == []
    assert hover.ap.guidance.stream_started
    assert _housekeeping(hover, 61.25, frame_seen=True) == []  # FS_SP_TMO_S = 1 s exactly
    texts = _housekeeping(hover, 61.25 + 1e-6, frame_seen=True)
    assert texts == ["failsafe: setpoint stream lost -> LOITER", "mode LOITER (failsafe)"]
    assert hover.ap.mode == MODES["LOITER"]
    assert math.isfinite(hover.ap.target.north_m)


def test_setpoint_stream_failsafe_needs_a_stream_in_guided(hover: Loop) -> None:
    sp = ground(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, HOME[0], HOME[1], -0.8,
        0, 0, 0, 0, 0, 0, 0, 0))
    assert _housekeeping(hover, 60.0, ground=[sp], frame_seen=True) == []  # one: no stream
    assert _housekeeping(hover, 62.0, frame_seen=True) == []
    assert hover.ap.mode == MODES["GUIDED"]
    for w in (63.0, 63.25):
        _housekeeping(hover, w, ground=[sp], frame_seen=True)
    assert hover.ap.guidance.stream_started
    rtl = command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                  MODES["RTL"])
    assert _housekeeping(hover, 63.3, ground=[rtl], frame_seen=True) == ["mode RTL (command)"]
    assert _housekeeping(hover, 65.0, frame_seen=True) == []  # the stream ended with GUIDED
    assert hover.ap.mode == MODES["RTL"]
