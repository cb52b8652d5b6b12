"""The whole inspection: ``damwatch demo``, ``run``, ``serve`` and ``query``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from cli.common import DaskOpt, ParamsOpt, VerboseOpt, app, long_run, read_params
from damwatch.errors import DamwatchError
from damwatch.run_summary import stage_rows


@app.command("demo")
def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for the demo's inputs and outputs.")] = Path(
        "demo-out"
    ),
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Run the main job on the digital twin: a twin flight inspected end to end (SfM and
    registration, the transformation, people and the fence, seepage, the cloud against the
    scan, the report), both transformations against the truth (paper Fig. 5) and the
    remeasurement protocol."""
    from damwatch.dataset import DemoOutputs
    from flows.demo import run_demo

    params = read_params(params_file)
    outputs = DemoOutputs(out)
    with long_run(outputs.log, verbose):
        lines = run_demo(outputs, params)
    typer.echo("\n".join(lines))
    typer.echo(f"outputs in {out}; full log → {outputs.log}")


def _dam_file(dam: str, dams: Path) -> Path:
    """``--dam``: a dam.yaml, or the name of a dam configured in the ``--dams`` folder."""
    from flows.inspect import dam_configs

    if Path(dam).is_file():
        return Path(dam)
    if Path(dam).suffix in (".yaml", ".yml"):
        raise DamwatchError(f"{dam}: no such dam file")
    known = dam_configs(dams)
    if dam not in known:
        raise DamwatchError(f"no dam named '{dam}' in {dams} (dams there: {', '.join(known)})")
    return known[dam]


@app.command("run")
def run_inspection(
    dam: Annotated[str, typer.Option("--dam", help="A dam.yaml, or a dam's name in --dams.")],
    epoch: Annotated[
        str | None, typer.Option("--epoch", help="Epoch id (default: every epoch not inspected yet).")
    ] = None,
    dams: Annotated[Path, typer.Option("--dams", help="Folder of dam files, one per dam.")] = Path("dams"),
    results: Annotated[Path, typer.Option("--results", help="Results folder.")] = Path("results"),
    no_gcps: Annotated[
        bool, typer.Option("--no-gcps", help="Leave the GCPs out: place with the dam's current transform.")
    ] = False,
    dask: DaskOpt = None,
    force: Annotated[
        bool, typer.Option("--force", help="Run every stage even when the inspection is up to date.")
    ] = False,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Inspect a dam's flight end to end now: SfM, transform, people and fence, seepage, scan.

    An epoch inspected before with the same flight, dam file, params, detector and code is
    not run again (its summary is shown); --force runs it.
    """
    from damwatch.damconfig import load_dam_config
    from damwatch.dataset import InspectionOutputs
    from flows.inspect import inspect_flow, pending_epochs

    dam_file = _dam_file(dam, dams)
    cfg = load_dam_config(dam_file)
    params = read_params(params_file)
    epochs = [epoch] if epoch is not None else pending_epochs(dam_file, results)
    if not epochs:
        typer.echo(f"dam {cfg.name}: every flight is inspected already ({results})")
        return
    outputs = InspectionOutputs(results, cfg.name)
    partial = []
    with long_run(outputs.log, verbose):
        summaries = [
            inspect_flow(dam_file, e, results, params, use_gcps=not no_gcps, dask=dask, force=force)
            for e in epochs
        ]
    for s in summaries:
        took = (
            f"{s['status']}, up to date (nothing changed since its inspection; --force runs it again)"
            if s.get("up_to_date")
            else f"{s['status']} in {s['seconds']:.0f} s"
        )
        typer.echo(f"{cfg.name} {s['epoch']}: {took}; transform: {s['transform_source']}")
        for name, status, detail in stage_rows(s):
            typer.echo(f"  {name:<9} {status:<8} {detail}")
        if s["status"] != "complete":
            partial.append(s["epoch"])
    typer.echo(
        f"summaries → {outputs.path}/<epoch>/inspection.json; tables → {outputs.tables}; log → {outputs.log}"
    )
    if partial:
        raise DamwatchError(f"dam {cfg.name}: stages failed in {', '.join(partial)} (see above)")


@app.command("serve")
def serve(
    dams: Annotated[
        Path, typer.Argument(help="Folder of dam files (one dam.yaml per dam, each its schedule).")
    ],
    results: Annotated[Path, typer.Option("--results", help="Results folder.")] = Path("results"),
    params_file: ParamsOpt = None,
) -> None:
    """Serve one Prefect deployment per dam, on its schedule, until stopped (Ctrl-C).

    Needs a Prefect server that keeps running (its scheduler makes the runs): start one with
    `prefect server start` and point damwatch at it with PREFECT_API_URL.
    """

    from flows.inspect import dam_deployments

    if not os.environ.get("PREFECT_API_URL"):
        raise DamwatchError(
            "damwatch serve needs a Prefect server that keeps running: start `prefect server start` "
            "in another terminal, then PREFECT_API_URL=http://127.0.0.1:4200/api damwatch serve DAMS"
        )
    deployments = dam_deployments(
        dams, results, params_file or (Path("params.yaml") if Path("params.yaml").is_file() else None)
    )
    for d in deployments:
        when = (
            ", ".join(str(getattr(s.schedule, "cron", s.schedule)) for s in d.schedules or []) or "on demand"
        )
        typer.echo(f"serving scheduled-inspection/{d.name}: {when}")
    from prefect import serve as prefect_serve

    prefect_serve(*deployments)


@app.command("query")
def query(
    sql: Annotated[str | None, typer.Argument(help="SQL over the tables (each table is a view).")] = None,
    tables: Annotated[Path, typer.Option("--tables", help="Parquet tables root.")] = Path("data/tables"),
    named: Annotated[
        str | None, typer.Option("--named", help="A stored query instead of SQL (--list).")
    ] = None,
    param: Annotated[
        list[str] | None, typer.Option("--param", help="A stored query's parameter, NAME=VALUE (repeatable).")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the result: .csv or .parquet.")] = None,
    max_rows: Annotated[int, typer.Option("--max-rows", help="Rows printed at most.")] = 50,
    csv: Annotated[bool, typer.Option("--csv", help="Print every row as CSV instead of a table.")] = False,
    list_named: Annotated[bool, typer.Option("--list", help="List the stored queries.")] = False,
) -> None:
    """Query every dam's and epoch's tables with DuckDB (SQL, or a stored query by name)."""
    from damwatch.query import NAMED_QUERIES, named_query, run_query

    if list_named:
        for name, q in NAMED_QUERIES.items():
            args = " ".join(f"{k}={v}" for k, v in q.defaults.items())
            typer.echo(f"{name}: {q.description}" + (f" [{args}]" if args else ""))
        return
    if (sql is None) == (named is None):
        raise typer.BadParameter("give either SQL or --named NAME (damwatch query --list)")
    if out is not None and out.suffix not in (".csv", ".parquet"):
        raise DamwatchError(f"{out}: --out takes a .csv or .parquet file")
    if named is not None:
        values: dict[str, float] = {}
        for item in param or []:
            key, sep, value = item.partition("=")
            try:
                values[key] = float(value)
            except ValueError:
                sep = ""
            if not sep:
                raise DamwatchError(f"--param {item!r}: expected NAME=NUMBER, e.g. cell_m=10")
        frame = named_query(tables, named, **values)
    else:
        frame = run_query(tables, sql or "")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix == ".csv":
            frame.to_csv(out, index=False)
        else:
            frame.to_parquet(out, index=False)
        typer.echo(f"{len(frame)} rows → {out}")
        return
    if csv:
        typer.echo(frame.to_csv(index=False), nl=False)
        return
    if frame.empty:
        typer.echo(f"no rows ({', '.join(frame.columns)})")
        return
    typer.echo(frame.head(max_rows).to_string(index=False))
    if len(frame) > max_rows:
        typer.echo(f"… {len(frame) - max_rows} more rows (--max-rows, or --out FILE for all)")
