"""Hildreth's procedure on the dual, Eq. (B.15)-(B.21); the contract is in
:mod:`onboard.control.qp`.
"""

from __future__ import annotations

import time
from typing import cast

import numpy as np

from onboard.control.qp_base import _Factored, _finite_or_zero, _SetupCache
from onboard.control.types import FloatArray, Solution


class HildrethSolver(_SetupCache):
    """Hildreth's quadratic programming procedure, Eq. (B.19)-(B.21).

    Dual (B.16): min 0.5 l'P l + l'K, l >= 0, with P = A H^-1 A' and K = b + A H^-1 f;
    primal (B.21): x = -H^-1 (f + A' l). The dual gradient w = K + P l equals the primal
    slack b - A x, so complementarity and feasibility are read off w directly.

    Parameters
    ----------
    rel_tol : float
        Stop when max |l(m+1) - l(m)| <= rel_tol * max(max l, 1e-300) over a sweep and no
        inactive row is violated by more than ``feas_tol`` (relative to 1 + |b|).
    max_iter : int
        Cap on full sweeps; reaching it gives status ``"max_iter"`` with the last iterate
        (which may violate rows: the controller clips the move). Diverging multipliers
        (> 1e12) give ``"infeasible"``.
    polish_every : int
        Every this many sweeps without convergence, try an exact dual solve on the current
        positive multipliers (accepted only if it satisfies the KKT conditions). Plain
        coordinate descent is very slow on the correlated rows of full-horizon output
        constraints; this keeps it exact there.
    """

    name = "hildreth"

    def __init__(
        self,
        rel_tol: float = 1e-13,
        feas_tol: float = 1e-12,
        max_iter: int = 5000,
        polish_every: int = 10,
    ):
        if not rel_tol > 0 or not feas_tol > 0 or max_iter < 1 or polish_every < 1:
            raise ValueError("rel_tol, feas_tol must be > 0; max_iter, polish_every >= 1")
        self.polish_every = polish_every
        self.rel_tol = rel_tol
        self.feas_tol = feas_tol
        self.max_iter = max_iter
        super().__init__()
        self._lam = np.zeros(0)

    def _setup(self, H: FloatArray, A: FloatArray) -> None:
        fac = _Factored(H)
        self._Hinv = fac.Hinv
        self._HinvAt = fac.Hinv @ A.T
        self._P = np.ascontiguousarray(A @ self._HinvAt)
        self._d = np.diag(self._P).copy()
        if A.shape[0] and np.any(self._d <= 0):
            raise ValueError("every constraint row of A must be non-zero")
        self._rows = [self._P[i] for i in range(A.shape[0])]
        self._H, self._A = H, A
        self._lam = np.zeros(A.shape[0])

    def _polish(
        self, K: FloatArray, lam: FloatArray, w: FloatArray, feas: FloatArray
    ) -> tuple[FloatArray, FloatArray] | None:
        """Exact dual solve on a guessed active set: P_aa l_a = -K_a; accepted only if
        l_a >= 0 and every row is then satisfied, i.e. the KKT conditions hold.

        Guesses: rows with a positive multiplier and (near-)zero slack, then all rows with
        a positive multiplier. Coordinate descent crawls when two rows are (nearly)
        parallel, e.g. the u and du bounds of the first move; the guess fixes that.
        """
        pos = lam > 0.0
        tight = pos & (w <= 1e-7 * (1.0 + np.abs(K)))
        tol = 1e3 * feas  # round-off of the dense solve, still far below 1e-9
        for guess in (tight, pos):
            act = np.flatnonzero(guess)
            for _ in range(3):
                if act.size == 0:
                    break
                la = np.linalg.lstsq(self._P[np.ix_(act, act)], -K[act], rcond=None)[0]
                neg = la < -1e-12 * max(1.0, float(np.max(np.abs(la))))
                if np.any(neg):
                    act = act[~neg]  # drop rows that want a negative multiplier, retry
                    continue
                la = np.maximum(la, 0.0)
                w_new = K + self._P[:, act] @ la
                if np.all(w_new >= -tol):
                    out = np.zeros_like(lam)
                    out[act] = la
                    return out, w_new
                break
        return None

    def solve(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> Solution:
        t0 = time.perf_counter()
        f, b = self._sync(H, f, A, b)
        A = cast(FloatArray, self._A)  # the checked A of the set-up
        x_unc = -(self._Hinv @ f)
        m = A.shape[0]
        if m == 0:
            return Solution(_finite_or_zero(x_unc), "optimal", 0, time.perf_counter() - t0)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(b))):
            return Solution(np.zeros_like(f), "error", 0, time.perf_counter() - t0)
        K = b - A @ x_unc  # (B.15): K = gamma + M G^-1 g, sign-adapted to A x <= b
        feas = self.feas_tol * (1.0 + np.abs(b))
        if np.all(K >= -feas):
            self._lam[:] = 0.0
            return Solution(x_unc, "optimal", 0, time.perf_counter() - t0)
        lam = self._lam
        w = K + self._P @ lam
        d = self._d
        rows = self._rows
        it = 0
        status = "max_iter"
        while it < self.max_iter:
            # rows that can move: positive multipliers or violated constraints
            cand = np.flatnonzero((lam > 0.0) | (w < 0.0)).tolist()
            converged = False
            while it < self.max_iter:
                it += 1
                big = 0.0
                for i in cand:
                    li = lam[i]
                    new = li - w[i] / d[i]  # (B.20)
                    if new < 0.0:  # (B.19)
                        new = 0.0
                    dl = new - li
                    if dl != 0.0:
                        lam[i] = new
                        w += dl * rows[i]
                        if abs(dl) > big:
                            big = abs(dl)
                lmax = float(lam.max())
                if big <= self.rel_tol * max(lmax, 1e-300):
                    converged = True
                    break
                if lmax > 1e12 or it % self.polish_every == 0:
                    break
            lmax = float(lam.max())
            if lmax > 1e12:  # multipliers diverge: the dual is unbounded
                status = "infeasible"
                break
            if lmax > 1e6 and float(b @ lam) < 0.0:
                # Farkas: any feasible x has b'l >= (A'l)'x >= -|A'l|_1 |x|_inf, so
                # b'l < -|A'l|_1 X proves no feasible point within |x|_inf <= X
                big_x = 1e3 * (1.0 + float(np.abs(x_unc).max()))
                if float(b @ lam) < -float(np.abs(A.T @ lam).sum()) * big_x:
                    status = "infeasible"
                    break
            if converged and np.all(w >= -feas):
                status = "optimal"
                break
            if it >= self.polish_every:
                pol = self._polish(K, lam, w, feas)
                if pol is not None:
                    lam, w = pol
                    status = "optimal"
                    break
        self._lam = lam
        x = x_unc - self._HinvAt @ lam  # (B.21)
        if status == "infeasible" or not np.all(np.isfinite(x)):
            self._lam = np.zeros(m)
            st = "infeasible" if status == "infeasible" else "error"
            return Solution(_finite_or_zero(x_unc), st, it, time.perf_counter() - t0)
        act = tuple(int(i) for i in np.flatnonzero(lam > 0.0))
        return Solution(x, status, it, time.perf_counter() - t0, act)
