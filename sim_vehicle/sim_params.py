"""The emulator's own parameters (fault and world), as the PARAM protocol names them.

Pure: a table of :class:`ParamSpec` that read and write a :class:`Simulator`; names, order,
bounds, units and descriptions are :data:`qball_common.param_table.SIMULATOR`. The process
serves it over MAVLink (``PARAM_REQUEST_LIST``/``READ``/``SET``); tests drive it directly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from qball_common.param_table import SIMULATOR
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
    unit: str = ""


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


_ACCESSORS: dict[str, tuple[Callable[[Simulator], float], Callable[[Simulator, float], None]]] = {
    **{f"SIM_MOT{i + 1}_EFF": (_eff_getter(i), _eff_setter(i)) for i in range(4)},
    "SIM_FLT_T_S": (lambda s: s.scheduled_fault[0] if s.scheduled_fault is not None else -1.0,
                    _set_fault_t),
    "SIM_FLT_EFF": (lambda s: s.fault_plan[0], _set_fault_eff),
    "SIM_FLT_MASK": (lambda s: float(s.fault_plan[1]), _set_fault_mask),
    "SIM_PAYLOAD_KG": (lambda s: s.params.payload_kg, _replace("payload_kg")),
    "SIM_BATT_EN": (lambda s: float(s.params.batt_enabled),
                    _replace("batt_enabled", lambda v: bool(round(v)))),
    "SIM_NOISE_EN": (lambda s: float(s.params.noise_enabled),
                     _replace("noise_enabled", lambda v: bool(round(v)))),
    "SIM_MASS_KG": (lambda s: s.params.mass_kg, _replace("mass_kg")),
    "SIM_MOCAP_LAT_MS": (lambda s: s.params.mocap_latency_ms, _replace("mocap_latency_ms")),
    "SIM_MOCAP_DROP": (lambda s: s.params.mocap_drop_prob, _replace("mocap_drop_prob")),
    "SIM_HOLD": (lambda s: float(s.hold), _set_hold),
    "SIM_HOLD_AT_S": (lambda s: -1.0 if s.hold_at_s is None else s.hold_at_s, _set_hold_at),
    "SIM_KMOT_N": (lambda s: s.params.k_motor_n, _replace("k_motor_n")),
    "SIM_WMOT_RAD_S": (lambda s: s.params.w_motor_rad_s, _replace("w_motor_rad_s")),
}
# Names, order, bounds, units and descriptions: qball_common's table (the ground describes the
# parameters from it); what each one does to the simulator: _ACCESSORS.
PARAMS: tuple[ParamSpec, ...] = tuple(
    ParamSpec(t.name, t.min, t.max, t.integer, *_ACCESSORS[t.name], t.description, t.unit)
    for t in SIMULATOR
)
if set(_ACCESSORS) != {p.name for p in PARAMS}:
    raise RuntimeError(f"emulator parameters without a table entry: "
                       f"{sorted(set(_ACCESSORS) - {p.name for p in PARAMS})}")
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
