"""``gcs key generate``: MAVLink 2 signing keys."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli_base import guard

key_app = typer.Typer(help="MAVLink 2 signing keys.", no_args_is_help=True)


@key_app.command("generate")
@guard("key generate")
def key_generate(
    file: Annotated[Path, typer.Argument(dir_okay=False, help="Key file to write (mode 0600).")],
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing file.")] = False,
) -> None:
    """Write a new 32-byte signing key as 64 hex characters (mode 0600)."""
    from qball_common.signing import generate_key_file

    generate_key_file(file, overwrite=force)
    typer.echo(f"key generate: wrote {file} (mode 0600); use it as --signing-key on both sides")
