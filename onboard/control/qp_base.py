"""What every QP solver here shares: argument checks, the (H, A) set-up cache, the
factorisation of H, the failure policy's unconstrained minimiser and the active set.

The solvers and their common contract are described in :mod:`onboard.control.qp`.
"""

from __future__ import annotations

import math
import time
from typing import cast

import numpy as np

from onboard.control.types import FloatArray, Solution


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


