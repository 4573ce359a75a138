"""``gcs scenario list`` / ``gcs scenario run NAME`` (typer sub-app)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from groundstation.paths import nearest_existing
from groundstation.scenario import (
    CONTROLLERS,
    METRIC_KEYS,
    SOLVERS,
    FlightFailed,
    RunOptions,
    ScenarioError,
    SigningSetupError,
    list_scenarios,
    run_scenario,
    write_metrics_json,
)

scenario_app = typer.Typer(
    help="The thesis's flights, one command each (emulator + autopilot "
    "on loopback, recorded to MCAP).",
    no_args_is_help=True,
)

SUMMARY_KEYS = tuple(
    k for k in METRIC_KEYS if k not in ("scenario", "controller", "solver", "seed")
)


@scenario_app.command("list")
def scenario_list(
    json_out: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the scenarios with the thesis figures they reproduce."""
    try:
        scs = list_scenarios()
    except ScenarioError as exc:
        typer.echo(f"gcs scenario list: error: {exc}", err=True)
        raise typer.Exit(1) from None
    if json_out:
        typer.echo(
            json.dumps(
                [
                    {
                        "name": s.name,
                        "description": s.description,
                        "figures": s.figures,
                        "duration_s": s.duration_s,
                    }
                    for s in scs
                ],
                indent=2,
            )
        )
        return
    width = max(len(s.name) for s in scs)
    for s in scs:
        typer.echo(f"{s.name:<{width}}  {s.duration_s:5.0f} s  {s.description}")


def _fmt(v: object) -> str:
    if isinstance(v, list):
        return "; ".join(str(x) for x in v) or "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return "-" if v is None else str(v)


@scenario_app.command("run")
def scenario_run(
    ctx: typer.Context,
    name: Annotated[
        str, typer.Argument(help="Scenario name (see `gcs scenario list`) or a TOML path.")
    ],
    controller: Annotated[str, typer.Option(help="Outer loop: " + ", ".join(CONTROLLERS))] = "mpc",
    solver: Annotated[str, typer.Option(help="QP solver: " + ", ".join(SOLVERS))] = "auto",
    seed: Annotated[int, typer.Option(min=0, help="Emulator noise seed.")] = 1,
    realtime: Annotated[
        bool, typer.Option("--realtime", help="Fly in real time instead of lockstep.")
    ] = False,
    out: Annotated[
        Path, typer.Option("--out", help="Directory for the MCAP and the report.")
    ] = Path("logs"),
    metrics_json: Annotated[
        Path | None, typer.Option("--metrics-json", help="Write the metrics here.")
    ] = None,
    no_report: Annotated[bool, typer.Option("--no-report", help="Skip the PNG report.")] = False,
    no_record: Annotated[bool, typer.Option(
        "--no-record", help="Write no MCAP: the metrics from the same messages kept in memory "
        "(implies --no-report; not with --live).")] = False,
    live: Annotated[bool, typer.Option("--live", help="Serve the recording to Foxglove over "
                                       "WebSocket while flying.")] = False,
    live_port: Annotated[int, typer.Option("--live-port", min=0, max=65535,
                                           help="Port of --live (0 = any free one).")] = 8765,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress lines.")] = False,
    signing_key: Annotated[
        Path | None,
        typer.Option(
            "--signing-key",
            metavar="FILE",
            help="MAVLink 2 signing key file (mode 0600): onboard and the runner sign with it.",
        ),
    ] = None,
    pin_cpus: Annotated[
        bool,
        typer.Option(
            "--pin-cpus/--no-pin-cpus",
            help="Lockstep: sim-vehicle and onboard share one core, the ground the others "
            "(a serial chain hands off faster on one core).",
        ),
    ] = True,
) -> None:
    """Fly one scenario: start sim-vehicle and onboard, fly, record, report, end them."""
    if controller not in CONTROLLERS:
        raise typer.BadParameter(
            f"{controller!r}: one of {', '.join(CONTROLLERS)}", param_hint="--controller"
        )
    if solver not in SOLVERS:
        raise typer.BadParameter(f"{solver!r}: one of {', '.join(SOLVERS)}", param_hint="--solver")
    if no_record and live:
        raise typer.BadParameter("--live serves the recording: not with --no-record",
                                 param_hint="--no-record")
    no_report = no_report or no_record
    if metrics_json is not None:  # before the flight: a flight is not flown for nothing
        _check_writable(metrics_json, "--metrics-json")
    there = nearest_existing(out)  # it must be a folder, to make the rest in
    if not there.is_dir():
        raise typer.BadParameter(f"{there} exists and is not a folder", param_hint="--out")
    if signing_key is None:  # `gcs --signing-key FILE scenario run ...` signs as well
        root_key = getattr(ctx.find_root().obj, "signing_key", None)
        signing_key = None if root_key is None else Path(root_key)
    opts = RunOptions(
        controller=controller,
        solver=solver,
        seed=seed,
        realtime=realtime,
        out_dir=out,
        report=not no_report,
        progress=None if quiet else (lambda s: typer.echo(s, err=True)),
        signing_key=signing_key,
        pin_cpus=pin_cpus,
        live_port=live_port if live else None,
        record=not no_record,
    )
    failed: str | None = None
    try:
        result = run_scenario(name, opts)
    except FlightFailed as exc:
        result, failed = exc.result, str(exc)
    except SigningSetupError as exc:  # a usage error: nothing was started
        typer.echo(f"gcs scenario run: error: {exc}", err=True)
        raise typer.Exit(2) from None
    except (ScenarioError, OSError) as exc:  # OSError: e.g. the --live port is taken
        typer.echo(f"gcs scenario run: error: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(
        f"scenario {result['scenario']} with {result['controller']} (solver {result['solver']}, "
        f"seed {result['seed']}):"
    )
    for k in SUMMARY_KEYS:
        typer.echo(f"  {k:<26} {_fmt(result.get(k))}")
    if not no_report and result.get("mcap_path"):  # where the plots went, not only the log
        report_dir = Path(str(result["mcap_path"])).with_suffix("")
        typer.echo(f"  {'report':<26} {report_dir / 'report.html'} (PNGs, metrics.md beside)")
    if metrics_json is not None:  # after the summary: a write that fails loses none of it
        try:
            write_metrics_json(metrics_json, result)
        except OSError as exc:
            typer.echo(f"gcs scenario run: error: --metrics-json {metrics_json}: {exc}", err=True)
            raise typer.Exit(1) from None
    if failed is not None:
        typer.echo(f"gcs scenario run: error: {failed}", err=True)
        raise typer.Exit(1)


def _check_writable(path: Path, option: str) -> None:
    """A usage error (exit 2) unless ``path`` can be written: not a folder, and the nearest of
    its folders that exists is a writable folder (the rest are made, as --out's are)."""
    if path.is_dir():
        raise typer.BadParameter(f"{path} is a folder, not a file", param_hint=option)
    there = nearest_existing(path.parent)
    if not there.is_dir():
        raise typer.BadParameter(f"{there} exists and is not a folder", param_hint=option)
    if not os.access(there, os.W_OK):
        raise typer.BadParameter(f"{there}: not writable", param_hint=option)
