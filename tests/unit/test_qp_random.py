"""Every QP solver against an independent KKT reference on >= 300 random MPC-shaped QPs."""

from __future__ import annotations

import time

import numpy as np
import pytest
import scipy.optimize

from onboard.control.config import AxisLimits, ConstraintPolicy, MpcConfig
from onboard.control.models import axis_discrete
from onboard.control.mpc import IntegralMpc
from onboard.control.qp import SOLVER_NAMES, make_solver
from onboard.control.types import AxisReference


def kkt_certificate(H, f, A, b, x, act_tol=1e-8):
    """Independent KKT check of ``x``: (stationarity residual, min slack).

    Multipliers on the near-active rows come from scipy's NNLS (lambda >= 0), so a small
    stationarity residual together with a feasible x certifies the unique optimum of this
    strictly convex QP (complementarity holds by construction: only near-active rows get
    a multiplier).
    """
    g = H @ x + f
    if A.shape[0] == 0:
        return float(np.linalg.norm(g)), 0.0
    r = b - A @ x
    act = np.flatnonzero(r <= act_tol * (1.0 + np.abs(b)))
    if act.size:
        _, res = scipy.optimize.nnls(A[act].T, -g)
    else:
        res = float(np.linalg.norm(g))
    return float(res), float(np.min(r))


def random_qp(rng: np.random.Generator, policy: ConstraintPolicy):
    axis = rng.choice(["north", "east", "alt"])
    ts = float(rng.choice([0.02, 0.05, 0.1]))
    model = axis_discrete(axis, float(rng.uniform(1.0, 2.0)), ts, float(rng.uniform(0, 0.5)))
    np_ = int(rng.integers(5, 81))
    nc = int(rng.integers(1, min(10, np_) + 1))
    r_w = float(10 ** rng.uniform(0, 4)) if axis != "alt" else float(10 ** rng.uniform(-2, 1))
    scale = 0.03 if axis != "alt" else 8.0
    u_prev = float(rng.uniform(-0.9, 0.9) * scale)
    x = np.array([rng.normal(0, 0.05), rng.normal(0, 0.05) * ts, rng.normal(0, 1.0)])
    cfg = MpcConfig(np_=np_, nc=nc, r_w=r_w, ts_s=ts, constraint_policy=policy)
    kind = rng.integers(0, 3)
    du = scale * float(rng.uniform(0.05, 2.0))
    if kind == 0:  # u and du bounds only
        lim = AxisLimits(-scale, scale, -du, du)
    else:
        mpc0 = IntegralMpc(axis, model, cfg, AxisLimits(-scale, scale, -du, du))
        yfree = mpc0.F @ x
        lo, hi = float(np.min(yfree)), float(np.max(yfree))
        if policy == "first":
            lo = hi = float(yfree[0])
        m = float(rng.uniform(0.0, 0.5))
        lim = AxisLimits(
            -scale, scale, -du, du, y_min=lo - m, y_max=hi + m, y_soft=bool(kind == 1),
            slack_weight=float(10 ** rng.uniform(1, 5)),
        )
    mpc = IntegralMpc(axis, model, cfg, lim)
    ref = AxisReference(float(x[-1] + rng.normal(0, 2.0)))
    H, f, A, b = mpc.build_qp(x, u_prev, ref)
    return H.copy(), f.copy(), A.copy(), b.copy()


@pytest.mark.timeout(60)
def test_solvers_agree_with_kkt_reference_on_random_mpc_qps() -> None:
    rng = np.random.default_rng(20240611)
    n_qp = 0
    n_active = 0
    capped = {"hildreth": 0, "osqp": 0}
    worst = {name: 0.0 for name in SOLVER_NAMES}
    t0 = time.perf_counter()
    for policy in ("first", "horizon"):
        for _ in range(160):
            H, f, A, b = random_qp(rng, policy)
            sols = {}
            for name in SOLVER_NAMES:
                if name == "closed-form" and policy != "first":
                    continue
                s = make_solver(name).solve(H, f, A, b)
                assert np.all(np.isfinite(s.du))
                if name in ("hildreth", "osqp") and s.status == "max_iter":
                    capped[name] += 1  # iterative solvers: an honest cap, counted below
                    continue
                assert s.status == "optimal", (name, s.status)
                sols[name] = s.du
            x_ref = sols["daqp"]
            res, slack = kkt_certificate(H, f, A, b, x_ref)
            scale = 1.0 + float(np.max(np.abs(x_ref)))
            gscale = 1.0 + float(np.max(np.abs(f)))
            assert res <= 1e-8 * gscale, ("stationarity", res)
            assert slack >= -1e-9 * (1.0 + float(np.max(np.abs(b)))), slack
            if np.any(b - A @ x_ref <= 1e-9 * (1 + np.abs(b))):
                n_active += 1
            for name, du in sols.items():
                err = float(np.max(np.abs(du - x_ref))) / scale
                worst[name] = max(worst[name], err)
            n_qp += 1
    elapsed = time.perf_counter() - t0
    assert n_qp >= 300
    assert n_active >= 100, n_active  # the constraints do bite in a good share of them
    # stated tolerances: exact solvers 1e-9 (relative), OSQP (eps 1e-9 + polish) 1e-6
    assert worst["closed-form"] <= 1e-9, worst
    assert worst["daqp"] <= 1e-9, worst
    assert worst["hildreth"] <= 1e-9, worst
    assert worst["osqp"] <= 1e-6, worst
    assert elapsed < 40.0
    print("worst relative errors", worst, "capped", capped)
    assert capped["osqp"] <= 32, capped
    assert capped["hildreth"] <= 100, capped
