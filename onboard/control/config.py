"""Tuning of the MPC controllers: frozen, validated dataclasses with the thesis defaults.

* :class:`AxisLimits` - hard bounds on u and du, optional output bounds (section 4.2.2).
* :class:`MpcConfig` - integral-action MPC, Eq. (2.24)-(2.37), and its observer (2.52).
* :class:`EfficientMpcConfig` - the Phase 0 formulation, Eq. (2.1)-(2.23), Table 4.1.

Pure math: no I/O, no clock. ``+-inf`` means "no bound"; rows with an infinite bound are
left out of the QP (so the altitude axis, whose du is unbounded in the thesis, carries no du
rows at all).
"""

from __future__ import annotations

import dataclasses
import math

from onboard.control.types import Axis
from qball_common.constants import CONSTRAINT_POLICIES, SOLVERS
from qball_common.constants import ConstraintPolicy as ConstraintPolicy  # re-exported
from qball_common.constants import SolverName as SolverName  # re-exported


def _check_names(constraint_policy: str, solver: str) -> None:
    if constraint_policy not in CONSTRAINT_POLICIES:
        raise ValueError(
            f"constraint_policy must be one of {CONSTRAINT_POLICIES}, got {constraint_policy!r}"
        )
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")


def _finite_or_inf(name: str, value: float) -> None:
    if math.isnan(value):
        raise ValueError(f"{name} must not be NaN")


@dataclasses.dataclass(frozen=True, slots=True)
class AxisLimits:
    """Hard and soft bounds of one axis.

    Parameters
    ----------
    u_min, u_max : float
        Input amplitude bounds (axis units: sin(angle) for north/east, N of Lift for alt).
        Hard. ``u_min < u_max``; +-inf allowed.
    du_min, du_max : float
        Bounds on the input move per MPC step (same units per step). Hard.
        ``du_min <= 0 <= du_max`` so that holding the input is always allowed; +-inf allowed.
    y_min, y_max : float or None
        Output bounds (m), or None for none.
    y_soft : bool
        True: output bounds are soft with one slack v >= 0, Eq. (2.35), so the QP stays
        feasible. False: hard (the QP can then be infeasible; see ``qp`` for the fallback).
    slack_weight : float
        Weight of v^2 in the cost J of Eq. (2.32) (1/m^2), > 0.
    """

    u_min: float
    u_max: float
    du_min: float
    du_max: float
    y_min: float | None = None
    y_max: float | None = None
    y_soft: bool = True
    slack_weight: float = 1e4

    def __post_init__(self) -> None:
        for name in ("u_min", "u_max", "du_min", "du_max"):
            _finite_or_inf(name, float(getattr(self, name)))
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min must be < u_max, got u_min={self.u_min}, u_max={self.u_max}")
        if not self.du_min <= 0.0:
            raise ValueError(f"du_min must be <= 0, got {self.du_min}")
        if not self.du_max >= 0.0:
            raise ValueError(f"du_max must be >= 0, got {self.du_max}")
        if self.du_min == self.du_max == 0.0:
            raise ValueError("du_min and du_max must not both be 0")
        for name in ("y_min", "y_max"):
            v = getattr(self, name)
            if v is not None and (math.isnan(v) or math.isinf(v)):
                raise ValueError(f"{name} must be finite or None, got {v}")
        if self.y_min is not None and self.y_max is not None and self.y_soft:
            if self.y_min > self.y_max:
                raise ValueError(
                    f"y_min must be <= y_max for soft bounds, got {self.y_min} > {self.y_max}"
                )
        if not (self.slack_weight > 0.0 and math.isfinite(self.slack_weight)):
            raise ValueError(f"slack_weight must be finite and > 0, got {self.slack_weight}")

    @property
    def has_output_bounds(self) -> bool:
        return self.y_min is not None or self.y_max is not None

    def scaled_du(self, factor: float) -> AxisLimits:
        """Same limits with the du bounds multiplied by ``factor`` (> 0)."""
        if not factor > 0:
            raise ValueError(f"factor must be > 0, got {factor}")
        return dataclasses.replace(self, du_min=self.du_min * factor, du_max=self.du_max * factor)


def default_limits(axis: Axis) -> AxisLimits:
    """Thesis bounds, section 4.2.2 (Phase I flights).

    north/east: u = sin(angle) in (-0.03, 0.03), du in (-0.06, 0.06) per step.
    alt: Lift in (-12, +4) N; du unbounded (``+-inf``: the thesis removed it on this axis).
    """
    if axis in ("north", "east"):
        return AxisLimits(u_min=-0.03, u_max=0.03, du_min=-0.06, du_max=0.06)
    if axis == "alt":
        return AxisLimits(u_min=-12.0, u_max=4.0, du_min=-math.inf, du_max=math.inf)
    raise ValueError(f"unknown axis {axis!r}")


@dataclasses.dataclass(frozen=True, slots=True)
class MpcConfig:
    """Integral-action MPC, Eq. (2.24)-(2.37), observer Eq. (2.52).

    Parameters
    ----------
    np_ : int
        Prediction horizon N_p (steps), >= 1.
    nc : int
        Control horizon N_c (steps), 1 <= nc <= np_.
    r_w : float
        Move weight r_w of R_bar = r_w I, Eq. (2.32) (1/(input unit)^2 relative to m^2), >= 0.
    ts_s : float
        MPC sample time (s), > 0. Default 0.05 (Table 4.1).
    constraint_policy : {"first", "horizon"}
        "first": u, du and y bounds on the first move / first predicted output only (the
        thesis's "important notice", section 4.2.2). "horizon": on all Nc moves and Np outputs.
    solver : {"auto", "hildreth", "osqp", "daqp", "closed-form"}
        "auto" picks the fastest exact one: closed form for "first", DAQP for "horizon".
    observer_alpha : float
        Radius alpha in (0, 1] holding the observer poles, Eq. (2.49)-(2.51).
    observer_q : float
        Process-noise weight Theta = q I on the augmented state, > 0.
    observer_r : float
        Measurement-noise weight Gamma (m^2), > 0.
    """

    np_: int = 40
    nc: int = 4
    r_w: float = 1.0
    ts_s: float = 0.05
    constraint_policy: ConstraintPolicy = "first"
    solver: SolverName = "auto"
    observer_alpha: float = 0.7
    observer_q: float = 1.0
    observer_r: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.np_, int) and self.np_ >= 1):
            raise ValueError(f"np_ must be an int >= 1, got {self.np_!r}")
        if not (isinstance(self.nc, int) and 1 <= self.nc <= self.np_):
            raise ValueError(f"nc must be an int in [1, np_={self.np_}], got {self.nc!r}")
        if not (self.r_w >= 0.0 and math.isfinite(self.r_w)):
            raise ValueError(f"r_w must be finite and >= 0, got {self.r_w}")
        if not (self.ts_s > 0.0 and math.isfinite(self.ts_s)):
            raise ValueError(f"ts_s must be finite and > 0, got {self.ts_s}")
        _check_names(self.constraint_policy, self.solver)
        if not 0.0 < self.observer_alpha <= 1.0:
            raise ValueError(f"observer_alpha must be in (0, 1], got {self.observer_alpha}")
        if not (self.observer_q > 0.0 and math.isfinite(self.observer_q)):
            raise ValueError(f"observer_q must be finite and > 0, got {self.observer_q}")
        if not (self.observer_r > 0.0 and math.isfinite(self.observer_r)):
            raise ValueError(f"observer_r must be finite and > 0, got {self.observer_r}")
        if self.r_w == 0.0 and self.nc > 1:
            # Phi'Phi alone can be singular for nc > 1 on a double integrator.
            raise ValueError("r_w must be > 0 when nc > 1 (H = Phi'Phi + r_w I must be definite)")


def default_mpc_config(axis: Axis) -> MpcConfig:
    """Per-axis defaults of the integral MPC (see onboard/control/README.md for the choice).

    north/east and alt all settle a 1 m step in a few seconds on the reduced model within the
    section 4.2.2 bounds; r_w is scaled by the input unit (sin vs N).
    """
    if axis in ("north", "east"):
        return MpcConfig(np_=80, nc=6, r_w=500.0)
    if axis == "alt":
        return MpcConfig(np_=40, nc=4, r_w=0.1)
    raise ValueError(f"unknown axis {axis!r}")


@dataclasses.dataclass(frozen=True, slots=True)
class EfficientMpcConfig:
    """Efficient (Phase 0) MPC, Eq. (2.1)-(2.23); defaults from Table 4.1.

    Parameters
    ----------
    t_ref_s : float
        Time constant T_ref of the exponential reference trajectory, Eq. (2.1) (s), > 0.
        Table 4.1: 5 (with T_s = 0.01 T_ref = 0.05 s).
    horizon : int
        Prediction horizon H_p (steps), Table 4.1: 80.
    coincidence_points : tuple of int
        P_1 < P_2 < ... <= horizon (steps), unevenly placed; each >= hu.
    hu : int
        Control horizon H_u (moves), >= 1.
    ts_s : float
        Sample time (s), Table 4.1: 0.05.
    r_w : float
        Small move weight added to Theta'Theta (regularisation), >= 0.
    integral_gain : float
        Gain of the decentralised integral add-on of Phase 0 (input unit per m s);
        0 switches it off.
    constraint_policy, solver, observer_alpha, observer_q, observer_r
        As in :class:`MpcConfig` (the observer is on the non-augmented model, Eq. 2.42).
    """

    t_ref_s: float = 5.0
    horizon: int = 80
    coincidence_points: tuple[int, ...] = (5, 10, 20, 40, 80)
    hu: int = 2
    ts_s: float = 0.05
    r_w: float = 1e-6
    integral_gain: float = 0.0
    constraint_policy: ConstraintPolicy = "first"
    solver: SolverName = "auto"
    observer_alpha: float = 0.7
    observer_q: float = 1.0
    observer_r: float = 1.0

    def __post_init__(self) -> None:
        if not (self.t_ref_s > 0.0 and math.isfinite(self.t_ref_s)):
            raise ValueError(f"t_ref_s must be finite and > 0, got {self.t_ref_s}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"horizon must be an int >= 1, got {self.horizon!r}")
        if not (isinstance(self.hu, int) and 1 <= self.hu <= self.horizon):
            raise ValueError(f"hu must be an int in [1, horizon], got {self.hu!r}")
        pts = tuple(self.coincidence_points)
        if len(pts) == 0:
            raise ValueError("coincidence_points must not be empty")
        if any(not isinstance(p, int) for p in pts):
            raise ValueError(f"coincidence_points must be ints, got {pts!r}")
        if list(pts) != sorted(set(pts)):
            raise ValueError(f"coincidence_points must be strictly increasing, got {pts!r}")
        if pts[0] < 1 or pts[-1] > self.horizon:
            raise ValueError(f"coincidence_points must lie in [1, horizon={self.horizon}]")
        if not (self.ts_s > 0.0 and math.isfinite(self.ts_s)):
            raise ValueError(f"ts_s must be finite and > 0, got {self.ts_s}")
        if not (self.r_w >= 0.0 and math.isfinite(self.r_w)):
            raise ValueError(f"r_w must be finite and >= 0, got {self.r_w}")
        if not (self.integral_gain >= 0.0 and math.isfinite(self.integral_gain)):
            raise ValueError(f"integral_gain must be finite and >= 0, got {self.integral_gain}")
        _check_names(self.constraint_policy, self.solver)
        if not 0.0 < self.observer_alpha <= 1.0:
            raise ValueError(f"observer_alpha must be in (0, 1], got {self.observer_alpha}")
        if not (self.observer_q > 0.0 and math.isfinite(self.observer_q)):
            raise ValueError(f"observer_q must be finite and > 0, got {self.observer_q}")
        if not (self.observer_r > 0.0 and math.isfinite(self.observer_r)):
            raise ValueError(f"observer_r must be finite and > 0, got {self.observer_r}")
        if self.r_w == 0.0 and self.hu > len(pts):
            raise ValueError("r_w must be > 0 when hu > len(coincidence_points)")
