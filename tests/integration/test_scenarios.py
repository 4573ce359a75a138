"""The thesis's flights end to end (issue 6): real sim-vehicle and onboard processes in lockstep,
metrics computed from the MCAP. Each run is cached per (scenario, controller) for the module, so
a comparison test and a bound test on the same flight share one flight.

The bounds are this stack's measured behaviour with margin, and the orderings are the thesis's
claims (Figs. 4.3, 4.19, 4.22, 4.30, 3.4-3.6); where our numbers differ from the thesis the README
says so.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys

import pytest
from test_onboard_harness import hover_scenario_toml

from groundstation.scenario import (
    METRIC_KEYS,
    FlightFailed,
    RunOptions,
    ScenarioError,
    load_scenario,
    run_scenario,
)

_cache: dict[tuple[str, str], dict] = {}


def fly(tmp_path_factory, scenario: str, controller: str = "mpc") -> dict:
    key = (scenario, controller)
    if key not in _cache:
        out = tmp_path_factory.mktemp(f"{scenario}-{controller}")
        _cache[key] = run_scenario(scenario, RunOptions(controller=controller, out_dir=out,
                                                        report=False))
    return _cache[key]


def test_square_mpc_completes_within_bounds(tmp_path_factory):
    r = fly(tmp_path_factory, "square")
    assert r["completed"] is True
    assert set(r) == set(METRIC_KEYS)
    assert r["sim_time_s"] >= 60.0
    # the reference steps 1 m at each corner, so RMS includes the transients
    assert 0.2 < r["rms_tracking_error_m"] < 0.45
    assert r["max_tilt_rad"] < 0.2618
    assert 0.06 <= r["pwm_min"] <= r["pwm_max"] <= 0.1
    assert r["constraint_violations"] == 0
    assert r["floor_contacts_in_flight"] == 0
    assert r["steady_state_offset_m"] < 0.005
    assert r["messages_recorded"] > 10_000
    assert os.path.getsize(r["mcap_path"]) > 0


def test_payload_drop_mpc_overshoots_less_than_pid(tmp_path_factory):
    mpc = fly(tmp_path_factory, "payload-drop", "mpc")
    pid = fly(tmp_path_factory, "payload-drop", "pid")
    assert mpc["completed"] and pid["completed"]
    assert mpc["payload_overshoot_pct"] is not None and pid["payload_overshoot_pct"] is not None
    assert mpc["payload_overshoot_pct"] < pid["payload_overshoot_pct"]
    assert mpc["payload_overshoot_pct"] < 17.0  # the thesis's MPC figure (Fig. 4.21)


def test_payload_drop_constrained_overshoots_less(tmp_path_factory):
    free = fly(tmp_path_factory, "payload-drop", "mpc")
    con = fly(tmp_path_factory, "payload-drop-constrained", "mpc")
    assert con["completed"]
    assert con["payload_overshoot_pct"] < free["payload_overshoot_pct"]


def test_payload_drop_scheduled_mpc_meets_the_5_pct_aim(tmp_path_factory):
    """With the model mass following the release it commands, the MPC's overshoot is within
    the issue's 5 % aim and a fraction of the unscheduled flight's (same plant, same seed)."""
    free = fly(tmp_path_factory, "payload-drop", "mpc")
    sched = fly(tmp_path_factory, "payload-drop-scheduled", "mpc")
    assert sched["completed"]
    assert sched["payload_overshoot_pct"] <= 5.0
    assert sched["payload_overshoot_pct"] < 0.5 * free["payload_overshoot_pct"]
    assert sched["steady_state_offset_m"] < 0.001


def test_fault_collective_mpc_recovers_and_loses_less_than_lqr(tmp_path_factory):
    mpc = fly(tmp_path_factory, "fault-collective", "mpc")
    lqr = fly(tmp_path_factory, "fault-collective", "lqr")
    assert mpc["completed"]
    assert mpc["floor_contacts_in_flight"] == 0
    assert mpc["fault_max_alt_loss_m"] is not None and mpc["fault_max_alt_loss_m"] < 0.10
    assert mpc["fault_recovery_s"] is not None and mpc["fault_recovery_s"] < 10.0
    assert lqr["fault_max_alt_loss_m"] is not None
    assert mpc["fault_max_alt_loss_m"] < lqr["fault_max_alt_loss_m"]


def test_model_error_efficient_keeps_an_offset_integral_does_not(tmp_path_factory):
    eff = fly(tmp_path_factory, "model-error", "mpc-efficient")
    integ = fly(tmp_path_factory, "model-error", "mpc")
    assert eff["completed"] and integ["completed"]
    assert eff["steady_state_offset_m"] > 0.01
    assert integ["steady_state_offset_m"] < 0.001


def test_envelope_unconstrained_exceeds_15_deg_constrained_never(tmp_path_factory):
    con = fly(tmp_path_factory, "envelope", "mpc")
    unc = fly(tmp_path_factory, "envelope-unconstrained", "mpc")
    assert con["completed"] and unc["completed"]
    # per-axis |roll|, |pitch| above 15 deg are the constraint violations of the envelope
    assert con["constraint_violations"] == 0
    assert unc["constraint_violations"] > 0
    assert unc["max_tilt_rad"] > math.radians(15.0)


def test_metrics_json_has_exactly_the_contract_keys(tmp_path):
    out = tmp_path / "m.json"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "scenario", "run", "model-error", "--no-report",
         "--quiet", "--out", str(tmp_path), "--metrics-json", str(out)],
        capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert list(data) == list(METRIC_KEYS)
    assert data["scenario"] == "model-error" and data["completed"] is True
    assert data["speed_x_realtime"] > 1.0
    assert "steady_state_offset_m" in proc.stdout


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except OSError:  # gone already (e.g. the ps that listed it)
        return b""


def _children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def test_a_killed_child_stops_the_run_with_a_clear_error_and_no_orphan(tmp_path):
    killed: list[int] = []

    def kill_sim_once_flying(line: str) -> None:
        if killed or "flying" not in line:
            return
        for pid in _children_of(os.getpid()):
            if b"sim_vehicle" in _cmdline(pid):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

    with pytest.raises(FlightFailed, match="sim-vehicle exited with code -9") as exc:
        run_scenario("square", RunOptions(out_dir=tmp_path, report=False,
                                          progress=kill_sim_once_flying))
    assert killed
    assert exc.value.result["completed"] is False
    assert [p for p in _children_of(os.getpid()) if b"onboard" in _cmdline(p)] == []


def test_unknown_scenario_and_bad_file_are_clear_errors(tmp_path):
    with pytest.raises(ScenarioError, match="no scenario 'nope'"):
        load_scenario("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = 10\n[[mission]]\ncmd = "teleport"\n')
    with pytest.raises(ScenarioError, match="unknown cmd 'teleport'"):
        load_scenario(str(bad))
    bad.write_text("this is = = not toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(str(bad))
    proc = subprocess.run([sys.executable, "-m", "groundstation", "scenario", "run", "nope"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "no scenario 'nope'" in proc.stderr and "Traceback" not in proc.stderr


_HOVER_TOML = hover_scenario_toml("short-hover", land_s=5.0)


def test_lockstep_run_puts_the_chain_on_one_core_and_restores_the_ground(tmp_path):
    scenario = tmp_path / "short-hover.toml"
    scenario.write_text(_HOVER_TOML)
    before = os.sched_getaffinity(0)
    seen: dict[str, set[int]] = {}

    def look(line: str) -> None:
        if seen or "configured" not in line:  # pinned once configured (start-up runs free)
            return
        for pid in _children_of(os.getpid()):
            cmd = _cmdline(pid)
            for name, module in (("sim", b"sim_vehicle"), ("onboard", b"onboard")):
                if module in cmd:
                    seen[name] = os.sched_getaffinity(pid)
        seen["ground"] = os.sched_getaffinity(0)

    r = run_scenario(str(scenario), RunOptions(out_dir=tmp_path, report=False, progress=look))
    assert r["completed"] is True
    if len(before) >= 2:
        chain = {max(before)}
        assert seen["sim"] == seen["onboard"] == chain
        assert seen["ground"] == before - chain
    else:  # one core: nothing to place
        assert seen["sim"] == seen["onboard"] == seen["ground"] == before
    assert os.sched_getaffinity(0) == before  # the runner's own threads are given back
    free = run_scenario(str(scenario), RunOptions(out_dir=tmp_path / "free", report=False,
                                                  pin_cpus=False))
    # where the processes run changes nothing in lockstep: same flight to the bit
    assert free["rms_tracking_error_m"] == r["rms_tracking_error_m"]
