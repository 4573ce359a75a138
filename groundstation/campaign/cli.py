"""``gcs campaign run SPEC | report DIR | list`` (typer sub-app)."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Annotated

import typer

from groundstation.campaign.spec import SpecError, load_spec, spec_dir

campaign_app = typer.Typer(
    help="Many scenario flights (seeds x controllers x dispersed vehicles) on Dask, with "
    "statistics and paired comparisons.",
    no_args_is_help=True,
)


def _fail(cmd: str, msg: str, code: int) -> typer.Exit:
    typer.echo(f"gcs campaign {cmd}: error: {msg}", err=True)
    return typer.Exit(code)


@campaign_app.command("list")
def campaign_list(
    json_out: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the shipped campaign specs (use a name or a TOML path with `campaign run`)."""
    rows: list[dict[str, str | int]] = []
    for path in sorted(spec_dir().glob("*.toml")):
        try:
            spec = load_spec(path)
            rows.append({"name": path.stem, "runs": len(spec.runs()),
                         "description": spec.description, "path": str(path)})
        except SpecError as exc:
            raise _fail("list", str(exc), 1) from None
    if json_out:
        typer.echo(json.dumps(rows, indent=2))
        return
    width = max((len(str(r["name"])) for r in rows), default=4)
    for r in rows:
        typer.echo(f"{r['name']:<{width}}  {r['runs']:5d} runs  {r['description']}")


@campaign_app.command("run")
def campaign_run(
    spec_file: Annotated[str, typer.Argument(metavar="SPEC",
                                             help="Spec TOML path, or a shipped name.")],
    out: Annotated[Path | None, typer.Option(
        "--out", help="Campaign directory (default logs/campaign-<name>).")] = None,
    workers: Annotated[int | None, typer.Option(
        "--workers", min=1, help="LocalCluster worker processes (default: the cores).")] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", metavar="ADDRESS",
        help="Use a running Dask cluster (tcp://HOST:PORT) instead of a LocalCluster.")] = None,
    keep_logs: Annotated[bool, typer.Option(
        "--keep-logs", help="Keep each run's MCAP under DIR/runs/<id>/.")] = False,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Skip the run ids already in DIR/results.jsonl.")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Report without PNGs.")] = False,
) -> None:
    """Fly every run of SPEC, append each result to DIR/results.jsonl, then write the report."""
    from groundstation.campaign.engine import SCHEDULER_SCHEMES, CampaignError, run_campaign
    from groundstation.campaign.report import write_report

    if workers is not None and scheduler is not None:
        raise _fail("run", "--workers is for the LocalCluster; a --scheduler has its own", 2)
    if scheduler is not None and not scheduler.startswith(SCHEDULER_SCHEMES):
        raise _fail("run", f"--scheduler {scheduler!r}: expected tcp://HOST:PORT", 2)
    try:
        spec = load_spec(spec_file)
    except SpecError as exc:
        raise _fail("run", str(exc), 2) from None
    out_dir = out if out is not None else Path("logs") / f"campaign-{spec.name}"

    def _term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt  # SIGTERM as Ctrl-C: the cluster closes, the flights end

    term_before = signal.signal(signal.SIGTERM, _term)
    reporting = False
    try:
        outcome = run_campaign(spec, out_dir, workers=workers, scheduler=scheduler,
                               keep_logs=keep_logs, resume=resume,
                               say=lambda s: typer.echo(s, err=True))
        reporting = True
        summary = write_report(out_dir, plots=not no_plots)
    except SpecError as exc:
        raise _fail("run", str(exc), 2) from None
    except CampaignError as exc:
        raise _fail("run", str(exc), 1) from None
    except KeyboardInterrupt:
        if reporting:
            raise _fail("run", f"interrupted while writing the report: every run is in "
                        f"{out_dir / 'results.jsonl'}; `gcs campaign report {out_dir}` writes "
                        "it", 130) from None
        raise _fail("run", f"interrupted: the finished runs are in {out_dir / 'results.jsonl'}; "
                    "--resume goes on", 130) from None
    finally:
        signal.signal(signal.SIGTERM, term_before)
    r = summary["runs"]
    n_workers = f"{outcome.workers} worker" + ("" if outcome.workers == 1 else "s")
    flew = (f"flew {outcome.flown} runs in {outcome.wall_time_s:.1f} s on {n_workers}"
            if outcome.flown else "flew nothing")
    typer.echo(f"campaign {spec.name}: {flew} ({outcome.skipped} already done); "
               f"{r['recorded']} of {r['planned']} recorded: {r['ok']} ok, {r['invalid']} "
               f"invalid, {r['failed']} failed")
    typer.echo(f"report: {out_dir / 'summary.md'}")


@campaign_app.command("report")
def campaign_report(
    directory: Annotated[Path, typer.Argument(metavar="DIR", help="A campaign directory.")],
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Without PNGs.")] = False,
) -> None:
    """(Re)write DIR/summary.md, summary.json and the plots from DIR/results.jsonl."""
    from groundstation.campaign.report import write_report

    try:
        summary = write_report(directory, plots=not no_plots)
    except FileNotFoundError as exc:
        raise _fail("report", str(exc), 1) from None
    r = summary["runs"]
    typer.echo(f"{r['recorded']} of {r['planned']} runs: {r['ok']} ok, {r['invalid']} invalid, "
               f"{r['failed']} failed; wrote {directory / 'summary.md'}, summary.json and "
               f"{len(summary['plots'])} plots")
