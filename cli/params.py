"""``damwatch params``: the defaults of every knob and what each means, as params.yaml."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import app
from damwatch.errors import DamwatchError


@app.command("params")
def params_file(
    write_defaults: Annotated[
        bool, typer.Option("--write-defaults", help="Write the defaults to --file (replacing it).")
    ] = False,
    check: Annotated[
        bool, typer.Option("--check", help="Fail unless --file is exactly what --write-defaults writes.")
    ] = False,
    file: Annotated[Path, typer.Option("--file", help="The params file.")] = Path("params.yaml"),
) -> None:
    """Show the defaults as params.yaml (every knob, with what it means), write them, or check a file."""
    from damwatch.atomic import atomic_file
    from damwatch.params_file import render_params

    text = render_params()
    if write_defaults and check:
        raise typer.BadParameter("give --write-defaults or --check, not both")
    if write_defaults:
        with atomic_file(file) as fh:
            fh.write(text.encode("utf-8"))
        typer.echo(f"the defaults → {file}")
    elif check:
        if not file.is_file():
            raise DamwatchError(f"{file}: no such file")
        if file.read_text(encoding="utf-8") != text:
            raise DamwatchError(
                f"{file}: not the defaults damwatch/params.py writes (a default or its meaning changed "
                "there, or the file was edited); run `damwatch params --write-defaults`"
            )
        typer.echo(f"{file}: the defaults, as damwatch/params.py writes them")
    else:
        typer.echo(text, nl=False)
