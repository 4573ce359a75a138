"""The one parameter table (qball_common.param_table): what the autopilot and the emulator serve
and what ``gcs param list --describe`` shows (issue 15)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from onboard.params import SPECS, ParamStore
from qball_common.ids import AUTOPILOT_COMPID, SIM_COMPID
from qball_common.param_table import AUTOPILOT, BY_COMPONENT, SIMULATOR, UNITS, ParamSpec
from sim_vehicle.params import VehicleParams
from sim_vehicle.sim_params import PARAMS, get_param
from sim_vehicle.simulator import Simulator

TABLES = {"autopilot": AUTOPILOT, "emulator": SIMULATOR}
# A name that ends in a unit says it (DESIGN: units in names); _MS is m/s or ms, so not here.
SUFFIX_UNIT = (("_RAD_S", "rad/s"), ("_S", "s"), ("_M", "m"), ("_KG", "kg"), ("_HZ", "Hz"),
               ("_RAD", "rad"), ("_N", "N"), ("_V", "V"))


@pytest.mark.parametrize("table", TABLES, ids=str)
def test_every_parameter_has_a_description_and_a_known_unit(table: str) -> None:
    specs = TABLES[table]
    assert len(specs) >= 17
    names = [s.name for s in specs]
    assert len(set(names)) == len(names)
    for s in specs:
        assert len(s.description.strip()) >= 10, f"{s.name}: description {s.description!r}"
        assert s.unit in UNITS, f"{s.name}: unit {s.unit!r}"
        assert 0 < len(s.name) <= 16


@pytest.mark.parametrize("spec", [*AUTOPILOT, *SIMULATOR], ids=lambda s: s.name)
def test_a_unit_in_the_name_is_the_unit_in_the_table(spec: ParamSpec) -> None:
    for suffix, unit in SUFFIX_UNIT:
        if spec.name.endswith(suffix):
            assert spec.unit == unit, f"{spec.name}: unit {spec.unit!r}, the name says {unit}"
            return


def test_an_entry_without_description_or_with_an_odd_unit_is_refused() -> None:
    good = AUTOPILOT[3]
    with pytest.raises(ValueError, match="MPC_TS_S: no description"):
        dataclasses.replace(good, description="  ")
    with pytest.raises(ValueError, match="unit 'sec'"):
        dataclasses.replace(good, unit="sec")
    with pytest.raises(ValueError, match="outside"):
        dataclasses.replace(good, default=1.0)
    with pytest.raises(ValueError, match="16"):
        dataclasses.replace(good, name="A_NAME_OVER_16_CHARS")


def test_the_autopilot_serves_this_table_in_its_order() -> None:
    assert SPECS is AUTOPILOT
    store = ParamStore()
    assert [store.by_index(i)[0] for i in range(len(store))] == [s.name for s in AUTOPILOT]
    assert all(math.isfinite(s.default) and store[s.name] == s.default for s in AUTOPILOT)


def test_the_emulator_serves_this_table_in_its_order() -> None:
    assert [p.name for p in PARAMS] == [s.name for s in SIMULATOR]
    sim = Simulator(VehicleParams.load(), seed=0)
    for p, s in zip(PARAMS, SIMULATOR, strict=True):
        assert (p.min_value, p.max_value, p.integer, p.doc, p.unit) == (
            s.min, s.max, s.integer, s.description, s.unit)
        assert math.isnan(s.default)  # the simulator's state is the value
        assert s.min <= get_param(sim, s.name) <= s.max


def test_by_component() -> None:
    assert list(BY_COMPONENT[AUTOPILOT_COMPID]) == [s.name for s in AUTOPILOT]
    assert list(BY_COMPONENT[SIM_COMPID]) == [s.name for s in SIMULATOR]
    assert BY_COMPONENT[SIM_COMPID]["SIM_MOCAP_LAT_MS"].unit == "ms"
    assert BY_COMPONENT[AUTOPILOT_COMPID]["TKOFF_RATE_MS"].unit == "m/s"
