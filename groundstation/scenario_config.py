"""Scenario files: ``groundstation/scenarios/NAME.toml`` loaded into a validated :class:`Scenario`.

A scenario is data: emulator parameters (``[sim]``, ``SIM_*``), autopilot parameters
(``[onboard]``), the mission (delay_until, takeoff, waypoint, gripper, land), scheduled faults,
the metrics' hold windows and what the flight must do (``[expect]``,
:mod:`groundstation.validation`). Errors name the file and the key. No process, no socket.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from groundstation.missions import MissionItem
from groundstation.validation import Expectations, ExpectError
from qball_common.constants import CONTROLLERS as CONTROLLERS  # re-exported: users' scripts
from qball_common.constants import SOLVERS as SOLVERS  # take the names from here
from qball_common.link import mavlink

__all__ = ["FAULT_NOTICE_DELAY_S", "REMOVED_KEYS", "SIM_PARAM_PREFIX", "Scenario",
           "ScenarioError", "list_scenarios", "load_scenario", "scenario_dir"]

REMOVED_KEYS = {
    "tracking_window_s": "tracking error is over every sample from the take-off command to the "
    "end; declare hover holds as hold_windows_s",
    "steady_window_s": "use hold_windows_s = [[start, end], ...]",
}
SIM_PARAM_PREFIX = "SIM_"
# The diagnosis unit's delay: with ``fault_notice_eff`` the runner gives the autopilot the fault
# notice this long after the emulator's scheduled fault (SIM_FLT_T_S), on the vehicle clock.
# The thesis assumes a diagnosis unit and gives no delay (section 4.4.2); 0.2 s is ten outer
# periods, a fast detector's figure. A scenario sets its own with ``fault_notice_delay_s``.
FAULT_NOTICE_DELAY_S = 0.2


class ScenarioError(RuntimeError):
    """A scenario that could not be loaded, or a flight that failed (the message says why)."""


@dataclasses.dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    figures: str
    duration_s: float
    hold_windows_s: tuple[tuple[float, float], ...]
    expect: Expectations
    tilt_limit_rad: float
    payload_kg: float
    sim_params: dict[str, float]
    onboard_params: dict[str, float]
    mission: tuple[MissionItem, ...]
    fault_notice_eff: float | None
    fault_notice_delay_s: float
    takeoff_alt_m: float | None
    source: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ScenarioError(f"{self.source}: duration_s must be > 0, got {self.duration_s}")
        for a, b in self.hold_windows_s:
            if not 0 <= a < b <= self.duration_s:
                raise ScenarioError(
                    f"{self.source}: hold_windows_s: [{a}, {b}] must have 0 <= start < end <= "
                    f"duration_s ({self.duration_s})"
                )
        if not self.mission:
            raise ScenarioError(f"{self.source}: no mission items")
        if not (math.isfinite(self.fault_notice_delay_s) and self.fault_notice_delay_s >= 0):
            raise ScenarioError(f"{self.source}: fault_notice_delay_s must be >= 0, got "
                                f"{self.fault_notice_delay_s}")
        if self.fault_notice_eff is not None and self.fault_notice_at_s is None:
            raise ScenarioError(f"{self.source}: fault_notice_eff needs a scheduled fault "
                                f"([sim] SIM_FLT_T_S >= 0)")

    @property
    def fault_notice_at_s(self) -> float | None:
        """Vehicle time of the fault notice: the scheduled fault plus the diagnosis delay
        (None without ``fault_notice_eff`` or a scheduled fault)."""
        t_fault = self.sim_params.get("SIM_FLT_T_S")
        if self.fault_notice_eff is None or t_fault is None or t_fault < 0:
            return None
        return t_fault + self.fault_notice_delay_s


def scenario_dir() -> Path:
    return Path(str(resources.files("groundstation") / "scenarios"))


def list_scenarios() -> list[Scenario]:
    return [load_scenario(p.stem) for p in sorted(scenario_dir().glob("*.toml"))]


def _mission_item(seq: int, entry: dict[str, Any], where: str) -> tuple[MissionItem, float | None]:
    m = mavlink
    cmd = entry.get("cmd")
    local = m.MAV_FRAME_LOCAL_NED

    def num(key: str, default: float | None = None) -> float:
        v = entry.get(key, default)
        if (
            v is None
            or isinstance(v, bool)
            or not isinstance(v, int | float)
            or not math.isfinite(v)
        ):
            raise ScenarioError(
                f"{where}: mission item {seq} ({cmd}): {key} must be a finite number"
            )
        return float(v)

    if cmd == "delay_until":
        t = num("t_s")
        h, rem = divmod(t, 3600.0)
        mi, s = divmod(rem, 60.0)
        return MissionItem(
            seq, local, m.MAV_CMD_NAV_DELAY, param1=-1, param2=h, param3=mi, param4=s
        ), None
    if cmd == "delay":
        return MissionItem(seq, local, m.MAV_CMD_NAV_DELAY, param1=num("s")), None
    if cmd == "takeoff":
        alt = num("alt_m")
        return MissionItem(seq, local, m.MAV_CMD_NAV_TAKEOFF, z=-alt), alt
    if cmd == "waypoint":
        return MissionItem(
            seq,
            local,
            m.MAV_CMD_NAV_WAYPOINT,
            param1=num("hold_s", 0.0),
            param2=num("radius_m", 0.0),
            x=num("n"),
            y=num("e"),
            z=-num("alt_m"),
        ), None
    if cmd == "land":
        return MissionItem(seq, local, m.MAV_CMD_NAV_LAND, x=num("n", 0.0), y=num("e", 0.0)), None
    if cmd == "gripper":
        release = entry.get("release", True)
        if not isinstance(release, bool):
            raise ScenarioError(f"{where}: mission item {seq}: release must be true or false")
        return MissionItem(
            seq, local, m.MAV_CMD_DO_GRIPPER, param1=1, param2=0.0 if release else 1.0
        ), None
    raise ScenarioError(
        f"{where}: mission item {seq}: unknown cmd {cmd!r} "
        "(delay_until, delay, takeoff, waypoint, land, gripper)"
    )


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (shipped) or by path to a TOML file of the same form."""
    path = Path(name_or_path)
    if not path.suffix:
        path = scenario_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        names = ", ".join(p.stem for p in sorted(scenario_dir().glob("*.toml")))
        raise ScenarioError(f"no scenario {name_or_path!r} (known: {names})")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
    where = str(path)
    items, takeoff = [], None
    for seq, entry in enumerate(doc.get("mission", [])):
        item, alt = _mission_item(seq, entry, where)
        items.append(item)
        takeoff = takeoff if alt is None else alt
    sim = dict(doc.get("sim", {}))
    payload = float(sim.pop("payload_kg", 0.0))
    for table, name in ((sim, "sim"), (doc.get("onboard", {}), "onboard")):
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ScenarioError(f"{where}: [{name}] {k} must be a number")
    for k in sim:
        if not k.startswith(SIM_PARAM_PREFIX):
            raise ScenarioError(
                f"{where}: [sim] {k}: emulator parameters start with {SIM_PARAM_PREFIX}"
            )
    for key, why in REMOVED_KEYS.items():
        if key in doc:
            raise ScenarioError(f"{where}: {key} is no longer read: {why}")
    holds = doc.get("hold_windows_s", [])
    if not isinstance(holds, list) or not all(
        isinstance(w, list) and len(w) == 2 and all(isinstance(x, int | float) for x in w)
        for w in holds
    ):
        raise ScenarioError(f"{where}: hold_windows_s must be a list of [start, end] pairs (s)")
    if not doc.get("expect"):
        raise ScenarioError(
            f"{where}: no [expect] table: a scenario declares what must happen (take-off, "
            "waypoints, events, mission_completed; see groundstation/validation.py)"
        )
    try:
        expect = Expectations.from_toml(doc["expect"])
    except ExpectError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    try:
        return Scenario(
            name=str(doc.get("name", path.stem)),
            description=str(doc.get("description", "")),
            figures=str(doc.get("figures", "")),
            duration_s=float(doc.get("duration_s", 60.0)),
            hold_windows_s=tuple((float(a), float(b)) for a, b in holds),
            expect=expect,
            tilt_limit_rad=float(doc.get("tilt_limit_rad", 0.2618)),
            payload_kg=payload,
            sim_params={k: float(v) for k, v in sim.items()},
            onboard_params={k: float(v) for k, v in doc.get("onboard", {}).items()},
            mission=tuple(items),
            fault_notice_eff=None
            if "fault_notice_eff" not in doc
            else float(doc["fault_notice_eff"]),
            fault_notice_delay_s=float(doc.get("fault_notice_delay_s", FAULT_NOTICE_DELAY_S)),
            takeoff_alt_m=takeoff,
            source=where,
        )
    except (TypeError, ValueError, IndexError) as exc:
        raise ScenarioError(f"{where}: {exc}") from exc
