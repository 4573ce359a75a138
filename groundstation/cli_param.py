"""``gcs param list|get|set|save|load`` and the parameter files (QGC ``.params``, Mission
Planner ``NAME,VALUE``)."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.cli_base import (
    NUMBERS,
    ComponentOpt,
    JsonOpt,
    echo_json,
    fail,
    guard,
    options,
    session,
)
from groundstation.client import ClientError, format_param_value
from qball_common.param_table import BY_COMPONENT, ParamSpec

param_app = typer.Typer(help="Parameters of the autopilot (--component 1) or emulator (25).",
                        no_args_is_help=True)


# --- parameters ----------------------------------------------------------------------------


def _param_name(value: str) -> str:
    if not value or len(value) > 16 or not value.isascii() or not value.isprintable():
        raise typer.BadParameter(f"{value!r}: expected 1..16 printable ASCII characters")
    return value


NameArg = Annotated[str, typer.Argument(metavar="NAME", callback=_param_name)]


UNKNOWN = "(not in this ground station's table: another version of the vehicle?)"
DescribeOpt = Annotated[bool, typer.Option(
    "--describe", help="Unit, description and bounds of each parameter (the table the vehicle "
                       "serves from, qball_common.param_table).")]


def describe(component: int, name: str) -> ParamSpec | None:
    """The table's entry for parameter ``name`` of ``component`` (1 autopilot, 25 emulator)."""
    return BY_COMPONENT.get(component, {}).get(name)


def _bounds(spec: ParamSpec) -> str:
    return f"[{format_param_value(spec.min)}, {format_param_value(spec.max)}]"


@param_app.command("list")
@guard("param list")
def param_list(ctx: typer.Context, component: ComponentOpt = 1, json_out: JsonOpt = False,
               describe_: DescribeOpt = False) -> None:
    """Every parameter (PARAM_REQUEST_LIST; lost values re-requested by index)."""
    with session(ctx) as client:
        entries = client.param_list_entries(component)
    if json_out:
        if not describe_:
            echo_json({e.name: e.value for e in entries})
            return
        out: dict[str, Any] = {}
        for e in entries:
            spec = describe(component, e.name)
            out[e.name] = {"value": e.value} | (
                {"unit": spec.unit, "description": spec.description, "min": spec.min,
                 "max": spec.max, "integer": spec.integer}
                if spec is not None else {"unit": None, "description": None})
        echo_json(out)
        return
    unknown = 0
    for e in entries:
        value = format_param_value(e.value, e.param_type)
        if not describe_:
            typer.echo(f"{e.name:<16} {value}")
            continue
        spec = describe(component, e.name)
        if spec is None:
            unknown += 1
            typer.echo(f"{e.name:<16} {value:<10} {'':<11} {UNKNOWN}")
        else:
            typer.echo(f"{e.name:<16} {value:<10} {spec.unit or '-':<11} {spec.description} "
                       f"{_bounds(spec)}")
    tail = f" ({unknown} not described)" if unknown else ""
    typer.echo(f"param list: {len(entries)} parameters of {options(ctx).target_sysid}/{component}"
               + tail)


@param_app.command("get")
@guard("param get")
def param_get(
    ctx: typer.Context, name: NameArg, component: ComponentOpt = 1, json_out: JsonOpt = False
) -> None:
    """One parameter (PARAM_REQUEST_READ)."""
    with session(ctx) as client:
        pid, value, ptype, index, count = client.param_read(name, component)
    if json_out:
        echo_json({"name": pid, "value": value, "type": ptype, "index": index, "count": count})
    else:
        typer.echo(f"{pid} = {format_param_value(value, ptype)}")


@param_app.command("set", context_settings=NUMBERS)
@guard("param set")
def param_set(
    ctx: typer.Context,
    name: NameArg,
    value: Annotated[float, typer.Argument(metavar="VALUE")],
    component: ComponentOpt = 1,
) -> None:
    """Set a parameter (PARAM_SET, verified by the echoed PARAM_VALUE)."""
    if not math.isfinite(value):
        raise typer.BadParameter(f"{value}: must be finite", param_hint="VALUE")
    with session(ctx) as client:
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
@guard("param save")
def param_save(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(dir_okay=False, help="QGC .params file to write.")],
    component: ComponentOpt = 1,
) -> None:
    """Save every parameter to FILE (QGC tab-separated format)."""
    with session(ctx) as client:
        entries = client.param_list_entries(component)
    _write_param_file(file, options(ctx).target_sysid, component, entries)
    typer.echo(f"param save: {len(entries)} parameters to {file}")


@param_app.command("load")
@guard("param load")
def param_load(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="Parameter file.")],
    component: ComponentOpt = 1,
) -> None:
    """Set the parameters of FILE that differ from the vehicle's (each verified)."""
    wanted = read_param_file(file)
    failed: list[str] = []
    changed = 0
    with session(ctx) as client:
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
        raise fail("param load", "; ".join(failed[:5]))
