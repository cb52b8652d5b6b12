"""Stage ``thermal-detect`` as a Prefect task: one flight's seepage anomalies (cached by content).

The task reads the flight's thermal images and wide images' metadata, poses each thermal
image through the fitted transform, applies the criterion, places and fuses the regions,
writes its anomalies and regions (parquet) and details (JSON) into a content-addressed
folder under ``cache_root`` and returns a small JSON document saying where.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task

from damwatch.atomic import atomic_file
from damwatch.damconfig import DamConfig
from damwatch.ingest.cameras import read_cameras
from damwatch.localise.surface import Surface
from damwatch.params import IngestParams, LocaliseParams, ThermalParams
from damwatch.thermal.camera import ThermalCamera
from damwatch.thermal.flight import pose_thermal_images
from damwatch.thermal.fuse import anomalies_frame, detect_flight, regions_frame
from damwatch.thermal.place import Zones
from damwatch.thermal.read import read_thermal_folder
from damwatch.transform.io import read_transform
from tasks.caching import RESULT_SERIALIZER, cache_key_ignoring, code_hash, task_cache_key, value_hash
from tasks.retry import RETRY_TRANSIENT

__all__ = ["read_anomalies", "thermal_detect_task", "thermal_producer", "thermal_workdir", "write_json"]


def thermal_workdir(cache_root: Path, inputs: dict[str, Any]) -> Path:
    """The content-addressed folder of one flight's anomalies (its inputs and this module's code)."""
    key = task_cache_key("thermal-detect", code_hash(__name__), inputs)
    return cache_root / f"thermal-{key.rpartition('-')[2][:20]}"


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
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def thermal_detect_task(
    thermal: Path,
    images: Path,
    transform_json: Path,
    surface_file: Path,
    dam: DamConfig,
    ingest: IngestParams,
    localise: LocaliseParams,
    params: ThermalParams,
    epoch: str,
    cache_root: str,
) -> dict[str, Any]:
    """Find one flight's seepage anomalies; write them under ``cache_root``.

    Returns
    -------
    dict
        ``anomalies`` and ``regions`` (parquet paths), ``details`` (JSON path: per-image
        counts and seconds, what could not be read or posed), ``n_anomalies``,
        ``n_alarms``, ``images_used``, ``crs``, ``producer``.
    """
    t0 = time.perf_counter()
    folder = read_thermal_folder(thermal, params)
    table = read_cameras(images)
    transform, _, doc = read_transform(transform_json)
    surface = Surface.read(
        surface_file, cell_m=localise.surface_cell_m, fill_distance_m=localise.surface_fill_distance_m
    )
    posed = pose_thermal_images(
        folder.images,
        table.records,
        transform,
        ThermalCamera.from_params(params.camera),
        lever_arm_m=ingest.lever_arm_m,
        gnss_sigma_m=(localise.gnss_horizontal_m, localise.gnss_vertical_m),
    )
    t_read = time.perf_counter() - t0
    flight = detect_flight(posed.views, surface, params, Zones.from_config(dam), total=len(posed.views))
    inputs = {
        "thermal": thermal,
        "images": images,
        "transform_json": transform_json,
        "surface_file": surface_file,
        "dam": dam,
        "ingest": ingest,
        "localise": localise,
        "params": params,
        "epoch": epoch,
    }
    workdir = thermal_workdir(Path(cache_root), inputs)
    anomalies = anomalies_frame(flight.anomalies)
    regions = regions_frame(flight.regions)
    files = {"anomalies": workdir / "anomalies.parquet", "regions": workdir / "regions.parquet"}
    for name, frame in (("anomalies", anomalies), ("regions", regions)):
        with atomic_file(files[name]) as fh:
            frame.to_parquet(fh, index=False)
    details = {
        "per_image": flight.per_image,
        "unreadable": {s.path.name: s.reason for s in folder.skipped},
        "unposed": posed.unposed,
        "measurement": [img.record() for img in folder.images],
        "seconds_reading": t_read,
    }
    details_file = workdir / "details.json"
    write_json(details, details_file)
    return {
        "anomalies": str(files["anomalies"]),
        "regions": str(files["regions"]),
        "details": str(details_file),
        "n_anomalies": len(anomalies),
        "n_alarms": int((anomalies["status"] == "alarm").sum()),
        "images_used": len(posed.views),
        "crs": str(doc["crs"]["srs"]),
        "producer": thermal_producer(doc, params, surface_file),
    }


def write_json(doc: dict[str, Any], path: Path) -> None:
    """Write a JSON document atomically (NaN as ``null``)."""
    from damwatch.fence.geojson import json_safe

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return json_safe(v)

    with atomic_file(path) as fh:
        fh.write((json.dumps(clean(doc), indent=1) + "\n").encode("utf-8"))


def read_anomalies(doc: dict[str, Any]) -> pd.DataFrame:
    """The anomalies table a :func:`thermal_detect_task` document names."""
    return pd.read_parquet(doc["anomalies"])
