"""The fence's files in a localise run's folder (:class:`damwatch.dataset.LocaliseOutputs`).

``alerts.csv``/``.geojson`` (targets in, or maybe in, a warn or alarm zone), ``dwell.csv``/
``.geojson`` (places where people keep appearing) and ``hotspots.geojson`` (how often each
cell was visited), every coordinate in the dam's local frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from damwatch.dataset import LocaliseOutputs
from damwatch.fence.geojson import cells_geojson, points_geojson, write_geojson

__all__ = ["ALERT_PROPERTIES", "DWELL_PROPERTIES", "FenceCounts", "save_fence"]

ALERT_PROPERTIES = ("epoch", "time", "image", "target_id", "zone", "rule", "status")
"""The columns an alert's GeoJSON feature carries."""
DWELL_PROPERTIES = ("place_id", "n_images", "n_epochs", "epochs", "zone", "rule")
"""The columns a dwell record's GeoJSON feature carries."""


@dataclass(frozen=True)
class FenceCounts:
    """What the electronic fence wrote (:func:`save_fence`).

    Attributes
    ----------
    alerts
        Targets in (or maybe in) warn/alarm zones.
    alerts_by_rule
        ``"rule/status"`` → alerts.
    dwell_records, hotspot_cells
        Places where people keep appearing; visited 5 m cells.
    """

    alerts: int
    alerts_by_rule: Mapping[str, int]
    dwell_records: int
    hotspot_cells: int

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> FenceCounts:
        """Back from ``dataclasses.asdict``'s document."""
        return cls(
            alerts=int(doc["alerts"]),
            alerts_by_rule={str(k): int(v) for k, v in doc["alerts_by_rule"].items()},
            dwell_records=int(doc["dwell_records"]),
            hotspot_cells=int(doc["hotspot_cells"]),
        )

    def line(self) -> str:
        """``"8 alerts, 2 dwell records, 40 hotspot cells"``."""
        return f"{self.alerts} alerts, {self.dwell_records} dwell records, {self.hotspot_cells} hotspot cells"


def save_fence(out: LocaliseOutputs, fenced: Mapping[str, pd.DataFrame]) -> FenceCounts:
    """Write the fence's alerts, dwell records and hotspots (:func:`damwatch.fence.watch.watch`'s
    ``alerts``, ``dwell`` and ``hotspots`` frames) under ``out`` (made if need be); return their counts."""
    alerts, dwell, hotspots = fenced["alerts"], fenced["dwell"], fenced["hotspots"]
    out.path.mkdir(parents=True, exist_ok=True)
    alerts.to_csv(out.table("alerts", ".csv"), index=False)
    dwell.to_csv(out.table("dwell", ".csv"), index=False)
    write_geojson(points_geojson(alerts, properties=ALERT_PROPERTIES), out.table("alerts", ".geojson"))
    write_geojson(points_geojson(dwell, properties=DWELL_PROPERTIES), out.table("dwell", ".geojson"))
    write_geojson(cells_geojson(hotspots), out.hotspots)
    by_rule = (alerts["rule"].astype(str) + "/" + alerts["status"].astype(str)).value_counts().sort_index()
    return FenceCounts(
        alerts=len(alerts),
        alerts_by_rule={str(k): int(n) for k, n in by_rule.items()},
        dwell_records=len(dwell),
        hotspot_cells=len(hotspots),
    )
