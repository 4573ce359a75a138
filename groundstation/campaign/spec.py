"""A campaign spec: which flights to fly and the seeded draw of the dispersed parameters.

A spec is a TOML file (see ``groundstation/campaign/specs/*.toml``)::

    name = "smoke"                              # required
    description = "..."
    scenarios = ["square", "payload-drop"]      # names, paths (relative to the spec), or "all"
    controllers = ["mpc", "pid"]                # or "all"
    solvers = ["auto"]                          # default ["auto"]; crossed with the controllers
    seeds = 2                                   # a count (seeds 1..N) or a list [1, 7, 9]
    samples = 1                                 # dispersion draws per seed (default 1)
    sampling_seed = 0                           # the draws' generator (default 0)
    timeout_s = 120                             # wall time of one flight (default: the runner's)

    [dispersions]                               # any emulator (SIM_*) or autopilot parameter
    SIM_MASS_KG = { scale_sd = 0.05 }           # relative: value = base (1 + 0.05 N(0, 1))
    SIM_MOCAP_LAT_MS = { dist = "uniform", low = 5.0, high = 20.0 }
    SIM_KMOT_N = { dist = "normal", mean = 120.0, sd = 6.0 }
    MDL_PAYLOAD_KG = { values = [0.25, 0.3, 0.35] }

The base of a relative form is the scenario file's value of that parameter, else the
program's own default. A draw depends only on (sampling_seed, seed, sample, parameter name):
every controller and solver of a seed flies the same vehicle (paired comparisons), and adding a
dispersion leaves the others' draws unchanged. Values are rounded to float32, what PARAM_SET
carries, so ``params`` is what flew. Ranges are not checked here: a value the emulator or the
autopilot refuses makes that run fail with the refusal as its reason.

Pure: no processes, no sockets. The names and defaults of the parameters come from the
programs' own tables (:mod:`groundstation.campaign.params`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.campaign.params import (
    RUNNER_OWNED,
    integer_params,
    known_params,
    param_defaults,
)
from groundstation.scenario import (
    CONTROLLERS,
    RUNNER_ONBOARD_DEFAULTS,
    SOLVERS,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
)
from qball_common.constants import QP_CONTROLLERS

SPEC_KEYS = frozenset({
    "name", "description", "scenarios", "controllers", "solvers", "seeds", "samples",
    "sampling_seed", "timeout_s", "dispersions",
})
DIST_KEYS = {
    "normal": frozenset({"dist", "mean", "sd"}),
    "uniform": frozenset({"dist", "low", "high"}),
}


class SpecError(ValueError):
    """A malformed campaign spec; the message names the file and the key."""


@dataclasses.dataclass(frozen=True, slots=True)
class Dispersion:
    """One dispersed parameter: ``kind`` normal (a = mean, b = sd), uniform (a = low, b = high),
    values (``values``) or scale_sd (a = relative sd around the base value)."""

    name: str
    kind: str
    a: float = 0.0
    b: float = 0.0
    values: tuple[float, ...] = ()

    def draw(self, rng: np.random.Generator, base: float) -> float:
        """One value from ``rng`` (``base``: the file's value, used by the relative form)."""
        if self.kind == "normal":
            v = self.a + self.b * float(rng.standard_normal())
        elif self.kind == "uniform":
            v = float(rng.uniform(self.a, self.b))
        elif self.kind == "values":
            v = self.values[int(rng.integers(len(self.values)))]
        else:
            v = base * (1.0 + self.a * float(rng.standard_normal()))
        return float(np.float32(v))  # PARAM_SET carries float32: record what flies

    def describe(self) -> str:
        if self.kind == "normal":
            return f"normal(mean {self.a:g}, sd {self.b:g})"
        if self.kind == "uniform":
            return f"uniform({self.a:g}, {self.b:g})"
        if self.kind == "values":
            return "one of " + ", ".join(f"{v:g}" for v in self.values)
        return f"file value x (1 + {self.a:g} N(0, 1))"


@dataclasses.dataclass(frozen=True, slots=True)
class RunSpec:
    """One flight of a campaign; ``scenario_ref`` is what the runner loads (name or path)."""

    run_id: str
    scenario: str
    scenario_ref: str
    controller: str
    solver: str
    seed: int
    sample: int
    params: tuple[tuple[str, float], ...]

    @property
    def params_dict(self) -> dict[str, float]:
        return dict(self.params)


@dataclasses.dataclass(frozen=True, slots=True)
class CampaignSpec:
    name: str
    description: str
    scenarios: tuple[str, ...]  # what the runner loads: shipped names or absolute paths
    controllers: tuple[str, ...]
    solvers: tuple[str, ...]
    seeds: tuple[int, ...]
    samples: int
    sampling_seed: int
    timeout_s: float | None
    dispersions: tuple[Dispersion, ...]
    source: str

    def arms(self) -> list[str]:
        """The compared configurations, in spec order (controller, or controller/solver)."""
        return [arm_label(c, s, self.solvers) for c in self.controllers
                for s in solvers_of(c, self.solvers)]

    def runs(self) -> list[RunSpec]:
        """Every flight, seed-major so the runs of a pair finish close together; a draw that
        repeats another (a small ``values`` list) is flown once."""
        loaded = [load_scenario(ref) for ref in self.scenarios]
        defaults = param_defaults()
        out: list[RunSpec] = []
        seen: set[str] = set()
        for ref, sc in zip(self.scenarios, loaded, strict=True):
            for seed in self.seeds:
                for k in range(self.samples):
                    params = sample_params(self, sc, seed, k, defaults)
                    for c in self.controllers:
                        for s in solvers_of(c, self.solvers):
                            rid = run_id(sc.name, c, s, seed, params)
                            if rid in seen:
                                continue
                            seen.add(rid)
                            out.append(RunSpec(rid, sc.name, ref, c, s, seed, k,
                                               tuple(sorted(params.items()))))
        return out


def solvers_of(controller: str, solvers: tuple[str, ...]) -> tuple[str, ...]:
    """The solvers ``controller`` is flown with: each listed one for an MPC, the first only for
    a baseline (PID, GS-PID and LQR solve no QP: the others would fly the same flight again)."""
    return solvers if controller in QP_CONTROLLERS else solvers[:1]


def arm_label(controller: str, solver: str, solvers: tuple[str, ...] | list[str]) -> str:
    """``controller/solver`` for an MPC of a spec that lists several solvers, else the name."""
    if len(solvers) == 1 or controller not in QP_CONTROLLERS:
        return controller
    return f"{controller}/{solver}"


def run_id(scenario: str, controller: str, solver: str, seed: int,
           params: dict[str, float]) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of what defines the flight."""
    doc = {"scenario": scenario, "controller": controller, "solver": solver, "seed": seed,
           "params": {k: params[k] for k in sorted(params)}}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _name_key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big")


def draw_rng(sampling_seed: int, seed: int, sample: int, name: str) -> np.random.Generator:
    """The generator of one parameter's draw: independent of the other dispersions and of the
    controller, so paired runs fly the same vehicle."""
    return np.random.default_rng([sampling_seed, seed, sample, _name_key(name)])


def base_value(sc: Scenario, name: str, defaults: dict[str, float]) -> float:
    """The scenario file's value of ``name``, else what the runner or the program sets."""
    if name in sc.sim_params:
        return sc.sim_params[name]
    if name in sc.onboard_params:
        return sc.onboard_params[name]
    if name in RUNNER_ONBOARD_DEFAULTS:
        return float(RUNNER_ONBOARD_DEFAULTS[name])
    return defaults[name]


def sample_params(spec: CampaignSpec, sc: Scenario, seed: int, sample: int,
                  defaults: dict[str, float] | None = None) -> dict[str, float]:
    defaults = param_defaults() if defaults is None else defaults
    return {
        d.name: d.draw(draw_rng(spec.sampling_seed, seed, sample, d.name),
                       base_value(sc, d.name, defaults))
        for d in spec.dispersions
    }


# -- loading -----------------------------------------------------------------------------------

def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _names(doc: dict[str, Any], key: str, allowed: tuple[str, ...], where: str,
           default: list[str] | None = None) -> tuple[str, ...]:
    v = doc.get(key, default)
    if v is None:
        raise SpecError(f"{where}: {key}: missing (a list of {', '.join(allowed)}, or \"all\")")
    if v == "all":
        return allowed
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise SpecError(f"{where}: {key}: must be a non-empty list of names or \"all\", got {v!r}")
    for x in v:
        if x not in allowed:
            raise SpecError(f"{where}: {key}: {x!r} is not one of {', '.join(allowed)}")
    if len(set(v)) != len(v):
        raise SpecError(f"{where}: {key}: {v!r} names one twice")
    return tuple(v)


def _scenarios(doc: dict[str, Any], where: str, base_dir: Path) -> tuple[str, ...]:
    v = doc.get("scenarios")
    if v == "all":
        return tuple(s.name for s in list_scenarios())
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise SpecError(f"{where}: scenarios: must be a non-empty list of scenario names or TOML "
                        f"paths, or \"all\", got {v!r}")
    refs: list[str] = []
    names: set[str] = set()
    for x in v:
        ref = str((base_dir / x).resolve()) if Path(x).suffix else x  # paths: from the spec
        try:
            sc = load_scenario(ref)
        except ScenarioError as exc:
            raise SpecError(f"{where}: scenarios: {exc}") from None
        if sc.name in names:
            raise SpecError(f"{where}: scenarios: {sc.name!r} listed twice")
        names.add(sc.name)
        refs.append(ref)
    return tuple(refs)


def _int(doc: dict[str, Any], key: str, where: str, default: int, minimum: int) -> int:
    v = doc.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise SpecError(f"{where}: {key}: must be an integer >= {minimum}, got {v!r}")
    return v


def _seeds(doc: dict[str, Any], where: str) -> tuple[int, ...]:
    v = doc.get("seeds")
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise SpecError(f"{where}: seeds: a count must be >= 1, got {v}")
        return tuple(range(1, v + 1))
    if (not isinstance(v, list) or not v
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v)):
        raise SpecError(f"{where}: seeds: must be a count >= 1 or a non-empty list of integers "
                        f">= 0, got {v!r}")
    if len(set(v)) != len(v):
        raise SpecError(f"{where}: seeds: {v!r} repeats a seed")
    return tuple(v)


def _dispersion(name: str, entry: Any, where: str) -> Dispersion:
    key = f"{where}: dispersions.{name}"
    known = known_params()
    if name in RUNNER_OWNED:
        why = ("the controller and solver are chosen by name: list them in controllers = [...] "
               "and solvers = [...]" if name in ("CTRL_TYPE", "MPC_SOLVER") else
               "the runner holds the emulator's time itself (scenario notices)")
        raise SpecError(f"{key}: set by the scenario runner, not dispersible: {why}")
    if name not in known:
        import difflib

        near = difflib.get_close_matches(name.upper(), sorted(known), n=3)  # sim_mass_kg too
        hint = f" (did you mean {', '.join(near)}?)" if near else ""
        raise SpecError(f"{key}: not a parameter of the emulator (SIM_*) or the autopilot, or "
                        f"one the runner sets itself{hint}")
    if not isinstance(entry, dict):
        raise SpecError(f"{key}: must be a table such as {{ dist = \"normal\", mean = 1.4, "
                        f"sd = 0.05 }}, got {entry!r}")
    if "values" in entry:
        if set(entry) != {"values"}:
            raise SpecError(f"{key}: a values list takes no other key, got {sorted(entry)}")
        vals = entry["values"]
        if not isinstance(vals, list) or not vals or not all(_is_num(x) for x in vals):
            raise SpecError(f"{key}: values: must be a non-empty list of finite numbers")
        if name in integer_params() and not all(x == round(x) for x in vals):
            raise SpecError(f"{key}: values: {name} takes whole numbers only, got {vals!r}")
        return Dispersion(name, "values", values=tuple(float(x) for x in vals))
    if name in integer_params():
        raise SpecError(f"{key}: {name} takes whole numbers only, which a continuous draw "
                        f"would miss: give values = [...]")
    if "scale_sd" in entry:
        if set(entry) != {"scale_sd"}:
            raise SpecError(f"{key}: scale_sd takes no other key, got {sorted(entry)}")
        s = entry["scale_sd"]
        if not _is_num(s) or not 0 < s < 1:
            raise SpecError(f"{key}: scale_sd: must be a number in (0, 1), got {s!r}")
        return Dispersion(name, "scale_sd", a=float(s))
    dist = entry.get("dist")
    if dist not in DIST_KEYS:
        raise SpecError(f"{key}: dist: must be \"normal\" or \"uniform\" (or give values = [...] "
                        f"or scale_sd = ...), got {dist!r}")
    if set(entry) != DIST_KEYS[dist]:
        missing = sorted(DIST_KEYS[dist] - set(entry))
        extra = sorted(set(entry) - DIST_KEYS[dist])
        raise SpecError(f"{key}: a {dist} dispersion has keys {sorted(DIST_KEYS[dist])}"
                        + (f"; missing {missing}" if missing else "")
                        + (f"; unknown {extra}" if extra else ""))
    for k in DIST_KEYS[dist] - {"dist"}:
        if not _is_num(entry[k]):
            raise SpecError(f"{key}: {k}: must be a finite number, got {entry[k]!r}")
    if dist == "normal":
        if entry["sd"] <= 0:
            raise SpecError(f"{key}: sd: must be > 0, got {entry['sd']!r}")
        return Dispersion(name, "normal", float(entry["mean"]), float(entry["sd"]))
    if not entry["low"] < entry["high"]:
        raise SpecError(f"{key}: low ({entry['low']!r}) must be below high ({entry['high']!r})")
    return Dispersion(name, "uniform", float(entry["low"]), float(entry["high"]))


def parse_spec(doc: dict[str, Any], where: str, base_dir: Path) -> CampaignSpec:
    """A spec from its TOML table; raises SpecError naming the key."""
    unknown = sorted(set(doc) - SPEC_KEYS)
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {unknown} (known: {sorted(SPEC_KEYS)})")
    name = doc.get("name")
    if not isinstance(name, str) or not name.strip() or "/" in name:
        raise SpecError(f"{where}: name: must be a non-empty string without '/', got {name!r}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise SpecError(f"{where}: description: must be a string, got {desc!r}")
    timeout = doc.get("timeout_s")
    if timeout is not None and (not _is_num(timeout) or timeout <= 0):
        raise SpecError(f"{where}: timeout_s: must be a number > 0, got {timeout!r}")
    disp = doc.get("dispersions", {})
    if not isinstance(disp, dict):
        raise SpecError(f"{where}: dispersions: must be a table of parameter = {{ ... }}")
    scenarios = _scenarios(doc, where, base_dir)
    dispersions = tuple(_dispersion(k, v, where) for k, v in disp.items())
    _check_relative_bases(dispersions, scenarios, where)
    return CampaignSpec(
        name=name,
        description=desc,
        scenarios=scenarios,
        controllers=_names(doc, "controllers", CONTROLLERS, where),
        solvers=_names(doc, "solvers", SOLVERS, where, default=["auto"]),
        seeds=_seeds(doc, where),
        samples=_int(doc, "samples", where, 1, 1),
        sampling_seed=_int(doc, "sampling_seed", where, 0, 0),
        timeout_s=None if timeout is None else float(timeout),
        dispersions=dispersions,
        source=where,
    )


def _check_relative_bases(dispersions: tuple[Dispersion, ...], scenarios: tuple[str, ...],
                          where: str) -> None:
    """A relative dispersion around a value of 0 would fly 0 on every run: refused."""
    relative = [d for d in dispersions if d.kind == "scale_sd"]
    if not relative:
        return
    defaults = param_defaults()
    for ref in scenarios:
        sc = load_scenario(ref)
        for d in relative:
            if base_value(sc, d.name, defaults) == 0.0:
                raise SpecError(
                    f"{where}: dispersions.{d.name}: scale_sd is relative to the value in "
                    f"{sc.name!r}, which is 0, so every run would fly 0: give "
                    f"{{ dist = \"normal\", mean, sd }} or values = [...]")


def spec_dir() -> Path:
    """Where the shipped specs are (``gcs campaign list``)."""
    return Path(__file__).with_name("specs")


def load_spec(name_or_path: str | Path) -> CampaignSpec:
    """A shipped spec by name (``smoke``) or a TOML file; raises SpecError.

    A name without a suffix is a file only if such a file exists: a folder of that name (the
    campaign's own ``--out smoke``, say) does not hide the shipped spec.
    """
    path = Path(name_or_path)
    if not path.suffix and not path.is_file():
        path = spec_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        known = ", ".join(p.stem for p in sorted(spec_dir().glob("*.toml")))
        raise SpecError(f"{name_or_path}: no such spec file (shipped: {known})")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read: {exc}") from None
    return parse_spec(doc, str(path), path.resolve().parent)
