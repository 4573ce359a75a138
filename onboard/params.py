"""The autopilot's parameter store: every tuning value, validated against its bounds, and the
PARAM protocol's view (index order).

The table (names, defaults, bounds, units, descriptions) is :data:`qball_common.param_table.
AUTOPILOT`, here as :data:`SPECS`. Names are at most 16 characters (MAVLink ``param_id``).
Values are floats on the wire (``MAV_PARAM_TYPE_REAL32``); enumerations are small integers
documented in :data:`ENUMS`.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import TypeVar

from qball_common.constants import CONTROLLERS as CONTROLLERS  # re-exported
from qball_common.constants import ENUMS  # the one table of names; the ground converts by it
from qball_common.constants import SOLVERS as SOLVERS  # re-exported
from qball_common.geo import GeoOrigin
from qball_common.param_table import AUTOPILOT
from qball_common.param_table import ParamSpec as ParamSpec  # re-exported

# The table itself is qball_common's, so the ground station describes what this serves without
# importing the autopilot: names, order (param_index), defaults, bounds, units, descriptions.
SPECS: tuple[ParamSpec, ...] = AUTOPILOT
SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


_Choice = TypeVar("_Choice", bound=str)


def geo_origin(params: ParamStore) -> GeoOrigin:
    """The global frame's origin from ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M."""
    return GeoOrigin(params["ORIGIN_LAT_DEG"], params["ORIGIN_LON_DEG"], params["ORIGIN_ALT_M"])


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
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:  # (a ValueError, which names no file)
                raise ParamError(f"{path}: not a TOML parameter file: {exc}") from None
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
