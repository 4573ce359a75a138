"""The runner's fault notice (fault-single's diagnosis unit) on the vehicle clock, over a fake
client: in lockstep it waits for the emulator's hold at the notice time, then sets FTC_EFF,
moves the hold to the flight's end and lets time run, in that order; in real time it waits for
the vehicle time the ground has seen. The flown version is in
``tests/integration/test_scenarios.py``."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from groundstation.scenario import ScenarioError, _give_fault_notice, load_scenario
from qball_common.ids import SIM_COMPID


class _Client:
    def __init__(self, held: float) -> None:
        self.held = held
        self.calls: list[tuple[Any, ...]] = []

    def param_get(self, name: str, component: int | None = None) -> float:
        self.calls.append(("get", name, component))
        assert name == "SIM_HOLD" and component == SIM_COMPID
        return self.held

    def param_set(self, name: str, value: float, component: int | None = None) -> float:
        self.calls.append(("set", name, value, component))
        return value


@pytest.fixture()
def sc() -> Any:
    return load_scenario("fault-single")


def test_the_shipped_fault_single_gives_its_notice_at_35_2_s(sc: Any) -> None:
    assert sc.fault_notice_eff == 0.9
    assert sc.fault_notice_at_s == pytest.approx(35.2)


def test_lockstep_waits_for_the_hold_then_tells_and_releases_in_order(sc: Any) -> None:
    c = _Client(held=0.0)
    assert _give_fault_notice(c, 0.9, 35.2, 60.05, realtime=False, t=35.1) is False  # type: ignore[arg-type]
    assert c.calls == [("get", "SIM_HOLD", SIM_COMPID)]  # nothing set before the hold
    c.held, c.calls = 1.0, []
    assert _give_fault_notice(c, 0.9, 35.2, 60.05, realtime=False, t=35.1) is True  # type: ignore[arg-type]
    assert c.calls == [
        ("get", "SIM_HOLD", SIM_COMPID),
        ("set", "FTC_EFF", 0.9, None),  # the autopilot, while time stands
        ("set", "SIM_HOLD_AT_S", 60.05, SIM_COMPID),  # the next hold: the flight's end
        ("set", "SIM_HOLD", 0.0, SIM_COMPID),  # time runs again
    ]


def test_real_time_waits_for_the_vehicle_time_and_holds_nothing(sc: Any) -> None:
    c = _Client(held=1.0)
    assert _give_fault_notice(c, 0.9, 35.2, 60.05, realtime=True, t=35.19) is False  # type: ignore[arg-type]
    assert c.calls == []
    assert _give_fault_notice(c, 0.9, 35.2, 60.05, realtime=True, t=35.2) is True  # type: ignore[arg-type]
    assert c.calls == [("set", "FTC_EFF", 0.9, None)]


def test_notice_time_from_the_scheduled_fault_and_none_without_one(sc: Any) -> None:
    assert dataclasses.replace(sc, fault_notice_eff=None).fault_notice_at_s is None
    sim = dict(sc.sim_params)
    for t_fault, at in ((0.0, 0.2), (0.5, 0.7)):
        sim["SIM_FLT_T_S"] = t_fault
        assert dataclasses.replace(sc, sim_params=sim).fault_notice_at_s == pytest.approx(at)
    later = dataclasses.replace(sc, fault_notice_delay_s=0.5)
    assert later.fault_notice_at_s == pytest.approx(35.5)
    # a notice with no fault to follow is refused when the scenario is made
    for no_fault in ({**sim, "SIM_FLT_T_S": -1.0}, {k: v for k, v in sim.items()
                                                   if k != "SIM_FLT_T_S"}):
        with pytest.raises(ScenarioError, match="fault_notice_eff needs a scheduled fault"):
            dataclasses.replace(sc, sim_params=no_fault)
