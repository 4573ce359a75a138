"""PID and gain-scheduled PID: anti-windup, bumpless transfer, schedule, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from onboard.control.baselines_config import (
    default_gs_pid_configs,
    default_pid_config,
    pid_pole_placement,
)
from onboard.control.pid import AntiWindup, GainScheduledPid, Pid, PidConfig
from onboard.control.types import AxisReference

G = 9.81


def _run_blocked_step(pid: Pid, b: float, blocked_s: float, total_s: float) -> np.ndarray:
    """Double integrator y'' = b u (exact ZOH, written here); held at 0 for ``blocked_s``."""
    dt = pid.ts_s
    pos = vel = 0.0
    ys = []
    for k in range(int(round(total_s / dt))):
        u = pid.update(k * dt, pos, AxisReference(1.0)).u
        if k * dt < blocked_s:
            pos = vel = 0.0  # e.g. resting on the floor: output saturated all along
        else:
            a = b * u
            pos += vel * dt + 0.5 * a * dt * dt
            vel += a * dt
        ys.append(pos)
    return np.array(ys)


# Stated bound: after 8 s of saturation the overshoot of a 1 m step stays below 15 %
OVERSHOOT_BOUND = 0.15


@pytest.mark.parametrize("mode", ["back_calculation", "clamping"])
def test_anti_windup_bounds_overshoot_and_plain_pid_exceeds_it(mode: AntiWindup) -> None:
    b = 1.0 / 1.4
    cfg = dataclasses.replace(default_pid_config("alt"), anti_windup=mode)
    ys = _run_blocked_step(Pid("alt", cfg), b, blocked_s=8.0, total_s=25.0)
    ys_wound = _run_blocked_step(
        Pid("alt", dataclasses.replace(cfg, anti_windup="none")), b, 8.0, 25.0
    )
    assert ys.max() - 1.0 < OVERSHOOT_BOUND
    assert ys_wound.max() - 1.0 > OVERSHOOT_BOUND
    assert abs(ys[-1] - 1.0) < 0.01  # and still settles


def test_output_is_saturated_to_bounds() -> None:
    cfg = default_pid_config("north")
    pid = Pid("north", cfg)
    u = pid.update(0.0, -100.0, AxisReference(0.0)).u
    assert u == cfg.u_max
    u = pid.update(0.05, 100.0, AxisReference(0.0)).u
    assert u == cfg.u_min


@pytest.mark.parametrize("axis", ["north", "east", "alt"])
def test_bumpless_reset_first_output_equals_u_prev(axis: str) -> None:
    pid = Pid(axis, default_pid_config(axis))  # type: ignore[arg-type]
    for k in range(30):  # some history, integral charged
        pid.update(k * 0.05, 0.3 * np.sin(k / 5), AxisReference(1.0))
    u_prev = 0.0123 if axis != "alt" else 1.37
    pid.reset(0.42, u_prev)
    cmd = pid.update(2.0, 0.42, AxisReference(0.9, rate=0.1))
    assert abs(cmd.u - u_prev) < 1e-12
    # the next one moves smoothly (no kick bigger than one P step)
    nxt = pid.update(2.05, 0.42, AxisReference(0.9, rate=0.1)).u
    assert abs(nxt - u_prev) < 0.1 * (pid.config.u_max - pid.config.u_min)


def test_gains_are_triple_pole_placement() -> None:
    # Independent check: roots of s^3 + b kd s^2 + b kp s + b ki are all at -p.
    for axis, b in (("north", G), ("alt", 1 / 1.4)):
        cfg = pid_pole_placement(axis, 1.7)  # type: ignore[arg-type]
        roots = np.roots([1.0, b * cfg.kd, b * cfg.kp, b * cfg.ki])
        np.testing.assert_allclose(roots.real, -1.7, atol=1e-3)
        np.testing.assert_allclose(roots.imag, 0.0, atol=2e-3)


def test_velocity_estimate_from_measurement_only() -> None:
    pid = Pid("north", default_pid_config("north"))
    v_true = 0.8
    est = (0.0, 0.0)
    for k in range(200):
        est = pid.update(k * 0.05, v_true * k * 0.05, AxisReference(0.0)).estimate
    assert est[1] == pytest.approx(v_true, rel=1e-9)


def test_gs_pid_interpolates_and_is_bumpless_in_gains() -> None:
    # same trim at both points: only the gains change (alt gains scale with mass)
    cfgs = {m: pid_pole_placement("alt", 2.0, m) for m in (1.4, 1.7)}
    lo, hi = sorted(cfgs)
    gs = GainScheduledPid("alt", cfgs)
    assert gs.mass_kg == hi
    gs.set_mass(0.5 * (lo + hi))
    assert gs.config.kp == pytest.approx(0.5 * (cfgs[lo].kp + cfgs[hi].kp), rel=1e-12)
    gs.set_mass(hi)
    # at rest on the set-point, beta = 0.5 leaves a P term kp (0.5 r - y) != 0
    for k in range(60):
        u_before = gs.update(k * 0.05, 0.5, AxisReference(0.5)).u
    jump_without_bumpless = (cfgs[lo].kp - cfgs[hi].kp) * (0.5 * 0.5 - 0.5)
    assert abs(jump_without_bumpless) > 0.5  # N
    gs.set_payload(False)
    assert gs.config.kp == cfgs[lo].kp
    u_after = gs.update(3.0, 0.5, AxisReference(0.5)).u
    assert abs(u_after - u_before) < 1e-12


def test_gs_pid_alt_trim_steps_out_at_release() -> None:
    cfgs = default_gs_pid_configs("alt")
    gs = GainScheduledPid("alt", cfgs)
    for k in range(100):
        u_attached = gs.update(k * 0.05, 0.7, AxisReference(0.7)).u
    gs.set_payload(False)
    u_released = gs.update(5.0, 0.7, AxisReference(0.7)).u
    # at the set-point and at rest the only jump is the payload weight 0.3 kg * g
    assert u_attached - u_released == pytest.approx(0.3 * G, abs=1e-9)


def test_config_validation_names_the_field() -> None:
    base = default_pid_config("alt")
    with pytest.raises(ValueError, match="kp"):
        dataclasses.replace(base, kp=-1.0)
    with pytest.raises(ValueError, match="ts_s"):
        dataclasses.replace(base, ts_s=0.0)
    with pytest.raises(ValueError, match="u_min"):
        dataclasses.replace(base, u_min=5.0, u_max=4.0)
    with pytest.raises(ValueError, match="anti_windup"):
        dataclasses.replace(base, anti_windup="magic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ki"):
        PidConfig(kp=1, ki=float("nan"), kd=0, ts_s=0.1, u_min=-1, u_max=1)
    with pytest.raises(ValueError, match="axis"):
        Pid("up", base)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="configs_by_mass"):
        GainScheduledPid("alt", {})


def test_bad_measurement_raises_and_state_survives() -> None:
    pid = Pid("alt", default_pid_config("alt"))
    pid.update(0.0, 0.0, AxisReference(1.0))
    with pytest.raises(ValueError, match="y_meas"):
        pid.update(0.05, float("nan"), AxisReference(1.0))
    with pytest.raises(ValueError, match="setpoint"):
        pid.update(0.05, 0.0, AxisReference(float("inf")))
    u = pid.update(0.1, 0.0, AxisReference(1.0)).u
    assert np.isfinite(u)
    with pytest.raises(ValueError, match="effectiveness"):
        pid.set_effectiveness(0.0)


def test_effectiveness_scales_gains() -> None:
    cfg = default_pid_config("alt")
    pid = Pid("alt", cfg)
    pid.set_effectiveness(0.5)
    u = pid.update(0.0, 0.55, AxisReference(1.0)).u
    # first call: v_hat 0, I 0, P on (beta r - y) = 0.5 - 0.55 = -0.05, gain doubled
    assert u == pytest.approx(2 * cfg.kp * (0.5 * 1.0 - 0.55), rel=1e-12)
