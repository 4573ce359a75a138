"""Builds the three outer-loop axis controllers from the parameter table.

The controllers come from the control library (``onboard.control``); this module only maps
parameters to their configurations, so a parameter change rebuilds them with the state carried
over (``reset(y, u_prev)``: bumpless, no jump larger than the du bound).
"""

from __future__ import annotations

import dataclasses
import math

from onboard.control.types import Axis, AxisController
from onboard.params import ParamStore
from qball_common.constants import CONSTRAINT_POLICIES, CONTROLLERS, QP_CONTROLLERS, SOLVERS


@dataclasses.dataclass(frozen=True, slots=True)
class OuterConfig:
    """What the outer loop needs to know besides the parameter table."""

    mass_kg: float
    tick_dt_s: float


def output_limits(params: ParamStore, axis: Axis, setpoint: float | None):
    """The u/du bounds of ``axis`` with, when configured and ``setpoint`` is given, a y band."""
    from onboard.control.config import AxisLimits

    if axis == "alt":
        dmax = params["MPC_DLIFT_MAX"]
        du = dmax if dmax > 0 else math.inf
        ycon = params.get_int("MPC_ALT_YCON")
        band = params["MPC_ALT_YBAND"]
        return AxisLimits(
            u_min=params["MPC_LIFT_MIN"],
            u_max=params["MPC_LIFT_MAX"],
            du_min=-du,
            du_max=du,
            y_min=(setpoint - band) if (ycon and setpoint is not None) else None,
            y_max=(setpoint + band) if (ycon and setpoint is not None) else None,
            y_soft=ycon != 2,
        )
    umax, dumax = params["MPC_U_XY_MAX"], params["MPC_DU_XY_MAX"]
    ycon = params.get_int("MPC_XY_YCON")
    band = params["MPC_XY_YBAND"]
    return AxisLimits(
        u_min=-umax,
        u_max=umax,
        du_min=-dumax,
        du_max=dumax,
        y_min=(setpoint - band) if (ycon and setpoint is not None) else None,
        y_max=(setpoint + band) if (ycon and setpoint is not None) else None,
        y_soft=ycon != 2,
    )


def build_axis_controller(params: ParamStore, axis: Axis, mass_kg: float) -> AxisController:
    """One axis controller of the type named by ``CTRL_TYPE``."""
    kind = params.choice("CTRL_TYPE", CONTROLLERS)
    ts_s = params["MPC_TS_S"]
    limits = output_limits(params, axis, None)
    xy = axis != "alt"
    if kind in QP_CONTROLLERS:
        from onboard.control.config import EfficientMpcConfig, MpcConfig
        from onboard.control.models import axis_discrete

        lag = params["MPC_LAG_XY_S" if xy else "MPC_LAG_ALT_S"]
        model = axis_discrete(axis, mass_kg, ts_s, lag_s=lag)
        if kind == "mpc":
            from onboard.control.mpc import IntegralMpc

            cfg = MpcConfig(
                np_=params.get_int("MPC_NP_XY" if xy else "MPC_NP_ALT"),
                nc=params.get_int("MPC_NC_XY" if xy else "MPC_NC_ALT"),
                r_w=params["MPC_RW_XY" if xy else "MPC_RW_ALT"],
                ts_s=ts_s,
                constraint_policy=params.choice("MPC_CON_POL", CONSTRAINT_POLICIES),
                solver=params.choice("MPC_SOLVER", SOLVERS),
                observer_alpha=params["MPC_OBS_A_XY" if xy else "MPC_OBS_A_ALT"],
            )
            return IntegralMpc(axis, model, cfg, limits)
        from onboard.control.efficient import EfficientMpc

        ecfg = EfficientMpcConfig(
            t_ref_s=params["EMPC_TREF_XY_S" if xy else "EMPC_TREF_S"],
            integral_gain=params["EMPC_KI"],
            solver=params.choice("MPC_SOLVER", SOLVERS),
        )
        return EfficientMpc(axis, model, ecfg, limits)
    bounds = {"u_min": limits.u_min, "u_max": limits.u_max}
    if kind == "pid":
        from onboard.control.baselines_config import default_pid_config
        from onboard.control.pid import Pid

        return Pid(axis, dataclasses.replace(default_pid_config(axis, mass_kg, ts_s), **bounds))
    if kind == "gs-pid":
        from onboard.control.baselines_config import default_gs_pid_configs
        from onboard.control.pid import GainScheduledPid

        # Scheduled on the payload: Lift is referenced to the empty mass, the loaded entry
        # carries the payload weight as trim (see baselines_config).
        empty = params["MDL_MASS_KG"]
        configs = default_gs_pid_configs(axis, empty, params["MDL_PAYLOAD_KG"], ts_s)
        configs = {m: dataclasses.replace(c, **bounds) for m, c in configs.items()}
        return GainScheduledPid(axis, configs, mass_kg=mass_kg)
    if kind == "lqr":
        from onboard.control.baselines_config import default_lqr_config
        from onboard.control.lqr import LqrTracker

        return LqrTracker(
            axis, mass_kg, dataclasses.replace(default_lqr_config(axis, ts_s), **bounds)
        )
    raise ValueError(f"unknown controller {kind!r}")
