"""The contract of the control library: the values and protocols every controller shares.

Axes, in NED (see ``qball_common.frames``):

* ``"north"``: output north position m, input u = sin(theta_thesis) = -sin(pitch_ned);
  Eq. (3.9): north'' = g * u (u1 ~ m g in level flight).
* ``"east"``: output east position m, input u = sin(phi_thesis) = sin(roll_ned);
  Eq. (3.10) in NED: east'' = g * u.
* ``"alt"``: output altitude m (= -z_ned), input u = Lift = 4T - m g in N;
  Eq. (3.11): alt'' = Lift / m.

Every outer-loop controller (MPC, efficient MPC, PID, GS-PID, LQR) is an
:class:`AxisController`: it is called once per its own sample time with the measured output
and returns an :class:`AxisCommand`. It holds its own observer; it does no I/O and reads no
clock (time comes in as ``t_s``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from onboard.control.config import AxisLimits

FloatArray = NDArray[np.float64]
Vector = FloatArray | Sequence[float]  # a small vector an API also takes as a list or tuple
Axis = Literal["north", "east", "alt"]
AXES: tuple[Axis, ...] = ("north", "east", "alt")


@dataclasses.dataclass(frozen=True, slots=True)
class DiscreteModel:
    """x(k+1) = A x(k) + B u(k), y = C x(k), sampled at ``ts_s`` (ZOH)."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    ts_s: float


@dataclasses.dataclass(frozen=True, slots=True)
class Solution:
    """What a QP solver returns.

    ``status`` is one of ``"optimal"``, ``"max_iter"`` (cap reached, best iterate returned),
    ``"infeasible"`` (fallback applied), ``"error"`` (fallback applied).
    ``du`` is the whole move sequence (length Nc); ``active_set`` the indices of the
    constraint rows active at the answer.
    """

    du: FloatArray
    status: str
    iterations: int
    solve_time_s: float
    active_set: tuple[int, ...] = ()

    @property
    def ok(self) -> bool:
        return self.status == "optimal"


@dataclasses.dataclass(frozen=True, slots=True)
class AxisReference:
    """Set-point of one axis: a constant, or a trajectory over the horizon.

    ``setpoint`` is the value now; ``trajectory`` (optional) the set-points at k+1..k+Np
    when the path is known; ``rate`` an optional velocity feed-forward (m/s).
    """

    setpoint: float
    trajectory: FloatArray | None = None
    rate: float = 0.0


@dataclasses.dataclass(frozen=True, slots=True)
class AxisCommand:
    """Output of an outer-loop controller for one axis.

    ``u`` is applied (already within its hard bounds); ``du`` = u - u_prev;
    ``solution`` is set for QP-based controllers; ``predicted`` the predicted outputs over
    the horizon (for telemetry), or None; ``estimate`` the observer's [position, velocity].
    """

    u: float
    du: float
    solution: Solution | None = None
    predicted: FloatArray | None = None
    estimate: tuple[float, float] = (0.0, 0.0)


class AxisController(Protocol):
    """One outer-loop controller of one axis (MPC, efficient MPC, PID, GS-PID, LQR).

    Every member is required. The capabilities only some controllers have are members too,
    with a documented no-op where a controller lacks them (``AxisControllerBase`` holds those
    defaults), so the autopilot calls them without asking what it holds.
    """

    @property
    def ts_s(self) -> float:
        """Sample time (s)."""
        ...

    @property
    def schedules_on_payload(self) -> bool:
        """True when :meth:`set_payload` reschedules the controller (GS-PID); the others are
        rebuilt for a new mass instead."""
        ...

    predict_horizon: bool
    """Fill ``AxisCommand.predicted`` on every step (False: on demand, by
    :meth:`predicted_horizon`). Controllers without a horizon ignore it."""

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        """One control step at time ``t_s`` with the measured output ``y_meas``."""
        ...

    def reset(self, y_meas: float, u_prev: float) -> None:
        """Re-initialise the state (observer, integrators) for a bumpless start from
        ``u_prev`` at output ``y_meas``."""
        ...

    def set_effectiveness(self, effectiveness: float, relax_du: bool = True) -> None:
        """Fault notice (section 4.4.2): actuator effectiveness is now ``effectiveness``
        in (0, 1]; update the model gain and, if ``relax_du``, relax the du bounds."""
        ...

    def set_limits(self, limits: AxisLimits) -> None:
        """New u/du/output bounds, state kept (the MPCs' output band, Eq. 2.35)."""
        ...

    def set_payload(self, attached: bool) -> None:
        """The payload is now ``attached`` (or released)."""
        ...

    def predicted_horizon(self) -> FloatArray | None:
        """The last step's predicted outputs over the horizon; None without a horizon."""
        ...

    def carry_observer(self, old: AxisController) -> None:
        """After :meth:`reset`, take over ``old``'s observer estimate (a live rebuild of the same
        kind of controller keeps its estimated increments: no bump)."""
        ...

    def note_input_offset(self, offset: float) -> None:
        """The actuators now deliver ``offset`` (input units) more than this controller's last
        input: a rebuild for a new mass or thrust moved the input's base while the motors still
        lag at the old thrust. A model with an actuator-lag state takes it into its observer."""
        ...


class AxisControllerBase:
    """The no-op defaults of the optional ``AxisController`` members; a controller that has
    the capability overrides the member."""

    predict_horizon: bool = False  # no horizon to predict
    schedules_on_payload: bool = False

    def set_limits(self, limits: AxisLimits) -> None:
        """No output constraints: the u bounds are fixed when the controller is built, and a
        parameter change rebuilds it."""

    def set_payload(self, attached: bool) -> None:
        """Not scheduled on the payload: a new design mass means a rebuild (MDL_PLD_UPD)."""

    def predicted_horizon(self) -> FloatArray | None:
        return None

    def carry_observer(self, old: AxisController) -> None:
        """Nothing to carry: :meth:`reset` starts the estimate at the measurement."""

    def note_input_offset(self, offset: float) -> None:
        """No actuator state in the model: the feedback absorbs the offset."""


class QpSolver(Protocol):
    """min 0.5 x'Hx + f'x  s.t.  A x <= b. Set up once per H/A pattern, solved per step."""

    name: str

    def solve(self, H: FloatArray, f: FloatArray, A: FloatArray, b: FloatArray) -> Solution: ...
