"""BATTERY_STATUS to the ground (DESIGN "Telemetry"): the autopilot reports the emulator's pack
(cells in mV, current in cA, consumed mAh, remaining %) at 2 Hz of vehicle time, with SYS_STATUS
saying the same; unknown fields carry MAVLink's "unknown" values; a total-only voltage goes in
cell 0, spilling past UINT16_MAX - 1 into the next cells."""

from __future__ import annotations

from typing import Any

import numpy as np
from loop import Loop

from onboard.core import Autopilot, Battery, Now, TickInputs
from onboard.params import ParamStore
from qball_common.link import mavlink
from sim_vehicle.types import BatterySample

UNUSED = 65535


def _fly_collecting(L: Loop, seconds: float,
                    kind: str = "BATTERY_STATUS") -> list[tuple[float, BatterySample, Any]]:
    """Tick by tick: (vehicle s, the frame's BatterySample, message ``kind`` sent that tick)."""
    got = []
    for _ in range(int(round(seconds * 100))):
        n0 = len(L.out_msgs)
        L.run(0.01)
        for m in L.out_msgs[n0:]:
            if m.get_type() == kind:
                got.append((L.frame.t_s, L.frame.battery, m))
    return got


def _check_against_emulator(rows: list[tuple[float, BatterySample, Any]]) -> None:
    for _, b, m in rows:
        cells = [v for v in m.voltages if v != UNUSED]
        assert len(cells) == b.cells == 3 and list(m.voltages[3:]) == [UNUSED] * 7
        assert abs(sum(cells) / 1000.0 - b.voltage_v) < 0.002  # 3 cells rounded to 1 mV
        assert abs(m.current_battery / 100.0 - b.current_a) <= 0.005 + 1e-9
        assert m.current_consumed == round(b.consumed_mah)
        assert m.battery_remaining == round(b.soc * 100)
        assert m.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
        assert m.energy_consumed == -1 and m.temperature == 32767


def test_battery_status_carries_the_emulators_pack_at_2_hz() -> None:
    L = Loop()
    ground = _fly_collecting(L, 3.0)
    L.arm_and_takeoff(0.8)
    flight = _fly_collecting(L, 8.0)
    assert len(ground) == 6 and len(flight) in (16, 17)  # 2 Hz of vehicle time
    dt = np.diff([t for t, _, _ in ground + flight])
    assert np.all(np.abs(dt[dt < 1.0] - 0.5) < 0.011)
    _check_against_emulator(ground + flight)
    v_rest = sum(ground[-1][2].voltages[:3]) / 1000.0
    v_hover = sum(flight[-1][2].voltages[:3]) / 1000.0
    assert 12.0 < v_rest < 12.7  # a full 3S pack at rest
    assert ground[-1][2].current_battery < 100  # idle, < 1 A
    assert flight[-1][2].current_battery > 1000  # hovering: > 10 A, and the pack sags
    assert v_hover < v_rest - 0.1
    # SYS_STATUS (once a second of wall time, here vehicle time) says the same of its tick
    sys_rows = _fly_collecting(L, 2.0, "SYS_STATUS")
    assert len(sys_rows) == 2
    for _, b, m in sys_rows:
        cells_mv = 3 * round(b.voltage_v / 3 * 1000)  # as the emulator reports the cells
        assert abs(m.voltage_battery - cells_mv) <= 1  # the sum in V, truncated to mV
        assert abs(m.current_battery / 100.0 - b.current_a) <= 0.005 + 1e-9
        assert m.battery_remaining == round(b.soc * 100)
        assert m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY


def test_low_battery_failsafe_reports_critical() -> None:
    L = Loop()
    L.arm_and_takeoff(0.8)
    _fly_collecting(L, 6.0)
    L.ap.params.set("FS_BATT_V", 20.0)
    rows = _fly_collecting(L, 1.0)
    assert rows and rows[-1][2].charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    L.run(1.0)  # the next SYS_STATUS: battery present, not healthy
    s = [m for m in L.out_msgs if m.get_type() == "SYS_STATUS"][-1]
    assert s.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert not s.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY


def _first_battery_status(battery: Battery | None, battery_v: float | None = None) -> Any:
    ap = Autopilot(ParamStore(), rate_hz=100.0)
    out = ap.tick(Now(0.0, 0.0), TickInputs(gyro_rad_s=np.zeros(3), battery=battery,
                                            battery_v=battery_v))
    (m,) = [m for m in out.to_ground if m.get_type() == "BATTERY_STATUS"]
    return m


def test_unknown_fields_and_the_total_only_convention() -> None:
    m = _first_battery_status(None)  # nothing from the battery monitor yet
    assert list(m.voltages) == [UNUSED] * 10
    assert (m.current_battery, m.current_consumed, m.battery_remaining) == (-1, -1, -1)
    assert m.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    m = _first_battery_status(None, battery_v=12.345)  # a bare voltage: total in cell 0
    assert list(m.voltages) == [12345] + [UNUSED] * 9
    assert (m.current_battery, m.battery_remaining) == (-1, -1)
    m = _first_battery_status(Battery(70.0, current_a=2.5, remaining_pct=80))
    assert list(m.voltages) == [65534, 70000 - 65534] + [UNUSED] * 8  # > UINT16_MAX - 1
    assert (m.current_battery, m.battery_remaining) == (250, 80)
