"""Targets on the dam and the electronic fence: ``damwatch localise``, ``fence``, ``remeasure``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import (
    DaskOpt,
    ParamsOpt,
    SurfaceOpt,
    TablesOpt,
    VerboseOpt,
    WeightsOpt,
    app,
    long_run,
    read_params,
    weights_file,
)
from damwatch.dataset import LocaliseOutputs
from damwatch.errors import DamwatchError


@app.command("localise")
def localise(
    epoch: Annotated[Path, typer.Option("--epoch", help="Epoch folder (rgb/ inside) or a folder of images.")],
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml (name and fence zones).")],
    transform: Annotated[Path, typer.Option("--transform", help="transform.json of the sfm flow.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    labels: Annotated[
        Path | None,
        typer.Option("--labels", help="YOLO label folder to locate instead of the detector's detections."),
    ] = None,
    true_labels: Annotated[
        bool, typer.Option("--true-labels", help="Locate EPOCH/labels (the twin's truth, for scoring).")
    ] = False,
    weights: WeightsOpt = None,
    dask: DaskOpt = None,
    surface: SurfaceOpt = None,
    tables: TablesOpt = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Locate a flight's laser shots and detected people in the dam frame; raise the fence's alerts.

    The trained detector (detect.predict.weights: the shipped model unless you train
    your own) finds the people, unless --labels or --true-labels give the boxes.
    """
    from damwatch.damconfig import load_dam_config
    from damwatch.dataset import EpochData
    from damwatch.transform.io import read_transform
    from flows.localise import localise_flow

    if true_labels:
        if labels is not None:
            raise typer.BadParameter("give --labels or --true-labels, not both")
        labels = EpochData(epoch).labels
    for path, what in ((epoch, "--epoch"), (labels, "--labels" if not true_labels else "--true-labels")):
        if path is not None and not path.is_dir():
            raise DamwatchError(f"{path}: no such folder ({what})")
    if surface is not None and not surface.is_file():
        raise DamwatchError(f"{surface}: no such file (--surface: a scan, an SfM cloud or a mesh)")
    load_dam_config(dam)  # the user's files first: a mistake there needs no flow run
    read_transform(transform)
    params = read_params(params_file)
    model = weights_file(weights, params) if labels is None else None  # a missing model: before the flow
    log = LocaliseOutputs(out).log
    with long_run(log, verbose):
        res = localise_flow(
            epoch, dam, transform, out, params, labels=labels, surface=surface, tables=tables, weights=model,
            dask=dask,
        )  # fmt: skip
    for line in res.warnings():
        typer.echo(line, err=True)
    for line in res.summary_lines():
        typer.echo(line)
    typer.echo(f"outputs → {out}")
    typer.echo(f"full log → {log}")


@app.command("fence")
def fence(
    dam: Annotated[Path, typer.Option("--dam", help="dam.yaml with the fence zones.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    targets: Annotated[
        Path | None, typer.Option("--targets", help="targets.csv of one flight (from `damwatch localise`).")
    ] = None,
    tables: Annotated[
        Path | None, typer.Option("--tables", help="Parquet tables root: every flight of the dam.")
    ] = None,
    epoch: Annotated[
        str | None, typer.Option("--epoch", help="With --tables: the flight to alert on (default: the last).")
    ] = None,
    params_file: ParamsOpt = None,
) -> None:
    """Run the electronic fence: alerts of a flight, dwell records and hotspots over flights."""
    from damwatch.damconfig import load_dam_config
    from damwatch.fence.outputs import save_fence
    from damwatch.fence.tables import read_targets_csv, select_flight
    from damwatch.fence.watch import watch

    params = read_params(params_file)
    cfg = load_dam_config(dam)
    if not cfg.fence_zones:
        raise DamwatchError(f"{dam}: no fence_zones: add the zones to watch (see `damwatch.damconfig`)")
    if (targets is None) == (tables is None):
        raise typer.BadParameter(
            "give either --targets FILE or --tables ROOT", param_hint="--targets/--tables"
        )
    if targets is not None:
        every = read_targets_csv(targets)
        flight = every
    else:
        from damwatch import store

        every = store.read(tables, "targets", dam=cfg.name, newest_only=True)  # type: ignore[arg-type]
        flight = select_flight(every, epoch, source=f"{tables} (dam {cfg.name})")
    out.mkdir(parents=True, exist_ok=True)
    fenced = watch(flight, every, cfg.fence_zones, params.fence, confidence=params.localise.confidence)
    typer.echo(f"{save_fence(LocaliseOutputs(out), fenced).line()} → {out}")


@app.command("remeasure")
def remeasure(
    data: Annotated[Path, typer.Option("--data", help="A twin folder (from `damwatch synth`).")],
    transform: Annotated[Path, typer.Option("--transform", help="The fitted transform.json to assess.")],
    out: Annotated[Path, typer.Option("--out", help="R.json to write.")],
    per_gcp: Annotated[int, typer.Option("--per-gcp", min=1, help="Measurements of each GCP.")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Another campaign over the same twin.")] = 0,
    pedestrians: Annotated[
        bool, typer.Option("--pedestrians/--no-pedestrians", help="Also the people's footpoints.")
    ] = True,
    params_file: ParamsOpt = None,
) -> None:
    """The paper's remeasurement protocol on a twin: the fitted transform against the noise floor."""
    from damwatch.atomic import write_json_atomic
    from damwatch.synth.remeasure import remeasurement_report
    from damwatch.transform.io import read_transform

    params = read_params(params_file)
    fitted, _, _ = read_transform(transform)
    report = remeasurement_report(
        data,
        fitted,
        per_gcp=per_gcp,
        seed=seed,
        lever_arm_m=params.ingest.lever_arm_m,
        localise=params.localise,
        pedestrians=pedestrians,
    )
    report["transform"] = str(transform)
    write_json_atomic(report, out)
    typer.echo(
        f"{'GCP':<8} {'n':>3} {'|dX| m':>8} {'|dY| m':>8} {'|dXY| m':>8} {'|dZ| m':>8}"
        "   (noise floor |dXY| |dZ|)"
    )
    for r in report["gcps"]:
        typer.echo(
            f"{r['name']:<8} {r['n']:>3} {r['mean_abs_dx_m']:8.3f} {r['mean_abs_dy_m']:8.3f} "
            f"{r['mean_abs_dxy_m']:8.3f} {r['mean_abs_dz_m']:8.3f}   ({r['mean_abs_dxy_m_floor']:.3f} "
            f"{r['mean_abs_dz_m_floor']:.3f})"
        )
    typer.echo(
        f"all {report['n_measurements']}: |dXY| {report['mean_abs_dxy_m']:.3f} m, "
        f"|dZ| {report['mean_abs_dz_m']:.3f} m; "
        f"noise floor {report['floor_mean_abs_dxy_m']:.3f} / {report['floor_mean_abs_dz_m']:.3f} m; "
        f"ratio {report['ratio_dxy']:.3f} / {report['ratio_dz']:.3f}"
    )
    if pedestrians and report["pedestrians"]["n_measurements"]:
        q = report["pedestrians"]
        typer.echo(
            f"pedestrian footpoints ({q['n_measurements']}): |dXY| {q['mean_abs_dxy_m']:.3f} m, "
            f"|dZ| {q['mean_abs_dz_m']:.3f} m; ratio {q['ratio_dxy']:.3f} / {q['ratio_dz']:.3f}"
        )
    typer.echo(f"wrote {out}")
