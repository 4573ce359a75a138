"""Names every program shares: the autopilot's enumerations.

Pure (imports only ``typing``), so the control library may import it too.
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
ENUMS: dict[str, tuple[str, ...]] = {
    "CTRL_TYPE": CONTROLLERS,
    "MPC_SOLVER": SOLVERS,
    "MPC_CON_POL": CONSTRAINT_POLICIES,
}


def enum_index(param: str, name: str) -> int:
    """The value of enumeration parameter ``param`` (e.g. ``CTRL_TYPE``) that selects ``name``."""
    options = ENUMS[param]
    if name not in options:
        raise ValueError(f"{param}: {name!r} is not one of {', '.join(options)}")
    return options.index(name)
