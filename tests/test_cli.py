"""The damwatch command line, run as a user runs it: a real process."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer

from damwatch.params import PairsParams, SynthParams
from damwatch.synth.write import write_pairs_dataset
from damwatch.transform import read_pairs_csv


def damwatch(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a neutral folder (no ./params.yaml) unless told otherwise."""
    cwd = cwd or Path(tempfile.gettempdir())
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
        check=False,
    )


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pairs")
    write_pairs_dataset(out, SynthParams(pairs=PairsParams(n_pairs=14, n_check=100)))
    return out


def test_fit_apply_report_round_trip(dataset: Path, tmp_path: Path) -> None:
    t_json = tmp_path / "T.json"
    r = damwatch(
        "transform",
        "fit",
        "--pairs",
        str(dataset / "pairs.csv"),
        "--crs",
        "auto",
        "--model",
        "four_param",
        "--height-order",
        "2",
        "--out",
        str(t_json),
    )
    assert r.returncode == 0, r.stderr
    assert "RMSE" in r.stdout and "check" in r.stdout
    doc = json.loads(t_json.read_text())
    assert doc["model"] == "four_param" and doc["crs"]["srs"] == "EPSG:4544"
    assert {"theta_deg", "mx_ppm", "my_ppm", "dx_m", "dy_m", "a5"} <= set(doc["parameters"])
    assert doc["report"]["summary"][1]["group"] == "check"

    # apply: extra columns pass through, and PROJ alone agrees to 1 mm
    pairs = read_pairs_csv(dataset / "pairs.csv")
    src = tmp_path / "in.csv"
    src.write_text(
        "id,lat,lon,h,comment\n"
        + "".join(
            f"p{i},{pairs.lat_deg[i]:.10f},{pairs.lon_deg[i]:.10f},{pairs.h_ellps_m[i]:.4f},note {i}\n"
            for i in range(len(pairs))
        )
    )
    out = tmp_path / "out.csv"
    r = damwatch("transform", "apply", "--transform", str(t_json), "--in", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = [line.split(",") for line in out.read_text().splitlines()]
    assert rows[0] == ["id", "lat", "lon", "h", "comment", "X", "Y", "Z"]
    assert rows[1][4] == "note 0"
    ours = np.array([[float(v) for v in row[5:8]] for row in rows[1:]])
    proj = Transformer.from_pipeline(doc["proj_pipeline"])
    x, y, z = proj.transform(pairs.lon_deg, pairs.lat_deg, pairs.h_ellps_m)
    assert np.abs(ours - np.column_stack([x, y, z])).max() < 1e-3

    # inverse back to geodetic
    back = tmp_path / "back.csv"
    r = damwatch(
        "transform", "apply", "--transform", str(t_json), "--in", str(out), "--out", str(back), "--inverse"
    )
    assert r.returncode == 0, r.stderr
    lat = np.array([float(line.split(",")[1]) for line in back.read_text().splitlines()[1:]])
    np.testing.assert_allclose(lat, pairs.lat_deg, atol=1e-8)

    r = damwatch("transform", "report", "--transform", str(t_json))
    assert r.returncode == 0, r.stderr
    assert "theta_deg" in r.stdout and "control_loo" in r.stdout


def test_fit_with_a_dam_config(dataset: Path, tmp_path: Path) -> None:
    r = damwatch(
        "transform",
        "fit",
        "--pairs",
        str(dataset / "pairs.csv"),
        "--dam",
        str(dataset / "dam.yaml"),
        "--model",
        "helmert7",
        "--out",
        str(tmp_path / "T.json"),
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "T.json").read_text())["model"] == "helmert7"


def _csv(tmp_path: Path, rows: list[tuple[float, ...]], name: str) -> Path:
    p = tmp_path / f"{name}.csv"
    p.write_text(
        "name,lat,lon,h,X,Y,Z\n"
        + "".join(f"P{i}," + ",".join(repr(float(v)) for v in r) + "\n" for i, r in enumerate(rows))
    )
    return p


def _lines(dataset: Path, n: int) -> list[tuple[float, ...]]:
    pairs = read_pairs_csv(dataset / "pairs.csv")
    return [(pairs.lat_deg[i], pairs.lon_deg[i], pairs.h_ellps_m[i], *pairs.local_m[i]) for i in range(n)]


def _degenerate_cases(dataset: Path, tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    rows = _lines(dataset, 14)
    swapped = [(r[1], r[0], *r[2:]) for r in rows]
    dup = [*rows[:10], rows[3]]
    line = [(29.6 + 1e-5 * i, 106.5 + 1e-5 * i, 250.0 + i, 1.0 * i, 1.0 * i, 300.0 + i) for i in range(10)]
    crest = [
        (29.6 + 1e-6 * i, 106.5 + 1e-5 * (i % 7), 250.0, 10.0 * (i % 7), 5.0 * (i // 7), 300.0)
        for i in range(14)
    ]
    fit = ["transform", "fit", "--out", str(tmp_path / "T.json")]
    return {
        "too few pairs": (
            [*fit, "--pairs", str(_csv(tmp_path, rows[:5], "few")), "--crs", "auto"],
            "at least 6 control",
        ),
        "duplicates": ([*fit, "--pairs", str(_csv(tmp_path, dup, "dup")), "--crs", "auto"], "same point"),
        "collinear": (
            [*fit, "--pairs", str(_csv(tmp_path, line, "line")), "--crs", "auto", "--height-order", "0"],
            "collinear",
        ),
        "height order": (
            [*fit, "--pairs", str(_csv(tmp_path, crest, "crest")), "--crs", "auto"],
            "use height order 1",
        ),
        "far zone": (
            [*fit, "--pairs", str(dataset / "pairs.csv"), "--crs", "EPSG:4534"],
            "far from the zone",
        ),
        "swapped": (
            [*fit, "--pairs", str(_csv(tmp_path, swapped, "swapped")), "--crs", "EPSG:4544"],
            "swapped",
        ),
        "bad crs": ([*fit, "--pairs", str(dataset / "pairs.csv"), "--crs", "EPSG:0"], "cannot read CRS"),
        "missing file": ([*fit, "--pairs", str(tmp_path / "none.csv"), "--crs", "auto"], "no such file"),
        "bad transform": (
            ["transform", "report", "--transform", str(dataset / "pairs.csv")],
            "not valid JSON",
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "too few pairs",
        "duplicates",
        "collinear",
        "height order",
        "far zone",
        "swapped",
        "bad crs",
        "missing file",
        "bad transform",
    ],
)
def test_user_mistakes_give_one_line_and_no_traceback(dataset: Path, tmp_path: Path, case: str) -> None:
    args, match = _degenerate_cases(dataset, tmp_path)[case]
    r = damwatch(*args)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("damwatch: error: ") and match in lines[0], lines[0]
    assert not (tmp_path / "T.json").exists()


def test_usage_errors_exit_2(dataset: Path, tmp_path: Path) -> None:
    r = damwatch("transform", "fit", "--pairs", str(dataset / "pairs.csv"), "--out", str(tmp_path / "T.json"))
    assert r.returncode == 2 and "exactly one of --dam" in r.stderr and "Traceback" not in r.stderr
    r = damwatch("transform", "fit", "--bogus")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_a_typo_in_params_is_an_error(dataset: Path, tmp_path: Path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("transform:\n  heigth_order: 1\n")
    r = damwatch(
        "transform",
        "fit",
        "--pairs",
        str(dataset / "pairs.csv"),
        "--crs",
        "auto",
        "--params",
        str(params),
        "--out",
        str(tmp_path / "T.json"),
    )
    assert r.returncode == 1 and "transform.heigth_order: unknown key" in r.stderr


def test_synth_writes_the_same_files_for_the_same_seed(tmp_path: Path) -> None:
    for d in ("a", "b"):
        assert damwatch("synth", "--mode", "pairs", "--seed", "7", "--out", str(tmp_path / d)).returncode == 0
    assert (tmp_path / "a" / "pairs.csv").read_bytes() == (tmp_path / "b" / "pairs.csv").read_bytes()
    assert damwatch("synth", "--mode", "pairs", "--seed", "8", "--out", str(tmp_path / "c")).returncode == 0
    assert (tmp_path / "a" / "pairs.csv").read_bytes() != (tmp_path / "c" / "pairs.csv").read_bytes()
    r = damwatch("synth", "--mode", "nonsense", "--out", str(tmp_path / "d"))
    assert r.returncode == 2 and "unknown mode" in r.stderr


def test_synth_rejects_a_bad_profile(tmp_path: Path) -> None:
    r = damwatch("synth", "--profile", "huge", "--out", str(tmp_path / "D"))
    assert r.returncode == 1 and "options: profile" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "D").exists()
