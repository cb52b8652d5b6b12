"""What every command shares: the root ``app``, the options several commands take, the
long-run context (progress on the terminal, the log, a Prefect server) and the params and
weights look-ups."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(
    name="damwatch",
    help="UAV monitoring of small reservoir dams: positions in the dam's own coordinate system.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)

ParamsOpt = Annotated[
    Path | None,
    typer.Option("--params", help="params.yaml (default: ./params.yaml when it exists)."),
]
SurfaceOpt = Annotated[
    Path | None,
    typer.Option("--surface", help="Scan, SfM cloud or mesh (PLY/LAS/XYZ; default EPOCH/scan/scan.ply)."),
]
TablesOpt = Annotated[Path | None, typer.Option("--tables", help="Parquet tables root (default OUT/tables).")]
WeightsOpt = Annotated[
    Path | None,
    typer.Option("--weights", help="Weights (.safetensors + .json sidecar; default detect.predict.weights)."),
]
DaskOpt = Annotated[
    str | None,
    typer.Option(
        "--dask",
        help="Run the per-image tasks (detect, localise, thermal) on Dask: a scheduler address "
        "(tcp://host:8786) or 'local' (a two-worker cluster here).",
    ),
]
VerboseOpt = Annotated[
    bool,
    typer.Option(
        "--verbose", "-v", help="Show every log line live (COLMAP's, Prefect's) instead of progress."
    ),
]


@contextmanager
def long_run(log_file: Path | None, verbose: bool, *, prefect: bool = True) -> Iterator[Any]:
    """Progress on the terminal, the full log in ``log_file``, a Prefect server ready."""
    from cli.console import run_console
    from cli.prefect_server import prefect_server

    with run_console(log_file, verbose=verbose) as run:
        if not prefect:
            yield run
            return
        with prefect_server(say=run.console.print):
            yield run


def read_params(path: Path | None) -> Any:
    from damwatch.params import load_params

    if path is None and Path("params.yaml").is_file():
        path = Path("params.yaml")
    return load_params(path)


def weights_file(weights: Path | None, params: Any) -> Path:
    from damwatch.detect.weights import resolve_weights

    return resolve_weights(weights if weights is not None else params.detect.predict.weights)


def with_options(section: Any, **options: Any) -> Any:
    """A params section with the options given on the command line (``None``: not given).

    Validated again as a whole, so that a bad option is an error naming it.
    """
    from pydantic import ValidationError

    from damwatch.errors import ConfigError
    from damwatch.params import format_validation_error

    given = {k: v for k, v in options.items() if v is not None}
    try:
        return type(section).model_validate(section.model_dump(exclude_unset=True) | given)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, "options")) from None


def projection_spec(dam: Path | None, crs: str | None) -> Any:
    from damwatch.damconfig import load_dam_config

    if (dam is None) == (crs is None):
        raise typer.BadParameter("give exactly one of --dam dam.yaml or --crs CRS")
    return load_dam_config(dam).projection_spec if dam is not None else crs
