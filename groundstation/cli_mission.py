"""``gcs mission upload|download|start|clear`` (QGC WPL 110 files; QGC ``.plan`` to upload)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli_base import JsonOpt, echo_json, guard, say, session
from groundstation.missions import load_mission, save_qgc_wpl
from qball_common.link import mavlink

mission_app = typer.Typer(help="Missions: upload QGC WPL 110 or .plan files, download WPL, "
                                "start, clear.",
                          no_args_is_help=True)


# --- missions --------------------------------------------------------------------------------


@mission_app.command("upload")
@guard("mission upload")
def mission_upload(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False,
                                         help="QGC WPL 110 file, or a QGC .plan (JSON).")],
) -> None:
    """Upload a QGC WPL 110 or .plan mission (MISSION_COUNT / REQUEST_INT / ITEM_INT / ACK);
    a home line at index 0 is dropped, global-frame items go as they are (the vehicle converts
    them through its ORIGIN_* parameters)."""
    items = load_mission(file)
    with session(ctx) as client:
        n = client.mission_upload(items)
    typer.echo(f"mission upload: {n} item{'' if n == 1 else 's'} ACCEPTED")


@mission_app.command("download")
@guard("mission download")
def mission_download(
    ctx: typer.Context,
    file: Annotated[Path | None, typer.Argument(dir_okay=False, help="Write QGC WPL 110.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Download the vehicle's mission to FILE (QGC WPL 110; without FILE: to stdout), and/or
    print it with --json."""
    with session(ctx) as client:
        items = client.mission_download()
    if file is not None:
        save_qgc_wpl(file, items)
    if json_out:
        echo_json([it.to_dict() for it in items])
    elif file is None:
        from groundstation.missions import dumps_qgc_wpl

        typer.echo(dumps_qgc_wpl(items), nl=False)
    else:
        typer.echo(f"mission download: {len(items)} items to {file}")


@mission_app.command("start")
@guard("mission start")
def mission_start(ctx: typer.Context) -> None:
    """Start the uploaded mission from its first item (MISSION_START: AUTO, or again in AUTO)."""
    with session(ctx) as client:
        say("mission start", client.command_ok(mavlink.MAV_CMD_MISSION_START, [0, 0]))


@mission_app.command("clear")
@guard("mission clear")
def mission_clear(ctx: typer.Context) -> None:
    """Clear the vehicle's mission (MISSION_CLEAR_ALL)."""
    with session(ctx) as client:
        client.mission_clear()
    typer.echo("mission clear: ACCEPTED")
