"""The parameters a campaign may disperse, and their defaults, from the programs' own tables.

The emulator's ``SIM_*`` table (:data:`sim_vehicle.sim_params.PARAMS`, read off a simulator
built from the shipped ``qball_x4.toml``) and the autopilot's (:data:`onboard.params.SPECS`),
never a copy. The parameters the runner itself sets (time hold, controller and solver choice)
are left out: a spec chooses controllers and solvers by name.
"""

from __future__ import annotations

import functools

RUNNER_OWNED = frozenset({"SIM_HOLD", "SIM_HOLD_AT_S", "CTRL_TYPE", "MPC_SOLVER"})


@functools.cache
def param_defaults() -> dict[str, float]:
    """Name -> default value of every parameter a spec may disperse."""
    from onboard.params import SPECS
    from sim_vehicle.params import VehicleParams
    from sim_vehicle.sim_params import PARAMS, get_param
    from sim_vehicle.simulator import Simulator

    sim = Simulator(VehicleParams.load(), seed=0)
    out = {p.name: get_param(sim, p.name) for p in PARAMS}
    out.update({s.name: float(s.default) for s in SPECS})
    return {k: v for k, v in out.items() if k not in RUNNER_OWNED}


def known_params() -> frozenset[str]:
    return frozenset(param_defaults())


@functools.cache
def integer_params() -> frozenset[str]:
    """The dispersible parameters that take whole numbers only (the programs refuse others)."""
    from onboard.params import SPECS
    from sim_vehicle.sim_params import PARAMS

    names = {p.name for p in PARAMS if p.integer} | {s.name for s in SPECS if s.integer}
    return frozenset(names - RUNNER_OWNED)


def is_sim_param(name: str) -> bool:
    """Emulator parameters go to component 25 (the scenario's ``[sim]`` table)."""
    return name.startswith("SIM_")
