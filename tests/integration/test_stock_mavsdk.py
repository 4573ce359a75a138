"""Stock MAVSDK-Python 4.1 (native binding, default GROUND_STATION configuration: sysid 245,
no mode overrides) against the real stack paced at real time over loopback, on a stock ground
link (``--stock-gcs-link``: no emulator truth on it). Every step of issue 12's list, each an
assertion: connect, identify (AUTOPILOT_VERSION), ``health_all_ok`` and ``is_armable``,
position and home in the global frame (the ORIGIN_* parameters), flight mode by name, landed
state, params by their types, arm, takeoff, ``goto_location`` (DO_REPOSITION), offboard
position control (SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT as MAVSDK sends them), a
4-waypoint mission uploaded with the mission plugin (global frame, DO_CHANGE_SPEED, a
NAV_DELAY) and flown with progress, land, RTL that lands at home, disarm.

Positions are checked on MAVSDK's own telemetry (GLOBAL_POSITION_INT, the estimate),
converted back to the lab frame by ``qball_common.geo``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from test_gcs_stack import Stack, observer

from qball_common.geo import GeoOrigin, geodetic_from_ned, ned_from_geodetic

mavsdk = pytest.importorskip("mavsdk", reason="mavsdk not installed (test extra)")

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

LAB = GeoOrigin(45.4973, -73.579, 50.0)  # ORIGIN_* defaults = the emulator's lab origin


def call(fn: Callable[[], Any], timeout_s: float = 20.0) -> Any:
    """``fn()`` in a thread: a native call that never returns fails the test, not hangs it."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["r"] = fn()
        except Exception as exc:  # noqa: BLE001 - re-raised below with its text
            box["e"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        raise AssertionError(f"no answer within {timeout_s} s")
    if "e" in box:
        raise box["e"]
    return box.get("r")


def wait(pred: Callable[[], Any], timeout_s: float, what: str, obs: Any = None) -> Any:
    """Poll ``pred`` (pumping the observer, if any) until truthy; fail naming ``what``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if obs is not None:
            obs.pump(0.05)
        else:
            time.sleep(0.05)
        v = pred()
        if v:
            return v
    raise AssertionError(f"{what}: not within {timeout_s} s")


def test_mavsdk_default_config_flies_every_step_of_issue_12() -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.offboard import Offboard, PositionGlobalYaw, PositionNedYaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    st = Stack(("sdk", "obs"), speed=1.0, stock=("sdk",))
    obs = None
    try:
        st.start()
        obs = observer(st, "obs")  # a project link: the estimate and the emulator's truth

        # -- connect, identify
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        assert cfg.system_id == 245  # not our GCS_SYSID: admitted by its GCS heartbeat
        sdk = Mavsdk(cfg)
        sdk.add_any_connection(f"udpin://127.0.0.1:{st.gcs_ports['sdk']}")
        drone = call(lambda: sdk.first_autopilot(20.0), 25.0)
        assert drone is not None
        tel, act, par = Telemetry(drone), Action(drone), Param(drone)
        info, off, mis = Info(drone), Offboard(drone), Mission(drone)
        version = wait(lambda: _try(info.get_version), 10.0, "AUTOPILOT_VERSION")
        assert (version.flight_sw_major, version.flight_sw_minor) == (0, 1)

        # -- health: gyro, accel, mag, local + global position (the mocap fix), home
        wait(lambda: call(tel.health_all_ok) and call(tel.health).is_armable, 20.0,
             "health_all_ok and is_armable", obs)
        h = call(tel.health)
        assert (h.is_global_position_ok, h.is_local_position_ok, h.is_home_position_ok) == \
            (True, True, True)

        # -- position and home in the global frame
        pos = call(tel.position)
        n, e, d = ned_from_geodetic(LAB, pos.latitude_deg, pos.longitude_deg,
                                    pos.absolute_altitude_m)
        assert math.hypot(n, e) < 0.05 and abs(d) < 0.05  # at the origin, on the floor
        assert abs(pos.relative_altitude_m) < 0.05
        def home_at_origin() -> Any:
            hm = call(tel.home)
            return hm if abs(hm.latitude_deg - LAB.lat_deg) < 1e-6 else None  # NaN: not yet

        home = wait(home_at_origin, 10.0, "home")
        assert home.absolute_altitude_m == pytest.approx(50.0, abs=0.01)
        assert abs(home.longitude_deg - LAB.lon_deg) < 1e-6

        # -- flight mode by name, landed state, params by their types
        assert call(tel.flight_mode) == FlightMode.STABILIZED  # ArduCopter 0
        wait(lambda: call(tel.landed_state) == LandedState.ON_GROUND, 10.0, "ON_GROUND")
        assert call(lambda: par.get_param_int("GCS_SYSID")) == 255  # INT32, not float bits
        assert call(lambda: par.get_param_int("FENCE_ENABLE")) == 1
        assert call(lambda: par.get_param_float("ORIGIN_ALT_M")) == 50.0
        call(lambda: par.set_param_float("WP_RADIUS_M", 0.08))  # echoed PARAM_VALUE
        assert call(lambda: par.get_param_float("WP_RADIUS_M")) == pytest.approx(0.08)

        # -- arm, takeoff (its GUIDED + NAV_TAKEOFF)
        call(act.arm)
        call(lambda: act.set_takeoff_altitude(1.0))
        call(act.takeoff)
        wait(lambda: call(tel.landed_state) in (LandedState.TAKING_OFF, LandedState.IN_AIR),
             10.0, "TAKING_OFF")
        wait(lambda: call(tel.position).relative_altitude_m > 0.95, 30.0, "take-off to 1 m", obs)
        wait(lambda: call(tel.landed_state) == LandedState.IN_AIR, 10.0, "IN_AIR", obs)

        # -- goto_location (DO_REPOSITION, AMSL): 1 m north of home at 1 m
        lat, lon, alt = geodetic_from_ned(LAB, 1.0, 0.0, -1.0)
        call(lambda: act.goto_location(lat, lon, alt, 0.0))
        wait(lambda: _near(call(tel.position), (1.0, 0.0, 1.0), 0.08), 30.0, "goto 1 m north",
             obs)
        assert call(tel.flight_mode) == FlightMode.OFFBOARD  # ArduCopter GUIDED, as MAVSDK names it

        # -- offboard: LOCAL_NED position, then GLOBAL_INT (relative altitude)
        call(lambda: off.set_position_ned(PositionNedYaw(1.0, 1.0, -1.0, 0.0)))
        call(off.start)
        wait(lambda: _near(call(tel.position), (1.0, 1.0, 1.0), 0.08), 30.0,
             "offboard NED (1, 1, -1)", obs)
        glat, glon, _ = geodetic_from_ned(LAB, 0.0, 1.0, 0.0)
        call(lambda: off.set_position_global(PositionGlobalYaw(
            glat, glon, 1.2, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)))
        wait(lambda: _near(call(tel.position), (0.0, 1.0, 1.2), 0.08), 30.0,
             "offboard global (0, 1, 1.2 m rel)", obs)
        call(off.stop)  # DO_SET_MODE 17 (BRAKE): held as LOITER
        wait(lambda: call(tel.flight_mode) == FlightMode.HOLD, 5.0, "HOLD after offboard")

        # -- a 4-waypoint mission: global frame, speed 0.5 m/s (DO_CHANGE_SPEED), a 1 s
        #    loiter (NAV_DELAY), flown with progress
        corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
        items = []
        for i, (cn, ce) in enumerate(corners):
            la, lo, _ = geodetic_from_ned(LAB, cn, ce, 0.0)
            items.append(MissionItem(
                latitude_deg=la, longitude_deg=lo, relative_altitude_m=1.0, speed_m_s=0.5,
                is_fly_through=False, camera_action=MissionItem.CameraAction.NONE,
                loiter_time_s=1.0 if i == 1 else math.nan, acceptance_radius_m=0.1,
                vehicle_action=MissionItem.VehicleAction.NONE))
        call(lambda: mis.upload_mission(MissionPlan(items)), 30.0)
        progress: list[tuple[int, int]] = []
        call(mis.start_mission)
        t0 = time.monotonic()

        def finished() -> bool:
            done = bool(call(mis.is_mission_finished))
            p = call(mis.mission_progress)
            if not progress or progress[-1] != (p.current, p.total):
                progress.append((p.current, p.total))
            return done

        wait(finished, 90.0, "mission finished", obs)
        mission_s = time.monotonic() - t0
        currents = [c for c, _ in progress]
        assert {1, 2, 3, 4} <= set(currents), progress  # every waypoint, then finished (4)
        assert currents == sorted(currents), progress
        assert all(t == 4 for _, t in progress), progress
        assert _near(call(tel.position), (0.0, 1.0, 1.0), 0.1)  # the last corner
        # 3 m of legs at 0.5 m/s, 1 s loiter + 0.5 s holds: not the MPC's own (faster) pace
        assert mission_s > 6.0, mission_s

        # -- land
        call(act.land)
        wait(lambda: call(tel.landed_state) == LandedState.ON_GROUND and not call(tel.armed),
             40.0, "landed and disarmed", obs)

        # -- RTL that lands at home: arm, take off, go 1.5 m away, return
        call(act.arm)
        call(act.takeoff)
        wait(lambda: call(tel.position).relative_altitude_m > 0.95, 30.0, "take-off again", obs)
        lat, lon, alt = geodetic_from_ned(LAB, 0.0, 1.5, -1.0)
        call(lambda: act.goto_location(lat, lon, alt, 0.0))
        wait(lambda: _near(call(tel.position), (0.0, 1.5, 1.0), 0.1), 30.0, "goto 1.5 m east",
             obs)
        hm = call(tel.home)
        home_ned = ned_from_geodetic(LAB, hm.latitude_deg, hm.longitude_deg, LAB.alt_m)
        call(act.return_to_launch)
        assert call(tel.flight_mode) in (FlightMode.RETURN_TO_LAUNCH, FlightMode.OFFBOARD)
        wait(lambda: call(tel.landed_state) == LandedState.ON_GROUND and not call(tel.armed),
             60.0, "RTL landed and disarmed", obs)
        p = call(tel.position)
        pn, pe, _ = ned_from_geodetic(LAB, p.latitude_deg, p.longitude_deg, LAB.alt_m)
        assert math.hypot(pn - home_ned[0], pe - home_ned[1]) < 0.15, (pn, pe, home_ned)
        assert abs(p.relative_altitude_m) < 0.08

        # -- disarm (commanded, after an arm on the ground)
        call(act.arm)
        wait(lambda: call(tel.armed), 5.0, "armed")
        call(act.disarm)
        wait(lambda: not call(tel.armed), 5.0, "disarmed")
    finally:
        if obs is not None:
            obs.link.close()
        st.close()


def _try(fn: Callable[[], Any]) -> Any:
    try:
        return call(fn, 5.0)
    except Exception:  # noqa: BLE001 - not yet (MAVSDK's InfoError until the answer)
        return None


def _near(pos: Any, want_ned_alt: tuple[float, float, float], tol_m: float) -> bool:
    """MAVSDK's global position within ``tol_m`` of (north, east, alt above home) m."""
    n, e, _ = ned_from_geodetic(LAB, pos.latitude_deg, pos.longitude_deg, LAB.alt_m)
    wn, we, wa = want_ned_alt
    return math.dist((n, e, pos.relative_altitude_m), (wn, we, wa)) < tol_m
