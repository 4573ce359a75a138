"""dlqr vs an independent Riccati iteration; the App. A tracker's zero offset and bumpless start."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from onboard.control.baselines_config import default_lqr_config
from onboard.control.lqr import LqrTracker, LqrTrackerConfig, dlqr
from onboard.control.types import AxisReference

G = 9.81


def _riccati_iteration(A, B, Q, R, n_iter=20000):
    """Value iteration of the discrete Riccati difference equation, written here."""
    P = Q.copy()
    for _ in range(n_iter):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        if np.max(np.abs(P_next - P)) < 1e-13 * max(1.0, np.max(np.abs(P))):
            P = P_next
            break
        P = P_next
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def test_dlqr_matches_riccati_iteration_double_integrator() -> None:
    ts = 0.05
    A = np.array([[1.0, ts, 0.0], [0.0, 1.0, 0.0], [ts, 0.0, 1.0]])
    B = np.array([[0.5 * G * ts * ts], [G * ts], [0.0]])
    Q = np.diag([10.0, 4.0, 10.0])
    R = np.array([[100.0]])
    np.testing.assert_allclose(dlqr(A, B, Q, R), _riccati_iteration(A, B, Q, R), rtol=1e-8)


def test_dlqr_matches_riccati_iteration_random_mimo() -> None:
    rng = np.random.default_rng(7)
    A = rng.normal(size=(4, 4)) * 0.5
    B = rng.normal(size=(4, 2))
    M = rng.normal(size=(4, 4))
    Q = M @ M.T + np.eye(4)
    R = np.diag([0.5, 2.0])
    np.testing.assert_allclose(dlqr(A, B, Q, R), _riccati_iteration(A, B, Q, R), rtol=1e-7)


def test_dlqr_rejects_bad_shapes_and_r() -> None:
    with pytest.raises(ValueError, match="Q must be"):
        dlqr(np.eye(2), np.ones((2, 1)), np.eye(3), np.eye(1))
    with pytest.raises(ValueError, match="R must be positive definite"):
        dlqr(np.eye(2), np.ones((2, 1)), np.eye(2), -np.eye(1))


def _closed_loop(
    axis: str, plant_mass_kg: float, model_mass_kg: float = 1.4, total_s: float = 20.0
) -> tuple[np.ndarray, LqrTracker]:
    """Step 0 -> 1 m on the discretised reduced model, written here (exact ZOH).

    alt: the plant is heavier; Lift is referenced to the model mass, so the plant sees
    alt'' = (Lift - (m_plant - m_model) g) / m_plant. north/east: input gain g.
    """
    ctl = LqrTracker(axis, model_mass_kg, default_lqr_config(axis))  # type: ignore[arg-type]
    dt = ctl.ts_s
    pos = vel = 0.0
    ys = []
    for k in range(int(round(total_s / dt))):
        u = ctl.update(k * dt, pos, AxisReference(1.0)).u
        if axis == "alt":
            a = (u - (plant_mass_kg - model_mass_kg) * G) / plant_mass_kg
        else:
            a = G * u * model_mass_kg / plant_mass_kg  # heavier: less accel for the same tilt
        pos += vel * dt + 0.5 * a * dt * dt
        vel += a * dt
        ys.append(pos)
    return np.array(ys), ctl


@pytest.mark.parametrize("axis", ["north", "alt"])
@pytest.mark.parametrize("heavier", [1.0, 1.1])
def test_tracker_zero_steady_state_error(axis: str, heavier: float) -> None:
    ys, _ = _closed_loop(axis, 1.4 * heavier)
    assert abs(ys[-1] - 1.0) < 1e-3
    assert np.max(np.abs(ys[-20:] - 1.0)) < 1e-3  # settled, not passing through


def test_tracker_closed_loop_poles_inside_unit_circle() -> None:
    ctl = LqrTracker("alt", 1.4, default_lqr_config("alt"))
    ts = ctl.ts_s
    A = np.array([[1.0, ts, 0.0], [0.0, 1.0, 0.0], [ts, 0.0, 1.0]])
    B = np.array([[0.5 * ts * ts / 1.4], [ts / 1.4], [0.0]])
    eig = np.linalg.eigvals(A - B @ ctl.K)
    assert np.max(np.abs(eig)) < 0.99


def test_tracker_bumpless_reset() -> None:
    ctl = LqrTracker("alt", 1.4, default_lqr_config("alt"))
    for k in range(20):
        ctl.update(k * 0.05, 0.1 * k, AxisReference(1.0))
    ctl.reset(0.8, 1.234)
    assert abs(ctl.update(1.0, 0.8, AxisReference(0.7)).u - 1.234) < 1e-12


def test_tracker_anti_windup_limits_integral() -> None:
    cfg = default_lqr_config("alt")
    ctl = LqrTracker("alt", 1.4, cfg)
    for k in range(400):  # held on the floor, set-point 1 m: saturated throughout
        u = ctl.update(k * 0.05, 0.0, AxisReference(1.0)).u
    assert u == cfg.u_max
    # conditional integration: the integral stopped once saturated, so it stays small
    assert abs(ctl.integral) < 0.5


def test_tracker_effectiveness_redesign() -> None:
    ctl = LqrTracker("north", 1.4, default_lqr_config("north"))
    k_before = ctl.K
    ctl.set_effectiveness(0.9)
    assert not np.allclose(ctl.K, k_before)
    with pytest.raises(ValueError, match="effectiveness"):
        ctl.set_effectiveness(1.5)


def test_tracker_config_validation_and_bad_input() -> None:
    cfg = default_lqr_config("north")
    with pytest.raises(ValueError, match="q_int"):
        dataclasses.replace(cfg, q_int=0.0)
    with pytest.raises(ValueError, match="r must be"):
        dataclasses.replace(cfg, r=-1.0)
    with pytest.raises(ValueError, match="u_min"):
        LqrTrackerConfig(1, 1, 1, 1, 0.05, u_min=1.0, u_max=0.0)
    with pytest.raises(ValueError, match="mass_kg"):
        LqrTracker("alt", 0.0, cfg)
    ctl = LqrTracker("north", 1.4, cfg)
    with pytest.raises(ValueError, match="y_meas"):
        ctl.update(0.0, float("nan"), AxisReference(0.0))
