"""The seepage trend's result: what ``trend.json`` holds, read back the same, and its line."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from damwatch.dataset import TrendOutputs
from damwatch.errors import InputFileError
from damwatch.trend.outputs import load_summary, save_summary
from damwatch.trend.series import Trend
from damwatch.trend.summary import EpochSeepage, TrendSummary

TREND = Trend(
    pd.DataFrame(),
    pd.DataFrame(),
    ["2024-05-06", "2024-06-05"],
    {
        "epochs": ["2024-05-06", "2024-06-05"],
        "tracks": 3,
        "per_epoch": [
            {"epoch": "2024-05-06", "alarms": 2, "total_area_m2": 11.5},
            {"epoch": "2024-06-05", "alarms": 3, "total_area_m2": 14.25},
        ],
        "last_epoch_classes": {"new": 1, "persisting": 1, "growing": 1, "shrinking": 0, "vanished": 0},
    },
    {},
)


def test_the_summary_of_a_trend_round_trips_through_its_file(tmp_path: Path) -> None:
    run = TrendSummary.of_trend(TREND, dam="twin-case1", figures=["figures/plan.png"], seconds=1.5)
    assert run.per_epoch[1] == EpochSeepage("2024-06-05", 3, 14.25) and run.tracks == 3
    out = TrendOutputs(tmp_path)
    save_summary(out, run)
    doc = json.loads(out.summary.read_text())
    assert doc["damwatch_trend"] == 1 and doc["epochs"] == ["2024-05-06", "2024-06-05"]
    assert load_summary(out) == run
    assert run.summary_lines() == ["3 anomalies over 2 epochs; last epoch: 1 new, 1 persisting, 1 growing"]


def test_a_missing_or_foreign_summary_is_named(tmp_path: Path) -> None:
    out = TrendOutputs(tmp_path)
    with pytest.raises(InputFileError, match=r"trend\.json: no trend summary here: run `damwatch trend`"):
        load_summary(out)
    out.summary.write_text('{"damwatch_thermal": 1}')
    with pytest.raises(InputFileError, match="not a trend summary"):
        load_summary(out)
