"""A cloud against a laser scan, or one epoch against another: ``damwatch compare``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cli.common import ParamsOpt, VerboseOpt, app, long_run, read_params

if TYPE_CHECKING:
    from damwatch.compare.summary import ChangeSummary, CompareSummary


@app.command("compare")
def compare(
    out: Annotated[Path, typer.Option("--out", help="Output folder (compare.json, figures, PLY).")],
    scan: Annotated[
        Path | None, typer.Option("--scan", help="Laser scan, dam frame (PLY, PCD, XYZ, CSV, LAS, LAZ).")
    ] = None,
    cloud: Annotated[
        Path | None, typer.Option("--cloud", help="Cloud to compare with the scan, dam frame.")
    ] = None,
    sfm: Annotated[
        Path | None,
        typer.Option(
            "--sfm", help="An sfm run's folder: its GNSS-only (before) and registered (after) clouds."
        ),
    ] = None,
    epochs: Annotated[
        tuple[str, str] | None,
        typer.Option(
            "--epochs",
            help="Change from E1 to E2: two cloud files, or two epoch ids/folders of the dam (their scans).",
        ),
    ] = None,
    dam: Annotated[Path | None, typer.Option("--dam", help="dam.yaml (footprint, regions, name).")] = None,
    no_crop: Annotated[
        bool, typer.Option("--no-crop", help="Compare whole clouds (no footprint crop).")
    ] = False,
    epoch: Annotated[
        str | None, typer.Option("--epoch", help="Epoch id of the rows (default: the scan's).")
    ] = None,
    tables: Annotated[
        Path | None, typer.Option("--tables", help="Parquet tables root (default OUT/tables).")
    ] = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Compare a cloud with a laser scan (before/after the transformation), or two epochs."""
    from damwatch.dataset import CompareOutputs
    from damwatch.errors import DamwatchError as _UserError

    if epochs is not None:
        if cloud is not None or scan is not None or sfm is not None:
            raise _UserError("--epochs compares two epochs; leave out --cloud, --scan and --sfm")
        first, second = (_epoch_cloud(e, dam) for e in epochs)
    elif scan is None:
        raise _UserError("give --scan with --cloud or --sfm, or --epochs E1 E2")
    if dam is None and not no_crop:
        raise _UserError("give --dam dam.yaml (its footprint is the crop), or --no-crop")
    params = read_params(params_file)
    log = CompareOutputs(out).log
    res: CompareSummary | ChangeSummary
    with long_run(log, verbose):
        if epochs is not None:
            from flows.compare import change_flow

            res = change_flow(first, second, out, dam, params, crop=not no_crop, tables=tables)
        else:
            from flows.compare import compare_flow

            assert scan is not None
            res = compare_flow(
                scan,
                out,
                dam,
                cloud=cloud,
                sfm=sfm,
                params=params,
                crop=not no_crop,
                epoch=epoch,
                tables=tables,
            )
    for line in res.summary_lines():
        typer.echo(line)
    for warning in res.warnings():
        typer.echo(f"warning: {warning}")
    typer.echo(f"compare → {CompareOutputs(out).summary}")
    typer.echo(f"full log → {log}")


def _epoch_cloud(value: str, dam: Path | None) -> Path:
    """A cloud file as given, or the scan of an epoch folder or of an epoch id of the dam."""
    from damwatch.dataset import DamData, EpochData
    from damwatch.errors import InputFileError

    path = Path(value)
    if path.is_file():
        return path
    folder = EpochData(path) if path.is_dir() else DamData(dam.parent if dam else Path(".")).epoch(value)
    for candidate in (folder.scan_ply, folder.scan_las):
        if candidate.is_file():
            return candidate
    raise InputFileError(path, "neither a cloud file nor an epoch folder (or id) of the dam with a scan/")
