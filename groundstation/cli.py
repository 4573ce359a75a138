"""``gcs``: the ground-station command line (typer); this module assembles the app.

Every vehicle command opens the link, waits for the autopilot's HEARTBEAT, runs one protocol
exchange through :class:`~groundstation.client.GroundClient` (with the MAVLink retries), prints
one line and exits 0 only on success. Failures print one line ``gcs CMD: error: ...`` on
stderr and exit 1; bad arguments exit 2 (typer's usage error). No tracebacks.

Timing: ``--timeout S`` is the budget for the heartbeat and for each exchange; it is split
over ``1 + --retries`` attempts.

The commands live one group per module: :mod:`~groundstation.cli_vehicle` (status, arm, ...,
goto, payload), :mod:`~groundstation.cli_mission`, :mod:`~groundstation.cli_param`,
:mod:`~groundstation.cli_fault`, :mod:`~groundstation.cli_logs` (record, replay, report, log),
:mod:`~groundstation.cli_key`, :mod:`~groundstation.scenario_cli`; what they share is
:mod:`~groundstation.cli_base`.
"""

from __future__ import annotations

from typing import Annotated

import typer

from groundstation import cli_logs, cli_vehicle
from groundstation.cli_base import NUMBERS, Options
from groundstation.cli_fault import fault_app
from groundstation.cli_key import key_app
from groundstation.cli_logs import log_app
from groundstation.cli_mission import mission_app
from groundstation.cli_param import param_app
from groundstation.cli_vehicle import payload_app
from qball_common.ids import GCS_COMPID, GCS_SYSID
from qball_common.link import EndpointError, parse_endpoint

__all__ = ["app", "main"]

app = typer.Typer(
    name="gcs",
    help="Ground station for the Qball-X4 MPC autopilot (MAVLink 2 over UDP).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(mission_app, name="mission")
app.add_typer(param_app, name="param")
app.add_typer(fault_app, name="fault")
app.add_typer(payload_app, name="payload")
app.add_typer(log_app, name="log")
# --- SCENARIO SUB-COMMANDS: the lead registers them on the next line ------------------------
from groundstation.scenario_cli import scenario_app  # noqa: E402

app.add_typer(scenario_app, name="scenario")
from groundstation.campaign.cli import campaign_app  # noqa: E402

app.add_typer(campaign_app, name="campaign")
# ------------------------------------------------------------------------------------------

# The top-level commands, in the order --help lists them.
app.command()(cli_vehicle.status)
app.command()(cli_vehicle.arm)
app.command()(cli_vehicle.disarm)
app.command(context_settings=NUMBERS)(cli_vehicle.takeoff)
app.command()(cli_vehicle.land)
app.command()(cli_vehicle.mode)
app.command(context_settings=NUMBERS)(cli_vehicle.goto)
app.command()(cli_logs.record)
app.command()(cli_logs.replay)
app.command()(cli_logs.report)
app.add_typer(key_app, name="key")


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


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point (``gcs``)."""
    app(args=argv, prog_name="gcs")


if __name__ == "__main__":
    main()
