"""The thrust-to-mass ratio monitor: steps found at once and measured, nothing else reported."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.control.thrust_ratio import ThrustRatioMonitor

K, W, D0, DT = 120.0, 15.0, 0.06, 0.01
HOVER_DUTY = D0 + 1.7 * 9.81 / (4 * K)  # 1.7 kg at steady state


def _monitor(**kw: float) -> ThrustRatioMonitor:
    return ThrustRatioMonitor(K, W, D0, DT, **kw)


def _fly(mon: ThrustRatioMonitor, seconds: float, mass_kg, t0: float = 0.0,
         gain: float = 1.0, noise: float = 0.02, seed: int = 0, duty: float = HOVER_DUTY):
    """Feed ``seconds`` of a vehicle whose true thrust is ``gain`` x the model's; returns changes.

    ``mass_kg(t)`` is the true mass; the specific force is the true thrust over it, with the
    emulator's accelerometer noise (0.02 m/s^2 per sample).
    """
    rng = np.random.default_rng(seed)
    changes = []
    for k in range(int(round(seconds / DT))):
        t = t0 + (k + 1) * DT
        mon.propagate([duty] * 4)
        f_z = -gain * mon.thrust_model_n / mass_kg(t) + noise * rng.standard_normal()
        ch = mon.update(t, f_z, active=True)
        if ch is not None:
            changes.append(ch)
    return changes


def _settled(**kw: float) -> ThrustRatioMonitor:
    mon = _monitor(**kw)
    for _ in range(200):  # the motors reach the hover thrust (13 time constants)
        mon.propagate([HOVER_DUTY] * 4)
    return mon


def test_the_motor_model_is_the_exact_first_order_lag() -> None:
    mon = _monitor()
    for _ in range(10):
        mon.propagate([0.08] * 4)
    # independent: T(t) = 4 K (d - d0) (1 - exp(-w t)) at t = 0.1 s
    assert mon.thrust_model_n == pytest.approx(4 * K * 0.02 * (1 - math.exp(-W * 0.1)), rel=1e-12)
    mon.propagate([0.05] * 4)  # below the dead band: the target is no thrust
    assert mon.thrust_model_n == pytest.approx(
        4 * K * 0.02 * (1 - math.exp(-W * 0.1)) * math.exp(-W * DT), rel=1e-12)


def test_a_payload_release_is_found_on_its_first_sample_and_measured() -> None:
    mon = _settled(hold_s=0.0)
    changes = _fly(mon, 30.0, lambda t: 1.7 if t < 20.0 else 1.4)
    assert len(changes) == 1
    ch = changes[0]
    assert ch.onset_s == pytest.approx(20.0, abs=1e-9) and ch.t_s == ch.onset_s
    assert ch.ratio == pytest.approx(1.7 / 1.4, rel=0.005)


def test_a_hold_time_waits_and_the_mean_since_the_onset_is_reported() -> None:
    mon = _settled(hold_s=0.03)
    (ch,) = _fly(mon, 30.0, lambda t: 1.7 if t < 20.0 else 1.4)
    assert ch.onset_s == pytest.approx(20.0, abs=1e-9)
    assert ch.t_s == pytest.approx(20.03, abs=1e-9)
    assert ch.ratio == pytest.approx(1.7 / 1.4, rel=0.003)


def test_a_collective_thrust_loss_reads_as_a_ratio_below_one() -> None:
    mon = _settled(hold_s=0.0)
    changes = _fly(mon, 10.0, lambda t: 1.7)
    changes += _fly(mon, 10.0, lambda t: 1.7, t0=10.0, gain=0.9)
    assert len(changes) == 1 and changes[0].ratio == pytest.approx(0.9, rel=0.005)


def test_no_change_in_a_long_noisy_hover_nor_with_a_constant_model_error() -> None:
    for seed in range(5):
        assert _fly(_settled(hold_s=0.0), 60.0, lambda t: 1.7, seed=seed) == []
        # the motors 5 % weaker than the model from the start: a baseline, not a change
        assert _fly(_settled(hold_s=0.0), 60.0, lambda t: 1.7, gain=0.95, seed=seed) == []


def test_the_threshold_can_fail_both_ways() -> None:
    below = _fly(_settled(hold_s=0.0), 20.0, lambda t: 1.7 if t < 10.0 else 1.7 / 1.04)
    above = _fly(_settled(hold_s=0.0), 20.0, lambda t: 1.7 if t < 10.0 else 1.7 / 1.06)
    assert below == []
    assert len(above) == 1 and above[0].ratio == pytest.approx(1.06, rel=0.005)


def test_nothing_is_judged_while_warming_up_or_inactive() -> None:
    mon = _settled(hold_s=0.0, warmup_s=2.0)
    # a step 1 s after activation is learnt as the baseline, not reported
    assert _fly(mon, 5.0, lambda t: 1.7 if t < 1.0 else 1.4) == []
    mon.propagate([HOVER_DUTY] * 4)
    assert mon.update(5.01, -50.0, active=False) is None  # on the floor: forget
    assert math.isnan(mon.r_fast) and math.isnan(mon.r_base)
    # after re-activation the warm-up starts again
    assert _fly(mon, 1.0, lambda t: 1.0, t0=5.01) == []


@pytest.mark.parametrize(
    "kw",
    [{"k_motor_n": 0.0}, {"w_motor_rad_s": -1.0}, {"dt_s": math.nan}, {"threshold": 0.0},
     {"tau_fast_s": 0.0}, {"hold_s": -0.01}, {"warmup_s": math.inf}],
)
def test_bad_arguments_are_refused(kw: dict[str, float]) -> None:
    args = {"k_motor_n": K, "w_motor_rad_s": W, "deadband": D0, "dt_s": DT, **kw}
    with pytest.raises(ValueError):
        ThrustRatioMonitor(**args)
