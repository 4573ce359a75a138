"""Payload servo, scheduled faults, motor off, battery, mocap latency and determinism."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from qball_common.link import mavlink
from sim_vehicle.hil import frame_messages
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator, cell_ocv_v
from sim_vehicle.types import ActuatorCommand


def quiet(**kw: Any) -> VehicleParams:
    return VehicleParams.load(noise_enabled=False, batt_enabled=False, **kw)


def test_servo_release_at_command_plus_slew_time() -> None:
    p = quiet()
    sim = Simulator(p, seed=3, pos_ned_m=(0.0, 0.0, -0.7), hover_motors=True)
    hold = ActuatorCommand.hover(p.hover_duty, servo=1.0)
    while sim.t_s < 30.0 - 1e-9:
        sim.step(hold)
    assert sim.truth.payload_attached and sim.truth.mass_kg == pytest.approx(1.7)
    sim.pop_events()
    t_cmd = sim.t_s
    release = ActuatorCommand.hover(p.hover_duty, servo=-1.0)
    t_release = None
    while t_release is None and sim.t_s < 31.0:
        sim.step(release)
        if not sim.truth.payload_attached:
            t_release = sim.t_s
    # Slew 0.1 s per 60 deg from +60 deg (holding) to the 0 deg release angle: 0.1 s
    slew_s = (60.0 - 0.0) / 60.0 * 0.1
    assert t_release is not None
    assert abs(t_release - (t_cmd + slew_s)) <= p.frame_dt_s + 1e-9
    assert sim.truth.mass_kg == pytest.approx(1.4, abs=1e-12)
    events = sim.pop_events()
    assert [e.kind for e in events] == ["payload released"]
    assert "t=30.10" in events[0].text
    # Lighter vehicle at the same duty now climbs: (4 T - 1.4 g) / 1.4 upward
    sim.step(release)
    up = -sim.truth.accel_ned_m_s2[2]
    assert up == pytest.approx((1.7 * 9.81 - 1.4 * 9.81) / 1.4, rel=1e-3)


def test_servo_half_command_does_not_release() -> None:
    p = quiet()
    sim = Simulator(p, seed=3)
    for _ in range(100):
        sim.step(ActuatorCommand.hover(0.06, servo=0.5))
    assert sim.truth.payload_attached
    assert sim.truth.servo_deg == pytest.approx(30.0)


def test_fault_scheduled_at_25_s_applies_at_that_step_not_before() -> None:
    p = quiet()
    sim = Simulator(p, seed=4)  # on the floor: 4 x 2.4 N < weight
    cmd = ActuatorCommand.hover(0.08)
    sim.schedule_fault(25.0, 0.9, 15)
    while sim.t_s < 25.0 - 1e-9:
        sim.step(cmd)
        assert sim.fault_effectiveness == (1.0, 1.0, 1.0, 1.0)
    f0 = 120.0 * 0.02
    assert sim.truth.motor_thrust_n[0] == pytest.approx(f0, abs=1e-9)
    sim.step(cmd)  # the step starting at t = 25.00 s
    assert sim.fault_effectiveness == (0.9, 0.9, 0.9, 0.9)
    # First-order lag toward 0.9 K u over one 0.01 s frame
    expect = f0 + (0.9 * f0 - f0) * (1 - math.exp(-15.0 * 0.01))
    assert sim.truth.motor_thrust_n[2] == pytest.approx(expect, rel=1e-5)
    assert [e.kind for e in sim.pop_events()] == ["fault applied"]


def test_single_motor_fault_mask_and_motor_off() -> None:
    sim = Simulator(quiet(), seed=4)
    sim.schedule_fault(0.0, 0.5, 0b0100)  # motor 3
    sim.step(ActuatorCommand.hover(0.07))
    assert sim.motor_effectiveness == (1.0, 1.0, 0.5, 1.0)
    sim.set_motor_off(2)
    assert sim.motor_effectiveness == (1.0, 0.0, 0.5, 1.0)
    sim.set_motor_off(0, off=False)
    assert sim.motor_effectiveness == (1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="motor"):
        sim.set_motor_off(5)
    with pytest.raises(ValueError, match="mask"):
        sim.schedule_fault(1.0, 0.9, 16)
    with pytest.raises(ValueError, match="effectiveness"):
        sim.set_motor_effectiveness(1, 1.5)


def test_battery_sags_under_current_and_scales_thrust() -> None:
    p = VehicleParams.load(noise_enabled=False, batt_enabled=True)
    sim = Simulator(p, seed=5)
    for _ in range(100):
        sim.step(ActuatorCommand.hover(0.08))
    b = sim.sensors().battery
    thrust = sum(sim.truth.motor_thrust_n)
    # Independent: I = idle + a/N * thrust; V = 3 OCV(soc) - I R / 2 packs
    i_a = 0.5 + 1.2 * thrust
    assert b.current_a == pytest.approx(i_a, rel=1e-9)
    assert b.voltage_v == pytest.approx(3 * cell_ocv_v(b.soc) - i_a * 0.03 / 2, rel=1e-9)
    assert b.voltage_v < 12.6
    # Steady thrust = K u * V / V_full
    assert sim.truth.motor_thrust_n[0] == pytest.approx(2.4 * b.voltage_v / 12.6, rel=1e-3)
    # Switched off: full thrust
    sim.set_params(p.replace(batt_enabled=False))
    for _ in range(100):
        sim.step(ActuatorCommand.hover(0.08))
    assert sim.truth.motor_thrust_n[0] == pytest.approx(2.4, rel=1e-5)


def test_mocap_latency_and_dropout() -> None:
    p = VehicleParams.load(noise_enabled=False, batt_enabled=False, mocap_latency_ms=30.0)
    sim = Simulator(p, seed=6, pos_ned_m=(0.0, 0.0, -2.0))
    truth_d = [sim.truth.pos_ned_m[2]]
    for _ in range(20):
        sim.step(ActuatorCommand.hover(0.06))
        truth_d.append(sim.truth.pos_ned_m[2])
    m = sim.sensors().mocap
    assert m is not None
    assert m.capture_t_s == pytest.approx(sim.t_s - 0.03)
    assert m.pos_ned_m[2] == truth_d[-4]
    sim.set_params(p.replace(mocap_drop_prob=0.3))
    n = 2000
    dropped = 0
    for _ in range(n):
        sim.step(ActuatorCommand.hover(0.06))
        dropped += sim.sensors().mocap is None
    # Binomial(2000, 0.3): mean 600, sigma 20.5
    assert abs(dropped - 600) < 5 * 20.5


def test_noise_levels_mm_mocap() -> None:
    sim = Simulator(VehicleParams.load(batt_enabled=False, mocap_latency_ms=0.0), seed=8)
    xs = []
    for _ in range(2000):
        sim.step(ActuatorCommand.hover(0.06))
        m = sim.sensors().mocap
        assert m is not None
        xs.append(m.pos_ned_m[0])
    assert np.std(xs) == pytest.approx(0.001, rel=0.1)  # mm-level OptiTrack noise


def _stream(seed: int) -> bytes:
    sim = Simulator(VehicleParams.load(mocap_drop_prob=0.1), seed=seed,
                    pos_ned_m=(0.0, 0.0, -1.0), hover_motors=True)
    cmd_rng = np.random.default_rng(1234)  # the same actuator sequence for every run
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    out = bytearray()
    for _ in range(300):
        duty = tuple(float(v) for v in 0.0947 + 0.001 * cmd_rng.standard_normal(4))
        sim.step(ActuatorCommand((duty[0], duty[1], duty[2], duty[3])))
        for msg in frame_messages(sim, sim.sensors()):
            out += msg.pack(mav)
    return bytes(out)


def test_same_seed_same_bytes_different_seed_differs() -> None:
    a, b, c = _stream(11), _stream(11), _stream(12)
    assert len(a) > 10_000
    assert a == b
    assert a != c
