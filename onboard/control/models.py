"""The reduced, decoupled axis models of Eq. (3.9)-(3.11) and their ZOH discretisation.

Each axis is a double integrator with optional linear drag, state [position, velocity]:

* north: north'' = g u - (K1/m) north',  u = sin(theta_thesis)
* east:  east''  = g u - (K2/m) east',   u = sin(phi_thesis)
* alt:   alt''   = u / m - (K3/m) alt',  u = Lift = 4T - m g  (N)

``gain`` scales the input (actuator effectiveness, section 4.4.2).
"""

from __future__ import annotations

import numpy as np

from onboard.control.linalg import expm
from onboard.control.types import Axis, DiscreteModel, FloatArray
from qball_common.constants import G_M_S2


def axis_continuous(
    axis: Axis, mass_kg: float, drag_n_s_m: float = 0.0, gain: float = 1.0, lag_s: float = 0.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, B, C) of one axis, Eq. (3.9)-(3.11).

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    mass_kg : float
        Model mass (kg), > 0.
    drag_n_s_m : float
        Linear drag K_i (N s/m), >= 0.
    gain : float
        Input effectiveness (dimensionless), > 0.
    lag_s : float
        Time constant (s) of the closed inner loop between the commanded and the achieved input,
        >= 0. 0 is the thesis's model (the input acts at once); > 0 adds a first-order state
        [position, velocity, achieved input], which the inner attitude loop and the motors
        (Eq. 3.7) put between the MPC and the body.
    """
    if mass_kg <= 0:
        raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
    if drag_n_s_m < 0:
        raise ValueError(f"drag_n_s_m must be >= 0, got {drag_n_s_m}")
    if gain <= 0:
        raise ValueError(f"gain must be > 0, got {gain}")
    b = G_M_S2 if axis in ("north", "east") else 1.0 / mass_kg
    if axis not in ("north", "east", "alt"):
        raise ValueError(f"unknown axis {axis!r}")
    if not (np.isfinite(lag_s) and lag_s >= 0):
        raise ValueError(f"lag_s must be >= 0, got {lag_s}")
    if lag_s == 0.0:
        A = np.array([[0.0, 1.0], [0.0, -drag_n_s_m / mass_kg]])
        B = np.array([[0.0], [b * gain]])
        C = np.array([[1.0, 0.0]])
        return A, B, C
    A = np.array(
        [[0.0, 1.0, 0.0], [0.0, -drag_n_s_m / mass_kg, b * gain], [0.0, 0.0, -1.0 / lag_s]]
    )
    B = np.array([[0.0], [0.0], [1.0 / lag_s]])
    C = np.array([[1.0, 0.0, 0.0]])
    return A, B, C


def discretise(A: FloatArray, B: FloatArray, C: FloatArray, ts_s: float) -> DiscreteModel:
    """Zero-order-hold discretisation via the block matrix exponential (numpy ``linalg.expm``)."""
    if ts_s <= 0:
        raise ValueError(f"ts_s must be > 0, got {ts_s}")
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * ts_s)
    return DiscreteModel(A=E[:n, :n], B=E[:n, n:], C=C.copy(), ts_s=ts_s)


def axis_discrete(
    axis: Axis,
    mass_kg: float,
    ts_s: float,
    drag_n_s_m: float = 0.0,
    gain: float = 1.0,
    lag_s: float = 0.0,
) -> DiscreteModel:
    """ZOH model of one axis at sample time ``ts_s`` (s)."""
    return discretise(*axis_continuous(axis, mass_kg, drag_n_s_m, gain, lag_s), ts_s)
