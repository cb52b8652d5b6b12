"""The twin's people worth detecting: supersampled, dressed, casting shadows, under varied light."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from damwatch.camera import Intrinsics, Pose, project
from damwatch.detect.sources import read_dataset
from damwatch.synth.detector import (
    COLOUR_TEMPERATURE_RANGE_K,
    EXPOSURE_RANGE,
    build_detector_world,
    render_detector_sample,
    write_detector_dataset,
)
from damwatch.synth.objects import Clothing, PlacedObject, make_person
from damwatch.synth.render import (
    colour_temperature_gains,
    decode_srgb,
    encode_srgb,
    ray_colours,
    render_rgb,
    subpixel_offsets,
    supersample_map,
)
from damwatch.synth.scene import DamGeometry, DamScene, build_scene
from damwatch.synth.twin import object_albedo, person_boxes

FOOT = np.array([-6.0, 1.0, 300.0])  # on the crest road, clear of its centre line
SUN = (math.cos(math.radians(45.0)), 0.0, math.sin(math.radians(45.0)))  # from +X, 45° up
CAM = Intrinsics(64, 64, 160.0, 160.0, 32.0, 32.0)  # 64 × 64 px, ~2.5 cm a pixel at 8 m
POSE = Pose.from_gimbal(FOOT + np.array([0.0, 0.0, 10.0]), 0.0, -90.0)


@pytest.fixture(scope="module")
def ground() -> DamScene:
    return build_scene(DamGeometry.preset("case1"), np.random.default_rng(1), n_trees=0, n_rocks=0)


@pytest.fixture(scope="module")
def person() -> PlacedObject:
    return make_person("P01", FOOT, np.random.default_rng(7), walking=False)


def _with(ground: DamScene, person: PlacedObject) -> tuple[DamScene, np.ndarray]:
    return ground.with_objects([(person.vertices_m, person.triangles)])


# ---------------------------------------------------------------------- supersampling
def test_person_pixels_get_at_least_four_rays_averaged_in_linear_light(
    ground: DamScene, person: PlacedObject
) -> None:
    scene, first = _with(ground, person)
    paint = object_albedo([], [person], int(first[0]))
    ss = supersample_map(CAM, POSE, [person], scene=scene, sun_dir=SUN)
    r = render_rgb(scene, CAM, POSE, sun_dir=SUN, subpixel=ss, albedo_override=paint)
    on_person = (r.triangle >= first[0]) & (r.triangle < first[1])
    assert on_person.sum() > 30
    assert (r.rays_per_pixel[on_person] >= 4).all()
    assert set(np.unique(r.rays_per_pixel).tolist()) <= {1, 4, 9}
    # a pixel's value is the mean, in linear light, of its sub-rays' colours
    flat = np.flatnonzero(r.rays_per_pixel.ravel() > 1)
    for px in flat[:: max(1, flat.size // 12)]:
        n = math.isqrt(int(r.rays_per_pixel.ravel()[px]))
        row, col = divmod(int(px), CAM.width)
        uv = np.array([col + 0.5, row + 0.5]) + subpixel_offsets([px], n)[0]
        rays = ray_colours(scene, CAM, POSE, uv, rays_per_axis=n, sun_dir=SUN, albedo_override=paint)
        want = np.rint(255.0 * encode_srgb(decode_srgb(rays).mean(axis=0)))
        np.testing.assert_array_equal(r.image[row, col], want.astype(np.uint8))
    offs = subpixel_offsets(np.arange(50), 3)
    assert offs.shape == (50, 9, 2) and offs.min() >= -0.5 and offs.max() < 0.5
    # stratified: one ray in each third of the pixel along each axis
    cells = np.floor((offs + 0.5) * 3).astype(int)
    assert (cells[..., 0] + 3 * cells[..., 1] == np.arange(9)).all()


def test_pixels_away_from_people_are_as_one_ray_gives_them(ground: DamScene, person: PlacedObject) -> None:
    scene, first = _with(ground, person)
    paint = object_albedo([], [person], int(first[0]))
    pose = Pose.from_gimbal(FOOT + np.array([0.0, 0.0, 25.0]), 0.0, -90.0)  # the person ~10 px
    ss = supersample_map(CAM, pose, [person], scene=scene, sun_dir=SUN)
    noise = np.random.default_rng(3), np.random.default_rng(3)
    plain = render_rgb(scene, CAM, pose, sun_dir=SUN, albedo_override=paint, noise_rng=noise[0])
    fine = render_rgb(scene, CAM, pose, sun_dir=SUN, albedo_override=paint, noise_rng=noise[1], subpixel=ss)
    away = fine.rays_per_pixel == 1
    assert 0.01 < 1 - away.mean() < 0.3  # the person and its shadow, not the frame
    assert fine.image[away].tobytes() == plain.image[away].tobytes()
    assert not np.array_equal(fine.image[~away], plain.image[~away])
    for field in ("depth_m", "material", "triangle"):  # boxes come from the centre rays
        assert getattr(fine, field).tobytes() == getattr(plain, field).tobytes()
    # the map covers the person's box, and the box is only the person (not its shadow)
    (_, x0, y0, x1, y1, _), *_ = person_boxes(fine.triangle, first, [person])
    assert (ss[y0:y1, x0:x1] == 3).all()
    uv, _, _ = project(CAM, pose, person.vertices_m)
    assert x0 >= np.floor(uv[:, 0].min()) - 1 and x1 <= np.ceil(uv[:, 0].max()) + 1


# ---------------------------------------------------------------------- clothing
def test_people_wear_at_least_two_distinct_colours(ground: DamScene, person: PlacedObject) -> None:
    people = [make_person(f"P{k:02d}", FOOT, np.random.default_rng([4, k])) for k in range(60)]
    clothes: list[Clothing] = [p.clothing for p in people if p.clothing is not None]
    assert len(clothes) == 60
    for c in clothes:
        assert np.abs(np.subtract(c.top, c.trousers)).max() >= 0.15
    assert len({c.top for c in clothes}) >= 20 and len({c.trousers for c in clothes}) >= 8
    workers = [c for c in clothes if c.worker]
    assert 10 <= len(workers) <= 45
    assert all(c.top[0] > 0.75 and c.top[1] > 0.35 and c.top[2] < 0.2 for c in workers)  # hi-vis
    assert any(c.pattern == "hivis" for c in workers) and any(c.hard_hat for c in workers)
    assert any(c.pattern == "stripes" for c in clothes) and any(c.short_sleeves for c in clothes)
    # rendered: the figure shows its top, trousers, skin …, not one flat colour
    scene, first = _with(ground, person)
    pose = Pose.from_gimbal(FOOT + np.array([0.0, -5.0, 1.0]), 0.0, -10.0)  # from the side, close
    r = render_rgb(scene, CAM, pose, albedo_override=object_albedo([], [person], int(first[0])))
    pixels = r.image[(r.triangle >= first[0]) & (r.triangle < first[1])]
    assert len(pixels) > 300
    distinct = {tuple(c) for c in (pixels // 24).tolist()}
    assert len(distinct) >= 4


def test_clothes_are_deterministic_and_leave_the_callers_draws_alone() -> None:
    a = make_person("P01", FOOT, np.random.default_rng([9, 1]))
    b = make_person("P01", FOOT, np.random.default_rng([9, 1]))
    assert a.clothing == b.clothing and a.vertices_m.tobytes() == b.vertices_m.tobytes()
    assert a.parts is not None and a.parts.shape == (len(a.triangles),)
    rng = np.random.default_rng([9, 1])
    make_person("P01", FOOT, rng)
    legacy = np.random.default_rng([9, 1])  # make_person's seven draws before the clothes were added
    legacy.uniform(), legacy.uniform(), legacy.random()
    legacy.integers(10), legacy.integers(4), legacy.integers(3), legacy.uniform()
    assert rng.random() == legacy.random()  # so the twin's next person stands where it did


# ---------------------------------------------------------------------- shadows
def test_a_person_shades_the_ground_on_the_anti_sun_side(ground: DamScene, person: PlacedObject) -> None:
    scene, first = _with(ground, person)
    ss = supersample_map(CAM, POSE, [person], scene=scene, sun_dir=SUN)
    paint = object_albedo([], [person], int(first[0]))
    alone = render_rgb(scene, CAM, POSE, sun_dir=SUN, subpixel=ss, albedo_override=paint)
    empty = render_rgb(ground, CAM, POSE, sun_dir=SUN, subpixel=ss)  # the same rays, no person
    # ground 0.5–0.9 m from the foot toward the sun (+X) and away from it (−X); the
    # person is ~0.4 m wide and 1.6–1.9 m tall, so the shadow reaches ~1.7 m to −X
    side = np.array([[d, dy, 0.0] for d in (0.5, 0.7, 0.9) for dy in (-0.05, 0.05)])
    anti, sunny = FOOT - side, FOOT + side
    for pts, darker in ((anti, True), (sunny, False)):
        uv, _, _ = project(CAM, POSE, pts)
        rows, cols = np.floor(uv[:, 1]).astype(int), np.floor(uv[:, 0]).astype(int)
        assert (alone.triangle[rows, cols] < first[0]).all()  # ground, not the person
        lum_with = alone.image[rows, cols].astype(float).sum(axis=1)
        lum_without = empty.image[rows, cols].astype(float).sum(axis=1)
        if darker:
            assert (lum_with < 0.8 * lum_without).all()
            assert (ss[rows, cols] == 3).all()  # a small person's shadow is supersampled too
        else:
            np.testing.assert_array_equal(lum_with, lum_without)


# ---------------------------------------------------------------------- light
def test_colour_temperature_gains() -> None:
    np.testing.assert_allclose(colour_temperature_gains(5500.0), (1.0, 1.0, 1.0), atol=1e-12)
    warm, cool = colour_temperature_gains(4800.0), colour_temperature_gains(7000.0)
    assert warm[0] > 1.0 > warm[2] and cool[2] > 1.0 > cool[0]
    assert max(abs(g - 1.0) for g in (*warm, *cool)) < 0.25  # a little, not a filter
    np.testing.assert_allclose(decode_srgb(encode_srgb(np.linspace(0, 1, 11))), np.linspace(0, 1, 11))


def test_meta_csv_records_the_light(tmp_path: Path) -> None:
    write_detector_dataset(tmp_path, n_images=3, imgsz=64, seed=2, val_fraction=0.0)
    # no validation images: no empty folder (git would drop it) and no split naming one
    assert sorted(p.name for p in (tmp_path / "images").iterdir()) == ["train"]
    assert "val" not in yaml.safe_load((tmp_path / "data.yaml").read_text(encoding="utf-8"))
    assert len(read_dataset(tmp_path).items) == 3
    with (tmp_path / "meta.csv").open(encoding="utf-8") as fh:
        meta = list(csv.DictReader(fh))
    for r in meta:
        assert 20.0 <= float(r["sun_elevation_deg"]) <= 75.0 and 0 <= float(r["sun_bearing_deg"]) < 360
        assert EXPOSURE_RANGE[0] <= float(r["exposure"]) <= EXPOSURE_RANGE[1]
        kelvin = float(r["colour_temperature_k"])
        assert COLOUR_TEMPERATURE_RANGE_K[0] <= kelvin <= COLOUR_TEMPERATURE_RANGE_K[1]
        assert 0.0 <= float(r["supersampled_share"]) < 1.0
    for key in ("sun_elevation_deg", "sun_bearing_deg", "ambient", "exposure", "colour_temperature_k"):
        assert len({r[key] for r in meta}) == 3, key


def test_detector_samples_are_reproducible_and_their_people_supersampled() -> None:
    world = build_detector_world(2)
    one, two = render_detector_sample(world, 1, 64), render_detector_sample(world, 1, 64)
    assert one.jpeg() == two.jpeg() and one.meta == two.meta
    assert one.rays_per_pixel.tobytes() == two.rays_per_pixel.tobytes()
    checked = 0
    for s in (one, render_detector_sample(world, 0, 64)):
        for p in s.people:  # every labelled person's box
            x0, y0, x1, y1 = p.box_px
            assert (s.rays_per_pixel[y0:y1, x0:x1] >= 4).all()
            checked += 1
    assert checked >= 5
