"""Mixer (Eq. 3.8), motor map (Eq. 3.7) and graceful allocation."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.mixer import (
    allocate,
    duty_from_thrust,
    hover_duty,
    mix,
    thrust_from_duty,
    torques_from_thrusts,
    unmix,
)

L, C, K = 0.2, 1.0, 120.0


def test_unmix_inverts_mix_to_1e12() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        f = rng.uniform(0.0, 5.0, 4)
        assert np.max(np.abs(unmix(mix(f)) - f)) < 1e-12
        u = rng.uniform(-5.0, 15.0, 4)
        assert np.max(np.abs(mix(unmix(u)) - u)) < 1e-12


def test_mix_is_eq_3_8_row_by_row() -> None:
    f = np.array([1.0, 2.0, 4.0, 8.0])  # F1..F4
    u1, u2, u3, u4 = mix(f)
    assert u1 == 15.0  # F1+F2+F3+F4
    assert u2 == 6.0  # F4-F2
    assert u3 == 3.0  # F3-F1
    assert u4 == 1.0 - 2.0 + 4.0 - 8.0  # F1-F2+F3-F4


@pytest.mark.parametrize(
    ("motor", "roll_sign", "pitch_sign", "yaw_sign"),
    [
        (0, -1, 0, -1),  # motor 1 right: more thrust rolls left (negative roll), yaw -
        (1, 0, +1, +1),  # motor 2 front: nose up (positive NED pitch), yaw +
        (2, +1, 0, -1),  # motor 3 left: roll right
        (3, 0, -1, +1),  # motor 4 rear: nose down
    ],
)
def test_torque_signs_pinned(motor: int, roll_sign: int, pitch_sign: int, yaw_sign: int) -> None:
    f = np.zeros(4)
    f[motor] = 1.0
    roll, pitch, yaw = torques_from_thrusts(f, L, C)
    assert roll == pytest.approx(roll_sign * L)
    assert pitch == pytest.approx(pitch_sign * L)
    assert yaw == pytest.approx(yaw_sign * C)


def test_duty_thrust_round_trip_on_working_range() -> None:
    d = np.linspace(0.06, 0.1, 101)
    assert np.max(np.abs(duty_from_thrust(thrust_from_duty(d)) - d)) < 1e-15
    assert float(thrust_from_duty(0.1)) == pytest.approx(K * 0.04)
    assert float(thrust_from_duty(0.03)) == 0.0  # dead band
    assert float(thrust_from_duty(0.5)) == pytest.approx(K * 0.04)  # HiQ full scale
    assert float(duty_from_thrust(-3.0)) == 0.06
    assert float(duty_from_thrust(100.0)) == 0.1


def test_hover_duty_thesis_value() -> None:
    # DESIGN.md: hover needs duty ~0.0886; 0.06 + 1.4*9.81/480
    assert hover_duty(1.4, 120.0) == pytest.approx(0.0886125, abs=1e-7)
    with pytest.raises(ValueError, match="mass_kg"):
        hover_duty(0.0)


def test_bad_input_raises_clear_errors() -> None:
    with pytest.raises(ValueError, match="thrust_n"):
        mix(np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="finite"):
        unmix(np.array([1.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="duty"):
        thrust_from_duty(np.array([np.inf]))
    with pytest.raises(ValueError, match="effectiveness"):
        allocate(10.0, np.zeros(3), effectiveness=np.array([1.0, 1.0, 1.2, 1.0]))
    with pytest.raises(ValueError, match="torque_frd_n_m"):
        allocate(10.0, np.zeros(2))


def test_allocate_unsaturated_is_exact() -> None:
    tau = np.array([0.05, -0.03, 0.01])
    a = allocate(1.4 * 9.81, tau)
    assert not a.saturated
    assert a.thrust_total_n == pytest.approx(1.4 * 9.81, abs=1e-12)
    np.testing.assert_allclose(a.torque_frd_n_m, tau, atol=1e-12)
    np.testing.assert_allclose(a.duty, duty_from_thrust(a.thrust_n), atol=1e-15)


def test_allocate_keeps_attitude_before_thrust() -> None:
    # Near full thrust a roll torque only fits if thrust gives way: roll kept, thrust reduced.
    tau = np.array([0.3, 0.0, 0.0])  # needs F3 - F1 = 1.5 N
    a = allocate(18.5, tau)
    assert a.saturated
    assert a.rp_scale == 1.0
    assert a.torque_frd_n_m[0] == pytest.approx(0.3, abs=1e-12)
    assert a.thrust_total_n < 18.5
    assert np.all(a.duty <= 0.1 + 1e-15) and np.all(a.duty >= 0.06 - 1e-15)


def test_allocate_scales_roll_pitch_keeping_direction() -> None:
    tau = np.array([3.0, 1.5, 0.0])  # far beyond 4.8 N per motor
    a = allocate(12.0, tau)
    assert a.saturated and 0.0 < a.rp_scale < 1.0
    ratio = a.torque_frd_n_m[1] / a.torque_frd_n_m[0]
    assert ratio == pytest.approx(0.5, rel=1e-12)
    # F3 - F1 = 2 * 4.8 at most: the roll torque is that, l * 4.8
    assert a.torque_frd_n_m[0] == pytest.approx(L * 4.8, rel=1e-12)


def test_allocate_yaw_is_cut_first() -> None:
    a = allocate(18.0, np.array([0.0, 0.0, 5.0]))
    assert a.saturated
    assert a.yaw_scale < 1.0
    assert a.thrust_total_n == pytest.approx(18.0, abs=1e-12)  # thrust kept over yaw


def test_allocate_effectiveness_raises_duty() -> None:
    eff = np.array([1.0, 0.9, 1.0, 1.0])
    a = allocate(1.4 * 9.81, np.zeros(3), effectiveness=eff)
    # motor 2 must give the same actual thrust: duty = 0.06 + F/(0.9 K)
    f = 1.4 * 9.81 / 4
    assert a.duty[1] == pytest.approx(0.06 + f / (0.9 * K), abs=1e-15)
    assert a.duty[0] == pytest.approx(0.06 + f / K, abs=1e-15)
