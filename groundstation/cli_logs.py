"""``gcs record``, ``replay``, ``report`` and ``log info|recover``: recordings (registered on
the app by :mod:`groundstation.cli`)."""

from __future__ import annotations

import json
import math
import signal
import time
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.cli_base import (
    JsonOpt,
    echo_json,
    endpoint,
    fail,
    guard,
    options,
    rate,
    session,
)
from groundstation.client import ClientError
from qball_common.ids import AUTOPILOT_COMPID, SIM_COMPID

log_app = typer.Typer(help="MCAP recordings: summary, recovery, tlog conversion.",
                      no_args_is_help=True)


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


@guard("record")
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
    import contextlib

    from groundstation.live import recorder_extras
    from groundstation.recorder import McapRecorder

    path = out if out is not None else _default_log_path("gcs")
    path.parent.mkdir(parents=True, exist_ok=True)
    opts = options(ctx)
    meta = {"vehicle": {"sysid": opts.target_sysid, "link": opts.link, "recorder": "gcs record"}}
    extras = recorder_extras(None, live_port if live else None, typer.echo)
    with session(ctx, wait=False) as client, _Stop() as stopper, contextlib.closing(extras):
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


@guard("replay")
def replay(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    rate: Annotated[float, typer.Option(callback=rate, help="Speed factor; 0 = flat out.")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="Start again at the end.")] = False,
    topics: Annotated[list[str] | None, typer.Option(
        "--topics", help="Topic glob, repeatable or comma-separated (/mavlink/1/1/*).")] = None,
    start_offset: Annotated[float, typer.Option("--start-offset", min=0.0,
                                                help="Skip the first S seconds.")] = 0.0,
    out: Annotated[str, typer.Option(callback=endpoint, help="Where to send.")] = (
        "udpout:127.0.0.1:14550"
    ),
    pace: Annotated[str, typer.Option(
        "--pace", help="What --rate scales: 'log' (the receive times, as recorded) or "
        "'vehicle' (the vehicle time the messages carry: a lockstep flight at the vehicle's "
        "pace).")] = "log",
) -> None:
    """Re-send a recording's MAVLink onto a link at the recorded pace (signed with the global
    --signing-key, if given)."""
    import threading

    from groundstation import replay as replay_mod

    if pace not in replay_mod.PACES:
        raise typer.BadParameter(f"{pace!r}: one of {', '.join(replay_mod.PACES)}",
                                 param_hint="--pace")
    _warn_unfinished("replay", file)
    if pace == "log" and _lockstep(file):
        typer.echo("replay: a lockstep recording, received faster than real time; --pace "
                   "vehicle replays it at the vehicle's pace", err=True)

    key_file = options(ctx).signing_key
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
                progress=progress, pace=pace, **kwargs,
            )
        finally:
            watcher_done.set()
    summary = result if isinstance(result, dict) else {}
    left_out = replay_mod.describe_skipped(summary) if "skipped_derived" in summary else (
        f"{summary['skipped']} skipped" if summary.get("skipped") else "")
    typer.echo(f"replay: {summary.get('sent', '?')} messages sent to {out}"
               + (f", {left_out}" if left_out else ""))


def _warn_unfinished(cmd: str, file: Path) -> None:
    """One line on stderr when ``file`` is not a finished MCAP (what is read may end early)."""
    from groundstation import logio

    why = logio.unfinished(file)
    if why is not None:
        typer.echo(f"{cmd}: warning: {why}; `gcs log recover {file}` writes a finished copy",
                   err=True)


def _lockstep(file: Path) -> bool:
    """The recording is a lockstep flight's (its scenario metadata says so)."""
    from groundstation.flight_series import read_metadata

    return read_metadata(file).get("scenario", {}).get("mode") == "lockstep"


def _flatten(prefix: str, obj: Any, out: list[tuple[str, Any]]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out.append((prefix, obj))


@guard("report")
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
    from groundstation.flight_series import metric_windows, read_metadata
    from groundstation.metrics import compute_metrics
    from groundstation.report import write_report

    out_dir = out if out is not None else file.with_name(file.stem + "-report")
    _warn_unfinished("report", file)
    # a scenario's recording names its hold windows and tilt limit: the runner's metrics
    windows = metric_windows(read_metadata(file))
    metrics = compute_metrics(file, **windows)
    tilt = {k: v for k, v in windows.items() if k == "tilt_limit_rad"}
    paths = write_report(file, out_dir, metrics=metrics, html=html, allow_empty=False, **tilt)
    if json_path == "-":
        echo_json(metrics)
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
@guard("log info")
def log_info(
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="MCAP recording.")],
    json_out: JsonOpt = False,
) -> None:
    """Summary of a recording (works on unfinished files)."""
    from groundstation import logio

    info = logio.log_info(file)
    if json_out:
        echo_json(info)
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
@guard("log recover")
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
    if kept == 0:
        reason = rep.get("reason", "") if isinstance(rep, dict) else ""
        raise fail("log recover", f"no message to recover in {file}"
                   + (f" ({reason})" if reason else "") + f"; {out_path} holds none")
    typer.echo(f"log recover: {kept} messages kept in {out_path}")


@log_app.command("convert")
@guard("log convert")
def log_convert(
    src: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help=".mcap or .tlog")],
    dst: Annotated[Path, typer.Argument(dir_okay=False, help=".tlog or .mcap")],
) -> None:
    """Convert between MCAP and tlog, by extension (MAVLink frames with receive times)."""
    from groundstation.tlog import convert

    if src.suffix.lower() == ".mcap":
        _warn_unfinished("log convert", src)
    rep = convert(src, dst)
    extra = ", ".join(f"{v} {k}" for k, v in rep.items() if k not in ("frames", "recorded") and v)
    typer.echo(f"log convert: {rep['frames']} MAVLink frames to {dst}"
               + (f" ({extra} left out)" if extra else ""))
