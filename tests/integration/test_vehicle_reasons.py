"""The vehicle's reasons reach the user (issue 12): a refused command, set-point or parameter
makes ``gcs`` print the autopilot's or the emulator's STATUSTEXT, not just DENIED or a time-out.
Real processes on loopback (lockstep), ``gcs`` as a subprocess."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator

import pytest
from test_gcs_stack import Stack, gcs, observer, pump_until, relax_sim_timeout

from groundstation.client import GroundClient
from qball_common.ids import SIM_COMPID

# its module-scoped flights are flown once: all of its tests on one xdist worker (loadgroup)
pytestmark = pytest.mark.xdist_group("test_vehicle_reasons")


@pytest.fixture(scope="module")
def flying() -> Iterator[tuple[Stack, GroundClient]]:
    st = Stack(("cli", "obs"))
    obs = None
    try:
        st.start()
        obs = observer(st, "obs", heartbeat=True)  # keeps the ground-link failsafe quiet
        obs.wait_heartbeat(20.0)
        relax_sim_timeout(obs)
        # obs pumps (and sends its heartbeat) only inside the tests' calls: between them, on a
        # loaded machine, the ground-link failsafe would land the vehicle
        assert obs.param_set("FS_GCS_ENABLE", 0) == 0
        pump_until(obs, lambda: obs.position_ned() is not None, 20.0, "estimate")
        obs.arm(True)
        obs.takeoff(0.8)
        pump_until(obs, lambda: (p := obs.position_ned()) is not None and p[2] > 0.7, 60.0,
                   "take-off to 0.8 m")
        yield st, obs
    finally:
        if obs is not None:
            obs.link.close()
        st.close()


def test_goto_outside_the_fence_prints_the_vehicles_refusal_at_once(flying) -> None:
    st, _ = flying
    t0 = time.monotonic()
    res = gcs(st.endpoint("cli"), "goto", "20", "0", "0.8", "--timeout", "20")
    assert res.returncode == 1, res.stdout + res.stderr
    assert ("gcs goto: error: setpoint refused: outside fence (20.0 m from home > FENCE_XY_M 5)"
            in res.stderr)
    assert time.monotonic() - t0 < 15.0  # the refusal, not the 20 s time-out


def test_takeoff_refused_names_the_ceiling(flying) -> None:
    st, _ = flying
    res = gcs(st.endpoint("cli"), "takeoff", "50")
    assert res.returncode == 1
    assert "(vehicle: takeoff 50 m refused: outside 0.1..FENCE_ALT_M 3)" in res.stderr, res.stderr


def test_fault_at_a_time_in_the_past_is_refused_with_the_vehicles_time(flying) -> None:
    st, obs = flying
    plan_before = obs.param_get("SIM_FLT_T_S", component=SIM_COMPID)
    res = gcs(st.endpoint("cli"), "fault", "motor", "--instance", "1", "--effectiveness", "0.7",
              "--at-s", "0.5")
    assert res.returncode == 1, res.stdout + res.stderr
    m = re.search(r"SIM_FLT_T_S: 0.5 s is in the past \(vehicle t=(\d+\.\d\d) s\)", res.stderr)
    assert m is not None, res.stderr
    assert float(m.group(1)) > 3.0  # the vehicle's clock when it refused: after the take-off
    assert obs.param_get("SIM_FLT_T_S", component=SIM_COMPID) == plan_before  # nothing armed
    # and the vehicle flies on: no fault fired
    assert obs.position_ned() is not None and obs.position_ned()[2] > 0.7


def test_param_set_out_of_range_prints_the_whole_reason(flying) -> None:
    st, _ = flying
    res = gcs(st.endpoint("cli"), "param", "set", "MPC_NP_XY", "100000")
    assert res.returncode == 1
    # the autopilot's text is longer than one STATUSTEXT: sent in chunks, joined by gcs
    m = re.search(r"MPC_NP_XY not set: param refused: MPC_NP_XY: value 100000(\.0)? outside "
                  r"\[\S+, \S+\]", res.stderr)
    assert m is not None, res.stderr
