"""Vehicle physics against Table 3.1 and Eq. (3.1)-(3.8): golden numbers computed here."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from sim_vehicle.dynamics import BodyConstants, derivative
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

G = 9.81
K_MOTOR = 120.0
W_MOTOR = 15.0


def quiet(**kw: Any) -> VehicleParams:
    """Noise and battery off, as the issue's tests ask."""
    return VehicleParams.load(noise_enabled=False, batt_enabled=False, **kw)


def test_hover_duty_matches_table_3_1() -> None:
    p = quiet()
    # 0.06 + m g / (4 K_motor), Table 3.1; DESIGN: "Hover needs duty ~0.0886".
    assert p.hover_duty_for(1.4) == pytest.approx(0.06 + 1.4 * G / (4 * K_MOTOR), abs=1e-12)
    assert round(p.hover_duty_for(1.4), 4) == 0.0886
    assert p.hover_duty == pytest.approx(0.06 + 1.7 * G / 480.0, abs=1e-12)


@pytest.mark.parametrize("payload_kg", [0.0, 0.3])
def test_hover_duty_holds_altitude(payload_kg: float) -> None:
    p = quiet(payload_kg=payload_kg)
    duty = 0.06 + (1.4 + payload_kg) * G / (4 * K_MOTOR)
    sim = Simulator(p, seed=1, pos_ned_m=(0.0, 0.0, -5.0))  # motors start at zero thrust
    cmd = ActuatorCommand.hover(duty)
    for _ in range(100):  # 1 s: the 15 rad/s lag has settled to exp(-15) of its step
        sim.step(cmd)
    worst = 0.0
    for _ in range(300):
        sim.step(cmd)
        worst = max(worst, abs(sim.truth.accel_ned_m_s2[2]))
    assert worst < 0.01
    assert not sim.truth.on_ground


def test_motor_stop_free_fall_is_g_until_floor() -> None:
    sim = Simulator(quiet(), seed=1, pos_ned_m=(0.0, 0.0, -2.0))
    cmd = ActuatorCommand.hover(0.06)
    dt = sim.params.frame_dt_s
    accels = []
    while not sim.truth.on_ground:
        v0 = sim.truth.vel_ned_m_s[2]
        sim.step(cmd)
        if not sim.truth.on_ground:
            accels.append((sim.truth.vel_ned_m_s[2] - v0) / dt)
            # Free fall: the accelerometer reads no specific force.
            assert abs(sim.sensors().imu.accel_frd_m_s2[2]) < 1e-9
    assert len(accels) > 50  # 2 m takes ~0.64 s
    assert max(abs(a - G) for a in accels) < 1e-3
    # Resting on the floor, the accelerometer reads -g (up is -z body).
    sim.step(cmd)
    assert sim.sensors().imu.accel_frd_m_s2[2] == pytest.approx(-G, abs=1e-12)


def test_duty_step_reaches_63_percent_at_one_over_w() -> None:
    sim = Simulator(quiet(), seed=1)  # on the floor: 4 x 2.4 N < weight, stays there
    cmd = ActuatorCommand.hover(0.08)
    target = K_MOTOR * (0.08 - 0.06)
    dt = sim.params.frame_dt_s
    t_cross = None
    for k in range(1, 30):
        sim.step(cmd)
        f = sim.truth.motor_thrust_n[0]
        # Eq. (3.7): first-order lag, exact value 1 - exp(-w t) (RK4 error at w h = 0.15)
        assert f == pytest.approx(target * (1 - math.exp(-W_MOTOR * k * dt)), rel=1e-4)
        if t_cross is None and f >= 0.632 * target:
            t_cross = k * dt
    assert t_cross is not None
    assert abs(t_cross - 1.0 / W_MOTOR) <= dt


def _consts(p: VehicleParams) -> BodyConstants:
    return BodyConstants(p.mass_kg, p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2, p.arm_m,
                         p.yaw_coeff_c, p.g_m_s2, (0.0,) * 6, p.w_motor_rad_s)


@pytest.mark.parametrize(
    "thrusts",
    [(3.0, 3.5, 3.5, 3.5), (3.5, 3.5, 3.0, 3.5), (3.5, 4.0, 3.5, 3.5), (3.5, 3.5, 3.5, 4.0),
     (3.3, 3.6, 3.3, 3.6), (3.6, 3.3, 3.6, 3.3)],
)
def test_differential_thrust_signs_eq_3_4_to_3_8(thrusts: tuple[float, ...]) -> None:
    p = quiet(payload_kg=0.0)
    f1, f2, f3, f4 = thrusts
    s = [0.0, 0.0, -1.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, f1, f2, f3, f4]
    d = derivative(s, (f1, f2, f3, f4), _consts(p))
    p_dot, q_dot, r_dot = d[10:13]
    # Eq. (3.8) mixer, written out here
    mix = np.array([[1, 1, 1, 1], [0, -1, 0, 1], [-1, 0, 1, 0], [1, -1, 1, -1]], dtype=float)
    u1, u2, u3, u4 = mix @ np.array(thrusts)
    # Table 3.1: l 0.2, c 1, I_x 0.03, I_y 0.04, I_z 0.03
    phi_dd = u3 * 0.2 / 0.03  # Eq. (3.4) over I_x (the thesis's I_z is a typo)
    theta_dd = u2 * 0.2 / 0.04  # Eq. (3.5)
    psi_dd = u4 * 1.0 / 0.03  # Eq. (3.6)
    # thesis phi = NED roll, theta = -NED pitch, psi = -NED yaw
    assert p_dot == pytest.approx(phi_dd, abs=1e-12)
    assert q_dot == pytest.approx(-theta_dd, abs=1e-12)
    assert r_dot == pytest.approx(-psi_dd, abs=1e-12)
    # Contract signs: roll = l (F3 - F1), pitch = l (F2 - F4), yaw = c (F2 + F4 - F1 - F3)
    assert np.sign(p_dot) == np.sign(f3 - f1)
    assert np.sign(q_dot) == np.sign(f2 - f4)
    assert np.sign(r_dot) == np.sign(f2 + f4 - f1 - f3)
    # Eq. (3.3) at level attitude: z up accel = u1/m - g, i.e. NED down accel = g - u1/m
    assert d[5] == pytest.approx(G - u1 / 1.4, abs=1e-12)


def test_roll_right_moves_east() -> None:
    """Thesis: phi > 0 tips thrust toward east (NED roll right)."""
    p = quiet(payload_kg=0.0)
    sim = Simulator(p, seed=1, pos_ned_m=(0.0, 0.0, -3.0), hover_motors=True)
    h = p.hover_duty
    sim.step(ActuatorCommand((h - 0.001, h, h + 0.001, h)))  # motor 3 (left) stronger
    for _ in range(30):
        sim.step(ActuatorCommand.hover(h))
    roll, pitch, _ = sim.truth.euler_rad
    assert roll > 1e-3
    assert abs(pitch) < 1e-9
    assert sim.truth.vel_ned_m_s[1] > 1e-3


def test_payload_inertia_adds_m_d_squared() -> None:
    p = quiet(payload_kg=0.3, payload_arm_m=0.1)
    sim = Simulator(p, seed=1, pos_ned_m=(0.0, 0.0, -1.0), hover_motors=True)
    # Roll torque 0.2 * 0.1 N m over I_x + 0.3 * 0.1^2 = 0.033
    s = [0.0, 0.0, -1.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 4.0, 4.1, 4.1, 4.1]
    d = derivative(s, (4.0, 4.1, 4.1, 4.1), sim._constants)
    assert d[10] == pytest.approx(0.2 * 0.1 / 0.033, rel=1e-12)


def test_lifts_off_only_when_thrust_exceeds_weight() -> None:
    p = quiet(payload_kg=0.0)
    sim = Simulator(p, seed=1)
    for _ in range(200):
        sim.step(ActuatorCommand.hover(p.hover_duty_for(1.4) - 1e-4))
    assert sim.truth.on_ground and sim.truth.pos_ned_m[2] == 0.0
    for _ in range(50):
        sim.step(ActuatorCommand.hover(0.1))
    assert not sim.truth.on_ground
    assert sim.truth.alt_m > 0.05


def test_floor_contact_event_after_flight() -> None:
    p = quiet(payload_kg=0.0)
    sim = Simulator(p, seed=1, pos_ned_m=(0.0, 0.0, -0.5))
    while not sim.truth.on_ground:
        sim.step(ActuatorCommand.hover(0.06))
    kinds = [e.kind for e in sim.pop_events()]
    assert kinds == ["floor contact"]
    # Free fall from 0.5 m: t = sqrt(2 h / g) = 0.319 s, contact at the next frame edge
    assert sim.t_s == pytest.approx(math.ceil(math.sqrt(2 * 0.5 / G) / 0.01) * 0.01, abs=1e-9)


def test_disarmed_produces_no_thrust() -> None:
    sim = Simulator(quiet(), seed=1)
    for _ in range(20):
        sim.step(ActuatorCommand((0.1,) * 4, 1.0, armed=False))
    assert sim.truth.motor_thrust_n == (0.0, 0.0, 0.0, 0.0)


def test_bad_command_values_raise_naming_field() -> None:
    with pytest.raises(ValueError, match="duty: motor 2"):
        ActuatorCommand((0.07, math.nan, 0.07, 0.07))
    with pytest.raises(ValueError, match="servo"):
        ActuatorCommand((0.07,) * 4, math.inf)
    with pytest.raises(ValueError, match="duty: expected 4"):
        ActuatorCommand((0.07,) * 3)  # type: ignore[arg-type]
