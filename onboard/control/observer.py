"""Observers for the MPCs, thesis section 2.3.4.

* :func:`augment` - the augmented model with an embedded integrator, Eq. (2.28).
* :func:`kalman_gain_iterative` - the Riccati iteration of Eq. (2.48), with the alpha-circle
  transformation of Eq. (2.49)-(2.51) (A/alpha, C/alpha).
* :func:`kalman_gain_dare` - the same gain from the discrete algebraic Riccati equation
  (``onboard.control.linalg.solve_discrete_are``, numpy).
* :func:`pole_placement_gain` - single-output pole placement on the dual system.

The gains are for the predictor form x(k+1) = A x + B u + K (y - C x), Eq. (2.42)/(2.52),
so the error obeys e(k+1) = (A - K C) e(k), Eq. (2.43).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from onboard.control.linalg import solve_discrete_are
from onboard.control.types import DiscreteModel, FloatArray


def augment(model: DiscreteModel) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Augmented model of Eq. (2.28), state [dx_m(k); y(k)], input du(k).

    Parameters
    ----------
    model : DiscreteModel
        Plant x_m(k+1) = A_m x_m + B_m u, y = C_m x_m (n1 states, p inputs, q outputs).

    Returns
    -------
    A, B, C : ndarray
        (n1+q, n1+q), (n1+q, p), (q, n1+q).
    """
    Am = np.atleast_2d(np.asarray(model.A, dtype=float))
    Bm = np.atleast_2d(np.asarray(model.B, dtype=float))
    Cm = np.atleast_2d(np.asarray(model.C, dtype=float))
    n1 = Am.shape[0]
    q = Cm.shape[0]
    p = Bm.shape[1]
    if Am.shape != (n1, n1) or Bm.shape[0] != n1 or Cm.shape[1] != n1:
        raise ValueError(
            f"inconsistent model shapes A {Am.shape}, B {Bm.shape}, C {Cm.shape}"
        )
    A = np.zeros((n1 + q, n1 + q))
    A[:n1, :n1] = Am
    A[n1:, :n1] = Cm @ Am  # Eq. (2.27)
    A[n1:, n1:] = np.eye(q)
    B = np.zeros((n1 + q, p))
    B[:n1] = Bm
    B[n1:] = Cm @ Bm
    C = np.zeros((q, n1 + q))
    C[:, n1:] = np.eye(q)
    return A, B, C


def _check_qr(A: FloatArray, C: FloatArray, Q: FloatArray, R: FloatArray, alpha: float) -> None:
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got {A.shape}")
    if C.ndim != 2 or C.shape[1] != n:
        raise ValueError(f"C must be (q, {n}), got {C.shape}")
    if Q.shape != (n, n):
        raise ValueError(f"Q must be ({n}, {n}), got {Q.shape}")
    q = C.shape[0]
    if R.shape != (q, q):
        raise ValueError(f"R must be ({q}, {q}), got {R.shape}")
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    if not np.all(np.isfinite(Q)) or not np.all(np.isfinite(R)):
        raise ValueError("Q and R must be finite")
    if np.min(np.linalg.eigvalsh(0.5 * (R + R.T))) <= 0:
        raise ValueError("R must be positive definite")


def kalman_gain_iterative(
    A: FloatArray,
    C: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    alpha: float = 1.0,
    P0: FloatArray | None = None,
    tol: float = 1e-13,
    max_iter: int = 100_000,
) -> FloatArray:
    """Steady-state observer gain by the Riccati iteration of Eq. (2.48).

    With ``alpha < 1`` the iteration runs on A/alpha and C/alpha, Eq. (2.50), so the poles of
    A - K C lie inside the circle of radius alpha, Eq. (2.51).

    Parameters
    ----------
    A : ndarray (n, n)
    C : ndarray (q, n)
    Q : ndarray (n, n)
        Process-noise covariance Theta (state units^2), positive semi-definite.
    R : ndarray (q, q)
        Measurement-noise covariance Gamma (output units^2), positive definite.
    alpha : float
        Pole radius in (0, 1].
    P0 : ndarray, optional
        Initial covariance P(0) (default: Q).
    tol : float
        Stop when the relative change of P is below ``tol``.
    max_iter : int
        Iteration cap; exceeding it raises RuntimeError.

    Returns
    -------
    K : ndarray (n, q)
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    _check_qr(A, C, Q, R, alpha)
    At = A / alpha  # Eq. (2.50): transformed pair
    Ct = C / alpha
    P = Q.copy() if P0 is None else np.array(P0, dtype=float)
    for _ in range(max_iter):
        S = R + Ct @ P @ Ct.T
        G = np.linalg.solve(S, Ct @ P).T  # P C' S^-1
        P_next = At @ (P - G @ Ct @ P) @ At.T + Q  # Eq. (2.48), P(i+1)
        P_next = 0.5 * (P_next + P_next.T)
        change = np.max(np.abs(P_next - P))
        P = P_next
        if change <= tol * max(1.0, np.max(np.abs(P))):
            break
    else:
        raise RuntimeError(f"Riccati iteration did not converge in {max_iter} iterations")
    S = R + Ct @ P @ Ct.T
    return At @ P @ Ct.T @ np.linalg.inv(S)  # Eq. (2.48), K(inf)


def kalman_gain_dare(
    A: FloatArray, C: FloatArray, Q: FloatArray, R: FloatArray, alpha: float = 1.0
) -> FloatArray:
    """Steady-state observer gain from the discrete algebraic Riccati equation.

    Same problem as :func:`kalman_gain_iterative` (alpha transformation of Eq. 2.49-2.51),
    solved by :func:`onboard.control.linalg.solve_discrete_are` (numpy) on the dual pair
    (A'/alpha, C'/alpha).

    Parameters and return as in :func:`kalman_gain_iterative`.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    _check_qr(A, C, Q, R, alpha)
    At = A / alpha
    Ct = C / alpha
    P = solve_discrete_are(At.T, Ct.T, Q, R)
    S = R + Ct @ P @ Ct.T
    return At @ P @ Ct.T @ np.linalg.inv(S)


def pole_placement_gain(A: FloatArray, C: FloatArray, poles: ArrayLike) -> FloatArray:
    """Observer gain placing eig(A - K C) at ``poles`` (single output), section 2.3.4.

    Uses :func:`scipy.signal.place_poles` on the dual (A', C').

    Parameters
    ----------
    A : ndarray (n, n)
    C : ndarray (1, n)
    poles : array of n complex
        Desired observer poles (closed under conjugation; |p| < 1 for a stable observer).

    Returns
    -------
    K : ndarray (n, 1)
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    poles = np.atleast_1d(np.asarray(poles))
    n = A.shape[0]
    if C.shape != (1, n):
        raise ValueError(f"pole placement needs a single output: C must be (1, {n}), got {C.shape}")
    if poles.shape != (n,):
        raise ValueError(f"need {n} poles, got {poles.shape[0]}")
    obs = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(n)])
    if np.linalg.matrix_rank(obs) < n:
        raise ValueError("(A, C) is not observable, Eq. (2.46)")
    import scipy.signal  # only here: importing it costs ~0.7 s of the autopilot's start-up

    res = scipy.signal.place_poles(A.T, C.T, poles)
    return np.asarray(res.gain_matrix).T.copy()
