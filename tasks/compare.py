"""Stage ``compare`` as Prefect tasks: a cloud against a scan, one epoch against another, the rows.

The tasks write their own outputs (the coloured PLY, the histogram or change map) into the
run's folder and return the JSON document of the comparison; nothing is persisted or
cached (a comparison takes seconds to a minute, and its files belong to the run's folder).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task

from damwatch import store
from damwatch.clouds.io import read_cloud
from damwatch.compare.pipeline import change_map, compare_clouds, distance_histogram, epoch_change
from damwatch.compare.prepare import REGIONS
from damwatch.dataset import CompareOutputs
from damwatch.params import CompareParams
from tasks.caching import value_hash
from tasks.retry import RETRY_TRANSIENT

__all__ = ["change_task", "cloud_compare_task", "compare_producer", "compare_rows", "save_compare_rows_task"]

Polygon = list[tuple[float, float]]


def compare_producer(document: dict[str, Any]) -> str:
    """Short hash of what made a comparison: the rows' producer id.

    The input clouds by their names and contents (:func:`tasks.caching.value_hash`; not by
    the folders they lie in: the same inspection written to another results folder makes
    the same rows) and the settings.
    """
    core = {
        k: value_hash(Path(v)) if Path(v).is_file() else v
        for k in ("cloud", "scan", "first", "second")
        if (v := document.get(k)) is not None
    } | {"settings": document.get("settings")}
    return hashlib.sha256(json.dumps(core, sort_keys=True, default=str).encode()).hexdigest()[:16]


@task(**RETRY_TRANSIENT, name="compare", persist_result=False)
def cloud_compare_task(
    cloud: Path,
    scan: Path,
    params: CompareParams,
    footprint: Polygon | None,
    regions: dict[str, Polygon],
    out: Path,
    label: str,
) -> dict[str, Any]:
    """Compare a cloud file with a scan file; write ``distances_<label>.ply`` and the histogram.

    Returns
    -------
    dict
        :meth:`~damwatch.compare.pipeline.CloudComparison.document`, with ``cloud``,
        ``scan``, ``ply`` and ``figures``.
    """
    o = CompareOutputs(out)
    a = read_cloud(cloud, voxel_m=params.voxel_m)
    b = read_cloud(scan, voxel_m=params.voxel_m)
    result = compare_clouds(a, b, params, footprint=footprint, regions=regions)
    ply = result.write_ply(
        o.distances_ply(label),
        limit_m=params.histogram_limit_m,
        comment=f"damwatch compare {label}: local frame",
    )
    series = {"signed": result.signed_m, "C2C (unsigned)": result.c2c_m}
    if result.m3c2 is not None:
        series["M3C2"] = result.m3c2.distance_m
    figures = distance_histogram(
        series,
        o.figure(f"histogram_{label}"),
        limit_m=params.histogram_limit_m,
        xlabel="distance to the scan, m",
        title=f"{label}: {Path(cloud).name} against {Path(scan).name}",
    )
    return {
        "cloud": str(cloud),
        "scan": str(scan),
        **result.document(),
        "ply": str(ply),
        "figures": [str(p) for p in figures],
    }


@task(**RETRY_TRANSIENT, name="compare-epochs", persist_result=False)
def change_task(
    first: Path,
    second: Path,
    params: CompareParams,
    footprint: Polygon | None,
    regions: dict[str, Polygon],
    out: Path,
    title: str,
) -> dict[str, Any]:
    """M3C2 change between two epochs' clouds; write ``change_m3c2.ply``, the map and the histogram."""
    o = CompareOutputs(out)
    a = read_cloud(first, voxel_m=params.voxel_m)
    b = read_cloud(second, voxel_m=params.voxel_m)
    change = epoch_change(a, b, params, footprint=footprint, regions=regions)
    ply = change.write_ply(o.change_ply, limit_m=params.histogram_limit_m, comment=f"damwatch change {title}")
    figures = change_map(change, o.figure("change_map"), limit_m=params.histogram_limit_m, title=title)
    figures += distance_histogram(
        {"M3C2": change.m3c2.distance_m},
        o.figure("change_histogram"),
        limit_m=params.histogram_limit_m,
        xlabel="M3C2 change, m",
        title=title,
    )
    return {
        "first": str(first),
        "second": str(second),
        **change.document(),
        "ply": str(ply),
        "figures": [str(p) for p in figures],
    }


_ROW_FIGURES = {
    "n_points": "n_points",
    "mean_m": "mean_m",
    "median_m": "median_m",
    "rms_m": "rms_m",
    "std_m": "std_m",
    "p95_m": "p95_m",
    "within_5cm": "share_within_0.05_m",
    "within_10cm": "share_within_0.10_m",
    "within_20cm": "share_within_0.20_m",
    "median_lod_m": "median_lod_m",
    "share_significant": "share_significant",
}


def compare_rows(document: dict[str, Any], stage: str, reference_epoch: str = "") -> pd.DataFrame:
    """The ``surface_compare`` rows of one comparison document: one per distance and region."""
    rows = []
    for distance in ("c2c", "signed", "m3c2"):
        stats = document.get(distance)
        if not stats:
            continue
        for region in ("overall", *REGIONS):
            s = stats.get(region, {})
            row: dict[str, Any] = {
                "stage": stage,
                "reference_epoch": reference_epoch,
                "distance": distance,
                "region": region,
            }
            for col, key in _ROW_FIGURES.items():
                v = s.get(key)
                row[col] = int(v or 0) if col == "n_points" else (math.nan if v is None else float(v))
            rows.append(row)
    return pd.DataFrame(rows)


@task(**RETRY_TRANSIENT, name="compare-save-rows", persist_result=False)
def save_compare_rows_task(rows: pd.DataFrame, tables: Path, dam: str, epoch: str, producer: str) -> Path:
    """Append comparison rows to the ``surface_compare`` table of one dam and epoch."""
    return store.append(
        tables, "surface_compare", rows, dam=dam, epoch=epoch, crs="local", frame="local", producer=producer
    )
