"""The per-step fast paths (issue 3) equal the plain formulation.

The reference here is written out independently of the code under test: prediction matrices by
simulating the augmented model (Eq. 2.28-2.31), the QP of Eq. (2.33)/(2.37) formed with plain
numpy, solved by the KKT conditions of a bounded first move (a linear solve) or by a cold DAQP
solve when the output bounds are soft (Eq. 2.35), and the observer of Eq. (2.52).
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from onboard.control.config import AxisLimits, MpcConfig, default_limits
from onboard.control.models import axis_discrete
from onboard.control.mpc import IntegralMpc
from onboard.control.qp import ClosedFormSolver, all_finite, make_solver
from onboard.control.types import AxisReference


def _augmented(model):  # Eq. (2.28), written out here
    Am, Bm, Cm = (np.asarray(m, dtype=float) for m in (model.A, model.B, model.C))
    n1 = Am.shape[0]
    A = np.zeros((n1 + 1, n1 + 1))
    A[:n1, :n1] = Am
    A[n1, :n1] = (Cm @ Am)[0]
    A[n1, n1] = 1.0
    B = np.concatenate([Bm[:, 0], (Cm @ Bm)[0]])
    C = np.zeros(n1 + 1)
    C[-1] = 1.0
    return A, B, C


def _simulate_outputs(A, B, C, x, dU, np_):
    """y(k+1..k+Np) by stepping the augmented model with the moves dU, then zero moves."""
    out = []
    for i in range(np_):
        x = A @ x + B * (dU[i] if i < len(dU) else 0.0)
        out.append(C @ x)
    return np.array(out)


def _plain_matrices(A, B, C, np_, nc):
    n = A.shape[0]
    F = np.array([_simulate_outputs(A, B, C, e, [], np_) for e in np.eye(n)]).T
    Phi = np.array([_simulate_outputs(A, B, C, np.zeros(n), np.eye(nc)[j], np_)
                    for j in range(nc)]).T
    return F, Phi


def _plain_first_move(H, f, lo, hi):
    """min 0.5 z'Hz + f'z with lo <= z0 <= hi: the unconstrained minimiser, or z0 on the
    violated bound and the rest from the reduced linear system (KKT)."""
    z = np.linalg.solve(H, -f)
    if lo <= z[0] <= hi:
        return z
    z0 = min(max(z[0], lo), hi)
    rest = np.linalg.solve(H[1:, 1:], -(f[1:] + H[1:, 0] * z0))
    return np.concatenate([[z0], rest])


class _PlainMpc:
    def __init__(self, mpc: IntegralMpc, model, cfg: MpcConfig, lim: AxisLimits):
        self.A, self.B, self.C = _augmented(model)
        self.F, self.Phi = _plain_matrices(self.A, self.B, self.C, cfg.np_, cfg.nc)
        self.K = np.asarray(mpc.K, dtype=float)[:, 0]  # the design of K is not under test
        self.cfg, self.lim = cfg, lim
        self.x = np.array(mpc.x_hat, dtype=float)
        self.u_prev = mpc.u_prev

    def step(self, y: float, rs: np.ndarray) -> tuple[float, np.ndarray]:
        cfg, lim = self.cfg, self.lim
        H = self.Phi.T @ self.Phi + cfg.r_w * np.eye(cfg.nc)  # Eq. (2.33), J halved
        f = -self.Phi.T @ (rs - self.F @ self.x)
        lo = max(lim.du_min, lim.u_min - self.u_prev)
        hi = min(lim.du_max, lim.u_max - self.u_prev)
        if lim.y_max is None:
            z = _plain_first_move(H, f, lo, hi)
        else:  # soft output band on y(k+1), slack v last (Eq. 2.35): a cold DAQP solve
            nz = cfg.nc + 1
            He = np.zeros((nz, nz))
            He[:-1, :-1] = H
            He[-1, -1] = lim.slack_weight
            fe = np.concatenate([f, [0.0]])
            y1 = self.F[0] @ self.x
            rows = [np.eye(nz)[0], -np.eye(nz)[0],
                    np.concatenate([self.Phi[0], [-1.0]]), np.concatenate([-self.Phi[0], [-1.0]])]
            b = [hi, -lo, lim.y_max - y1, y1 - lim.y_min]
            z, _, flag, _ = daqp.solve(He, fe, np.array(rows), np.array(b),
                                       np.full(4, -1e30), primal_tol=1e-12)
            assert flag > 0
            z = np.asarray(z)
        du = min(max(z[0], lim.du_min), lim.du_max)
        u = min(max(self.u_prev + du, lim.u_min), lim.u_max)
        du = u - self.u_prev
        predicted = self.F @ self.x + self.Phi @ z[: cfg.nc]
        self.x = self.A @ self.x + self.B * du + self.K * (y - self.C @ self.x)  # Eq. (2.52)
        self.u_prev = u
        return u, predicted


@pytest.mark.parametrize(
    "axis, lag_s, lim",
    [
        ("north", 0.1, default_limits("north")),
        ("alt", 0.067, default_limits("alt")),
        ("north", 0.0, AxisLimits(-0.03, 0.03, -0.06, 0.06, y_min=0.8, y_max=1.2,
                                   slack_weight=1e4)),
    ],
)
def test_mpc_steps_equal_plain_numpy_solve(axis: str, lag_s: float, lim: AxisLimits) -> None:
    cfg = MpcConfig(np_=40 if axis == "alt" else 80, nc=4 if axis == "alt" else 6,
                    r_w=0.01 if axis == "alt" else 500.0)
    model = axis_discrete(axis, 1.4, cfg.ts_s, lag_s=lag_s)  # type: ignore[arg-type]
    mpc = IntegralMpc(axis, model, cfg, lim)  # type: ignore[arg-type]
    assert mpc.solver_name == "closed-form"
    plain = _PlainMpc(mpc, model, cfg, lim)
    rng = np.random.default_rng(7)
    x = np.zeros(model.A.shape[0])
    worst_u = worst_pred = 0.0
    n_clipped = 0
    for k in range(300):
        sp = 1.0 if (k // 60) % 2 == 0 else 0.0
        # every third block a trajectory (a take-off ramp) instead of a constant set-point
        traj = np.minimum(sp, 0.01 * np.arange(1, 81) + 0.3) if (k // 60) % 3 == 2 else None
        ref = AxisReference(sp, traj)
        rs = (np.full(cfg.np_, sp) if traj is None else traj[: cfg.np_])
        y = float(model.C[0] @ x) + rng.normal(0.0, 0.002)
        cmd = mpc.update(k * cfg.ts_s, y, ref)
        u_ref, pred_ref = plain.step(y, rs)
        worst_u = max(worst_u, abs(cmd.u - u_ref))
        assert cmd.predicted is not None
        worst_pred = max(worst_pred, float(np.max(np.abs(cmd.predicted - pred_ref))))
        n_clipped += abs(cmd.u) >= lim.u_max - 1e-12 or abs(cmd.du) >= lim.du_max - 1e-12
        x = model.A @ x + model.B[:, 0] * cmd.u
    assert worst_u <= 1e-9
    assert worst_pred <= 1e-7
    assert np.allclose(mpc.x_hat, plain.x, rtol=0.0, atol=1e-9)
    if axis == "north":
        assert n_clipped > 10  # the bounds were active: the clipped branch was exercised


def test_lazy_horizon_equals_eager_and_simulation() -> None:
    cfg = MpcConfig(np_=80, nc=6, r_w=500.0)
    model = axis_discrete("east", 1.4, cfg.ts_s, lag_s=0.1)
    eager = IntegralMpc("east", model, cfg, default_limits("east"))
    lazy = IntegralMpc("east", model, cfg, default_limits("east"))
    lazy.predict_horizon = False
    assert lazy.predicted_horizon() is None  # no step yet
    A, B, C = _augmented(model)
    for k in range(40):
        ref = AxisReference(0.5)
        x_before = np.array(lazy.x_hat)
        ce = eager.update(k * 0.05, 0.01 * k, ref)
        cl = lazy.update(k * 0.05, 0.01 * k, ref)
        assert cl.predicted is None
        assert cl.u == ce.u
        ph = lazy.predicted_horizon()
        assert ph is not None and ce.predicted is not None
        assert np.array_equal(ph, ce.predicted)
        assert lazy.last_solution is not None
        sim = _simulate_outputs(A, B, C, x_before, lazy.last_solution.du[:6], 80)
        assert np.max(np.abs(ph - sim)) <= 1e-9


def test_efficient_lazy_horizon_equals_eager() -> None:
    from onboard.control.config import EfficientMpcConfig
    from onboard.control.efficient import EfficientMpc

    cfg = EfficientMpcConfig()
    model = axis_discrete("north", 1.4, cfg.ts_s)
    eager = EfficientMpc("north", model, cfg, default_limits("north"))
    lazy = EfficientMpc("north", model, cfg, default_limits("north"))
    lazy.predict_horizon = False
    for k in range(30):
        ce = eager.update(k * cfg.ts_s, 0.02 * k, AxisReference(1.0))
        cl = lazy.update(k * cfg.ts_s, 0.02 * k, AxisReference(1.0))
        assert cl.predicted is None and ce.predicted is not None and cl.u == ce.u
        pred = lazy.predicted_horizon()
        assert pred is not None and np.array_equal(pred, ce.predicted)


def _recorded_qps(cfg: MpcConfig, lim: AxisLimits, steps: int = 120):
    model = axis_discrete("north", 1.4, cfg.ts_s)
    mpc = IntegralMpc("north", model, cfg, lim)
    rng = np.random.default_rng(3)
    x = np.zeros(2)
    qps = []
    for k in range(steps):
        ref = AxisReference(1.0 if (k // 40) % 2 == 0 else -1.0)
        H, f, A, b = mpc.build_qp(mpc.x_hat, mpc.u_prev, ref)
        qps.append((H, f.copy(), A, b.copy()))
        cmd = mpc.update(k * cfg.ts_s, float(x[0]) + rng.normal(0, 0.002), ref)
        x = model.A @ x + model.B[:, 0] * cmd.u
    return qps


@pytest.mark.parametrize("name", ["closed-form", "daqp", "hildreth", "osqp"])
def test_solver_cached_call_equals_checked_call(name: str) -> None:
    """The same QP sequence through the per-step path (cached H, A objects) and through the
    full checks (fresh copies every call, so nothing is identical): the same answers."""
    lim = AxisLimits(-0.03, 0.03, -0.06, 0.06, y_min=-0.9, y_max=0.9, slack_weight=1e4)
    qps = _recorded_qps(MpcConfig(np_=80, nc=6, r_w=500.0), lim)
    fast, slow = make_solver(name), make_solver(name)
    tol = 1e-7 if name == "osqp" else 1e-12
    for H, f, A, b in qps:
        a = fast.solve(H, f, A, b)
        c = slow.solve(H.copy(), f.tolist(), A.copy(), b.tolist())
        assert a.status == c.status
        assert np.max(np.abs(a.du - c.du)) <= tol
        if name == "closed-form":
            assert a.active_set == c.active_set


def test_closed_form_bad_and_extreme_input() -> None:
    H = np.diag([2.0, 3.0])
    A = np.array([[1.0, 0.0], [-1.0, 0.0]])
    s = ClosedFormSolver()
    ok = s.solve(H, np.array([-4.0, 0.0]), A, np.array([1.0, 1.0]))
    assert ok.status == "optimal" and ok.du[0] == pytest.approx(1.0) and ok.active_set == (0,)
    # per-step path (same H, A objects) with NaN in f or inf in b: error, zeros, never NaN
    bad = s.solve(H, np.array([np.nan, 0.0]), A, np.array([1.0, 1.0]))
    assert bad.status == "error" and np.array_equal(bad.du, np.zeros(2))
    bad = s.solve(H, np.array([-4.0, 0.0]), A, np.array([np.inf, 1.0]))
    assert bad.status == "error"
    # finite but overflowing sums are not mistaken for non-finite input
    big = s.solve(H, np.array([-1e308, -1e308]), A, np.array([1e308, 1e308]))
    assert big.status == "optimal" and big.du[0] == pytest.approx(0.5e308)  # -f0 / H00
    with pytest.raises(ValueError, match="b has"):
        s.solve(H, np.array([-4.0, 0.0]), A, np.array([1.0, 1.0, 1.0]))


def test_all_finite_matches_numpy() -> None:
    rng = np.random.default_rng(5)
    cases = [np.array([1e308, 1e308]), np.array([np.inf, -np.inf]), np.array([np.nan]),
             np.array([]), np.array([-np.inf, 1.0])] + [rng.normal(size=6) for _ in range(5)]
    for x in cases:
        assert all_finite(x) == bool(np.all(np.isfinite(x)))
