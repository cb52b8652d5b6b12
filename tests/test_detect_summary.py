"""The detect stage's result: what ``detect.json`` holds, read back the same, and the lines a
person reads of it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from damwatch.dataset import DetectOutputs
from damwatch.detect.outputs import load_summary, save_summary
from damwatch.detect.summary import BoardHit, DetectSummary, TileCounts
from damwatch.errors import InputFileError

PASS = DetectSummary.of_pass(
    images=24, skipped={"DJI_0009_W.JPG": "not a JPEG"}, seconds=135.2, weights="models/detector.safetensors",
    model="db6a04234413cdc5", detections=31, labels="detect/labels", settings={"sliced": True, "conf": 0.25},
    epoch="2024-05-06", task_runner="threads", cached=2, too_coarse={"DJI_0100_W.JPG": 0.081},
    on_gcp_boards=(BoardHit("DJI_0003_W.JPG", 4, "GCP02", 0.31),),
    tiles=TileCounts.of_masks([[True, False, False], None, [True, True, False]]),
    provenance={"params_file": "params.yaml", "params": {"detect": {}}},
)  # fmt: skip


def test_the_pass_counts_its_time_and_tiles() -> None:
    assert PASS.seconds_per_image == pytest.approx(135.2 / 25)  # the skipped image was listed too
    assert PASS.tiles == TileCounts(images=2, searched=3, skipped=3)
    assert DetectSummary.of_pass(images=0, skipped={}, seconds=0.0, weights="w", model="m", detections=0,
                                 labels="l", settings={}).seconds_per_image == 0.0  # fmt: skip


def test_the_summary_round_trips_through_its_file(tmp_path: Path) -> None:
    out = DetectOutputs(tmp_path)
    save_summary(out, PASS)
    doc = json.loads(out.summary.read_text())
    assert doc["damwatch_detect"] == 1 and doc["params_file"] == "params.yaml"
    assert doc["detect_predict"] == {"sliced": True, "conf": 0.25}
    assert doc["on_gcp_boards"] == [{"image": "DJI_0003_W.JPG", "line": 4, "gcp": "GCP02", "score": 0.31}]
    assert load_summary(out) == PASS
    bare = DetectSummary.of_pass(images=1, skipped={}, seconds=1.0, weights="w", model="m", detections=0,
                                 labels="l", settings={})  # fmt: skip
    assert "on_gcp_boards" not in bare.to_json() and "tiles" not in bare.to_json()
    assert DetectSummary.from_json(bare.to_json()) == bare


def test_the_lines_a_person_reads() -> None:
    assert PASS.summary_lines() == [
        "detector db6a04234413cdc5: 31 people in 24 images, 5.41 s an image",
        "tiles: 3 searched, 3 skipped outside every fence zone (2 images with zones in view)",
        "on GCP boards: 1 detections",
    ]
    assert PASS.warnings() == [
        "skipped: DJI_0009_W.JPG: not a JPEG",
        "not searched: DJI_0100_W.JPG: 8.1 cm/px, too coarse",
    ]


def test_a_missing_or_foreign_summary_is_named(tmp_path: Path) -> None:
    out = DetectOutputs(tmp_path)
    with pytest.raises(InputFileError, match=r"detect\.json: no detection summary here"):
        load_summary(out)
    out.summary.write_text('{"damwatch_thermal": 1}')
    with pytest.raises(InputFileError, match="not a detection summary"):
        load_summary(out)
