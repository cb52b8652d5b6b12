"""Stages ``localise`` and ``fence`` as Prefect tasks: targets (cached by content), fence, tables.

``localise`` is one task per image (:func:`flows.localise.localise_flow` fans it out over
a flight and gathers the targets table); its result is the image's rows as a small JSON
document. ``fence`` and ``save-table`` results stay in memory (``persist_result=False``).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task

from damwatch import store
from damwatch.camera import CameraError
from damwatch.damconfig import FenceZone
from damwatch.errors import ImageMetadataError, InputFileError
from damwatch.fence.watch import watch
from damwatch.ingest.dji import ImageRecord, read_dji_metadata
from damwatch.localise.detections import Detection, read_yolo_labels
from damwatch.localise.targets import ImageTargets, localise_image
from damwatch.params import FenceParams, IngestParams, LocaliseParams
from damwatch.sfm.priors import image_intrinsics
from damwatch.transform.io import read_transform, transform_covariance
from tasks.caching import RESULT_SERIALIZER, content_cache_key, value_hash
from tasks.retry import RETRY_TRANSIENT
from tasks.surface import surface_model

__all__ = ["fence_task", "localise_image_task", "save_table_task", "targets_producer"]


@task(
    **RETRY_TRANSIENT,
    name="localise",
    cache_key_fn=content_cache_key,
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def localise_image_task(
    image: Path,
    label: Path | None,
    transform_json: Path,
    surface_file: Path | None,
    ingest: IngestParams,
    params: LocaliseParams,
    dam: str,
    epoch: str,
) -> dict[str, Any]:
    """Locate one image's laser shot and detections (the fan-out unit: one task per image,
    cached by the contents of the image, its label file, the transform and the surface).

    Parameters
    ----------
    image
        The wide image (its DJI metadata give the pose and the laser range).
    label
        Its YOLO label file (with scores), or ``None`` for no detections.

    Returns
    -------
    dict
        :meth:`damwatch.localise.targets.ImageTargets.record`, with ``put_aside``: the
        image or its label file, when it could not be read, with why.
    """
    try:
        meta = read_dji_metadata(image)
    except ImageMetadataError as exc:
        return ImageTargets(image.name).record() | {"put_aside": {image.name: str(exc)}}
    put_aside: dict[str, str] = {}
    boxes: list[Detection] = []
    if label is not None:
        try:
            boxes = read_yolo_labels(label, meta.width or 0, meta.height or 0)
        except InputFileError as exc:
            put_aside[label.name] = str(exc)
    transform, _, doc = read_transform(transform_json)
    surface = None
    if surface_file is not None:
        surface = surface_model(
            surface_file, cell_m=params.surface_cell_m, fill_distance_m=params.surface_fill_distance_m
        )
    sigma_z = surface.sigma_z_m if surface is not None and surface.sigma_z_m is not None else 0.0
    sigma_z = sigma_z if math.isfinite(sigma_z) else 0.0  # NaN: no DEM cell held 3 points
    try:
        intrinsics = image_intrinsics(meta)
    except CameraError as exc:  # a zoom image whose focal length is unknown
        return ImageTargets(image.name).record() | {"put_aside": {image.name: f"{image}: {exc}"}}
    found = localise_image(
        ImageRecord(image, meta),
        transform,
        detections=boxes,
        intrinsics=intrinsics,
        surface=surface,
        params=params,
        lever_arm_m=ingest.lever_arm_m,
        surface_sigma_m=sigma_z,
        transform_cov_m2=transform_covariance(doc),
        dam=dam,
        epoch=epoch,
    )
    return found.record() | {"put_aside": put_aside}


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
    """Short hash of what located the targets: the transform, the settings, the detections
    (the label folder's contents)."""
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
