"""The WGS-84 → local-dam transformation: ``damwatch transform …`` and ``damwatch flow fit-transform``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ParamsOpt, VerboseOpt, app, long_run, projection_spec, read_params, with_options
from damwatch.dataset import LOG_NAME
from damwatch.errors import DamwatchError

transform_app = typer.Typer(
    help="Fit, apply and report the WGS-84 → local-dam transformation.", no_args_is_help=True
)
flow_app = typer.Typer(help="Run damwatch's Prefect flows.", no_args_is_help=True)

app.add_typer(transform_app, name="transform")
app.add_typer(flow_app, name="flow")


@transform_app.command("fit")
def transform_fit(
    pairs: Annotated[Path, typer.Option("--pairs", help="CSV name,lat,lon,h,X,Y,Z[,role].")],
    out: Annotated[Path, typer.Option("--out", help="transform.json to write.")],
    dam: Annotated[Path | None, typer.Option("--dam", help="dam.yaml giving the projection.")] = None,
    crs: Annotated[
        str | None, typer.Option("--crs", help="EPSG:4544, a PROJ string, WKT, or 'auto'.")
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", help="four_param, fixed_anomaly or helmert7.")
    ] = None,
    height_order: Annotated[
        int | None, typer.Option("--height-order", help="Anomaly order 0, 1 or 2.")
    ] = None,
    equal_scales: Annotated[
        bool | None, typer.Option("--equal-scales/--separate-scales", help="mx = my.")
    ] = None,
    params_file: ParamsOpt = None,
) -> None:
    """Fit a transformation from control pairs and write transform.json."""
    from damwatch.atomic import write_json_atomic
    from damwatch.projection import Projection
    from damwatch.transform import fit_transform, read_pairs_csv
    from damwatch.transform.io import transform_document

    spec = projection_spec(dam, crs)
    tp = with_options(
        read_params(params_file).transform, model=model, height_order=height_order, equal_scales=equal_scales
    )
    data = read_pairs_csv(pairs)
    if len(data) == 0:
        raise DamwatchError(f"{pairs}: no pairs below the header")
    projection = Projection.from_spec(spec, lon_hint_deg=float(data.lon_deg.mean()))
    result = fit_transform(data, projection, tp, source=str(pairs))
    write_json_atomic(transform_document(result, fit_settings=tp.model_dump(), pairs=data), out)
    typer.echo(f"{tp.model} fitted in {projection.srs} ({projection.name})")
    typer.echo(result.report.format_table())
    typer.echo(f"wrote {out}")


@transform_app.command("apply")
def transform_apply(
    transform: Annotated[Path, typer.Option("--transform", help="transform.json.")],
    src: Annotated[Path, typer.Option("--in", help="CSV with lat,lon,h (or X,Y,Z with --inverse).")],
    out: Annotated[Path, typer.Option("--out", help="CSV to write.")],
    inverse: Annotated[bool, typer.Option("--inverse", help="Local X,Y,Z → lat,lon,h.")] = False,
) -> None:
    """Apply a fitted transformation to a CSV; other columns pass through."""
    from damwatch.transform.io import apply_csv, read_transform

    t, _, _ = read_transform(transform)
    n = apply_csv(t, src, out, inverse=inverse)
    typer.echo(f"{n} rows → {out}")


@transform_app.command("report")
def transform_report(
    transform: Annotated[Path, typer.Option("--transform", help="transform.json.")],
) -> None:
    """Print the residual table of a fitted transformation."""
    from damwatch.transform.io import read_transform

    t, report, _ = read_transform(transform)
    typer.echo(f"{t.model} in {t.projection.srs} ({t.projection.name})")
    for k, v in t.parameters().items():
        if k != "rotation_matrix":
            typer.echo(f"  {k:<22} {v}")
    if report is None:
        typer.echo("(no residual report in this file)")
    else:
        typer.echo(report.format_table())


# ============================================================================ flows
@flow_app.command("fit-transform")
def flow_fit_transform(
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml.")],
    pairs: Annotated[Path, typer.Option("--pairs", help="CSV name,lat,lon,h,X,Y,Z[,role].")],
    out: Annotated[Path, typer.Option("--out", help="transform.json to write.")],
    tables: Annotated[Path, typer.Option("--tables", help="Parquet tables root.")] = Path("data/tables"),
    epoch: Annotated[
        str | None, typer.Option("--epoch", help="Epoch id (default: the pairs file's stem).")
    ] = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Run the fit-transform flow (cached by content) and record the residuals."""
    from flows.fit_transform import fit_transform_flow

    params = read_params(params_file)
    with long_run(out.parent / LOG_NAME, verbose):
        res = fit_transform_flow(dam, pairs, out, tables, params.transform, epoch, params.source)
    typer.echo(f"{'cache hit' if res['cached'] else 'fitted'}: {res['transform']}; rows → {res['table']}")
