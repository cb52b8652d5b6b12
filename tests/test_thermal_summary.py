"""The thermal stage's result: built from the per-image documents, what ``thermal.json``
holds, read back the same, and the lines a person reads of it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

from damwatch.dataset import ThermalOutputs
from damwatch.errors import InputFileError
from damwatch.thermal.fuse import Anomaly, FlightSeepage
from damwatch.thermal.outputs import load_summary, save_summary
from damwatch.thermal.summary import ThermalSummary

NO_SDK = {"named_by": None, "library": None, "sha256": None}


def _anomaly(i: int, status: str) -> Anomaly:
    return Anomaly(
        f"A{i:02d}", np.array([10.0 * i, 5.0, 101.0]), box(0, 0, 2, 2), 4.0, -3.1, -4.0, 0.9, 2, 3,
        ("DJI_0001_T.tif", "DJI_0002_T.tif"), status, "", 0.1, 0.2, 0.05,  # type: ignore[arg-type]
    )  # fmt: skip


def _docs() -> list[dict[str, object]]:
    searched = {"regions": [], "figures": {}, "coverage": None, "measurement": {"emissivity": 0.95}}
    return [
        {"image": "DJI_0001_T.tif"} | searched,
        {"image": "DJI_0002_T.tif"} | searched,
        {"image": "DJI_0003_T.JPG", "unreadable": "needs DJI Thermal SDK"},
        {"image": "DJI_0004_T.tif", "unposed": "no wide image of this capture"},
    ]


FUSED = FlightSeepage(
    [_anomaly(1, "alarm"), _anomaly(2, "unconfirmed"), _anomaly(3, "alarm")],
    [],
    [{"image": "DJI_0001_T.tif", "seconds": 0.2}, {"image": "DJI_0002_T.tif", "seconds": 0.4}],
)


def _bare(**kw: object) -> ThermalSummary:
    """A run of no images."""
    return ThermalSummary.of_flight(
        [], FlightSeepage([], []), epoch="e", transform="t", surface="s", **({"dji_sdk": NO_SDK} | kw)
    )


def _run() -> ThermalSummary:
    return ThermalSummary.of_flight(
        _docs(), FUSED, epoch="2024-05-06", transform="sfm/transform.json", surface="scan/scan.ply",
        dji_sdk=NO_SDK, cached=1, provenance={"params_file": None, "params": {"thermal": {}}}, seconds=3.2,
    )  # fmt: skip


def test_the_summary_counts_what_the_images_gave() -> None:
    run = _run()
    assert (run.images, run.images_used, run.anomalies, run.regions) == (4, 2, 3, 0)
    assert run.by_status == {"alarm": 2, "unconfirmed": 1}
    assert run.unreadable == {"DJI_0003_T.JPG": "needs DJI Thermal SDK"}
    assert run.unposed == {"DJI_0004_T.tif": "no wide image of this capture"}
    assert run.measurement == ({"emissivity": 0.95}, {"emissivity": 0.95})
    assert math.isclose(run.seconds_per_image or 0, 0.3) and run.status == "complete"  # 1 of 4 unreadable
    docs = _docs()
    for d in docs[:2]:
        d.pop("figures")
        d["unreadable"] = "not a TIFF"
    three_of_four = ThermalSummary.of_flight(
        docs, FlightSeepage([], []), epoch="e", transform="t", surface="s", dji_sdk=NO_SDK
    )
    assert three_of_four.status == "partial" and three_of_four.seconds_per_image is None
    empty = _bare()
    assert (empty.status, empty.images, empty.statuses()) == ("complete", 0, "none")


def test_the_summary_round_trips_through_its_file(tmp_path: Path) -> None:
    out = ThermalOutputs(tmp_path)
    run = _run()
    save_summary(out, run)
    doc = json.loads(out.summary.read_text())
    assert doc["damwatch_thermal"] == 1 and doc["params_file"] is None  # provenance at the top
    assert doc["by_status"] == {"alarm": 2, "unconfirmed": 1} and doc["status"] == "complete"
    assert load_summary(out) == run


def test_the_lines_a_person_reads() -> None:
    run = _run()
    assert run.summary_lines() == [
        "3 anomalies (2 alarm, 1 unconfirmed) from 2 thermal images, 0.30 s an image"
    ]
    assert run.warnings() == [
        "skipped: DJI_0003_T.JPG: needs DJI Thermal SDK",
        "skipped: DJI_0004_T.tif: no wide image of this capture",
    ]
    sdk = {"named_by": "DAMWATCH_DJI_TSDK", "library": "/opt/tsdk/libdirp.so", "sha256": "ab" * 32}
    with_sdk = _bare(dji_sdk=sdk)
    assert with_sdk.summary_lines() == [
        "DJI Thermal SDK: /opt/tsdk/libdirp.so (sha256 abababababababab…, named by DAMWATCH_DJI_TSDK)",
        "0 anomalies (none) from 0 thermal images",
    ]


def test_a_missing_or_foreign_summary_is_named(tmp_path: Path) -> None:
    out = ThermalOutputs(tmp_path)
    with pytest.raises(InputFileError, match=r"thermal\.json: no thermal summary here: run `damwatch"):
        load_summary(out)
    out.summary.write_text('{"damwatch_localise": 1}')
    with pytest.raises(InputFileError, match="not a thermal summary"):
        load_summary(out)
    out.summary.write_text("{not json")
    with pytest.raises(InputFileError, match="not a thermal summary"):
        load_summary(out)
