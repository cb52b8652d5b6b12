"""Target localisation: exact on a zero-noise twin, Eq. 12/13 against the general model, σ by Monte Carlo."""

from __future__ import annotations

import dataclasses
import json
from datetime import datetime
from pathlib import Path

import numpy as np
import open3d as o3d
import pandas as pd
import pytest

from damwatch.camera import Pose, pixel_rays, project
from damwatch.errors import ImageMetadataError, InputFileError
from damwatch.ingest.dji import ImageMetadata, ImageRecord
from damwatch.localise.capture import CaptureGeometry, capture_geometry
from damwatch.localise.detections import Detection, read_yolo_folder
from damwatch.localise.locate import (
    LocalisationError,
    SensorSigmas,
    laser_point,
    locate_by_laser,
    locate_by_offsets,
    locate_by_ray,
    nadir_offset_points,
)
from damwatch.localise.surface import Surface
from damwatch.localise.targets import ImageTargets, localise_flight, localise_image, targets_table
from damwatch.params import LocaliseParams, SensorParams, SynthParams
from damwatch.synth.remeasure import simulate_remeasurement
from damwatch.synth.sensors import observe
from damwatch.synth.twin import TwinWorld, build_world, plan_epoch

LEVER = SensorParams().lever_arm_m
GNSS = (0.012, 0.017)


@pytest.fixture(scope="module")
def exact_world() -> TwinWorld:
    return build_world(SynthParams(seed=1, sensors=SensorParams().exact()))


@pytest.fixture(scope="module")
def noisy_world() -> TwinWorld:
    return build_world(SynthParams(seed=1))


def _geometry(meta: ImageMetadata, world: TwinWorld, name: str = "img.JPG") -> CaptureGeometry:
    return capture_geometry(name, meta, world.truth, lever_arm_m=LEVER, gnss_sigma_m=GNSS)


def _cast(world: TwinWorld, origins: np.ndarray, rays: np.ndarray) -> np.ndarray:
    data = np.hstack([origins, rays]).astype(np.float32)
    t = world.scene.raycasting_scene().cast_rays(o3d.core.Tensor(data))["t_hit"].numpy().astype(np.float64)
    return origins + t[:, None] * rays


# ---------------------------------------------------------------------- zero noise
def test_laser_returns_the_gcp_centre_on_a_zero_noise_twin(exact_world: TwinWorld) -> None:
    shots = simulate_remeasurement(exact_world, per_gcp=3)
    assert len(shots) == 3 * len(exact_world.markers)
    err = np.array([laser_point(_geometry(s.meta, exact_world)) - np.array(s.true_m) for s in shots])
    assert np.abs(err).max() < 1e-3


def test_ray_returns_the_surface_point_on_a_zero_noise_twin(exact_world: TwinWorld) -> None:
    world = exact_world
    surface = Surface.from_mesh(world.scene.vertices_m, world.scene.triangles)
    camera = world.profile.rgb_camera()
    rng = np.random.default_rng(4)
    content = plan_epoch(world, 0)
    checked = 0
    for cap in [c for c in content.captures if c.kind in ("nadir", "oblique", "far")][::3]:
        meta, _ = observe(
            cap,
            world.truth,
            world.params.sensors,
            rng,
            image_name=cap.name,
            width=camera.width,
            height=camera.height,
            when=datetime(2024, 5, 6),
            takeoff_h_m=0.0,
        )
        pose = Pose.from_gimbal(cap.center_m, cap.azimuth_deg, cap.pitch_deg, cap.roll_deg)
        uv = rng.uniform([0, 0], [camera.width, camera.height], (40, 2))
        truth = _cast(world, np.repeat(pose.center_m[None, :], len(uv), 0), pixel_rays(camera, pose, uv))
        got = locate_by_ray(_geometry(meta, world), camera, uv, surface, SensorSigmas())
        ok = np.isfinite(truth).all(axis=1)
        assert got.found[ok].all()
        assert np.abs(got.points_m[ok] - truth[ok]).max() < 1e-3, cap.name
        checked += int(ok.sum())
    assert checked > 100


# ---------------------------------------------------------------------- Eq. 12 / 13 vs the general model
def _flat(z: float = 0.0, half: float = 500.0) -> Surface:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return Surface.from_mesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def _capture(pitch: float, *, range_m: float | None = 60.0, height: float = 60.0) -> CaptureGeometry:
    return CaptureGeometry(
        image="x.JPG",
        antenna_m=np.array([12.0, -7.0, height]),
        lever_arm_m=(0.0, 0.0, 0.0),
        heading_deg=37.0,
        azimuth_deg=37.0,
        pitch_deg=pitch,
        roll_deg=0.0,
        range_m=range_m,
        gnss_sigma_m=GNSS,
    )


def test_eq12_is_the_general_model_at_the_principal_point(exact_world: TwinWorld) -> None:
    camera = exact_world.profile.rgb_camera()
    for pitch in (-90.0, -60.0, -30.0):
        g = _capture(pitch, range_m=60.0 / np.sin(np.radians(-pitch)))
        ray = locate_by_ray(g, camera, [[camera.cx, camera.cy]], _flat(), SensorSigmas())
        assert np.abs(ray.points_m[0] - laser_point(g)).max() < 1e-6


def test_eq13_agrees_with_the_general_model_at_nadir_and_drifts_off_it(exact_world: TwinWorld) -> None:
    camera = exact_world.profile.rgb_camera()
    uv = np.stack(np.meshgrid(np.linspace(0, camera.width, 9), np.linspace(0, camera.height, 7)), -1).reshape(
        -1, 2
    )
    nadir = _capture(-90.0)
    general = locate_by_ray(nadir, camera, uv, _flat(), SensorSigmas()).points_m
    assert np.abs(nadir_offset_points(nadir, camera, uv) - general).max() < 1e-3
    # 5° off nadir the level-plane scaling is no longer exact: centimetres at the corners
    tilted = _capture(-85.0, range_m=60.0 / np.sin(np.radians(85.0)))
    general = locate_by_ray(tilted, camera, uv, _flat(), SensorSigmas()).points_m
    drift = np.linalg.norm(nadir_offset_points(tilted, camera, uv) - general, axis=1)
    assert drift.max() > 0.05 and drift[np.argmin(np.linalg.norm(uv - [camera.cx, camera.cy], axis=1))] < 1e-3


def test_laser_without_a_range_is_refused() -> None:
    with pytest.raises(LocalisationError, match=r"x\.JPG: no laser range"):
        laser_point(_capture(-90.0, range_m=None))


# ---------------------------------------------------------------------- uncertainty
def test_laser_covariance_matches_the_twins_noise(noisy_world: TwinWorld) -> None:
    sensors = noisy_world.params.sensors
    sig = SensorSigmas(
        yaw_deg=sensors.gimbal_yaw_deg,
        pitch_deg=sensors.gimbal_pitch_roll_deg,
        roll_deg=sensors.gimbal_pitch_roll_deg,
        heading_deg=sensors.gimbal_yaw_deg,
    )
    shots = simulate_remeasurement(noisy_world, per_gcp=25)
    z2 = []
    for s in shots:
        found = locate_by_laser(_geometry(s.meta, noisy_world), sig)
        e = found.points_m[0] - np.array(s.true_m)
        z2.append(e @ np.linalg.solve(found.cov_m2[0], e) / 3)
    # the Mahalanobis distances of 350 shots: their mean is 1 where the covariance is right
    assert 0.85 < float(np.mean(z2)) < 1.15


def test_ray_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(7)
    camera = build_world(SynthParams(seed=1)).profile.rgb_camera()
    g0 = _capture(-50.0)
    sig = SensorSigmas(pixel_px=1.5)
    uv = np.array([[300.0, 420.0]])
    predicted = locate_by_ray(g0, camera, uv, _flat(), sig).cov_m2[0]
    draws = []
    for _ in range(600):
        d = rng.normal(size=7)
        g = dataclasses.replace(
            g0,
            antenna_m=g0.antenna_m + d[:3] * np.array([GNSS[0], GNSS[0], GNSS[1]]),
            heading_deg=g0.heading_deg + d[3] * sig.heading_deg,
            azimuth_deg=g0.azimuth_deg + d[4] * sig.yaw_deg,
            pitch_deg=g0.pitch_deg + d[5] * sig.pitch_deg,
            roll_deg=g0.roll_deg + d[6] * sig.roll_deg,
        )
        q = uv + rng.normal(size=(1, 2)) * sig.pixel_px
        draws.append(locate_by_ray(g, camera, q, _flat(), sig).points_m[0])
    empirical = np.cov(np.array(draws).T)
    assert np.allclose(np.sqrt(np.diag(empirical)), np.sqrt(np.diag(predicted)), rtol=0.12)


def test_transform_covariance_is_added() -> None:
    g = _capture(-90.0)
    extra = np.diag([1e-4, 4e-4, 9e-4])
    a = locate_by_laser(g, SensorSigmas()).cov_m2[0]
    b = locate_by_laser(g, SensorSigmas(), transform_cov_m2=extra).cov_m2[0]
    assert np.allclose(b - a, extra)


def test_offsets_covariance_grows_with_the_pixel_offset(exact_world: TwinWorld) -> None:
    camera = exact_world.profile.rgb_camera()
    found = locate_by_offsets(_capture(-90.0), camera, [[camera.cx, camera.cy], [10.0, 10.0]], SensorSigmas())
    centre, corner = np.trace(found.cov_m2[0]), np.trace(found.cov_m2[1])
    assert corner > centre > 0


# ---------------------------------------------------------------------- bad input and the flight table
def test_missing_gimbal_tags_name_the_tag(exact_world: TwinWorld) -> None:
    meta = ImageMetadata(lat_deg=29.6, lon_deg=105.5, abs_alt_m=400.0, gimbal_pitch_deg=-90.0)
    with pytest.raises(ImageMetadataError, match=r"DJI_0009_W\.JPG, tag 'GimbalYawDegree': missing"):
        _geometry(meta, exact_world, "DJI_0009_W.JPG")


def _three_shots_and_two_flawed(world: TwinWorld) -> tuple[list[ImageRecord], list[Detection], list]:  # type: ignore[type-arg]
    """Three laser shots at GCPs, one image without gimbal tags, one without a range; a
    detection around the principal point of each (the laser gives its centre)."""
    camera = world.profile.rgb_camera()
    shots = simulate_remeasurement(world, per_gcp=1)[:3]
    records = [ImageRecord(Path(f"S{k}.JPG"), s.meta) for k, s in enumerate(shots)]
    records.append(ImageRecord(Path("NOGIMBAL.JPG"), dataclasses.replace(shots[0].meta, gimbal_yaw_deg=None)))
    no_range = dataclasses.replace(shots[1].meta, lrf_distance_m=None)
    records.append(ImageRecord(Path("NORANGE.JPG"), no_range))
    box = Detection("person", (camera.cx - 5, camera.cy - 20, camera.cx + 5, camera.cy + 2))
    return records, [box], shots


def test_flight_table_lists_what_it_could_not_locate(exact_world: TwinWorld, tmp_path: Path) -> None:
    world = exact_world
    camera = world.profile.rgb_camera()
    records, boxes, shots = _three_shots_and_two_flawed(world)
    detections = {r.path.name: boxes for r in records}
    res = localise_flight(
        records,
        world.truth,
        detections=detections,
        intrinsics_for=lambda _m: camera,
        surface=None,
        params=LocaliseParams(),
        lever_arm_m=LEVER,
        dam="twin",
        epoch="2024-05-06",
    )
    reasons = {(u.image, u.item): u.reason for u in res.unlocated}
    assert "GimbalYawDegree" in reasons[("NOGIMBAL.JPG", "image")]
    # an oblique shot without a laser range and without a surface: its detection is listed
    assert "no surface model" in reasons[("NORANGE.JPG", "detection 1")]
    assert res.images_used == 4 and res.no_range == ["NORANGE.JPG"]
    lasers = res.targets[res.targets["method"] == "laser"]
    assert sorted(lasers["image"]) == ["S0.JPG", "S1.JPG", "S2.JPG"]
    truth = np.array([s.true_m for s in shots])
    assert np.abs(lasers[["X", "Y", "Z"]].to_numpy() - truth).max() < 1e-3
    assert (res.targets["time"].dtype.kind, res.targets["dam"].unique().tolist()) == ("M", ["twin"])
    # each target's 95 % error ellipse: semi-axes from the planar covariance's eigenvalues
    row = lasers.iloc[0]
    eig = np.linalg.eigvalsh([[row["cov_xx"], row["cov_xy"]], [row["cov_xy"], row["cov_yy"]]])
    assert row["ellipse_major_m"] == pytest.approx(2.4477 * np.sqrt(eig[1]), rel=1e-4)
    assert row["ellipse_minor_m"] == pytest.approx(2.4477 * np.sqrt(eig[0]), rel=1e-4)
    assert 0 <= row["ellipse_azimuth_deg"] < 180


def test_each_image_s_targets_come_back_bit_for_bit_through_json(exact_world: TwinWorld) -> None:
    """The fan-out unit: every image located alone, its record through strict JSON (as the
    task cache stores it) and back, gives the flight's table to the bit, NaNs included."""
    world = exact_world
    camera = world.profile.rgb_camera()
    records, boxes, _ = _three_shots_and_two_flawed(world)
    common = {"surface": None, "params": LocaliseParams(), "lever_arm_m": LEVER, "dam": "twin", "epoch": "e"}
    whole = localise_flight(
        records, world.truth, detections={r.path.name: boxes for r in records},
        intrinsics_for=lambda _m: camera, **common,
    )  # fmt: skip
    stored = [
        json.loads(
            json.dumps(
                localise_image(r, world.truth, detections=boxes, intrinsics=camera, **common).record(),
                allow_nan=False,
            )
        )
        for r in records
    ]
    back = targets_table([ImageTargets.from_record(doc) for doc in stored], LocaliseParams().confidence)
    assert len(whole.targets) == 3 and whole.targets["score"].isna().all()  # boxes without scores: NaN
    pd.testing.assert_frame_equal(back.targets, whole.targets, check_exact=True)
    assert (back.unlocated, back.images_used, back.no_range) == (
        whole.unlocated,
        whole.images_used,
        whole.no_range,
    )


def test_yolo_labels_put_a_bad_file_aside(tmp_path: Path) -> None:
    (tmp_path / "A.txt").write_text("0 0.5 0.5 0.1 0.2\n0 0.25 0.75 0.1 0.1 0.83\n")
    (tmp_path / "B.txt").write_text("0 0.5 0.5 0.1\n")
    (tmp_path / "C.txt").write_text("0 0.99 0.5 0.1 0.1\n")
    found, skipped = read_yolo_folder(
        tmp_path, {"A.JPG": (800, 600), "B.JPG": (800, 600), "C.JPG": (800, 600), "D.JPG": (800, 600)}
    )
    assert found["D.JPG"] == [] and set(found) == {"A.JPG", "D.JPG"}
    a, b = found["A.JPG"]
    assert a.box_px == pytest.approx((360.0, 240.0, 440.0, 360.0)) and a.score is None
    assert b.score == pytest.approx(0.83) and b.bottom_centre_px == pytest.approx((200.0, 480.0))
    assert "B.txt, line 1" in skipped["B.txt"] and "got 4 fields" in skipped["B.txt"]
    assert "outside the image" in skipped["C.txt"]


@pytest.mark.parametrize(
    ("line", "error"),
    [
        ("0 0.95 0.5 0.1000004 0.1", None),  # past the edge by the 6-decimal rounding only
        ("0 0.95 0.5 0.1003 0.1", "outside the image"),
        ("0 0.5 0.5 0 0.1", "positive width"),
        ("0 0.5 0.5 nan 0.1", "not a finite number"),
        ("1.5 0.5 0.5 0.1 0.1", "not a class id"),
        ("0 0.5 0.5 0.1 x", "not a number"),
    ],
)
def test_the_training_and_the_flight_readers_read_a_label_line_alike(
    tmp_path: Path, line: str, error: str | None
) -> None:
    from damwatch.detect.data import read_labels

    path = tmp_path / "a.txt"
    path.write_text(line + "\n")
    if error is None:
        assert np.allclose(read_labels(path, {0: "person"}), [[float(v) for v in line.split()]])
        assert len(read_yolo_folder(tmp_path, {"a.JPG": (100, 100)})[0]["a.JPG"]) == 1
        return
    with pytest.raises(InputFileError, match=error):
        read_labels(path, {0: "person"})
    assert error in read_yolo_folder(tmp_path, {"a.JPG": (100, 100)})[1]["a.txt"]


def test_project_and_locate_agree_for_a_person_footpoint(exact_world: TwinWorld) -> None:
    """The footpoint of a standing person, seen in an oblique shot, comes back from its pixel."""
    world = exact_world
    surface = Surface.from_mesh(world.scene.vertices_m, world.scene.triangles)
    camera = world.profile.rgb_camera()
    content = plan_epoch(world, 0)
    cap = next(c for c in content.captures if c.kind == "oblique")
    pose = Pose.from_gimbal(cap.center_m, cap.azimuth_deg, cap.pitch_deg, cap.roll_deg)
    feet = np.array([p.footpoint_m for p in content.people])
    uv, _, front = project(camera, pose, feet)
    inside = (
        front & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
    )
    assert inside.any()
    meta, _ = observe(
        cap,
        world.truth,
        world.params.sensors,
        np.random.default_rng(0),
        image_name=cap.name,
        width=camera.width,
        height=camera.height,
        when=datetime(2024, 5, 6),
        takeoff_h_m=0.0,
    )
    got = locate_by_ray(_geometry(meta, world), camera, uv[inside], surface, SensorSigmas())
    assert np.abs(got.points_m - feet[inside]).max() < 1e-3
