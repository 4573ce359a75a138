"""BATTERY_STATUS reaches the ground from the autopilot (1/1) over UDP (real sim-vehicle and
onboard processes, lockstep, free ports): the emulator's pack voltage, current, consumed charge
and remaining %, at 2 Hz of vehicle time, on the ground and in a hover.

The emulator's BATTERY_STATUS is consumed by onboard (never forwarded), so the numbers are
checked against the emulator's battery model (sim_vehicle: V = cells * OCV(soc) - I R / packs,
its configured parameters), evaluated at the current and consumed charge that the report says.
"""

from __future__ import annotations

from typing import Any

from test_onboard_harness import Stack

from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import cell_ocv_v

UNUSED = 65535
P = VehicleParams.load()


def _model_v(current_a: float, consumed_mah: float) -> float:
    soc = 1.0 - consumed_mah / (P.batt_capacity_mah * P.batt_packs)
    return P.batt_cells * cell_ocv_v(soc) - current_a * P.batt_r_pack_ohm / P.batt_packs


def _pack_v(m: Any) -> float:
    return sum(v for v in m.voltages if v != UNUSED) / 1000.0


def test_battery_status_reaches_the_ground_with_the_emulators_pack(stack: Stack) -> None:
    rows: list[tuple[float, Any]] = []  # (vehicle s, BATTERY_STATUS of 1/1)
    sys_status: list[tuple[float, Any]] = []
    assert stack.client is not None

    def _listen(msg: Any, _rx_ns: int) -> None:
        if msg.get_type() == "BATTERY_STATUS":
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1)  # never 1/25's
            rows.append((stack.vt_s, msg))
        elif msg.get_type() == "SYS_STATUS" and msg.get_srcComponent() == 1:
            sys_status.append((stack.vt_s, msg))

    stack.client.add_listener(_listen)
    t0 = stack.vt_s
    stack.spin_vt(3.0)
    # 2 Hz over 3 s of vehicle time. Counted by the vehicle time they came with: a ground that
    # has fallen behind the flight dispatches a whole batch (up to 256 datagrams, ~15 s of
    # vehicle time on a loaded machine) before spin_vt sees its end; 29 were counted so once.
    ground = [r for r in rows if t0 < r[0] <= t0 + 3.0]
    assert 5 <= len(ground) <= 7, [round(t, 2) for t, _ in rows]
    for _, m in ground:
        assert list(m.voltages[P.batt_cells:]) == [UNUSED] * (10 - P.batt_cells)
        assert abs(m.current_battery / 100.0 - P.batt_idle_a) < 0.006  # disarmed: avionics
        assert m.battery_remaining == 100
        assert m.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
        assert abs(_pack_v(m) - _model_v(m.current_battery / 100.0, m.current_consumed)) < 0.003
    assert abs(_pack_v(ground[-1][1]) - _model_v(P.batt_idle_a, 0.0)) < 0.003  # ~12.59 V
    stack.takeoff(0.8, settle_s=4.0)
    hover = [m for t, m in rows if t >= stack.vt_s - 2.0]
    assert len(hover) >= 3
    hover_a = P.batt_idle_a + P.batt_a_per_n * P.mass_kg * P.g_m_s2  # thrust = weight
    for m in hover:
        assert abs(m.current_battery / 100.0 - hover_a) < 0.08 * hover_a  # ~17 A (idle 0.5)
        assert abs(_pack_v(m) - _model_v(m.current_battery / 100.0, m.current_consumed)) < 0.003
    assert _pack_v(hover[-1]) < _pack_v(ground[-1][1]) - 0.2  # the pack sags under load
    # SYS_STATUS of 1/1 (once a second of wall time) carries the same pack: its voltage and
    # current are one sample of the model (with the consumed charge of the nearest report)
    t_hover = stack.vt_s
    assert stack.spin_until(lambda: bool(sys_status) and sys_status[-1][0] > t_hover,
                            wall_timeout_s=5.0)
    t_s, s = sys_status[-1]
    _, near = min(rows, key=lambda r: abs(r[0] - t_s))
    assert abs(s.current_battery / 100.0 - hover_a) < 0.08 * hover_a
    v_model = _model_v(s.current_battery / 100.0, near.current_consumed)
    assert abs(s.voltage_battery / 1000.0 - v_model) < 0.005
    assert abs(s.battery_remaining - near.battery_remaining) <= 1
    assert s.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
