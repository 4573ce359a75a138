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


# --------------------------------------------------------------------------- fast path vs numpy
MIX = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, -1.0, 0.0, 1.0], [-1.0, 0.0, 1.0, 0.0],
                [1.0, -1.0, 1.0, -1.0]])  # Eq. (3.8), written here


def _ref_allocate(thrust, tau, eff, arm=L, c=C, k=K, db=0.06, dmax=0.1):
    """Straightforward numpy version of the documented policy: roll/pitch, then collective,
    then yaw (all pairs, inverse of Eq. 3.8 by np.linalg.inv)."""
    minv = np.linalg.inv(MIX)
    u = np.array([thrust, -tau[1] / arm, tau[0] / arm, -tau[2] / c])
    d_rp = minv @ np.array([0.0, u[1], u[2], 0.0])
    d_yaw = minv @ np.array([0.0, 0.0, 0.0, u[3]])
    hi = eff * k * (dmax - db)
    gap = d_rp[None, :] - d_rp[:, None]  # gap[i, j] = d_j - d_i, needs s gap <= hi_j
    pos = gap > 1e-15
    ratio = np.where(pos, np.broadcast_to(hi[None, :], gap.shape) / np.where(pos, gap, 1.0), 1.0)
    rp_scale = float(np.clip(ratio.min(), 0.0, 1.0))
    rp = rp_scale * d_rp
    t_lo, t_hi = np.max(-rp), np.min(hi - rp)
    t_req = thrust / 4.0
    t = float(np.clip(t_req, t_lo, t_hi)) if t_lo <= t_hi else float(t_lo)
    base = t + rp
    lim = np.where(d_yaw > 0, hi - base, -base)
    big = np.abs(d_yaw) > 1e-15
    ys = np.where(big, lim / np.where(big, d_yaw, 1.0), 1.0)
    yaw_scale = float(np.clip(ys.min(), 0.0, 1.0)) if big.any() else 1.0
    f = np.clip(base + yaw_scale * d_yaw, 0.0, hi)
    safe = np.where(eff > 0, eff, 1.0)
    duty = np.clip(np.where(eff > 0, db + f / (safe * k), db), db, dmax)
    u_f = MIX @ f
    torque = np.array([arm * u_f[2], -arm * u_f[1], -c * u_f[3]])
    sat = rp_scale < 1 - 1e-12 or yaw_scale < 1 - 1e-12 or abs(t - t_req) > 1e-12
    return f, duty, torque, rp_scale, yaw_scale, sat


def test_fast_allocate_matches_numpy_reference_on_random_inputs() -> None:
    rng = np.random.default_rng(7)
    n_rp = n_thrust = n_yaw = 0
    for k in range(3000):
        thrust = rng.uniform(-5.0, 25.0)
        tau = rng.normal(0.0, [0.3, 0.3, 0.5]) * rng.choice([0.01, 0.1, 1.0, 5.0])
        eff = np.ones(4) if k % 3 == 0 else rng.uniform(0.0, 1.0, 4)
        if k % 7 == 0:
            eff[rng.integers(4)] = 0.0  # a dead motor
        a = allocate(thrust, tau, effectiveness=eff)
        f, duty, torque, rp_s, yaw_s, sat = _ref_allocate(thrust, tau, eff)
        np.testing.assert_allclose(a.thrust_n, f, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.duty, duty, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.torque_frd_n_m, torque, rtol=0, atol=1e-12)
        assert abs(a.rp_scale - rp_s) < 1e-12 and abs(a.yaw_scale - yaw_s) < 1e-12
        assert a.thrust_total_n == pytest.approx(f.sum(), abs=1e-12)
        assert a.saturated == sat
        n_rp += rp_s < 1.0
        n_yaw += yaw_s < 1.0
        n_thrust += abs(a.thrust_total_n - thrust) > 1e-9
    # every stage of the saturation policy was exercised, many times
    assert min(n_rp, n_yaw, n_thrust) > 300


def test_allocate_accepts_sequences_and_numpy_scalars_alike() -> None:
    ref = allocate(13.0, np.array([0.05, -0.02, 0.01]))
    for tau in ([0.05, -0.02, 0.01], (0.05, -0.02, 0.01), np.array([[0.05], [-0.02], [0.01]])):
        a = allocate(np.float64(13.0), tau, effectiveness=[1, 1, 1, 1])
        np.testing.assert_array_equal(a.duty, ref.duty)
        np.testing.assert_array_equal(a.torque_frd_n_m, ref.torque_frd_n_m)


def test_allocate_bad_inputs_more() -> None:
    with pytest.raises(ValueError, match="thrust_n"):
        allocate(float("nan"), np.zeros(3))
    with pytest.raises(ValueError, match="thrust_n"):
        allocate("12", np.zeros(3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="torque_frd_n_m"):
        allocate(12.0, [0.0, float("inf"), 0.0])
    with pytest.raises(ValueError, match="torque_frd_n_m"):
        allocate(12.0, "abc")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="effectiveness"):
        allocate(12.0, np.zeros(3), effectiveness=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="effectiveness"):
        allocate(12.0, np.zeros(3), effectiveness=[1.0, np.nan, 1.0, 1.0])
    with pytest.raises(ValueError, match="k_motor_n"):
        allocate(12.0, np.zeros(3), k_motor_n=0.0)
    with pytest.raises(ValueError, match="duty_max"):
        allocate(12.0, np.zeros(3), deadband=0.1, duty_max=0.06)
