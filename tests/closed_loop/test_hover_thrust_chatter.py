"""The integral MPC holds a plain hover without chattering its thrust (in process, no sockets).

The chatter is the mocap position noise (1 mm, 0.6 mm after the estimator) amplified by the
altitude loop: with the observer radius MPC_OBS_A_ALT 0.3 and r_w 0.01 the commanded thrust
swung 1.3 N (std) in a hover where the PID's swings 0.08 N; with the noise off it is 0 with
either tuning. The thrust is computed from the duties the autopilot commands with Eq. (3.7)
at steady state, sum_i K_motor max(0, duty_i - 0.06), the formula of the scenarios'
``hover_thrust_std_n``.
"""

from __future__ import annotations

import numpy as np
from loop import Loop

from sim_vehicle.params import VehicleParams

K_MOTOR_N = 120.0
DUTY_STOP = 0.06
# Target of the issue: the MPC's hover thrust std within ~3x the PID's (0.08 N here).
BOUND_N = 0.25
# The tuning before (MPC_OBS_A_ALT 0.3, MPC_RW_ALT 0.01): the payload-drop overshoot was 9 %.
OLD_ALT_TUNING = {"MPC_OBS_A_ALT": 0.3, "MPC_RW_ALT": 0.01}


def hover_thrust_std_n(params: dict[str, float]) -> float:
    """Std (N) of the total commanded thrust over 8 s of a 0.8 m hover (noise on, no sag)."""
    vehicle = VehicleParams.load().replace(batt_enabled=False)
    loop = Loop(params, payload_kg=0.0, seed=1, vehicle=vehicle)
    loop.arm_and_takeoff(0.8)  # 0.16 m/s: at 0.8 m about 5.5 s after the command
    loop.run(18.0)
    t, pos, _, duty = loop.arrays()
    thrust = np.sum(K_MOTOR_N * np.maximum(0.0, duty - DUTY_STOP), axis=1)
    hold = t >= t[-1] - 8.0
    assert np.all(np.abs(-pos[hold, 2] - 0.8) < 0.01), "not holding 0.8 m"
    # it hovers: the mean thrust is the weight (1.4 kg)
    assert abs(float(np.mean(thrust[hold])) - 1.4 * 9.81) < 0.05
    return float(np.std(thrust[hold]))


def test_integral_mpc_hover_thrust_is_smooth() -> None:
    mpc = hover_thrust_std_n({})  # the defaults: CTRL_TYPE 0 = the integral MPC
    pid = hover_thrust_std_n({"CTRL_TYPE": 2})
    assert mpc < BOUND_N
    assert mpc < 3.0 * pid


def test_old_altitude_tuning_chatters_beyond_the_bound() -> None:
    """The check can fail: the tuning before is 5x beyond the bound."""
    assert hover_thrust_std_n(OLD_ALT_TUNING) > 4.0 * BOUND_N
