"""A localise run on disk (:class:`damwatch.dataset.LocaliseOutputs`): ``targets.csv``
(one row per laser shot and located detection), ``targets.geojson`` (the same points in
the dam's local frame, with their error ellipses) and ``localise.json`` (the run's
:class:`~damwatch.localise.summary.LocaliseSummary`)."""

from __future__ import annotations

import pandas as pd

from damwatch.atomic import write_json_atomic
from damwatch.dataset import LocaliseOutputs, load_json_as
from damwatch.fence.geojson import points_geojson, write_geojson
from damwatch.localise.summary import LocaliseSummary

__all__ = ["TARGET_PROPERTIES", "load_summary", "save_summary", "save_targets"]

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


def save_summary(out: LocaliseOutputs, summary: LocaliseSummary) -> None:
    """Write ``localise.json`` under ``out`` (atomically)."""
    write_json_atomic(summary.to_json(), out.summary)


def load_summary(out: LocaliseOutputs) -> LocaliseSummary:
    """Read ``localise.json`` from ``out``.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or not a localise summary.
    """
    return load_json_as(out.summary, LocaliseSummary.from_json, "localise summary", "run `damwatch localise`")
