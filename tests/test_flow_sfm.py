"""The sfm flow on a zero-noise twin: bad images listed, cameras exact after registration, caching."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from damwatch.params import Params, SensorParams

pytestmark = [pytest.mark.flow, pytest.mark.usefixtures("prefect_server")]


@pytest.fixture(scope="module")
def flawed_twin(exact_twin: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's exact twin with two bad images added to its flight."""
    out = tmp_path_factory.mktemp("flawed") / "D"
    shutil.copytree(exact_twin, out, copy_function=shutil.copyfile)
    rgb = out / "epochs" / "2024-05-06" / "rgb"
    data = (rgb / "DJI_0003_W.JPG").read_bytes()
    (rgb / "DJI_9001_W.JPG").write_bytes(data[: len(data) // 3])  # a truncated copy
    cv2.imwrite(str(rgb / "DJI_9002_W.JPG"), np.full((60, 80, 3), 128, np.uint8))  # no GPS at all
    return out


def test_sfm_flow_registers_exactly_and_lists_bad_images(flawed_twin: Path, tmp_path: Path) -> None:
    from flows.sfm import sfm_flow

    epoch = flawed_twin / "epochs" / "2024-05-06"
    params = Params.model_validate(
        {
            "ingest": {"lever_arm_m": list(SensorParams().lever_arm_m)},
            "sfm": {"registration": {"observations": "odm"}},  # the exact marker projections
        }
    )
    out = tmp_path / "out"
    res = sfm_flow(epoch, flawed_twin / "dam.yaml", out, params)
    assert {re.search(r"DJI_\d+_W\.JPG", s).group(0) for s in res.skipped} == {  # type: ignore[union-attr]
        "DJI_9001_W.JPG",
        "DJI_9002_W.JPG",
    }
    n_good = len(list((epoch / "rgb").glob("*_W.JPG"))) - 2  # the zoom shots are not mapped
    assert res.registered >= 0.98 * n_good and res.images == n_good + 2
    assert res.zoom_images == len(list((epoch / "rgb").glob("*_Z.JPG"))) > 0

    reg = json.loads((out / "registration.json").read_text())
    assert reg["aligned_to"] == "gcps" and reg["images"]["mean_reprojection_error_px"] < 1.0
    # the run's settings are recorded: built-in defaults (no file), with the options given
    assert reg["params_file"] is None and reg["params"]["sfm"]["registration"]["observations"] == "odm"
    # crest GCPs: the RTK block's level kept within the prior, the tilt the GCPs gave it said
    level = reg["registration_level"]
    assert reg["registration_mode"] == "levelled" and level["sigma_arcsec"] == pytest.approx(20)
    assert all(abs(t) < 3 * 20 for t in level["tilt_arcsec"])
    with (flawed_twin / "truth" / "cameras.csv").open() as fh:
        truth = {Path(r["image"]).name: np.array([float(r[k]) for k in "XYZ"]) for r in csv.DictReader(fh)}
    with (out / "control_pairs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["name", "lat", "lon", "h", "X", "Y", "Z", "role"]
    err = np.array([np.array([float(r[k]) for k in "XYZ"]) - truth[r["name"]] for r in rows])
    # registered camera centres against the truth: centimetres with the tiny profile's
    # 800 px images (12 cm pixels on the ground)
    dist = np.linalg.norm(err, axis=1)
    assert np.sqrt((dist**2).mean()) < 0.04 and dist.max() < 0.15
    for name in ("transform.json", "transform_gcp.json", "cloud_local.ply", "cameras.csv"):
        assert (out / name).is_file(), name
    assert (out / "sfm" / "sparse" / "0").is_dir()
    # the boards the registration found, by image: what the detector must not take for people
    from damwatch.detect.boards import read_board_sightings

    boards = read_board_sightings(out / "gcp_boards.csv")
    listed = {(ln.split()[6], ln.split()[5]) for ln in (epoch / "gcp_list.txt").read_text().splitlines()[1:]}
    seen = {(g, image) for image, rows in boards.items() for g, _, _ in rows}
    assert len(seen) >= 10 and seen <= listed  # the odm observations: the twin's own list

    again = sfm_flow(epoch, flawed_twin / "dam.yaml", out, params)
    assert again.sfm_cached is True and again.transform_cached is True

    # the cached result outlived its work folder: the reconstruction runs again
    shutil.rmtree(out / ".cache")
    third = sfm_flow(epoch, flawed_twin / "dam.yaml", out, params)
    assert third.sfm_cached is False and third.registered == res.registered
    assert (out / "sfm" / "sparse" / "0").is_dir()


def test_without_gcps_the_model_is_aligned_to_gnss_only(exact_twin: Path, tmp_path: Path) -> None:
    from flows.sfm import sfm_flow

    out = tmp_path / "out"
    res = sfm_flow(
        exact_twin / "epochs" / "2024-05-06", exact_twin / "dam.yaml", out, Params(), use_gcps=False
    )
    reg = json.loads((out / "registration.json").read_text())
    assert reg["aligned_to"] == "gnss" and "no transform fitted" in reg["note"]
    assert res.transform is None and not (out / "transform.json").exists()
    # the twin's flight holds ODM's gcp_list.txt: the run says it was left out, and why
    gcp_list = exact_twin / "epochs" / "2024-05-06" / "gcp_list.txt"
    assert res.notes == (
        f"{gcp_list} (ODM's GCP list) was found but not used: --no-gcps was given",
        reg["note"],
    )
    assert reg["unused_gcp_files"] == list(res.notes[:1])


def test_a_gcp_list_in_the_wrong_zone_is_a_clear_error(exact_twin: Path, tmp_path: Path) -> None:
    from damwatch.errors import ProjectionError
    from flows.sfm import sfm_flow

    epoch = tmp_path / "epoch"
    shutil.copytree(exact_twin / "epochs" / "2024-05-06", epoch, copy_function=shutil.copyfile)
    gcp_list = epoch / "gcp_list.txt"
    lines = gcp_list.read_text().splitlines()
    gcp_list.write_text("\n".join(["WGS84 UTM 47N", *lines[1:]]) + "\n")  # the dam lies in UTM 48
    params = Params.model_validate({"sfm": {"registration": {"observations": "odm"}}})
    shutil.copy(exact_twin / "dam.yaml", tmp_path / "dam.yaml")
    shutil.copy(exact_twin / "gcps.csv", tmp_path / "gcps.csv")
    dam = tmp_path / "dam.yaml"
    with pytest.raises(ProjectionError, match=r"zone|CRS"):
        sfm_flow(epoch, dam, tmp_path / "out", params)
