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

import numpy as np
import pytest
from mcap.reader import make_reader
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


def _mcap_rows(path: str, topics: set[str]) -> dict[str, list[tuple[int, dict]]]:
    """(log_time, fields) per topic, read with the mcap library itself (not our logio)."""
    out: dict[str, list[tuple[int, dict]]] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _s, ch, msg in make_reader(f).iter_messages(topics=sorted(topics)):
            out[ch.topic].append((msg.log_time, json.loads(msg.data)))
    return out


def test_square_mpc_flies_all_four_legs_and_proves_it(tmp_path_factory):
    r = fly(tmp_path_factory, "square")
    assert r["completed"] is True and r["valid"] is True, r["invalid_reasons"]
    assert r["mission_completed"] is True and r["invalid_reasons"] == []
    assert set(r) == set(METRIC_KEYS)
    assert r["sim_time_s"] >= 60.0
    rows = _mcap_rows(r["mcap_path"], {"/mavlink/1/1/POSITION_TARGET_LOCAL_NED",
                                       "/mavlink/1/25/LOCAL_POSITION_NED",
                                       "/mavlink/1/1/STATUSTEXT"})
    # the published target visits (1,0), (1,1), (0,1), (0,0) in that order
    corners = []
    for _log, d in rows["/mavlink/1/1/POSITION_TARGET_LOCAL_NED"]:
        c = (round(d["x"], 3), round(d["y"], 3))
        if abs(d["z"] + 0.8) < 1e-3 and (not corners or corners[-1] != c):
            corners.append(c)
    assert corners[-4:] == [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)], corners
    truth = rows["/mavlink/1/25/LOCAL_POSITION_NED"]
    end = truth[-1][1]
    assert math.dist((end["x"], end["y"], -end["z"]), (0.0, 0.0, 0.8)) < 0.05
    # RMS recomputed here: truth against the target in effect, every sample from the take-off
    # command to the end, on the vehicle clock (the text says "t=<vehicle s>"; the ground's
    # receive times of the text and of the truth, from two processes, drift apart under load)
    t_cmd = next(float(d["text"].rsplit("t=", 1)[1])
                 for _log, d in rows["/mavlink/1/1/STATUSTEXT"]
                 if d["text"].startswith("takeoff to"))
    targets = [(d["time_boot_ms"], (d["x"], d["y"], d["z"]))
               for _log, d in rows["/mavlink/1/1/POSITION_TARGET_LOCAL_NED"]]
    sq, n, j = 0.0, 0, -1
    for _log, d in truth:
        while j + 1 < len(targets) and targets[j + 1][0] <= d["time_boot_ms"]:
            j += 1
        if d["time_boot_ms"] * 1e-3 < t_cmd or j < 0:
            continue
        sq += math.dist((d["x"], d["y"], d["z"]), targets[j][1]) ** 2
        n += 1
    assert n > 2500  # truth at 50 Hz or more over the 55 s from the take-off command
    assert r["rms_tracking_error_m"] == pytest.approx(math.sqrt(sq / n), rel=0.02)
    # the reference steps 1 m at each corner, so RMS includes the transients
    assert 0.2 < r["rms_tracking_error_m"] < 0.45
    assert r["max_tilt_rad"] < 0.2618
    assert r["constraint_violations"] == 0
    assert r["floor_contacts_in_flight"] == 0
    assert r["steady_state_offset_m"] < 0.005
    assert r["duty_saturation_pct"] is not None and 0.0 <= r["duty_saturation_pct"] < 5.0
    assert r["hover_thrust_std_n"] is not None and r["hover_thrust_std_n"] > 0.0
    assert r["messages_recorded"] > 10_000
    assert os.path.getsize(r["mcap_path"]) > 0


@pytest.mark.parametrize("controller", ["mpc-efficient", "pid", "gs-pid", "lqr"])
def test_square_every_controller_completes_its_mission(tmp_path_factory, controller):
    r = fly(tmp_path_factory, "square", controller)
    assert r["valid"] is True, r["invalid_reasons"]
    assert r["mission_completed"] is True


def test_a_flight_that_does_not_fly_its_mission_is_invalid_and_says_why(tmp_path):
    # the square with a plant too heavy to lift (4 motors at full duty: 19.2 N < 2.2 kg g)
    body = open(load_scenario("square").source).read()
    body = body.replace("SIM_BATT_EN = 0", "SIM_BATT_EN = 0\nSIM_MASS_KG = 2.2")
    body = body.replace("MDL_PAYLOAD_KG = 0.0", "MDL_PAYLOAD_KG = 0.0\nMIS_TKOFF_TMO_S = 3")
    heavy = tmp_path / "square-heavy.toml"
    heavy.write_text(body.replace('name = "square"', 'name = "square-heavy"'))
    out = tmp_path / "m.json"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "scenario", "run", str(heavy), "--no-report",
         "--quiet", "--out", str(tmp_path), "--metrics-json", str(out)],
        capture_output=True, text=True, timeout=240)
    assert proc.returncode == 1
    assert "invalid, because take-off not reached: 0.00 of 0.80 m by 12.0 s" in proc.stderr
    data = json.loads(out.read_text())
    assert data["completed"] is True and data["valid"] is False
    assert data["mission_completed"] is False
    assert "autopilot: takeoff not reached: 0.00 of 0.80 m, aborted" in data["invalid_reasons"]
    assert any(x.startswith("waypoint 1 of 4") for x in data["invalid_reasons"])


def test_payload_drop_mpc_overshoots_less_than_pid(tmp_path_factory):
    mpc = fly(tmp_path_factory, "payload-drop", "mpc")
    pid = fly(tmp_path_factory, "payload-drop", "pid")
    assert mpc["completed"] and pid["completed"]
    assert mpc["payload_overshoot_pct"] is not None and pid["payload_overshoot_pct"] is not None
    assert mpc["payload_overshoot_pct"] < pid["payload_overshoot_pct"]
    assert mpc["payload_overshoot_pct"] < 17.0  # the thesis's MPC figure (Fig. 4.21)


def test_payload_drop_constrained_holds_its_band_after_a_short_fallback(tmp_path_factory):
    """The default (MDL_MASS_EST 1): the hard 2 cm band is infeasible for a few steps at the
    release (solved soft, counted), then holds: a valid flight."""
    con = fly(tmp_path_factory, "payload-drop-constrained", "mpc")
    assert con["valid"] is True
    assert 0.0 < con["soft_fallback_pct"] < 5.0
    free = fly(tmp_path_factory, "payload-drop", "mpc")
    assert free["soft_fallback_pct"] == 0.0  # no hard band, nothing to fall back from


def test_payload_drop_constrained_thesis_setting_says_it_fell_back_and_did_not_hold(tmp_path):
    """MDL_MASS_EST 0 (the release not in the model): the band is infeasible after the release,
    the steps solved soft are counted, and the altitude that oscillates around the set-point
    to the end makes the flight invalid."""
    body = open(load_scenario("payload-drop-constrained").source).read()
    body = body.replace("MDL_PAYLOAD_KG = 0.3", "MDL_PAYLOAD_KG = 0.3\nMDL_MASS_EST = 0")
    assert "MDL_MASS_EST = 0" in body
    path = tmp_path / "pdc-thesis.toml"
    path.write_text(body.replace('name = "payload-drop-constrained"', 'name = "pdc-thesis"'))
    out = tmp_path / "m.json"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "scenario", "run", str(path), "--no-report",
         "--quiet", "--out", str(tmp_path), "--metrics-json", str(out)],
        capture_output=True, text=True, timeout=240)
    assert proc.returncode == 1, proc.stderr
    con = json.loads(out.read_text())
    assert con["completed"] is True and con["valid"] is False
    assert any(r.startswith("ended ") for r in con["invalid_reasons"]), con["invalid_reasons"]
    assert con["soft_fallback_pct"] is not None and con["soft_fallback_pct"] > 5.0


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
    # recovery is the time back inside the 5 cm band: None when the loss never left it
    if mpc["fault_max_alt_loss_m"] <= 0.05:
        assert mpc["fault_recovery_s"] is None
    else:
        assert mpc["fault_recovery_s"] is not None and mpc["fault_recovery_s"] < 10.0
    assert lqr["fault_max_alt_loss_m"] is not None
    assert mpc["fault_max_alt_loss_m"] < lqr["fault_max_alt_loss_m"]


def test_model_error_efficient_keeps_an_offset_integral_does_not(tmp_path_factory):
    eff = fly(tmp_path_factory, "model-error-tref", "mpc-efficient")
    integ = fly(tmp_path_factory, "model-error-tref", "mpc")
    assert eff["valid"] and integ["valid"], (eff["invalid_reasons"], integ["invalid_reasons"])
    assert eff["steady_state_offset_m"] > 0.01
    assert integ["steady_state_offset_m"] < 0.001


def test_model_error_at_table_4_1_the_efficient_mpc_cannot_lift_and_is_invalid(tmp_path_factory):
    with pytest.raises(FlightFailed) as exc:
        fly(tmp_path_factory, "model-error", "mpc-efficient")
    r = exc.value.result
    assert r["completed"] is True and r["valid"] is False
    assert any(x.startswith("take-off not reached:") for x in r["invalid_reasons"])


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
    assert data["valid"] is True and data["invalid_reasons"] == []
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


def test_sigterm_to_the_runner_ends_its_children_and_keeps_the_recording(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "scenario", "run", "square", "--no-report",
         "--out", str(tmp_path)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    kids: list[int] = []
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if "flying" in line:
                break
        kids = [p for p in _children_of(proc.pid)
                if b"sim_vehicle" in _cmdline(p) or b"onboard" in _cmdline(p)]
        assert len(kids) == 2
        proc.send_signal(signal.SIGTERM)
        err = proc.stderr.read()
        assert proc.wait(timeout=20) == 1
        assert "terminated (SIGTERM)" in err and "Traceback" not in err
        for pid in kids:  # ended by the runner, not left flying (reaped or gone)
            assert not os.path.exists(f"/proc/{pid}") or b"" == _cmdline(pid) or \
                open(f"/proc/{pid}/stat").read().split()[2] == "Z"
        mcaps = list(tmp_path.glob("square-mpc-*.mcap"))
        assert len(mcaps) == 1 and mcaps[0].stat().st_size > 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in kids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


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
    # where the processes run changes nothing in lockstep: the same flight to the bit, sample
    # for sample at every vehicle time both recordings hold (UDP to the ground may drop a
    # datagram on a loaded machine: the lockstep chain does not wait for the recorder, so the
    # sets of recorded samples, and with them the RMS, can differ in the 4th digit)
    from groundstation.metrics import load_flight

    a, b = load_flight(r["mcap_path"]), load_flight(free["mcap_path"])
    common, ia, ib = np.intersect1d(a.truth_t_s, b.truth_t_s, return_indices=True)
    assert len(common) >= 0.95 * max(len(a.truth_t_s), len(b.truth_t_s))
    np.testing.assert_array_equal(a.truth_ned_m[ia], b.truth_ned_m[ib])
    assert free["rms_tracking_error_m"] == pytest.approx(r["rms_tracking_error_m"], rel=0.01)


def _fault_hover_toml(delay_s: float | None, fault_t: str = "5.0") -> str:
    """The short hover with motor 1 at 90 % from ``fault_t`` and the runner's fault notice."""
    body = hover_scenario_toml("fault-hover", land_s=7.0)
    head, sim_rest = body.split("[sim]\n", 1)
    notice = "fault_notice_eff = 0.9\n" + (
        "" if delay_s is None else f"fault_notice_delay_s = {delay_s}\n")
    sim = (f"SIM_BATT_EN = 0\nSIM_FLT_T_S = {fault_t}\nSIM_FLT_EFF = 0.9\nSIM_FLT_MASK = 1\n")
    return head + notice + "[sim]\n" + sim + sim_rest.replace(
        "[expect]", "[onboard]\nMDL_PAYLOAD_KG = 0.0\nFTC_RELAX = 1\n\n[expect]", 1)


def test_fault_notice_is_given_on_the_vehicle_clock_and_repeats_to_the_frame(tmp_path):
    from groundstation.metrics import load_flight

    scenario = tmp_path / "fault-hover.toml"
    scenario.write_text(_fault_hover_toml(0.3))
    said: list[str] = []
    r = run_scenario(str(scenario), RunOptions(out_dir=tmp_path / "a", report=False,
                                               progress=said.append))
    assert r["valid"] is True, r["invalid_reasons"]
    assert any("fault notice FTC_EFF=0.9 at t=5.30 s" in s for s in said), said
    a = load_flight(r["mcap_path"])
    told = [t for t, _src, text in a.events if text.startswith("fault notice")]
    applied = [t for t, _src, text in a.events if text.startswith("SIM: fault applied")]
    assert applied == [pytest.approx(5.0, abs=1e-6)]
    # the autopilot takes the notice while time stands at 5.30 s, and says so on its next tick
    assert len(told) == 1 and 5.3 - 1e-6 <= told[0] <= 5.3 + 0.03, told
    # a second run (the ground on any core, so its reads come at other wall times) flies the
    # same flight after the notice, sample for sample
    b = load_flight(run_scenario(str(scenario), RunOptions(
        out_dir=tmp_path / "b", report=False, pin_cpus=False))["mcap_path"])
    common, ia, ib = np.intersect1d(a.truth_t_s, b.truth_t_s, return_indices=True)
    late = common > 5.3
    assert late.sum() > 50
    np.testing.assert_array_equal(a.truth_ned_m[ia][late], b.truth_ned_m[ib][late])


def test_a_fault_notice_without_a_scheduled_fault_or_with_a_negative_delay_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_fault_hover_toml(-0.1))
    with pytest.raises(ScenarioError, match="fault_notice_delay_s must be >= 0, got -0.1"):
        load_scenario(str(bad))
    bad.write_text(_fault_hover_toml(None, fault_t="-1.0"))
    with pytest.raises(ScenarioError, match=r"fault_notice_eff needs a scheduled fault"):
        load_scenario(str(bad))
    bad.write_text(_fault_hover_toml(None))
    assert load_scenario(str(bad)).fault_notice_at_s == pytest.approx(5.2)  # the default delay
