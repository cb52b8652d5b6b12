"""The inspection report renders what there is and says what is missing."""

from __future__ import annotations

import json
from pathlib import Path

from damwatch.damconfig import DamConfig
from damwatch.dataset import EpochData, InspectionOutputs
from damwatch.report import render_report


def test_an_inspection_without_outputs_renders_its_stages_and_notes(tmp_path: Path) -> None:
    dam = InspectionOutputs(tmp_path / "R", "east")
    run = dam.epoch("2024-05-06")
    summary = {
        "epoch": "2024-05-06",
        "status": "partial",
        "seconds": 3.0,
        "transform": str(tmp_path / "missing.json"),
        "transform_source": "the dam's current transform (this flight has no GCPs)",
        "stages": {
            "sfm": {"status": "done", "registered": 10},
            "thermal": {"status": "failed", "error": "no thermal image could be used <3>"},
            "compare": {"status": "skipped", "note": "no laser scan in the flight"},
        },
    }
    run.summary.parent.mkdir(parents=True)
    run.summary.write_text(json.dumps(summary))
    cfg = DamConfig(name="east", footprint=[(0, 0), (10, 0), (10, 10)])
    page = render_report(EpochData(tmp_path / "flight"), run, dam, cfg)
    assert "east — inspection of 2024-05-06" in page and "<b>partial</b>" in page
    assert "no thermal image could be used &lt;3&gt;" in page  # escaped
    assert "no laser scan in the flight" in page
    assert "no GCP registration: no registration.json" in page and "no transform" in page
    assert "no people located" in page and "no cloud" in page
    assert page.count("data:image/png;base64,") == 1  # the plan view alone


def test_the_transform_s_precision_reads_in_millimetres(tmp_path: Path) -> None:
    dam = InspectionOutputs(tmp_path / "R", "east")
    run = dam.epoch("2024-05-06")
    transform = tmp_path / "transform.json"
    transform.write_text(
        json.dumps(
            {
                "model": "four_param",
                "crs": {"srs": "EPSG:4544"},
                "parameters": {"theta_deg": 31.967568},
                "report": {"sigma0_m": [0.003378002290784917, 0.010069606361865867], "summary": []},
            }
        )
    )
    summary = {
        "epoch": "2024-05-06",
        "status": "complete",
        "seconds": 3.0,
        "transform": str(transform),
        "transform_source": "fitted on this flight",
        "stages": {"sfm": {"status": "done", "registered": 10, "images": 10, "seconds": 1.23456}},
    }
    cfg = DamConfig(name="east", footprint=[(0, 0), (10, 0), (10, 10)])
    page = render_report(EpochData(tmp_path / "flight"), run, dam, cfg, summary=summary)
    assert "σ₀ (plan / height) = 3.4 / 10.1 mm" in page and "0.00337800" not in page
    assert "10 of 10 images registered · 1.23 s" in page  # the run's stages in words
