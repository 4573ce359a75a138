"""onboard.control.linalg (numpy expm / DARE) against scipy, the independent reference, and
the start-up promise: the default autopilot never imports scipy or osqp.

Golden values come from scipy.linalg (expm, solve_discrete_are) applied in the test to
matrices the test builds itself; the gain formulas (LQR K, filter/predictor gains) are written
out here too, so nothing is compared with the code under test.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl

from onboard.control.linalg import expm, solve_discrete_are

REPO = Path(__file__).resolve().parents[2]
G = 9.81


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref)) / max(float(np.linalg.norm(ref)), 1e-300)


# ------------------------------------------------------------------------------ expm
def test_expm_random_matches_scipy() -> None:
    rng = np.random.default_rng(20261212)
    worst = 0.0
    for _ in range(200):
        n = int(rng.integers(2, 13))
        M = rng.standard_normal((n, n))
        M *= 10.0 ** rng.uniform(-3.0, 1.0) / np.linalg.norm(M, 1)  # 1-norm in 1e-3..10
        worst = max(worst, _rel(expm(M), sl.expm(M)))
    assert worst < 1e-12


def test_expm_closed_forms() -> None:
    # rotation generator: exp([[0, -w], [w, 0]] t) = [[cos, -sin], [sin, cos]]
    w = 3.7
    E = expm(np.array([[0.0, -w], [w, 0.0]]))
    assert np.allclose(E, [[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]], rtol=0, atol=1e-14)
    # nilpotent: exp([[0, a], [0, 0]]) = [[1, a], [0, 1]]
    E = expm(np.array([[0.0, 5.0], [0.0, 0.0]]))
    assert np.max(np.abs(E - [[1.0, 5.0], [0.0, 1.0]])) < 1e-14
    # a large norm (scaling and squaring, s > 0): diag(-30, 2)
    E = expm(np.diag([-30.0, 2.0]))
    assert abs(E[0, 0] / np.exp(-30.0) - 1) < 1e-13 and abs(E[1, 1] / np.exp(2.0) - 1) < 1e-13


def _zoh_scipy(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = sl.expm(M * ts)
    return E[:n, :n], E[:n, n:]


def _axis_ct(
    axis: str, mass: float, lag: float, drag: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3.9)-(3.11), written out independently of onboard.control.models."""
    b = G if axis != "alt" else 1.0 / mass
    if lag == 0.0:
        return np.array([[0.0, 1.0], [0.0, -drag / mass]]), np.array([[0.0], [b]])
    A = np.array([[0.0, 1.0, 0.0], [0.0, -drag / mass, b], [0.0, 0.0, -1.0 / lag]])
    return A, np.array([[0.0], [0.0], [1.0 / lag]])


def test_project_discretisations_match_scipy() -> None:
    from onboard.control.attitude import AttitudeConfig, attitude_axis_model
    from onboard.control.models import axis_discrete
    from onboard.params import ParamStore

    p = ParamStore()
    ts0 = p["MPC_TS_S"]
    lags = {p["MPC_LAG_XY_S"], p["MPC_LAG_ALT_S"], 0.0, 0.3}
    masses = {p["MDL_MASS_KG"], p["MDL_MASS_KG"] + p["MDL_PAYLOAD_KG"]}
    count, worst = 0, 0.0
    for axis in ("north", "east", "alt"):
        for mass in masses:
            for lag in lags:
                for ts in (ts0, 0.01, 0.2):
                    for drag in (0.0, 0.5):
                        m = axis_discrete(axis, mass, ts, drag_n_s_m=drag, lag_s=lag)
                        Ad, Bd = _zoh_scipy(*_axis_ct(axis, mass, lag, drag), ts)
                        worst = max(worst, _rel(m.A, Ad), _rel(m.B, Bd))
                        count += 1
    cfg = AttitudeConfig()
    for inertia in (*cfg.inertia_kg_m2, 0.04):
        for dt in (cfg.dt_s, 0.0025):
            Aa, Ba = attitude_axis_model(inertia, cfg.w_motor_rad_s, dt)
            Act = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / inertia],
                            [0.0, 0.0, -cfg.w_motor_rad_s]])
            Bct = np.array([[0.0], [0.0], [cfg.w_motor_rad_s]])
            Ad, Bd = _zoh_scipy(Act, Bct, dt)
            worst = max(worst, _rel(Aa, Ad), _rel(Ba, Bd))
            count += 1
    assert count > 100
    assert worst < 1e-12


# ------------------------------------------------------------------------------- DARE
def _dlqr_scipy(A, B, Q, R) -> np.ndarray:
    P = sl.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def test_dare_random_matches_scipy() -> None:
    rng = np.random.default_rng(7)
    worst_x = worst_k = 0.0
    for _ in range(200):
        n = int(rng.integers(1, 9))
        m = int(rng.integers(1, 4))
        A = rng.standard_normal((n, n))
        A *= rng.uniform(0.3, 1.5) / max(abs(np.linalg.eigvals(A)))  # some open-loop unstable
        B = rng.standard_normal((n, m))
        Cq = rng.standard_normal((n, n))
        Q = Cq @ Cq.T + 1e-3 * np.eye(n)
        Rr = rng.standard_normal((m, m))
        R = Rr @ Rr.T + 0.1 * np.eye(m)
        X = solve_discrete_are(A, B, Q, R)
        Y = sl.solve_discrete_are(A, B, Q, R)
        worst_x = max(worst_x, _rel(X, Y))
        K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
        worst_k = max(worst_k, _rel(K, _dlqr_scipy(A, B, Q, R)))
        assert np.array_equal(X, X.T)
    assert worst_x < 1e-9
    assert worst_k < 1e-9


def test_dare_scalar_closed_form() -> None:
    # x+ = a x + b u: p = q + a^2 p - a^2 b^2 p^2 / (r + b^2 p), the positive root of
    # b^2 p^2 + (r (1 - a^2) - q b^2) p - q r = 0
    a, b, q, r = 1.2, 0.5, 2.0, 3.0
    c1 = r * (1 - a * a) - q * b * b
    p = (-c1 + np.sqrt(c1 * c1 + 4 * b * b * q * r)) / (2 * b * b)
    X = solve_discrete_are(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert abs(X[0, 0] / p - 1) < 1e-14


def test_project_gains_match_scipy() -> None:
    from onboard.control.attitude import AttitudeController, attitude_axis_model
    from onboard.control.baselines_config import default_lqr_config
    from onboard.control.efficient import EfficientMpc
    from onboard.control.lqr import LqrTracker, kalman_gain
    from onboard.control.mpc import IntegralMpc
    from onboard.control.types import AXES
    from onboard.estimator import Estimator
    from onboard.outer import build_axis_controller
    from onboard.params import CONTROLLERS, ParamStore

    worst = 0.0
    # attitude LQR, Eq. (3.4)-(3.8), with the config defaults (the model matrices come from
    # scipy's ZOH, not from the project)
    att = AttitudeController()
    cfg = att.config
    for i in range(3):
        Act = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / cfg.inertia_kg_m2[i]],
                        [0.0, 0.0, -cfg.w_motor_rad_s]])
        Ad, Bd = _zoh_scipy(Act, np.array([[0.0], [0.0], [cfg.w_motor_rad_s]]), cfg.dt_s)
        Q = np.diag([cfg.q_angle[i], cfg.q_rate[i], cfg.q_torque[i]])
        Kref = _dlqr_scipy(Ad, Bd, Q, np.array([[cfg.r_torque[i]]]))
        worst = max(worst, _rel(att.gains[i], Kref[0]))
        assert attitude_axis_model is not None
    # LQR tracker (App. A) and its Kalman filter, every axis
    p = ParamStore()
    mass = p["MDL_MASS_KG"]
    for axis in ("north", "east", "alt"):
        lcfg = default_lqr_config(axis, p["MPC_TS_S"])
        trk = LqrTracker(axis, mass, lcfg)
        ts = lcfg.ts_s
        Ad, Bd = _zoh_scipy(*_axis_ct(axis, mass, 0.0), ts)
        Aa = np.array([[Ad[0, 0], Ad[0, 1], 0.0], [Ad[1, 0], Ad[1, 1], 0.0], [ts, 0.0, 1.0]])
        Ba = np.vstack([Bd, [[0.0]]])
        Kref = _dlqr_scipy(Aa, Ba, np.diag([lcfg.q_pos, lcfg.q_vel, lcfg.q_int]),
                           np.array([[lcfg.r]]))
        worst = max(worst, _rel(trk.K, Kref))
        Gn = np.array([[0.5 * ts * ts], [ts]])
        Qn = lcfg.obs_accel_std**2 * (Gn @ Gn.T) + 1e-12 * np.eye(2)
        Rn = np.array([[lcfg.obs_meas_std_m**2]])
        C = np.array([[1.0, 0.0]])
        P = sl.solve_discrete_are(Ad.T, C.T, Qn, Rn)
        Lref = P @ C.T / (C @ P @ C.T + Rn)
        worst = max(worst, _rel(kalman_gain(Ad, C, Qn, Rn), Lref))
    # the estimator's position/velocity filter at the autopilot's rates
    for dt in (0.01, 0.0025):
        est = Estimator(dt)
        A = np.array([[1.0, dt], [0.0, 1.0]])
        C = np.array([[1.0, 0.0]])
        Gn = np.array([[0.5 * dt * dt], [dt]])
        Qn = Gn @ Gn.T * 2.0**2  # accel_noise_m_s2 default 2.0
        Rn = np.array([[0.001**2]])  # pos_noise_m default 0.001
        P = sl.solve_discrete_are(A.T, C.T, Qn, Rn)
        worst = max(worst, _rel(est.gain, (P @ C.T / (C @ P @ C.T + Rn)).ravel()))
    # the MPCs' observers (Eq. 2.48-2.52), as the autopilot builds them from its parameters
    for kind in ("mpc", "mpc-efficient"):
        p = ParamStore()
        p.set("CTRL_TYPE", CONTROLLERS.index(kind))
        for axis in AXES:
            ctrl = build_axis_controller(p, axis, mass)
            assert isinstance(ctrl, IntegralMpc | EfficientMpc)
            ocfg = ctrl.config
            lag = p["MPC_LAG_XY_S" if axis != "alt" else "MPC_LAG_ALT_S"]
            Am, Bm = _zoh_scipy(*_axis_ct(axis, mass, lag), p["MPC_TS_S"])
            n1 = Am.shape[0]
            Cm = np.zeros((1, n1))
            Cm[0, 0] = 1.0
            if kind == "mpc":  # Eq. (2.28): [dx_m; y]
                A = np.block([[Am, np.zeros((n1, 1))], [Cm @ Am, np.ones((1, 1))]])
                C = np.hstack([np.zeros((1, n1)), np.ones((1, 1))])
            else:
                A, C = Am, Cm
            n = A.shape[0]
            al = ocfg.observer_alpha
            At, Ct = A / al, C / al  # Eq. (2.50)
            Q, R = ocfg.observer_q * np.eye(n), np.array([[ocfg.observer_r]])
            P = sl.solve_discrete_are(At.T, Ct.T, Q, R)
            Kref = At @ P @ Ct.T @ np.linalg.inv(R + Ct @ P @ Ct.T)
            worst = max(worst, _rel(np.asarray(ctrl.K), Kref))
    assert worst < 1e-9


# ------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("M", "word"),
    [
        (np.ones((2, 3)), "M"),
        (np.ones(3), "M"),
        (np.array([[0.0, np.nan], [0.0, 0.0]]), "M"),
        (np.array([[0.0, np.inf], [0.0, 0.0]]), "M"),
        ([["a", "b"], ["c", "d"]], "M"),
    ],
)
def test_expm_bad_input(M, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        expm(M)


def _good():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.0], [0.1]])
    return A, B, np.eye(2), np.array([[1.0]])


@pytest.mark.parametrize(
    ("which", "bad", "word"),
    [
        (0, np.ones((2, 3)), "A"),
        (0, np.array([[np.nan, 0.0], [0.0, 1.0]]), "A"),
        (1, np.ones((3, 1)), "B"),
        (1, np.array([[0.0], [np.inf]]), "B"),
        (1, np.ones(2), "B"),
        (2, np.eye(3), "Q"),
        (2, np.array([[1.0, 0.5], [0.0, 1.0]]), "Q"),
        (2, np.array([[1.0, np.nan], [np.nan, 1.0]]), "Q"),
        (3, np.eye(2), "R"),
        (3, np.array([[-1.0]]), "R"),
        (3, np.array([[0.0]]), "R"),
        (3, np.array([[np.nan]]), "R"),
    ],
)
def test_dare_bad_input(which: int, bad, word: str) -> None:
    args = list(_good())
    args[which] = bad
    with pytest.raises(ValueError, match=rf"\b{word}\b"):
        solve_discrete_are(*args)


def test_dare_not_stabilisable_raises() -> None:
    # an unstable mode the input cannot reach: no stabilising solution exists
    A = np.array([[1.5, 0.0], [0.0, 0.5]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="stabilis"):
        solve_discrete_are(A, B, np.eye(2), np.array([[1.0]]))
    # an undetectable unit-circle mode (Q = 0 on it): no convergence to a stabilising solution
    with pytest.raises(ValueError, match="stabilis|converge"):
        solve_discrete_are(np.eye(2), np.array([[0.0], [1.0]]), np.diag([0.0, 1.0]),
                           np.array([[1.0]]))


# -------------------------------------------------------------- start-up without scipy
_PROBE = r"""
import sys
import onboard.process as p
from onboard.params import ParamStore
o = p.OnboardProcess(p.parse_args([]), ParamStore())
bad = sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'osqp'))
print('LOADED', ','.join(bad) or '-')
from onboard.control.qp import make_solver
make_solver('osqp')
print('AFTER_OSQP', int('osqp' in sys.modules))
"""


def test_default_onboard_does_not_import_scipy_or_osqp() -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], cwd=REPO, env=env, capture_output=True, text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines() if " " in line)
    assert lines.get("LOADED") == "-", lines
    # constructing the OSQP solver object stays cheap too; osqp loads on its first set-up
    assert lines.get("AFTER_OSQP") == "0"


def test_osqp_still_works_and_matches_closed_form() -> None:
    from onboard.control.qp import ClosedFormSolver, _Factored, make_solver

    rng = np.random.default_rng(3)
    M = rng.standard_normal((4, 4))
    H = M @ M.T + 4 * np.eye(4)
    f = rng.standard_normal(4) * 5
    A = np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]])
    Hinv = np.linalg.inv(H)
    x0s = float(-(Hinv @ f)[0])
    b = np.array([0.4 * abs(x0s), 0.4 * abs(x0s)])  # the bound on x_0 is active
    # independent answer: clip x_0*, then the exact minimiser over the rest (see qp.py proof)
    x0 = float(np.clip(x0s, -b[1], b[0]))
    x_ref = -Hinv @ f + Hinv[:, 0] * (x0 - x0s) / Hinv[0, 0]
    so = make_solver("osqp").solve(H, f, A, b)
    sc = ClosedFormSolver().solve(H, f, A, b)
    assert so.status == "optimal" and sc.status == "optimal"
    assert np.max(np.abs(so.du - x_ref)) < 1e-7
    assert np.max(np.abs(sc.du - x_ref)) < 1e-12
    assert np.max(np.abs(so.du - sc.du)) < 1e-7
    assert "osqp" in sys.modules
    # the numpy Cholesky inverse of H used by every solver's fallback
    assert _rel(_Factored(H).Hinv, Hinv) < 1e-13
    with pytest.raises(ValueError, match="positive definite"):
        _Factored(np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="finite"):
        _Factored(np.array([[1.0, np.nan], [np.nan, 1.0]]))
