"""Closed loop on the discretised reduced models (Eq. 3.9-3.11): bounds, output
constraints, offset-free tracking under a 10 % mass error (Fig. 4.2-4.3)."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.config import (
    AxisLimits,
    ConstraintPolicy,
    EfficientMpcConfig,
    MpcConfig,
    default_limits,
    default_mpc_config,
)
from onboard.control.efficient import EfficientMpc
from onboard.control.models import axis_discrete
from onboard.control.mpc import IntegralMpc
from onboard.control.types import Axis, AxisReference
from qball_common.constants import G_M_S2

M_KG = 1.4
TS = 0.05


def run(ctrl, plant, steps, ref_fn, rng=None, noise_m=0.0, disturbance=0.0):
    x = np.zeros(plant.A.shape[0])
    ys, us = [], []
    u_prev = 0.0
    ctrl.reset(0.0, 0.0)
    for k in range(steps):
        y = float(x[0]) + (rng.normal(0.0, noise_m) if rng is not None else 0.0)
        cmd = ctrl.update(k * TS, y, ref_fn(k))
        assert abs(cmd.du - (cmd.u - u_prev)) < 1e-12
        u_prev = cmd.u
        x = plant.A @ x + plant.B[:, 0] * (cmd.u + disturbance)
        ys.append(float(x[0]))
        us.append(cmd.u)
    return np.array(ys), np.array(us)


def square(k: int) -> AxisReference:
    t = k * TS
    return AxisReference(1.0 if (t // 10) % 2 == 0 else -0.5)


@pytest.mark.parametrize("axis", ["north", "alt"])
@pytest.mark.parametrize("policy", ["first", "horizon"])
def test_applied_u_and_du_stay_within_hard_bounds(axis: Axis, policy: ConstraintPolicy) -> None:
    rng = np.random.default_rng(7)
    model = axis_discrete(axis, M_KG, TS)
    base = default_mpc_config(axis)
    cfg = MpcConfig(np_=base.np_, nc=base.nc, r_w=base.r_w, constraint_policy=policy)
    lim = default_limits(axis)
    ys, us = run(IntegralMpc(axis, model, cfg, lim), model, 800, square, rng, 0.002)
    du = np.diff(np.concatenate([[0.0], us]))
    assert us.min() >= lim.u_min - 1e-12 and us.max() <= lim.u_max + 1e-12
    assert du.min() >= lim.du_min - 1e-12 and du.max() <= lim.du_max + 1e-12
    # the bounds are active (the test would catch a violation) and tracking works
    assert us.max() >= lim.u_max - 1e-9
    assert abs(ys[199] - 1.0) < 0.02  # 1.5 m step settled within 10 s


def test_default_north_settles_1m_step_in_a_few_seconds() -> None:
    model = axis_discrete("north", M_KG, TS)
    mpc = IntegralMpc("north", model, default_mpc_config("north"), default_limits("north"))
    ys, _ = run(mpc, model, 200, lambda k: AxisReference(1.0))
    t = (np.arange(200) + 1) * TS
    late = t[np.abs(ys - 1.0) > 0.02]
    assert late.max() < 5.0 and ys.max() < 1.02


@pytest.mark.parametrize("soft", [True, False])
def test_output_bound_holds_when_feasible(soft: bool) -> None:
    model = axis_discrete("north", M_KG, TS)
    cfg = MpcConfig(np_=80, nc=6, r_w=500.0, constraint_policy="horizon")
    lim = AxisLimits(-0.03, 0.03, -0.06, 0.06, y_max=0.8, y_soft=soft, slack_weight=1e8)
    mpc = IntegralMpc("north", model, cfg, lim)
    ys, us = run(mpc, model, 300, lambda k: AxisReference(1.0))
    assert ys.max() <= 0.8 + 1e-3
    assert ys[-1] > 0.79  # pressed against the bound, not just slow
    assert np.abs(us).max() <= 0.03 + 1e-12


def heavier_alt():
    model = axis_discrete("alt", M_KG, TS)
    plant = axis_discrete("alt", 1.1 * M_KG, TS)
    # Lift = 4T - m_model g: the extra 10 % weight is an uncompensated force
    return model, plant, -0.1 * M_KG * G_M_S2


def test_integral_mpc_is_offset_free_with_heavier_plant() -> None:
    model, plant, dist = heavier_alt()
    mpc = IntegralMpc("alt", model, default_mpc_config("alt"), default_limits("alt"))
    ys, us = run(mpc, plant, 600, lambda k: AxisReference(0.8), disturbance=dist)
    assert abs(ys[-1] - 0.8) < 1e-3
    assert abs(us[-1] + dist) < 1e-3  # u settles on the extra weight


def efficient_offset_prediction(ctrl: EfficientMpc, model, s: float, u_ss: float) -> float:
    """Steady state of plant + efficient MPC + observer, computed independently.

    At rest du = 0: the first row g of (Theta'Theta + r_w I)^-1 Theta' annihilates
    r - Y_f, with r = s - exp(-P Ts/T_ref)(s - y) and Y_f = C A^P x + S(P) u; the observer
    fixed point x = A x + B u + K (y - C x). Both are linear in (y, x).
    """
    cfg = ctrl.config
    A, B, C = model.A, model.B[:, 0], model.C[0]
    pts = np.array(cfg.coincidence_points)
    S = np.array([sum((C @ np.linalg.matrix_power(A, j) @ B) for j in range(p)) for p in
                  range(cfg.horizon + 1)])
    Th = np.array([[S[p - j] if p - j >= 1 else 0.0 for j in range(cfg.hu)] for p in pts])
    g = np.linalg.solve(Th.T @ Th + cfg.r_w * np.eye(cfg.hu), Th.T)[0]
    CAp = np.array([C @ np.linalg.matrix_power(A, p) for p in pts])
    dec = np.exp(-pts * cfg.ts_s / cfg.t_ref_s)
    K = ctrl.K[:, 0]
    n = A.shape[0]
    # unknowns z = [y, x_1..x_n]
    M = np.zeros((n + 1, n + 1))
    rhs = np.zeros(n + 1)
    # g'(s - dec s + dec y - CAp x - S u) = 0
    M[0, 0] = g @ dec
    M[0, 1:] = -(g @ CAp)
    rhs[0] = -(g @ ((1 - dec) * s - S[pts] * u_ss))
    # (I - A + K C) x - K y = B u
    M[1:, 1:] = np.eye(n) - A + np.outer(K, C)
    M[1:, 0] = -K
    rhs[1:] = B * u_ss
    return float(np.linalg.solve(M, rhs)[0])


def test_efficient_mpc_keeps_offset_and_add_on_removes_it() -> None:
    model, plant, dist = heavier_alt()
    s = 1.0
    eff = EfficientMpc("alt", model, EfficientMpcConfig(), default_limits("alt"))
    ys, us = run(eff, plant, 1600, lambda k: AxisReference(s), disturbance=dist)
    y_pred = efficient_offset_prediction(eff, model, s, -dist)
    assert abs(ys[-1] - y_pred) < 1e-4
    assert abs(us[-1] + dist) < 1e-6
    assert s - ys[-1] > 0.1  # a clear offset (Fig. 4.3)
    eff_i = EfficientMpc(
        "alt", model, EfficientMpcConfig(integral_gain=1.0), default_limits("alt")
    )
    ys_i, _ = run(eff_i, plant, 2400, lambda k: AxisReference(s), disturbance=dist)
    assert abs(ys_i[-1] - s) < 1e-3


def test_efficient_mpc_tracks_exact_model_without_offset() -> None:
    model = axis_discrete("alt", M_KG, TS)
    eff = EfficientMpc("alt", model, EfficientMpcConfig(), default_limits("alt"))
    ys, _ = run(eff, model, 1200, lambda k: AxisReference(1.0))
    assert abs(ys[-1] - 1.0) < 1e-4
