"""The control stack alone: mass policy, payload release, hand-over, the outer schedule."""

from __future__ import annotations

import pytest
from onboard_rooms import Rooms

from onboard.control.pid import GainScheduledPid, Pid
from onboard.control.types import AxisReference
from qball_common.constants import enum_index


def _flying(r: Rooms) -> None:
    r.modes.arm()
    r.modes.takeoff(0.8)


def test_model_mass_policy() -> None:
    r = Rooms(params={"MDL_PAYLOAD_KG": 0.3})
    m = r.params["MDL_MASS_KG"]
    r.state.payload_attached = True
    assert r.stack.model_mass() == pytest.approx(m + 0.3) == r.stack.lift_base_mass()
    r.state.payload_attached = False
    assert r.stack.model_mass() == pytest.approx(m + 0.3)  # MDL_PLD_UPD = 0: the model keeps it
    r.params.set("MDL_PLD_UPD", 1)
    assert r.stack.model_mass() == pytest.approx(m)
    r.params.set("CTRL_TYPE", enum_index("CTRL_TYPE", "gs-pid"))
    r.state.payload_attached = True
    assert r.stack.model_mass() == pytest.approx(m + 0.3)
    assert r.stack.lift_base_mass() == m  # the loaded schedule entry carries the payload as trim


def test_payload_release_reschedules_gs_pid_and_rebuilds_on_request() -> None:
    r = Rooms(params={"MDL_PAYLOAD_KG": 0.3, "CTRL_TYPE": enum_index("CTRL_TYPE", "gs-pid")})
    r.state.payload_attached = True
    _flying(r)
    alt = r.stack.controllers["alt"]
    assert isinstance(alt, GainScheduledPid) and alt.mass_kg > r.params["MDL_MASS_KG"]
    r.state.payload_attached = False
    r.stack.payload_released()
    assert r.stack.controllers["alt"] is alt and alt.mass_kg == pytest.approx(
        r.params["MDL_MASS_KG"])
    r = Rooms(params={"MDL_PAYLOAD_KG": 0.3, "MDL_PLD_UPD": 1,
                      "CTRL_TYPE": enum_index("CTRL_TYPE", "pid")})
    _flying(r)
    before = dict(r.stack.controllers)
    r.stack.payload_released()
    assert all(r.stack.controllers[a] is not before[a] for a in before)


def test_a_kind_change_hands_over_from_the_mean_input() -> None:
    r = Rooms()
    _flying(r)
    r.stack._u_mean["alt"] = 1.25
    r.stack.u["alt"] = -3.0  # the MPC's last, transient move
    r.params.set("CTRL_TYPE", enum_index("CTRL_TYPE", "pid"))
    r.stack.apply_param_changes(r.estimator.estimate())
    alt = r.stack.controllers["alt"]
    assert isinstance(alt, Pid)
    assert alt.update(0.0, 0.0, AxisReference(0.0)).u == pytest.approx(1.25)


def test_outer_schedule_has_no_catch_up_burst() -> None:
    r = Rooms()
    _flying(r)
    ts = r.stack.controllers["alt"].ts_s
    assert r.stack.outer_due(r.state.vehicle_s) == ts
    assert r.stack.outer_due(r.state.vehicle_s + ts / 2) is None
    late = r.state.vehicle_s + 10 * ts
    assert r.stack.outer_due(late) == ts and r.stack.next_outer_s == pytest.approx(late + ts)


def test_fault_notice_is_said_once_and_reaches_the_controllers() -> None:
    r = Rooms()
    _flying(r)
    r.texts()
    r.params.set("FTC_EFF", 0.9)
    r.stack.apply_param_changes(r.estimator.estimate())
    assert r.texts() == ["fault notice: effectiveness 0.90"] and r.stack.effectiveness == 0.9
    r.stack.apply_param_changes(r.estimator.estimate())
    assert r.texts() == []
