"""SIM_KMOT_N and SIM_WMOT_RAD_S: the motor gain and bandwidth of Eq. (3.7), set over PARAM."""

from __future__ import annotations

import math

import pytest

from sim_vehicle.params import VehicleParams
from sim_vehicle.sim_params import ParamError, get_param, set_param
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

DUTY = 0.09  # 0.03 above the dead band


def _thrust_after(sim: Simulator, t_s: float) -> float:
    for _ in range(round(t_s / sim.params.frame_dt_s)):
        sim.step(ActuatorCommand.hover(DUTY))
    return sim.truth.motor_thrust_n[0]


def _sim() -> Simulator:
    return Simulator(VehicleParams.load(noise_enabled=False, batt_enabled=False, payload_kg=0.0),
                     seed=0)


def test_defaults_are_table_3_1() -> None:
    sim = _sim()
    assert get_param(sim, "SIM_KMOT_N") == 120.0
    assert get_param(sim, "SIM_WMOT_RAD_S") == 15.0


def test_gain_sets_the_steady_thrust() -> None:
    sim = _sim()
    assert set_param(sim, "SIM_KMOT_N", 60.0) == 60.0
    # Eq. (3.7) at steady state: F = K_motor (duty - 0.06); 3 s is 45 time constants
    assert _thrust_after(sim, 3.0) == pytest.approx(60.0 * 0.03, rel=1e-3)


@pytest.mark.parametrize("w", [5.0, 15.0, 40.0])
def test_bandwidth_sets_the_lag(w: float) -> None:
    sim = _sim()
    set_param(sim, "SIM_WMOT_RAD_S", w)
    # first-order lag from rest: F(t) = K u (1 - exp(-w t)); at t = 0.1 s
    expected = 120.0 * 0.03 * (1.0 - math.exp(-w * 0.1))
    assert _thrust_after(sim, 0.1) == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize(("name", "bad"), [("SIM_KMOT_N", 5.0), ("SIM_KMOT_N", 2000.0),
                                           ("SIM_WMOT_RAD_S", 0.5), ("SIM_WMOT_RAD_S", math.nan)])
def test_out_of_range_is_refused(name: str, bad: float) -> None:
    sim = _sim()
    with pytest.raises(ParamError, match=name):
        set_param(sim, name, bad)
