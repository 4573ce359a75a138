"""bench/qp_kkt.py: the KKT residuals accept the optimum and catch wrong solutions.

The QP is solved by hand: min 0.5 (x1^2 + x2^2) - x1 - x2 s.t. x1 <= 0.5, x1 + x2 <= 10.
Unconstrained the optimum is (1, 1); the first row cuts it to x = (0.5, 1) with multiplier
0.5 on that row (stationarity in x1: 0.5 - 1 + lam1 = 0) and 0 on the inactive second row.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import daqp
import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "bench_qp_kkt", Path(__file__).resolve().parents[2] / "bench" / "qp_kkt.py")
assert _spec is not None and _spec.loader is not None
qp_kkt = importlib.util.module_from_spec(_spec)
sys.modules["bench_qp_kkt"] = qp_kkt
_spec.loader.exec_module(qp_kkt)

H = np.eye(2)
F = np.array([-1.0, -1.0])
A = np.array([[1.0, 0.0], [1.0, 1.0]])
B = np.array([0.5, 10.0])
X_OPT = np.array([0.5, 1.0])
LAM_OPT = np.array([0.5, 0.0])


def test_the_optimum_has_zero_residuals() -> None:
    r = qp_kkt.kkt_residuals(H, F, A, B, X_OPT, LAM_OPT)
    assert r.worst_rel <= 1e-15
    assert max(r.primal, r.stationarity, r.dual, r.complementarity) <= 1e-15


def test_a_perturbed_x_is_caught() -> None:
    r = qp_kkt.kkt_residuals(H, F, A, B, X_OPT + np.array([1e-3, 0.0]), LAM_OPT)
    assert r.primal == pytest.approx(1e-3, rel=1e-9)  # row 1 violated by 1e-3
    assert r.stationarity == pytest.approx(1e-3, rel=1e-9)
    assert r.worst_rel >= 1e-4
    r2 = qp_kkt.kkt_residuals(H, F, A, B, X_OPT + np.array([0.0, -1e-3]), LAM_OPT)
    assert r2.primal == 0.0  # feasible, but not optimal: only stationarity sees it
    assert r2.stationarity == pytest.approx(1e-3, rel=1e-9)


def test_a_flipped_multiplier_sign_is_caught() -> None:
    r = qp_kkt.kkt_residuals(H, F, A, B, X_OPT, -LAM_OPT)
    assert r.dual == pytest.approx(0.5)
    assert r.stationarity == pytest.approx(1.0)
    assert r.primal == 0.0


def test_a_multiplier_on_an_inactive_row_is_caught() -> None:
    # x = (0.4, 0.9) with lam = (0.5, 0.1) is stationary (0.4 - 1 + 0.5 + 0.1 = 0 and
    # 0.9 - 1 + 0.1 = 0), feasible, lam >= 0; but both rows are slack (by 0.1 and 8.7).
    x = np.array([0.4, 0.9])
    lam = np.array([0.5, 0.1])
    r = qp_kkt.kkt_residuals(H, F, A, B, x, lam)
    assert r.primal == 0.0 and r.dual == 0.0
    assert r.stationarity == pytest.approx(0.0, abs=1e-15)
    assert r.complementarity == pytest.approx(0.1 * 8.7)  # lam2 * (1.3 - 10)
    assert r.worst_rel >= 0.05


def test_the_unconstrained_optimum_is_infeasible() -> None:
    r = qp_kkt.kkt_residuals(H, F, A, B, np.array([1.0, 1.0]), np.zeros(2))
    assert r.primal == pytest.approx(0.5)
    assert r.stationarity == 0.0


def test_daqp_multipliers_follow_the_sign_convention_of_the_check() -> None:
    # The bench feeds daqp.solve's info["lam"] to kkt_residuals: lam >= 0 for A x <= b.
    x, _, flag, info = daqp.solve(H, F, A, B, np.full(2, -1e30), primal_tol=1e-12)
    assert flag == 1
    np.testing.assert_allclose(x, X_OPT, atol=1e-12)
    np.testing.assert_allclose(info["lam"], LAM_OPT, atol=1e-12)
    assert qp_kkt.kkt_residuals(H, F, A, B, x, info["lam"]).worst_rel <= 1e-12


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="lam"):
        qp_kkt.kkt_residuals(H, F, A, B, X_OPT, np.zeros(3))
