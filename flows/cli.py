"""The ``damwatch`` command line.

User mistakes (a bad file, a degenerate point set, a typo in a config) end with one
line on stderr, ``damwatch: error: …``, and exit status 1; usage errors with status 2.
No traceback is shown for them. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from damwatch.dataset import LOG_NAME, LocaliseOutputs, SfmOutputs
from damwatch.errors import DamwatchError
from damwatch.run_summary import stage_rows

app = typer.Typer(
    name="damwatch",
    help="UAV monitoring of small reservoir dams: positions in the dam's own coordinate system.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)
transform_app = typer.Typer(
    help="Fit, apply and report the WGS-84 → local-dam transformation.", no_args_is_help=True
)
flow_app = typer.Typer(help="Run damwatch's Prefect flows.", no_args_is_help=True)
app.add_typer(transform_app, name="transform")
app.add_typer(flow_app, name="flow")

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
def _long_run(log_file: Path | None, verbose: bool, *, prefect: bool = True) -> Iterator[Any]:
    """Progress on the terminal, the full log in ``log_file``, a Prefect server ready."""
    from flows.console import run_console
    from flows.prefect_server import prefect_server

    with run_console(log_file, verbose=verbose) as run:
        if not prefect:
            yield run
            return
        with prefect_server(say=run.console.print):
            yield run


def _params(path: Path | None) -> Any:
    from damwatch.params import load_params

    if path is None and Path("params.yaml").is_file():
        path = Path("params.yaml")
    return load_params(path)


def _weights(weights: Path | None, params: Any) -> Path:
    from damwatch.detect.weights import resolve_weights

    return resolve_weights(weights if weights is not None else params.detect.predict.weights)


def _with_options(section: Any, **options: Any) -> Any:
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


def _projection_spec(dam: Path | None, crs: str | None) -> Any:
    from damwatch.damconfig import load_dam_config

    if (dam is None) == (crs is None):
        raise typer.BadParameter("give exactly one of --dam dam.yaml or --crs CRS")
    return load_dam_config(dam).projection_spec if dam is not None else crs


# ============================================================================ transform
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

    spec = _projection_spec(dam, crs)
    tp = _with_options(
        _params(params_file).transform, model=model, height_order=height_order, equal_scales=equal_scales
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

    params = _params(params_file)
    with _long_run(out.parent / LOG_NAME, verbose):
        res = fit_transform_flow(dam, pairs, out, tables, params.transform, epoch, params.source)
    typer.echo(f"{'cache hit' if res['cached'] else 'fitted'}: {res['transform']}; rows → {res['table']}")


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

    params = _params(params_file)
    log = SfmOutputs(out).log
    with _long_run(log, verbose):
        res = sfm_flow(epoch, dam, out, params, gcps=gcps, tables=tables, use_gcps=not no_gcps)
    for reason in res["skipped"]:
        typer.echo(f"skipped: {reason}", err=True)
    cached = " (cached)" if res["sfm_cached"] else ""
    typer.echo(f"{res['registered']} of {res['images']} images registered{cached}")
    typer.echo(f"registration → {res['registration']}")
    for key in ("transform", "transform_gcp"):
        if key in res:
            typer.echo(f"{key.replace('_', ' ')} → {res[key]}")
    if res.get("prior_warning"):
        typer.echo(f"warning: {res['prior_warning']}")
    for note in res["notes"]:
        typer.echo(f"note: {note}")
    typer.echo(f"full log → {log}")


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
    params = _params(params_file)
    model = _weights(weights, params) if labels is None else None  # a missing model: before the flow
    log = LocaliseOutputs(out).log
    with _long_run(log, verbose):
        res = localise_flow(
            epoch, dam, transform, out, params, labels=labels, surface=surface, tables=tables, weights=model,
            dask=dask,
        )  # fmt: skip
    if "detect" in res:
        d = res["detect"]
        typer.echo(
            f"detector {d['model']}: {d['detections']} people in {d['images']} images, "
            f"{d['seconds_per_image']:.2f} s an image"
        )
        for name, reason in d["skipped"].items():
            typer.echo(f"not searched: {name}: {reason}", err=True)
    for u in res["unlocated"]:
        typer.echo(f"not located: {u['image']} {u['item']}: {u['reason']}", err=True)
    for name, reason in res["put_aside"].items():
        typer.echo(f"skipped: {name}: {reason}", err=True)
    if res["no_laser_range"]:
        typer.echo(
            f"no laser range (LRFTargetDistance) in {len(res['no_laser_range'])} images: "
            "only their detections are located (see localise.json)",
            err=True,
        )
    methods = ", ".join(f"{n} {m}" for m, n in sorted(res["by_method"].items()))
    typer.echo(f"{res['targets']} targets ({methods or 'none'}) from {res['images_used']} images → {out}")
    if "fence" in res:
        f = res["fence"]
        typer.echo(
            f"fence: {f['alerts']} alerts, {f['dwell_records']} dwell records, "
            f"{f['hotspot_cells']} hotspot cells"
        )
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
    from damwatch.fence.tables import read_targets_csv, select_flight
    from damwatch.fence.watch import watch
    from flows.localise import write_fence_outputs

    params = _params(params_file)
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
    counts = write_fence_outputs(fenced, LocaliseOutputs(out))
    typer.echo(
        f"{counts['alerts']} alerts, {counts['dwell_records']} dwell records, "
        f"{counts['hotspot_cells']} hotspot cells → {out}"
    )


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

    params = _params(params_file)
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


@app.command("synth")
def synth(
    out: Annotated[Path, typer.Option("--out", help="Folder to write.")],
    mode: Annotated[
        str,
        typer.Option(
            "--mode",
            help="twin (a dam with flights and truth), detector (YOLO training images) or pairs "
            "(control pairs from a known transform).",
        ),
    ] = "twin",
    dam: Annotated[str | None, typer.Option("--dam", help="Dam preset: case1 or case2 (synth.dam).")] = None,
    profile: Annotated[
        str | None, typer.Option("--profile", help="tiny, small or full (synth.profile).")
    ] = None,
    image_width: Annotated[
        int | None,
        typer.Option("--image-width", help="RGB width, px, of the profile's flight (synth.image_width)."),
    ] = None,
    epochs: Annotated[int | None, typer.Option("--epochs", help="Number of epochs (synth.epochs).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Overrides synth.seed.")] = None,
    images: Annotated[int, typer.Option("--images", help="detector mode: number of images.")] = 200,
    imgsz: Annotated[int, typer.Option("--imgsz", help="detector mode: image size, pixels.")] = 640,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress display.")] = False,
    verbose: VerboseOpt = False,
    params_file: ParamsOpt = None,
) -> None:
    """Make synthetic inputs with known truth (the digital twin)."""
    options = {"dam": dam, "profile": profile, "image_width": image_width, "epochs": epochs, "seed": seed}
    sp = _with_options(_params(params_file).synth, **options)
    log = typer.echo if verbose else None
    if mode == "twin":
        from damwatch.synth.twin import write_twin

        if quiet:
            summary = write_twin(out, sp, log=log)
        else:
            with _long_run(None, verbose, prefect=False):
                summary = write_twin(out, sp, log=log)
        typer.echo(
            f"twin {sp.dam}/{sp.profile} seed {sp.seed}: {len(summary['epochs'])} epoch(s) × "
            f"{summary['images_per_epoch']} images, {summary['people_boxes']} person boxes, "
            f"{summary['seconds_total']:.1f} s → {out}"
        )
    elif mode == "detector":
        from damwatch.synth.detector import write_detector_dataset

        summary = write_detector_dataset(out, n_images=images, imgsz=imgsz, seed=sp.seed, dam=sp.dam, log=log)
        typer.echo(f"detector dataset: {images} images of {imgsz} px → {out}")
    elif mode == "pairs":
        from damwatch.synth.write import write_pairs_dataset

        for path in write_pairs_dataset(out, sp):
            typer.echo(f"wrote {path}")
    else:
        raise typer.BadParameter(
            f"unknown mode {mode!r}; available: twin, detector, pairs", param_hint="--mode"
        )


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
    params = _params(params_file)
    log = CompareOutputs(out).log
    with _long_run(log, verbose):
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
    if epochs is not None:
        m = res["m3c2"]
        typer.echo(
            f"M3C2 {epochs[0]} → {epochs[1]}: {m['n_points']} core points, "
            f"median {100 * (m['median_m'] or 0):+.1f} cm, "
            f"{100 * (m['share_significant'] or 0):.1f} % beyond the level of detection"
        )
        for a in res["areas"]:
            typer.echo(
                f"  change {a['id']}: {a['area_m2']:.0f} m² on the {a['region'].replace('_', ' ')}, "
                f"mean {100 * a['mean_m']:+.1f} cm (LoD {100 * a['median_lod_m']:.1f} cm)"
            )
        if not res["areas"]:
            typer.echo("  no significant change")
        for warning in res["warnings"]:
            typer.echo(f"warning: {warning}")
    else:
        for stage, s in res["stages"].items():
            typer.echo(
                f"{stage}: {s['n_points']} points, signed median {100 * (s['median_m'] or 0):+.1f} cm, "
                f"RMS {100 * (s['rms_m'] or 0):.1f} cm, "
                f"{100 * (s['share_within_0.10_m'] or 0):.0f} % within 10 cm"
            )
        for warning in res["warnings"]:
            typer.echo(f"warning: {warning}")
    typer.echo(f"compare → {res['summary']}")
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

    params = _params(params_file)
    outputs = DemoOutputs(out)
    with _long_run(outputs.log, verbose):
        lines = run_demo(outputs, params)
    typer.echo("\n".join(lines))
    typer.echo(f"outputs in {out}; full log → {outputs.log}")


# ============================================================================ thermal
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
    params = _params(params_file)
    log = ThermalOutputs(out).log
    with _long_run(log, verbose):
        res = thermal_detect_flow(
            epoch, dam, transform, out, params, surface=surface, tables=tables, dask=dask
        )
    sdk = res["dji_sdk"]
    if sdk["sha256"] is not None:
        typer.echo(
            f"DJI Thermal SDK: {sdk['library']} (sha256 {sdk['sha256'][:16]}…, named by {sdk['named_by']})"
        )
    for name, reason in {**res["unreadable"], **res["unposed"]}.items():
        typer.echo(f"skipped: {name}: {reason}", err=True)
    by = ", ".join(f"{n} {s}" for s, n in sorted(res["by_status"].items()))
    typer.echo(
        f"{res['anomalies']} anomalies ({by or 'none'}) from {res['images_used']} thermal images, "
        f"{res['seconds_per_image'] or 0:.2f} s an image → {out}"
    )
    typer.echo(f"full log → {log}")
    if res["status"] == "partial":
        n, bad = res["images"], len(res["unreadable"])
        raise DamwatchError(
            f"partial: {bad} of {n} thermal images could not be read (see above); "
            "the anomalies cover the others only"
        )


# ============================================================================ detect
detect_app = typer.Typer(
    help="The pedestrian detector: data, K-fold, training, scoring, detection, export.",
    no_args_is_help=True,
)
app.add_typer(detect_app, name="detect")

DataOpt = Annotated[
    list[Path],
    typer.Option(
        "--data",
        help="Dataset: a YOLO folder (data.yaml), a COCO JSON (or a folder with annotations/*.json) "
        "or a VisDrone-DET folder; repeat to combine.",
    ),
]
SlicedOpt = Annotated[
    bool | None,
    typer.Option("--sliced/--whole", help="Tiles of the model's input size, or the whole image letterboxed."),
]


def _existing(paths: list[Path], what: str) -> list[Path]:
    for path in paths:
        if not path.exists():
            raise DamwatchError(f"{path}: no such file or folder ({what})")
    return paths


@detect_app.command("data")
def detect_data(
    out: Annotated[Path, typer.Option("--out", help="Folder: OUT/train, OUT/val and OUT/test.")],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Render the twin's detector dataset: training images, and validation and test sets from other seeds."""
    from damwatch.synth.detector import write_detector_dataset

    params = _params(params_file)
    d, size = params.detect.data, params.detect.imgsz
    with _long_run(None, verbose, prefect=False):
        made = {
            name: write_detector_dataset(
                out / name, n_images=n, imgsz=size, seed=seed, dam=d.dam, val_fraction=vf
            )
            for name, n, seed, vf in (
                ("train", d.images, d.seed, 0.2),
                ("val", d.val_images, d.val_seed, 0.0),
                ("test", d.test_images, d.test_seed, 0.0),
            )
        }
    for name, s in made.items():
        typer.echo(
            f"{name}: {s['n_images']} images of {size} px, {s['people_labelled']} people, "
            f"{s['seconds_total']:.0f} s → {out / name}"
        )


@detect_app.command("kfold")
def detect_kfold(
    data: DataOpt,
    out: Annotated[Path, typer.Option("--out", help="Models folder (OUT/kfold/ is written).")],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """K-fold cross-validation: folds grouped by scene, one model per fold, mean ± std."""
    from damwatch.dataset import DetectorModels
    from flows.detect import kfold_flow

    params = _params(params_file)
    models = DetectorModels(out)
    with _long_run(models.log, verbose):
        res = kfold_flow(_existing(data, "--data"), out, params)
    for row in res["folds"]:
        typer.echo(
            f"fold {row['fold']}: {row['n_train']} train / {row['n_validate']} validate images, "
            f"mAP50 {row['map50']:.3f}, F1 {row['f1']:.3f}"
        )
    s = res["summary"]
    typer.echo(
        "mean ± std: "
        + ", ".join(
            f"{k} {s[k]['mean']:.3f} ± {s[k]['std'] or 0:.3f}"
            for k in ("map50", "map50_95", "f1")
            if s[k]["n"]
        )
    )
    typer.echo(f"→ {models.kfold}; full log → {models.log}")


@detect_app.command("train")
def detect_train(
    data: DataOpt,
    out: Annotated[
        Path, typer.Option("--out", help="Models folder: OUT/detector.safetensors and its record.")
    ],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
    val: Annotated[
        list[Path] | None,
        typer.Option(
            "--val", help="Dataset scored after every epoch (the validation curve); repeat to combine."
        ),
    ] = None,
) -> None:
    """Train the detector (detect.variant, scale, box_loss, imgsz, epochs …) on every image.

    A killed run, started again, resumes from its last finished epoch to the same weights.
    """
    from damwatch.dataset import DetectorModels
    from flows.detect import train_flow

    params = _params(params_file)
    models = DetectorModels(out)
    with _long_run(models.log, verbose):
        res = train_flow(_existing(data, "--data"), out, params, val=_existing(val or [], "--val") or None)
    typer.echo(
        f"{params.detect.variant}-{params.detect.scale} ({params.detect.box_loss}) on "
        f"{res['n_images']} images, {res['epochs']} epochs, final loss {res['final_loss']:.3f} "
        f"→ {res['weights']}"
    )


@detect_app.command("evaluate")
def detect_evaluate(
    data: DataOpt,
    out: Annotated[
        Path, typer.Option("--out", help="Scores (JSON); the PR curve beside it (OUT_pr.png/.svg).")
    ],
    weights: WeightsOpt = None,
    split: Annotated[
        str | None, typer.Option("--split", help="A YOLO dataset's split (default: all).")
    ] = None,
    sliced: SlicedOpt = False,
    params_file: ParamsOpt = None,
) -> None:
    """Score a model on labelled images: P, R, F1, mAP50, mAP50-95, AP by person size."""
    from damwatch.atomic import write_json_atomic
    from damwatch.detect.evaluate import evaluate_weights, plot_pr_curve
    from damwatch.detect.sources import read_dataset

    params = _params(params_file)
    path = _weights(weights, params)
    dataset = read_dataset(_existing(data, "--data"), split=split)
    with _long_run(None, False, prefect=False):
        ev, scores = evaluate_weights(path, dataset.items, params.detect.predict, sliced=bool(sliced))
    for f, reason in [*dataset.skipped, *ev.skipped.items()]:
        typer.echo(f"skipped: {f}: {reason}", err=True)
    doc = scores | {
        "weights": str(weights or params.detect.predict.weights),
        "data": [str(d) for d in data],
        "skipped": len(dataset.skipped) + len(ev.skipped),
    }
    write_json_atomic(doc, out)
    stem = out.with_name(out.stem + "_pr")
    plot_pr_curve(
        ev.result,
        stem,
        title=f"{doc['variant']}-{doc['scale']} on {', '.join(d.name for d in data)}",
    )
    r = ev.result
    typer.echo(
        f"{r.n_images} images, {r.n_boxes} people: P {r.precision:.3f} R {r.recall:.3f} F1 {r.f1:.3f} "
        f"(score ≥ {r.conf_threshold:.2f}), mAP50 {r.map50:.3f}, mAP50-95 {r.map50_95:.3f}; "
        f"AP50 tiny {r.ap50_tiny:.3f} small {r.ap50_small:.3f} large {r.ap50_large:.3f} → {out}"
    )


@detect_app.command("predict")
def detect_predict(
    images: Annotated[Path, typer.Option("--images", help="Folder of images.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: OUT/labels/, OUT/detections.parquet.")],
    weights: WeightsOpt = None,
    sliced: SlicedOpt = None,
    params_file: ParamsOpt = None,
) -> None:
    """Detect people in a folder of images: YOLO labels with scores and a parquet table."""
    import time

    from damwatch.dataset import DetectOutputs
    from damwatch.detect.backend import load_detector
    from damwatch.detect.infer import predict_folder
    from flows.detect import record_detections

    if not images.is_dir():
        raise DamwatchError(f"{images}: no such folder (--images)")
    params = _params(params_file)
    p = params.detect.predict
    p = _with_options(p, sliced=sliced)
    path = _weights(weights, params)
    detector = load_detector(path, p, threads=os.cpu_count() or 1)
    imgsz = detector.imgsz
    outputs = DetectOutputs(out)
    t0 = time.perf_counter()
    with _long_run(None, False, prefect=False):
        done = predict_folder(
            images,
            outputs.labels,
            detector.predictor,
            imgsz=imgsz,
            sliced=p.sliced,
            tile=p.tile or imgsz,
            overlap_ratio=p.overlap,
            full_frame=p.full_frame,
        )
    seconds = time.perf_counter() - t0
    frame, _ = record_detections(
        outputs, done.detections, done.sizes, done.skipped, path, seconds, p, params.provenance()
    )
    for name, reason in done.skipped.items():
        typer.echo(f"skipped: {name}: {reason}", err=True)
    per_image = seconds / max(len(done.detections), 1)
    typer.echo(
        f"{len(frame)} detections in {len(done.detections)} images "
        f"({'sliced' if p.sliced else 'whole'}, {per_image:.2f} s an image) → {out}"
    )
    if not done.detections and done.skipped:
        raise DamwatchError(f"{images}: no image could be read")


@detect_app.command("ablate")
def detect_ablate(
    data: DataOpt,
    test: Annotated[
        list[Path], typer.Option("--test", help="Test set (formats as --data); repeat to combine.")
    ],
    out: Annotated[Path, typer.Option("--out", help="The comparison (JSON).")],
    config: Annotated[
        list[str] | None,
        typer.Option(
            "--config",
            help="VARIANT:BOX_LOSS to train (repeatable; default the paper's four: "
            "yolov8:ciou yolov8-p2:ciou dam:ciou dam:wiou3).",
        ),
    ] = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Train chosen variants on the same data and budget; score them on one test set (Tables 2/4)."""
    from flows.detect import ablation_flow

    chosen = config or ["yolov8:ciou", "yolov8-p2:ciou", "dam:ciou", "dam:wiou3"]
    configs = []
    for c in chosen:
        variant, _, loss = c.partition(":")
        if variant not in ("yolov8", "yolov8-p2", "dam") or loss not in ("ciou", "wiou3"):
            raise typer.BadParameter(
                f"{c!r}: VARIANT:BOX_LOSS, VARIANT yolov8|yolov8-p2|dam, BOX_LOSS ciou|wiou3",
                param_hint="--config",
            )
        configs.append((variant, loss))
    params = _params(params_file)
    with _long_run(out.with_suffix(".log"), verbose):
        doc = ablation_flow(_existing(data, "--data"), _existing(test, "--test"), configs, out, params)
    for r in doc["rows"]:
        typer.echo(
            f"{r['variant']:<10} {r['box_loss']:<6} mAP50 {r['map50']:.3f} ({r['map50_minus_first']:+.3f}) "
            f"mAP50-95 {r['map50_95']:.3f} F1 {r['f1']:.3f} AP50 tiny {r['ap50_tiny'] or 0:.3f} "
            f"small {r['ap50_small'] or 0:.3f}, {r['seconds']:.0f} s"
        )
    typer.echo(f"→ {out}")


@detect_app.command("export")
def detect_export(
    out: Annotated[Path, typer.Option("--out", help="ONNX file to write (its JSON sidecar beside it).")],
    weights: WeightsOpt = None,
    params_file: ParamsOpt = None,
) -> None:
    """Export a model to ONNX (raw predictions before NMS) and check it against torch."""
    from damwatch.detect.export import export_onnx

    params = _params(params_file)
    res = export_onnx(_weights(weights, params), out)
    typer.echo(f"{res.onnx} (max |onnxruntime − torch| {res.max_abs_diff:.2e})")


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
    params = _params(params_file)
    log = TrendOutputs(out).log
    with _long_run(log, verbose):
        res = seepage_trend(dam, tables, out, params)
    classes = ", ".join(f"{n} {c}" for c, n in res["last_epoch_classes"].items() if n)
    typer.echo(
        f"{res['tracks']} anomalies over {len(res['epochs'])} epochs; last epoch: {classes or 'none'} → {out}"
    )
    typer.echo(f"full log → {log}")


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
    params = _params(params_file)
    epochs = [epoch] if epoch is not None else pending_epochs(dam_file, results)
    if not epochs:
        typer.echo(f"dam {cfg.name}: every flight is inspected already ({results})")
        return
    outputs = InspectionOutputs(results, cfg.name)
    partial = []
    with _long_run(outputs.log, verbose):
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
    import os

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


class _NoTracebackForUserErrors(logging.Filter):
    """Prefect logs a failed run's traceback; for a damwatch error (a user mistake) the
    one-line message says all, so its traceback is left out. Other exceptions keep theirs."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, DamwatchError):
            record.exc_info = None
            record.exc_text = None
        return True


def _quiet_user_errors() -> None:
    import prefect  # noqa: F401  (its logging is configured on import; the filters go on top)

    for name in ("prefect.task_runs", "prefect.flow_runs"):
        logging.getLogger(name).addFilter(_NoTracebackForUserErrors())
    # Prefect's background workers (named by their class) warn "Still processing items"
    # while they drain their queues at exit on a busy machine: housekeeping, not news for
    # the user, and it would follow a one-line error. Their errors still show.
    for name in ("EventsWorker", "APILogWorker"):
        logging.getLogger(name).setLevel(logging.ERROR)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI, turning damwatch errors into one line and exit 1."""
    from flows.prefect_server import configure_prefect

    configure_prefect()
    _quiet_user_errors()
    try:
        app(args=argv, prog_name="damwatch", standalone_mode=False)
    except DamwatchError as exc:
        typer.echo(f"damwatch: error: {' '.join(str(exc).split())}", err=True)
        sys.exit(1)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("damwatch: aborted", err=True)
        sys.exit(130)
    except typer.TyperException as exc:  # usage errors: typer's own message, exit 2
        show = getattr(exc, "show", None)
        if callable(show):
            show()
        else:
            typer.echo(f"damwatch: {exc}", err=True)
        sys.exit(int(getattr(exc, "exit_code", 2)))


if __name__ == "__main__":
    main()
