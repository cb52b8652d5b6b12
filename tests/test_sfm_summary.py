"""The sfm stage's result: the lines a person reads of it, and its JSON read back the same."""

from __future__ import annotations

import json

from damwatch.sfm.summary import SfmSummary

RUN = SfmSummary(
    epoch="2024-05-06", registration="sfm/registration.json", images=27, registered=25, zoom_images=8,
    skipped=("DJI_9001_W.JPG: no GPS", "DJI_9002_W.JPG: not a JPEG"), sfm_cached=True,
    prior_warning="3 images' GNSS positions are 4 m off the others",
    notes=("gcp_list.txt was found but not used",), transform="sfm/transform.json", transform_cached=True,
    transform_gcp="sfm/transform_gcp.json", seconds=41.2,
)  # fmt: skip


def test_the_lines_a_person_reads() -> None:
    assert RUN.summary_lines() == [
        "25 of 27 images registered (cached)",
        "registration → sfm/registration.json",
        "transform → sfm/transform.json",
        "transform gcp → sfm/transform_gcp.json",
    ]
    assert RUN.warnings() == [
        "skipped: DJI_9001_W.JPG: no GPS",
        "skipped: DJI_9002_W.JPG: not a JPEG",
        "warning: 3 images' GNSS positions are 4 m off the others",
        "note: gcp_list.txt was found but not used",
    ]
    gnss_only = SfmSummary("e", "registration.json", 10, 10, 0)
    assert gnss_only.summary_lines() == ["10 of 10 images registered", "registration → registration.json"]
    assert gnss_only.warnings() == []


def test_the_summary_round_trips_through_json() -> None:
    assert SfmSummary.from_json(json.loads(json.dumps(RUN.to_json()))) == RUN
