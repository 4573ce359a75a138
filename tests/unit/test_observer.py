"""Observers: augmented model (2.28)-(2.29), alpha-circle Kalman gain (2.48)-(2.51)."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.models import axis_discrete
from onboard.control.observer import (
    augment,
    kalman_gain_dare,
    kalman_gain_iterative,
    pole_placement_gain,
)
from onboard.control.types import Axis


@pytest.mark.parametrize("axis,drag", [("north", 0.0), ("east", 0.3), ("alt", 0.5)])
def test_augmented_eigenvalues_are_plant_plus_one(axis: Axis, drag: float) -> None:
    m = axis_discrete(axis, 1.4, 0.05, drag)
    A, B, C = augment(m)
    got = np.sort(np.linalg.eigvals(A).real)
    # Eq. (2.29): (lambda - 1)^q det(lambda I - A_m); plant eigenvalues 1 and exp(-K/m ts)
    want = np.sort(np.array([1.0, 1.0, np.exp(-drag / 1.4 * 0.05)]))
    assert np.allclose(got, want, atol=1e-7)
    assert np.allclose(C, [[0.0, 0.0, 1.0]])
    assert np.allclose(B[-1], m.C @ m.B)


@pytest.mark.parametrize("alpha", [1.0, 0.8, 0.5, 0.3])
def test_alpha_circle_and_iterative_equals_dare(alpha: float) -> None:
    A, _, C = augment(axis_discrete("north", 1.4, 0.05))
    Q = np.diag([1.0, 0.5, 2.0])
    R = np.array([[0.1]])
    K_it = kalman_gain_iterative(A, C, Q, R, alpha)
    K_dare = kalman_gain_dare(A, C, Q, R, alpha)
    assert np.max(np.abs(K_it - K_dare)) <= 1e-8 * (1.0 + np.max(np.abs(K_dare)))
    poles = np.abs(np.linalg.eigvals(A - K_dare @ C))
    assert np.max(poles) < alpha


def test_pole_placement_places_poles() -> None:
    m = axis_discrete("alt", 1.4, 0.05)
    want = np.array([0.3, 0.4])
    K = pole_placement_gain(m.A, m.C, want)
    got = np.sort(np.linalg.eigvals(m.A - K @ m.C).real)
    assert np.allclose(got, want, atol=1e-9)


def test_bad_observer_input_is_rejected() -> None:
    A, _, C = augment(axis_discrete("north", 1.4, 0.05))
    with pytest.raises(ValueError, match="alpha"):
        kalman_gain_dare(A, C, np.eye(3), np.eye(1), alpha=1.5)
    with pytest.raises(ValueError, match="R must be positive definite"):
        kalman_gain_iterative(A, C, np.eye(3), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="single output"):
        pole_placement_gain(A, np.eye(3), [0.1, 0.2, 0.3])
