"""Stock MAVSDK-Python 4.1 (native binding, default GROUND_STATION configuration: sysid 245,
no mode overrides) against the real stack paced at real time over loopback: it connects, names
the mode, sees gyro/accel/mag/local position/home healthy and the vehicle armable, reads integer
params as integers, arms, takes off (its GUIDED + NAV_TAKEOFF), holds (BRAKE) and lands.

Not covered (no global frame yet, issue 12): ``health_all_ok`` (needs a GPS bit, i.e. global
position), ``goto_location`` (DO_REPOSITION) and ``mission.upload_mission`` (global items).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest
from test_gcs_stack import Stack, observer, pump_until

mavsdk = pytest.importorskip("mavsdk", reason="mavsdk not installed (test extra)")

pytestmark = pytest.mark.slow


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


def test_mavsdk_default_config_connects_reads_health_and_params_arms_takes_off_and_lands() -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    st = Stack(("sdk", "obs"), speed=1.0)
    obs = None
    try:
        st.start()
        obs = observer(st, "obs")  # reads the autopilot's estimate; sends no heartbeat
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        assert cfg.system_id == 245  # not our GCS_SYSID: admitted by its GCS heartbeat
        sdk = Mavsdk(cfg)
        sdk.add_any_connection(f"udpin://127.0.0.1:{st.gcs_ports['sdk']}")
        drone = call(lambda: sdk.first_autopilot(20.0), 25.0)
        assert drone is not None
        tel, act, par = Telemetry(drone), Action(drone), Param(drone)
        # home comes from its REQUEST_MESSAGE(242), re-sent every 2 s until answered
        pump_until(obs, lambda: (hh := call(lambda: tel.health())).is_armable
                   and hh.is_home_position_ok, 20.0, "armable and home known")
        h = call(lambda: tel.health())
        assert (h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                h.is_magnetometer_calibration_ok, h.is_local_position_ok,
                h.is_home_position_ok) == (True, True, True, True, True)
        assert call(lambda: tel.flight_mode()) == FlightMode.STABILIZED  # ArduCopter 0
        assert call(lambda: par.get_param_int("GCS_SYSID")) == 255  # INT32, not float bits
        assert call(lambda: par.get_param_int("FENCE_ENABLE")) == 1
        assert call(lambda: par.get_param_float("FENCE_XY_M")) == 5.0
        call(lambda: act.arm())
        call(lambda: act.set_takeoff_altitude(1.0))
        call(lambda: act.takeoff())
        pump_until(obs, lambda: (p := obs.position_ned()) is not None and p[2] > 0.9, 30.0,
                   "MAVSDK take-off to 1 m")
        call(lambda: act.hold())  # DO_SET_MODE 17 (BRAKE): held as LOITER
        assert call(lambda: tel.flight_mode()) == FlightMode.HOLD
        call(lambda: act.land())
        pump_until(obs, lambda: (p := obs.position_ned()) is not None and p[2] < 0.05, 30.0,
                   "landed")
        pump_until(obs, lambda: not call(lambda: tel.armed()), 10.0, "disarmed after landing")
    finally:
        if obs is not None:
            obs.link.close()
        st.close()
