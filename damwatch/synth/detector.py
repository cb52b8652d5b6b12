"""The twin's detector-dataset mode: many varied square crops with people, in YOLO layout.

Each image is a square crop of a DJI H20T frame as a flight takes it, over one of the
paper's dams, rendered by the twin's ray caster. What varies from image to image, each
drawn from the seed:

* the dam (``case1`` / ``case2``, each scene built once), the aim point (a GCP board's
  centre in :data:`BOARD_AIM_FRACTION` of images, else a ground point near the dam in
  85 %, anywhere on the scene otherwise);
* the capture (:data:`CAPTURE_MIX`), as :mod:`damwatch.synth.flight` flies them: nadir
  (:data:`NADIR_HEIGHT_M` above the crest, the aim point anywhere in the frame's middle),
  high (:data:`HIGH_HEIGHT_M`), oblique (:data:`OBLIQUE_HEIGHT_M`, pitch
  :data:`OBLIQUE_PITCH_DEG`, looking at the aim point) — the wide camera, its frame at
  native 4056 × 3040 px or halved or quartered (:data:`FRAME_SCALES`) — or an inspection
  shot of the zoom camera from the laser's distances (:data:`INSPECTION_DISTANCE_M`,
  elevation :data:`INSPECTION_ELEVATION_DEG`) at a setting of :data:`ZOOM_FOCALS_MM` where
  a person there is 16 px to 0.6 × ``imgsz`` tall; the crop cut round the aim point's
  pixel in most images, anywhere in the frame otherwise;
* the light (sun elevation 20–75°, any bearing, ambient 0.2–0.5; people and
  distractors cast shadows from that sun), the exposure (×0.7–1.4, log-uniform) and
  the light's colour temperature against the camera's 5500 K white balance
  (4800–7000 K), the texture seed, sensor noise, a slight blur in some images and the
  JPEG quality; each recorded in ``meta.csv``;
* the people: none in ~15 % of images (background), else 1–12, standing or walking,
  in drawn clothes (:class:`~damwatch.synth.objects.Clothing`: hi-vis workers, casual
  tops and trousers of distinct colours, hair or hard hats), where the camera looks
  (more often on the crest, slopes, toe and banks), some in groups or behind a
  distractor; posts, bushes and boulders in ~80 % of images; the dam's GCP boards on
  the crest in every image, at one of :data:`BOARD_SIZES_M` — unlabelled look-alikes,
  listed in ``boards.csv``.

The pixels round each person and distractor and its shadow are supersampled (4 or 9
jittered rays averaged in linear light, :func:`damwatch.synth.render.supersample_map`);
``meta.csv`` gives their share of the image (``supersampled_share``).

Layout (``OUT`` is the folder given)::

    OUT/images/{train,val}/NNNNNN.jpg   RGB crops, imgsz × imgsz (a split with no images: no folder)
    OUT/labels/{train,val}/NNNNNN.txt   ``0 cx cy w h`` per visible person, normalised; empty if none
    OUT/data.yaml                       Ultralytics dataset file (absolute ``path``)
    OUT/meta.csv                        one row per image: camera, light, counts, box sizes
    OUT/boxes.csv                       one row per labelled person: box, visibility, truth
    OUT/boards.csv                      one row per GCP board seen: its box (not a label)
    OUT/summary.json                    counts and the person-size distribution

Boxes are those of the person's visible pixels (:func:`damwatch.synth.twin.person_boxes`,
the rule the twin's epoch labels follow), so partly hidden or cut-off people get the box
of what shows. The same arguments give byte-identical files (``data.yaml`` names the
folder, so it differs between folders); every image has its own generators seeded by
``(seed, purpose, index)``, so image ``k`` does not depend on ``n_images``.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import open3d as o3d
import yaml
from numpy.random import Generator
from numpy.typing import NDArray

from damwatch.atomic import write_json_atomic
from damwatch.camera import Intrinsics, Pose, h20t_wide, h20t_zoom, pixel_rays, project
from damwatch.dataset import DetectorData
from damwatch.synth.flight import aim as aim_angles
from damwatch.synth.layout import ZONES, standing_height, zone_box
from damwatch.synth.markers import GcpMarker, layout_gcps
from damwatch.synth.objects import ObjectKind, PlacedObject, make_distractor, make_person
from damwatch.synth.render import colour_temperature_gains, render_rgb, supersample_map
from damwatch.synth.scene import (
    GROUND_MATERIALS,
    PRESETS,
    DamGeometry,
    DamScene,
    SceneError,
    build_scene,
)
from damwatch.synth.twin import object_albedo, person_boxes, seeded_rng, write_csv

__all__ = [
    "AMBIENT_RANGE",
    "BACKGROUND_FRACTION",
    "BOARD_AIM_FRACTION",
    "BOARD_SIZES_M",
    "CAPTURE_MIX",
    "COLOUR_TEMPERATURE_RANGE_K",
    "EXPOSURE_RANGE",
    "FRAME_SCALES",
    "HIGH_HEIGHT_M",
    "IMGSZ_RANGE",
    "INSPECTION_DISTANCE_M",
    "INSPECTION_ELEVATION_DEG",
    "MAX_PEOPLE",
    "NADIR_HEIGHT_M",
    "OBLIQUE_HEIGHT_M",
    "OBLIQUE_PITCH_DEG",
    "SIZE_BINS_PX",
    "SUN_ELEVATION_RANGE_DEG",
    "ZOOM_FOCALS_MM",
    "DetectorDatasetError",
    "DetectorSample",
    "DetectorView",
    "DetectorWorld",
    "PersonTruth",
    "build_detector_world",
    "draw_view",
    "render_detector_sample",
    "write_detector_dataset",
]

FloatArray = NDArray[np.float64]

CAPTURE_MIX = {"nadir": 0.35, "oblique": 0.25, "high": 0.15, "inspection": 0.25}
"""Share of each kind of flight capture the images imitate (:mod:`damwatch.synth.flight`)."""
NADIR_HEIGHT_M = (30.0, 80.0)
"""Nadir grid height above the crest, metres (the profiles fly 35–70 m)."""
HIGH_HEIGHT_M = (80.0, 150.0)
"""The high grid's and far shots' height above the crest, metres."""
OBLIQUE_HEIGHT_M = (25.0, 50.0)
OBLIQUE_PITCH_DEG = (-60.0, -30.0)
"""Oblique passes: height above the crest, metres, and gimbal pitch, degrees."""
INSPECTION_DISTANCE_M = (25.0, 70.0)
INSPECTION_ELEVATION_DEG = (25.0, 65.0)
"""Laser shots of the zoom camera: distance to the target, metres, and elevation above it, degrees."""
FRAME_SCALES = ((1.0, 0.7), (0.5, 0.2), (0.25, 0.1))
"""Resolution of the wide frames a crop is cut from (share of native 4056 × 3040, weight):
mostly the camera's own, some halved or quartered, as a flight downscaled for speed is."""
BOARD_AIM_FRACTION = 0.3
"""Share of captures aimed at a GCP board: the boards are the look-alikes a flight shows most."""
BOARD_SIZES_M = (0.8, 1.2, 2.0)
"""Side of the boards' codes, metres (the twin profiles' sizes); one drawn per image."""
SUN_ELEVATION_RANGE_DEG = (20.0, 75.0)
AMBIENT_RANGE = (0.2, 0.5)
EXPOSURE_RANGE = (0.7, 1.4)
"""Factor on the image's linear light (drawn log-uniform): about ±½ stop."""
COLOUR_TEMPERATURE_RANGE_K = (4800.0, 7000.0)
"""Colour temperature of the light, kelvin (uniform), seen with a 5500 K white balance."""
BACKGROUND_FRACTION = 0.15
"""Share of images drawn without people."""
MAX_PEOPLE = 12
ZOOM_FOCALS_MM = (6.83, 13.7, 27.3, 54.6, 119.9)
"""Focal lengths of the H20T zoom camera used, millimetres (1×, 2×, 4×, 8×, 17.6×)."""
IMGSZ_RANGE = (64, 3040)
"""Allowed image sizes, pixels (multiples of 32); 3040 is the wide camera's short side."""
SIZE_BINS_PX = (0, 4, 8, 16, 32, 64, 128, 100_000)
"""Edges of the box-height histogram in the summary, pixels."""

_DISTRACTOR_FRACTION = 0.8
_MAX_DISTRACTORS = 6
_NEAR_DAM_FRACTION = 0.85
_AIM_IN_CROP = 0.7  # of crops placed round the aim point's pixel
_BLUR_FRACTION = 0.3
_GROUP_FRACTION = 0.3  # of people placed next to someone already there
_HIDDEN_FRACTION = 0.25  # of people with a distractor placed in front of them
_MOVE_TRUNCATED = 0.75  # chance that a person cut by the image's edge is placed again
_PERSON_H_M, _PERSON_W_M = 1.72, 0.42  # a typical person, for sizing the view
_VIEW_TRIES = 24
_VIEW_GRID = 5  # rays per side of the crop that must hit the ground
_MIN_CLEARANCE_M = 10.0
_MIN_NORMAL_Z = 0.8  # walkable ground: slopes up to ~37°
_DISTRACTOR_KINDS: tuple[ObjectKind, ...] = ("post", "bush", "boulder")
_CPU = o3d.core.Device("CPU:0")
_NAME = re.compile(r"^\d{6}\.(jpg|txt)$")

# purposes of the seeded generators
_SCENE, _SPLIT, _VIEW, _LIGHT, _OBJECTS, _NOISE = range(6)


class DetectorDatasetError(SceneError):
    """An argument of the detector dataset is out of range."""


def _ground(scene: DamScene, x: float, y: float) -> float:
    """Ground (or reservoir) height at X, Y, clamped into the scene's extent, metres."""
    x0, x1, y0, y1 = scene.extent_m
    return float(scene.surface_height(min(max(x, x0), x1), min(max(y, y0), y1), include_water=True))


# ---------------------------------------------------------------------- world
@dataclass(frozen=True, eq=False)
class DetectorWorld:
    """The scenes a detector dataset draws from, built once.

    Attributes
    ----------
    seed
        The dataset's seed.
    scenes
        One scene per dam preset, without people.
    markers
        The crest GCP boards of each dam (shown in some images).
    dam_names, dam_weights
        The presets and the probability of each being drawn for an image.
    """

    seed: int
    scenes: dict[str, DamScene]
    markers: dict[str, list[GcpMarker]]
    dam_names: tuple[str, ...]
    dam_weights: tuple[float, ...]


def build_detector_world(seed: int, dam: str = "case1") -> DetectorWorld:
    """Build the scene of every dam preset.

    Parameters
    ----------
    seed
        Seed of every draw.
    dam
        A preset name (drawn for 2/3 of the images, the others share the rest), or
        ``"all"`` for every preset equally often.

    Raises
    ------
    DetectorDatasetError
        If ``dam`` is neither a preset nor ``"all"``.
    """
    names = tuple(sorted(PRESETS))
    if dam == "all":
        weights = tuple(1.0 / len(names) for _ in names)
    elif dam in PRESETS:
        rest = (1.0 / 3.0) / max(len(names) - 1, 1)
        weights = tuple(2.0 / 3.0 if n == dam else rest for n in names) if len(names) > 1 else (1.0,)
    else:
        raise DetectorDatasetError(f"unknown dam '{dam}'; give one of {list(names)} or 'all'")
    scenes: dict[str, DamScene] = {}
    markers: dict[str, list[GcpMarker]] = {}
    for k, name in enumerate(names):
        geometry = DamGeometry.preset(name)
        scene = build_scene(geometry, seeded_rng(seed, _SCENE, k))
        boards = layout_gcps(geometry, 14, 0.8)
        z = scene.surface_height(np.array([m.center_m[0] for m in boards]), [m.center_m[1] for m in boards])
        scenes[name] = scene
        markers[name] = [
            GcpMarker(m.name, m.marker_id, (m.center_m[0], m.center_m[1], float(zk)), m.size_m, m.yaw_deg)
            for m, zk in zip(boards, z, strict=True)
        ]
    return DetectorWorld(seed, scenes, markers, names, weights)


# ---------------------------------------------------------------------- view
@dataclass(frozen=True, eq=False)
class DetectorView:
    """Where the camera of one image stands, what it is, and where the crop lies in its frame.

    Attributes
    ----------
    dam
        The preset shown.
    capture
        The kind of flight capture it imitates: ``nadir``, ``oblique``, ``high`` (the
        wide camera) or ``inspection`` (the zoom camera aimed at a target, laser fired).
    camera
        ``"wide"`` or ``"zoom"``.
    focal_mm
        Lens focal length, millimetres (4.5 for the wide camera).
    scale
        Resampling of the full-resolution frame the crop is cut from, in (0, 1]: 1 is the
        camera's native 4056 × 3040 (wide) or 5184 × 3888 (zoom).
    intrinsics
        The crop's camera, ``imgsz × imgsz``, with the lens distortion.
    crop_px
        Top-left corner ``(x0, y0)`` of the crop in the (resampled) frame, pixels.
    pose
        Local frame.
    aim_m
        The ground point the capture is aimed at, shape (3,), metres.
    on_board
        The aim point is a GCP board's centre.
    azimuth_deg, pitch_deg
        Gimbal angles in the local frame (roll 0).
    height_above_ground_m
        Camera centre above the ground (or water) under it, metres.
    tries
        Views drawn until one saw ground in every part of the crop.
    """

    dam: str
    capture: str
    camera: str
    focal_mm: float
    scale: float
    intrinsics: Intrinsics
    crop_px: tuple[int, int]
    pose: Pose
    aim_m: FloatArray
    on_board: bool
    azimuth_deg: float
    pitch_deg: float
    height_above_ground_m: float
    tries: int


def _aim_point(world: DetectorWorld, dam: str, rng: Generator) -> tuple[FloatArray, bool]:
    """A GCP board's centre (:data:`BOARD_AIM_FRACTION` of draws), a ground (or water) point
    near the dam, or in 15 % of the rest anywhere on the scene, (3,) m; and whether it is a board."""
    scene = world.scenes[dam]
    if rng.random() < BOARD_AIM_FRACTION:
        boards = world.markers[dam]
        return np.asarray(boards[int(rng.integers(len(boards)))].center_m, dtype=np.float64), True
    g = scene.geometry
    if rng.random() < _NEAR_DAM_FRACTION:
        x = rng.uniform(-g.crest_length_m / 2 - 25.0, g.crest_length_m / 2 + 25.0)
        y = rng.uniform(g.waterline_y_m - 8.0, g.drain_edges_y_m[3] + 25.0)  # little open water
    else:
        x0, x1, y0, y1 = scene.extent_m
        x = rng.uniform(0.8 * x0, 0.8 * x1)
        y = rng.uniform(0.8 * y0, 0.8 * y1)
    return np.array([x, y, _ground(scene, float(x), float(y))]), False


def _capture_kind(rng: Generator) -> str:
    kinds = list(CAPTURE_MIX)
    return kinds[int(rng.choice(len(kinds), p=np.asarray(list(CAPTURE_MIX.values()))))]


def _frame_scale(rng: Generator) -> float:
    scales, weights = zip(*FRAME_SCALES, strict=True)
    return float(scales[int(rng.choice(len(scales), p=np.asarray(weights)))])


def _zoom_lens(distance_m: float, imgsz: int, rng: Generator) -> float:
    """A zoom setting of :data:`ZOOM_FOCALS_MM` at which a standing person ``distance_m``
    away is 16 px to 0.6 · ``imgsz`` tall (the nearest setting where none is), millimetres."""
    size = {mm: h20t_zoom(mm).fx * _PERSON_H_M / distance_m for mm in ZOOM_FOCALS_MM}
    fits = [mm for mm, px in size.items() if 16.0 <= px <= 0.6 * imgsz]
    if not fits:
        return min(ZOOM_FOCALS_MM, key=lambda mm: abs(math.log(size[mm] / (0.3 * imgsz))))
    return fits[int(rng.integers(len(fits)))]


def _crop_origin(
    frame: Intrinsics, pose: Pose, aim: FloatArray, imgsz: int, rng: Generator
) -> tuple[int, int]:
    """The crop's top-left corner: round the aim point's pixel in :data:`_AIM_IN_CROP` of
    draws (at a random place in the crop), anywhere in the frame otherwise."""
    span_x, span_y = frame.width - imgsz, frame.height - imgsz
    uv, _, front = project(frame, pose, aim[None])
    if rng.random() < _AIM_IN_CROP and bool(front[0]) and np.isfinite(uv).all():
        fu, fv = rng.uniform(0.15, 0.85, 2)
        x0, y0 = float(uv[0, 0]) - fu * imgsz, float(uv[0, 1]) - fv * imgsz
    else:
        x0, y0 = rng.uniform(0.0, span_x + 1.0), rng.uniform(0.0, span_y + 1.0)
    return int(min(max(round(x0), 0), span_x)), int(min(max(round(y0), 0), span_y))


def draw_view(world: DetectorWorld, imgsz: int, rng: Generator) -> DetectorView:
    """Draw one image's dam, flight capture, camera and crop (see the module's notes).

    Parameters
    ----------
    world
        The scenes to choose from.
    imgsz
        Side of the square crop, pixels.
    rng
        Source of every draw.

    Returns
    -------
    DetectorView
        A view that sees ground in every part of the crop from at least 10 m above the
        ground: views that would see past the scene's edge are drawn again (up to 24
        times; then a nadir view 40 m above the crest over the last aim point).
    """
    dam = world.dam_names[int(rng.choice(len(world.dam_names), p=np.asarray(world.dam_weights)))]
    scene = world.scenes[dam]
    for tries in range(1, _VIEW_TRIES + 1):
        view = _try_view(world, dam, imgsz, rng, tries, fallback=False)
        if view.height_above_ground_m >= _MIN_CLEARANCE_M and _sees_ground(scene, view.intrinsics, view.pose):
            return view
    return _try_view(world, dam, imgsz, rng, _VIEW_TRIES + 1, fallback=True)


def _try_view(
    world: DetectorWorld, dam: str, imgsz: int, rng: Generator, tries: int, *, fallback: bool
) -> DetectorView:
    """One drawn capture: kind, aim point, camera centre and angles as the flights fly them,
    then the lens, the frame's resolution and the crop."""
    scene = world.scenes[dam]
    crest = scene.geometry.crest_z_m
    kind = "nadir" if fallback else _capture_kind(rng)
    aim, on_board = _aim_point(world, dam, rng)
    azimuth = float(rng.uniform(0.0, 360.0))
    if kind in ("nadir", "high"):
        lo, hi = (40.0, 40.0) if fallback else NADIR_HEIGHT_M if kind == "nadir" else HIGH_HEIGHT_M
        height = float(rng.uniform(lo, hi))
        reach = 0.0 if fallback else 0.3 * height  # the aim point anywhere in the frame's middle
        centre = np.array([*(aim[:2] + rng.uniform(-reach, reach, 2)), crest + height])
        pitch = -90.0 + (0.0 if fallback else float(rng.uniform(0.0, 3.0)))  # gimbal and wind
    elif kind == "oblique":
        pitch = float(rng.uniform(*OBLIQUE_PITCH_DEG))
        z = crest + float(rng.uniform(*OBLIQUE_HEIGHT_M))
        run = max(z - float(aim[2]), 5.0) / math.tan(math.radians(-pitch))
        a = math.radians(azimuth)
        centre = np.array([aim[0] - run * math.sin(a), aim[1] - run * math.cos(a), z])
    else:  # inspection: the zoom camera from the laser shots' distances and elevations
        distance = float(rng.uniform(*INSPECTION_DISTANCE_M))
        elevation = math.radians(float(rng.uniform(*INSPECTION_ELEVATION_DEG)))
        bearing = float(rng.uniform(0.0, 2 * math.pi))
        centre = aim + distance * np.array(
            [
                math.cos(elevation) * math.sin(bearing),
                math.cos(elevation) * math.cos(bearing),
                math.sin(elevation),
            ]
        )
    if kind not in {"nadir", "high"}:
        azimuth, pitch = aim_angles(centre, aim)
    if kind == "inspection":
        camera, focal_mm, scale = "zoom", _zoom_lens(float(np.linalg.norm(centre - aim)), imgsz, rng), 1.0
        native = h20t_zoom(focal_mm)
    else:
        camera, focal_mm, native = "wide", 4.5, h20t_wide()
        scale = 1.0 if fallback else max(_frame_scale(rng), imgsz / native.height)
    frame = native.scaled(round(native.width * scale), round(native.height * scale))
    pose = Pose.from_gimbal(centre, azimuth, pitch)
    x0, y0 = _crop_origin(frame, pose, aim, imgsz, rng)
    intr = Intrinsics(imgsz, imgsz, frame.fx, frame.fy, frame.cx - x0, frame.cy - y0, *frame.distortion)
    clearance = float(centre[2]) - _ground(scene, float(centre[0]), float(centre[1]))
    return DetectorView(
        dam,
        kind,
        camera,
        focal_mm,
        scale,
        intr,
        (x0, y0),
        pose,
        aim,
        on_board,
        azimuth,
        pitch,
        clearance,
        tries,
    )


def _sees_ground(scene: DamScene, intrinsics: Intrinsics, pose: Pose) -> bool:
    """Whether rays across the crop all hit the scene (no void past its edge)."""
    n = intrinsics.width
    ticks = np.linspace(0.5, n - 0.5, _VIEW_GRID)
    uu, vv = np.meshgrid(ticks, ticks)
    hit = _cast(
        scene.raycasting_scene(),
        pose,
        pixel_rays(intrinsics, pose, np.column_stack([uu.ravel(), vv.ravel()])),
    )
    return bool(np.isfinite(hit["t_hit"].numpy()).all())


def _cast(rc: o3d.t.geometry.RaycastingScene, pose: Pose, dirs: FloatArray) -> dict[str, Any]:
    origin = np.broadcast_to(pose.center_m, dirs.shape)
    rays = np.ascontiguousarray(np.hstack([origin, dirs]), dtype=np.float32)
    out: dict[str, Any] = rc.cast_rays(o3d.core.Tensor(rays, o3d.core.float32, _CPU))
    return out


# ---------------------------------------------------------------------- objects
def _candidates(scene: DamScene, view: DetectorView, rng: Generator, n: int) -> FloatArray:
    """Walkable, dry ground points seen through random pixels of the crop, shape (m, 3)."""
    size = view.intrinsics.width
    dirs = pixel_rays(view.intrinsics, view.pose, rng.uniform(0.0, size, (n, 2)))
    out = _cast(scene.raycasting_scene(), view.pose, dirs)
    t = out["t_hit"].numpy().astype(np.float64)
    prim = out["primitive_ids"].numpy().astype(np.int64)
    normal_z = np.abs(out["primitive_normals"].numpy()[:, 2])
    n_grid = 2 * (scene.grid_x_m.size - 1) * (scene.grid_y_m.size - 1)  # ground triangles come first
    ok = np.isfinite(t) & (prim < n_grid) & (normal_z >= _MIN_NORMAL_Z)
    ok[ok] &= np.isin(scene.materials[prim[ok]], np.asarray(GROUND_MATERIALS, dtype=np.uint8))
    points = []
    for k in np.flatnonzero(ok):
        p = view.pose.center_m + t[k] * dirs[k]
        z = standing_height(scene, float(p[0]), float(p[1]))
        if z is not None:
            points.append((float(p[0]), float(p[1]), z))
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


def _in_zone(scene: DamScene, p: FloatArray) -> bool:
    for zone in ZONES:
        x0, x1, y0, y1 = zone_box(scene, zone)
        x = abs(float(p[0])) if zone == "bank" else float(p[0])  # banks on both sides
        if x0 <= x <= x1 and y0 <= float(p[1]) <= y1:
            return True
    return False


def _far_from(p: FloatArray, others: list[PlacedObject], gap_m: float) -> bool:
    return all(float(np.hypot(*(p[:2] - o.footpoint_m[:2]))) >= gap_m for o in others)


def _place_objects(
    scene: DamScene, view: DetectorView, n_people: int, n_distractors: int, rng: Generator
) -> tuple[list[PlacedObject], list[PlacedObject]]:
    """People and distractors where the camera looks; fewer where the view holds little ground.

    People first: from the seen ground (weighted toward the dam's zones) or next to
    someone already placed; then a distractor just in front of some of them (seen from
    the camera), so that they are partly hidden; then the other distractors.
    """
    cand = _candidates(scene, view, rng, 48 + 16 * (n_people + n_distractors))
    if len(cand) == 0:
        return [], []
    weight = np.array([3.0 if _in_zone(scene, p) else 1.0 for p in cand])
    pool = list(rng.choice(len(cand), size=len(cand), replace=False, p=weight / weight.sum()))

    def from_pool(
        people: list[PlacedObject], person_gap_m: float, others: list[PlacedObject]
    ) -> FloatArray | None:
        while pool:
            p: FloatArray = cand[pool.pop(0)]
            if _far_from(p, people, person_gap_m) and _far_from(p, others, 1.0):
                return p
        return None

    people: list[PlacedObject] = []
    hidden: list[PlacedObject] = []
    for k in range(n_people):
        name = f"P{k + 1:02d}"
        person = None
        if people and rng.random() < _GROUP_FRACTION:  # next to someone
            q = people[int(rng.integers(len(people)))]
            angle = float(rng.uniform(0.0, 2 * math.pi))
            step = float(rng.uniform(0.6, 1.5)) * np.array([math.cos(angle), math.sin(angle)])
            foot = _stand(scene, q.footpoint_m[:2] + step, people, [])
            person = None if foot is None else make_person(name, foot, rng)
        while person is None:
            foot = from_pool(people, 0.7, [])
            if foot is None:
                break
            person = make_person(name, foot, rng)
            # most people cut by the image's edge are placed again, so that most boxes hold a whole person
            if _outline_px(view, person)[1] and rng.random() < _MOVE_TRUNCATED:
                person = None
        if person is None:
            break
        people.append(person)
        if rng.random() < _HIDDEN_FRACTION:
            hidden.append(people[-1])

    distractors: list[PlacedObject] = []
    for k in range(n_distractors):
        kind = _DISTRACTOR_KINDS[int(rng.integers(len(_DISTRACTOR_KINDS)))]
        if k < len(hidden):  # between this person and the camera, low enough to hide part of them
            d = _in_front(scene, view, hidden[k], kind, people, distractors, rng)
            if d is not None:
                distractors.append(d)
                continue
        foot = from_pool(people, 0.9, distractors)
        if foot is None:
            break
        half = scene.geometry.crest_width_m / 2
        if kind == "post" and abs(float(foot[1])) <= half:  # posts stand at the crest edge
            y = math.copysign(half - 0.2, float(foot[1]))
            foot = np.array([foot[0], y, float(scene.surface_height(foot[0], y))])
        distractors.append(make_distractor(f"D{k + 1:02d}", kind, foot, rng))
    return people, distractors


def _in_front(
    scene: DamScene,
    view: DetectorView,
    person: PlacedObject,
    kind: ObjectKind,
    people: list[PlacedObject],
    distractors: list[PlacedObject],
    rng: Generator,
) -> PlacedObject | None:
    """A distractor on the line of sight to ``person``, where its top hides the lower body."""
    name = f"D{len(distractors) + 1:02d}"
    proto = make_distractor(name, kind, person.footpoint_m, rng)
    toward = view.pose.center_m[:2] - person.footpoint_m[:2]
    run = float(np.hypot(*toward))
    angle = float(rng.uniform(0.0, 2 * math.pi))
    direction = toward / run if run > 1.0 else np.array([math.cos(angle), math.sin(angle)])
    tan_elevation = (float(view.pose.center_m[2]) - float(person.footpoint_m[2])) / max(run, 1e-3)
    reach = float(np.max(np.hypot(*(proto.vertices_m[:, :2] - proto.footpoint_m[:2]).T)))
    # the sight line to height z of the person passes the distractor's top at distance (top - z) / tan
    gap = float(rng.uniform(0.2, 0.9)) * proto.height_m / tan_elevation
    xy = person.footpoint_m[:2] + direction * max(gap, reach + 0.1)
    foot = _stand(scene, xy, [o for o in people if o is not person], distractors, person_gap_m=0.6, gap_m=1.0)
    if foot is None:
        return None
    shift = foot - proto.footpoint_m
    return replace(
        proto, vertices_m=proto.vertices_m + shift, footpoint_m=foot, centre_m=proto.centre_m + shift
    )


def _stand(
    scene: DamScene,
    xy: FloatArray,
    people: list[PlacedObject],
    distractors: list[PlacedObject],
    *,
    person_gap_m: float = 0.5,
    gap_m: float = 0.3,
) -> FloatArray | None:
    """A footpoint at X, Y if it is dry ground clear of the people and distractors there."""
    z = standing_height(scene, float(xy[0]), float(xy[1]))
    if z is None:
        return None
    p = np.array([xy[0], xy[1], z])
    return p if _far_from(p, people, person_gap_m) and _far_from(p, distractors, gap_m) else None


@dataclass(frozen=True)
class PersonTruth:
    """One labelled person of an image.

    Attributes
    ----------
    name
        Person id in the image (``P01`` …).
    box_px
        ``(x_min, y_min, x_max, y_max)`` of the visible pixels, corner convention
        (``x_max`` one past the last column).
    visible_px
        Pixels that show the person.
    full_px
        Pixels the person would cover in the image with nothing in front.
    truncated
        The person's outline reaches past the image's edge.
    footpoint_m, head_m
        Ground point under the person and the top of the head, local frame, shape (3,).
    height_m
        The person's height.
    """

    name: str
    box_px: tuple[int, int, int, int]
    visible_px: int
    full_px: int
    truncated: bool
    footpoint_m: tuple[float, float, float]
    head_m: tuple[float, float, float]
    height_m: float

    @property
    def visible_fraction(self) -> float:
        """``visible_px / full_px`` (1 where nothing hides the person)."""
        return min(self.visible_px / self.full_px, 1.0) if self.full_px else 1.0

    @property
    def box_height_px(self) -> int:
        """Height of the box, pixels."""
        return self.box_px[3] - self.box_px[1]


def _outline_px(view: DetectorView, obj: PlacedObject) -> tuple[tuple[int, int, int, int] | None, bool]:
    """Pixel window ``(u0, v0, u1, v1)`` around an object's projected vertices (1 px margin;
    ``None`` if it is behind the camera) and whether its outline runs past the image's edge."""
    n = view.intrinsics.width
    uv, _, front = project(view.intrinsics, view.pose, obj.vertices_m)
    if not front.any():
        return None, True
    u0, v0 = (int(v) - 1 for v in np.floor(np.min(uv[front], axis=0)))
    u1, v1 = (int(v) + 1 for v in np.ceil(np.max(uv[front], axis=0)))
    return (u0, v0, u1, v1), bool(not front.all() or u0 < -1 or v0 < -1 or u1 > n + 1 or v1 > n + 1)


def _unoccluded(view: DetectorView, people: list[PlacedObject]) -> tuple[list[int], list[bool]]:
    """Pixels each person would cover alone in the image (nothing else in the scene, not
    the other people either), and whether it runs off the edge."""
    n = view.intrinsics.width
    counts, truncated = [], []
    for p in people:
        window, cut = _outline_px(view, p)
        truncated.append(cut)
        if window is None:
            counts.append(0)
            continue
        u0, v0, u1, v1 = (min(max(a, 0), n) for a in window)
        cols, rows = np.meshgrid(np.arange(u0, u1), np.arange(v0, v1))
        if cols.size == 0:
            counts.append(0)
            continue
        rc = o3d.t.geometry.RaycastingScene()
        rc.add_triangles(
            o3d.core.Tensor(p.vertices_m.astype(np.float32), o3d.core.float32, _CPU),
            o3d.core.Tensor(p.triangles.astype(np.uint32), o3d.core.uint32, _CPU),
        )
        dirs = pixel_rays(
            view.intrinsics, view.pose, np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5])
        )
        counts.append(int(np.isfinite(_cast(rc, view.pose, dirs)["t_hit"].numpy()).sum()))
    return counts, truncated


# ---------------------------------------------------------------------- one image
@dataclass(frozen=True, eq=False)
class DetectorSample:
    """One rendered image of the dataset with its labels and what made it.

    Attributes
    ----------
    index
        Image number.
    view
        The camera.
    image
        RGB, shape (imgsz, imgsz, 3), uint8 (after blur, before JPEG coding).
    people
        The labelled (visible) people.
    placed_people, distractors
        Every person put in the scene (seen or not), and the distractors.
    jpeg_quality
        Quality to code the image with.
    meta
        The image's row of ``meta.csv`` (without ``image`` and ``split``).
    rays_per_pixel
        Colour rays averaged into each pixel, shape (imgsz, imgsz), uint8: 4 or 9 round
        the people, distractors and their shadows, 1 elsewhere.
    boards
        The GCP boards seen: name and pixel box ``(x_min, y_min, x_max, y_max)`` (not
        labelled: a detector must leave them alone).
    """

    index: int
    view: DetectorView
    image: NDArray[np.uint8]
    people: list[PersonTruth]
    placed_people: list[PlacedObject]
    distractors: list[PlacedObject]
    jpeg_quality: int
    meta: dict[str, Any]
    rays_per_pixel: NDArray[np.uint8]
    boards: list[tuple[str, tuple[int, int, int, int]]]

    def label_lines(self) -> list[str]:
        """YOLO lines ``0 cx cy w h`` (normalised to the image size), one per labelled person."""
        n = self.view.intrinsics.width
        return [
            f"0 {(x0 + x1) / 2 / n:.6f} {(y0 + y1) / 2 / n:.6f} {(x1 - x0) / n:.6f} {(y1 - y0) / n:.6f}"
            for x0, y0, x1, y1 in (p.box_px for p in self.people)
        ]

    def jpeg(self) -> bytes:
        """The image coded as JPEG (deterministic)."""
        ok, buf = cv2.imencode(
            ".jpg",
            np.ascontiguousarray(self.image[:, :, ::-1]),
            [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality],
        )
        if not ok:
            raise DetectorDatasetError(f"image {self.index}: OpenCV could not code the JPEG")
        return bytes(buf.tobytes())


def _check_imgsz(imgsz: int) -> None:
    lo, hi = IMGSZ_RANGE
    if isinstance(imgsz, bool) or not isinstance(imgsz, int) or imgsz % 32 or not lo <= imgsz <= hi:
        raise DetectorDatasetError(
            f"imgsz {imgsz!r} must be a whole multiple of 32 in {lo}…{hi} px (YOLO's stride); e.g. 640"
        )


def render_detector_sample(world: DetectorWorld, index: int, imgsz: int) -> DetectorSample:
    """Draw and render image ``index`` of a detector dataset.

    Parameters
    ----------
    world
        The scenes (:func:`build_detector_world`); its seed seeds every draw.
    index
        Image number, ≥ 0; the image depends only on the seed, the index and ``imgsz``.
    imgsz
        Side of the square image, pixels, a multiple of 32 in :data:`IMGSZ_RANGE`.

    Returns
    -------
    DetectorSample

    Raises
    ------
    DetectorDatasetError
        If ``imgsz`` or ``index`` is out of range.
    """
    _check_imgsz(imgsz)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise DetectorDatasetError(f"image index {index!r} must be a whole number ≥ 0")
    seed = world.seed
    view = draw_view(world, imgsz, seeded_rng(seed, _VIEW, index))
    scene = world.scenes[view.dam]

    light = seeded_rng(seed, _LIGHT, index)
    elevation = float(light.uniform(*SUN_ELEVATION_RANGE_DEG))
    bearing = float(light.uniform(0.0, 360.0))
    ambient = float(light.uniform(*AMBIENT_RANGE))
    texture_seed = int(light.integers(0, 2**31 - 1))
    noise_sigma = float(light.uniform(0.8, 3.0))
    blur = float(light.uniform(0.4, 1.0)) if light.random() < _BLUR_FRACTION else 0.0
    quality = int(light.integers(80, 96))
    board_m = BOARD_SIZES_M[int(light.integers(len(BOARD_SIZES_M)))]
    exposure = float(math.exp(light.uniform(*np.log(EXPOSURE_RANGE))))
    kelvin = float(light.uniform(*COLOUR_TEMPERATURE_RANGE_K))

    objects_rng = seeded_rng(seed, _OBJECTS, index)
    background = bool(objects_rng.random() < BACKGROUND_FRACTION)
    n_people = 0 if background else int(objects_rng.integers(1, MAX_PEOPLE + 1))
    with_distractors = objects_rng.random() < _DISTRACTOR_FRACTION
    n_distractors = int(objects_rng.integers(1, _MAX_DISTRACTORS + 1)) if with_distractors else 0
    people, distractors = _place_objects(scene, view, n_people, n_distractors, objects_rng)
    boards = [replace(m, size_m=board_m) for m in world.markers[view.dam]]

    objects = people + distractors
    full_scene, first = scene.with_objects([(o.vertices_m, o.triangles) for o in objects])
    e, b = math.radians(elevation), math.radians(bearing)
    sun = (math.sin(b) * math.cos(e), math.cos(b) * math.cos(e), math.sin(e))
    render = render_rgb(
        full_scene,
        view.intrinsics,
        view.pose,
        sun_dir=sun,
        ambient=ambient,
        subpixel=supersample_map(view.intrinsics, view.pose, objects, scene=scene, sun_dir=sun),
        exposure=exposure,
        white_balance=colour_temperature_gains(kelvin),
        texture_seed=texture_seed,
        noise_rng=seeded_rng(seed, _NOISE, index),
        noise_sigma_dn=noise_sigma,
        albedo_override=object_albedo(boards, objects, int(first[0])),
    )
    image = render.image
    if blur > 0:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), blur), dtype=np.uint8)

    boxes = person_boxes(render.triangle, first, people)
    full_px, truncated = _unoccluded(view, people)
    by_name = {p.name: k for k, p in enumerate(people)}
    truths = []
    for name, x0, y0, x1, y1, n in boxes:
        p = people[by_name[name]]
        head = p.vertices_m[int(np.argmax(p.vertices_m[:, 2]))]
        truths.append(
            PersonTruth(
                name,
                (x0, y0, x1, y1),
                n,
                full_px[by_name[name]],
                truncated[by_name[name]],
                (float(p.footpoint_m[0]), float(p.footpoint_m[1]), float(p.footpoint_m[2])),
                (float(head[0]), float(head[1]), float(head[2])),
                p.height_m,
            )
        )
    seen_boards = _board_boxes(view, boards)
    heights = [t.box_height_px for t in truths]
    intr, c = view.intrinsics, view.pose.center_m
    meta: dict[str, Any] = {
        "dam": view.dam,
        "camera": view.camera,
        "focal_mm": round(view.focal_mm, 3),
        "scale": round(view.scale, 6),
        "fx_px": round(intr.fx, 4),
        "fy_px": round(intr.fy, 4),
        "cx_px": round(intr.cx, 4),
        "cy_px": round(intr.cy, 4),
        "k1": intr.k1,
        "k2": intr.k2,
        "p1": intr.p1,
        "p2": intr.p2,
        "camera_x_m": round(float(c[0]), 4),
        "camera_y_m": round(float(c[1]), 4),
        "camera_z_m": round(float(c[2]), 4),
        "height_above_ground_m": round(view.height_above_ground_m, 3),
        "azimuth_deg": round(view.azimuth_deg, 4),
        "pitch_deg": round(view.pitch_deg, 4),
        "roll_deg": 0.0,
        "aim_x_m": round(float(view.aim_m[0]), 3),
        "aim_y_m": round(float(view.aim_m[1]), 3),
        "aim_z_m": round(float(view.aim_m[2]), 3),
        "distance_to_aim_m": round(float(np.linalg.norm(c - view.aim_m)), 3),
        "capture": view.capture,
        "crop_x_px": view.crop_px[0],
        "crop_y_px": view.crop_px[1],
        "aimed_at_board": int(view.on_board),
        "view_tries": view.tries,
        "sun_elevation_deg": round(elevation, 3),
        "sun_bearing_deg": round(bearing, 3),
        "ambient": round(ambient, 4),
        "exposure": round(exposure, 4),
        "colour_temperature_k": round(kelvin, 1),
        "supersampled_share": round(float((render.rays_per_pixel > 1).mean()), 5),
        "texture_seed": texture_seed,
        "noise_sigma_dn": round(noise_sigma, 3),
        "blur_sigma_px": round(blur, 3),
        "jpeg_quality": quality,
        "gcp_board_m": board_m,
        "gcp_boards_seen": len(seen_boards),
        "background": int(background),
        "n_people_placed": len(people),
        "n_people": len(truths),
        "n_distractors": len(distractors),
        "min_box_h_px": min(heights) if heights else "",
        "max_box_h_px": max(heights) if heights else "",
    }
    return DetectorSample(
        index, view, image, truths, people, distractors, quality, meta, render.rays_per_pixel, seen_boards
    )


def _board_boxes(view: DetectorView, boards: list[GcpMarker]) -> list[tuple[str, tuple[int, int, int, int]]]:
    """The GCP boards (white margin included) that show in the crop: name and pixel box
    ``(x_min, y_min, x_max, y_max)`` clipped to the crop, at least 2 px each way."""
    n = view.intrinsics.width
    out = []
    for m in boards:
        uv, _, front = project(view.intrinsics, view.pose, m.board_corners_m())
        if not front.all():
            continue
        x0, y0 = np.clip(np.floor(uv.min(axis=0)), 0, n).astype(int)
        x1, y1 = np.clip(np.ceil(uv.max(axis=0)), 0, n).astype(int)
        if x1 - x0 >= 2 and y1 - y0 >= 2:
            out.append((m.name, (int(x0), int(y0), int(x1), int(y1))))
    return out


# ---------------------------------------------------------------------- dataset
_BOX_COLUMNS = [
    "image",
    "split",
    "id",
    "x_min",
    "y_min",
    "x_max",
    "y_max",
    "visible_px",
    "full_px",
    "visible_fraction",
    "truncated",
    "foot_x_m",
    "foot_y_m",
    "foot_z_m",
    "head_x_m",
    "head_y_m",
    "head_z_m",
    "height_m",
]


def _check_args(n_images: int, imgsz: int, seed: int, val_fraction: float) -> None:
    if isinstance(n_images, bool) or not isinstance(n_images, int) or not 1 <= n_images <= 999_999:
        raise DetectorDatasetError(f"n_images {n_images!r} must be a whole number in 1…999999")
    _check_imgsz(imgsz)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise DetectorDatasetError(f"seed {seed!r} must be a whole number ≥ 0")
    if not (isinstance(val_fraction, int | float) and 0.0 <= val_fraction < 1.0):
        raise DetectorDatasetError(f"val_fraction {val_fraction!r} must lie in [0, 1); e.g. 0.2")


def _split(n_images: int, seed: int, val_fraction: float) -> list[str]:
    """``train`` / ``val`` of each image: ``round(n · val_fraction)`` val images, at least one
    where the fraction is positive and there are two images or more, never all of them."""
    n_val = round(n_images * val_fraction)
    if val_fraction > 0 and n_images >= 2:
        n_val = min(max(n_val, 1), n_images - 1)
    n_val = min(n_val, n_images - 1)
    val = set(seeded_rng(seed, _SPLIT).permutation(n_images)[:n_val].tolist())
    return ["val" if k in val else "train" for k in range(n_images)]


def _clear(data: DetectorData) -> None:
    """Remove an earlier dataset's images, labels and Ultralytics label caches (only those)."""
    for split in data.SPLITS:
        for folder in (data.images(split), data.labels(split)):
            if folder.is_dir():
                for f in folder.iterdir():
                    if f.is_file() and _NAME.match(f.name):
                        f.unlink()
    for f in data.label_caches():
        f.unlink()


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.asarray(values, dtype=np.float64)
    q = np.quantile(a, [0.0, 0.1, 0.5, 0.9, 1.0])
    return {k: round(float(v), 3) for k, v in zip(("min", "p10", "median", "p90", "max"), q, strict=True)}


def write_detector_dataset(
    out: Path,
    *,
    n_images: int,
    imgsz: int,
    seed: int,
    dam: str = "case1",
    val_fraction: float = 0.2,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Render a person-detector dataset in the Ultralytics/YOLO layout (see the module).

    Parameters
    ----------
    out
        Folder to write; created if needed. An earlier dataset's ``NNNNNN.jpg`` /
        ``NNNNNN.txt`` files and ``labels/*.cache`` there are removed first, nothing else.
    n_images
        Images to render, 1…999999.
    imgsz
        Side of the square images, pixels; a multiple of 32 in :data:`IMGSZ_RANGE`.
    seed
        Seed of every draw, ≥ 0.
    dam
        The preset most images show (2/3 of them; the other preset the rest), or ``"all"``.
    val_fraction
        Share of images in ``val`` (at least one when positive and ``n_images ≥ 2``).
    log
        Called with one line per image written.

    Returns
    -------
    dict
        The summary written to ``summary.json`` (counts, the person-size distribution)
        plus ``seconds_total`` and ``images_per_s``, which the file leaves out.

    Raises
    ------
    DetectorDatasetError
        If an argument is out of range.
    """
    _check_args(n_images, imgsz, seed, val_fraction)
    say = log or (lambda _line: None)
    t0 = time.perf_counter()
    world = build_detector_world(seed, dam)
    splits = _split(n_images, seed, val_fraction)
    out.mkdir(parents=True, exist_ok=True)
    data = DetectorData(out)
    _clear(data)
    present = [split for split in data.SPLITS if split in splits]  # an empty folder is lost by git
    for split in present:
        data.images(split).mkdir(parents=True, exist_ok=True)
        data.labels(split).mkdir(parents=True, exist_ok=True)

    meta_rows: list[dict[str, Any]] = []
    box_rows: list[list[Any]] = []
    board_rows: list[list[Any]] = []
    heights: list[int] = []
    visible: list[float] = []
    for k in range(n_images):
        sample = render_detector_sample(world, k, imgsz)
        stem, split = f"{k:06d}", splits[k]
        data.image(split, stem).write_bytes(sample.jpeg())
        data.label(split, stem).write_text(
            "".join(f"{line}\n" for line in sample.label_lines()), encoding="utf-8"
        )
        name = data.image_key(split, stem)
        meta_rows.append({"image": name, "split": split, **sample.meta})
        board_rows.extend([name, split, gcp, *box] for gcp, box in sample.boards)
        for p in sample.people:
            box_rows.append(
                [
                    name,
                    split,
                    p.name,
                    *p.box_px,
                    p.visible_px,
                    p.full_px,
                    f"{p.visible_fraction:.4f}",
                    int(p.truncated),
                    *(f"{v:.4f}" for v in p.footpoint_m),
                    *(f"{v:.4f}" for v in p.head_m),
                    f"{p.height_m:.4f}",
                ]
            )
            heights.append(p.box_height_px)
            visible.append(p.visible_fraction)
        m = sample.meta
        say(
            f"  {name}: {m['dam']} {m['camera']} f={m['fx_px']:.0f}px h={m['height_above_ground_m']:.0f}m "
            f"pitch={m['pitch_deg']:.0f}° {m['n_people']} people "
            f"(box h {m['min_box_h_px']}–{m['max_box_h_px']} px)"
        )

    write_csv(data.meta, list(meta_rows[0]), [list(r.values()) for r in meta_rows])
    write_csv(data.boxes, _BOX_COLUMNS, box_rows)
    write_csv(data.boards, ["image", "split", "gcp", "x_min", "y_min", "x_max", "y_max"], board_rows)
    ultralytics = {
        "path": str(out.resolve()),
        **{split: data.images(split).relative_to(out).as_posix() for split in present},
        "names": {0: "person"},
        "nc": 1,
    }
    data.data_yaml.write_text(
        yaml.safe_dump(ultralytics, sort_keys=False, allow_unicode=True), encoding="utf-8"
    )

    edges = np.asarray(SIZE_BINS_PX)
    counts = np.histogram(np.asarray(heights, dtype=np.float64), bins=edges)[0] if heights else np.zeros(7)
    summary: dict[str, Any] = {
        "mode": "detector",
        "seed": seed,
        "imgsz": imgsz,
        "dam": dam,
        "n_images": n_images,
        "val_fraction": val_fraction,
        "splits": {s: splits.count(s) for s in ("train", "val")},
        "dams": {d: sum(r["dam"] == d for r in meta_rows) for d in world.dam_names},
        "cameras": {c: sum(r["camera"] == c for r in meta_rows) for c in ("wide", "zoom")},
        "captures": {c: sum(r["capture"] == c for r in meta_rows) for c in CAPTURE_MIX},
        "images_with_gcp_boards": sum(int(r["gcp_boards_seen"]) > 0 for r in meta_rows),
        "gcp_boards_seen": len(board_rows),
        "background_drawn": sum(int(r["background"]) for r in meta_rows),
        "images_without_people": sum(r["n_people"] == 0 for r in meta_rows),
        "people_placed": sum(int(r["n_people_placed"]) for r in meta_rows),
        "people_labelled": len(heights),
        "distractors": sum(int(r["n_distractors"]) for r in meta_rows),
        "people_le_8px": sum(h <= 8 for h in heights),
        "people_ge_64px": sum(h >= 64 for h in heights),
        "people_partly_hidden": sum(v < 0.9 for v in visible),
        "box_height_px": _stats([float(h) for h in heights]),
        "box_height_histogram": {"edges_px": list(SIZE_BINS_PX), "counts": [int(c) for c in counts]},
        "height_above_ground_m": _stats([float(r["height_above_ground_m"]) for r in meta_rows]),
        "pitch_deg": _stats([float(r["pitch_deg"]) for r in meta_rows]),
        "focal_px": _stats([float(r["fx_px"]) for r in meta_rows]),
        "supersampled_share": _stats([float(r["supersampled_share"]) for r in meta_rows]),
    }
    # timings differ run to run: keep them out of the file, which must be byte-identical
    write_json_atomic(summary, data.summary)
    seconds = time.perf_counter() - t0
    return {**summary, "seconds_total": round(seconds, 3), "images_per_s": round(n_images / seconds, 4)}
