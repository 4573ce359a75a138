"""The thesis's flights as one command each: ``gcs scenario list`` / ``gcs scenario run NAME``.

A scenario is a data file (``groundstation/scenarios/NAME.toml``): emulator parameters,
autopilot parameters, a mission and the metric windows. The runner starts ``sim-vehicle`` and
``onboard`` as child processes on free loopback ports (lockstep unless ``--realtime``),
configures both through MAVLink (PARAM_SET, through the autopilot's router for the emulator),
uploads the mission, arms, switches to AUTO, records every message to MCAP, computes the
metrics **from the MCAP**, writes the report and always ends its children.

Timing is on the vehicle clock: the emulator starts held (``--hold``) so the whole
configuration happens at vehicle time 0, then ``SIM_HOLD`` = 0 lets time run; missions use
``NAV_DELAY`` with an absolute vehicle time (param1 = -1), so a take-off "at 5 s" happens at
5 s of simulation time however fast the lockstep runs, and a run repeats exactly. Faults are
scheduled in the emulator (``SIM_FLT_T_S``). The fault notice of ``fault-single`` (like the
diagnosis unit the thesis assumes, the runner tells the autopilot ``FTC_EFF``) is on the vehicle
clock too: ``fault_notice_delay_s`` after the scheduled fault the emulator holds time
(``SIM_HOLD_AT_S``), the runner sets ``FTC_EFF`` and lets time run again, so the notice takes
effect on the same frame in every run, however loaded the machine.

With ``RunOptions.signing_key`` (``gcs scenario run --signing-key FILE``) the key file is checked
before anything starts, onboard gets ``--signing-key FILE`` and the runner's ground link signs
with the same key (MAVLink 2 signing, :mod:`qball_common.signing`); the emulator link between
sim-vehicle and onboard stays unsigned, as ``onboard`` has it. The MCAP's ``scenario`` metadata
says ``signing: true``; the key itself is never written anywhere by the runner.

The files are read by :mod:`groundstation.scenario_config`, the children are started and ended
by :mod:`groundstation.launch`; this module is the run (and offers those modules' names too).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.client import ClientError, GroundClient
from groundstation.launch import (
    Children,
    Terminated,
    cpu_plan,
    raise_if_terminated,
    raise_on_sigterm,
)
from groundstation.launch import restore_thread_affinity as _restore_thread_affinity
from groundstation.launch import set_thread_affinity as _set_thread_affinity
from groundstation.missions import save_qgc_wpl
from groundstation.scenario_config import (
    REMOVED_KEYS,
    SIM_PARAM_PREFIX,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
    scenario_dir,
)
from groundstation.validation import check_flight
from qball_common.constants import CONTROLLERS as CONTROLLERS  # re-exported: users' scripts
from qball_common.constants import SOLVERS as SOLVERS  # take the names from here
from qball_common.constants import enum_index
from qball_common.ids import SIM_COMPID
from qball_common.link import UdpLink, free_udp_port
from qball_common.signing import SigningConfig, SigningKeyError

__all__ = ["CONTROLLERS", "METRIC_KEYS", "REMOVED_KEYS", "SIM_PARAM_PREFIX", "SOLVERS",
           "FlightFailed", "FlightInvalid", "RunOptions", "Scenario", "ScenarioError",
           "SigningSetupError", "Terminated", "cpu_plan", "list_scenarios", "load_scenario",
           "run_scenario", "scenario_dir", "selection_params", "write_metrics_json"]

_Children = Children  # the name the benches and tests patch

METRIC_KEYS = (
    "scenario",
    "controller",
    "solver",
    "seed",
    "completed",
    "valid",
    "invalid_reasons",
    "mission_completed",
    "sim_time_s",
    "wall_time_s",
    "speed_x_realtime",
    "rms_tracking_error_m",
    "max_tracking_error_m",
    "payload_overshoot_pct",
    "fault_max_alt_loss_m",
    "fault_recovery_s",
    "steady_state_offset_m",
    "max_tilt_rad",
    "hover_max_tilt_rad",
    "pwm_min",
    "pwm_max",
    "duty_saturation_pct",
    "hover_thrust_std_n",
    "soft_fallback_pct",
    "constraint_violations",
    "floor_contacts_in_flight",
    "fault_detections",
    "fault_detected_delay_s",
    "fault_motor_isolated",
    "fault_effectiveness_est",
    "authority_losses",
    "descent_max_rate_m_s",
    "touchdown_rate_m_s",
    "touchdown_tilt_rad",
    "qp_solve_us_p50",
    "qp_solve_us_p99",
    "tick_us_p99",
    "messages_recorded",
    "mcap_path",
)
CRASH_TILT_RAD = 1.2
# The runner records the control outputs at the tick rate (every tick's duties and TICK_US:
# hover thrust std, in-flight tick time); a scenario's [onboard] table may set it otherwise.
RUNNER_ONBOARD_DEFAULTS = {"TELEM_CTL_HZ": 100.0}
NOTICE_LOOKAHEAD_S = 0.5  # vehicle time before the notice from which the runner asks for the hold
DEAD_CHECK_S = 0.1  # wall time between the flight loop's checks that both children still run
CONFIG_DEADLINE_S = 4.5  # vehicle time by which the configuration must be done (first event at 5 s)


class SigningSetupError(ScenarioError):
    """The ``--signing-key`` file is missing, malformed or readable by others (nothing started)."""


class FlightFailed(ScenarioError):
    """The flight ran but failed; ``result`` holds the metrics of what was recorded."""

    def __init__(self, message: str, result: dict[str, Any]) -> None:
        super().__init__(message)
        self.result = result


class FlightInvalid(FlightFailed):
    """The flight ran to its end but did not do what its scenario says (``invalid_reasons``)."""


@dataclasses.dataclass(slots=True)
class RunOptions:
    controller: str = "mpc"
    solver: str = "auto"
    seed: int = 1
    realtime: bool = False
    out_dir: Path = Path("logs")
    report: bool = True
    wall_timeout_s: float | None = None
    progress: Callable[[str], None] | None = None
    signing_key: str | Path | None = None  # MAVLink 2 key file (mode 0600) for onboard + runner
    pin_cpus: bool = True  # lockstep: sim-vehicle + onboard on one core, the ground on the rest
    live_port: int | None = None  # serve the recording to Foxglove on this port (0 = any free)
    # False: no MCAP; the metrics from the same rows kept in memory (recorder.MemoryRecorder)
    record: bool = True
    # fork sim-vehicle and onboard from this process when it has them imported and one thread
    # (a campaign's flight process, forked from groundstation.campaign.zygote); else spawn
    fork_children: bool = False
    # filled with how each child started, name -> "forked" or "spawned" (the result holds
    # the metrics only)
    launched: dict[str, str] | None = None


def _vehicle_time_s(client: GroundClient) -> float:
    t = client.vehicle_time_s(wait_s=0.0)  # (the runner's client targets the autopilot, 1/1)
    return -1.0 if t is None else t


def _give_fault_notice(client: GroundClient, eff: float, notice_at: float, end_at: float,
                       realtime: bool, t: float) -> bool:
    """The diagnosis unit's notice (``FTC_EFF`` = ``eff``) at vehicle time ``notice_at``; True
    once given.

    Lockstep: the emulator holds time at ``notice_at`` (SIM_HOLD_AT_S), so the notice takes
    effect on the frame after it however far behind the ground reads: this waits for the hold
    (SIM_HOLD reads 1), sets FTC_EFF, moves the hold to the flight's end and lets time run.
    Real time: the vehicle time the ground last saw has reached ``notice_at``."""
    if realtime:
        if t < notice_at:
            return False
        client.param_set("FTC_EFF", eff)
        return True
    if client.param_get("SIM_HOLD", component=SIM_COMPID) != 1.0:
        return False  # not there yet
    client.param_set("FTC_EFF", eff)
    client.param_set("SIM_HOLD_AT_S", end_at, component=SIM_COMPID)
    client.param_set("SIM_HOLD", 0.0, component=SIM_COMPID)
    return True


def selection_params(controller: str, solver: str) -> dict[str, int]:
    """``CTRL_TYPE`` and ``MPC_SOLVER`` that select ``controller`` and ``solver`` onboard, by name
    through the autopilot's own table (``qball_common.constants.ENUMS``), never a copy of it."""
    return {
        "CTRL_TYPE": enum_index("CTRL_TYPE", controller),
        "MPC_SOLVER": enum_index("MPC_SOLVER", solver),
    }


def run_scenario(name: str, opts: RunOptions | None = None) -> dict[str, Any]:
    """Fly one scenario; return the metrics dict (``METRIC_KEYS``). Raises ScenarioError on failure
    (after ending the children and keeping what was recorded)."""
    from groundstation.metrics import compute_metrics, wanted_topic
    from groundstation.recorder import McapRecorder, MemoryRecorder

    opts = opts or RunOptions()
    if not opts.record and (opts.report or opts.live_port is not None):
        raise ScenarioError("a flight that is not recorded has no report and no live view "
                            "(they read the recording)")
    if opts.controller not in CONTROLLERS:
        raise ScenarioError(f"controller {opts.controller!r}: one of {', '.join(CONTROLLERS)}")
    if opts.solver not in SOLVERS:
        raise ScenarioError(f"solver {opts.solver!r}: one of {', '.join(SOLVERS)}")
    signing = _signing_config(opts.signing_key)  # before any file, port or process
    sc = load_scenario(name)
    say = opts.progress or (lambda s: None)
    out_dir = Path(opts.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = f"{sc.name}-{opts.controller}-{stamp}-{os.getpid()}"
    mcap_path = out_dir / f"{base}.mcap"
    work = Path(tempfile.mkdtemp(prefix=f"scenario-{sc.name}-"))
    save_qgc_wpl(work / "mission.waypoints", list(sc.mission))
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    py = sys.executable
    sim_argv = [
        py,
        "-m",
        "sim_vehicle",
        "--link",
        f"udpin:127.0.0.1:{sim_port}",
        "--realtime" if opts.realtime else "--lockstep",
        "--seed",
        str(opts.seed),
        "--payload-kg",
        repr(sc.payload_kg),
        *([] if opts.realtime else ["--hold"]),  # time held at 0 while we configure
    ]
    onb_argv = [
        py,
        "-m",
        "onboard",
        "--sim-link",
        f"udpout:127.0.0.1:{sim_port}",
        "--gcs-link",
        f"udpout:127.0.0.1:{gcs_port}",
        "--realtime" if opts.realtime else "--lockstep",
        *(
            []
            if opts.signing_key is None  # same file as ours (checked above): onboard signs too
            else ["--signing-key", str(Path(opts.signing_key).resolve())]
        ),
    ]
    onboard_params = {
        **RUNNER_ONBOARD_DEFAULTS,
        **selection_params(opts.controller, opts.solver),
        **sc.onboard_params,
    }
    metadata: dict[str, dict[str, Any]] = {
        "vehicle": {
            "name": "Qball-X4 (emulated)",
            "emulator": "sim_vehicle",
            "autopilot": "onboard",
        },
        "scenario": {
            "name": sc.name,
            "description": sc.description,
            "figures": sc.figures,
            "controller": opts.controller,
            "solver": opts.solver,
            "seed": opts.seed,
            "mode": "realtime" if opts.realtime else "lockstep",
            "signing": signing is not None,  # that it was signed, never the key
            # what its metrics were computed with: `gcs report FILE` computes the same
            "hold_windows_s": [list(w) for w in sc.hold_windows_s],
            "tilt_limit_rad": sc.tilt_limit_rad,
        },
        "parameters": {**{k: v for k, v in onboard_params.items()}, **sc.sim_params},
        "mission": {"qgc_wpl": (work / "mission.waypoints").read_text()},
    }
    children = Children(work, fork=opts.fork_children)
    plan = cpu_plan() if opts.pin_cpus and not opts.realtime else None
    affinity_before: dict[int, set[int]] = {}
    if plan is not None:
        metadata["scenario"]["cpus"] = {"chain": sorted(plan[0]), "ground": sorted(plan[1])}
    from groundstation.live import recorder_extras  # scene channels; live view if asked

    extras = recorder_extras(metadata["mission"]["qgc_wpl"], opts.live_port, opts.progress)
    memory = None if opts.record else MemoryRecorder(wanted_topic)
    recorder = memory or McapRecorder(mcap_path, metadata=metadata, derivers=extras.derivers,
                                      taps=extras.taps)
    log_note = f"log: {mcap_path}" if memory is None else "not recorded"
    link = UdpLink(f"udpin:127.0.0.1:{gcs_port}", 255, 190, signing=signing)
    wall0 = time.monotonic()
    failure: str | None = None
    completed = False
    end_at = sc.duration_s + 0.05
    notice_at = sc.fault_notice_at_s
    if notice_at is not None and notice_at >= sc.duration_s:
        notice_at = None  # after the flight's end: nothing to tell
    t_flown: float | None = None
    wall_timeout = opts.wall_timeout_s or (
        sc.duration_s * 1.5 + 30.0 if opts.realtime else max(60.0, sc.duration_s * 3.0)
    )
    unfreeze = False  # the flight loop's gc.freeze, given back in the finally
    term_before = raise_on_sigterm()
    try:
        link.open()
        client = GroundClient(link, timeout_s=0.5, retries=6)
        client.add_listener(recorder.record)
        children.start("sim-vehicle", sim_argv, close_fds=[link.fileno()])
        children.start("onboard", onb_argv, close_fds=[link.fileno()])
        if opts.launched is not None:
            opts.launched.update(children.launched)
        recorder.start()  # after the children: its writer thread would keep them from a fork
        say(f"{sc.name}: started sim-vehicle and onboard on 127.0.0.1:{sim_port}/{gcs_port}")
        try:
            client.wait_heartbeat(10.0)
            for k, v in onboard_params.items():
                client.param_set(k, v)
            for k, v in sc.sim_params.items():
                client.param_set(k, v, component=SIM_COMPID)
            client.mission_upload(list(sc.mission))
            client.arm_when_ready()
            client.set_mode("AUTO")
            if plan is not None:  # after start-up (the imports ran on every core)
                children.pin(plan[0])
                affinity_before = _set_thread_affinity(plan[1])
            if not opts.realtime:
                # time stops at the fault notice (given while time stands, below), then a few
                # frames past the end, however far behind the ground reads
                client.param_set("SIM_HOLD_AT_S", notice_at if notice_at is not None else end_at,
                                 component=SIM_COMPID)
                client.param_set("SIM_HOLD", 0.0, component=SIM_COMPID)  # time starts now
        except ClientError as exc:
            dead = children.dead()
            raise ScenarioError(f"configuration failed: {dead or exc}") from exc
        t_cfg = _vehicle_time_s(client)
        if t_cfg > CONFIG_DEADLINE_S:
            raise ScenarioError(
                f"configuration ended at vehicle time {t_cfg:.2f} s, after the "
                f"{CONFIG_DEADLINE_S} s deadline (machine too loaded?)"
            )
        say(
            f"{sc.name}: configured at t={t_cfg:.2f} s, flying {sc.duration_s:.0f} s "
            f"with {opts.controller}"
        )
        next_say = 10.0
        next_dead_check = 0.0
        # What exists now (the modules, the scenario, the configured client) outlives the
        # flight: kept out of the cycle collector's passes, which otherwise walk it again on
        # each full collection while the recorder's messages pile up (no-record square:
        # 0.10 -> 0.05 CPU s in the collector); given back after the flight (finally) unless
        # the process held frozen objects before (a campaign's flight, forked from the launcher,
        # which froze its imports: one flight, then it ends)
        unfreeze = gc.get_freeze_count() == 0
        gc.freeze()
        while True:
            client.pump(0.05)
            raise_if_terminated()
            t = _vehicle_time_s(client)
            if t >= sc.duration_s:
                completed = True
                t_flown = t
                break
            if t >= next_say:
                say(f"{sc.name}: t={t:.0f} s")
                next_say += 10.0
            now = time.monotonic()
            if now >= next_dead_check:  # two waitpid calls: ten times a second is enough
                next_dead_check = now + DEAD_CHECK_S
                dead = children.dead()
                if dead:
                    failure = dead
                    break
            att = client.state.get(1, SIM_COMPID, "ATTITUDE")
            if att is not None and max(abs(att.roll), abs(att.pitch)) > CRASH_TILT_RAD:
                failure = (
                    f"crash: truth tilt {max(abs(att.roll), abs(att.pitch)):.2f} rad at t={t:.1f} s"
                )
                break
            if time.monotonic() - wall0 > wall_timeout:
                failure = (f"timeout: vehicle time {t:.1f} s of {sc.duration_s:.0f} s after "
                           f"{wall_timeout:.0f} s wall")
                break
            if notice_at is not None and t >= notice_at - NOTICE_LOOKAHEAD_S:
                assert sc.fault_notice_eff is not None  # notice_at is None without it
                try:
                    if _give_fault_notice(client, sc.fault_notice_eff, notice_at, end_at,
                                          opts.realtime, t):
                        say(f"{sc.name}: fault notice FTC_EFF={sc.fault_notice_eff} at "
                            f"t={notice_at:.2f} s")
                        notice_at = None
                except ClientError as exc:
                    failure = f"fault notice failed: {children.dead() or exc}"
                    break
    finally:
        if unfreeze:
            gc.unfreeze()
        wall_s = time.monotonic() - wall0
        children.close()
        link.close()
        recorder.finish()
        extras.close()
        _restore_thread_affinity(affinity_before)
        if term_before is not None:
            signal.signal(signal.SIGTERM, term_before)
    from groundstation.metrics import flight_from_columns, load_flight

    if memory is None:
        arrays = load_flight(mcap_path)
    else:  # the columns of the rows the file would hold, as load_flight reads them
        arrays = dataclasses.replace(flight_from_columns(memory.columns()),
                                     messages_recorded=memory.mavlink_count)
    metrics = compute_metrics(
        mcap_path,
        arrays=arrays,
        hold_windows_s=sc.hold_windows_s,
        tilt_limit_rad=sc.tilt_limit_rad,
    )
    if t_flown is not None:
        metrics["sim_time_s"] = t_flown
    sim_time = metrics.get("sim_time_s") or 0.0
    mission_done, reasons = check_flight(arrays, sc.expect, len(sc.mission))
    if failure is not None:
        reasons.insert(0, failure)
    elif not completed:
        reasons.insert(0, "the flight did not run to its end")
    result: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    result.update({k: metrics.get(k) for k in METRIC_KEYS if k in metrics})
    result.update(
        {
            "scenario": sc.name,
            "controller": opts.controller,
            "solver": opts.solver,
            "seed": opts.seed,
            "completed": completed and failure is None,
            "valid": completed and failure is None and not reasons,
            "invalid_reasons": reasons,
            "mission_completed": mission_done,
            "wall_time_s": wall_s,
            "speed_x_realtime": (sim_time / wall_s) if wall_s > 0 else None,
            "mcap_path": None if memory is not None else str(mcap_path),
        }
    )
    if opts.report:
        from groundstation.report import write_report

        write_report(mcap_path, out_dir / base, metrics=result,
                     tilt_limit_rad=sc.tilt_limit_rad)
    if failure is not None:
        raise FlightFailed(
            f"{sc.name} with {opts.controller}: {failure} ({log_note}, "
            f"children logs: {work})",
            result,
        )
    if reasons:
        raise FlightInvalid(
            f"{sc.name} with {opts.controller}: invalid, because " + "; ".join(reasons)
            + f" ({log_note})",
            result,
        )
    return result


def _signing_config(key_file: str | Path | None) -> SigningConfig | None:
    """The runner's signing from ``key_file`` (None: unsigned); the error names the file only."""
    if key_file is None:
        return None
    try:
        return SigningConfig.from_key_file(key_file)
    except SigningKeyError as exc:
        raise SigningSetupError(f"--signing-key: {exc}") from None


def write_metrics_json(path: str | Path, result: dict[str, Any]) -> None:
    """The metrics JSON at ``path``, its folders made as needed (e.g. inside --out)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({k: result.get(k) for k in METRIC_KEYS}, indent=2) + "\n")
