"""Integral MPC and efficient MPC pieces: closed form (2.54), infeasibility, live changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.control.config import (
    AxisLimits,
    ConstraintPolicy,
    EfficientMpcConfig,
    MpcConfig,
    SolverName,
    default_limits,
    default_mpc_config,
)
from onboard.control.efficient import EfficientMpc, step_response
from onboard.control.models import axis_discrete
from onboard.control.mpc import IntegralMpc
from onboard.control.qp import SOLVER_NAMES, make_solver
from onboard.control.types import AxisReference

INF = math.inf


def independent_F_Phi(A, B, C, np_, nc):
    """F and Phi by simulating the augmented model impulse by impulse (not the code's loop)."""
    n = A.shape[0]
    F = np.zeros((np_, n))
    for j in range(n):
        x = np.eye(n)[j]
        for i in range(np_):
            x = A @ x
            F[i, j] = (C @ x)[0]
    Phi = np.zeros((np_, nc))
    for j in range(nc):
        x = np.zeros(n)
        for i in range(np_):
            x = A @ x + (B[:, 0] if i == j else 0.0)
            Phi[i, j] = (C @ x)[0]
    return F, Phi


@pytest.mark.parametrize("solver", SOLVER_NAMES)
def test_unconstrained_equals_closed_form_254(solver: SolverName) -> None:
    m = axis_discrete("north", 1.4, 0.05, 0.2)
    cfg = MpcConfig(np_=30, nc=5, r_w=3.0, constraint_policy="first")
    mpc = IntegralMpc("north", m, cfg, AxisLimits(-INF, INF, -INF, INF))
    A = np.array([[m.A[0, 0], m.A[0, 1], 0], [m.A[1, 0], m.A[1, 1], 0], [m.A[0, 0], m.A[0, 1], 1]])
    B = np.array([[m.B[0, 0]], [m.B[1, 0]], [m.B[0, 0]]])
    C = np.array([[0.0, 0.0, 1.0]])
    F, Phi = independent_F_Phi(A, B, C, 30, 5)
    x = np.array([0.01, -0.002, 0.4])
    r = 1.0
    want = np.linalg.solve(Phi.T @ Phi + 3.0 * np.eye(5), Phi.T @ (r * np.ones(30) - F @ x))
    H, f, Aq, b = mpc.build_qp(x, 0.0, AxisReference(r))
    sol = make_solver(solver).solve(H, f, Aq, b)
    assert sol.status == "optimal"
    assert np.max(np.abs(sol.du - want)) <= 1e-10


def test_trajectory_setpoints_enter_rs() -> None:
    m = axis_discrete("alt", 1.4, 0.05)
    cfg = MpcConfig(np_=10, nc=3, r_w=0.1)
    mpc = IntegralMpc("alt", m, cfg, default_limits("alt"))
    x = np.array([0.0, 0.0, 0.2])
    traj = np.linspace(0.3, 0.6, 4)  # shorter than Np: last value held
    rs = np.concatenate([traj, np.full(6, 0.6)])
    _, f, _, _ = mpc.build_qp(x, 0.0, AxisReference(0.3, trajectory=traj))
    want = -(mpc.Phi.T @ (rs - mpc.F @ x))
    assert np.max(np.abs(f - want)) <= 1e-12


@pytest.mark.parametrize("solver", SOLVER_NAMES)
def test_infeasible_hard_output_bounds_report_and_fall_back(solver: SolverName) -> None:
    m = axis_discrete("north", 1.4, 0.05)
    policy: ConstraintPolicy = "horizon" if solver in ("osqp",) else "first"
    cfg = MpcConfig(np_=20, nc=3, r_w=100.0, constraint_policy=policy, solver=solver)
    lim = AxisLimits(-0.03, 0.03, -0.06, 0.06, y_min=0.5, y_max=0.2, y_soft=False)
    mpc = IntegralMpc("north", m, cfg, lim)
    mpc.reset(0.0, 0.025)
    cmd = mpc.update(0.0, 0.0, AxisReference(5.0))
    assert cmd.solution is not None and cmd.solution.status == "infeasible"
    assert math.isfinite(cmd.u) and -0.03 <= cmd.u <= 0.03
    assert -0.06 <= cmd.du <= 0.06


def test_closed_form_rejects_horizon_structure() -> None:
    m = axis_discrete("north", 1.4, 0.05)
    with pytest.raises(ValueError, match="closed-form"):
        IntegralMpc("north", m, MpcConfig(constraint_policy="horizon", solver="closed-form"),
                    default_limits("north"))
    mpc = IntegralMpc("north", m, MpcConfig(constraint_policy="horizon"), default_limits("north"))
    H, f, A, b = mpc.build_qp(np.zeros(3), 0.0, AxisReference(1.0))
    with pytest.raises(ValueError, match="x_0 only"):
        make_solver("closed-form").solve(H, f, A, b)


def test_set_effectiveness_scales_gain_and_relaxes_du() -> None:
    m = axis_discrete("north", 1.4, 0.05)
    mpc = IntegralMpc("north", m, default_mpc_config("north"), default_limits("north"))
    phi0 = mpc.Phi.copy()
    mpc.set_effectiveness(0.8)
    assert np.allclose(mpc.Phi, 0.8 * phi0, rtol=1e-12, atol=1e-15)
    assert mpc.limits.du_max == pytest.approx(0.06 / 0.8)
    assert mpc.limits.u_max == 0.03
    mpc.set_effectiveness(0.8, relax_du=False)
    assert mpc.limits.du_max == pytest.approx(0.06)
    with pytest.raises(ValueError, match="effectiveness"):
        mpc.set_effectiveness(0.0)


def test_live_solver_switch_keeps_state_and_answer() -> None:
    m = axis_discrete("north", 1.4, 0.05)
    cfg = MpcConfig(np_=40, nc=4, r_w=100.0)
    a = IntegralMpc("north", m, cfg, default_limits("north"))
    b = IntegralMpc("north", m, cfg, default_limits("north"))
    for k in range(5):
        ua = a.update(k * 0.05, 0.0, AxisReference(1.0)).u
        ub = b.update(k * 0.05, 0.0, AxisReference(1.0)).u
    b.set_solver("hildreth")
    ua = a.update(0.25, 0.0, AxisReference(1.0)).u
    ub = b.update(0.25, 0.0, AxisReference(1.0)).u
    assert abs(ua - ub) <= 1e-12


def test_step_response_matches_double_integrator() -> None:
    m = axis_discrete("alt", 1.4, 0.05)
    S = step_response(m, 10)
    i = np.arange(11)
    assert np.allclose(S, 0.5 * (i * 0.05) ** 2 / 1.4, atol=1e-13)  # y = t^2/(2m) for 1 N


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="nc"):
        MpcConfig(np_=5, nc=6)
    with pytest.raises(ValueError, match="observer_alpha"):
        MpcConfig(observer_alpha=0.0)
    with pytest.raises(ValueError, match="solver"):
        MpcConfig(solver="qpoases")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="u_min"):
        AxisLimits(0.1, -0.1, -1, 1)
    with pytest.raises(ValueError, match="du_min"):
        AxisLimits(-1, 1, 0.1, 1)
    with pytest.raises(ValueError, match="coincidence_points"):
        EfficientMpcConfig(coincidence_points=(10, 5))
    with pytest.raises(ValueError, match="t_ref_s"):
        EfficientMpcConfig(t_ref_s=-1.0)
    with pytest.raises(ValueError, match="unknown solver"):
        make_solver("nope")


def test_table_41_and_section_422_defaults() -> None:
    c = EfficientMpcConfig()
    assert (c.t_ref_s, c.horizon, c.ts_s) == (5.0, 80, 0.05)
    assert c.ts_s == pytest.approx(0.01 * c.t_ref_s)
    n = default_limits("north")
    assert (n.u_min, n.u_max, n.du_min, n.du_max) == (-0.03, 0.03, -0.06, 0.06)
    a = default_limits("alt")
    assert (a.u_min, a.u_max) == (-12.0, 4.0) and math.isinf(a.du_max)


def test_bad_measurement_is_rejected_without_state_change() -> None:
    m = axis_discrete("east", 1.4, 0.05)
    mpc = IntegralMpc("east", m, default_mpc_config("east"), default_limits("east"))
    x0 = mpc.x_hat.copy()
    with pytest.raises(ValueError, match="y_meas"):
        mpc.update(0.0, float("nan"), AxisReference(0.0))
    assert np.array_equal(mpc.x_hat, x0)
    eff = EfficientMpc("east", m, EfficientMpcConfig(), default_limits("east"))
    with pytest.raises(ValueError, match="setpoint"):
        eff.update(0.0, 0.0, AxisReference(float("inf")))
