"""Every outer-loop controller is an ``AxisController`` (mypy checks the assignments below), and
the optional capabilities do what each class documents: a real effect, or nothing."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.control.types import AxisController, AxisReference
from onboard.outer import build_axis_controller, output_limits
from onboard.params import ParamStore
from qball_common.constants import CONTROLLERS, enum_index


def _build(kind: str, axis: str = "alt") -> AxisController:
    p = ParamStore({"CTRL_TYPE": enum_index("CTRL_TYPE", kind)})
    return build_axis_controller(p, axis, 1.7)  # type: ignore[arg-type]


def _settled(ctrl: AxisController) -> AxisController:
    ctrl.reset(0.5, 0.0)
    for k in range(40):
        ctrl.update(k * ctrl.ts_s, 0.5 + 0.001 * np.sin(k), AxisReference(0.8))
    return ctrl


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_each_kind_answers_every_member(kind: str) -> None:
    ctrl: AxisController = _build(kind)
    assert ctrl.ts_s == pytest.approx(0.05)
    assert ctrl.schedules_on_payload is (kind == "gs-pid")
    has_horizon = kind in ("mpc", "mpc-efficient")
    assert ctrl.predict_horizon is has_horizon  # the MPCs predict unless told not to
    ctrl.predict_horizon = False
    _settled(ctrl)
    pred = ctrl.predicted_horizon()
    assert (pred is not None and len(pred) > 0) if has_horizon else pred is None


@pytest.mark.parametrize("kind", ["pid", "gs-pid", "lqr"])
def test_baselines_take_no_limits_and_keep_their_state(kind: str) -> None:
    a, b = _settled(_build(kind)), _settled(_build(kind))
    a.set_limits(output_limits(ParamStore(), "alt", 0.8))
    a.carry_observer(_settled(_build(kind)))
    ra, rb = a.update(3.0, 0.6, AxisReference(0.8)), b.update(3.0, 0.6, AxisReference(0.8))
    assert ra.u == rb.u  # both calls changed nothing


def test_gs_pid_reschedules_on_the_payload_the_others_ignore_it() -> None:
    moved = {}
    for kind in CONTROLLERS:
        a, b = _settled(_build(kind)), _settled(_build(kind))
        a.set_payload(False)
        moved[kind] = a.update(3.0, 0.6, AxisReference(0.8)).u != b.update(
            3.0, 0.6, AxisReference(0.8)).u
    assert moved == {k: k == "gs-pid" for k in CONTROLLERS}


@pytest.mark.parametrize("kind", ["mpc", "mpc-efficient"])
def test_mpc_carries_the_observer_of_its_own_kind_only(kind: str) -> None:
    old = _settled(_build(kind))
    new = _build(kind)
    new.reset(0.5, 0.0)
    new.carry_observer(old)
    assert np.array_equal(new.x_hat, old.x_hat) and new.x_hat is not old.x_hat  # type: ignore[attr-defined]
    other = _build("mpc-efficient" if kind == "mpc" else "mpc")
    other.reset(0.5, 0.0)
    before = np.array(other.x_hat)  # type: ignore[attr-defined]
    other.carry_observer(old)
    assert np.array_equal(other.x_hat, before)  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", ["mpc", "mpc-efficient"])
def test_mpc_set_limits_applies_the_output_band(kind: str) -> None:
    ctrl = _build(kind, "north")
    ctrl.set_limits(output_limits(ParamStore({"MPC_XY_YCON": 1}), "north", 0.3))
    lim = ctrl.limits  # type: ignore[attr-defined]
    band = ParamStore()["MPC_XY_YBAND"]
    assert (lim.y_min, lim.y_max) == pytest.approx((0.3 - band, 0.3 + band))
