"""Dense linear algebra the controllers need at construction time, in pure numpy.

The autopilot builds its models and gains once at start-up; importing ``scipy.linalg`` for
that cost ~0.3 s of every start. These two functions replace it:

* :func:`expm` - the matrix exponential (the zero-order hold of Eq. (3.9)-(3.11) via the
  block matrix exponential), scaling and squaring with a [m/m] Pade approximant, m in
  {3, 5, 7, 9, 13}, chosen as in Higham (2005).
* :func:`solve_discrete_are` - the stabilising solution of the discrete algebraic Riccati
  equation (LQR gains, Appendix A; steady-state Kalman/observer gains, Eq. (2.48)), by the
  structure-preserving doubling algorithm (Chu, Fan and Lin, 2005).

Pure math: numpy only, no I/O.

References
----------
N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
SIAM J. Matrix Anal. Appl. 26(4), 1179-1193, 2005.

E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, "A structure-preserving doubling algorithm for
continuous-time algebraic Riccati equations", Linear Algebra Appl. 396, 55-80, 2005; and
E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, C.-S. Wang, "Structure-preserving algorithms for periodic
discrete-time algebraic Riccati equations", Int. J. Control 77(8), 767-788, 2004 (the
discrete-time doubling iteration used here).
"""

from __future__ import annotations

import math

import numpy as np

from onboard.control.types import FloatArray

__all__ = ["expm", "solve_discrete_are"]

# Higham (2005), Table 2.3: largest 1-norm for which the [m/m] Pade approximant of exp
# is accurate to unit roundoff (double precision).
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
          9: 2.097847961257068e0, 13: 5.371920351148152e0}
# largest n for which the DARE solution gets a Newton refinement (an n^2 x n^2 solve)
_REFINE_MAX_N = 24
# Pade numerator coefficients b_0..b_m (the denominator has the same ones with alternating sign)
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
        110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
         129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
         40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}


def _square_finite(name: str, M: object) -> FloatArray:
    try:
        X = np.asarray(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric matrix: {exc}") from exc
    if X.ndim != 2 or X.shape[0] != X.shape[1]:
        raise ValueError(f"{name} must be a square 2-D matrix, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return X


def _pade_uv(A: FloatArray, m: int) -> tuple[FloatArray, FloatArray]:
    """Odd part U and even part V of the [m/m] Pade numerator: r_m(A) = (V - U)^-1 (V + U)."""
    b = _PADE[m]
    n = A.shape[0]
    ident = np.eye(n)
    A2 = A @ A
    if m < 13:
        # powers A^0, A^2, ..., A^(m-1)
        pw = [ident, A2]
        for _ in range((m - 1) // 2 - 1):
            pw.append(pw[-1] @ A2)
        u = np.zeros_like(A)
        v = np.zeros_like(A)
        for k, P in enumerate(pw):
            u += b[2 * k + 1] * P
            v += b[2 * k] * P
        return A @ u, v
    # m = 13, Higham (2005) eq. (2.9): evaluated with A^2, A^4, A^6 only
    A4 = A2 @ A2
    A6 = A4 @ A2
    u = A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
    u = u + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * ident
    v = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
    v = v + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * ident
    return A @ u, v


def expm(M: FloatArray) -> FloatArray:
    """Matrix exponential exp(M) of a real square matrix.

    Method: scaling and squaring with a [m/m] Pade approximant (Higham 2005, Algorithm 2.3):
    the smallest m in {3, 5, 7, 9} whose bound theta_m covers the 1-norm of M, else m = 13
    with M scaled by 2^-s so that ||M 2^-s||_1 <= theta_13, then s squarings. Accurate to a
    few units of roundoff times the condition of the problem (matches ``scipy.linalg.expm``
    to ~1e-14 relative on well-conditioned matrices).

    Parameters
    ----------
    M : (n, n) array_like
        Real, finite (any units: it is the argument of exp, e.g. A ts_s of Eq. (3.9)-(3.11)).

    Returns
    -------
    E : (n, n) ndarray
        exp(M).

    Raises
    ------
    ValueError
        If ``M`` is not a finite square 2-D matrix.
    """
    A = _square_finite("M", M)
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 0))
    norm1 = float(np.max(np.sum(np.abs(A), axis=0)))
    s = 0
    for m in (3, 5, 7, 9):
        if norm1 <= _THETA[m]:
            break
    else:
        m = 13
        if norm1 > _THETA[13]:
            s = max(0, int(math.ceil(math.log2(norm1 / _THETA[13]))))
            A = A / 2.0**s
    U, V = _pade_uv(A, m)
    E = np.asarray(np.linalg.solve(V - U, V + U), dtype=np.float64)
    for _ in range(s):
        E = E @ E
    return E


def solve_discrete_are(
    A: FloatArray,
    B: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    *,
    rtol: float = 1e-14,
    max_iter: int = 100,
) -> FloatArray:
    """Stabilising solution X of the discrete algebraic Riccati equation

        A' X A - X - A' X B (R + B' X B)^-1 B' X A + Q = 0

    (the convention of ``scipy.linalg.solve_discrete_are``: the LQR of x(k+1) = A x + B u;
    the Kalman/observer gain of Eq. (2.48) is the dual call (A', C', Q, R)).

    Method: the structure-preserving doubling algorithm (SDA; Chu, Fan, Lin et al. 2004/2005)
    on X = Q + A' X (I + G X)^-1 A with G = B R^-1 B'. From A_0 = A, G_0 = G, H_0 = Q:

        W_k     = I + G_k H_k
        A_(k+1) = A_k W_k^-1 A_k
        G_(k+1) = G_k + A_k W_k^-1 G_k A_k'
        H_(k+1) = H_k + A_k' H_k W_k^-1 A_k

    H_k -> X quadratically when (A, B) is stabilisable and (A, Q) detectable (no closed-loop
    eigenvalue on the unit circle). Stops when the relative change of H_k is <= ``rtol``
    (plus one confirming iteration); then checks the Riccati residual and that A - B K has
    spectral radius < 1.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    Q : (n, n) array_like, symmetric positive semi-definite
    R : (m, m) array_like, symmetric positive definite
    rtol : float
        Relative stopping tolerance on successive iterates, > 0.
    max_iter : int
        Iteration cap, >= 1 (doubling: 100 is ~2^100 Riccati steps).

    Returns
    -------
    X : (n, n) ndarray, symmetric

    Raises
    ------
    ValueError
        Naming the argument: not finite, not 2-D/square, mismatched shapes, Q or R not
        symmetric, R not positive definite; or the iteration did not converge / the result
        is not stabilising (the system is not stabilisable/detectable).
    """
    A = _square_finite("A", A)
    n = A.shape[0]
    try:
        B = np.asarray(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"B must be a real numeric matrix: {exc}") from exc
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must be ({n}, m) to match A {A.shape}, got shape {B.shape}")
    if not np.all(np.isfinite(B)):
        raise ValueError("B must be finite (no NaN/inf)")
    m = B.shape[1]
    Q = _square_finite("Q", Q)
    R = _square_finite("R", R)
    if Q.shape != (n, n):
        raise ValueError(f"Q must be ({n}, {n}), got shape {Q.shape}")
    if R.shape != (m, m):
        raise ValueError(f"R must be ({m}, {m}), got shape {R.shape}")
    if not (rtol > 0 and math.isfinite(rtol)):
        raise ValueError(f"rtol must be > 0, got {rtol}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    for name, S in (("Q", Q), ("R", R)):
        if np.max(np.abs(S - S.T), initial=0.0) > 1e-10 * max(1.0, np.max(np.abs(S), initial=0.0)):
            raise ValueError(f"{name} must be symmetric")
    Q = 0.5 * (Q + Q.T)
    R = 0.5 * (R + R.T)
    if n == 0:
        return np.zeros((0, 0))
    try:
        L = np.linalg.cholesky(R)
    except np.linalg.LinAlgError as exc:
        raise ValueError("R must be symmetric positive definite") from exc
    LiBt = np.linalg.solve(L, B.T)  # L^-1 B'
    G = LiBt.T @ LiBt  # B R^-1 B'
    ident = np.eye(n)
    Ak, Gk, Hk = A.copy(), G, Q
    converged = False
    confirm = False
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected below
        for _ in range(max_iter):
            W = ident + Gk @ Hk
            try:
                WiA = np.linalg.solve(W, Ak)
                WiG = np.linalg.solve(W, Gk)
            except np.linalg.LinAlgError as exc:
                raise ValueError(
                    "solve_discrete_are: doubling iteration broke down (I + G H singular); "
                    "is (A, B) stabilisable and (A, Q) detectable?"
                ) from exc
            H_next = Hk + Ak.T @ Hk @ WiA
            Gk = Gk + Ak @ WiG @ Ak.T
            Ak = Ak @ WiA
            H_next = 0.5 * (H_next + H_next.T)
            Gk = 0.5 * (Gk + Gk.T)
            if not np.all(np.isfinite(H_next)):
                break
            change = float(np.max(np.abs(H_next - Hk)))
            scale = max(float(np.max(np.abs(H_next))), np.finfo(float).tiny)
            Hk = H_next
            if change <= rtol * scale:
                if confirm:
                    converged = True
                    break
                confirm = True
            else:
                confirm = False
    if not converged:
        raise ValueError(
            f"solve_discrete_are did not converge in {max_iter} doubling iterations; "
            "is (A, B) stabilisable and (A, Q) detectable (no eigenvalue on the unit circle)?"
        )
    X = Hk
    S = R + B.T @ X @ B
    K = np.linalg.solve(S, B.T @ X @ A)
    res = A.T @ X @ A - X - A.T @ X @ B @ K + Q
    if n <= _REFINE_MAX_N:
        # Newton (Hewer) refinement: E - Ac' E Ac = Res(X), Ac = A - B K(X), X <- X + E,
        # solved by Kronecker products; stops when the residual no longer shrinks.
        for _ in range(2):
            Ac = A - B @ K
            lhs = np.eye(n * n) - np.kron(Ac.T, Ac.T)
            try:
                E = np.linalg.solve(lhs, res.reshape(-1)).reshape(n, n)
            except np.linalg.LinAlgError:
                break
            X1 = X + 0.5 * (E + E.T)
            K1 = np.linalg.solve(R + B.T @ X1 @ B, B.T @ X1 @ A)
            res1 = A.T @ X1 @ A - X1 - A.T @ X1 @ B @ K1 + Q
            if not float(np.max(np.abs(res1))) < float(np.max(np.abs(res))):
                break
            X, K, res = X1, K1, res1
    ref = max(float(np.max(np.abs(X))), float(np.max(np.abs(Q))), np.finfo(float).tiny)
    if float(np.max(np.abs(res))) > 1e-8 * ref * max(1.0, float(np.max(np.abs(A))) ** 2):
        raise ValueError("solve_discrete_are: no accurate solution (Riccati residual too large)")
    if float(np.max(np.abs(np.linalg.eigvals(A - B @ K)))) >= 1.0:
        raise ValueError(
            "solve_discrete_are: no stabilising solution; "
            "is (A, B) stabilisable and (A, Q) detectable?"
        )
    return X
