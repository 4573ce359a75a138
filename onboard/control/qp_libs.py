"""The library QP solvers, OSQP (ADMM) and DAQP (dual active set), behind our interface
(:mod:`onboard.control.qp`).
"""

from __future__ import annotations

import time

import daqp
import numpy as np

from onboard.control.qp_base import _Factored, _finite_or_zero, _SetupCache, _trivial
from onboard.control.types import FloatArray, Solution

_DAQP_INF = 1e30


class OsqpSolver(_SetupCache):
    """OSQP (ADMM), set up once per (H, A), then ``update`` + warm start each step.

    Parameters
    ----------
    eps : float
        eps_abs = eps_rel (default 1e-9); polishing on, so the answer is exact when the
        active set is identified.
    max_iter : int
        ADMM iteration cap.
    """

    name = "osqp"

    def __init__(self, eps: float = 1e-9, max_iter: int = 50000):
        self.eps = eps
        self.max_iter = max_iter
        super().__init__()

    def _setup(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> None:
        # imported here, not at module level: osqp (and scipy.sparse, which it pulls in) cost
        # ~0.3 s of the autopilot's start-up and only this solver needs them
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._prob = osqp.OSQP()
        self._prob.setup(
            sp.csc_matrix(np.triu(H)),
            f,
            sp.csc_matrix(A),
            np.full(A.shape[0], -np.inf),
            b,
            eps_abs=self.eps,
            eps_rel=self.eps,
            polishing=True,
            polish_refine_iter=10,
            warm_starting=True,
            max_iter=self.max_iter,
            verbose=False,
        )
        self._fac = _Factored(H)
        self._H, self._A = H, A

    def solve(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> Solution:
        t0 = time.perf_counter()
        ids = (H, A)
        fast, H, f, A, b = self._checked(H, f, A, b)
        early = _trivial(H, f, A, b, t0)
        if early is not None:
            return early
        if fast or self._reuses(H, A):
            self._prob.update(q=f, u=b)
        else:
            self._setup(H, f, A, b)
        self._ids = ids
        res = self._prob.solve(raise_error=False)
        val = res.info.status_val
        its = int(res.info.iter)
        S = self._osqp.SolverStatus
        x_unc = _finite_or_zero(-(self._fac.Hinv @ f))
        if val in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return Solution(x_unc, "infeasible", its, time.perf_counter() - t0)
        x = np.asarray(res.x, dtype=float)
        if x.shape != f.shape or not np.all(np.isfinite(x)):
            return Solution(x_unc, "error", its, time.perf_counter() - t0)
        if val == S.OSQP_SOLVED:
            status = "optimal"
        elif val in (S.OSQP_MAX_ITER_REACHED, S.OSQP_SOLVED_INACCURATE, S.OSQP_TIME_LIMIT_REACHED):
            status = "max_iter"
        else:
            return Solution(x_unc, "error", its, time.perf_counter() - t0)
        y = np.asarray(res.y, dtype=float)
        act = tuple(int(i) for i in np.flatnonzero(y > 1e-12))
        return Solution(x.copy(), status, its, time.perf_counter() - t0, act)


class DaqpSolver(_SetupCache):
    """DAQP dual active-set solver: workspace set up once per (H, A), warm-started.

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance (default 1e-10).
    iter_limit : int
        Active-set iteration cap.
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-10, iter_limit: int = 2000):
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit
        super().__init__()

    def _setup(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> None:
        self._fac = _Factored(H)
        self._Hc = np.ascontiguousarray(H, dtype=float)
        self._Ac = np.ascontiguousarray(A, dtype=float)
        self._f = np.array(f, dtype=float)
        self._bu = np.array(b, dtype=float)
        self._bl = np.full(A.shape[0], -_DAQP_INF)
        self._model = daqp.Model()
        flag, _ = self._model.setup(self._Hc, self._f, self._Ac, self._bu, self._bl)
        if flag < 0:
            raise ValueError(f"DAQP setup failed with exit flag {flag}")
        self._model.settings = {"primal_tol": self.primal_tol, "iter_limit": self.iter_limit}
        self._H, self._A = H, A

    def solve(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> Solution:
        t0 = time.perf_counter()
        ids = (H, A)
        fast, H, f, A, b = self._checked(H, f, A, b)
        early = _trivial(H, f, A, b, t0)
        if early is not None:
            return early
        if fast or self._reuses(H, A):
            self._f[:] = f
            np.minimum(b, _DAQP_INF, out=self._bu)
            self._model.update(f=self._f, bupper=self._bu)
        else:
            self._setup(H, f, A, np.minimum(b, _DAQP_INF))
        self._ids = ids
        x, _, flag, info = self._model.solve()
        its = int(info["iterations"])
        x_unc = _finite_or_zero(-(self._fac.Hinv @ f))
        if flag == -1:
            return Solution(x_unc, "infeasible", its, time.perf_counter() - t0)
        if flag == -4:
            status = "max_iter"
        elif flag > 0:
            status = "optimal"
        else:
            return Solution(x_unc, "error", its, time.perf_counter() - t0)
        x = np.array(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return Solution(x_unc, "error", its, time.perf_counter() - t0)
        lam = np.asarray(info["lam"], dtype=float)
        act = tuple(int(i) for i in np.flatnonzero(np.abs(lam) > 0.0))
        return Solution(x, status, its, time.perf_counter() - t0, act)
