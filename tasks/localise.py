"""Stages ``localise`` and ``fence`` as Prefect tasks: targets (cached by content), fence, tables.

``localise`` writes its targets to files and persists only a small JSON document saying
where; ``fence`` and ``save-table`` results stay in memory (``persist_result=False``).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task

from damwatch import store
from damwatch.atomic import atomic_file, write_json_atomic
from damwatch.damconfig import FenceZone
from damwatch.fence.watch import watch
from damwatch.ingest.cameras import read_cameras
from damwatch.localise.detections import read_yolo_folder
from damwatch.localise.surface import Surface
from damwatch.localise.targets import localise_flight
from damwatch.params import FenceParams, IngestParams, LocaliseParams
from damwatch.sfm.priors import camera_guess
from damwatch.transform.io import read_transform, transform_covariance
from tasks.caching import RESULT_SERIALIZER, cache_key_ignoring, code_hash, task_cache_key, value_hash
from tasks.retry import RETRY_TRANSIENT

__all__ = ["fence_task", "localise_task", "localise_workdir", "save_table_task", "targets_producer"]


def localise_workdir(cache_root: Path, inputs: dict[str, Any]) -> Path:
    """The content-addressed folder of one flight's targets: its inputs' contents and this
    module's import closure (:func:`tasks.caching.code_hash`), as the task's cache key."""
    key = task_cache_key("localise", code_hash(__name__), inputs)
    return cache_root / f"localise-{key.rpartition('-')[2][:20]}"


@task(
    **RETRY_TRANSIENT,
    name="localise",
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def localise_task(
    images: Path,
    labels: Path | None,
    transform_json: Path,
    surface_file: Path | None,
    ingest: IngestParams,
    params: LocaliseParams,
    dam: str,
    epoch: str,
    cache_root: str,
) -> dict[str, Any]:
    """Locate the flight's laser shots and detections; write them under ``cache_root``.

    ``cache_root`` is not part of the cache key (where the files go decides nothing in
    them): a cache hit returns the folder the first run wrote, wherever that is.

    Returns
    -------
    dict
        A JSON document: ``targets`` (path of the targets parquet,
        :data:`damwatch.localise.targets.TARGET_COLUMNS`), ``details`` (path of a JSON
        file: ``unlocated`` items with their reasons, ``no_laser_range`` images,
        ``put_aside`` label files and images with why), ``n_targets``, ``images_used``,
        ``crs`` (the transform's local SRS) and ``producer`` (:func:`targets_producer`).
    """
    table = read_cameras(images)
    transform, _, doc = read_transform(transform_json)
    sizes = {r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in table.records}
    detections, bad_labels = read_yolo_folder(labels, sizes) if labels is not None else ({}, {})
    surface = (
        Surface.read(
            surface_file, cell_m=params.surface_cell_m, fill_distance_m=params.surface_fill_distance_m
        )
        if surface_file is not None
        else None
    )
    sigma_z = surface.sigma_z_m if surface is not None and surface.sigma_z_m is not None else 0.0
    sigma_z = sigma_z if math.isfinite(sigma_z) else 0.0  # NaN: no DEM cell held 3 points
    result = localise_flight(
        table.records,
        transform,
        detections=detections,
        intrinsics_for=lambda m: camera_guess(m.image_source, m.width or 1, m.height or 1),
        surface=surface,
        params=params,
        lever_arm_m=ingest.lever_arm_m,
        surface_sigma_m=sigma_z,
        transform_cov_m2=transform_covariance(doc),
        dam=dam,
        epoch=epoch,
    )
    skipped = {s.path.name: s.reason for s in table.skipped}
    inputs = {
        "images": images,
        "labels": labels,
        "transform_json": transform_json,
        "surface_file": surface_file,
        "ingest": ingest,
        "params": params,
        "dam": dam,
        "epoch": epoch,
    }
    workdir = localise_workdir(Path(cache_root), inputs)
    targets_file, details_file = workdir / "targets.parquet", workdir / "details.json"
    with atomic_file(targets_file) as fh:
        result.targets.to_parquet(fh, index=False)
    details = {
        "unlocated": [{"image": u.image, "item": u.item, "reason": u.reason} for u in result.unlocated],
        "no_laser_range": list(result.no_range),
        "put_aside": bad_labels | skipped,
    }
    write_json_atomic(details, details_file)
    return {
        "targets": str(targets_file),
        "details": str(details_file),
        "n_targets": len(result.targets),
        "images_used": result.images_used,
        "crs": str(doc["crs"]["srs"]),
        "producer": targets_producer(doc, params, labels),
    }


@task(name="fence", persist_result=False)
def fence_task(
    epoch_targets: pd.DataFrame,
    all_targets: pd.DataFrame,
    zones: list[FenceZone],
    params: FenceParams,
    confidence: float,
) -> dict[str, pd.DataFrame]:
    """Alerts of this flight's targets; dwell records and hotspots over every flight's."""
    return watch(epoch_targets, all_targets, zones, params, confidence=confidence)


def targets_producer(transform_doc: dict[str, Any], params: LocaliseParams, labels: Path | None) -> str:
    """Short hash of what located the targets: the transform, the settings, the detections."""
    core = {k: transform_doc[k] for k in ("model", "crs", "parameters")}
    h = hashlib.sha256()
    for part in (value_hash(core), value_hash(params), value_hash(labels) if labels is not None else "-"):
        h.update(part.encode())
    return h.hexdigest()[:16]


@task(**RETRY_TRANSIENT, name="save-table", persist_result=False)
def save_table_task(
    rows: pd.DataFrame, tables: Path, table: str, *, dam: str, epoch: str, crs: str, producer: str
) -> Path:
    """Append rows of one of :data:`damwatch.store.TABLES` (without the key columns)."""
    own = [f.name for f in store.TABLES[table].fields]
    return store.append(
        tables, table, rows[own], dam=dam, epoch=epoch, crs=crs, frame="local", producer=producer
    )
