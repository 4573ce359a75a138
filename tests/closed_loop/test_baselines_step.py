"""Baselines (PID, GS-PID, LQR) in closed loop with the reduced axis models, written here.

Plant: exact ZOH double integrator per 0.05 s step (Eq. 3.9-3.11); on alt, Lift is referenced
to the model mass 1.4 kg, so a plant of mass m sees alt'' = (Lift - (m - 1.4) g) / m, and it
rests on the floor (alt >= 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.baselines_config import (
    default_gs_pid_configs,
    default_lqr_config,
    default_pid_config,
)
from onboard.control.lqr import LqrTracker
from onboard.control.pid import GainScheduledPid, Pid
from onboard.control.types import AxisReference

G = 9.81
M_MODEL = 1.4


def _accel(axis: str, u: float, mass_kg: float) -> float:
    if axis == "alt":
        return (u - (mass_kg - M_MODEL) * G) / mass_kg
    return G * u


def _step(ctl, axis: str, total_s: float = 10.0) -> tuple[float, float, float]:
    dt = ctl.ts_s
    pos = vel = 0.0
    ys = []
    for k in range(int(round(total_s / dt))):
        a = _accel(axis, ctl.update(k * dt, pos, AxisReference(1.0)).u, M_MODEL)
        pos += vel * dt + 0.5 * a * dt * dt
        vel += a * dt
        ys.append(pos)
    y = np.array(ys)
    t = (np.arange(len(y)) + 1) * dt
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    return float(y.max() - 1.0), float(t[outside[-1]]) if len(outside) else 0.0, float(y[-1])


@pytest.mark.parametrize("axis", ["north", "east", "alt"])
def test_default_pid_1m_step_settles_in_a_few_seconds(axis: str) -> None:
    overshoot, settle_s, final = _step(Pid(axis, default_pid_config(axis)), axis)  # type: ignore[arg-type]
    assert settle_s < 3.5
    assert overshoot < 0.05
    assert abs(final - 1.0) < 1e-3


@pytest.mark.parametrize("axis", ["north", "alt"])
def test_default_lqr_1m_step_settles(axis: str) -> None:
    ctl = LqrTracker(axis, M_MODEL, default_lqr_config(axis))  # type: ignore[arg-type]
    overshoot, settle_s, final = _step(ctl, axis, total_s=15.0)
    assert settle_s < 6.0
    assert overshoot < 0.30
    assert abs(final - 1.0) < 1e-3


def _payload_drop(ctl, on_release=None, hover_m: float = 0.7, notice_s: float = 0.1) -> float:
    """Hover at 0.7 m with 0.3 kg, release at 30 s; overshoot % as DESIGN.md section 6.

    ``on_release`` is called ``notice_s`` after the mass changes (servo slew, notice delay).
    """
    dt = ctl.ts_s
    ctl.reset(hover_m, 0.3 * G)  # bumpless start in trimmed hover
    pos, vel, mass = hover_m, 0.0, M_MODEL + 0.3
    peak = -np.inf
    for k in range(int(round(45.0 / dt))):
        t = k * dt
        if abs(t - 30.0) < 1e-9:
            mass = M_MODEL
        if on_release is not None and abs(t - 30.0 - notice_s) < 1e-9:
            on_release()
        a = _accel("alt", ctl.update(t, pos, AxisReference(hover_m)).u, mass)
        pos += vel * dt + 0.5 * a * dt * dt
        vel += a * dt
        if pos < 0.0:
            pos, vel = 0.0, max(vel, 0.0)
        if t >= 30.0:
            peak = max(peak, pos)
    return 100.0 * (peak - hover_m) / hover_m


def test_payload_drop_gs_pid_beats_single_pid() -> None:
    single = _payload_drop(Pid("alt", default_pid_config("alt")))
    gs = GainScheduledPid("alt", default_gs_pid_configs("alt"))
    scheduled = _payload_drop(gs, on_release=lambda: gs.set_payload(False))
    # thesis, Fig. 4.22-4.23: single PID 73 %, GS-PID 13.6 %; here the ordering and a margin
    assert single > 10.0
    assert scheduled < 0.5 * single
    assert scheduled < 8.0  # 4.5 % here with a 0.1 s release notice
