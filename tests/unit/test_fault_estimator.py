"""Motor fault detection, isolation and estimation from synthetic IMU data of a rigid body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.control.fault_estimator import MotorFaultEstimator, thrust_torque_matrix
from onboard.control.mixer import torques_from_thrusts

I3 = (0.03, 0.04, 0.03)
ARM, C, DT, MASS = 0.2, 1.0, 0.01, 1.4
HOVER_N = MASS * 9.81 / 4


def _estimator(**kw: float) -> MotorFaultEstimator:
    return MotorFaultEstimator(I3, ARM, C, DT, **kw)


def _fly(est: MotorFaultEstimator, seconds: float, eff, seed: int = 0, t0: float = 0.0,
         react_ticks: int = 5):
    """A hover whose attitude loop makes up for a lost motor ``react_ticks`` after it happens.

    ``eff(t)`` is the true effectiveness of the four motors. The modelled thrusts are what the
    loop commands: the hover share, divided by the effectiveness once the loop has reacted, so
    the true thrusts balance again. The body integrates I w_dot = tau - w x I w (small rates);
    the gyro has the emulator's noise (0.002 rad/s per sample), the accelerometer 0.02 m/s^2.
    """
    rng = np.random.default_rng(seed)
    inertia = np.array(I3)
    w = np.zeros(3)
    changes = []
    last_e = np.asarray(eff(t0), dtype=float)
    since = react_ticks
    for k in range(int(round(seconds / DT))):
        t = t0 + (k + 1) * DT
        e = np.asarray(eff(t), dtype=float)
        if not np.array_equal(e, last_e):
            since, last_e = 0, e
        model = np.full(4, HOVER_N) / (e if since >= react_ticks else 1.0)
        since += 1
        true = e * model
        tau = torques_from_thrusts(true, ARM, C)
        w = w + DT * (tau - np.cross(w, inertia * w)) / inertia
        gyro = w + 0.002 * rng.standard_normal(3)
        f_z = -true.sum() / MASS + 0.02 * rng.standard_normal()
        ch = est.update(t, gyro, f_z, MASS, model.tolist(), active=True)
        if ch is not None:
            changes.append(ch)
    return changes


def _step(motor_eff: dict[int, float], at_s: float = 5.0):
    def eff(t: float) -> list[float]:
        e = [1.0, 1.0, 1.0, 1.0]
        if t >= at_s:
            for m, v in motor_eff.items():
                e[m - 1] = v
        return e
    return eff


def test_w_is_the_mixers_thrust_and_torque_map() -> None:
    rng = np.random.default_rng(3)
    W = thrust_torque_matrix(ARM, C)
    for _ in range(20):
        f = rng.uniform(0.0, 5.0, 4)
        assert W[0] @ f == pytest.approx(f.sum())
        np.testing.assert_allclose(W[1:] @ f, torques_from_thrusts(f, ARM, C), atol=1e-12)
        # the estimator's written-out inverse is W^-1
        y = W @ f
        got = _estimator().thrusts_measured(float(y[0]), y[1:].tolist())
        assert got == pytest.approx(f.tolist(), abs=1e-12)


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_a_ten_percent_loss_of_one_motor_is_found_isolated_and_measured(motor: int) -> None:
    (ch,) = _fly(_estimator(), 10.0, _step({motor: 0.9}))
    assert ch.kind == "single" and ch.motor == motor
    assert 5.0 <= ch.t_s <= 5.5  # found within 0.5 s
    assert ch.onset_s == pytest.approx(5.0, abs=0.03)
    assert ch.effectiveness == pytest.approx(0.9, abs=0.03)


def test_a_collective_loss_is_told_from_a_single_one() -> None:
    (ch,) = _fly(_estimator(), 10.0, _step({1: 0.9, 2: 0.9, 3: 0.9, 4: 0.9}))
    assert ch.kind == "collective" and ch.motor == 0
    assert ch.effectiveness == pytest.approx(0.9, abs=0.03)
    assert 5.0 <= ch.t_s <= 5.5


def test_no_false_alarm_in_a_noisy_hover_nor_with_a_constant_model_error() -> None:
    for seed in range(3):
        assert _fly(_estimator(), 30.0, lambda t: [1.0] * 4, seed=seed) == []
        assert _fly(_estimator(), 30.0, lambda t: [0.95, 1.0, 0.97, 1.0], seed=seed) == []


def test_the_threshold_can_fail_both_ways() -> None:
    assert _fly(_estimator(), 10.0, _step({2: 0.97})) == []
    (ch,) = _fly(_estimator(), 10.0, _step({2: 0.93}))
    assert ch.motor == 2 and ch.effectiveness == pytest.approx(0.93, abs=0.03)


def test_inactive_forgets_and_warms_up_again() -> None:
    est = _estimator(warmup_s=1.0)
    assert _fly(est, 3.0, lambda t: [1.0] * 4) == []
    assert est.effectiveness is not None
    assert est.update(3.01, [0.0, 0.0, 0.0], -9.81, MASS, [HOVER_N] * 4, active=False) is None
    assert est.effectiveness is None and est.e_base is None
    # a loss 0.5 s after re-activation falls inside the warm-up: learnt, not reported
    assert _fly(est, 3.0, _step({1: 0.9}, at_s=3.5), t0=3.01) == []


@pytest.mark.parametrize(
    "kw",
    [{"inertia_kg_m2": (0.03, 0.0, 0.03)}, {"inertia_kg_m2": (0.03, 0.04)}, {"arm_m": 0.0},
     {"c": math.nan}, {"dt_s": -0.01}, {"threshold": 0.0}, {"hold_s": -1.0}],
)
def test_bad_arguments_are_refused(kw: dict) -> None:
    args = {"inertia_kg_m2": I3, "arm_m": ARM, "c": C, "dt_s": DT, **kw}
    with pytest.raises(ValueError):
        MotorFaultEstimator(**args)
