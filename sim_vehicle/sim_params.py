"""The emulator's own parameters (fault and world), as the PARAM protocol names them.

Pure: a table of :class:`ParamSpec` that read and write a :class:`Simulator`. The process
serves it over MAVLink (``PARAM_REQUEST_LIST``/``READ``/``SET``); tests drive it directly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from sim_vehicle.simulator import Simulator


@dataclasses.dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), inclusive range, integer-valued or not, and its
    accessors on a simulator."""

    name: str
    min_value: float
    max_value: float
    integer: bool
    get: Callable[[Simulator], float]
    set: Callable[[Simulator, float], None]
    doc: str


def _eff_getter(i: int) -> Callable[[Simulator], float]:
    return lambda sim: sim.fault_effectiveness[i]


def _eff_setter(i: int) -> Callable[[Simulator, float], None]:
    return lambda sim, v: sim.set_motor_effectiveness(i + 1, v)


def _set_fault_t(sim: Simulator, v: float) -> None:
    if v < 0:
        sim.clear_scheduled_fault()
    elif v < sim.t_s:  # it would fire at once, which no one asking for a time means
        raise ValueError(f"{v:g} s is in the past (vehicle t={sim.t_s:.2f} s)")
    else:
        eff, mask = sim.fault_plan
        sim.schedule_fault(v, eff, mask)


def _set_fault_eff(sim: Simulator, v: float) -> None:
    sim.set_fault_plan(effectiveness=v)


def _set_fault_mask(sim: Simulator, v: float) -> None:
    sim.set_fault_plan(mask=int(v))


def _replace(field: str, conv: Callable[[float], Any] = float
             ) -> Callable[[Simulator, float], None]:
    return lambda sim, v: sim.set_params(sim.params.replace(**{field: conv(v)}))


def _set_hold(sim: Simulator, v: float) -> None:
    sim.hold = bool(round(v))


def _set_hold_at(sim: Simulator, v: float) -> None:
    sim.hold_at_s = None if v < 0 else float(v)


PARAMS: tuple[ParamSpec, ...] = (
    *(ParamSpec(f"SIM_MOT{i + 1}_EFF", 0.0, 1.0, False, _eff_getter(i), _eff_setter(i),
                f"motor {i + 1} effectiveness (fault), applied now") for i in range(4)),
    ParamSpec("SIM_FLT_T_S", -1.0, 1e6, False,
              lambda s: s.scheduled_fault[0] if s.scheduled_fault is not None else -1.0,
              _set_fault_t, "scheduled fault time, s of simulation (-1 = none)"),
    ParamSpec("SIM_FLT_EFF", 0.0, 1.0, False, lambda s: s.fault_plan[0],
              _set_fault_eff, "effectiveness applied at SIM_FLT_T_S"),
    ParamSpec("SIM_FLT_MASK", 1.0, 15.0, True, lambda s: float(s.fault_plan[1]),
              _set_fault_mask, "motors of the scheduled fault, bit 0 = motor 1"),
    ParamSpec("SIM_PAYLOAD_KG", 0.0, 1.0, False, lambda s: s.params.payload_kg,
              _replace("payload_kg"), "payload mass while attached, kg"),
    ParamSpec("SIM_BATT_EN", 0.0, 1.0, True, lambda s: float(s.params.batt_enabled),
              _replace("batt_enabled", lambda v: bool(round(v))),
              "1 = motor effectiveness follows battery voltage"),
    ParamSpec("SIM_NOISE_EN", 0.0, 1.0, True, lambda s: float(s.params.noise_enabled),
              _replace("noise_enabled", lambda v: bool(round(v))), "1 = sensor noise and bias"),
    ParamSpec("SIM_MASS_KG", 0.5, 5.0, False, lambda s: s.params.mass_kg,
              _replace("mass_kg"), "body mass without payload, kg (model-error scenario)"),
    ParamSpec("SIM_MOCAP_LAT_MS", 0.0, 500.0, False, lambda s: s.params.mocap_latency_ms,
              _replace("mocap_latency_ms"), "mocap latency, ms (rounded to frames)"),
    ParamSpec("SIM_MOCAP_DROP", 0.0, 1.0, False, lambda s: s.params.mocap_drop_prob,
              _replace("mocap_drop_prob"), "mocap dropout probability per sample"),
    ParamSpec("SIM_HOLD", 0.0, 1.0, True, lambda s: float(s.hold), _set_hold,
              "lockstep: 1 = time held at the current frame (start with --hold), 0 = run"),
    ParamSpec("SIM_HOLD_AT_S", -1.0, 1e6, False,
              lambda s: -1.0 if s.hold_at_s is None else s.hold_at_s, _set_hold_at,
              "lockstep: hold time once it reaches this many s (-1 = never): a flight ends "
              "there however far behind the ground is"),
    # Campaigns disperse the motors around Table 3.1 (Eq. 3.7): gain and bandwidth of the plant.
    ParamSpec("SIM_KMOT_N", 10.0, 1000.0, False, lambda s: s.params.k_motor_n,
              _replace("k_motor_n"), "motor gain K_motor, N per unit duty (Eq. 3.7)"),
    ParamSpec("SIM_WMOT_RAD_S", 1.0, 1000.0, False, lambda s: s.params.w_motor_rad_s,
              _replace("w_motor_rad_s"), "motor bandwidth w_motor, rad/s (Eq. 3.7)"),
)
PARAM_INDEX: dict[str, int] = {p.name: i for i, p in enumerate(PARAMS)}


class ParamError(ValueError):
    """A refused PARAM_SET: unknown name, NaN or out of range (message says which)."""


def get_param(sim: Simulator, name: str) -> float:
    """Current value of parameter ``name``; raises :class:`ParamError` if unknown."""
    if name not in PARAM_INDEX:
        raise ParamError(f"{name}: unknown parameter")
    return float(PARAMS[PARAM_INDEX[name]].get(sim))


def set_param(sim: Simulator, name: str, value: float) -> float:
    """Validate and apply; returns the value now held. Raises :class:`ParamError`."""
    if name not in PARAM_INDEX:
        raise ParamError(f"{name}: unknown parameter")
    spec = PARAMS[PARAM_INDEX[name]]
    if not isinstance(value, int | float) or not math.isfinite(value):
        raise ParamError(f"{name}: {value!r} is not a finite number")
    if not spec.min_value <= value <= spec.max_value:
        raise ParamError(f"{name}: {value:g} outside {spec.min_value:g}..{spec.max_value:g}")
    if spec.integer and value != round(value):
        raise ParamError(f"{name}: {value:g} must be an integer")
    try:
        spec.set(sim, float(value))
    except ValueError as exc:
        raise ParamError(f"{name}: {exc}") from exc
    sim.emit_event("param", f"{name}={value:g}")
    return get_param(sim, name)
