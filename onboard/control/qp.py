"""QP solvers behind one interface: min 0.5 x'Hx + f'x  s.t.  A x <= b.

Every solver is an :class:`onboard.control.types.QpSolver`, chosen by name with
:func:`make_solver`:

* ``"hildreth"`` - Hildreth's procedure on the dual, Eq. (B.15)-(B.21): coordinate descent
  on lambda >= 0 with the dual matrix P = A H^-1 A' and H^-1 precomputed, warm-started from
  the previous multipliers, with a *relative* stopping rule (largest multiplier change below
  ``rel_tol`` times the largest multiplier) and an iteration cap reported as ``"max_iter"``.
* ``"osqp"`` - OSQP set up once per (H, A), then ``update(q, u)`` + warm start; eps 1e-9 and
  solution polishing on (OSQP's default tolerances leave percent-level errors here).
* ``"daqp"`` - the DAQP dual active-set solver, workspace set up once per (H, A) and
  warm-started from the previous active set.
* ``"closed-form"`` - exact, only for problems whose every constraint row involves x_0 alone
  (plus, optionally, one slack variable as last decision variable): the scalar-input,
  first-move-only MPC. See :class:`ClosedFormSolver` for the proof.

A solver caches its factorisations for the (H, A) it last saw: the same array objects (or
equal contents) reuse them, so per step only f and b change.

Failure policy (all solvers): the status is ``"infeasible"`` or ``"error"`` and ``du`` is the
*unconstrained* minimiser -H^-1 f (zeros if that is not finite); it is never NaN. The
controller then applies its hard-bound fallback (``IntegralMpc`` clips the first move into the
hard u/du interval). ``"max_iter"`` returns the best iterate.

``solve_time_s`` is measured with ``time.perf_counter``: it is reported, never used for logic.
"""

from __future__ import annotations

import math
import time
from typing import cast

import daqp
import numpy as np

from onboard.control.types import FloatArray, QpSolver, Solution
from qball_common.constants import SOLVERS, SolverName

SOLVER_NAMES: tuple[SolverName, ...] = tuple(s for s in SOLVERS if s != "auto")  # the real ones
_DAQP_INF = 1e30


def _as_arrays(
    H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    H = np.asarray(H, dtype=float)
    f = np.asarray(f, dtype=float).reshape(-1)
    n = f.shape[0]
    A = np.asarray(A, dtype=float).reshape(-1, n) if np.size(A) else np.zeros((0, n))
    b = np.asarray(b, dtype=float).reshape(-1)
    if H.shape != (n, n):
        raise ValueError(f"H must be ({n}, {n}), got {H.shape}")
    if A.shape[0] != b.shape[0]:
        raise ValueError(f"A has {A.shape[0]} rows but b has {b.shape[0]} entries")
    return H, f, A, b


def _cached_call(
    ids: tuple[object, object] | None, H: object, f: object, A: object, b: object
) -> bool:
    """True when (H, A) are the very objects passed to the last checked call (``ids``) and
    f, b are float64 vectors of matching length: then the checks of :func:`_as_arrays` and the
    set-up are known to hold (the per-step call of a controller, which passes its cached H
    and A). Anything else goes through the full checks, as before."""
    return (
        ids is not None
        and H is ids[0]
        and A is ids[1]
        and type(f) is np.ndarray
        and type(b) is np.ndarray
        and f.dtype == np.float64
        and b.dtype == np.float64
        and f.shape == (H.shape[0],)  # type: ignore[attr-defined]
        and b.shape == (A.shape[0],)  # type: ignore[attr-defined]
    )


def all_finite(x: FloatArray) -> bool:
    """np.all(np.isfinite(x)) of a small vector, fast: a finite sum proves every entry finite
    (NaN and inf propagate through a sum); an overflowing sum falls back to the full check."""
    return math.isfinite(sum(x.tolist())) or bool(np.all(np.isfinite(x)))


def _same(cached: FloatArray | None, new: FloatArray) -> bool:
    if cached is None:
        return False
    if cached is new:
        return True
    return cached.shape == new.shape and bool(np.array_equal(cached, new))


def _finite_or_zero(x: FloatArray) -> FloatArray:
    return x if np.all(np.isfinite(x)) else np.zeros_like(x)


def _active(A: FloatArray, b: FloatArray, x: FloatArray, tol: float = 1e-9) -> tuple[int, ...]:
    if A.shape[0] == 0:
        return ()
    r = b - A @ x
    return tuple(int(i) for i in np.flatnonzero(np.abs(r) <= tol * (1.0 + np.abs(b))))


class _Factored:
    """H^-1 of a positive-definite H via Cholesky (raises ValueError if not definite)."""

    __slots__ = ("H", "Hinv")

    def __init__(self, H: FloatArray) -> None:
        if not np.all(np.isfinite(H)):
            raise ValueError("H must be finite")
        try:
            # H = L L' (numpy reads the lower triangle); H^-1 = L^-T L^-1
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError as exc:
            raise ValueError("H must be symmetric positive definite") from exc
        Linv = np.linalg.solve(L, np.eye(H.shape[0]))
        self.H = H
        self.Hinv = Linv.T @ Linv


class _SetupCache:
    """What every solver keeps of its last set-up: the checked (H, A) and the ids of the
    arrays passed to it (see :func:`_cached_call`); the subclass defines ``_setup``."""

    def __init__(self) -> None:
        self._H: FloatArray | None = None
        self._A: FloatArray | None = None
        self._ids: tuple[object, object] | None = None  # (H, A) as passed to the last set-up

    def _reuses(self, H: FloatArray, A: FloatArray) -> bool:
        """The checked (H, A) equal those of the last set-up."""
        return _same(self._H, H) and _same(self._A, A)

    def _checked(
        self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray
    ) -> tuple[bool, FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(fast, H, f, A, b)``: on the per-step call of a controller (``fast``) the
        arguments as given with the checked A of the set-up, else all through
        :func:`_as_arrays`."""
        if _cached_call(self._ids, H, f, A, b):
            return True, H, f, cast(FloatArray, self._A), b
        return (False, *_as_arrays(H, f, A, b))

    def _sync(
        self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Check the arguments and run ``_setup(H, A)`` unless (H, A) are those of the last
        set-up; returns the checked ``(f, b)``."""
        if not _cached_call(self._ids, H, f, A, b):
            ids = (H, A)
            H, f, A, b = _as_arrays(H, f, A, b)
            if not self._reuses(H, A):
                self._setup(H, A)  # type: ignore[attr-defined]
            self._ids = ids
        return f, b


def _trivial(
    H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray, t0: float
) -> Solution | None:
    """The answer without the solver, or None: no rows gives -H^-1 f, a non-finite f or b
    gives ``"error"`` (the failure policy of the module docstring)."""
    if A.shape[0] == 0:
        x = np.asarray(-np.linalg.solve(H, f), dtype=np.float64)
        return Solution(_finite_or_zero(x), "optimal", 0, time.perf_counter() - t0)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(b))):
        return Solution(np.zeros_like(f), "error", 0, time.perf_counter() - t0)
    return None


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


def make_solver(name: str) -> QpSolver:
    """A fresh solver by name, one of :data:`SOLVER_NAMES`."""
    if name == "hildreth":
        return HildrethSolver()
    if name == "osqp":
        return OsqpSolver()
    if name == "daqp":
        return DaqpSolver()
    if name == "closed-form":
        return ClosedFormSolver()
    raise ValueError(f"unknown solver {name!r}; choose one of {SOLVER_NAMES}")
