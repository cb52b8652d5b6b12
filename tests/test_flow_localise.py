"""The localise flow and the fence on a two-flight twin; the remeasurement and fence CLIs."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from prefect.settings import PREFECT_TASKS_REFRESH_CACHE, temporary_settings

from damwatch import store
from damwatch.damconfig import load_dam_config
from damwatch.dataset import EpochData, LocaliseOutputs
from damwatch.fence.zones import Fence
from damwatch.ingest.dji import ImageMetadata
from damwatch.localise.outputs import load_summary
from damwatch.localise.summary import LocaliseSummary
from damwatch.localise.targets import ImageTargets
from damwatch.params import Params
from damwatch.synth.dji_metadata import write_dji_jpeg
from damwatch.synth.twin import label_owners
from tests.test_tasks_caching import storage_folder, stored_results

pytestmark = pytest.mark.usefixtures("prefect_server")  # the flows and the commands use its server
EPOCHS = ("2024-05-06", "2024-06-05")


def damwatch(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
        check=False,
    )


@pytest.fixture(scope="module")
def twin(three_flight_twin: Path) -> Path:
    """The session's three-flight twin; its first two flights are flown here."""
    return three_flight_twin


def _locate(args: tuple[Any, ...], *, refresh: bool) -> tuple[str, dict[str, Any]]:
    """Run the localise task of one image alone in a flow: its state's name and its document."""
    from prefect import flow

    from tasks.localise import localise_image_task

    @flow(name="locate", persist_result=False)
    def locate() -> tuple[str, dict[str, Any]]:
        state = localise_image_task.with_options(refresh_cache=refresh)(*args, return_state=True)
        return state.name, state.result()

    return locate()


@pytest.mark.flow
def test_fence_on_two_flights_of_the_twin(twin: Path, tmp_path: Path) -> None:
    from flows.localise import localise_flow

    tables = tmp_path / "tables"
    truth_t = twin / "truth" / "transform.json"
    runs = [
        localise_flow(
            twin / "epochs" / e,
            twin / "dam.yaml",
            truth_t,
            tmp_path / e,
            Params(),
            tables=tables,
            labels=EpochData(twin / "epochs" / e).labels,  # the true boxes: this tests placing people
        )
        for e in EPOCHS
    ]
    assert all(r.by_method["footpoint"] > 20 and r.by_method["laser"] >= 1 for r in runs)
    assert all(LocaliseSummary.from_json(r.to_json()) == r for r in runs)  # localise.json keeps it
    assert load_summary(LocaliseOutputs(tmp_path / EPOCHS[0])) == runs[0]

    cfg = load_dam_config(twin / "dam.yaml")
    fence = Fence.from_zones(cfg.fence_zones)
    people = pd.read_csv(twin / "truth" / "targets.csv").query("kind == 'person'")
    rule = dict(
        zip(
            zip(people["epoch"], people["id"], strict=True),
            fence.locate(people[["X", "Y", "Z"]].to_numpy()).rule,
            strict=True,
        )
    )
    who = label_owners(twin)
    for e in EPOCHS:
        targets = pd.read_csv(tmp_path / e / "targets.csv")
        alerts = pd.read_csv(tmp_path / e / "alerts.csv")
        seen = {who[(e, t)] for t in targets.loc[targets["method"] == "footpoint", "target_id"]}
        inside = alerts[alerts["status"] == "inside"]
        alarmed = {who[(e, t)] for t in inside.loc[inside["rule"] == "alarm", "target_id"]}
        flagged = {who[(e, t)] for t in inside["target_id"]}
        in_alarm = {p for p in seen if rule[(e, p)] == "alarm"}
        on_crest = {p for p in seen if rule[(e, p)] == "allowed"}
        assert in_alarm and on_crest, (e, in_alarm, on_crest)
        assert in_alarm <= alarmed, e  # every person seen in an alarm zone is alerted
        assert not on_crest & flagged, e  # and nobody on the crest road
    # the regular (P01) comes back to the same place on the downstream slope: a dwell record over both flights
    dwell = pd.read_csv(tmp_path / EPOCHS[1] / "dwell.csv")
    home = people[people["id"] == "P01"][["X", "Y"]].to_numpy().mean(axis=0)
    both = dwell[dwell["n_epochs"] == 2]
    assert (np.hypot(both["X"] - home[0], both["Y"] - home[1]) < 3.0).any()
    assert set(dwell["rule"].dropna()) <= {"allowed", "warn", "alarm", "none"}

    # the tables hold both flights; the GeoJSON is in the local frame
    stored = store.read(tables, "targets", dam=cfg.name)
    assert sorted(stored["epoch"].unique()) == list(EPOCHS)
    assert len(store.read(tables, "alerts", dam=cfg.name)) == sum(r.fence.alerts for r in runs if r.fence)
    doc = json.loads((tmp_path / EPOCHS[1] / "alerts.geojson").read_text())
    assert runs[1].fence is not None and doc["crs_note"] == "local dam frame, metres"
    assert len(doc["features"]) == runs[1].fence.alerts
    again = localise_flow(
        twin / "epochs" / EPOCHS[0], twin / "dam.yaml", truth_t, tmp_path / "again", Params(), tables=tables,
        labels=EpochData(twin / "epochs" / EPOCHS[0]).labels,
    )  # fmt: skip
    assert again.cached == again.images > 0 and again.targets == runs[0].targets
    assert pd.read_csv(tmp_path / "again" / "targets.csv").equals(
        pd.read_csv(tmp_path / EPOCHS[0] / "targets.csv")
    )
    # the same per-image tasks on a two-worker Dask cluster, computed afresh: the same bytes
    with temporary_settings({PREFECT_TASKS_REFRESH_CACHE: True}):
        on_dask = localise_flow(
            twin / "epochs" / EPOCHS[0], twin / "dam.yaml", truth_t, tmp_path / "dask", Params(),
            tables=tmp_path / "dask-tables", labels=EpochData(twin / "epochs" / EPOCHS[0]).labels,
            dask="local",
        )  # fmt: skip
    assert (on_dask.task_runner, on_dask.cached, on_dask.images) == ("local", 0, again.images)
    for name in ("targets.csv", "alerts.csv"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / EPOCHS[0] / name).read_bytes(), name

    # one task per image; its stored result is plain JSON: the image's rows, as the table holds them
    flight = EpochData(twin / "epochs" / EPOCHS[0])
    table = pd.read_csv(tmp_path / EPOCHS[0] / "targets.csv")
    image = flight.rgb_image(str(table.loc[table["method"] == "footpoint", "image"].iloc[0]))
    args = (
        image, flight.label_file(image.name), truth_t, flight.scan_if_any(), Params().ingest,
        Params().localise, cfg.name, EPOCHS[0],
    )  # fmt: skip
    hit_state, hit = _locate(args, refresh=False)
    fresh_state, fresh = _locate(args, refresh=True)
    assert (hit_state, fresh_state) == ("Cached", "Completed")
    assert hit == json.loads(json.dumps(fresh, allow_nan=False))
    assert hit in stored_results(storage_folder()).values()
    rows = pd.DataFrame(ImageTargets.from_record(hit).rows)
    mine = table[table["image"] == image.name]
    assert list(rows["target_id"]) == list(mine["target_id"]) and len(rows) >= 2  # the laser and a person
    np.testing.assert_allclose(rows[["X", "Y", "Z"]], mine[["X", "Y", "Z"]], rtol=0, atol=1e-12)

    # the fence on its own, from the tables (the last flight) and from a flight's targets.csv
    for source in (["--tables", str(tables)], ["--targets", str(tmp_path / EPOCHS[1] / "targets.csv")]):
        r = damwatch(
            "fence", "--dam", str(twin / "dam.yaml"), *source, "--out", str(tmp_path / "f"), cwd=tmp_path
        )
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(f"{runs[1].fence.alerts} alerts, ")
        assert len(pd.read_csv(tmp_path / "f" / "alerts.csv")) == runs[1].fence.alerts


def test_an_image_without_gimbal_tags_is_listed(twin: Path, tmp_path: Path) -> None:
    epoch = tmp_path / "E"
    (epoch / "rgb").mkdir(parents=True)
    src = twin / "epochs" / EPOCHS[0] / "rgb"
    for jpg in sorted(src.glob("*.JPG"))[:3]:
        (epoch / "rgb" / jpg.name).write_bytes(jpg.read_bytes())
    meta = ImageMetadata(
        lat_deg=29.6,
        lon_deg=106.5,
        abs_alt_m=360.0,
        width=80,
        height=60,
        make="DJI",
        datetime_original=datetime(2024, 5, 6, 10),
    )
    write_dji_jpeg(epoch / "rgb" / "DJI_0999_W.JPG", np.full((60, 80, 3), 90, np.uint8), meta)
    r = damwatch(
        "localise",
        "--epoch",
        str(epoch),
        "--dam",
        str(twin / "dam.yaml"),
        "--transform",
        str(twin / "truth" / "transform.json"),
        "--out",
        str(tmp_path / "out"),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "not located: DJI_0999_W.JPG image:" in r.stderr and "GimbalYawDegree" in r.stderr
    summary = json.loads((tmp_path / "out" / "localise.json").read_text())
    assert summary["images_used"] == 3
    assert [u["image"] for u in summary["unlocated"] if u["item"] == "image"] == ["DJI_0999_W.JPG"]
    # the nadir grid's images carry no laser range: said, and their detections still located
    assert (
        len(summary["no_laser_range"]) == 3 and "no laser range (LRFTargetDistance) in 3 images" in r.stderr
    )


@pytest.mark.parametrize(
    ("polygon", "message"),
    [
        ("[[0, 0], [10, 10], [10, 0], [0, 10]]", "zone 'z': invalid polygon (Self-intersection"),
        ("[[0, 0], [10, 10], [0, 0]]", "zone 'z': a polygon needs at least 3 distinct vertices"),
        ("[[0, 0], [5, 5], [10, 10]]", "zone 'z': invalid polygon"),
    ],
    ids=["self-intersecting", "open", "collinear"],
)
def test_fence_refuses_an_invalid_zone(tmp_path: Path, polygon: str, message: str) -> None:
    dam = tmp_path / "dam.yaml"
    dam.write_text(f"name: bad\nfence_zones:\n  - name: z\n    rule: alarm\n    polygon: {polygon}\n")
    out = tmp_path / "o"
    r = damwatch(
        "fence", "--dam", str(dam), "--targets", str(tmp_path / "t.csv"), "--out", str(out), cwd=tmp_path
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and "Traceback" not in r.stderr
    assert message in lines[0] and str(dam) in lines[0], lines[0]
    assert not out.exists()


def test_remeasure_reports_the_noise_floor_and_the_ratio(twin: Path, tmp_path: Path) -> None:
    truth_t = twin / "truth" / "transform.json"
    shifted = json.loads(truth_t.read_text())
    shifted["parameters"]["dx_m"] += 0.30  # a transform 30 cm off in X
    bad_t = tmp_path / "shifted.json"
    bad_t.write_text(json.dumps(shifted))
    reports = {}
    for name, t in (("truth", truth_t), ("shifted", bad_t)):
        r = damwatch(
            "remeasure",
            "--data",
            str(twin),
            "--transform",
            str(t),
            "--out",
            str(tmp_path / f"{name}.json"),
            "--per-gcp",
            "4",
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        reports[name] = json.loads((tmp_path / f"{name}.json").read_text())
    exact, off = reports["truth"], reports["shifted"]
    for key in (
        "mean_abs_dxy_m",
        "mean_abs_dz_m",
        "floor_mean_abs_dxy_m",
        "floor_mean_abs_dz_m",
        "n_measurements",
    ):
        assert key in exact
    assert exact["n_measurements"] == 4 * len(exact["gcps"]) == 56
    # the true transform is the noise floor; the floor is the sensors' error (decimetres)
    assert exact["ratio_dxy"] == pytest.approx(1.0) and exact["ratio_dz"] == pytest.approx(1.0)
    assert 0.02 < exact["floor_mean_abs_dxy_m"] < 0.3
    assert off["floor_mean_abs_dxy_m"] == pytest.approx(exact["floor_mean_abs_dxy_m"])
    assert off["ratio_dxy"] > 1.5 and off["ratio_dz"] == pytest.approx(1.0, abs=0.01)
    assert exact["pedestrians"]["n_measurements"] > 0 and exact["pedestrians"]["ratio_dxy"] == pytest.approx(
        1.0
    )
    gcp = exact["gcps"][0]
    assert set(gcp) >= {"name", "n", "mean_abs_dx_m", "mean_abs_dy_m", "mean_abs_dxy_m", "mean_abs_dz_m"}


def test_user_mistakes_in_the_flows_show_no_traceback(twin: Path, tmp_path: Path) -> None:
    epoch = twin / "epochs" / EPOCHS[0]
    r = damwatch(
        "localise", "--epoch", str(epoch), "--dam", str(twin / "dam.yaml"),
        "--transform", str(tmp_path / "none.json"), "--out", str(tmp_path / "o"), cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        f"damwatch: error: {tmp_path / 'none.json'}: no such file"
    ]
    r = damwatch(
        "localise", "--epoch", str(epoch), "--dam", str(twin / "dam.yaml"),
        "--transform", str(twin / "truth" / "transform.json"), "--surface", str(tmp_path / "none.ply"),
        "--out", str(tmp_path / "o"), cwd=tmp_path,
    )  # fmt: skip
    assert (
        r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "none.ply: no such file" in r.stderr
    )
    # a mistake found inside a flow run: Prefect's log lines, but no traceback
    r = damwatch(
        "sfm",
        "--epoch",
        str(tmp_path / "nowhere"),
        "--dam",
        str(twin / "dam.yaml"),
        "--out",
        str(tmp_path / "s"),
        cwd=tmp_path,
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr
    errors = [line for line in r.stderr.splitlines() if line.startswith("damwatch: error: ")]
    assert len(errors) == 1 and "nowhere" in errors[0]
