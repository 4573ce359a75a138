"""What every ``gcs`` command shares: the global options, the one-line failure guard, the
vehicle session, option types and argument checks."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import os
import sys
from collections.abc import Callable, Iterator
from typing import Annotated, Any, TypeVar

import typer

from groundstation.client import ClientError, GroundClient, result_name
from groundstation.missions import MissionFileError
from qball_common.ids import AUTOPILOT_COMPID, GCS_COMPID, GCS_SYSID, SIM_COMPID
from qball_common.link import PortInUseError, UdpLink, endpoint_arg

F = TypeVar("F", bound=Callable[..., Any])
# Commands with numeric arguments take "-1" as a number, not as an unknown option.
NUMBERS = {"ignore_unknown_options": True}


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


def options(ctx: typer.Context) -> Options:
    obj = ctx.find_root().obj
    if not isinstance(obj, Options):  # invoked without the callback (tests of sub-apps)
        obj = Options("udpin:127.0.0.1:14550", GCS_SYSID, GCS_COMPID, 1, 3.0, 3)
    return obj


def fail(cmd: str, text: str, code: int = 1) -> typer.Exit:
    typer.echo(f"gcs {cmd}: error: {text}", err=True)
    return typer.Exit(code)


def guard(cmd: str) -> Callable[[F], F]:
    """Turn the expected failures of a command into one line on stderr and exit 1."""

    def deco(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except (typer.Exit, typer.Abort, typer.BadParameter):
                raise
            except KeyboardInterrupt:
                raise fail(cmd, "interrupted", 130) from None
            except BrokenPipeError:  # `gcs param list | head`: the reader left, not an error
                with contextlib.suppress(OSError):
                    sys.stdout = open(os.devnull, "w")  # no flush error at exit
                raise typer.Exit(0) from None
            except PortInUseError as exc:  # a setup error like a bad flag: exit 2
                raise fail(cmd, str(exc), 2) from None
            except ClientError as exc:
                raise fail(cmd, str(exc)) from None
            except (MissionFileError, ValueError, OSError) as exc:
                raise fail(cmd, str(exc)) from None
            except Exception as exc:  # the other engineers' LogError, RecorderError, ...
                raise fail(cmd, f"{type(exc).__name__}: {exc}") from None

        return wrapper  # type: ignore[return-value]

    return deco


@contextlib.contextmanager
def session(ctx: typer.Context, wait: bool = True) -> Iterator[GroundClient]:
    """Open the link, make the client, wait for the autopilot's heartbeat; close at the end."""
    opts = options(ctx)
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


def echo_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=2, sort_keys=False, default=str, allow_nan=False))


def component(value: int) -> int:
    if value not in (AUTOPILOT_COMPID, SIM_COMPID):
        raise typer.BadParameter(
            f"{value}: use {AUTOPILOT_COMPID} (autopilot) or {SIM_COMPID} (emulator)",
            param_hint="--component",
        )
    return value


ComponentOpt = Annotated[
    int,
    typer.Option(
        "--component", callback=component, help="1 = autopilot, 25 = emulator (via the router)."
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]

def rate(value: float) -> float:
    if not (math.isfinite(value) and value >= 0):
        raise typer.BadParameter(f"{value}: must be >= 0 (0 = as fast as possible)")
    return value


endpoint = endpoint_arg(typer.BadParameter)


def say(cmd: str, result: int, extra: str = "") -> None:
    """The one line of a command that got a COMMAND_ACK: ``CMD: RESULT``."""
    typer.echo(f"{cmd}: {result_name(result)}{extra}")
