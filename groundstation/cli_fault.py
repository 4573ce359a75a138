"""``gcs fault motor|clear``: the emulator's fault parameters (compid 25, via the router)."""

from __future__ import annotations

import math
from typing import Annotated

import typer

from groundstation.cli_base import guard, say, session
from groundstation.client import ClientError, GroundClient, format_param_value
from qball_common.ids import SIM_COMPID
from qball_common.link import mavlink

fault_app = typer.Typer(help="Fault injection in the emulator (SIM_* parameters, compid 25).",
                        no_args_is_help=True)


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
@guard("fault motor")
def fault_motor(
    ctx: typer.Context,
    instance: Annotated[str, typer.Option(callback=_instances, help="Motor 1..4 or all.")],
    effectiveness: Annotated[float, typer.Option(callback=_effectiveness,
                                                 help="Remaining thrust fraction 0..1.")],
    at_s: Annotated[float | None, typer.Option(
        "--at-s", min=0.0, help="Schedule at this vehicle time, s (`gcs status` shows it).")
    ] = None,
    in_s: Annotated[float | None, typer.Option(
        "--in-s", min=0.0, help="Schedule this many seconds of vehicle time from now.")] = None,
    inject: Annotated[bool, typer.Option(
        help="With --effectiveness 0 and no --at-s: use INJECT_FAILURE MOTOR OFF instead.")
    ] = False,
) -> None:
    """Reduce motor effectiveness now (SIM_MOTn_EFF) or at --at-s (SIM_FLT_*)."""
    motors = [1, 2, 3, 4] if instance == "all" else [int(instance)]
    if at_s is not None and in_s is not None:
        raise typer.BadParameter("one of --at-s (a vehicle time) or --in-s (from now)")
    if inject and (effectiveness != 0.0 or at_s is not None or in_s is not None):
        raise typer.BadParameter("--inject needs --effectiveness 0 and no --at-s / --in-s")
    with session(ctx) as client:
        if at_s is not None or in_s is not None:
            at_s = _fault_time(client, at_s, in_s)
        if inject:
            result = client.command_ok(
                mavlink.MAV_CMD_INJECT_FAILURE,
                [mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF,
                 0 if instance == "all" else motors[0]],
                target_compid=SIM_COMPID,
            )
            say(f"fault motor {instance} OFF (INJECT_FAILURE)", result)
            return
        if at_s is None:
            for n in motors:
                _set(client, f"SIM_MOT{n}_EFF", effectiveness)
            typer.echo(f"fault motor {instance}: effectiveness {effectiveness:g} now")
        else:
            _schedule(client, at_s, effectiveness, sum(1 << (n - 1) for n in motors))
            typer.echo(f"fault motor {instance}: effectiveness {effectiveness:g} at t = {at_s:g} s")


def _fault_time(client: GroundClient, at_s: float | None, in_s: float | None) -> float:
    """The vehicle time a scheduled fault fires: ``at_s``, or ``in_s`` from the vehicle's
    time now (its telemetry's stamp)."""
    if in_s is None:
        assert at_s is not None
        return at_s
    now = client.vehicle_time_s()
    if now is None:
        raise ClientError("--in-s: no LOCAL_POSITION_NED from the vehicle to count from "
                          "(is the autopilot streaming?); --at-s takes a vehicle time")
    return round(now + in_s, 3)


def _schedule(client: GroundClient, at_s: float, effectiveness: float, mask: int) -> None:
    """SIM_FLT_EFF and SIM_FLT_MASK (the plan), then SIM_FLT_T_S, which arms it; a time the
    emulator refuses (already past) puts the plan back as it was, and its reason goes on."""
    before = {n: client.param_get(n, component=SIM_COMPID) for n in ("SIM_FLT_EFF",
                                                                     "SIM_FLT_MASK")}
    try:
        _set(client, "SIM_FLT_EFF", effectiveness)
        _set(client, "SIM_FLT_MASK", float(mask))
        _set(client, "SIM_FLT_T_S", at_s)
    except ClientError:
        put_back = []
        for name, value in before.items():
            try:
                client.param_set(name, value, component=SIM_COMPID)
                put_back.append(name)
            except ClientError as exc:  # the first refusal is the error the user sees
                typer.echo(f"{name} not put back: {exc}", err=True)
        if put_back:
            typer.echo(f"{' and '.join(put_back)} put back: nothing scheduled", err=True)
        raise


@fault_app.command("clear")
@guard("fault clear")
def fault_clear(
    ctx: typer.Context,
    inject: Annotated[bool, typer.Option(help="Also send INJECT_FAILURE MOTOR OK (all).")] = False,
) -> None:
    """All motors back to full effectiveness; cancel a scheduled fault."""
    with session(ctx) as client:
        for n in (1, 2, 3, 4):
            _set(client, f"SIM_MOT{n}_EFF", 1.0)
        _set(client, "SIM_FLT_T_S", -1.0)
        if inject:
            result = client.command_ok(
                mavlink.MAV_CMD_INJECT_FAILURE,
                [mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OK, 0],
                target_compid=SIM_COMPID,
            )
            say("INJECT_FAILURE MOTOR OK", result)
        typer.echo("fault clear: done")
