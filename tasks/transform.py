"""Stage ``transform`` as Prefect tasks: fit (cached), save ``transform.json`` and the residual rows."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task

from damwatch import store
from damwatch.atomic import write_json_atomic
from damwatch.params import TransformParams
from damwatch.projection import Projection
from damwatch.transform import fit_transform, read_pairs_csv
from damwatch.transform.io import transform_document
from tasks.caching import RESULT_SERIALIZER, content_cache_key
from tasks.retry import RETRY_TRANSIENT

__all__ = ["fit_transform_task", "save_residuals_task", "save_transform_task", "transform_hash"]


def transform_hash(document: dict[str, Any]) -> str:
    """Short hash of a fitted transform (model, CRS, parameters): the rows' producer id."""
    core = {k: document[k] for k in ("model", "crs", "parameters")}
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]


@task(
    **RETRY_TRANSIENT,
    name="transform",
    cache_key_fn=content_cache_key,
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def fit_transform_task(
    pairs_csv: Path, projection_spec: str | dict[str, Any], params: TransformParams
) -> dict[str, Any]:
    """Fit the transform from a pairs CSV; return the ``transform.json`` document."""
    pairs = read_pairs_csv(pairs_csv)
    lon_hint = float(pairs.lon_deg.mean()) if len(pairs) else None
    projection = Projection.from_spec(projection_spec, lon_hint_deg=lon_hint)
    result = fit_transform(pairs, projection, params, source=str(pairs_csv))
    return transform_document(result, fit_settings=params.model_dump(), pairs=pairs)


@task(**RETRY_TRANSIENT, name="transform-save", persist_result=False)
def save_transform_task(document: dict[str, Any], out: Path, params_file: str | None) -> Path:
    """Write a fitted transform's document to ``out`` (``transform.json``), whole or not at all.

    ``params_file`` (the ``params.yaml`` the fit's settings came from; ``None``: the
    built-in defaults) is recorded beside the settings the document already holds.
    """
    write_json_atomic(document | {"params_file": params_file}, out)
    return out


@task(**RETRY_TRANSIENT, name="transform-save-residuals", persist_result=False)
def save_residuals_task(document: dict[str, Any], tables: Path, dam: str, epoch: str) -> Path:
    """Append the residual rows of a fitted transform to the ``transform_residuals`` table."""
    rows = pd.DataFrame(document["report"]["points"])
    rows.insert(0, "model", document["model"])
    for c in ("dX_m", "dY_m", "dZ_m", "planar_m", "d3_m", "loo_dX_m", "loo_dY_m", "loo_dZ_m", "loo_planar_m"):
        rows[c] = rows[c].astype("float64")
    return store.append(
        tables,
        "transform_residuals",
        rows,
        dam=dam,
        epoch=epoch,
        crs=document["crs"]["srs"],
        frame="local",
        producer=transform_hash(document),
    )
