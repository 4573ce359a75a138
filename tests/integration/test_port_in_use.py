"""A udpin port in use is refused with one clear line and exit 2, and its owner keeps its traffic.

The issue's port typo: ``gcs --link udpin:<the emulator's port>`` used to bind beside the
emulator (SO_REUSEADDR), take the autopilot's motor frames and let the vehicle fall.
"""

from __future__ import annotations

import subprocess

import pytest
from test_onboard_harness import PY, Stack

# two 1 Hz heartbeats of wall time within 3.5 s: run apart (tools/run_tests.py)
# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, *args], capture_output=True, text=True, timeout=30.0,
                          stdin=subprocess.DEVNULL)


def test_gcs_on_the_emulators_port_fails_and_the_hover_goes_on(stack: Stack) -> None:
    stack.takeoff(0.8, settle_s=3.0)
    n0 = len(stack.truth)
    res = _run("-m", "groundstation", "--link", f"udpin:127.0.0.1:{stack.sim_port}",
               "--timeout", "1", "status")
    assert res.returncode == 2, res.stderr
    assert f"port {stack.sim_port} in use by another program" in res.stderr
    assert "Traceback" not in res.stderr
    # Lockstep: had the intruder taken the motor frames, vehicle time would stall here.
    stack.spin_vt(2.0)
    assert len(stack.truth) > n0 + 150
    assert abs(stack.position()[2] - 0.8) < 0.1


def test_second_gcs_on_a_ground_port_fails_and_the_first_keeps_its_datagrams(stack: Stack) -> None:
    before = len(stack.heartbeats)
    res = _run("-m", "groundstation", "--link", f"udpin:127.0.0.1:{stack.gcs_port}",
               "--timeout", "1", "status")
    assert res.returncode == 2, res.stderr
    assert f"gcs status: error: port {stack.gcs_port} in use by another program" in res.stderr
    # heartbeats are 1 Hz of wall time (lockstep vehicle time runs faster): 2 more within 3 s
    assert stack.spin_until(lambda: len(stack.heartbeats) >= before + 2, wall_timeout_s=3.5)


def test_onboard_and_sim_vehicle_refuse_a_port_in_use(stack: Stack) -> None:
    res = _run("-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{stack.sim_port}")
    assert res.returncode == 2
    assert f"sim-vehicle: error: port {stack.sim_port} in use by another program" in res.stderr
    res = _run("-m", "onboard", "--sim-link", "udpout:127.0.0.1:9",
               "--gcs-link", f"udpin:127.0.0.1:{stack.gcs_port}", "--duration-s", "1")
    assert res.returncode == 2, res.stderr
    assert f"onboard: error: port {stack.gcs_port} in use by another program" in res.stderr
    assert stack.alive() == {"sim": True, "onboard": True}
