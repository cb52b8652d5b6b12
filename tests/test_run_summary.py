"""An inspection's stages in words: counts with what they count, units, sensible digits."""

from __future__ import annotations

import math

import pytest

from damwatch.run_summary import number, stage_detail, stage_rows


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        (0.31131567283999856, "0.311"),
        (58.4, "58.4"),
        (7.40, "7.4"),
        (1234.5, "1234"),
        (0.0008257119108906752, "0.000826"),
        (0.0, "0"),
        (-2.5, "-2.5"),
        (100.0, "100"),
        (math.nan, "-"),
    ],
)
def test_numbers_keep_three_significant_digits(value: float, shown: str) -> None:
    assert number(value) == shown


def test_each_stage_reads_as_what_it_found() -> None:
    summary = {
        "stages": {
            "sfm": {
                "status": "done",
                "registered": 24,
                "images": 25,
                "zoom_images": 8,
                "skipped": ["DJI_0003_W.JPG"],
                "cached": True,
                "seconds": 58.43,
            },
            "detect": {
                "status": "done",
                "seconds": 21.7,
                "model": "35b794b2ec643e21",
                "images": 8,
                "detections": 10,
                "seconds_per_image": 0.31131567283999856,
                "on_gcp_boards": 0,
                "tiles": {"images": 8, "searched": 60, "skipped": 36},
                "too_coarse": 25,
            },
            "localise": {
                "status": "done",
                "seconds": 7.4,
                "targets": 21,
                "alerts": 8,
                "by_method": {"footpoint": 10, "laser": 11},
            },
            "thermal": {
                "status": "done",
                "seconds": 13.6,
                "anomalies": 14,
                "by_status": {"alarm": 5, "outside": 0},
            },
            "compare": {
                "status": "done",
                "seconds": 4.0,
                "before_median_m": 0.0008257,
                "before_rms_m": 0.2312559512518875,
                "after_median_m": 0.0020873596526685273,
                "after_rms_m": 0.231073,
            },
            "trend": {"status": "skipped", "note": "no seepage rows for this dam yet"},
            "report": {"status": "failed", "error": "cannot write page.html: disk full"},
            "custom": {"status": "done", "ratio": 0.123456, "flag": False, "names": ["a", "b"]},
        }
    }
    rows = {name: (status, detail) for name, status, detail in stage_rows(summary)}
    assert list(rows) == list(summary["stages"])
    assert rows["sfm"] == (
        "done",
        "24 of 25 images registered, 8 zoom shots (not mapped; localised by pose and laser), "
        "1 image put aside, the reconstruction from the cache · 58.4 s",
    )
    detect = rows["detect"][1]
    assert detect.startswith("8 images searched, 10 people detected, 25 frames too coarse")
    assert "60 tiles searched (36 outside every fence zone skipped)" in detect
    assert "0.311 s an image · 21.7 s" in detect and "GCP boards" not in detect  # none: not said
    assert rows["localise"][1] == "21 targets (10 footpoint, 11 laser), 8 fence alerts · 7.4 s"
    assert rows["thermal"][1] == "14 cold anomalies (5 alarm) · 13.6 s"
    assert rows["compare"][1] == (
        "cloud to laser scan, median / RMS: 0.83 / 231 mm GNSS only, "
        "2.1 / 231 mm registered to the GCPs · 4 s"
    )
    assert rows["trend"] == ("skipped", "no seepage rows for this dam yet")
    assert rows["report"] == ("failed", "cannot write page.html: disk full")
    assert rows["custom"][1] == "ratio 0.123, flag false, names 2"


def test_a_stage_with_nothing_but_its_time() -> None:
    assert stage_detail("trend", {"status": "done", "seconds": 2.6}) == "2.6 s"
    assert stage_detail("report", {"status": "done"}) == ""
    one = stage_detail("localise", {"status": "done", "targets": 1, "alerts": 1, "by_method": {"laser": 1}})
    assert one == "1 target (1 laser), 1 fence alert"
    assert (
        stage_detail("detect", {"status": "done", "images": 1, "detections": 1})
        == "1 image searched, 1 person detected"
    )
