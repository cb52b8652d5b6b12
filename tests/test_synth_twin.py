"""The digital twin: layout, determinism, exact geometry at zero noise, metadata, labels, SfM."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from damwatch.camera import Intrinsics, Pose, project
from damwatch.dataset import DamData
from damwatch.ingest import read_dji_metadata
from damwatch.params import SensorParams, SynthParams
from damwatch.synth.flight import PROFILES
from damwatch.synth.twin import build_world, plan_epoch, render_epoch
from damwatch.transform.io import read_transform

SEED = 1


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _synth(out: Path, seed: int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "cli",
            "synth",
            "--dam",
            "case1",
            "--profile",
            "tiny",
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=out.parent,
    )


def test_layout(tiny_twin: Path) -> None:
    epoch = tiny_twin / "epochs" / "2024-05-06"
    for rel in (
        "dam.yaml",
        "gcps.csv",
        "truth/transform.json",
        "truth/check_points.csv",
        "truth/cameras.csv",
        "truth/targets.csv",
        "truth/boxes.csv",
        "truth/seepage.geojson",
        "truth/synth.json",
    ):
        assert (tiny_twin / rel).is_file(), rel
    rgb = sorted((epoch / "rgb").glob("*_W.JPG"))
    assert 16 <= len(rgb) <= 30
    assert len(list((epoch / "thermal").glob("*_T.tif"))) == len(rgb)
    assert len(list((epoch / "labels").glob("*_W.txt"))) == len(rgb)
    zoom = sorted((epoch / "rgb").glob("*_Z.JPG"))
    assert len(zoom) == 8 == len(list((epoch / "labels").glob("*_Z.txt")))  # one per person
    assert (epoch / "scan" / "scan.ply").stat().st_size > 0 and (
        epoch / "scan" / "scan.las"
    ).stat().st_size > 0
    assert (epoch / "gcp_list.txt").read_text().splitlines()[0] == "EPSG:4544"
    with (tiny_twin / "truth" / "check_points.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 1000 and list(rows[0]) == ["name", "lat", "lon", "h", "X", "Y", "Z"]
    z = np.array([float(r["Z"]) for r in rows])
    assert z.min() < 290 and z.max() > 400  # ground to above the highest flight
    with (tiny_twin / "truth" / "targets.csv").open() as fh:
        kinds = {r["kind"] for r in csv.DictReader(fh)}
    assert kinds == {"gcp", "person", "distractor", "seepage"}
    # the truth transform maps the check points exactly
    truth, _, _ = read_transform(tiny_twin / "truth" / "transform.json")
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    h = np.array([float(r["h"]) for r in rows])
    local = np.array([[float(r[k]) for k in "XYZ"] for r in rows])
    assert np.abs(truth.forward(lat, lon, h) - local).max() < 1e-3


def test_a_zoom_shot_frames_its_person_at_the_laser_point(tiny_twin: Path) -> None:
    """Each person gets a zoom shot: the zoom camera's metadata (source, focal length, the
    laser's range), the person standing at the frame's centre, a sixth of it tall."""
    epoch = tiny_twin / "epochs" / "2024-05-06"
    boxes = pd.read_csv(tiny_twin / "truth" / "boxes.csv")
    targets = pd.read_csv(tiny_twin / "truth" / "targets.csv")
    people = set(targets.loc[(targets["kind"] == "person") & (targets["epoch"] == "2024-05-06"), "id"])
    framed = set()
    for path in sorted((epoch / "rgb").glob("*_Z.JPG")):
        meta = read_dji_metadata(path)
        assert meta.image_source == "ZoomCamera" and meta.focal_length_mm is not None
        assert meta.lrf_distance_m is not None and 29 < meta.lrf_distance_m < 61
        w, h = meta.width or 0, meta.height or 0
        assert (w, h) == (1022, 766)  # the zoom's 5184 x 3888 scaled as the wide's 4056 -> 800
        mine = boxes[boxes["image"] == path.name]
        cx, cy = (mine["x_min"] + mine["x_max"]) / 2, (mine["y_min"] + mine["y_max"]) / 2
        centred = mine[(abs(cx - w / 2) < 0.1 * w) & (abs(cy - h / 2) < 0.15 * h)]
        assert len(centred) == 1, path.name
        person = centred.iloc[0]
        assert 0.08 * h < person["y_max"] - person["y_min"] < 0.25 * h  # a sixth, as it stands or leans
        framed.add(person["id"])
    assert framed == people


def test_same_seed_same_bytes_other_seed_other_flight(tiny_twin: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    assert _synth(again, SEED).returncode == 0
    assert _hashes(again) == _hashes(tiny_twin)
    other = build_world(SynthParams(seed=SEED + 1))
    first = plan_epoch(other, 0)
    mine = plan_epoch(build_world(SynthParams(seed=SEED)), 0)
    assert [c.center_m for c in first.captures if c.kind == "inspection"] != [
        c.center_m for c in mine.captures if c.kind == "inspection"
    ]
    assert not np.array_equal(other.scene.grid_z_m, mine.scene.grid_z_m)


@pytest.fixture(scope="module")
def exact() -> tuple:  # type: ignore[type-arg]
    params = SynthParams(seed=SEED, sensors=SensorParams().exact())
    world = build_world(params)
    return params, world, plan_epoch(world, 0)


def test_gcp_projects_to_its_detected_marker_centre(exact: tuple) -> None:  # type: ignore[type-arg]
    from damwatch.synth.flight import aim
    from damwatch.synth.render import render_rgb
    from damwatch.synth.twin import _overlay

    _, world, content = exact
    cam = PROFILES["tiny"].rgb_camera()
    options = cv2.aruco.DetectorParameters()
    options.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), options)
    errors = []
    for m in world.markers[:6]:
        c = np.asarray(m.center_m) + np.array([8.0, -10.0, 22.0])
        pose = Pose.from_gimbal(c, *aim(c, np.asarray(m.center_m)))
        img = render_rgb(content.scene, cam, pose, albedo_override=_overlay(world, content)).image
        corners, ids, _ = detector.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        assert ids is not None and m.marker_id in ids.ravel()
        found = corners[list(ids.ravel()).index(m.marker_id)][0] + 0.5  # OpenCV centres → corner convention
        uv, _, _ = project(cam, pose, m.corners_m())
        assert np.abs(found - uv).max() < 0.5
        # the marker's centre: where its diagonals cross in the image
        h = cv2.getPerspectiveTransform(
            np.float32([[0, 0], [1, 0], [1, 1], [0, 1]]), found.astype(np.float32)
        )
        centre = cv2.perspectiveTransform(np.float32([[[0.5, 0.5]]]), h)[0, 0]
        true_uv, _, _ = project(cam, pose, np.asarray(m.center_m)[None, :])
        errors.append(float(np.linalg.norm(centre - true_uv[0])))
    assert max(errors) < 0.5


def test_zero_noise_metadata_laser_and_round_trip(exact: tuple, tmp_path: Path) -> None:  # type: ignore[type-arg]
    params, world, content = exact
    shots = [c for c in content.captures if c.kind == "inspection"][:2] + content.captures[:1]
    dam = DamData(tmp_path)
    files = render_epoch(world, replace(content, captures=shots), dam, log=lambda _line: None)
    for cap, written in zip(shots, files.metadata, strict=True):
        read = read_dji_metadata(dam.epoch(content.epoch).rgb_image(f"{cap.name}_W.JPG"))
        # what the reader sees is what was written, to DJI's printed precision
        assert read.lat_deg == pytest.approx(written.lat_deg, abs=1e-9)
        assert read.lon_deg == pytest.approx(written.lon_deg, abs=1e-9)
        assert read.abs_alt_m == pytest.approx(written.abs_alt_m, abs=1e-3)
        assert read.gimbal_yaw_deg == pytest.approx(written.gimbal_yaw_deg, abs=0.005)
        assert read.gimbal_pitch_deg == pytest.approx(written.gimbal_pitch_deg, abs=0.005)
        assert read.rtk_flag == 50 and read.width == 800 and read.height == 600
        # zero noise: the antenna position is the camera centre less the lever arm, exactly
        from damwatch.synth.sensors import antenna_position

        lat, _, h = world.truth.inverse(antenna_position(cap, params.sensors.lever_arm_m)[None, :])
        assert written.lat_deg == pytest.approx(lat[0], abs=1e-12)
        assert written.abs_alt_m == pytest.approx(h[0], abs=1e-9)
        if cap.target is None:
            assert written.lrf_distance_m is None
            continue
        target = dict(
            [(m.name, np.asarray(m.center_m)) for m in world.markers]
            + [(o.name, o.centre_m) for o in content.people]
            + [(p.name, np.asarray(p.center_m)) for p in content.patches]
        )[cap.target]
        pose = Pose.from_gimbal(cap.center_m, cap.azimuth_deg, cap.pitch_deg, cap.roll_deg)
        from damwatch.synth.twin import _laser_range

        assert written.lrf_distance_m == pytest.approx(_laser_range(content.scene, pose), abs=1e-9)
        t_local = world.truth.forward(
            [written.lrf_target_lat_deg], [written.lrf_target_lon_deg], [written.lrf_target_abs_alt_m]
        )[0]
        hit = np.asarray(cap.center_m) + written.lrf_distance_m * pose.optical_axis
        assert np.linalg.norm(t_local - hit) < 1e-3  # the target DJI would compute
        if cap.target.startswith("GCP"):
            assert np.linalg.norm(hit - target) < 0.01  # the laser lands on the aimed point


def test_footpoints_sit_at_the_bottom_of_oblique_boxes(tiny_twin: Path) -> None:
    with (tiny_twin / "truth" / "boxes.csv").open() as fh:
        boxes = list(csv.DictReader(fh))
    with (tiny_twin / "truth" / "targets.csv").open() as fh:
        feet = {
            r["id"]: np.array([float(r[k]) for k in "XYZ"])
            for r in csv.DictReader(fh)
            if r["kind"] == "person"
        }
    with (tiny_twin / "truth" / "cameras.csv").open() as fh:
        cams = {Path(r["image"]).name: r for r in csv.DictReader(fh)}
    truth, _, _ = read_transform(tiny_twin / "truth" / "transform.json")
    rgb = tiny_twin / "epochs" / "2024-05-06" / "rgb"
    checked, zoomed = 0, 0
    for b in boxes:
        c = cams[b["image"]]
        if float(c["pitch_deg"]) < -60 or int(b["visible_px"]) < 40:
            continue  # nadir views see people from above: the foot is not the box's bottom
        focal = read_dji_metadata(rgb / b["image"]).focal_length_mm  # a zoom shot's
        cam = PROFILES["tiny"].zoom_camera(focal) if focal else PROFILES["tiny"].rgb_camera()
        zoomed += focal is not None
        centre = np.array([float(c[k]) for k in "XYZ"])
        az = float(truth.local_azimuth_deg(float(c["yaw_deg"]), float(c["lat"]), float(c["lon"])))
        pose = Pose.from_gimbal(centre, az, float(c["pitch_deg"]), float(c["roll_deg"]))
        uv, _, _ = project(cam, pose, feet[b["id"]][None, :])
        x0, y0, x1, y1 = (float(b[k]) for k in ("x_min", "y_min", "x_max", "y_max"))
        assert x0 - 1 <= uv[0, 0] <= x1 + 1
        # the feet are boxes ~0.25 m deep, strides ~0.2 m: the box's bottom is the nearest
        # toe, so the footpoint lies within the bottom quarter of the box, not at its centre
        assert y1 - 0.25 * (y1 - y0) - 1 <= uv[0, 1] <= y1 + 1, (b, uv)
        checked += 1
    assert checked >= 5 and zoomed >= 5


def test_yolo_labels_match_the_boxes(tiny_twin: Path) -> None:
    with (tiny_twin / "truth" / "boxes.csv").open() as fh:
        boxes = list(csv.DictReader(fh))
    labels = tiny_twin / "epochs" / "2024-05-06" / "labels"
    n = sum(len(p.read_text().splitlines()) for p in labels.glob("*.txt"))
    assert n == len(boxes) > 20
    for line in (labels / boxes[0]["image"].replace(".JPG", ".txt")).read_text().splitlines():
        cls, *vals = line.split()
        assert cls == "0" and all(0 <= float(v) <= 1 for v in vals)


def test_pycolmap_registers_the_tiny_flight(tiny_twin: Path, tmp_path: Path) -> None:
    """Proof that the texture carries SfM: pycolmap (through damwatch's sfm stage) registers the flight.

    Without priors and from a guess without distortion: the final adjustment finds the lens's.
    """
    from damwatch.camera import h20t_wide
    from damwatch.params import SfmParams
    from damwatch.sfm.reconstruct import ImageInput, read_report, reconstruct

    images = sorted((tiny_twin / "epochs" / "2024-05-06" / "rgb").glob("*_W.JPG"))
    guess = h20t_wide(distortion=(0.0, 0.0, 0.0, 0.0)).scaled(800)
    params = SfmParams(use_pose_priors=False, max_num_features=3000)
    model = reconstruct([ImageInput(p, guess) for p in images], tmp_path / "sfm", params)
    assert len(model.views) >= 0.9 * len(images)
    errors = [v.reprojection_error_px for v in model.views.values()]
    assert float(np.mean(errors)) < 1.0
    assert model.frame == "arbitrary" and "final_ba" in read_report(tmp_path / "sfm")["timings_s"]

    def shift_px(cam: Intrinsics, xy: np.ndarray) -> np.ndarray:  # the distortion's displacement
        return cam.to_pixels(xy) - (xy * [cam.fx, cam.fy] + [cam.cx, cam.cy])

    true = h20t_wide().scaled(800)
    corners = true.from_pixels([[20.0, 20.0], [780.0, 20.0], [20.0, 580.0], [780.0, 580.0]])
    found = next(iter(model.views.values())).camera
    expected = np.linalg.norm(shift_px(true, corners), axis=1)
    miss = np.linalg.norm(shift_px(found, corners) - shift_px(true, corners), axis=1)
    assert expected.min() > 2.0 and miss.max() < 0.5 * expected.min(), (expected, miss)


def test_epochs_evolve(exact: tuple) -> None:  # type: ignore[type-arg]
    _, world, first = exact
    second = plan_epoch(world, 1)
    a = {p.name: p for p in first.patches}
    b = {p.name: p for p in second.patches}
    assert b["S01"].area_m2 > a["S01"].area_m2 and b["S01"].center_m == a["S01"].center_m  # grows in place
    assert "S02" in b and "S02" not in a  # appears
    assert "S03" in a and "S03" not in b  # vanishes
    regular = np.linalg.norm(first.people[0].footpoint_m[:2] - second.people[0].footpoint_m[:2])
    assert regular < 6.0  # the regular comes back to the same spot
    moved = [
        np.linalg.norm(p.footpoint_m[:2] - q.footpoint_m[:2])
        for p, q in zip(first.people[1:], second.people[1:], strict=True)
    ]
    assert np.median(moved) > 5.0  # the others move


def test_seepage_truth_is_on_the_downstream_face(tiny_twin: Path) -> None:
    doc = json.loads((tiny_twin / "truth" / "seepage.geojson").read_text())
    from damwatch.synth.scene import DamGeometry

    g = DamGeometry.preset("case1")
    kinds = {f["properties"]["kind"] for f in doc["features"]}
    assert kinds == {"seepage", "wet_soil", "cool_spot", "damp_hollow"}
    for f in doc["features"]:
        ring = np.array(f["geometry"]["coordinates"][0])
        if f["properties"]["kind"] in ("seepage", "wet_soil"):  # wet soil: cool on the face, not seepage
            assert ring[:, 1].min() > g.crest_width_m / 2 and ring[:, 1].max() < g.downstream_toe_y_m + 1
        else:  # cool spots and damp hollows lie off the dam
            inside_dam = (
                (ring[:, 1] > g.upstream_toe_y_m)
                & (ring[:, 1] < g.drain_edges_y_m[3])
                & (np.abs(ring[:, 0]) < g.crest_length_m / 2)
            )
            assert not inside_dam.any()


def test_image_width_keeps_the_profiles_flight_plan() -> None:
    base = build_world(SynthParams(profile="small"))
    narrow = build_world(SynthParams(profile="small", image_width=800))
    assert base.profile.rgb_camera().width == PROFILES["small"].image_width == 1600
    cam = narrow.profile.rgb_camera()
    assert cam.width == 800 and cam.fx == pytest.approx(base.profile.rgb_camera().fx / 2, rel=1e-3)
    # the same shots from the same places: only the pixels change
    a, b = plan_epoch(base, 0).captures, plan_epoch(narrow, 0).captures
    assert [c.center_m for c in a] == [c.center_m for c in b] and len(a) == 48 + 8  # 8 zoom shots
    assert narrow.profile.thermal_width == base.profile.thermal_width


def test_image_width_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError, match="image_width"):
        SynthParams(profile="full", image_width=100)
