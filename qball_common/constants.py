"""Names and numbers every program shares: the autopilot's enumerations, gravity, the HiQ PWM range.

Pure (imports only ``typing``), so the control library may import it too. The emulator's own
physical parameters stay in ``sim_vehicle/qball_x4.toml`` with their units and sources; a test
checks that the ones named here agree with it.
"""

from __future__ import annotations

from typing import Literal, get_args

# The autopilot's enumerations. On the wire a PARAM_SET carries the index into the one tuple:
# convert with enum_index / ENUMS, never with a copy of the list.
ControllerName = Literal["mpc", "mpc-efficient", "pid", "gs-pid", "lqr"]
SolverName = Literal["auto", "hildreth", "osqp", "daqp", "closed-form"]
ConstraintPolicy = Literal["first", "horizon"]
CONTROLLERS: tuple[ControllerName, ...] = get_args(ControllerName)
SOLVERS: tuple[SolverName, ...] = get_args(SolverName)
CONSTRAINT_POLICIES: tuple[ConstraintPolicy, ...] = get_args(ConstraintPolicy)
# The controllers whose QPs MPC_SOLVER picks; the baselines (PID, GS-PID, LQR) solve none.
QP_CONTROLLERS: tuple[ControllerName, ...] = ("mpc", "mpc-efficient")
ENUMS: dict[str, tuple[str, ...]] = {
    "CTRL_TYPE": CONTROLLERS,
    "MPC_SOLVER": SOLVERS,
    "MPC_CON_POL": CONSTRAINT_POLICIES,
}

G_M_S2 = 9.81  # standard gravity, as the thesis computes with it
K_MOTOR_N = 120.0  # Table 3.1: steady-state thrust per unit duty above the dead band, Eq. (3.7)
DUTY_DEADBAND = 0.06  # HiQ: the lowest PWM duty, motor stop; thrust grows above it (Eq. 3.7)
DUTY_IDLE = 0.0605  # armed on the ground: just above the dead band, the motors spin
DUTY_MAX = 0.1  # HiQ full scale; HIL_ACTUATOR_CONTROLS carries duty / DUTY_MAX
US_PER_DUTY = 20000.0  # SERVO_OUTPUT_RAW: servoN_raw = round(duty * US_PER_DUTY) (20 ms period)


def enum_index(param: str, name: str) -> int:
    """The value of enumeration parameter ``param`` (e.g. ``CTRL_TYPE``) that selects ``name``."""
    options = ENUMS[param]
    if name not in options:
        raise ValueError(f"{param}: {name!r} is not one of {', '.join(options)}")
    return options.index(name)
