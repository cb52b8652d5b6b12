"""The compare stage's results: what ``compare.json`` holds, read back the same, and the
lines a person reads of them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from damwatch.compare.outputs import load_summary, save_summary
from damwatch.compare.summary import ChangeSummary, CompareSummary, ScanComparison
from damwatch.dataset import CompareOutputs
from damwatch.errors import InputFileError


def _stats(median: float, rms: float, n: int = 9512) -> dict[str, Any]:
    figures = {"n_points": n, "median_m": median, "rms_m": rms, "share_within_0.10_m": 0.98}
    return {"overall": figures, "crest": figures | {"n_points": n // 4}}


def _run(label: str, median: float, rms: float, **kw: Any) -> ScanComparison:
    return ScanComparison(
        label, f"{label}.ply", "scan/scan.ply", _stats(median, rms), _stats(median, rms), None, None,
        {"cloud": {"outliers": 12}}, 0.4, f"distances_{label}.ply", (f"figures/histogram_{label}.png",), **kw,
    )  # fmt: skip


FOOTPRINT = ((0.0, 0.0), (120.0, 0.0), (120.0, 30.0), (0.0, 30.0))
SETTINGS = {"voxel_m": 0.05, "crop": True}
PROVENANCE = {"params_file": None, "params": {"compare": SETTINGS}}
SFM_RUN = CompareSummary(
    "scan/scan.ply", SETTINGS, FOOTPRINT, ("crest", "downstream_face"),
    (_run("before", 1.25, 1.4, definition="GNSS only"), _run("after", 0.004, 0.021, definition="GCPs",
                                                            warnings=("on the crest a distance …",))),
    projection_only={"note": "…", "centroid_offset_m": 31.5}, provenance=PROVENANCE, seconds=12.3,
)  # fmt: skip


def test_a_before_after_run_round_trips_and_keeps_its_layout(tmp_path: Path) -> None:
    out = CompareOutputs(tmp_path)
    save_summary(out, SFM_RUN)
    doc = json.loads(out.summary.read_text())
    assert doc["before"]["definition"] == "GNSS only" and doc["cloud"] == "after.ply"
    assert (
        doc["signed"] == doc["after"]["signed"]
    )  # the final distances at the top level, as the report reads
    assert doc["params_file"] is None and doc["footprint"][1] == [120.0, 0.0]
    assert load_summary(out) == SFM_RUN


def test_a_single_cloud_run_round_trips(tmp_path: Path) -> None:
    one = CompareSummary("scan/scan.ply", SETTINGS, None, (), (_run("cloud", -0.01, 0.03),), seconds=2.0)
    out = CompareOutputs(tmp_path)
    save_summary(out, one)
    doc = json.loads(out.summary.read_text())
    assert "before" not in doc and doc["cloud"] == "cloud.ply" and doc["ply"] == "distances_cloud.ply"
    assert load_summary(out) == one and one.final.label == "cloud"


def test_the_lines_a_person_reads() -> None:
    assert SFM_RUN.summary_lines() == [
        "before: 9512 points, signed median +125.0 cm, RMS 140.0 cm, 98 % within 10 cm",
        "after: 9512 points, signed median +0.4 cm, RMS 2.1 cm, 98 % within 10 cm",
    ]
    assert SFM_RUN.warnings() == ["after: on the crest a distance …"]


CHANGE = ChangeSummary(
    "e1/scan.ply", "e2/scan.ply", ("2024-05-06", "2024-08-14"), SETTINGS, FOOTPRINT, ("crest",),
    {"overall": {"n_points": 4000, "median_m": -0.012, "share_significant": 0.031}},
    ({"id": "C01", "region": "downstream_face", "area_m2": 14.2, "mean_m": -0.083, "median_lod_m": 0.021},),
    {"first": {}}, 0.02, "change_m3c2.ply", ("figures/change_map.png",), ("crest: half without",),
    PROVENANCE, 8.0,
)  # fmt: skip


def test_a_change_round_trips_and_reads(tmp_path: Path) -> None:
    out = CompareOutputs(tmp_path)
    save_summary(out, CHANGE)
    assert json.loads(out.summary.read_text())["warnings"] == ["crest: half without"]
    assert load_summary(out) == CHANGE
    assert CHANGE.summary_lines() == [
        "M3C2 2024-05-06 → 2024-08-14: 4000 core points, median -1.2 cm, 3.1 % beyond the level of detection",
        "  change C01: 14 m² on the downstream face, mean -8.3 cm (LoD 2.1 cm)",
    ]
    calm = ChangeSummary.from_json(CHANGE.to_json() | {"significant_areas": []})
    assert calm.summary_lines()[-1] == "  no significant change" and calm.warnings() == [
        "crest: half without"
    ]


def test_a_missing_or_foreign_summary_is_named(tmp_path: Path) -> None:
    out = CompareOutputs(tmp_path)
    with pytest.raises(InputFileError, match=r"compare\.json: no comparison here: run `damwatch compare`"):
        load_summary(out)
    out.summary.write_text('{"damwatch_thermal": 1}')
    with pytest.raises(InputFileError, match="not a comparison"):
        load_summary(out)
