"""The exact scalar-input solver (constraints on x_0 and one slack only); the contract is in
:mod:`onboard.control.qp`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from onboard.control.qp_base import _Factored, _SetupCache, all_finite
from onboard.control.types import FloatArray, Solution


class ClosedFormSolver(_SetupCache):
    """Exact solution when every constraint row involves only x_0 (and an optional slack).

    Structure (the scalar-input MPC with constraints on the first move only, section 4.2.2):
    hard rows ``a_i x_0 <= b_i``; optionally soft rows ``a_i x_0 + c_i v <= b_i`` (c_i < 0)
    where v is the last decision variable, decoupled in H (H[v, :v] = 0).

    Proof. Write x = (x_0, z) for the non-slack variables. Minimising the convex quadratic
    q(x_0, z) = 0.5 x'H x + f'x over the unconstrained z leaves the scalar convex quadratic
    g(x_0) = 0.5 h (x_0 - x_0*)^2 + const, where x_0* = (-H^-1 f)_0 is the first component
    of the unconstrained minimiser and h = 1/(H^-1)_00 > 0 is the Schur complement. The
    minimising z for a given x_0 is affine: x(x_0) = x_unc + H^-1 e_0 (x_0 - x_0*)/(H^-1)_00.
    Without a slack the problem is min g(x_0) over the interval [lo, hi] from the hard rows,
    whose minimiser is the clip of x_0* to [lo, hi] (a convex parabola is monotone on each
    side of its vertex). With a slack of cost 0.5 w v^2 + f_v v the optimal v for a given x_0
    is max(m(x_0), -f_v/w), m(x_0) = max_i (a_i x_0 - b_i)/(-c_i), so the reduced problem is
    min phi(x_0) = g(x_0) + 0.5 w max(0, m(x_0) + f_v/w)^2 on [lo, hi], phi convex and
    piecewise quadratic; its minimiser is a stationary point of one piece, a breakpoint or
    an end of [lo, hi], and all of those are enumerated and compared, so the answer is exact.
    Empty [lo, hi] (contradictory hard bounds) is reported as ``"infeasible"``.
    """

    name = "closed-form"

    def __init__(self) -> None:
        super().__init__()

    def _setup(self, H: FloatArray, A: FloatArray) -> None:
        n = H.shape[0]
        slack = (
            n >= 2
            and A.shape[0] > 0
            and bool(np.any(A[:, -1] != 0.0))
            and bool(np.all(H[-1, :-1] == 0.0))
            and bool(np.all(A[:, 1:-1] == 0.0))
        )
        nn = n - 1 if slack else n
        if A.shape[0] and np.any(A[:, 1:nn] != 0.0):
            raise ValueError(
                "closed-form solver needs every constraint row to involve x_0 only "
                "(scalar input, constraints on the first move only)"
            )
        if slack and np.any(A[:, -1] > 0.0):
            raise ValueError("closed-form solver: slack coefficients must be <= 0")
        fac = _Factored(H[:nn, :nn])
        self._Hinv = fac.Hinv
        self._col0 = fac.Hinv[:, 0] / fac.Hinv[0, 0]
        self._h = 1.0 / fac.Hinv[0, 0]
        self._nn = nn
        self._slack = slack
        self._w = float(H[-1, -1]) if slack else 0.0
        if slack and not self._w > 0:
            raise ValueError("closed-form solver: slack weight H[v, v] must be > 0")
        # Per-step work is one mat-vec, G f = the unconstrained minimiser (x_unc, and the free
        # slack -f_v / w), and plain-float arithmetic on the few constraint rows.
        G = np.zeros((n, n))
        G[:nn, :nn] = -fac.Hinv
        if slack:
            G[-1, -1] = -1.0 / self._w
        self._G = G
        col0 = np.zeros(n)
        col0[:nn] = self._col0
        self._col0_full = col0
        a = A[:, 0].copy()
        c = A[:, -1].copy() if slack else np.zeros(A.shape[0])
        self._hard = np.flatnonzero(c == 0.0)
        self._soft = np.flatnonzero(c < 0.0)
        self._a_hard = a[self._hard].tolist()
        self._hard_rows = list(zip(self._hard.tolist(), self._a_hard, strict=True))
        self._alpha = (a[self._soft] / -c[self._soft]).tolist()
        self._csoft = (-c[self._soft]).tolist()
        self._soft_rows = list(zip(self._soft.tolist(), self._csoft, strict=True))
        self._rows_ac = list(zip(a.tolist(), c.tolist(), strict=True))  # row i: a_i x_0 + c_i v
        self._H, self._A = H, A

    def solve(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> Solution:
        t0 = time.perf_counter()
        f, b = self._sync(H, f, A, b)
        bl = b.tolist()
        if not (all_finite(f) and (math.isfinite(sum(bl)) or all(map(math.isfinite, bl)))):
            return Solution(np.zeros_like(f), "error", 0, time.perf_counter() - t0)
        full_unc = self._G @ f  # x_unc = -H^-1 f, slack (if any) at its free value -f_v / w
        x0s = float(full_unc[0])
        lo, hi = -math.inf, math.inf
        for i, ai in self._hard_rows:
            if ai > 0.0:
                q = bl[i] / ai
                if q < hi:
                    hi = q
            elif ai < 0.0:
                q = bl[i] / ai
                if q > lo:
                    lo = q
            elif bl[i] < 0.0:
                return Solution(full_unc, "infeasible", 0, time.perf_counter() - t0)
        if lo > hi + 1e-12 * (1.0 + abs(lo) + abs(hi)):
            return Solution(full_unc, "infeasible", 0, time.perf_counter() - t0)
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        al = self._alpha
        if not self._slack or not al:
            x0 = min(max(x0s, lo), hi)
            v = 0.0
            cands = 1
        else:
            w = self._w
            vfree = -float(f[-1]) / w
            be = [bl[i] / ci + vfree for i, ci in self._soft_rows]
            h = self._h
            na = len(al)

            def phi(x: float) -> float:
                mm = max(al[j] * x - be[j] for j in range(na))
                e = mm if mm > 0.0 else 0.0
                return 0.5 * h * (x - x0s) ** 2 + 0.5 * w * e * e

            pts = [x0s, lo, hi]
            for j in range(na):
                pts.append((h * x0s + w * al[j] * be[j]) / (h + w * al[j] ** 2))
                if al[j] != 0.0:
                    pts.append(be[j] / al[j])
                for k in range(j + 1, na):
                    if al[j] != al[k]:
                        pts.append((be[j] - be[k]) / (al[j] - al[k]))
            best_x, best = 0.0, math.inf
            for p in pts:
                if not math.isfinite(p):
                    continue
                p = min(max(p, lo), hi)
                val = phi(p)
                if val < best:
                    best, best_x = val, p
            x0 = best_x
            mm = max(al[j] * x0 - be[j] for j in range(na))
            v = max(mm, 0.0) + vfree
            cands = len(pts)
        # x(x_0) = x_unc + H^-1 e_0 (x_0 - x_0*) / (H^-1)_00 (see the class docstring)
        x = full_unc if x0 == x0s else full_unc + self._col0_full * (x0 - x0s)
        if self._slack:
            x[-1] = v if al else -float(f[-1]) / self._w
        # active rows, |b - A x| <= 1e-9 (1 + |b|) as in _active, on the two non-zero columns
        xa, xv = float(x[0]), float(x[-1])
        act = tuple(
            i for i, (ai, ci) in enumerate(self._rows_ac)
            if abs(bl[i] - (ai * xa + ci * xv)) <= 1e-9 * (1.0 + abs(bl[i]))
        )
        return Solution(x, "optimal", cands, time.perf_counter() - t0, act)
