"""The fence's files in a localise run's folder (:class:`damwatch.dataset.LocaliseOutputs`).

``alerts.csv``/``.geojson`` (targets in, or maybe in, a warn or alarm zone), ``dwell.csv``/
``.geojson`` (places where people keep appearing) and ``hotspots.geojson`` (how often each
cell was visited), every coordinate in the dam's local frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd

from damwatch.dataset import LocaliseOutputs
from damwatch.fence.geojson import cells_geojson, points_geojson, write_geojson

__all__ = ["ALERT_PROPERTIES", "DWELL_PROPERTIES", "save_fence"]

ALERT_PROPERTIES = ("epoch", "time", "image", "target_id", "zone", "rule", "status")
"""The columns an alert's GeoJSON feature carries."""
DWELL_PROPERTIES = ("place_id", "n_images", "n_epochs", "epochs", "zone", "rule")
"""The columns a dwell record's GeoJSON feature carries."""


def save_fence(out: LocaliseOutputs, fenced: Mapping[str, pd.DataFrame]) -> dict[str, Any]:
    """Write the fence's alerts, dwell records and hotspots (:func:`damwatch.fence.watch.watch`'s
    ``alerts``, ``dwell`` and ``hotspots`` frames) under ``out`` (made if need be); return their counts.

    Returns
    -------
    dict
        ``alerts``, ``alerts_by_rule`` (``"rule/status"`` → count), ``dwell_records``,
        ``hotspot_cells``.
    """
    alerts, dwell, hotspots = fenced["alerts"], fenced["dwell"], fenced["hotspots"]
    out.path.mkdir(parents=True, exist_ok=True)
    alerts.to_csv(out.table("alerts", ".csv"), index=False)
    dwell.to_csv(out.table("dwell", ".csv"), index=False)
    write_geojson(points_geojson(alerts, properties=ALERT_PROPERTIES), out.table("alerts", ".geojson"))
    write_geojson(points_geojson(dwell, properties=DWELL_PROPERTIES), out.table("dwell", ".geojson"))
    write_geojson(cells_geojson(hotspots), out.hotspots)
    by_rule = (alerts["rule"].astype(str) + "/" + alerts["status"].astype(str)).value_counts().sort_index()
    return {
        "alerts": len(alerts),
        "alerts_by_rule": {str(k): int(n) for k, n in by_rule.items()},
        "dwell_records": len(dwell),
        "hotspot_cells": len(hotspots),
    }
