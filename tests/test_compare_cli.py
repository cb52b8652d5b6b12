"""``damwatch compare`` as a user runs it: a real process, its files, its one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from damwatch import store
from damwatch.clouds.io import read_cloud

pytestmark = [pytest.mark.flow, pytest.mark.usefixtures("prefect_server")]  # the commands use its server

OFFSET = np.array([0.0, 0.0, 300.0])


def damwatch(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
        check=False,
    )


def _ground(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-30, 30, n), rng.uniform(-20, 20, n)
    z = 0.4 * np.maximum(0.0, 5.0 - np.abs(y))  # a low ridge along X: the "crest"
    return np.column_stack([x, y, z + rng.normal(0, 0.005, n)]) + OFFSET


def _xyz(path: Path, pts: np.ndarray) -> Path:
    np.savetxt(path, pts, fmt="%.4f")
    return path


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cmp")
    dam = {
        "name": "testdam",
        "footprint": [[-20, -10], [20, -10], [20, 10], [-20, 10]],  # grown by compare.crop_margin_m, 5 m
        "regions": {
            "crest": [[-20, -2.5], [20, -2.5], [20, 2.5], [-20, 2.5]],
            "upstream_slope": [[-20, -10], [20, -10], [20, -2.5], [-20, -2.5]],
            "downstream_slope": [[-20, 2.5], [20, 2.5], [20, 10], [-20, 10]],
        },
    }
    (root / "dam.yaml").write_text(yaml.safe_dump(dam), encoding="utf-8")
    scan = _ground(60_000, 1)
    _xyz(root / "scan.xyz", scan)
    cloud = _ground(20_000, 2)
    cloud[:, 2] += 0.03  # the cloud lies 3 cm high
    _xyz(root / "cloud.xyz", cloud)
    settled = _ground(60_000, 3)
    on_crest = (np.abs(settled[:, 1]) < 2.5) & (np.abs(settled[:, 0]) < 10)
    settled[on_crest, 2] -= 0.10
    _xyz(root / "settled.xyz", settled)
    _xyz(root / "far.xyz", scan[:5000] + np.array([4000.0, -2500.0, 0.0]))
    (root / "empty.xyz").write_text("", encoding="utf-8")
    (root / "nan.xyz").write_text("1 2 300\n3 4 300\nnan 5 300\n", encoding="utf-8")
    return root


def test_compare_writes_json_ply_figures_and_rows(site: Path, tmp_path: Path) -> None:
    out = tmp_path / "OUT"
    r = damwatch(
        "compare",
        "--cloud",
        "cloud.xyz",
        "--scan",
        "scan.xyz",
        "--dam",
        "dam.yaml",
        "--out",
        str(out),
        cwd=site,
    )
    assert r.returncode == 0, r.stderr
    assert re.search(r"\ncloud: \d+ points, signed median \+(2\.[89]|3\.[01]) cm", r.stdout), r.stdout
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    for key in ("c2c", "signed", "m3c2"):
        overall = doc[key]["overall"]
        for field in ("n_points", "mean_m", "median_m", "rms_m", "p95_m", "share_within_0.10_m"):
            assert overall[field] is not None, (key, field)
        assert set(doc[key]) >= {"overall", "crest", "upstream_slope", "downstream_slope", "surroundings"}
    assert doc["signed"]["overall"]["median_m"] == pytest.approx(0.03, abs=0.005)
    assert doc["m3c2"]["overall"]["median_m"] == pytest.approx(0.03, abs=0.005)
    assert doc["preparation"]["cloud"]["read"] == 20_000 and doc["preparation"]["cloud"]["cropped"] > 0
    ply = read_cloud(out / "distances_cloud.ply")
    assert len(ply) == doc["signed"]["overall"]["n_points"]
    assert (out / "figures" / "histogram_cloud.png").is_file() and (
        out / "figures" / "histogram_cloud.svg"
    ).is_file()
    rows = store.read(out / "tables", "surface_compare", dam="testdam")
    signed = rows[(rows.distance == "signed") & (rows.region == "overall")]
    assert len(signed) == 1 and signed.median_m.iloc[0] == pytest.approx(doc["signed"]["overall"]["median_m"])


def test_epochs_find_the_settlement_and_no_crop_without_a_dam(site: Path, tmp_path: Path) -> None:
    out = tmp_path / "E"
    r = damwatch(
        "compare", "--epochs", "scan.xyz", "settled.xyz", "--dam", "dam.yaml", "--out", str(out), cwd=site
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    areas = doc["significant_areas"]
    assert len(areas) == 1 and areas[0]["region"] == "crest" and areas[0]["sign"] == -1
    assert areas[0]["mean_m"] == pytest.approx(-0.10, abs=max(areas[0]["median_lod_m"], 0.01))
    assert areas[0]["area_m2"] == pytest.approx(100.0, rel=0.3)
    assert "change 1:" in r.stdout and "crest" in r.stdout
    assert (out / "change_m3c2.ply").is_file() and (out / "figures" / "change_map.png").is_file()
    r = damwatch(
        "compare",
        "--cloud",
        "cloud.xyz",
        "--scan",
        "scan.xyz",
        "--no-crop",
        "--out",
        str(tmp_path / "N"),
        cwd=site,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "N" / "compare.json").read_text(encoding="utf-8"))
    assert (
        doc["preparation"]["cloud"].get("cropped") is None and doc["signed"]["overall"]["n_points"] > 19_000
    )


@pytest.mark.parametrize(
    ("cloud", "scan", "match"),
    [
        ("empty.xyz", "scan.xyz", "empty.xyz: the file holds no points"),
        ("nan.xyz", "scan.xyz", "nan.xyz: 1 point(s) have a non-finite coordinate"),
        ("cloud.xyz", "far.xyz", "lies 4.72 km from the scan's"),  # a scan in another frame
    ],
)
def test_bad_input_is_one_line(site: Path, tmp_path: Path, cloud: str, scan: str, match: str) -> None:
    out = tmp_path / "BAD"
    r = damwatch(
        "compare", "--cloud", cloud, "--scan", scan, "--dam", "dam.yaml", "--out", str(out), cwd=site
    )
    assert r.returncode == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("damwatch: error: ") and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr and "compare →" not in r.stdout
    assert not (out / "compare.json").exists()


def test_usage_mistakes(site: Path, tmp_path: Path) -> None:
    r = damwatch("compare", "--cloud", "cloud.xyz", "--out", str(tmp_path / "X"), cwd=site)
    assert r.returncode == 1 and "give --scan" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = damwatch(
        "compare", "--cloud", "cloud.xyz", "--scan", "scan.xyz", "--out", str(tmp_path / "X"), cwd=site
    )
    assert r.returncode == 1 and "--no-crop" in r.stderr
