"""A thermal-detect run on disk (:class:`damwatch.dataset.ThermalOutputs`): ``anomalies.csv``
(one row per anomaly), ``anomalies.geojson`` (their outlines in the dam's local frame),
``regions.csv`` (every cold region before fusion) and ``thermal.json`` (the run's
:class:`~damwatch.thermal.summary.ThermalSummary`)."""

from __future__ import annotations

import pandas as pd

from damwatch.atomic import write_json_atomic
from damwatch.dataset import ThermalOutputs, load_json_as
from damwatch.fence.geojson import plain_json, write_geojson
from damwatch.thermal.fuse import (
    ANOMALY_COLUMNS,
    FlightSeepage,
    anomalies_frame,
    anomalies_geojson,
    regions_frame,
)
from damwatch.thermal.summary import ThermalSummary

__all__ = ["CSV_COLUMNS", "load_summary", "save_anomalies", "save_summary"]

CSV_COLUMNS = tuple(c for c in ANOMALY_COLUMNS if c != "outline_wkt")
"""Columns of ``anomalies.csv``: the anomaly table's but the outline (in the GeoJSON instead)."""


def save_anomalies(out: ThermalOutputs, fused: FlightSeepage, epoch: str) -> pd.DataFrame:
    """Write the flight's anomalies (CSV and GeoJSON) and regions (CSV) under ``out`` (made if
    need be); return the anomaly table (:func:`damwatch.thermal.fuse.anomalies_frame`)."""
    out.path.mkdir(parents=True, exist_ok=True)
    anomalies = anomalies_frame(fused.anomalies)
    anomalies[list(CSV_COLUMNS)].to_csv(out.anomalies_csv, index=False)
    regions_frame(fused.regions).to_csv(out.regions_csv, index=False)
    write_geojson(anomalies_geojson(fused.anomalies, epoch=epoch), out.anomalies_geojson)
    return anomalies


def save_summary(out: ThermalOutputs, summary: ThermalSummary) -> None:
    """Write ``thermal.json`` under ``out`` (atomically; NaN as ``null``)."""
    write_json_atomic(plain_json(summary.to_json()), out.summary)


def load_summary(out: ThermalOutputs) -> ThermalSummary:
    """Read ``thermal.json`` from ``out``.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or not a thermal summary.
    """
    return load_json_as(
        out.summary, ThermalSummary.from_json, "thermal summary", "run `damwatch thermal detect`"
    )
