"""Vehicle-time failsafes in process (emulator physics + autopilot core): geofence, low battery,
tilt beyond the envelope. Each is logged as a STATUSTEXT and acts as DESIGN section 4 says."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from loop import Loop  # noqa: E402

from qball_common.ids import MODES  # noqa: E402


def _hover(params=None) -> Loop:
    L = Loop(params)
    L.arm_and_takeoff(0.8)
    L.run(8.0)
    assert abs(L.sim.truth.alt_m - 0.8) < 0.02
    return L


def test_geofence_breach_loiters_at_the_fence():
    L = _hover({"FENCE_XY_M": 2.0})
    L.ap.target.north_m = 0.9  # fly to 0.9 m north (inside the 2 m fence)
    L.run(6.0)
    assert abs(L.sim.truth.pos_ned_m[0] - 0.9) < 0.05
    L.ap.params.set("FENCE_XY_M", 0.5)  # the fence shrinks under the vehicle
    L.run(0.1)
    assert any("geofence" in e for e in L.events)
    assert L.ap.mode == MODES["LOITER"]
    home_n = L.ap.home[0]
    # held inside the fence by 1.5 margins (a third of the 0.5 m fence: 0.25 m), not at the breach
    assert abs(L.ap.target.north_m - (home_n + 0.25)) < 1e-9
    L.run(8.0)
    n = L.sim.truth.pos_ned_m[0]
    assert abs(n - 0.25) < 0.05 and abs(L.sim.truth.alt_m - 0.8) < 0.03
    assert any(e.startswith("geofence: back inside") for e in L.events)


def test_low_battery_lands_and_disarms():
    L = _hover()
    assert not any("battery" in e for e in L.events)
    L.ap.params.set("FS_BATT_V", 20.0)  # above any 3S pack: the failsafe must fire at once
    L.run(0.2)
    assert any("battery" in e and "LAND" in e for e in L.events)
    assert L.ap.mode == MODES["LAND"] or not L.ap.armed
    L.run(6.0)  # 0.8 m at 0.3 m/s
    assert not L.ap.armed and L.sim.truth.alt_m < 0.02
    assert any(e.startswith("landed") for e in L.events)


def test_tilt_beyond_the_envelope_triggers_attitude_recovery_and_levels():
    L = _hover()
    # The recovery brushes the floor for ~0.5 s before it climbs again: crash detection
    # (tests/closed_loop/test_crash.py) would disarm it; this test is about the levelling.
    L.ap.params.set("CRASH_TMO_S", 10.0)
    # Two dead motors are beyond the thrust authority too (the IMU's mass finding reads the
    # thrust deficit as 4-6 kg): with AUTH_EN 1 it would land; here the motors come back.
    L.ap.params.set("AUTH_EN", 0)
    # Right and front motors dead: roll right and pitch down, their yaw torques cancel.
    L.sim.set_motor_effectiveness(1, 0.0)
    L.sim.set_motor_effectiveness(2, 0.0)
    for _ in range(100):
        L.run(0.01)
        if any("attitude recovery" in e for e in L.events):
            break
    assert any("attitude recovery" in e for e in L.events)
    tilt_at_trigger = max(abs(a) for a in L.sim.truth.euler_rad[:2])
    assert tilt_at_trigger > L.ap.params["FS_TILT_RAD"] - 0.1  # the estimate lags truth a little
    L.sim.set_motor_effectiveness(1, 1.0)  # motors back: recovery must level the vehicle
    L.sim.set_motor_effectiveness(2, 1.0)
    L.run(3.0)
    assert any("attitude recovered" in e for e in L.events)
    t, p, e, d = L.arrays()
    assert np.all(np.abs(e[-100:, :2]) < math.radians(5.0))
    assert L.ap.armed and L.sim.truth.alt_m > 0.2
