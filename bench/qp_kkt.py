"""KKT residuals of a QP solution, in plain numpy (used by ``bench/mpc_solve.py``).

The QP is ``min 0.5 x' H x + f' x  s.t.  A x <= b`` (H symmetric positive definite). A pair
``(x, lam)`` is its unique optimum exactly when the four KKT conditions hold:

- primal feasibility   ``A x - b <= 0``
- stationarity         ``H x + f + A' lam = 0``
- dual feasibility     ``lam >= 0``
- complementarity      ``lam_i (A x - b)_i = 0`` for every row ``i``

:func:`kkt_residuals` measures how far a pair is from each, as a maximum over rows
(infinity norm), absolute and relative to the problem's scale, so that one stated tolerance
serves QPs of any size. It uses nothing but the QP data and the pair: no solver.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, slots=True)
class KktResiduals:
    """Worst violation of each KKT condition (infinity norms over rows).

    ``primal``, ``stationarity``, ``dual``, ``complementarity`` are absolute (units of b,
    of f, of lam, of lam * b); the ``*_rel`` fields divide each by ``max(1, scale)`` of the
    terms it is built from (see :func:`kkt_residuals`).
    """

    primal: float
    stationarity: float
    dual: float
    complementarity: float
    primal_rel: float
    stationarity_rel: float
    dual_rel: float
    complementarity_rel: float

    @property
    def worst_rel(self) -> float:
        """The largest of the four relative residuals."""
        return max(self.primal_rel, self.stationarity_rel, self.dual_rel,
                   self.complementarity_rel)


def _inf(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if v.size else 0.0


def kkt_residuals(H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                  x: np.ndarray, lam: np.ndarray) -> KktResiduals:
    """KKT residuals of ``(x, lam)`` for ``min 0.5 x'Hx + f'x s.t. A x <= b``.

    Parameters
    ----------
    H : (n, n) array
        Hessian (symmetric positive definite).
    f : (n,) array
        Linear cost.
    A : (m, n) array
        Constraint rows.
    b : (m,) array
        Upper bounds of ``A x``.
    x : (n,) array
        Candidate primal solution.
    lam : (m,) array
        Candidate multipliers of the rows of ``A`` (>= 0 at an optimum).

    Returns
    -------
    KktResiduals
        Absolute residuals, and relative ones: primal by ``max(1, |Ax|, |b|)``,
        stationarity by ``max(1, |Hx|, |f|, |A'lam|)``, dual by ``max(1, |lam|)``,
        complementarity by ``max(1, |lam| max(|Ax|, |b|))`` (infinity norms).
    """
    H, f, A, b, x, lam = (np.asarray(v, dtype=float) for v in (H, f, A, b, x, lam))
    if lam.shape != b.shape:
        raise ValueError(f"lam: shape {lam.shape} does not match b {b.shape}")
    ax = A @ x
    r = ax - b
    hx = H @ x
    atl = A.T @ lam
    primal = float(np.max(np.maximum(r, 0.0))) if r.size else 0.0
    stat = _inf(hx + f + atl)
    dual = float(np.max(np.maximum(-lam, 0.0))) if lam.size else 0.0
    comp = _inf(lam * r)
    s_row = max(1.0, _inf(ax), _inf(b))
    s_lam = max(1.0, _inf(lam))
    return KktResiduals(
        primal, stat, dual, comp,
        primal / s_row,
        stat / max(1.0, _inf(hx), _inf(f), _inf(atl)),
        dual / s_lam,
        comp / max(1.0, _inf(lam) * max(_inf(ax), _inf(b))),
    )
