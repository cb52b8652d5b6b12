"""A localise run's targets on disk (:class:`damwatch.dataset.LocaliseOutputs`):
``targets.csv`` (one row per laser shot and located detection) and ``targets.geojson``
(the same points in the dam's local frame, with their error ellipses)."""

from __future__ import annotations

import pandas as pd

from damwatch.dataset import LocaliseOutputs
from damwatch.fence.geojson import points_geojson, write_geojson

__all__ = ["TARGET_PROPERTIES", "save_targets"]

TARGET_PROPERTIES = (
    "epoch",
    "time",
    "image",
    "target_id",
    "kind",
    "method",
    "ellipse_major_m",
    "ellipse_minor_m",
    "ellipse_azimuth_deg",
    "cov_zz",
)
"""The columns a target's GeoJSON feature carries."""


def save_targets(out: LocaliseOutputs, targets: pd.DataFrame) -> None:
    """Write ``targets`` (:func:`damwatch.localise.targets.targets_table`'s rows) as CSV and
    GeoJSON under ``out`` (made if need be)."""
    out.path.mkdir(parents=True, exist_ok=True)
    targets.to_csv(out.table("targets", ".csv"), index=False)
    write_geojson(points_geojson(targets, properties=TARGET_PROPERTIES), out.table("targets", ".geojson"))
