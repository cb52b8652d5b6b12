"""Flow ``localise``: a later flight's targets in the dam frame, and the electronic fence.

ingest (metadata) → detect (the trained detector over the images, unless label files
are given: :func:`flows.detect.detect_flow`) → localise (one task per image: its laser
shot and detections through the fitted transform, cached by content; run in threads or
on Dask workers) → targets table → fence (this flight's alerts; dwell records and
hotspots over every flight of the dam in the tables) → the files of
:class:`damwatch.dataset.LocaliseOutputs`::

    targets.csv, targets.geojson    one row per laser shot and located detection
    localise.json                   counts, and what could not be located and why
    alerts.csv, alerts.geojson      targets in (or maybe in) warn/alarm zones
    dwell.csv, dwell.geojson        places where people keep appearing
    hotspots.geojson                how often each 5 m cell was visited
    TABLES/targets, alerts, dwell   the parquet tables (by dam and epoch)
    detect/detect.json, detections.parquet    the detector's run (when it ran)
    TABLES/detections                the detections table
"""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
from prefect import flow, unmapped

from damwatch import store
from damwatch.damconfig import DamConfig, load_dam_config
from damwatch.dataset import EpochData, LocaliseOutputs, label_path
from damwatch.detect.summary import DetectSummary
from damwatch.fence.outputs import FenceCounts, save_fence
from damwatch.ingest.dji import list_dji_images
from damwatch.localise.outputs import save_summary, save_targets
from damwatch.localise.summary import DetectorRun, LocaliseSummary
from damwatch.localise.targets import ImageTargets, targets_table
from damwatch.params import IngestParams, LocaliseParams, Params
from damwatch.transform.io import read_transform
from flows.detect import detect_flow
from flows.runners import Gathered, gather, task_runner
from tasks.localise import fence_task, localise_image_task, save_table_task, targets_producer
from tasks.surface import surface_model

__all__ = ["localise_flow"]


@flow(name="localise-images", persist_result=False)
def _localise_images(
    images: list[Path],
    labels: list[Path | None],
    transform_json: Path,
    surface: Path | None,
    ingest: IngestParams,
    params: LocaliseParams,
    dam: str,
    epoch: str,
) -> Gathered:
    """One ``localise`` task per image, run by the flow's task runner (threads, or Dask)."""
    futures = localise_image_task.map(
        images, labels, *(unmapped(a) for a in (transform_json, surface, ingest, params, dam, epoch))
    )
    return gather(futures, "localise")


def _label_file(labels: Path | None, image: Path) -> Path | None:
    """The image's label file in ``labels``, where there is one."""
    if labels is None:
        return None
    label = label_path(labels, image)
    return label if label.is_file() else None


def _detector_run(detected: DetectSummary | None) -> DetectorRun | None:
    """The detector's pass as the localise summary records it (``None``: it did not run)."""
    if detected is None:
        return None
    return DetectorRun(
        detected.model, detected.images, detected.detections, detected.skipped, detected.seconds_per_image
    )


def _fence(
    targets: pd.DataFrame,
    cfg: DamConfig,
    p: Params,
    outputs: LocaliseOutputs,
    tables: Path,
    epoch: str,
    crs: str,
    producer: str,
) -> FenceCounts | None:
    """This flight's alerts, and the dwell records and hotspots over every flight of the dam
    in ``tables`` (saved; the table rows stamped with ``crs`` and ``producer``); ``None``: no zones."""
    if not cfg.fence_zones:
        return None
    every = store.read(tables, "targets", dam=cfg.name, newest_only=True)
    fenced = fence_task(targets, every, list(cfg.fence_zones), p.fence, p.localise.confidence)
    for name in ("alerts", "dwell"):
        save_table_task(fenced[name], tables, name, dam=cfg.name, epoch=epoch, crs=crs, producer=producer)
    return save_fence(outputs, fenced)


@flow(name="localise", persist_result=False)
def localise_flow(
    epoch: Path,
    dam_config: Path,
    transform_json: Path,
    out: Path,
    params: Params | None = None,
    labels: Path | None = None,
    surface: Path | None = None,
    tables: Path | None = None,
    detector: bool = True,
    weights: Path | None = None,
    dask: str | None = None,
) -> LocaliseSummary:
    """Locate one flight's targets and run the fence over the dam's flights.

    Parameters
    ----------
    epoch
        The epoch folder (``rgb/`` inside, or the images themselves).
    dam_config
        ``dam.yaml``: its name and fence zones.
    transform_json
        The fitted transform (``transform.json`` of the sfm flow).
    out
        Output folder.
    params
        Every section (defaults when ``None``).
    labels
        Folder of YOLO label files to locate instead of the detector's (the twin's true
        ``EPOCH/labels``, say, for scoring).
    detector, weights
        Without ``labels``: run the detector (``weights``, default
        ``detect.predict.weights``) over the images and locate what it finds; with
        ``detector=False``, only the laser shots.
    dask
        Where the per-image ``detect`` and ``localise`` tasks run
        (:func:`flows.runners.task_runner`).
    surface
        Surface model (a laser scan, an SfM cloud or a mesh); ``EPOCH/scan/scan.ply``
        where it exists, else none (then only near-nadir laser shots' detections).
    tables
        Parquet tables root (``out/tables`` by default).
    """
    t0 = time.perf_counter()
    p = params or Params()
    cfg = load_dam_config(dam_config)
    flight = EpochData(epoch)
    images = flight.images()
    surface = surface if surface is not None else flight.scan_if_any()
    outputs = LocaliseOutputs(out)
    tables = tables or outputs.tables
    out.mkdir(parents=True, exist_ok=True)
    epoch_id = flight.id
    detected = None
    if labels is None and detector:
        detected = detect_flow(
            images, outputs.detect, p, dam=cfg.name, epoch=epoch_id, tables=tables, weights=weights, dask=dask
        )
        labels = Path(detected.labels)
    _, _, transform_doc = read_transform(transform_json)  # a bad transform or surface fails here, once
    if surface is not None:
        surface_model(
            surface, cell_m=p.localise.surface_cell_m, fill_distance_m=p.localise.surface_fill_distance_m
        )
    files, unlisted = list_dji_images(images)
    label_files = [_label_file(labels, f) for f in files]
    run_images = _localise_images.with_options(task_runner=task_runner(dask))
    found = run_images(files, label_files, transform_json, surface, p.ingest, p.localise, cfg.name, epoch_id)
    located = targets_table([ImageTargets.from_record(doc) for doc in found.results], p.localise.confidence)
    put_aside = {s.path.name: s.reason for s in unlisted}
    for doc in found.results:
        put_aside |= doc["put_aside"]
    targets = located.targets
    save_targets(outputs, targets)
    crs = str(transform_doc["crs"]["srs"])
    producer = targets_producer(transform_doc, p.localise, labels)
    save_table_task(targets, tables, "targets", dam=cfg.name, epoch=epoch_id, crs=crs, producer=producer)
    summary = LocaliseSummary.of_flight(
        located, labels=None if labels is None else str(labels), detect=_detector_run(detected),
        images=len(files), epoch=epoch_id, transform=str(transform_json),
        surface=None if surface is None else str(surface), put_aside=put_aside, cached=found.cached,
        task_runner=dask or "threads", provenance=p.provenance(),
        fence=_fence(targets, cfg, p, outputs, tables, epoch_id, crs, producer),
        seconds=round(time.perf_counter() - t0, 2),
    )  # fmt: skip
    save_summary(outputs, summary)
    return summary
