"""Stage ``thermal-detect`` as a Prefect task: one thermal image's cold regions on the dam
(cached by content).

The task reads one thermal image and its wide capture's metadata, poses the thermal
camera through the fitted transform, applies the criterion and places the regions on the
surface; it returns them as a small JSON document. :func:`flows.thermal.thermal_detect_flow`
fans it out over a flight's images and fuses the regions into anomalies.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from prefect import task
from shapely.geometry import mapping

from damwatch.damconfig import DamConfig
from damwatch.errors import ImageMetadataError
from damwatch.fence.geojson import plain_json
from damwatch.ingest.dji import ImageRecord, read_dji_metadata
from damwatch.params import IngestParams, LocaliseParams, ThermalParams
from damwatch.thermal.camera import ThermalCamera
from damwatch.thermal.flight import pose_thermal_images
from damwatch.thermal.fuse import detect_image
from damwatch.thermal.place import Zones
from damwatch.thermal.read import ThermalError, read_thermal
from damwatch.transform.io import read_transform
from tasks.caching import RESULT_SERIALIZER, content_cache_key, value_hash
from tasks.retry import RETRY_TRANSIENT
from tasks.surface import surface_model

__all__ = ["thermal_image_task", "thermal_producer"]


def thermal_producer(transform_doc: dict[str, Any], params: ThermalParams, surface_file: Path) -> str:
    """Short hash of what made the anomalies: the transform, the settings, the surface."""
    core = {k: transform_doc[k] for k in ("model", "crs", "parameters")}
    h = hashlib.sha256()
    for part in (value_hash(core), value_hash(params), value_hash(surface_file)):
        h.update(part.encode())
    return h.hexdigest()[:16]


@task(
    **RETRY_TRANSIENT,
    name="thermal-detect",
    cache_key_fn=content_cache_key,
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def thermal_image_task(
    thermal: Path,
    wide: Path | None,
    transform_json: Path,
    surface_file: Path,
    dam: DamConfig,
    ingest: IngestParams,
    localise: LocaliseParams,
    params: ThermalParams,
    dji_sdk: dict[str, Any],
) -> dict[str, Any]:
    """Find one thermal image's cold regions and place them on the dam (the fan-out unit:
    one task per image, cached by the contents of both images, the transform and the
    surface, and the settings).

    Parameters
    ----------
    thermal
        The radiometric image.
    wide
        The wide image of the same capture (its DJI metadata pose the thermal camera), or
        ``None`` when the flight has none.
    dji_sdk
        The DJI Thermal SDK in use (:func:`damwatch.thermal.read.dji_sdk_in_use`): not read
        here, but part of the cache key, so that an R-JPEG skipped for want of the SDK is
        read once the SDK is set (or another SDK version is).

    Returns
    -------
    dict
        ``image``, and either ``regions`` (:meth:`damwatch.thermal.place.PlacedRegion.record`
        each), ``figures`` (:attr:`damwatch.thermal.fuse.ImageSeepage.figures`), ``coverage``
        (its plan coverage as GeoJSON, or ``None``) and ``measurement`` (the image's
        radiometric parameters), or ``unreadable`` or ``unposed`` with why.
    """
    try:
        image = read_thermal(thermal, params)
    except ThermalError as exc:
        return {"image": thermal.name, "unreadable": str(exc)}
    records = []
    if wide is not None:
        try:
            records.append(ImageRecord(wide, read_dji_metadata(wide)))
        except ImageMetadataError as exc:
            return {"image": thermal.name, "unposed": str(exc)}
    transform, _, _ = read_transform(transform_json)
    posed = pose_thermal_images(
        [image],
        records,
        transform,
        ThermalCamera.from_params(params.camera),
        lever_arm_m=ingest.lever_arm_m,
        gnss_sigma_m=(localise.gnss_horizontal_m, localise.gnss_vertical_m),
    )
    if not posed.views:
        return {"image": thermal.name, "unposed": posed.unposed[thermal.name]}
    surface = surface_model(
        surface_file, cell_m=localise.surface_cell_m, fill_distance_m=localise.surface_fill_distance_m
    )
    seen = detect_image(posed.views[0], surface, params, Zones.from_config(dam))
    return {
        "image": thermal.name,
        "regions": [r.record() for r in seen.regions],
        "figures": plain_json(seen.figures),
        "coverage": None if seen.coverage is None else mapping(seen.coverage),
        "measurement": plain_json(image.record()),
    }
