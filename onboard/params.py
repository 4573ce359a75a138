"""The autopilot's parameter table: every tuning value, its bounds, and the PARAM protocol's view.

Names are at most 16 characters (MAVLink ``param_id``). Values are floats on the wire
(``MAV_PARAM_TYPE_REAL32``); enumerations are small integers documented in :data:`ENUMS`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import TypeVar

from qball_common.constants import (  # the one table of names; the ground converts through it
    CONTROLLERS,
    ENUMS,
    SOLVERS,
)


@dataclasses.dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    min: float
    max: float
    description: str
    integer: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} longer than 16 characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(
                f"parameter {self.name}: default {self.default} outside [{self.min}, {self.max}]"
            )


_INF = math.inf
SPECS: tuple[ParamSpec, ...] = (
    # controller choice (live)
    ParamSpec(
        "CTRL_TYPE",
        0,
        0,
        len(CONTROLLERS) - 1,
        "outer loop: " + ", ".join(f"{i} {c}" for i, c in enumerate(CONTROLLERS)),
        True,
    ),
    ParamSpec(
        "MPC_SOLVER",
        0,
        0,
        len(SOLVERS) - 1,
        "QP solver: " + ", ".join(f"{i} {s}" for i, s in enumerate(SOLVERS)),
        True,
    ),
    ParamSpec(
        "MPC_CON_POL",
        0,
        0,
        1,
        "constraints on 0 the first move (thesis) or 1 the whole horizon",
        True,
    ),
    ParamSpec("MPC_TS_S", 0.05, 0.01, 0.2, "MPC sample time s (Table 4.1)"),
    ParamSpec("MPC_NP_XY", 80, 2, 200, "prediction horizon north/east (Table 4.1: 80)", True),
    ParamSpec("MPC_NC_XY", 6, 1, 20, "control horizon north/east", True),
    ParamSpec("MPC_NP_ALT", 40, 2, 200, "prediction horizon altitude", True),
    ParamSpec("MPC_NC_ALT", 4, 1, 20, "control horizon altitude", True),
    ParamSpec("MPC_RW_XY", 500.0, 0.0, 1e6, "move weight r_w north/east"),
    ParamSpec("MPC_RW_ALT", 0.02, 0.0, 1e6, "move weight r_w altitude"),
    ParamSpec("MPC_U_XY_MAX", 0.03, 0.001, 0.5, "bound on sin(tilt) north/east (section 4.2.2)"),
    ParamSpec("MPC_DU_XY_MAX", 0.06, 0.0005, 1.0, "bound on d sin(tilt) per MPC step"),
    ParamSpec("MPC_LIFT_MIN", -12.0, -40.0, 0.0, "Lift = 4T - mg lower bound N"),
    ParamSpec("MPC_LIFT_MAX", 4.0, 0.0, 40.0, "Lift upper bound N"),
    ParamSpec("MPC_DLIFT_MAX", 0.0, 0.0, 100.0, "bound on d Lift per step N, 0 = none (thesis)"),
    ParamSpec("MPC_ALT_YCON", 0, 0, 2, "altitude output constraint: 0 off, 1 soft, 2 hard", True),
    ParamSpec("MPC_ALT_YBAND", 0.05, 0.001, 10.0, "altitude output band around the set-point m"),
    ParamSpec("MPC_XY_YCON", 0, 0, 2, "north/east output constraint: 0 off, 1 soft, 2 hard", True),
    ParamSpec("MPC_XY_YBAND", 0.5, 0.001, 100.0, "north/east output band around the set-point m"),
    ParamSpec(
        "MPC_LAG_XY_S", 0.1, 0.0, 2.0, "inner-loop lag in the north/east model s (0 = thesis)"
    ),
    ParamSpec(
        "MPC_LAG_ALT_S",
        0.067,
        0.0,
        2.0,
        "motor lag in the altitude model s (1/w_motor; 0 = thesis)",
    ),
    ParamSpec(
        "MPC_OBS_A_XY",
        0.7,
        0.05,
        0.999,
        "north/east observer poles inside this radius (Eq. 2.49-2.51)",
    ),
    ParamSpec("MPC_OBS_A_ALT", 0.9, 0.05, 0.999, "altitude observer poles inside this radius"),
    ParamSpec(
        "EMPC_TREF_S", 5.0, 0.01, 50.0,
        "efficient MPC altitude reference time constant s (Table 4.1)",
    ),
    ParamSpec(
        "EMPC_TREF_XY_S", 1.0, 0.01, 50.0,
        "efficient MPC north/east reference time constant s (the thesis flew x/y on PID)",
    ),
    ParamSpec("EMPC_KI", 0.0, 0.0, 100.0, "efficient MPC decentralised integral gain (0 = off)"),
    ParamSpec("ATT_KI", 1.0, 0.0, 100.0, "attitude loop integral gain N m/(rad s) (0 = pure LQR)"),
    # model
    ParamSpec("MDL_MASS_KG", 1.4, 0.1, 20.0, "model mass kg (Table 3.1)"),
    ParamSpec("MDL_PAYLOAD_KG", 0.3, 0.0, 5.0, "payload mass kg carried at start"),
    ParamSpec("MDL_PLD_UPD", 0, 0, 1, "1: the model mass follows the payload state", True),
    ParamSpec(
        "MDL_MASS_EST", 1, 0, 1,
        "1: the model mass follows a thrust/weight step the IMU measures (onboard.health)", True,
    ),
    # trajectory
    ParamSpec("TKOFF_RATE_MS", 0.16, 0.01, 2.0, "take-off climb rate m/s (thesis: 0.8 m in 5 s)"),
    ParamSpec("LAND_RATE_MS", 0.3, 0.05, 2.0, "landing descent rate m/s"),
    ParamSpec("WP_RADIUS_M", 0.05, 0.005, 5.0, "waypoint acceptance radius m"),
    ParamSpec(
        "MIS_TKOFF_TMO_S", 15.0, 1.0, 600.0,
        "mission take-off: abort to LOITER if not within WP_RADIUS_M this long after the climb s",
    ),
    # fault tolerance
    ParamSpec("FTC_EFF", 1.0, 0.05, 1.0, "fault notice: actuator effectiveness now (section 4.4)"),
    ParamSpec("FTC_RELAX", 1, 0, 1, "relax du bounds on a fault notice", True),
    ParamSpec(
        "FTC_EST_EN", 0, 0, 1,
        "1: motor faults found, isolated and accommodated onboard from the IMU", True,
    ),
    ParamSpec(
        "AUTH_EN", 1, 0, 1,
        "1: a fault beyond the thrust authority -> controlled descent, land, disarm", True,
    ),
    ParamSpec(
        "AUTH_MARGIN", 0.1, 0.0, 1.0,
        "authority lost below this margin: 4 min(motor max thrust) / weight - 1",
    ),
    ParamSpec("AUTH_DSC_MS", 0.3, 0.05, 1.0, "controlled descent rate bound m/s"),
    ParamSpec(
        "AUTH_TD_MS", 1.0, 0.1, 5.0,
        "authority lost: a level touchdown up to this descent rate is a landing m/s",
    ),
    ParamSpec("SYS_FAILURE_EN", 0, 0, 1, "allow MAV_CMD_INJECT_FAILURE (as PX4)", True),
    # failsafes
    ParamSpec("FS_SP_TMO_S", 1.0, 0.1, 60.0, "GUIDED set-point stream loss timeout s (wall clock)"),
    ParamSpec("FS_GCS_TMO_S", 5.0, 0.5, 600.0, "ground heartbeat loss timeout s (wall clock)"),
    ParamSpec("FS_GCS_ENABLE", 1, 0, 1, "ground-loss failsafe -> LAND", True),
    ParamSpec(
        "FS_SIM_TMO_S", 0.5, 0.05, 60.0, "vehicle (emulator) link loss timeout s (wall clock)"
    ),
    ParamSpec("FS_TILT_RAD", 0.35, 0.05, 1.5, "tilt beyond which attitude recovery takes over rad"),
    ParamSpec("FS_BATT_V", 10.5, 0.0, 30.0, "low battery voltage -> LAND (0 = off)"),
    ParamSpec("FENCE_ENABLE", 1, 0, 1, "box geofence -> LOITER at the fence", True),
    ParamSpec("FENCE_XY_M", 5.0, 0.5, 1000.0, "fence half-width north/east around home m"),
    ParamSpec("FENCE_ALT_M", 3.0, 0.3, 1000.0, "fence ceiling m"),
    ParamSpec("GCS_SYSID", 255, 1, 255, "the ground sysid allowed to command", True),
    ParamSpec("TELEM_RATE_HZ", 20, 1, 100, "telemetry rate (vehicle time) Hz", True),
    ParamSpec(
        "TELEM_CTL_HZ", 20, 1, 500, "SERVO_OUTPUT_RAW and TICK_US rate (vehicle time) Hz", True
    ),
    ParamSpec("ENV_TILT_RAD", 0.2618, 0.01, 1.5, "flight envelope |roll|,|pitch| rad (15 deg)"),
    # -- issue 12: ground stations and ground-side safety --
    ParamSpec("FENCE_MARGIN_M", 0.5, 0.05, 100.0,
              "fence hysteresis: re-arm this far inside, hold 1.5x inside m"),
    ParamSpec("GCS_STRICT", 0, 0, 1,
              "1: only GCS_SYSID commands; 0: also any GCS heartbeat (type 6)", True),
    ParamSpec("CRASH_TMO_S", 0.5, 0.05, 10.0,
              "crash: on the floor, errors out of bounds this long -> disarm s"),
    ParamSpec("CRASH_ALT_ERR_M", 0.3, 0.05, 10.0,
              "crash: altitude error (reference - estimate) bound on the floor m"),
)
SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


_Choice = TypeVar("_Choice", bound=str)


class ParamError(ValueError):
    """A parameter name that does not exist or a value outside its bounds."""


class ParamStore:
    """Values by name with a fixed index order; ``set`` validates and reports changes."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._values: dict[str, float] = {s.name: float(s.default) for s in SPECS}
        self.version = 0
        for name, value in (overrides or {}).items():
            self.set(name, value)

    @classmethod
    def from_toml(cls, path: str | Path) -> ParamStore:
        """Load ``NAME = value`` pairs (top level or under ``[params]``) from a TOML file."""
        with open(path, "rb") as f:
            data = tomllib.load(f)
        table = data.get("params", data)
        values: dict[str, float] = {}
        for name, value in table.items():
            if isinstance(value, str) and name in ENUMS:
                if value not in ENUMS[name]:
                    raise ParamError(f"{path}: {name} = {value!r}: not one of {ENUMS[name]}")
                value = ENUMS[name].index(value)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ParamError(f"{path}: {name} = {value!r}: not a number")
            values[name] = float(value)
        return cls(values)

    def __len__(self) -> int:
        return len(SPECS)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(round(self._values[name]))

    def enum(self, name: str) -> str:
        return ENUMS[name][self.get_int(name)]

    def choice(self, name: str, options: tuple[_Choice, ...]) -> _Choice:
        """:meth:`enum` typed by its options, e.g. ``choice("MPC_SOLVER", SOLVERS)``."""
        if ENUMS.get(name) is not options:
            raise ParamError(f"{name} is not an enumeration of {options}")
        return options[self.get_int(name)]

    def index_of(self, name: str) -> int:
        for i, s in enumerate(SPECS):
            if s.name == name:
                return i
        raise ParamError(f"no parameter {name!r}")

    def by_index(self, index: int) -> tuple[str, float]:
        if not 0 <= index < len(SPECS):
            raise ParamError(f"parameter index {index} outside 0..{len(SPECS) - 1}")
        name = SPECS[index].name
        return name, self._values[name]

    def check(self, name: str, value: float) -> float:
        """The value as it would be stored, or ParamError naming what is wrong."""
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            raise ParamError(f"no parameter {name!r}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if not spec.min <= value <= spec.max:
            raise ParamError(f"{name}: value {value} outside [{spec.min}, {spec.max}]")
        if spec.integer:
            if abs(value - round(value)) > 1e-6:
                raise ParamError(f"{name}: value {value} must be an integer")
            value = float(round(value))
        return float(value)

    def set(self, name: str, value: float) -> bool:
        """Validate and store; True when the value changed."""
        value = self.check(name, float(value))
        changed = self._values[name] != value
        if changed:
            self._values[name] = value
            self.version += 1
        return changed

    def items(self) -> list[tuple[str, float]]:
        return [(s.name, self._values[s.name]) for s in SPECS]
