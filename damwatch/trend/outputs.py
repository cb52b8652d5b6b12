"""A seepage-trend run on disk (:class:`damwatch.dataset.TrendOutputs`): ``trend.csv`` (one
row per anomaly and epoch), ``trend_anomalies.csv`` (one per anomaly) and ``trend.json``
(the run's :class:`~damwatch.trend.summary.TrendSummary`); the figures are
:func:`damwatch.trend.plots.plot_trend`'s."""

from __future__ import annotations

from damwatch.atomic import write_json_atomic
from damwatch.dataset import TrendOutputs, load_json_as
from damwatch.fence.geojson import plain_json
from damwatch.trend.series import Trend
from damwatch.trend.summary import TrendSummary

__all__ = ["load_summary", "save_summary", "save_trend"]


def save_trend(out: TrendOutputs, trend: Trend) -> None:
    """Write the trend's two tables under ``out`` (made if need be)."""
    out.path.mkdir(parents=True, exist_ok=True)
    trend.table.to_csv(out.trend_csv, index=False)
    trend.anomalies.to_csv(out.anomalies_csv, index=False)


def save_summary(out: TrendOutputs, summary: TrendSummary) -> None:
    """Write ``trend.json`` under ``out`` (atomically; NaN as ``null``)."""
    write_json_atomic(plain_json(summary.to_json()), out.summary)


def load_summary(out: TrendOutputs) -> TrendSummary:
    """Read ``trend.json`` from ``out``.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or not a trend summary.
    """
    return load_json_as(out.summary, TrendSummary.from_json, "trend summary", "run `damwatch trend`")
