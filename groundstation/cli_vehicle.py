"""``gcs status``, ``arm``, ``disarm``, ``takeoff``, ``land``, ``mode``, ``goto`` and ``payload``:
the commands that fly the vehicle (registered on the app by :mod:`groundstation.cli`)."""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Annotated

import typer

from groundstation.cli_base import JsonOpt, Options, guard, options, say, session
from groundstation.client import ClientError, GroundClient
from groundstation.status import format_status, snapshot
from qball_common.ids import MODES

payload_app = typer.Typer(help="Payload gripper (MAV_CMD_DO_GRIPPER).", no_args_is_help=True)


# --- status --------------------------------------------------------------------------------


@guard("status")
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
    with session(ctx, wait=not watch) as client:
        if watch:
            _wait_for_vehicle(client, options(ctx), "status")
        end = time.monotonic() + min(1.0, options(ctx).timeout_s)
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


@guard("arm")
def arm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="Force (param2 = 21196).")] = False,
) -> None:
    """Arm the motors (COMPONENT_ARM_DISARM 1)."""
    with session(ctx) as client:
        say("arm", client.arm(True, force=force))


@guard("disarm")
def disarm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="Force, even in flight (param2 = 21196).")] = False,
) -> None:
    """Disarm the motors (COMPONENT_ARM_DISARM 0)."""
    with session(ctx) as client:
        say("disarm", client.arm(False, force=force))


def _positive_alt(value: float) -> float:
    if not (math.isfinite(value) and 0 < value <= 100):
        raise typer.BadParameter(f"{value}: altitude must be in (0, 100] m")
    return value


@guard("takeoff")
def takeoff(
    ctx: typer.Context,
    alt_m: Annotated[float, typer.Argument(metavar="ALT_M", help="Altitude, m above the floor.",
                                           callback=_positive_alt)],
) -> None:
    """Take off to ALT_M metres (NAV_TAKEOFF, param7 = altitude)."""
    with session(ctx) as client:
        say("takeoff", client.takeoff(alt_m), f" (to {alt_m:g} m)")


@guard("land")
def land(ctx: typer.Context) -> None:
    """Land where the vehicle is (NAV_LAND)."""
    with session(ctx) as client:
        say("land", client.land())


def _mode_name(value: str) -> str:
    key = value.strip().upper()
    if key not in MODES:
        raise typer.BadParameter(f"{value!r}: unknown mode, use one of {', '.join(MODES)}")
    return key


@guard("mode")
def mode(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(metavar="NAME", callback=_mode_name,
                                        help=f"One of {', '.join(MODES)}.")],
) -> None:
    """Switch flight mode (DO_SET_MODE with ArduCopter custom mode numbers)."""
    with session(ctx) as client:
        say(f"mode {name}", client.set_mode(name))


@guard("goto")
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
    max_speed: Annotated[float, typer.Option("--max-speed",
                                             help="Reached only below this speed, m/s.",
                                             min=0.0)] = 0.1,
) -> None:
    """Fly to N E ALT in GUIDED, streaming SET_POSITION_TARGET_LOCAL_NED until reached.

    When the command ends the stream stops; the autopilot's set-point-loss failsafe then holds
    the position (LOITER) after 1 s.
    """
    for name, v in (("N", north_m), ("E", east_m)):
        if not math.isfinite(v):
            raise typer.BadParameter(f"{name} = {v}: must be finite")
    with session(ctx) as client:
        yaw_rad = math.radians(yaw_deg)
        mark = len(client.texts)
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
            refused = [t for t in client.texts_since(mark) if t.startswith("setpoint refused")]
            if refused:  # the vehicle's reason, at once, rather than a timeout later
                raise ClientError(refused[0])
            pos = client.position_ned()
            if pos is not None:
                dist = math.dist(pos, (north_m, east_m, alt_m))
                lp = client.state.get(client.target_sysid, client.target_compid,
                                      "LOCAL_POSITION_NED")
                speed = math.hypot(lp.vx, lp.vy, lp.vz) if lp is not None else math.inf
                if dist <= tolerance_m and speed <= max_speed:  # there, and not passing by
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


# --- payload -------------------------------------------------------------------------------


@payload_app.command("release")
@guard("payload release")
def payload_release(ctx: typer.Context) -> None:
    """Release the payload (DO_GRIPPER param2 = 0)."""
    with session(ctx) as client:
        say("payload release", client.gripper(release=True))


@payload_app.command("grab")
@guard("payload grab")
def payload_grab(ctx: typer.Context) -> None:
    """Close the gripper (DO_GRIPPER param2 = 1)."""
    with session(ctx) as client:
        say("payload grab", client.gripper(release=False))
