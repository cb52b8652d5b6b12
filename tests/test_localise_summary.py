"""The localise stage's result: what ``localise.json`` holds, read back the same, and the
lines a person reads of it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from damwatch.dataset import LocaliseOutputs
from damwatch.errors import InputFileError
from damwatch.fence.outputs import FenceCounts
from damwatch.localise.outputs import load_summary, save_summary
from damwatch.localise.summary import DetectorRun, LocaliseSummary
from damwatch.localise.targets import Unlocated

RUN = LocaliseSummary(
    epoch="2024-05-06",
    transform="sfm/transform.json",
    surface=None,
    labels="detect/labels",
    images=26,
    images_used=25,
    targets=21,
    by_method={"laser": 11, "footpoint": 10},
    unlocated=(Unlocated("DJI_0999_W.JPG", "image", "no GimbalYawDegree"),),
    no_laser_range=("DJI_0001_W.JPG",),
    put_aside={"notes.txt": "not an image"},
    cached=3,
    provenance={"params_file": "params.yaml", "params": {"detect": {"epochs": 32}}},
    detect=DetectorRun("db6a04234413cdc5", 25, 12, {"DJI_0002_W.JPG": "too coarse"}, 0.3141),
    fence=FenceCounts(8, {"alarm/inside": 3, "warn/inside": 5}, 2, 40),
    seconds=7.4,
)


def test_the_summary_round_trips_through_its_file(tmp_path: Path) -> None:
    out = LocaliseOutputs(tmp_path)
    save_summary(out, RUN)
    doc = json.loads(out.summary.read_text())
    assert doc["damwatch_localise"] == 1 and doc["params_file"] == "params.yaml"  # provenance at the top
    assert doc["unlocated"] == [{"image": "DJI_0999_W.JPG", "item": "image", "reason": "no GimbalYawDegree"}]
    assert load_summary(out) == RUN
    bare = LocaliseSummary("e", "t.json", None, None, 2, 2, 1, {"laser": 1})
    assert "detect" not in bare.to_json() and "fence" not in bare.to_json()
    assert LocaliseSummary.from_json(bare.to_json()) == bare


def test_the_lines_a_person_reads() -> None:
    assert RUN.summary_lines() == [
        "detector db6a04234413cdc5: 12 people in 25 images, 0.31 s an image",
        "21 targets (10 footpoint, 11 laser) from 25 images",
        "fence: 8 alerts, 2 dwell records, 40 hotspot cells",
    ]
    assert RUN.warnings() == [
        "not searched: DJI_0002_W.JPG: too coarse",
        "not located: DJI_0999_W.JPG image: no GimbalYawDegree",
        "skipped: notes.txt: not an image",
        "no laser range (LRFTargetDistance) in 1 images: only their detections are located "
        "(see localise.json)",
    ]
    none = LocaliseSummary("e", "t.json", None, None, 0, 0, 0, {})
    assert none.summary_lines() == ["0 targets (none) from 0 images"] and none.warnings() == []


def test_a_missing_or_foreign_summary_is_named(tmp_path: Path) -> None:
    out = LocaliseOutputs(tmp_path)
    with pytest.raises(InputFileError, match=r"localise\.json: no localise summary here: run `damwatch"):
        load_summary(out)
    out.summary.write_text('{"damwatch_thermal": 1}')
    with pytest.raises(InputFileError, match="not a localise summary"):
        load_summary(out)
    out.summary.write_text("{not json")
    with pytest.raises(InputFileError, match="not a localise summary"):
        load_summary(out)


def test_the_summary_of_a_flight_counts_its_targets_by_method() -> None:
    import pandas as pd

    from damwatch.localise.targets import LocaliseResult

    located = LocaliseResult(
        pd.DataFrame({"method": ["laser", "footpoint", "footpoint"]}),
        [Unlocated("DJI_0999_W.JPG", "image", "no GimbalYawDegree")],
        images_used=25,
        no_range=["DJI_0001_W.JPG"],
    )
    run = DetectorRun("db6a04234413cdc5", 25, 2)
    common = {"images": 26, "epoch": "e", "transform": "t.json", "surface": None}
    by_detector = LocaliseSummary.of_flight(located, labels="detect/labels", detect=run, **common)
    assert (by_detector.detections_from, by_detector.targets, by_detector.images_used) == ("detector", 3, 25)
    assert by_detector.by_method == {"footpoint": 2, "laser": 1}
    assert by_detector.no_laser_range == ("DJI_0001_W.JPG",) and len(by_detector.unlocated) == 1
    by_labels = LocaliseSummary.of_flight(located, labels="truth/labels", detect=None, **common)
    assert by_labels.detections_from == "labels"
    assert LocaliseSummary.of_flight(located, labels=None, detect=None, **common).detections_from == "none"
