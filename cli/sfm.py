"""A flight's images: ``damwatch ingest`` (their metadata) and ``damwatch sfm`` (the
reconstruction, registered to the GCPs and transformed to the dam's frame)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ParamsOpt, VerboseOpt, app, long_run, read_params
from damwatch.dataset import SfmOutputs
from damwatch.errors import DamwatchError


@app.command("ingest")
def ingest(
    folder: Annotated[Path, typer.Argument(help="Folder of DJI JPEGs (one flight or one camera of it).")],
    out: Annotated[Path, typer.Option("--out", help="cameras.csv to write.")],
) -> None:
    """Read the images' GPS, attitude, RTK and laser metadata into a cameras table."""
    from damwatch.ingest.cameras import read_cameras, write_cameras_csv

    table = read_cameras(folder)
    for s in table.skipped:
        typer.echo(f"skipped: {s.reason}", err=True)
    for image, solution in table.not_fixed:
        typer.echo(f"RTK not fixed: {image} ({solution})", err=True)
    if not table.records:
        raise DamwatchError(f"{folder}: no readable DJI image with GPS; nothing written")
    write_cameras_csv(table, out)
    n_skipped, n_float = len(table.skipped), len(table.not_fixed)
    typer.echo(f"{len(table.records)} images → {out}; {n_skipped} skipped, {n_float} not RTK-fixed")


@app.command("sfm")
def sfm(
    epoch: Annotated[Path, typer.Option("--epoch", help="Epoch folder (rgb/ inside) or a folder of images.")],
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    gcps: Annotated[
        Path | None,
        typer.Option("--gcps", help="GCP file name,X,Y,Z[,lat,lon,h][,role] (default: dam.yaml's)."),
    ] = None,
    no_gcps: Annotated[bool, typer.Option("--no-gcps", help="Align to the GNSS positions only.")] = False,
    tables: Annotated[
        Path | None, typer.Option("--tables", help="Parquet tables root (default OUT/tables).")
    ] = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Reconstruct an epoch with pycolmap, register it to the GCPs, fit both transformations."""
    from flows.sfm import sfm_flow

    params = read_params(params_file)
    log = SfmOutputs(out).log
    with long_run(log, verbose):
        res = sfm_flow(epoch, dam, out, params, gcps=gcps, tables=tables, use_gcps=not no_gcps)
    for line in res.summary_lines():
        typer.echo(line)
    for line in res.warnings():  # the images left out to stderr, what to look at after the figures
        typer.echo(line, err=line.startswith("skipped: "))
    typer.echo(f"full log → {log}")
