"""``gcs``: the ground-station command line (typer).

Every vehicle command opens the link, waits for the autopilot's HEARTBEAT, runs one protocol
exchange through :class:`~groundstation.client.GroundClient` (with the MAVLink retries), prints
one line and exits 0 only on success. Failures print one line ``gcs CMD: error: ...`` on
stderr and exit 1; bad arguments exit 2 (typer's usage error). No tracebacks.

Timing: ``--timeout S`` is the budget for the heartbeat and for each exchange; it is split
over ``1 + --retries`` attempts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from groundstation.client import (
    ClientError,
    GroundClient,
    format_param_value,
    result_name,
)
from groundstation.missions import MissionFileError, load_qgc_wpl, save_qgc_wpl
from groundstation.status import format_status, snapshot
from qball_common.ids import AUTOPILOT_COMPID, GCS_COMPID, GCS_SYSID, MODES, SIM_COMPID
from qball_common.link import EndpointError, UdpLink, mavlink, parse_endpoint

__all__ = ["app", "main"]

F = TypeVar("F", bound=Callable[..., Any])
# Commands with numeric arguments take "-1" as a number, not as an unknown option.
NUMBERS = {"ignore_unknown_options": True}

app = typer.Typer(
    name="gcs",
    help="Ground station for the Qball-X4 MPC autopilot (MAVLink 2 over UDP).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
mission_app = typer.Typer(help="Missions: upload/download QGC WPL 110 files, start, clear.",
                          no_args_is_help=True)
param_app = typer.Typer(help="Parameters of the autopilot (--component 1) or emulator (25).",
                        no_args_is_help=True)
fault_app = typer.Typer(help="Fault injection in the emulator (SIM_* parameters, compid 25).",
                        no_args_is_help=True)
payload_app = typer.Typer(help="Payload gripper (MAV_CMD_DO_GRIPPER).", no_args_is_help=True)
log_app = typer.Typer(help="MCAP recordings: summary, recovery, tlog conversion.",
                      no_args_is_help=True)
app.add_typer(mission_app, name="mission")
app.add_typer(param_app, name="param")
app.add_typer(fault_app, name="fault")
app.add_typer(payload_app, name="payload")
app.add_typer(log_app, name="log")
# --- SCENARIO SUB-COMMANDS: the lead registers them on the next line ------------------------
from groundstation.scenario_cli import scenario_app  # noqa: E402

app.add_typer(scenario_app, name="scenario")
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class Options:
    """Global options (``gcs [OPTIONS] COMMAND``)."""

    link: str
    sysid: int
    compid: int
    target_sysid: int
    timeout_s: float
    retries: int
    signing_key: str | None = None  # MAVLink 2 signing key file (checked in the callback)

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid = {self.sysid}: must be in 1..255")
        if not 1 <= self.target_sysid <= 255:
            raise ValueError(f"target_sysid = {self.target_sysid}: must be in 1..255")
        if not (math.isfinite(self.timeout_s) and 0 < self.timeout_s <= 600):
            raise ValueError(f"timeout_s = {self.timeout_s}: must be in (0, 600] s")
        if not 0 <= self.retries <= 20:
            raise ValueError(f"retries = {self.retries}: must be in 0..20")


@app.callback()
def _global(
    ctx: typer.Context,
    link: Annotated[str, typer.Option(help="Endpoint: udpin:HOST:PORT or udpout:HOST:PORT.")] = (
        "udpin:127.0.0.1:14550"
    ),
    sysid: Annotated[int, typer.Option(help="Our MAVLink system id.")] = GCS_SYSID,
    target_sysid: Annotated[int, typer.Option(help="The vehicle's system id.")] = 1,
    timeout: Annotated[
        float, typer.Option(help="Seconds to wait for the vehicle and for each reply.")
    ] = 3.0,
    retries: Annotated[int, typer.Option(help="Re-sends per exchange.")] = 3,
    signing_key: Annotated[str | None, typer.Option(
        "--signing-key", metavar="FILE", help="MAVLink 2 signing key file (mode 0600).")] = None,
) -> None:
    """Ground station for the Qball-X4 MPC autopilot."""
    try:
        parse_endpoint(link)
    except EndpointError as exc:
        raise typer.BadParameter(str(exc), param_hint="--link") from None
    if signing_key is not None:
        from qball_common.signing import SigningKeyError, load_key

        try:
            load_key(signing_key)
        except SigningKeyError as exc:
            raise typer.BadParameter(str(exc), param_hint="--signing-key") from None
    try:
        ctx.obj = Options(link, sysid, GCS_COMPID, target_sysid, timeout, retries, signing_key)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


# --- plumbing ------------------------------------------------------------------------------


def _opts(ctx: typer.Context) -> Options:
    obj = ctx.find_root().obj
    if not isinstance(obj, Options):  # invoked without the callback (tests of sub-apps)
        obj = Options("udpin:127.0.0.1:14550", GCS_SYSID, GCS_COMPID, 1, 3.0, 3)
    return obj


def _fail(cmd: str, text: str, code: int = 1) -> typer.Exit:
    typer.echo(f"gcs {cmd}: error: {text}", err=True)
    return typer.Exit(code)


def _guard(cmd: str) -> Callable[[F], F]:
    """Turn the expected failures of a command into one line on stderr and exit 1."""

    def deco(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except (typer.Exit, typer.Abort, typer.BadParameter):
                raise
            except KeyboardInterrupt:
                raise _fail(cmd, "interrupted", 130) from None
            except BrokenPipeError:  # `gcs param list | head`: the reader left, not an error
                with contextlib.suppress(OSError):
                    sys.stdout = open(os.devnull, "w")  # no flush error at exit
                raise typer.Exit(0) from None
            except ClientError as exc:
                raise _fail(cmd, str(exc)) from None
            except (MissionFileError, ValueError, OSError) as exc:
                raise _fail(cmd, str(exc)) from None
            except Exception as exc:  # the other engineers' LogError, RecorderError, ...
                raise _fail(cmd, f"{type(exc).__name__}: {exc}") from None

        return wrapper  # type: ignore[return-value]

    return deco


@contextlib.contextmanager
def _session(ctx: typer.Context, wait: bool = True) -> Iterator[GroundClient]:
    """Open the link, make the client, wait for the autopilot's heartbeat; close at the end."""
    opts = _opts(ctx)
    signing = None
    if opts.signing_key is not None:
        from qball_common.signing import SigningConfig

        signing = SigningConfig.from_key_file(opts.signing_key)
    link = UdpLink(opts.link, opts.sysid, opts.compid, signing=signing)
    try:
        link.open()
    except OSError as exc:
        raise ClientError(f"cannot open {opts.link}: {exc.strerror or exc}") from None
    try:
        client = GroundClient(
            link,
            opts.target_sysid,
            AUTOPILOT_COMPID,
            timeout_s=opts.timeout_s / (opts.retries + 1),
            retries=opts.retries,
        )
        if wait:
            client.wait_heartbeat(opts.timeout_s)
        yield client
    finally:
        link.close()


def _echo_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=2, sort_keys=False, default=str, allow_nan=False))


def _component(value: int) -> int:
    if value not in (AUTOPILOT_COMPID, SIM_COMPID):
        raise typer.BadParameter(
            f"{value}: use {AUTOPILOT_COMPID} (autopilot) or {SIM_COMPID} (emulator)",
            param_hint="--component",
        )
    return value


ComponentOpt = Annotated[
    int,
    typer.Option(
        "--component", callback=_component, help="1 = autopilot, 25 = emulator (via the router)."
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]


# --- status --------------------------------------------------------------------------------


@app.command()
@_guard("status")
def status(
    ctx: typer.Context,
    watch: Annotated[bool, typer.Option("--watch", help="Refresh live until Ctrl-C.")] = False,
    json_out: JsonOpt = False,
    interval: Annotated[float, typer.Option(help="Refresh period with --watch, s.", min=0.1)] = 0.5,
    count: Annotated[int, typer.Option(help="With --watch: stop after N refreshes (0 = never).",
                                       min=0)] = 0,
) -> None:
    """Mode, armed, position, attitude, battery and link quality on one screen (--watch waits
    for the vehicle, saying so)."""
    with _session(ctx, wait=not watch) as client:
        if watch:
            _wait_for_vehicle(client, _opts(ctx), "status")
        end = time.monotonic() + min(1.0, _opts(ctx).timeout_s)
        while time.monotonic() < end and (
            client.position_ned() is None
            or client.state.get(client.target_sysid, client.target_compid, "ATTITUDE") is None
        ):
            client.pump(0.05)
        shown = 0
        try:
            while True:
                snap = snapshot(client.state, client.target_sysid, client.target_compid,
                                time.monotonic())
                if json_out:
                    text = json.dumps(snap, default=str, indent=None if watch else 2)
                    typer.echo(text)
                else:
                    if watch and sys.stdout.isatty():
                        typer.echo("\x1b[H\x1b[2J", nl=False)
                    typer.echo(format_status(snap))
                shown += 1
                if not watch or (count and shown >= count):
                    break
                client.spin(interval)
        except KeyboardInterrupt:
            return


def _wait_for_vehicle(client: GroundClient, opts: Options, cmd: str) -> None:
    """Wait for the heartbeat without giving up, one "waiting" line per --timeout on stderr."""
    while True:
        try:
            client.wait_heartbeat(opts.timeout_s)
            return
        except ClientError:
            typer.echo(f"{cmd}: waiting for vehicle {opts.target_sysid} on {opts.link} "
                       "(Ctrl-C to stop)", err=True)


# --- simple commands -----------------------------------------------------------------------


def _say(cmd: str, result: int, extra: str = "") -> None:
    typer.echo(f"{cmd}: {result_name(result)}{extra}")


@app.command()
@_guard("arm")
def arm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="Force (param2 = 21196).")] = False,
) -> None:
    """Arm the motors (COMPONENT_ARM_DISARM 1)."""
    with _session(ctx) as client:
        _say("arm", client.arm(True, force=force))


@app.command()
@_guard("disarm")
def disarm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="Force, even in flight (param2 = 21196).")] = False,
) -> None:
    """Disarm the motors (COMPONENT_ARM_DISARM 0)."""
    with _session(ctx) as client:
        _say("disarm", client.arm(False, force=force))


def _positive_alt(value: float) -> float:
    if not (math.isfinite(value) and 0 < value <= 100):
        raise typer.BadParameter(f"{value}: altitude must be in (0, 100] m")
    return value


@app.command(context_settings=NUMBERS)
@_guard("takeoff")
def takeoff(
    ctx: typer.Context,
    alt_m: Annotated[float, typer.Argument(metavar="ALT_M", help="Altitude, m above the floor.",
                                           callback=_positive_alt)],
) -> None:
    """Take off to ALT_M metres (NAV_TAKEOFF, param7 = altitude)."""
    with _session(ctx) as client:
        _say("takeoff", client.takeoff(alt_m), f" (to {alt_m:g} m)")


@app.command()
@_guard("land")
def land(ctx: typer.Context) -> None:
    """Land where the vehicle is (NAV_LAND)."""
    with _session(ctx) as client:
        _say("land", client.land())


def _mode_name(value: str) -> str:
    key = value.strip().upper()
    if key not in MODES:
        raise typer.BadParameter(f"{value!r}: unknown mode, use one of {', '.join(MODES)}")
    return key


@app.command()
@_guard("mode")
def mode(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(metavar="NAME", callback=_mode_name,
                                        help=f"One of {', '.join(MODES)}.")],
) -> None:
    """Switch flight mode (DO_SET_MODE with ArduCopter custom mode numbers)."""
    with _session(ctx) as client:
        _say(f"mode {name}", client.set_mode(name))


@app.command(context_settings=NUMBERS)
@_guard("goto")
def goto(
    ctx: typer.Context,
    north_m: Annotated[float, typer.Argument(metavar="N", help="North, m.")],
    east_m: Annotated[float, typer.Argument(metavar="E", help="East, m.")],
    alt_m: Annotated[float, typer.Argument(metavar="ALT", help="Altitude, m.",
                                           callback=_positive_alt)],
    tolerance_m: Annotated[float, typer.Option("--tolerance", help="Reached within, m.",
                                               min=0.001)] = 0.1,
    timeout_s: Annotated[float, typer.Option("--timeout", help="Give up after, s.",
                                             min=0.1)] = 30.0,
    rate_hz: Annotated[float, typer.Option("--rate", help="Set-point stream rate, Hz (>= 2).",
                                           min=2.0, max=50.0)] = 5.0,
    hold_s: Annotated[float, typer.Option("--hold", help="Keep streaming after reaching, s.",
                                          min=0.0)] = 0.0,
    yaw_deg: Annotated[float, typer.Option("--yaw", help="Yaw set-point, deg.")] = 0.0,
    set_mode: Annotated[bool, typer.Option(help="Switch to GUIDED once the stream runs.")] = True,
) -> None:
    """Fly to N E ALT in GUIDED, streaming SET_POSITION_TARGET_LOCAL_NED until reached.

    When the command ends the stream stops; the autopilot's set-point-loss failsafe then holds
    the position (LOITER) after 1 s.
    """
    for name, v in (("N", north_m), ("E", east_m)):
        if not math.isfinite(v):
            raise typer.BadParameter(f"{name} = {v}: must be finite")
    with _session(ctx) as client:
        yaw_rad = math.radians(yaw_deg)
        client.add_periodic(
            "setpoint", 1.0 / rate_hz,
            lambda: client.send_position_target(north_m, east_m, alt_m, yaw_rad),
        )
        client.spin(2.0 / rate_hz)  # GUIDED needs a running stream (>= 2 Hz)
        hb = client.heartbeat()
        if set_mode and (hb is None or hb.custom_mode != MODES["GUIDED"]):
            client.set_mode("GUIDED")
        t0 = time.monotonic()
        next_print = t0
        dist = math.inf
        while True:
            now = time.monotonic()
            pos = client.position_ned()
            if pos is not None:
                dist = math.dist(pos, (north_m, east_m, alt_m))
                if dist <= tolerance_m:
                    break
                if now >= next_print:
                    next_print = now + 1.0
                    typer.echo(f"goto: {dist:.2f} m to go (N {pos[0]:+.2f} E {pos[1]:+.2f} "
                               f"alt {pos[2]:.2f} m)")
            if now - t0 > timeout_s:
                where = "no LOCAL_POSITION_NED" if pos is None else f"still {dist:.2f} m away"
                raise ClientError(f"not reached within {timeout_s:g} s ({where})")
            client.pump(0.05)
        if hold_s > 0:
            client.spin(hold_s)
        typer.echo(f"goto: reached N {north_m:g} E {east_m:g} alt {alt_m:g} m within "
                   f"{tolerance_m:g} m in {time.monotonic() - t0:.1f} s")


# --- missions --------------------------------------------------------------------------------


@mission_app.command("upload")
@_guard("mission upload")
def mission_upload(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="QGC WPL 110 file.")],
) -> None:
    """Upload a QGC WPL 110 mission (MISSION_COUNT / REQUEST_INT / ITEM_INT / ACK)."""
    items = load_qgc_wpl(file)
    with _session(ctx) as client:
        n = client.mission_upload(items)
    typer.echo(f"mission upload: {n} items ACCEPTED")


@mission_app.command("download")
@_guard("mission download")
def mission_download(
    ctx: typer.Context,
    file: Annotated[Path | None, typer.Argument(dir_okay=False, help="Write QGC WPL 110.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Download the vehicle's mission to FILE (QGC WPL 110; without FILE: to stdout), and/or
    print it with --json."""
    with _session(ctx) as client:
        items = client.mission_download()
    if file is not None:
        save_qgc_wpl(file, items)
    if json_out:
        _echo_json([it.to_dict() for it in items])
    elif file is None:
        from groundstation.missions import dumps_qgc_wpl

        typer.echo(dumps_qgc_wpl(items), nl=False)
    else:
        typer.echo(f"mission download: {len(items)} items to {file}")


@mission_app.command("start")
@_guard("mission start")
def mission_start(ctx: typer.Context) -> None:
    """Start the uploaded mission (switch to AUTO)."""
    with _session(ctx) as client:
        _say("mission start (mode AUTO)", client.set_mode("AUTO"))


@mission_app.command("clear")
@_guard("mission clear")
def mission_clear(ctx: typer.Context) -> None:
    """Clear the vehicle's mission (MISSION_CLEAR_ALL)."""
    with _session(ctx) as client:
        client.mission_clear()
    typer.echo("mission clear: ACCEPTED")


# --- payload -------------------------------------------------------------------------------


@payload_app.command("release")
@_guard("payload release")
def payload_release(ctx: typer.Context) -> None:
    """Release the payload (DO_GRIPPER param2 = 0)."""
    with _session(ctx) as client:
        _say("payload release", client.gripper(release=True))


@payload_app.command("grab")
@_guard("payload grab")
def payload_grab(ctx: typer.Context) -> None:
    """Close the gripper (DO_GRIPPER param2 = 1)."""
    with _session(ctx) as client:
        _say("payload grab", client.gripper(release=False))


# --- faults --------------------------------------------------------------------------------


def _instances(value: str) -> str:
    v = value.strip().lower()
    if v != "all" and v not in ("1", "2", "3", "4"):
        raise typer.BadParameter(f"{value!r}: use 1, 2, 3, 4 or all", param_hint="--instance")
    return v


def _effectiveness(value: float) -> float:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise typer.BadParameter(f"{value}: must be in [0, 1]", param_hint="--effectiveness")
    return value


def _set(client: GroundClient, name: str, value: float, component: int = SIM_COMPID) -> None:
    echoed = client.param_set(name, value, component=component)
    typer.echo(f"{name} = {format_param_value(echoed)}")


@fault_app.command("motor")
@_guard("fault motor")
def fault_motor(
    ctx: typer.Context,
    instance: Annotated[str, typer.Option(callback=_instances, help="Motor 1..4 or all.")],
    effectiveness: Annotated[float, typer.Option(callback=_effectiveness,
                                                 help="Remaining thrust fraction 0..1.")],
    at_s: Annotated[float | None, typer.Option("--at-s", min=0.0,
                                               help="Schedule at this simulation time, s.")] = None,
    inject: Annotated[bool, typer.Option(
        help="With --effectiveness 0 and no --at-s: use INJECT_FAILURE MOTOR OFF instead.")
    ] = False,
) -> None:
    """Reduce motor effectiveness now (SIM_MOTn_EFF) or at --at-s (SIM_FLT_*)."""
    motors = [1, 2, 3, 4] if instance == "all" else [int(instance)]
    if inject and (effectiveness != 0.0 or at_s is not None):
        raise typer.BadParameter("--inject needs --effectiveness 0 and no --at-s")
    with _session(ctx) as client:
        if inject:
            result = client.command_ok(
                mavlink.MAV_CMD_INJECT_FAILURE,
                [mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF,
                 0 if instance == "all" else motors[0]],
                target_compid=SIM_COMPID,
            )
            _say(f"fault motor {instance} OFF (INJECT_FAILURE)", result)
            return
        if at_s is None:
            for n in motors:
                _set(client, f"SIM_MOT{n}_EFF", effectiveness)
            typer.echo(f"fault motor {instance}: effectiveness {effectiveness:g} now")
        else:
            mask = sum(1 << (n - 1) for n in motors)
            _set(client, "SIM_FLT_EFF", effectiveness)
            _set(client, "SIM_FLT_MASK", float(mask))
            _set(client, "SIM_FLT_T_S", at_s)  # last: arms the schedule with the plan above
            typer.echo(f"fault motor {instance}: effectiveness {effectiveness:g} at t = {at_s:g} s")


@fault_app.command("clear")
@_guard("fault clear")
def fault_clear(
    ctx: typer.Context,
    inject: Annotated[bool, typer.Option(help="Also send INJECT_FAILURE MOTOR OK (all).")] = False,
) -> None:
    """All motors back to full effectiveness; cancel a scheduled fault."""
    with _session(ctx) as client:
        for n in (1, 2, 3, 4):
            _set(client, f"SIM_MOT{n}_EFF", 1.0)
        _set(client, "SIM_FLT_T_S", -1.0)
        if inject:
            result = client.command_ok(
                mavlink.MAV_CMD_INJECT_FAILURE,
                [mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OK, 0],
                target_compid=SIM_COMPID,
            )
            _say("INJECT_FAILURE MOTOR OK", result)
        typer.echo("fault clear: done")


# --- parameters ----------------------------------------------------------------------------


def _param_name(value: str) -> str:
    if not value or len(value) > 16 or not value.isascii() or not value.isprintable():
        raise typer.BadParameter(f"{value!r}: expected 1..16 printable ASCII characters")
    return value


NameArg = Annotated[str, typer.Argument(metavar="NAME", callback=_param_name)]


@param_app.command("list")
@_guard("param list")
def param_list(ctx: typer.Context, component: ComponentOpt = 1, json_out: JsonOpt = False) -> None:
    """Every parameter (PARAM_REQUEST_LIST; lost values re-requested by index)."""
    with _session(ctx) as client:
        entries = client.param_list_entries(component)
    if json_out:
        _echo_json({e.name: e.value for e in entries})
        return
    for e in entries:
        typer.echo(f"{e.name:<16} {format_param_value(e.value, e.param_type)}")
    typer.echo(f"param list: {len(entries)} parameters of {_opts(ctx).target_sysid}/{component}")


@param_app.command("get")
@_guard("param get")
def param_get(
    ctx: typer.Context, name: NameArg, component: ComponentOpt = 1, json_out: JsonOpt = False
) -> None:
    """One parameter (PARAM_REQUEST_READ)."""
    with _session(ctx) as client:
        pid, value, ptype, index, count = client.param_read(name, component)
    if json_out:
        _echo_json({"name": pid, "value": value, "type": ptype, "index": index, "count": count})
    else:
        typer.echo(f"{pid} = {format_param_value(value, ptype)}")


@param_app.command("set", context_settings=NUMBERS)
@_guard("param set")
def param_set(
    ctx: typer.Context,
    name: NameArg,
    value: Annotated[float, typer.Argument(metavar="VALUE")],
    component: ComponentOpt = 1,
) -> None:
    """Set a parameter (PARAM_SET, verified by the echoed PARAM_VALUE)."""
    if not math.isfinite(value):
        raise typer.BadParameter(f"{value}: must be finite", param_hint="VALUE")
    with _session(ctx) as client:
        pid, old, ptype, _i, _n = client.param_read(name, component)
        echoed = client.param_set(name, value, component=component, param_type=ptype)
    was = format_param_value(old, ptype)
    typer.echo(f"{pid} = {format_param_value(echoed, ptype)} (was {was})")


def _write_param_file(path: Path, sysid: int, compid: int, entries: list[Any]) -> None:
    lines = [
        f"# Onboard parameters for vehicle {sysid} component {compid}",
        f"# saved by gcs {datetime.now().isoformat(timespec='seconds')}",
        "# Vehicle-Id\tComponent-Id\tName\tValue\tType",
    ]
    for e in entries:
        lines.append(f"{sysid}\t{compid}\t{e.name}\t{format_param_value(e.value)}\t{e.param_type}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_param_file(path: Path) -> dict[str, float]:
    """Parameters of a QGC ``.params`` file (SYS COMP NAME VALUE TYPE, tab-separated) or of a
    Mission Planner ``.param`` file (NAME,VALUE); ``#`` starts a comment. Errors name the line."""
    out: dict[str, float] = {}
    for lineno, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) == 5:
            name, text = fields[2], fields[3]
        elif len(fields) == 2:
            name, text = fields
        else:
            raise ValueError(f"{path}:line {lineno}: expected 'SYS COMP NAME VALUE TYPE' or "
                             f"'NAME,VALUE', got {len(fields)} fields")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{path}:line {lineno}: value {text!r} is not a number") from None
        if not math.isfinite(value) or len(name) > 16:
            raise ValueError(f"{path}:line {lineno}: bad parameter {name!r} = {text!r}")
        out[name] = value
    return out


@param_app.command("save")
@_guard("param save")
def param_save(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(dir_okay=False, help="QGC .params file to write.")],
    component: ComponentOpt = 1,
) -> None:
    """Save every parameter to FILE (QGC tab-separated format)."""
    with _session(ctx) as client:
        entries = client.param_list_entries(component)
    _write_param_file(file, _opts(ctx).target_sysid, component, entries)
    typer.echo(f"param save: {len(entries)} parameters to {file}")


@param_app.command("load")
@_guard("param load")
def param_load(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="Parameter file.")],
    component: ComponentOpt = 1,
) -> None:
    """Set the parameters of FILE that differ from the vehicle's (each verified)."""
    wanted = read_param_file(file)
    failed: list[str] = []
    changed = 0
    with _session(ctx) as client:
        current = {e.name: e for e in client.param_list_entries(component)}
        for name, value in wanted.items():
            entry = current.get(name)
            if entry is None:
                failed.append(f"{name} (unknown)")
                continue
            if format_param_value(entry.value) == format_param_value(value):
                continue
            try:
                client.param_set(name, value, component=component, param_type=entry.param_type)
                changed += 1
            except ClientError as exc:
                failed.append(f"{name} ({exc})")
    typer.echo(f"param load: {changed} set, {len(wanted) - changed - len(failed)} unchanged, "
               f"{len(failed)} failed")
    if failed:
        raise _fail("param load", "; ".join(failed[:5]))


# --- recording, replay, report, logs ---------------------------------------------------------


class _Stop:
    """SIGTERM/SIGINT set a flag so the loop ends and ``finish()`` runs in ``finally``."""

    def __init__(self) -> None:
        self.stop = False
        self._prev: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._prev[s] = signal.signal(s, self._handler)
            except ValueError:  # not the main thread (tests)
                pass
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        self.stop = True

    def __exit__(self, *exc: object) -> None:
        for s, prev in self._prev.items():
            signal.signal(s, prev)


LINK_LOST_S = 2.5  # record: no autopilot HEARTBEAT (1 Hz) for this long -> "link lost"


def _default_log_path(prefix: str) -> Path:
    return Path("logs") / f"{prefix}-{datetime.now().strftime('%Y%m%d-%H%M%S')}.mcap"


@app.command()
@_guard("record")
def record(
    ctx: typer.Context,
    out: Annotated[Path | None, typer.Option(dir_okay=False,
                                             help="MCAP file (default logs/gcs-TIME.mcap).")
                   ] = None,
    duration: Annotated[float, typer.Option(min=0.0, help="Seconds; 0 = until Ctrl-C.")] = 0.0,
    params: Annotated[bool, typer.Option(help="Store the parameters as metadata.")] = True,
    live: Annotated[bool, typer.Option("--live/--no-live", help="Also serve the channels to "
                                       "Foxglove over WebSocket while recording.")] = False,
    live_port: Annotated[int, typer.Option("--live-port", min=0, max=65535,
                                           help="Port of --live (0 = any free one).")] = 8765,
) -> None:
    """Record every MAVLink message seen on the link to MCAP (plus the Foxglove scene)."""
    from groundstation.live import recorder_extras
    from groundstation.recorder import McapRecorder

    path = out if out is not None else _default_log_path("gcs")
    path.parent.mkdir(parents=True, exist_ok=True)
    opts = _opts(ctx)
    meta = {"vehicle": {"sysid": opts.target_sysid, "link": opts.link, "recorder": "gcs record"}}
    extras = recorder_extras(None, live_port if live else None, typer.echo)
    with _session(ctx, wait=False) as client, _Stop() as stopper, contextlib.closing(extras):
        rec = McapRecorder(path, metadata=meta, derivers=extras.derivers, taps=extras.taps)
        rec.start()
        try:
            client.add_listener(lambda msg, t_ns: rec.record(msg, log_time_ns=t_ns))
            try:
                client.wait_heartbeat(opts.timeout_s)
            except ClientError:
                rec.finish()
                if rec.recorded == 0:  # nothing came: leave no empty file behind
                    path.unlink(missing_ok=True)
                    raise ClientError(f"no vehicle on {opts.link}: nothing recorded, no file "
                                      f"written") from None
                raise
            typer.echo(f"record: recording to {path} (Ctrl-C to stop)")
            if params and hasattr(rec, "set_metadata"):
                for comp in (AUTOPILOT_COMPID, SIM_COMPID):
                    try:
                        values = client.param_list(comp)
                    except ClientError as exc:
                        typer.echo(f"record: no parameters of component {comp}: {exc}", err=True)
                        continue
                    rec.set_metadata(f"parameters_{comp}", values)
            end = time.monotonic() + duration if duration > 0 else math.inf
            lost = False
            while not stopper.stop and time.monotonic() < end:
                client.pump(0.1)
                age = client.state.age_s(opts.target_sysid, AUTOPILOT_COMPID, "HEARTBEAT",
                                         time.monotonic())
                if not lost and age is not None and age > LINK_LOST_S:
                    lost = True
                    typer.echo(f"record: vehicle link lost (no HEARTBEAT for {age:.1f} s)",
                               err=True)
                elif lost and age is not None and age <= LINK_LOST_S:
                    lost = False
                    typer.echo("record: vehicle link back", err=True)
        finally:
            rec.finish()
    stats = getattr(rec, "stats", {}) or {}
    typer.echo(f"record: {stats.get('recorded', client.state.messages)} messages to {path}")


def _rate(value: float) -> float:
    if not (math.isfinite(value) and value >= 0):
        raise typer.BadParameter(f"{value}: must be >= 0 (0 = as fast as possible)")
    return value


def _endpoint(value: str) -> str:
    try:
        parse_endpoint(value)
    except EndpointError as exc:
        raise typer.BadParameter(str(exc)) from None
    return value


@app.command()
@_guard("replay")
def replay(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    rate: Annotated[float, typer.Option(callback=_rate, help="Speed factor; 0 = flat out.")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="Start again at the end.")] = False,
    topics: Annotated[list[str] | None, typer.Option(
        "--topics", help="Topic glob, repeatable or comma-separated (/mavlink/1/1/*).")] = None,
    start_offset: Annotated[float, typer.Option("--start-offset", min=0.0,
                                                help="Skip the first S seconds.")] = 0.0,
    out: Annotated[str, typer.Option(callback=_endpoint, help="Where to send.")] = (
        "udpout:127.0.0.1:14550"
    ),
) -> None:
    """Re-send a recording's MAVLink onto a link at the recorded pace (signed with the global
    --signing-key, if given)."""
    import threading

    from groundstation import replay as replay_mod

    key_file = _opts(ctx).signing_key
    if key_file is not None:
        from qball_common.signing import SigningConfig

        kwargs_sign: dict[str, Any] = {"signing": SigningConfig.from_key_file(key_file)}
    else:
        kwargs_sign = {}

    patterns = [p for t in topics or [] for p in t.split(",") if p] or None
    last = [0.0]

    def progress(sent: int, log_time_ns: int, *rest: Any) -> None:
        now = time.monotonic()
        if now - last[0] >= 1.0:
            last[0] = now
            typer.echo(f"replay: {sent} messages sent")

    stop_event = threading.Event()
    with _Stop() as stopper:
        kwargs: dict[str, Any] = dict(kwargs_sign)
        watcher_done = threading.Event()

        def watch() -> None:
            while not watcher_done.is_set():
                if stopper.stop:
                    stop_event.set()
                    return
                time.sleep(0.05)

        thread = threading.Thread(target=watch, daemon=True)
        thread.start()
        kwargs["stop"] = stop_event
        try:
            result = replay_mod.replay(
                file, out, rate=rate, loop=loop, topics=patterns, start_offset_s=start_offset,
                progress=progress, **kwargs,
            )
        finally:
            watcher_done.set()
    summary = result if isinstance(result, dict) else {}
    left_out = replay_mod.describe_skipped(summary) if "skipped_derived" in summary else (
        f"{summary['skipped']} skipped" if summary.get("skipped") else "")
    typer.echo(f"replay: {summary.get('sent', '?')} messages sent to {out}"
               + (f", {left_out}" if left_out else ""))


def _flatten(prefix: str, obj: Any, out: list[tuple[str, Any]]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out.append((prefix, obj))


@app.command()
@_guard("report")
def report(
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    out: Annotated[Path | None, typer.Option(file_okay=False,
                                             help="Directory (default FILE-report/).")] = None,
    json_path: Annotated[str | None, typer.Option("--json",
                                                  help="Write metrics JSON ('-' = stdout).")
                         ] = None,
    html: Annotated[bool, typer.Option("--html/--no-html",
                                       help="Also write report.html (offline, interactive).")
                    ] = True,
) -> None:
    """Plots, the metrics table and an HTML page of a recording (exit 1 if it holds no flight)."""
    from groundstation.metrics import compute_metrics
    from groundstation.report import write_report

    out_dir = out if out is not None else file.with_name(file.stem + "-report")
    metrics = compute_metrics(file)
    paths = write_report(file, out_dir, metrics=metrics, html=html, allow_empty=False)
    if json_path == "-":
        _echo_json(metrics)
    else:
        rows: list[tuple[str, Any]] = []
        _flatten("", metrics, rows)
        for key, value in rows:
            text = f"{value:.4g}" if isinstance(value, float) else str(value)
            typer.echo(f"{key:<40} {text}")
        if json_path is not None:
            Path(json_path).write_text(json.dumps(metrics, indent=2, default=str), encoding="utf-8")
    typer.echo(f"report: {len(paths)} files in {out_dir}"
               + (f" (open {paths[-1]})" if paths[-1].suffix == ".html" else ""),
               err=json_path == "-")


@log_app.command("info")
@_guard("log info")
def log_info(
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    json_out: JsonOpt = False,
) -> None:
    """Summary of a recording (works on unfinished files)."""
    from groundstation import logio

    info = logio.log_info(file)
    if json_out:
        _echo_json(info)
        return
    topics = info.get("topics", {}) or {}
    for key in ("path", "finished", "reason", "bytes", "duration_s", "message_count"):
        if key in info:
            typer.echo(f"{key:<14} {info[key]}")
    if info.get("metadata"):
        typer.echo(f"{'metadata':<14} {', '.join(map(str, info['metadata']))}")
    typer.echo(f"{'topics':<14} {len(topics)}")
    for topic, n in sorted(topics.items()):
        typer.echo(f"  {topic:<48} {n}")


@log_app.command("recover")
@_guard("log recover")
def log_recover(
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    out: Annotated[Path | None, typer.Option(dir_okay=False,
                                             help="Output (default FILE.recovered.mcap).")] = None,
) -> None:
    """Rebuild a finished MCAP from an unfinished or truncated one."""
    from groundstation import logio

    out_path = out if out is not None else file.with_name(file.stem + ".recovered.mcap")
    rep = logio.recover(file, out_path)
    kept = rep.get("messages", rep.get("message_count", "?")) if isinstance(rep, dict) else "?"
    typer.echo(f"log recover: {kept} messages kept in {out_path}")


@log_app.command("convert")
@_guard("log convert")
def log_convert(
    src: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help=".mcap or .tlog")],
    dst: Annotated[Path, typer.Argument(dir_okay=False, help=".tlog or .mcap")],
) -> None:
    """Convert between MCAP and tlog, by extension (MAVLink frames with receive times)."""
    from groundstation.tlog import convert

    rep = convert(src, dst)
    extra = ", ".join(f"{v} {k}" for k, v in rep.items() if k not in ("frames", "recorded") and v)
    typer.echo(f"log convert: {rep['frames']} MAVLink frames to {dst}"
               + (f" ({extra} left out)" if extra else ""))


key_app = typer.Typer(help="MAVLink 2 signing keys.", no_args_is_help=True)
app.add_typer(key_app, name="key")


@key_app.command("generate")
@_guard("key generate")
def key_generate(
    file: Annotated[Path, typer.Argument(dir_okay=False, help="Key file to write (mode 0600).")],
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing file.")] = False,
) -> None:
    """Write a new 32-byte signing key as 64 hex characters (mode 0600)."""
    from qball_common.signing import generate_key_file

    generate_key_file(file, overwrite=force)
    typer.echo(f"key generate: wrote {file} (mode 0600); use it as --signing-key on both sides")


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point (``gcs``)."""
    app(args=argv, prog_name="gcs")


if __name__ == "__main__":
    main()
