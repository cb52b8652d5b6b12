"""The digital twin written to disk: a dam, its GCPs, epochs of flights, and the truth.

It is written through :class:`damwatch.dataset.DamData`, whose module documents the
layout: ``dam.yaml`` and ``gcps.csv`` (total-station local, RTK geodetic, marker ids), per
epoch the wide-camera JPEGs with DJI EXIF/XMP metadata, 16-bit centi-kelvin thermal
images, YOLO labels of the people, an ODM ``gcp_list.txt`` from the true marker
projections and a terrestrial laser scan; and the truth (the true transform, check
points over the flight volume, true cameras, targets, boxes, seepage outlines, and the
parameters used with the counts in ``synth.json``).

Epoch ids are ISO dates, 30 days apart from 2024-05-06. Every random draw comes from a
generator seeded by ``(seed, purpose, epoch, …)``, so the same parameters give
byte-identical files, and a change to one part (say, the people) leaves the others'
draws alone.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import date, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import yaml
from numpy.random import Generator
from numpy.typing import NDArray

from damwatch.atomic import write_json_atomic
from damwatch.camera import Intrinsics, Pose, project
from damwatch.dataset import DamData, EpochData
from damwatch.ingest.dji import ImageMetadata
from damwatch.params import SynthParams
from damwatch.progress import advance
from damwatch.synth.dji_metadata import write_dji_jpeg
from damwatch.synth.flight import PROFILES, Capture, FlightProfile, plan_flight
from damwatch.synth.layout import place_distractors, place_people, seepage_patches
from damwatch.synth.markers import GcpMarker, layout_gcps, marker_albedo
from damwatch.synth.objects import PlacedObject
from damwatch.synth.render import DEFAULT_SUN_DIR, AlbedoOverride, render_rgb, supersample_map
from damwatch.synth.scan import default_stations, simulate_scan, write_las, write_ply
from damwatch.synth.scene import DamGeometry, DamScene, build_scene
from damwatch.synth.sensors import TrueCamera, observe, survey_gcps
from damwatch.synth.settlement import settled
from damwatch.synth.thermal import (
    CoolPatch,
    ThermalConditions,
    drift_offsets,
    render_thermal,
    write_thermal_tiff,
)
from damwatch.synth.truth import check_points, site_transform
from damwatch.transform.models import PlaneAnomalyTransform

__all__ = [
    "EPOCH_START",
    "EpochContent",
    "EpochFiles",
    "TwinWorld",
    "build_world",
    "epoch_id",
    "label_owners",
    "object_albedo",
    "person_boxes",
    "plan_epoch",
    "render_epoch",
    "seeded_rng",
    "write_csv",
    "write_twin",
]

FloatArray = NDArray[np.float64]

EPOCH_START = date(2024, 5, 6)
EPOCH_STEP = timedelta(days=30)
SCAN_STEP_DEG = {"tiny": 0.5, "small": 0.2, "full": 0.1}
MIN_BOX_PIXELS = 3
"""A person is labelled where at least this many of its pixels are visible."""

# purposes of the seeded generators
_SCENE, _SURVEY, _PEOPLE, _REGULAR, _SEEPAGE, _FLIGHT, _NOISE, _IMAGE, _SCAN, _CHECK = range(10)


def seeded_rng(seed: int, purpose: int, *more: int) -> Generator:
    """The generator of one purpose (and epoch, image …) of a seed: independent streams."""
    return np.random.default_rng([seed, purpose, *more])


def epoch_id(index: int) -> str:
    """ISO date of the epoch with this 0-based index."""
    return (EPOCH_START + index * EPOCH_STEP).isoformat()


@dataclass(frozen=True, eq=False)
class TwinWorld:
    """What stays the same over every epoch: the dam, the truth, the GCPs.

    Attributes
    ----------
    params
        The ``synth`` section used.
    profile
        Flight size.
    scene
        The dam in its valley, without people.
    truth
        The true geodetic ↔ local transform.
    markers
        The GCP targets (true centres).
    gcp_local_m, gcp_geodetic
        The GCPs as surveyed: total-station local (n, 3); RTK ``lat, lon, h`` (n, 3).
    """

    params: SynthParams
    profile: FlightProfile
    scene: DamScene
    truth: PlaneAnomalyTransform
    markers: list[GcpMarker]
    gcp_local_m: FloatArray
    gcp_geodetic: FloatArray

    @property
    def geometry(self) -> DamGeometry:
        """The dam's dimensions."""
        return self.scene.geometry

    @property
    def takeoff_h_m(self) -> float:
        """Ellipsoidal height of the take-off point, the crest centre (DJI's RelativeAltitude zero)."""
        return float(self.truth.inverse(np.array([[0.0, 0.0, self.geometry.crest_z_m]]))[2][0])


def build_world(params: SynthParams) -> TwinWorld:
    """Build the scene, the truth and the surveyed GCPs of a twin."""
    profile = PROFILES[params.profile]
    if params.image_width is not None:
        profile = replace(profile, image_width=params.image_width)
    geometry = DamGeometry.preset(params.dam)
    scene = build_scene(geometry, seeded_rng(params.seed, _SCENE))
    truth = site_transform(params.site)
    size = params.gcps.marker_size_m or profile.gcp_marker_m
    markers = layout_gcps(geometry, params.gcps.count, size)
    centres = np.array([m.center_m for m in markers])
    centres[:, 2] = scene.surface_height(centres[:, 0], centres[:, 1])
    markers = [
        GcpMarker(m.name, m.marker_id, (m.center_m[0], m.center_m[1], float(z)), m.size_m, m.yaw_deg)
        for m, z in zip(markers, centres[:, 2], strict=True)
    ]
    local, geodetic = survey_gcps(centres, truth, params.sensors, seeded_rng(params.seed, _SURVEY))
    return TwinWorld(params, profile, scene, truth, markers, local, geodetic)


@dataclass(frozen=True, eq=False)
class EpochContent:
    """One epoch's people, distractors, cool patches and flight."""

    epoch: str
    index: int
    people: list[PlacedObject]
    distractors: list[PlacedObject]
    patches: list[CoolPatch]
    captures: list[Capture]
    scene: DamScene
    first_triangle: NDArray[np.int64]


def plan_epoch(world: TwinWorld, index: int) -> EpochContent:
    """People, patches and the flight of epoch ``index``; the scene with the people in it."""
    p = world.params
    people = place_people(
        world.scene, p.people, seeded_rng(p.seed, _PEOPLE, index), regular_rng=seeded_rng(p.seed, _REGULAR)
    )
    distractors = place_distractors(world.scene, p.people, seeded_rng(p.seed, _PEOPLE, index, 1))
    patches = seepage_patches(world.scene, p.seepage, seeded_rng(p.seed, _SEEPAGE), index)
    objects = people + distractors
    ground = settled(world.scene, p.settlement, index)  # the crest's known settlement, if any
    scene, first = ground.with_objects([(o.vertices_m, o.triangles) for o in objects])
    targets = [(m.name, np.asarray(m.center_m)) for m in world.markers]
    targets += [(o.name, o.centre_m) for o in people]
    targets += [(c.name, np.asarray(c.center_m)) for c in patches if c.kind == "seepage"]
    # interleave so that a short flight still aims at each kind of target
    order = sorted(range(len(targets)), key=lambda k: (k % 3, k))
    captures = plan_flight(
        world.geometry,
        world.profile,
        seeded_rng(p.seed, _FLIGHT, index),
        targets=[targets[k] for k in order],
        people=[(o.name, o.centre_m) for o in people],
    )
    return EpochContent(epoch_id(index), index, people, distractors, patches, captures, scene, first)


def object_albedo(markers: list[GcpMarker], objects: list[PlacedObject], n_ground: int) -> AlbedoOverride:
    """The albedo hook of a scene with GCP boards on its ground and objects after it.

    Parameters
    ----------
    markers
        GCP boards printed on the ground triangles.
    objects
        The objects in the order they were added with :meth:`DamScene.with_objects`;
        each paints its own hits (:meth:`PlacedObject.albedo`: people their clothes).
    n_ground
        Number of triangles of the scene before the objects.
    """
    first = np.cumsum([n_ground] + [len(o.triangles) for o in objects])

    def albedo(points: FloatArray, triangles: NDArray[np.int64]) -> tuple[NDArray[np.bool_], FloatArray]:
        if markers:
            on_board, rgb = marker_albedo(markers, points)
            on_board &= triangles < n_ground
        else:
            on_board, rgb = np.zeros(len(points), dtype=bool), np.zeros((len(points), 3))
        is_object = triangles >= n_ground
        if is_object.any():
            owner = np.searchsorted(first, triangles, side="right") - 1
            for k in np.unique(owner[is_object]):
                sel = np.flatnonzero(is_object & (owner == k))
                rgb[sel] = objects[k].albedo(points[sel], triangles[sel] - first[k])
        return on_board | is_object, rgb

    return albedo


def _overlay(world: TwinWorld, content: EpochContent) -> AlbedoOverride:
    return object_albedo(world.markers, content.people + content.distractors, int(content.first_triangle[0]))


def _laser_range(scene: DamScene, pose: Pose) -> float:
    ray = np.concatenate([pose.center_m, pose.optical_axis]).astype(np.float32)[None, :]
    out = scene.raycasting_scene().cast_rays(o3d.core.Tensor(ray, o3d.core.float32, o3d.core.Device("CPU:0")))
    return float(out["t_hit"].numpy()[0])


def person_boxes(
    triangle: NDArray[np.int64], first_triangle: NDArray[np.int64], people: list[PlacedObject]
) -> list[tuple[str, int, int, int, int, int]]:
    """Visible people in an image: ``(id, x_min, y_min, x_max, y_max, visible_px)``.

    Boxes are in pixels, corner convention (``x_max`` is one past the last column).
    """
    out = []
    for k, person in enumerate(people):
        rows, cols = np.nonzero((triangle >= first_triangle[k]) & (triangle < first_triangle[k + 1]))
        if rows.size >= MIN_BOX_PIXELS:
            out.append(
                (
                    person.name,
                    int(cols.min()),
                    int(rows.min()),
                    int(cols.max()) + 1,
                    int(rows.max()) + 1,
                    int(rows.size),
                )
            )
    return out


def gcp_observations(
    scene: DamScene, intrinsics: Intrinsics, pose: Pose, markers: list[GcpMarker]
) -> list[tuple[str, float, float]]:
    """Where each visible GCP's centre appears in an image: ``(name, u, v)`` pixels."""
    centres = np.array([m.center_m for m in markers])
    uv, _, in_front = project(intrinsics, pose, centres)
    out = []
    for m, (u, v), front, c in zip(markers, uv, in_front, centres, strict=True):
        if not (front and 0 <= u < intrinsics.width and 0 <= v < intrinsics.height):
            continue
        d = c - pose.center_m
        dist = float(np.linalg.norm(d))
        ray = np.concatenate([pose.center_m, d / dist]).astype(np.float32)[None, :]
        t = scene.raycasting_scene().cast_rays(
            o3d.core.Tensor(ray, o3d.core.float32, o3d.core.Device("CPU:0"))
        )
        if abs(float(t["t_hit"].numpy()[0]) - dist) < 0.05:
            out.append((m.name, float(u), float(v)))
    return out


@dataclass
class EpochFiles:
    """What :func:`render_epoch` wrote, for the truth files (and tests)."""

    cameras: list[TrueCamera]
    metadata: list[ImageMetadata]
    boxes: list[tuple[str, str, str, int, int, int, int, int]]
    gcp_observations: list[tuple[str, float, float, str]]
    """``(gcp, u, v, image)``, pixels in the corner convention."""


def render_epoch(
    world: TwinWorld, content: EpochContent, dam: DamData, *, log: Callable[[str], None], scan: bool = True
) -> EpochFiles:
    """Render and write one epoch's images, metadata, labels, GCP file and (with ``scan``) laser scan
    into ``dam``'s folder of the epoch.

    The RGB images are lit by the renderer's default sun (the same in every epoch, so the
    ground looks alike for SfM); the pixels round each person and distractor and its
    shadow are supersampled (:func:`damwatch.synth.render.supersample_map`), the others
    keep one ray each. A ``zoom`` capture writes its zoom image alone (no thermal frame,
    no GCP picks). Labels are the people's visible pixels (:func:`person_boxes`), for
    every image."""
    folder = dam.epoch(content.epoch)
    p = world.params
    cam = world.profile.rgb_camera()
    tcam = world.profile.thermal_camera()
    overlay = _overlay(world, content)
    start = datetime.combine(date.fromisoformat(content.epoch), datetime.min.time()) + timedelta(hours=10)
    files = EpochFiles([], [], [], [])
    takeoff = world.takeoff_h_m
    noise = seeded_rng(p.seed, _NOISE, content.index)
    conditions = ThermalConditions.for_epoch(p.seepage, content.index)
    drift = drift_offsets(
        len(content.captures), p.seepage.drift_k, seeded_rng(p.seed, _NOISE, content.index, 1)
    )
    objects = content.people + content.distractors
    for k, cap in enumerate(content.captures):
        pose = Pose.from_gimbal(cap.center_m, cap.azimuth_deg, cap.pitch_deg, cap.roll_deg)
        img_rng = seeded_rng(p.seed, _IMAGE, content.index, k)
        zoom = cap.kind == "zoom"
        camera = world.profile.camera_for(cap)
        # the flight's sun is the renderer's default; only the pixels round the people and
        # distractors (and their shadows) are supersampled, the rest are as one ray gives
        # them (a zoom frame's people are large: one ray a pixel)
        rgb = render_rgb(
            content.scene,
            camera,
            pose,
            texture_seed=p.seed,
            albedo_override=overlay,
            noise_rng=img_rng,
            subpixel=None
            if zoom
            else supersample_map(cam, pose, objects, scene=content.scene, sun_dir=DEFAULT_SUN_DIR),
        )
        name = f"{cap.name}_Z.JPG" if zoom else f"{cap.name}_W.JPG"
        laser = _laser_range(content.scene, pose) if cap.target is not None else None
        meta, record = observe(
            cap,
            world.truth,
            p.sensors,
            noise,
            image_name=dam.image_key(content.epoch, name),
            width=camera.width,
            height=camera.height,
            when=start + timedelta(seconds=3 * k),
            takeoff_h_m=takeoff,
            true_range_m=laser if laser is not None and np.isfinite(laser) else None,
            image_source="ZoomCamera" if zoom else "WideCamera",
            focal_length_mm=cap.focal_mm,
        )
        write_dji_jpeg(folder.rgb_image(name), np.ascontiguousarray(rgb.image[:, :, ::-1]), meta)
        files.cameras.append(record)
        files.metadata.append(meta)
        boxes = person_boxes(rgb.triangle, content.first_triangle, content.people)
        _write_labels(folder, name, boxes, camera)
        files.boxes += [(content.epoch, name, pid, x0, y0, x1, y1, n) for pid, x0, y0, x1, y1, n in boxes]
        advance(f"twin {content.epoch}", k + 1, len(content.captures))
        if zoom:  # the zoom image alone: no thermal frame, no GCP picks for SfM
            log(f"  {content.epoch} {name} (zoom {cap.focal_mm:g} mm at {cap.target}) {len(boxes)} people")
            continue
        thermal = render_thermal(
            content.scene,
            tcam,
            pose,
            content.patches,
            seed=p.seed,
            noise_rng=img_rng,
            conditions=conditions,
            offset_k=float(drift[k]),
        )
        write_thermal_tiff(thermal.celsius, folder.thermal_image(cap.name))
        for gcp, u, v in gcp_observations(content.scene, cam, pose, world.markers):
            files.gcp_observations.append((gcp, u, v, name))
        log(f"  {content.epoch} {name} ({cap.kind}) {len(boxes)} people")
    _write_gcp_list(world, folder.gcp_list, files.gcp_observations)
    if scan:
        _write_scan(world, content, folder)
    return files


def _write_labels(
    folder: EpochData, name: str, boxes: list[tuple[str, int, int, int, int, int]], camera: Intrinsics
) -> None:
    """The image's YOLO label file: one line per person box, fractions of its size."""
    lines = [
        f"0 {(x0 + x1) / 2 / camera.width:.6f} {(y0 + y1) / 2 / camera.height:.6f} "
        f"{(x1 - x0) / camera.width:.6f} {(y1 - y0) / camera.height:.6f}"
        for _, x0, y0, x1, y1, _ in boxes
    ]
    folder.labels.mkdir(parents=True, exist_ok=True)
    folder.label_file(name).write_text("".join(f"{line}\n" for line in lines))


def _write_scan(world: TwinWorld, content: EpochContent, folder: EpochData) -> None:
    p = world.params
    ground = settled(world.scene, p.settlement, content.index)
    cloud = simulate_scan(
        ground,
        default_stations(world.scene, angular_step_deg=SCAN_STEP_DEG[p.profile]),
        seeded_rng(p.seed, _SCAN, content.index),
    )
    folder.scan.mkdir(parents=True, exist_ok=True)
    write_ply(cloud, folder.scan_ply)
    write_las(cloud, folder.scan_las, creation_date=date.fromisoformat(content.epoch))


def _write_gcp_list(world: TwinWorld, path: Path, observations: list[tuple[str, float, float, str]]) -> None:
    """ODM ``gcp_list.txt``: the CRS, then ``geo_x geo_y geo_z im_x im_y image gcp``.

    ODM and OpenSfM put the pixel origin at the *centre* of the top-left pixel, so the
    twin's corner-convention coordinates are written less half a pixel.
    """
    projection = world.truth.projection
    by_name = {m.name: k for k, m in enumerate(world.markers)}
    lat, lon, h = world.gcp_geodetic.T
    e, n = projection.forward(lat, lon)
    rows = [projection.srs]
    for gcp, u, v, image in observations:
        k = by_name[gcp]
        rows.append(f"{e[k]:.4f} {n[k]:.4f} {h[k]:.4f} {u - 0.5:.3f} {v - 0.5:.3f} {image} {gcp}")
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def label_owners(twin: Path) -> dict[tuple[str, str], str]:
    """Which true person each YOLO label line of a twin is, to score what was located.

    Returns
    -------
    dict
        ``(epoch, "<image>#<k>")`` → person id, ``k`` counting an image's label lines from
        1 — the target id the localisation gives detection ``k``. The twin writes an
        image's label lines in the order of its rows in ``truth/boxes.csv``.
    """
    owners: dict[tuple[str, str], str] = {}
    lines: dict[tuple[str, str], int] = {}
    with DamData(Path(twin)).truth.boxes.open(newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            key = (r["epoch"], r["image"])
            lines[key] = lines.get(key, 0) + 1
            owners[(r["epoch"], f"{r['image']}#{lines[key]}")] = r["id"]
    return owners


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    """A CSV file with a header, ``\n`` line ends; the folder is created."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def _regions(g: DamGeometry) -> dict[str, list[list[float]]]:
    """Crest and slopes in plan for the comparisons' per-region statistics (dam.yaml ``regions``)."""
    x, w = g.crest_length_m / 2, g.crest_width_m / 2

    def band(y0: float, y1: float) -> list[list[float]]:
        return [[-x, y0], [x, y0], [x, y1], [-x, y1]]

    return {
        "crest": band(-w, w),
        "upstream_slope": band(g.upstream_toe_y_m, -w),
        "downstream_slope": band(w, g.downstream_toe_y_m),
    }


def _footprint(scene: DamScene, rows: int = 24) -> list[list[float]]:
    """The dam body's visible surface in plan: from the waterline to the downstream toe,
    between the abutments (where the ground is the dam's section, not the valley's
    flanks), as a polygon of ``2 · rows`` vertices, metres."""
    g = scene.geometry
    ys = np.linspace(g.waterline_y_m, g.downstream_toe_y_m, rows)
    xs = np.arange(0.0, g.crest_length_m, 0.25)
    right: list[list[float]] = []
    left: list[list[float]] = []
    for y in ys:
        for sign, edge in ((1.0, right), (-1.0, left)):
            z = scene.surface_height(sign * xs, np.full(xs.shape, y))
            off = np.flatnonzero(np.abs(z - g.section_z(y)) > 0.05)
            x = xs[off[0] - 1] if off.size and off[0] > 0 else xs[-1] if not off.size else 0.0
            edge.append([round(float(sign * x), 3), round(float(y), 3)])
    return right + left[::-1]


def _dam_yaml(world: TwinWorld, dam: DamData) -> None:
    g = world.geometry
    half_l, half_w = g.crest_length_m / 2 + 5.0, g.crest_width_m / 2
    zones = [
        {
            "name": "crest road",
            "rule": "allowed",
            "polygon": [[-half_l, -half_w], [half_l, -half_w], [half_l, half_w], [-half_l, half_w]],
        },
        {
            "name": "upstream slope near the reservoir",
            "rule": "alarm",
            "polygon": [
                [-half_l, g.waterline_y_m - 15.0],
                [half_l, g.waterline_y_m - 15.0],
                [half_l, -half_w],
                [-half_l, -half_w],
            ],
        },
        {
            "name": "downstream slope",
            "rule": "warn",
            "polygon": [
                [-half_l, half_w],
                [half_l, half_w],
                [half_l, g.downstream_toe_y_m],
                [-half_l, g.downstream_toe_y_m],
            ],
        },
        {
            "name": "toe drain and river channel",
            "rule": "alarm",
            "polygon": [
                [-half_l, g.downstream_toe_y_m],
                [half_l, g.downstream_toe_y_m],
                [half_l, g.drain_edges_y_m[3] + 30.0],
                [-half_l, g.drain_edges_y_m[3] + 30.0],
            ],
        },
    ]
    y0, _, _, y3 = g.drain_edges_y_m
    footprint = _footprint(world.scene)
    drain = [
        [-half_l - 20.0, y0 - 1.0],
        [half_l + 20.0, y0 - 1.0],
        [half_l + 20.0, y3 + 1.0],
        [-half_l - 20.0, y3 + 1.0],
    ]
    doc = {
        "name": f"twin-{world.params.dam}",
        "projection": world.truth.projection.srs,
        "height_reference": f"twin local datum (crest at {g.crest_z_m:g} m)",
        "gcp_file": dam.gcp_file.relative_to(dam.path).as_posix(),
        "fence_zones": zones,
        "regions": _regions(g),
        "footprint": footprint,
        "exclusion_zones": [{"name": "toe drain", "polygon": drain}],
        "schedule": "0 9 * * 1",
    }
    dam.dam_config.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")


def write_twin(out: Path, params: SynthParams, *, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Write a whole twin (see the module's layout) and return its summary.

    Parameters
    ----------
    out
        Folder to write; created if needed. Files of an earlier twin there are overwritten.
    params
        The ``synth`` section.
    log
        Called with one line per image written.

    Returns
    -------
    dict
        Counts and timings, also written to ``truth/synth.json``.
    """
    say = log or (lambda _line: None)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    dam = DamData(out)
    world = build_world(params)
    _dam_yaml(world, dam)
    write_csv(
        dam.gcp_file,
        ["name", "X", "Y", "Z", "lat", "lon", "h", "marker_id"],
        [
            [
                m.name,
                *(f"{v:.4f}" for v in world.gcp_local_m[k]),
                f"{world.gcp_geodetic[k, 0]:.10f}",
                f"{world.gcp_geodetic[k, 1]:.10f}",
                f"{world.gcp_geodetic[k, 2]:.4f}",
                m.marker_id,
            ]
            for k, m in enumerate(world.markers)
        ],
    )
    truth = dam.truth
    write_json_atomic({"damwatch_transform": 1, **world.truth.to_dict()}, truth.transform)

    cameras: list[TrueCamera] = []
    boxes: list[tuple[str, str, str, int, int, int, int, int]] = []
    targets: list[list[Any]] = []
    features: list[dict[str, Any]] = []
    highest = world.geometry.crest_z_m
    timings: dict[str, float] = {}
    for index in range(params.epochs):
        t_epoch = time.perf_counter()
        content = plan_epoch(world, index)
        files = render_epoch(world, content, dam, log=say)
        timings[content.epoch] = time.perf_counter() - t_epoch
        cameras += files.cameras
        boxes += files.boxes
        highest = max([highest, *(c.center_m[2] for c in content.captures)])
        for m in world.markers:
            targets.append([m.name, content.epoch, "gcp", *m.center_m, *m.center_m])
        for o in content.people + content.distractors:
            kind = "person" if o.kind == "person" else "distractor"
            targets.append([o.name, content.epoch, kind, *o.footpoint_m, *o.centre_m])
        for c in content.patches:
            if c.kind == "seepage":
                targets.append([c.name, content.epoch, "seepage", *c.center_m, *c.center_m])
            ring = c.outline_m().tolist()
            features.append(
                {
                    "type": "Feature",
                    "properties": {
                        "epoch": content.epoch,
                        "name": c.name,
                        "kind": c.kind,
                        "delta_k": c.delta_k,
                        "area_m2": round(c.area_m2, 3),
                    },
                    "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
                }
            )

    write_csv(
        truth.cameras,
        ["image", "lat", "lon", "h", "X", "Y", "Z", "yaw_deg", "pitch_deg", "roll_deg"],
        [
            [
                c.image,
                f"{c.lat_deg:.10f}",
                f"{c.lon_deg:.10f}",
                f"{c.h_ellps_m:.4f}",
                *(f"{v:.4f}" for v in c.local_m),
                f"{c.yaw_deg:.6f}",
                f"{c.pitch_deg:.6f}",
                f"{c.roll_deg:.6f}",
            ]
            for c in cameras
        ],
    )
    write_csv(
        truth.targets,
        ["id", "epoch", "kind", "X", "Y", "Z", "X_center", "Y_center", "Z_center"],
        [[*row[:3], *(f"{v:.4f}" for v in row[3:])] for row in targets],
    )
    write_csv(
        truth.boxes,
        ["epoch", "image", "id", "x_min", "y_min", "x_max", "y_max", "visible_px"],
        [list(b) for b in boxes],
    )
    (truth.seepage).write_text(
        json.dumps(
            {"type": "FeatureCollection", "crs_note": "local dam frame, metres", "features": features},
            indent=1,
        )
        + "\n",
        encoding="utf-8",
    )
    x0, x1, y0, y1 = world.scene.extent_m
    local, lat, lon, h = check_points(
        world.truth,
        seeded_rng(params.seed, _CHECK),
        max(1000, 10 * len(cameras)),
        x_range_m=(x0 * 0.9, x1 * 0.9),
        y_range_m=(y0 * 0.9, y1 * 0.9),
        z_range_m=(world.geometry.base_z_m - 5.0, highest + 20.0),
    )
    write_csv(
        truth.check_points,
        ["name", "lat", "lon", "h", "X", "Y", "Z"],
        [
            [
                f"K{k + 1:05d}",
                f"{lat[k]:.10f}",
                f"{lon[k]:.10f}",
                f"{h[k]:.4f}",
                *(f"{v:.4f}" for v in local[k]),
            ]
            for k in range(len(local))
        ],
    )
    summary = {
        "dam": params.dam,
        "profile": params.profile,
        "seed": params.seed,
        "epochs": [epoch_id(i) for i in range(params.epochs)],
        "images_per_epoch": len(cameras) // params.epochs,
        "people_boxes": len(boxes),
        "check_points": len(local),
        "seconds_per_epoch": {k: round(v, 3) for k, v in timings.items()},
        "seconds_total": round(time.perf_counter() - t0, 3),
        "params": params.model_dump(mode="json"),
    }
    # timings differ run to run: keep them out of the files that must be byte-identical
    write_json_atomic({k: v for k, v in summary.items() if not k.startswith("seconds")}, truth.synth)
    return summary
