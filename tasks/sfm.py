"""Stages ``ingest`` and ``sfm`` as Prefect tasks: read the images, reconstruct (cached by content).

Only ``sfm`` persists its result (a small JSON document); ``ingest`` returns the cameras
table, which stays in memory (``persist_result=False``: never pickled to storage). The
reconstruction's cache key hashes this module's import closure: it holds the priors and
pycolmap's driver, not the GCP registration (``tasks.georeference``) nor the transform.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from prefect import task

from damwatch.ingest.cameras import CameraTable, read_cameras
from damwatch.params import IngestParams, SfmParams
from damwatch.projection import Projection
from damwatch.sfm.priors import sfm_inputs
from damwatch.sfm.reconstruct import reconstruct
from tasks.caching import RESULT_SERIALIZER, cache_key_ignoring, code_hash, value_hash
from tasks.retry import RETRY_TRANSIENT

__all__ = ["ingest_task", "sfm_task", "sfm_workdir"]


@task(**RETRY_TRANSIENT, name="ingest", persist_result=False)
def ingest_task(images: Path) -> CameraTable:
    """Read the images' metadata (fast: headers only; not cached)."""
    return read_cameras(images)


def sfm_workdir(
    cache_root: Path, images: Path, projection_spec: Any, ingest: IngestParams, params: SfmParams
) -> Path:
    """The content-addressed work folder of a reconstruction of these inputs.

    The address holds the inputs' contents and the code of this module's import closure
    (:func:`tasks.caching.code_hash`), as :func:`sfm_task`'s cache key does.
    """
    h = hashlib.sha256()
    for part in (
        value_hash(images),
        value_hash(projection_spec),
        value_hash(ingest),
        value_hash(params),
        code_hash(__name__),
    ):
        h.update(part.encode())
    return cache_root / f"sfm-{h.hexdigest()[:20]}"


@task(
    **RETRY_TRANSIENT,
    name="sfm",
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def sfm_task(
    images: Path, projection_spec: Any, ingest: IngestParams, params: SfmParams, cache_root: str
) -> dict[str, Any]:
    """Reconstruct the flight into a content-addressed folder under ``cache_root``; return
    where, and the prior offset.

    The cache key leaves ``cache_root`` out: the same flight, settings and code inspected
    into another results folder on this machine take the reconstruction made for the first
    while its folder exists (:func:`flows.sfm.sfm_flow` copies the model out of it, and
    reconstructs into its own ``cache_root`` when the folder is gone).
    """
    table = read_cameras(images)
    lon = [r.meta.lon_deg for r in table.records if r.meta.lon_deg is not None]
    projection = Projection.from_spec(projection_spec, lon_hint_deg=sum(lon) / len(lon) if lon else None)
    inputs, offset = sfm_inputs(table, images, projection, ingest, params)
    workdir = sfm_workdir(Path(cache_root), images, projection_spec, ingest, params)
    reconstruct(inputs, workdir, params, offset_m=offset)
    return {"workdir": str(workdir), "offset_m": [float(v) for v in offset]}
