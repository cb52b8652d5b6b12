"""Seepage end to end on a three-epoch twin: thermal detect per flight (true transform, the
twin's scan), the seepage table, the trend across the epochs, the CLI's files and errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from damwatch import store
from damwatch.dataset import DamData, ThermalOutputs, TrendOutputs
from damwatch.params import Params
from damwatch.thermal.outputs import load_summary
from damwatch.trend.outputs import load_summary as load_trend_summary

pytestmark = pytest.mark.usefixtures("prefect_server")  # the flows and the commands use its server

FIRST_COLUMNS = ["id", "X", "Y", "Z", "area_m2", "dt_mean_k", "dt_min_k", "views", "covering", "status"]
"""The first columns of ``anomalies.csv``, in the order a user reads them."""


@pytest.fixture(scope="module")
def twin(three_flight_twin: Path) -> Path:
    """The session's three-flight twin (seed 2)."""
    return three_flight_twin


def _truth(twin: Path) -> pd.DataFrame:
    doc = json.loads(DamData(twin).truth.seepage.read_text(encoding="utf-8"))
    rows = []
    for f in doc["features"]:
        ring = np.asarray(f["geometry"]["coordinates"][0])[:-1]
        rows.append(f["properties"] | {"X": ring[:, 0].mean(), "Y": ring[:, 1].mean()})
    return pd.DataFrame(rows)


def _cli(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
        check=False,
        env=None if env is None else os.environ | env,
    )


@pytest.fixture(scope="module")
def detected(twin: Path, tmp_path_factory: pytest.TempPathFactory, prefect_server: None) -> dict[str, Any]:
    from flows.thermal import thermal_detect_flow

    root = tmp_path_factory.mktemp("thermal_out")
    tables = root / "tables"
    dam = DamData(twin)
    runs = {
        e: thermal_detect_flow(
            dam.epoch(e).path, dam.dam_config, dam.truth.transform, root / e, Params(), tables=tables
        )
        for e in dam.epoch_ids()
    }
    return {"root": root, "tables": tables, "runs": runs}


@pytest.mark.flow
def test_detect_writes_its_files_and_table(twin: Path, detected: dict[str, Any]) -> None:
    dam = DamData(twin)
    for e, res in detected["runs"].items():
        out = ThermalOutputs(detected["root"] / e)
        df = pd.read_csv(out.anomalies_csv)
        assert list(df.columns[:10]) == FIRST_COLUMNS
        assert set(df["status"]) <= {"alarm", "unconfirmed", "outside", "excluded"}
        assert (df.loc[df["status"] == "alarm", "views"] >= 2).all()
        assert (df["covering"] >= df["views"]).all()
        gj = json.loads(out.anomalies_geojson.read_text(encoding="utf-8"))
        assert [f["properties"]["id"] for f in gj["features"]] == list(df["id"])
        assert all(f["geometry"]["type"] in ("Polygon", "MultiPolygon") for f in gj["features"])
        assert res.images_used == len(list(dam.epoch(e).thermal.glob("*_T.tif")))
        assert res.unreadable == {} and res.unposed == {}
        assert res.seconds_per_image is not None and res.seconds_per_image > 0
        assert load_summary(out) == res
    table = store.read(detected["tables"], "seepage", dam="twin-case1")
    assert sorted(table["epoch"].unique()) == dam.epoch_ids()


@pytest.mark.flow
def test_seeded_patches_found_and_nothing_raised_for_cool_ground(
    twin: Path, detected: dict[str, Any]
) -> None:
    truth = _truth(twin)
    for e in detected["runs"]:
        df = pd.read_csv(ThermalOutputs(detected["root"] / e).anomalies_csv)
        alarms = df[df["status"] == "alarm"]
        here = truth[truth["epoch"] == e]
        # the three evolving patches and the larger varied ones: each under one alarm, to < 1 m
        for _, p in here[
            (here["kind"] == "seepage") & (here["area_m2"] >= 5.0) & (here["delta_k"] <= -2.0)
        ].iterrows():
            d = np.hypot(alarms["X"] - p["X"], alarms["Y"] - p["Y"])
            assert d.min() < 1.0, (e, p["name"])
        # cool ground that is not seepage raises no alarm where the flight saw it
        for _, p in here[here["kind"].isin(["cool_spot", "damp_hollow"])].iterrows():
            near = df[np.hypot(df["X"] - p["X"], df["Y"] - p["Y"]) < 3.0]
            assert (near["status"] != "alarm").all(), (e, p["name"])
        excluded = df[df["status"] == "excluded"]
        assert (excluded["zone"] == "toe drain").all()


@pytest.mark.flow
def test_trend_classifies_grow_appear_vanish(twin: Path, detected: dict[str, Any], tmp_path: Path) -> None:
    from flows.thermal import seepage_trend

    dam = DamData(twin)
    epochs = dam.epoch_ids()
    res = seepage_trend(dam.dam_config, detected["tables"], tmp_path, Params())
    out = TrendOutputs(tmp_path)
    trend = pd.read_csv(out.trend_csv)
    assert list(trend.columns[:5]) == ["anomaly", "epoch", "area_m2", "dt_mean_k", "class"]
    tracks = pd.read_csv(out.anomalies_csv)
    truth = _truth(twin)

    def track_of(name: str, epoch: str) -> str:
        p = truth[(truth["name"] == name) & (truth["epoch"] == epoch)].iloc[0]
        rows = trend[trend["epoch"] == epoch]
        d = np.hypot(rows["X"] - p["X"], rows["Y"] - p["Y"])
        assert d.min() < 1.0, name
        return str(rows.iloc[int(np.argmin(d.to_numpy()))]["anomaly"])

    cls = {(r["anomaly"], r["epoch"]): r["class"] for _, r in trend.iterrows()}
    grow, late, gone = track_of("S01", epochs[2]), track_of("S02", epochs[1]), track_of("S03", epochs[0])
    assert [cls[(grow, e)] for e in epochs] == ["new", "growing", "growing"]
    assert cls[(late, epochs[1])] == "new" and (late, epochs[0]) not in cls
    assert cls[(gone, epochs[1])] == "vanished"
    # the growth rate within its stated uncertainty (2σ) of the truth: ×1.3 an epoch, 30 days apart
    g = tracks.set_index("anomaly").loc[grow]
    assert abs(g["growth_per_30d"] - 0.3) <= 2 * g["growth_sigma"]
    assert res.tracks == trend["anomaly"].nunique() and load_trend_summary(TrendOutputs(tmp_path)) == res
    for stem in ("series", "plan"):
        assert out.figure(stem).with_suffix(".png").stat().st_size > 10_000


@pytest.mark.flow
def test_cli_errors_are_one_line(twin: Path, tmp_path: Path) -> None:
    dam = DamData(twin)
    bare = tmp_path / "bare"
    bare.mkdir()
    r = _cli(
        "thermal", "detect", "--epoch", str(bare), "--dam", str(dam.dam_config),
        "--transform", str(dam.truth.transform), "--out", str(tmp_path / "o"), cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "no thermal/ folder" in r.stderr
    (tmp_path / "tables").mkdir()
    r = _cli(
        "trend",
        "--dam",
        str(dam.dam_config),
        "--tables",
        str(tmp_path / "tables"),
        "--out",
        str(tmp_path / "t"),
        cwd=tmp_path,
    )
    assert r.returncode == 1 and "no seepage table" in r.stderr and r.stderr.strip().count("\n") == 0


@pytest.mark.flow
def test_cli_trend_writes_its_files(twin: Path, detected: dict[str, Any], tmp_path: Path) -> None:
    dam = DamData(twin)
    out = tmp_path / "trend"
    r = _cli(
        "trend",
        "--dam",
        str(dam.dam_config),
        "--tables",
        str(detected["tables"]),
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "over 3 epochs" in r.stdout
    files = TrendOutputs(out)
    assert (
        pd.read_csv(files.trend_csv)["class"]
        .isin(["new", "persisting", "growing", "shrinking", "vanished"])
        .all()
    )
    doc = json.loads(files.summary.read_text(encoding="utf-8"))
    assert doc["epochs"] == dam.epoch_ids() and doc["tracks"] >= 3
    assert doc["params_file"] is None and doc["params"]["trend"] == Params().trend.model_dump(mode="json")
    assert files.figure("plan").with_suffix(".svg").is_file()


@pytest.mark.flow
def test_cli_detect_writes_the_flows_anomalies(twin: Path, detected: dict[str, Any], tmp_path: Path) -> None:
    """``damwatch thermal detect --dask local`` on one flight, every image computed afresh on a
    two-worker Dask cluster: the anomalies the flow found in threads, to the byte."""
    dam = DamData(twin)
    epoch = dam.epoch_ids()[0]
    out = tmp_path / "detect"
    r = _cli(
        "thermal", "detect", "--epoch", str(dam.epoch(epoch).path), "--dam", str(dam.dam_config),
        "--transform", str(dam.truth.transform), "--out", str(out), "--dask", "local", cwd=tmp_path,
        env={"PREFECT_TASKS_REFRESH_CACHE": "true"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    files = ThermalOutputs(out)
    summary = json.loads(files.summary.read_text(encoding="utf-8"))
    assert (summary["task_runner"], summary["cached"]) == ("local", 0) and summary["images"] > 0
    threads = ThermalOutputs(detected["root"] / epoch)
    for name in ("anomalies_csv", "regions_csv", "anomalies_geojson"):
        assert getattr(files, name).read_bytes() == getattr(threads, name).read_bytes(), name
    got = pd.read_csv(files.anomalies_csv)
    assert list(got.columns[:10]) == FIRST_COLUMNS
    assert set(got["status"]) <= {"alarm", "unconfirmed", "outside", "excluded"}
    assert (got["status"] == "alarm").any()
    flow = pd.read_csv(ThermalOutputs(detected["root"] / epoch).anomalies_csv)
    pd.testing.assert_frame_equal(got, flow)  # the command is the flow: same anomalies
    features = json.loads(files.anomalies_geojson.read_text(encoding="utf-8"))["features"]
    assert len(features) == len(got) and f"{len(got)} anomalies" in r.stdout


@pytest.mark.flow
def test_rjpegs_skipped_without_the_sdk_are_read_once_it_is_set(twin: Path, tmp_path: Path) -> None:
    """Without the SDK two of three images cannot be read: a partial run, exit 1. With the
    SDK set, on the same Prefect home, the R-JPEGs are read (not the cached skips)."""
    import shutil

    from tests._flir import build_fake_dirp, write_dji_rjpeg_standin
    from tests.test_thermal_read import CC

    if CC is None:
        pytest.skip("no C compiler to build the stand-in SDK")
    sdk = tmp_path / "tsdk"
    sdk.mkdir()
    build_fake_dirp(sdk, CC)
    dam = DamData(twin)
    epoch = tmp_path / "epoch"
    shutil.copytree(dam.epoch(dam.epoch_ids()[0]).path, epoch)
    tiffs = sorted((epoch / "thermal").iterdir())
    for extra in tiffs[1:]:
        extra.unlink()
    for k in (1, 2):
        write_dji_rjpeg_standin(epoch / "thermal" / f"DJI_900{k}_T.JPG")
    args = (
        "thermal", "detect", "--epoch", str(epoch), "--dam", str(dam.dam_config),
        "--transform", str(dam.truth.transform), "--out", str(tmp_path / "out"),
    )  # fmt: skip
    without = _cli(*args, cwd=tmp_path, env={"DAMWATCH_DJI_TSDK": ""})
    assert without.returncode == 1
    assert without.stderr.strip().splitlines()[-1] == (
        "damwatch: error: partial: 2 of 3 thermal images could not be read (see above); "
        "the anomalies cover the others only"
    )
    assert without.stderr.count("needs DJI Thermal SDK") == 2
    summary = json.loads(ThermalOutputs(tmp_path / "out").summary.read_text(encoding="utf-8"))
    assert summary["status"] == "partial" and summary["dji_sdk"]["library"] is None

    with_sdk = _cli(*args, cwd=tmp_path, env={"DAMWATCH_DJI_TSDK": str(sdk)})
    assert with_sdk.returncode == 0, with_sdk.stderr
    assert f"DJI Thermal SDK: {sdk / 'libdirp.so'} (sha256 " in with_sdk.stdout
    summary = json.loads(ThermalOutputs(tmp_path / "out").summary.read_text(encoding="utf-8"))
    assert summary["status"] == "complete" and summary["unreadable"] == {}
    assert summary["dji_sdk"]["named_by"] == "DAMWATCH_DJI_TSDK" and len(summary["dji_sdk"]["sha256"]) == 64
    # read now; with no wide image of their captures they cannot be posed, and say so
    assert set(summary["unposed"]) == {"DJI_9001_T.JPG", "DJI_9002_T.JPG"}
