"""Fence alerts: which located targets are in, or may be in, a warn or alarm zone.

Input is the targets table (one row per localised observation of a target in one image,
local X, Y, Z metres and covariance in m²). Every target of a fenced kind gives

- a row with status ``inside`` for each warn/alarm zone whose polygon (edge included) and
  height band hold its position, and
- a row with status ``boundary`` for each warn/alarm zone that does not hold its position but
  that its uncertainty reaches: the planar error ellipse (at ``confidence``, chi-square with
  two degrees of freedom) meets the zone's polygon *and* the height interval
  ``Z ± sqrt(chi2.ppf(confidence, 1)) · sqrt(cov_zz)`` meets the zone's height band. Such a
  target may be in the zone.

A target only in allowed zones (or none) whose uncertainty stays out of every warn/alarm
zone gives no row. A target without a planar covariance (NaN) is treated as exactly
located in plan; without ``cov_zz`` (column absent or NaN) as exactly located in height.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np
import pandas as pd
import shapely
from numpy.typing import NDArray

from damwatch.fence.zones import (
    Fence,
    FenceInputError,
    confidence_scale,
    ellipse_rings,
    error_ellipses,
)
from damwatch.store import TABLES

__all__ = [
    "ALERT_COLUMNS",
    "ALERT_RULES",
    "fence_alerts",
    "fenced_targets",
    "plan_positions",
    "require_columns",
]

#: Columns of the alerts table, in order.
ALERT_COLUMNS: tuple[str, ...] = ("dam", "epoch", *TABLES["alerts"].columns)

#: The rules that raise alerts.
ALERT_RULES: frozenset[str] = frozenset({"warn", "alarm"})

_TARGET_KEYS = ("dam", "epoch", "time", "image", "target_id", "kind", "method")
_ALERT_INPUT = (*_TARGET_KEYS, "X", "Y", "Z", "cov_xx", "cov_xy", "cov_yy")


def require_columns(targets: pd.DataFrame, columns: Sequence[str], purpose: str) -> None:
    """Check that the targets table has the columns a function needs.

    Raises
    ------
    FenceInputError
        Naming the missing columns.
    """
    missing = [c for c in columns if c not in targets.columns]
    if missing:
        raise FenceInputError(
            f"{purpose}: the targets table lacks column(s) {', '.join(missing)}; "
            "pass the table the localisation step writes"
        )


def fenced_targets(targets: pd.DataFrame, kinds: Collection[str] | None) -> pd.DataFrame:
    """The rows of the fenced kinds (all rows when ``kinds`` is ``None``), index reset."""
    if kinds is None:
        return targets.reset_index(drop=True)
    wanted = [kinds] if isinstance(kinds, str) else list(kinds)
    return targets.loc[targets["kind"].isin(wanted)].reset_index(drop=True)


def plan_positions(targets: pd.DataFrame) -> NDArray[np.float64]:
    """Positions of the targets, shape ``(n, 3)``: local X, Y, Z metres (Z may be NaN).

    Raises
    ------
    FenceInputError
        A target has no plan position (X or Y missing), naming the first such target.
    """
    pts = targets[["X", "Y", "Z"]].to_numpy(dtype=float, na_value=np.nan).reshape(-1, 3)
    bad = ~np.isfinite(pts[:, :2]).all(axis=1)
    if bad.any():
        first = targets["target_id"].iloc[int(np.flatnonzero(bad)[0])] if "target_id" in targets else "?"
        raise FenceInputError(
            f"{int(bad.sum())} target(s) have no plan position (X or Y missing), first '{first}'; "
            "drop unlocalised targets (targets.dropna(subset=['X', 'Y'])) before fencing them"
        )
    return pts


def _height_sigma(targets: pd.DataFrame) -> NDArray[np.float64]:
    """Standard deviation of Z, metres, shape ``(n,)``; 0 where ``cov_zz`` is absent or NaN."""
    if "cov_zz" not in targets.columns:
        return np.zeros(len(targets))
    var = targets["cov_zz"].to_numpy(dtype=float, na_value=np.nan)
    if (var < 0).any():
        first = targets["target_id"].iloc[int(np.flatnonzero(var < 0)[0])]
        raise FenceInputError(f"target '{first}' has a negative cov_zz; check the localisation output")
    sigma: NDArray[np.float64] = np.sqrt(np.nan_to_num(var, nan=0.0))
    return sigma


def _uncertainty_outlines(
    pts: NDArray[np.float64],
    major: NDArray[np.float64],
    minor: NDArray[np.float64],
    azimuth: NDArray[np.float64],
) -> NDArray[np.object_]:
    """Each target's planar error region as a shapely geometry, shape ``(n,)``.

    A polygon for a proper ellipse, a segment along the major axis for a flat one, the point
    itself where there is no planar uncertainty (zero or unknown covariance).
    """
    n = pts.shape[0]
    outlines = np.asarray(shapely.points(pts[:, 0], pts[:, 1]), dtype=object).reshape(n)
    has_area = np.isfinite(minor) & (minor > 0.0)
    if has_area.any():
        rings = ellipse_rings(
            pts[has_area, 0], pts[has_area, 1], major[has_area], minor[has_area], azimuth[has_area]
        )
        outlines[has_area] = shapely.polygons(rings)
    flat = np.isfinite(major) & (major > 0.0) & ~has_area
    if flat.any():
        az = np.radians(azimuth[flat])
        dx, dy = major[flat] * np.sin(az), major[flat] * np.cos(az)
        x, y = pts[flat, 0], pts[flat, 1]
        ends = np.stack([np.column_stack([x - dx, y - dy]), np.column_stack([x + dx, y + dy])], axis=1)
        outlines[flat] = shapely.linestrings(ends)
    return outlines


def _alert_rows(
    targets: pd.DataFrame,
    rows: NDArray[np.intp],
    zone: str,
    rule: str,
    status: str,
    ellipse: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
) -> pd.DataFrame:
    """Alerts of one zone and status for the target rows ``rows``."""
    part = targets.iloc[rows][[*_TARGET_KEYS, "X", "Y", "Z"]].reset_index(drop=True)
    part["zone"] = pd.Series([zone] * len(rows), dtype=object)
    part["rule"] = pd.Series([rule] * len(rows), dtype=object)
    part["status"] = pd.Series([status] * len(rows), dtype=object)
    major, minor, azimuth = ellipse
    part["ellipse_major_m"] = major[rows]
    part["ellipse_minor_m"] = minor[rows]
    part["ellipse_azimuth_deg"] = azimuth[rows]
    return part


def fence_alerts(
    targets: pd.DataFrame,
    fence: Fence,
    *,
    confidence: float = 0.95,
    kinds: Collection[str] | None = ("person",),
) -> pd.DataFrame:
    """Targets in, or possibly in, the warn and alarm zones of the fence.

    Parameters
    ----------
    targets
        The targets table: ``dam, epoch, time, image, target_id, kind, method, X, Y, Z``
        (local metres), ``cov_xx, cov_xy, cov_yy`` (m²) and optionally ``cov_zz`` (m²);
        other columns are ignored.
    fence
        The dam's fence.
    confidence
        Probability of the error ellipse and height interval, in ``(0, 1)``.
    kinds
        The target kinds that are fenced (``None``: every kind).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`ALERT_COLUMNS`: one row per target and warn/alarm zone, status
        ``inside`` or ``boundary`` (see the module notes), the ellipse semi-axes (metres, at
        ``confidence``) and azimuth (degrees clockwise from local +Y; NaN without a
        covariance). Sorted by time, target_id, zone; empty (with these columns) when no
        target is in or near a warn/alarm zone.

    Raises
    ------
    FenceInputError
        Missing columns, a target without X/Y, or a covariance that is not positive
        semi-definite.
    ConfigError
        ``confidence`` outside ``(0, 1)``.
    """
    require_columns(targets, _ALERT_INPUT, "fence_alerts")
    height_scale = confidence_scale(confidence, dof=1)
    fenced = fenced_targets(targets, kinds)
    pts = plan_positions(fenced)
    cxx, cxy, cyy = (fenced[c].to_numpy(dtype=float, na_value=np.nan) for c in ("cov_xx", "cov_xy", "cov_yy"))
    ellipse = error_ellipses(cxx, cxy, cyy, confidence, labels=fenced["target_id"].tolist())
    outlines = _uncertainty_outlines(pts, *ellipse)
    height_reach = height_scale * _height_sigma(fenced)
    inside = fence.membership(pts)

    parts: list[pd.DataFrame] = []
    for j, zone in enumerate(fence.zones):
        if zone.rule not in ALERT_RULES:
            continue
        reaches = np.asarray(shapely.intersects(zone.polygon, outlines), dtype=bool).reshape(-1)
        reaches &= zone.band_reaches(pts[:, 2], height_reach)
        for status, mask in (("inside", inside[:, j]), ("boundary", reaches & ~inside[:, j])):
            rows = np.flatnonzero(mask)
            if rows.size:
                parts.append(_alert_rows(fenced, rows, zone.name, zone.rule, status, ellipse))
    if not parts:  # an empty table that keeps the input's column types
        parts.append(_alert_rows(fenced, np.zeros(0, dtype=np.intp), "", "", "", ellipse))
    alerts = pd.concat(parts, ignore_index=True)
    alerts = alerts.sort_values(["time", "target_id", "zone"], kind="stable").reset_index(drop=True)
    return alerts.loc[:, list(ALERT_COLUMNS)]
