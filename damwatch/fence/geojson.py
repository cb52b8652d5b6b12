"""GeoJSON of fence results in the dam's local frame, for GIS viewers and web maps.

Coordinates are local X, Y (and Z) metres, *not* WGS84 longitude/latitude as RFC 7946
expects; every document says so in a top-level ``"crs_note"``. Values are made JSON-safe:
timestamps become ISO 8601 strings, NaN/NaT/None become ``null``, numpy scalars become
plain numbers. Documents are written atomically (temporary file, fsync, ``os.replace``).
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from damwatch.atomic import atomic_file
from damwatch.errors import FenceInputError

__all__ = ["CRS_NOTE", "cells_geojson", "json_safe", "plain_json", "points_geojson", "write_geojson"]

#: What the coordinates of every document mean.
CRS_NOTE = "local dam frame, metres"

_CELL_BOUNDS = ("x_min", "y_min", "x_max", "y_max")


def json_safe(value: Any) -> Any:
    """One table value as a JSON value: ISO strings for times, ``None`` for missing values.

    Examples
    --------
    >>> json_safe(pd.Timestamp("2024-05-06 09:30")), json_safe(float("nan")), json_safe(np.int64(3))
    ('2024-05-06T09:30:00', None, 3)
    """
    if isinstance(value, np.datetime64):
        value = pd.Timestamp(value)  # NaT stays NaT; .item() would give integer nanoseconds
    elif isinstance(value, np.timedelta64):
        value = pd.Timedelta(value)
    elif isinstance(value, np.generic):
        value = value.item()
    if value is None or value is pd.NaT or value is pd.NA:
        return None
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, pd.Timestamp | dt.datetime | dt.date | dt.time):
        return value.isoformat()
    return value.total_seconds() if isinstance(value, dt.timedelta) else str(value)


def plain_json(value: Any) -> Any:
    """Nested dicts, lists and table values as plain JSON values (:func:`json_safe` each leaf).

    Examples
    --------
    >>> plain_json({"a": [np.float64("nan"), np.int64(2)], 3: (1.5,)})
    {'a': [None, 2], '3': [1.5]}
    """
    if isinstance(value, Mapping):
        return {str(k): plain_json(x) for k, x in value.items()}
    if isinstance(value, list | tuple):
        return [plain_json(x) for x in value]
    return json_safe(value)


def _collection(features: list[dict[str, Any]]) -> dict[str, Any]:
    return {"type": "FeatureCollection", "crs_note": CRS_NOTE, "features": features}


def _require(df: pd.DataFrame, columns: Sequence[str], purpose: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise FenceInputError(f"{purpose}: the table lacks column(s) {', '.join(missing)}")


def points_geojson(df: pd.DataFrame, *, properties: Sequence[str]) -> dict[str, Any]:
    """A FeatureCollection with one Point per row, at local ``[X, Y, Z]`` metres.

    Parameters
    ----------
    df
        A table with ``X, Y`` and optionally ``Z`` (local metres) columns, e.g. alerts,
        targets or dwell records.
    properties
        Columns copied into each feature's properties, JSON-safe.

    Returns
    -------
    dict
        The document. A row whose Z is missing gets the position ``[X, Y]``; a row without
        X or Y gets a ``null`` geometry.

    Raises
    ------
    FenceInputError
        ``X``, ``Y`` or a named property column is missing.
    """
    _require(df, ["X", "Y", *properties], "points_geojson")
    z = df["Z"] if "Z" in df.columns else pd.Series(np.nan, index=df.index)
    features = []
    for (_, row), height in zip(df.iterrows(), z, strict=True):
        x, y, zz = json_safe(row["X"]), json_safe(row["Y"]), json_safe(height)
        if x is None or y is None:
            geometry = None
        else:
            position = [float(x), float(y)] if zz is None else [float(x), float(y), float(zz)]
            geometry = {"type": "Point", "coordinates": position}
        props = {name: json_safe(row[name]) for name in properties}
        features.append({"type": "Feature", "geometry": geometry, "properties": props})
    return _collection(features)


def cells_geojson(grid_df: pd.DataFrame) -> dict[str, Any]:
    """A FeatureCollection with one square Polygon per hotspot cell.

    Parameters
    ----------
    grid_df
        The table of :func:`damwatch.fence.dwell.hotspot_grid`: ``x_min, y_min, x_max,
        y_max`` (local metres) and counts.

    Returns
    -------
    dict
        The document: closed counter-clockwise rings; every other column of a cell becomes
        a property.

    Raises
    ------
    FenceInputError
        A bound column is missing.
    """
    _require(grid_df, _CELL_BOUNDS, "cells_geojson")
    others = [c for c in grid_df.columns if c not in _CELL_BOUNDS]
    features = []
    for _, cell in grid_df.iterrows():
        x0, y0, x1, y1 = (float(cell[c]) for c in _CELL_BOUNDS)
        ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [ring]},
                "properties": {name: json_safe(cell[name]) for name in others},
            }
        )
    return _collection(features)


def write_geojson(doc: Mapping[str, Any], path: str | Path) -> Path:
    """Write a GeoJSON document atomically, with the top-level ``"crs_note"``.

    The text goes to a temporary file in the target's folder, is fsynced, then renamed
    over ``path`` with ``os.replace``, so a reader never sees half a file.

    Parameters
    ----------
    doc
        The document (e.g. from :func:`points_geojson`); ``crs_note`` is added if absent,
        without changing ``doc``.
    path
        Destination; its folder must exist.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    FenceInputError
        The document holds a value JSON cannot represent (NaN, a timestamp object): build it
        with :func:`points_geojson` / :func:`cells_geojson` or :func:`json_safe`.
    """
    path = Path(path)
    try:
        text = json.dumps({**doc, "crs_note": doc.get("crs_note", CRS_NOTE)}, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FenceInputError(
            f"{path}: the GeoJSON document is not JSON-safe ({exc}); "
            "build it with points_geojson/cells_geojson or pass values through json_safe"
        ) from None
    with atomic_file(path) as fh:
        fh.write(text.encode("utf-8"))
    return path
