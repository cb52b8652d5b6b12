"""Seepage: ``damwatch thermal detect`` and the trend across flights, ``damwatch trend``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import DaskOpt, ParamsOpt, SurfaceOpt, TablesOpt, VerboseOpt, app, long_run, read_params
from damwatch.errors import DamwatchError

thermal_app = typer.Typer(help="Seepage from radiometric thermal images.", no_args_is_help=True)
app.add_typer(thermal_app, name="thermal")


@thermal_app.command("detect")
def thermal_detect(
    epoch: Annotated[Path, typer.Option("--epoch", help="Epoch folder (thermal/ and rgb/ inside).")],
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml (name, footprint, exclusion zones).")],
    transform: Annotated[Path, typer.Option("--transform", help="transform.json of the sfm flow.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    surface: SurfaceOpt = None,
    tables: TablesOpt = None,
    params_file: ParamsOpt = None,
    dask: DaskOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Find a flight's cold areas by the stated criterion; place and fuse them on the dam."""
    from damwatch.damconfig import load_dam_config
    from damwatch.dataset import EpochData, ThermalOutputs
    from damwatch.transform.io import read_transform
    from flows.thermal import thermal_detect_flow

    if not epoch.is_dir():
        raise DamwatchError(f"{epoch}: no such folder (--epoch)")
    if not EpochData(epoch).thermal.is_dir():
        raise DamwatchError(
            f"{epoch}: no thermal/ folder; put the flight's radiometric images in {EpochData(epoch).thermal}"
        )
    if surface is not None and not surface.is_file():
        raise DamwatchError(f"{surface}: no such file (--surface: a scan, an SfM cloud or a mesh)")
    load_dam_config(dam)  # the user's files first: a mistake there needs no flow run
    read_transform(transform)
    params = read_params(params_file)
    log = ThermalOutputs(out).log
    with long_run(log, verbose):
        res = thermal_detect_flow(
            epoch, dam, transform, out, params, surface=surface, tables=tables, dask=dask
        )
    for line in res.warnings():
        typer.echo(line, err=True)
    *notes, headline = res.summary_lines()
    for line in notes:
        typer.echo(line)
    typer.echo(f"{headline} → {out}")
    typer.echo(f"full log → {log}")
    if res.status == "partial":
        raise DamwatchError(
            f"partial: {len(res.unreadable)} of {res.images} thermal images could not be read (see above); "
            "the anomalies cover the others only"
        )


@app.command("trend")
def trend(
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml (its name selects the tables).")],
    tables: Annotated[Path, typer.Option("--tables", help="Parquet tables root (the seepage table).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Follow the dam's seepage anomalies across epochs: trend.csv, growth rates, plots."""
    from damwatch import store
    from damwatch.damconfig import load_dam_config
    from damwatch.dataset import TrendOutputs
    from flows.thermal import seepage_trend

    if not tables.is_dir():
        raise DamwatchError(f"{tables}: no such folder (--tables)")
    name = load_dam_config(dam).name
    if store.read(tables, "seepage", dam=name).empty:
        raise DamwatchError(
            f"{tables}: no seepage table for dam '{name}'; run `damwatch thermal detect` on its epochs first"
        )
    params = read_params(params_file)
    log = TrendOutputs(out).log
    with long_run(log, verbose):
        res = seepage_trend(dam, tables, out, params)
    for line in res.summary_lines():
        typer.echo(f"{line} → {out}")
    typer.echo(f"full log → {log}")
