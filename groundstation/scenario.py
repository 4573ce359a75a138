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
scheduled in the emulator (``SIM_FLT_T_S``). The one thing the runner does on its own clock
is the fault notice of ``fault-single``: like the diagnosis unit the thesis assumes, it
tells the autopilot (``FTC_EFF``) when the emulator reports the fault.

With ``RunOptions.signing_key`` (``gcs scenario run --signing-key FILE``) the key file is checked
before anything starts, onboard gets ``--signing-key FILE`` and the runner's ground link signs
with the same key (MAVLink 2 signing, :mod:`qball_common.signing`); the emulator link between
sim-vehicle and onboard stays unsigned, as ``onboard`` has it. The MCAP's ``scenario`` metadata
says ``signing: true``; the key itself is never written anywhere by the runner.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from groundstation.client import ClientError, GroundClient
from groundstation.missions import MissionItem, save_qgc_wpl
from groundstation.validation import Expectations, ExpectError, check_flight
from qball_common.constants import CONTROLLERS as CONTROLLERS  # re-exported: users' scripts
from qball_common.constants import SOLVERS as SOLVERS  # take the names from here
from qball_common.constants import enum_index
from qball_common.ids import SIM_COMPID
from qball_common.link import UdpLink, free_udp_port, mavlink
from qball_common.signing import SigningConfig, SigningKeyError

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
REMOVED_KEYS = {
    "tracking_window_s": "tracking error is over every sample from the take-off command to the "
    "end; declare hover holds as hold_windows_s",
    "steady_window_s": "use hold_windows_s = [[start, end], ...]",
}
CONFIG_DEADLINE_S = 4.5  # vehicle time by which the configuration must be done (first event at 5 s)
SIM_PARAM_PREFIX = "SIM_"


class ScenarioError(RuntimeError):
    """A scenario that could not be loaded, or a flight that failed (the message says why)."""


class SigningSetupError(ScenarioError):
    """The ``--signing-key`` file is missing, malformed or readable by others (nothing started)."""


class FlightFailed(ScenarioError):
    """The flight ran but failed; ``result`` holds the metrics of what was recorded."""

    def __init__(self, message: str, result: dict[str, Any]) -> None:
        super().__init__(message)
        self.result = result


class FlightInvalid(FlightFailed):
    """The flight ran to its end but did not do what its scenario says (``invalid_reasons``)."""


@dataclasses.dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    figures: str
    duration_s: float
    hold_windows_s: tuple[tuple[float, float], ...]
    expect: Expectations
    tilt_limit_rad: float
    payload_kg: float
    sim_params: dict[str, float]
    onboard_params: dict[str, float]
    mission: tuple[MissionItem, ...]
    fault_notice_eff: float | None
    takeoff_alt_m: float | None
    source: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ScenarioError(f"{self.source}: duration_s must be > 0, got {self.duration_s}")
        for a, b in self.hold_windows_s:
            if not 0 <= a < b <= self.duration_s:
                raise ScenarioError(
                    f"{self.source}: hold_windows_s: [{a}, {b}] must have 0 <= start < end <= "
                    f"duration_s ({self.duration_s})"
                )
        if not self.mission:
            raise ScenarioError(f"{self.source}: no mission items")


def scenario_dir() -> Path:
    return Path(str(resources.files("groundstation") / "scenarios"))


def list_scenarios() -> list[Scenario]:
    return [load_scenario(p.stem) for p in sorted(scenario_dir().glob("*.toml"))]


def _mission_item(seq: int, entry: dict[str, Any], where: str) -> tuple[MissionItem, float | None]:
    m = mavlink
    cmd = entry.get("cmd")
    local = m.MAV_FRAME_LOCAL_NED

    def num(key: str, default: float | None = None) -> float:
        v = entry.get(key, default)
        if (
            v is None
            or isinstance(v, bool)
            or not isinstance(v, int | float)
            or not math.isfinite(v)
        ):
            raise ScenarioError(
                f"{where}: mission item {seq} ({cmd}): {key} must be a finite number"
            )
        return float(v)

    if cmd == "delay_until":
        t = num("t_s")
        h, rem = divmod(t, 3600.0)
        mi, s = divmod(rem, 60.0)
        return MissionItem(
            seq, local, m.MAV_CMD_NAV_DELAY, param1=-1, param2=h, param3=mi, param4=s
        ), None
    if cmd == "delay":
        return MissionItem(seq, local, m.MAV_CMD_NAV_DELAY, param1=num("s")), None
    if cmd == "takeoff":
        alt = num("alt_m")
        return MissionItem(seq, local, m.MAV_CMD_NAV_TAKEOFF, z=-alt), alt
    if cmd == "waypoint":
        return MissionItem(
            seq,
            local,
            m.MAV_CMD_NAV_WAYPOINT,
            param1=num("hold_s", 0.0),
            param2=num("radius_m", 0.0),
            x=num("n"),
            y=num("e"),
            z=-num("alt_m"),
        ), None
    if cmd == "land":
        return MissionItem(seq, local, m.MAV_CMD_NAV_LAND, x=num("n", 0.0), y=num("e", 0.0)), None
    if cmd == "gripper":
        release = entry.get("release", True)
        if not isinstance(release, bool):
            raise ScenarioError(f"{where}: mission item {seq}: release must be true or false")
        return MissionItem(
            seq, local, m.MAV_CMD_DO_GRIPPER, param1=1, param2=0.0 if release else 1.0
        ), None
    raise ScenarioError(
        f"{where}: mission item {seq}: unknown cmd {cmd!r} "
        "(delay_until, delay, takeoff, waypoint, land, gripper)"
    )


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (shipped) or by path to a TOML file of the same form."""
    path = Path(name_or_path)
    if not path.suffix:
        path = scenario_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        names = ", ".join(p.stem for p in sorted(scenario_dir().glob("*.toml")))
        raise ScenarioError(f"no scenario {name_or_path!r} (known: {names})")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
    where = str(path)
    items, takeoff = [], None
    for seq, entry in enumerate(doc.get("mission", [])):
        item, alt = _mission_item(seq, entry, where)
        items.append(item)
        takeoff = takeoff if alt is None else alt
    sim = dict(doc.get("sim", {}))
    payload = float(sim.pop("payload_kg", 0.0))
    for table, name in ((sim, "sim"), (doc.get("onboard", {}), "onboard")):
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ScenarioError(f"{where}: [{name}] {k} must be a number")
    for k in sim:
        if not k.startswith(SIM_PARAM_PREFIX):
            raise ScenarioError(
                f"{where}: [sim] {k}: emulator parameters start with {SIM_PARAM_PREFIX}"
            )
    for key, why in REMOVED_KEYS.items():
        if key in doc:
            raise ScenarioError(f"{where}: {key} is no longer read: {why}")
    holds = doc.get("hold_windows_s", [])
    if not isinstance(holds, list) or not all(
        isinstance(w, list) and len(w) == 2 and all(isinstance(x, int | float) for x in w)
        for w in holds
    ):
        raise ScenarioError(f"{where}: hold_windows_s must be a list of [start, end] pairs (s)")
    if not doc.get("expect"):
        raise ScenarioError(
            f"{where}: no [expect] table: a scenario declares what must happen (take-off, "
            "waypoints, events, mission_completed; see groundstation/validation.py)"
        )
    try:
        expect = Expectations.from_toml(doc["expect"])
    except ExpectError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    try:
        return Scenario(
            name=str(doc.get("name", path.stem)),
            description=str(doc.get("description", "")),
            figures=str(doc.get("figures", "")),
            duration_s=float(doc.get("duration_s", 60.0)),
            hold_windows_s=tuple((float(a), float(b)) for a, b in holds),
            expect=expect,
            tilt_limit_rad=float(doc.get("tilt_limit_rad", 0.2618)),
            payload_kg=payload,
            sim_params={k: float(v) for k, v in sim.items()},
            onboard_params={k: float(v) for k, v in doc.get("onboard", {}).items()},
            mission=tuple(items),
            fault_notice_eff=None
            if "fault_notice_eff" not in doc
            else float(doc["fault_notice_eff"]),
            takeoff_alt_m=takeoff,
            source=where,
        )
    except (TypeError, ValueError, IndexError) as exc:
        raise ScenarioError(f"{where}: {exc}") from exc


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


def cpu_plan(available: set[int] | None = None) -> tuple[set[int], set[int]] | None:
    """(cores for sim-vehicle and onboard, cores for the ground) of a lockstep run, or None.

    Lockstep is a serial chain (the emulator waits for the autopilot and back), so one core
    carries both; a hand-off between two processes on one core is a context switch, while one
    across cores must wake the other core (measured on this project's 2-core VMs: ~60 us per
    hand-off, 100 hand-offs per simulated second). The ground (client + recorder) runs
    alongside on the other cores. None with fewer than two cores or no affinity support.
    """
    if available is None:
        if not hasattr(os, "sched_getaffinity"):
            return None
        available = set(os.sched_getaffinity(0))
    if len(available) < 2:
        return None
    chain = max(available)
    return {chain}, set(available) - {chain}


def _set_thread_affinity(cpus: set[int]) -> dict[int, set[int]]:
    """Put every thread of this process on ``cpus``; returns what each had (to restore)."""
    before: dict[int, set[int]] = {}
    for tid in (int(t) for t in os.listdir("/proc/self/task")):
        try:
            before[tid] = set(os.sched_getaffinity(tid))
            os.sched_setaffinity(tid, cpus)
        except OSError:  # a thread that ended meanwhile, or a kernel that refuses
            continue
    return before


def _restore_thread_affinity(before: dict[int, set[int]]) -> None:
    for tid, cpus in before.items():
        try:
            os.sched_setaffinity(tid, cpus)
        except OSError:
            continue


class _Children:
    """The two child processes; ended in ``close()`` whatever happened."""

    def __init__(self, log_dir: Path) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.log_dir = log_dir

    def pin(self, cpus: set[int]) -> None:
        """Put every child on ``cpus`` (a child that already died is left to dead())."""
        for p in self.procs.values():
            try:
                os.sched_setaffinity(p.pid, cpus)
            except OSError:
                pass

    def start(self, name: str, argv: list[str]) -> None:
        log = self.log_dir / f"{name}.log"
        self.logs[name] = log
        with open(log, "wb") as f:
            self.procs[name] = subprocess.Popen(
                argv,
                stdout=f,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )

    def dead(self) -> str | None:
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None:
                tail = self.logs[name].read_text(errors="replace").strip().splitlines()[-3:]
                return f"{name} exited with code {code}" + (f": {' | '.join(tail)}" if tail else "")
        return None

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 3.0
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=2.0)


def _vehicle_time_s(client: GroundClient) -> float:
    msg = client.state.get(1, 1, "LOCAL_POSITION_NED")
    return -1.0 if msg is None else msg.time_boot_ms / 1000.0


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
    from groundstation.metrics import compute_metrics
    from groundstation.recorder import McapRecorder

    opts = opts or RunOptions()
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
        },
        "parameters": {**{k: v for k, v in onboard_params.items()}, **sc.sim_params},
        "mission": {"qgc_wpl": (work / "mission.waypoints").read_text()},
    }
    children = _Children(work)
    plan = cpu_plan() if opts.pin_cpus and not opts.realtime else None
    affinity_before: dict[int, set[int]] = {}
    if plan is not None:
        metadata["scenario"]["cpus"] = {"chain": sorted(plan[0]), "ground": sorted(plan[1])}
    from groundstation.live import recorder_extras  # scene channels; live view if asked

    extras = recorder_extras(metadata["mission"]["qgc_wpl"], opts.live_port, opts.progress)
    recorder = McapRecorder(mcap_path, metadata=metadata, derivers=extras.derivers,
                            taps=extras.taps)
    link = UdpLink(f"udpin:127.0.0.1:{gcs_port}", 255, 190, signing=signing)
    wall0 = time.monotonic()
    failure: str | None = None
    completed = False
    notice_sent = False
    t_flown: float | None = None
    wall_timeout = opts.wall_timeout_s or (
        sc.duration_s * 1.5 + 30.0 if opts.realtime else max(60.0, sc.duration_s * 3.0)
    )
    term_before = _raise_on_sigterm()
    try:
        link.open()
        recorder.start()
        client = GroundClient(link, timeout_s=0.5, retries=6)
        client.add_listener(recorder.record)
        fault_seen: list[float] = []

        def _watch(msg: Any, _rx_ns: int) -> None:
            if (
                msg.get_type() == "STATUSTEXT"
                and msg.get_srcComponent() == SIM_COMPID
                and "fault applied" in _text(msg)
            ):
                fault_seen.append(time.monotonic())

        client.add_listener(_watch)
        children.start("sim-vehicle", sim_argv)
        children.start("onboard", onb_argv)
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
                # time stops a few frames past the end, however far behind the ground reads
                client.param_set("SIM_HOLD_AT_S", sc.duration_s + 0.05, component=SIM_COMPID)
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
        while True:
            client.pump(0.05)
            t = _vehicle_time_s(client)
            if t >= sc.duration_s:
                completed = True
                t_flown = t
                break
            if t >= next_say:
                say(f"{sc.name}: t={t:.0f} s")
                next_say += 10.0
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
            if sc.fault_notice_eff is not None and not notice_sent and fault_seen:
                notice_sent = True
                client.param_set("FTC_EFF", sc.fault_notice_eff)
                say(f"{sc.name}: fault notice FTC_EFF={sc.fault_notice_eff} at t={t:.2f} s")
    finally:
        wall_s = time.monotonic() - wall0
        children.close()
        link.close()
        recorder.finish()
        extras.close()
        _restore_thread_affinity(affinity_before)
        if term_before is not None:
            signal.signal(signal.SIGTERM, term_before)
    from groundstation.metrics import load_flight

    arrays = load_flight(mcap_path)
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
            "mcap_path": str(mcap_path),
        }
    )
    if opts.report:
        from groundstation.report import write_report

        write_report(mcap_path, out_dir / base, metrics=result)
    if failure is not None:
        raise FlightFailed(
            f"{sc.name} with {opts.controller}: {failure} (log: {mcap_path}, "
            f"children logs: {work})",
            result,
        )
    if reasons:
        raise FlightInvalid(
            f"{sc.name} with {opts.controller}: invalid, because " + "; ".join(reasons)
            + f" (log: {mcap_path})",
            result,
        )
    return result


class Terminated(ScenarioError):
    """The runner got SIGTERM mid-flight (its children were ended first)."""


def _raise_on_sigterm() -> Any:
    """SIGTERM raises :class:`Terminated` while a flight runs, so the ``finally`` that ends the
    children runs (Python's default handler would leave them flying). Returns the previous
    handler, or None off the main thread (where no handler can be set)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def _handler(signum: int, frame: Any) -> None:
        raise Terminated("terminated (SIGTERM): children ended, the recording kept")

    return signal.signal(signal.SIGTERM, _handler)


def _signing_config(key_file: str | Path | None) -> SigningConfig | None:
    """The runner's signing from ``key_file`` (None: unsigned); the error names the file only."""
    if key_file is None:
        return None
    try:
        return SigningConfig.from_key_file(key_file)
    except SigningKeyError as exc:
        raise SigningSetupError(f"--signing-key: {exc}") from None


def _text(msg: Any) -> str:
    t = msg.text
    return t.decode(errors="replace") if isinstance(t, bytes) else str(t)


def write_metrics_json(path: str | Path, result: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps({k: result.get(k) for k in METRIC_KEYS}, indent=2) + "\n")
