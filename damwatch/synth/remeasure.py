"""The paper's remeasurement protocol flown in the twin (Tables 1, 6, 7).

Each GCP is measured again from several random UAV positions and heights with the laser
aimed at its centre: the aircraft hovers, points the gimbal at the target, fires, and
records its (noisy) RTK position, attitude and range, as DJI writes them. The true
laser range comes from ray casting the twin's scene, so a board hidden behind the
dam's edge is not measured from there (the position is drawn again).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import pandas as pd
from numpy.typing import NDArray

from damwatch.dataset import DamData
from damwatch.errors import DegenerateGeometryError, InputFileError
from damwatch.ingest.dji import ImageMetadata, read_dji_metadata
from damwatch.localise.capture import capture_geometry
from damwatch.localise.detections import Detection
from damwatch.localise.locate import SensorSigmas, laser_point, locate_by_ray
from damwatch.localise.remeasure import error_table, remeasurement_summary
from damwatch.localise.surface import Surface
from damwatch.params import LocaliseParams, SynthParams
from damwatch.sfm.priors import image_intrinsics
from damwatch.synth.flight import Capture, aim
from damwatch.synth.sensors import observe
from damwatch.synth.twin import TwinWorld, build_world, seeded_rng
from damwatch.transform.models import Transform

__all__ = [
    "Remeasurement",
    "remeasure_gcps",
    "remeasure_pedestrians",
    "remeasurement_report",
    "simulate_remeasurement",
    "twin_params",
]

FloatArray = NDArray[np.float64]
_ANY = (0.01, 0.01)  # antenna σ: not used where only the points are wanted

_PURPOSE = 20  # beside the twin's own generator purposes (0–9)
_MAX_TRIES = 50
_HIT_TOLERANCE_M = 0.05


@dataclass(frozen=True)
class Remeasurement:
    """One laser measurement of a GCP.

    Attributes
    ----------
    gcp : str
        The GCP measured.
    true_m : tuple of float
        Its true centre, local X, Y, Z metres.
    capture : Capture
        The true pose of the aircraft's camera.
    meta : ImageMetadata
        What the aircraft recorded (noisy position, angles and range).
    """

    gcp: str
    true_m: tuple[float, float, float]
    capture: Capture
    meta: ImageMetadata

    @property
    def meta_name(self) -> str:
        """A name for the measurement, as an image's would be."""
        return f"{self.capture.name}.JPG"


def simulate_remeasurement(
    world: TwinWorld,
    *,
    per_gcp: int = 10,
    height_range_m: tuple[float, float] = (15.0, 80.0),
    distance_range_m: tuple[float, float] = (5.0, 60.0),
    seed: int = 0,
) -> list[Remeasurement]:
    """Measure every GCP ``per_gcp`` times from random positions.

    Parameters
    ----------
    world
        The twin (its scene, truth transform, GCPs and sensor noise).
    per_gcp
        Measurements per GCP.
    height_range_m
        Height of the aircraft above the GCP, metres (uniform).
    distance_range_m
        Horizontal distance from the GCP, metres (uniform; bearing uniform).
    seed
        Added to the twin's seed: another campaign over the same dam.

    Raises
    ------
    DegenerateGeometryError
        If a GCP cannot be seen from any of many drawn positions.
    """
    if per_gcp < 1:
        raise ValueError(f"per_gcp must be at least 1, got {per_gcp}")
    p = world.params
    rng = seeded_rng(p.seed, _PURPOSE, seed)
    scene = world.scene.raycasting_scene()
    camera = world.profile.rgb_camera()
    takeoff = world.takeoff_h_m
    start = datetime(2024, 6, 1, 10, 0, 0)
    out: list[Remeasurement] = []
    for marker in world.markers:
        target = np.asarray(marker.center_m, dtype=np.float64)
        for k in range(per_gcp):
            capture, distance = _draw_position(
                scene, target, rng, height_range_m, distance_range_m, marker.name, f"R{len(out) + 1:04d}"
            )
            meta, _ = observe(
                capture,
                world.truth,
                p.sensors,
                rng,
                image_name=f"{marker.name}_{k + 1:02d}",
                width=camera.width,
                height=camera.height,
                when=start + timedelta(seconds=20 * len(out)),
                takeoff_h_m=takeoff,
                true_range_m=distance,
            )
            out.append(Remeasurement(marker.name, marker.center_m, capture, meta))
    return out


def _draw_position(
    scene: o3d.t.geometry.RaycastingScene,
    target: np.ndarray,
    rng: np.random.Generator,
    height_range_m: tuple[float, float],
    distance_range_m: tuple[float, float],
    name: str,
    capture_name: str,
) -> tuple[Capture, float]:
    for _ in range(_MAX_TRIES):
        h = rng.uniform(*height_range_m)
        r = rng.uniform(*distance_range_m)
        bearing = rng.uniform(0.0, 2.0 * math.pi)
        centre = target + np.array([r * math.sin(bearing), r * math.cos(bearing), h])
        azimuth, pitch = aim(centre, target)
        direction = (target - centre) / np.linalg.norm(target - centre)
        ray = np.concatenate([centre, direction]).astype(np.float32)[None, :]
        hit = scene.cast_rays(o3d.core.Tensor(ray, o3d.core.float32, o3d.core.Device("CPU:0")))
        t = float(hit["t_hit"].numpy()[0])
        true_distance = float(np.linalg.norm(target - centre))
        if math.isfinite(t) and abs(t - true_distance) < _HIT_TOLERANCE_M:
            c = (float(centre[0]), float(centre[1]), float(centre[2]))
            return Capture(capture_name, "inspection", c, azimuth, pitch, 0.0, azimuth, name), true_distance
    raise DegenerateGeometryError(
        f"GCP {name} could not be seen from {_MAX_TRIES} random positions; is it buried in the scene?"
    )


# ---------------------------------------------------------------------- the protocol on a twin folder
def twin_params(twin: Path) -> SynthParams:
    """The ``synth`` parameters a twin folder was written with (``truth/synth.json``).

    Raises
    ------
    InputFileError
        If the folder is not a twin (no readable ``truth/synth.json``).
    """
    path = DamData(Path(twin)).truth.synth
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return SynthParams.model_validate(doc["params"])
    except FileNotFoundError:
        raise InputFileError(path, "not found: is this a twin folder written by `damwatch synth`?") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(path, f"cannot read the twin's parameters: {exc}") from None


def remeasure_gcps(
    world: TwinWorld,
    fitted: Transform,
    *,
    per_gcp: int,
    seed: int,
    lever_arm_m: tuple[float, float, float],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Laser remeasurement of every GCP: error tables with the fitted and the true transform."""
    shots = simulate_remeasurement(world, per_gcp=per_gcp, seed=seed)
    names = [s.gcp for s in shots]
    true = np.array([s.true_m for s in shots])
    tables = []
    for transform in (fitted, world.truth):
        points = [
            laser_point(
                capture_geometry(s.meta_name, s.meta, transform, lever_arm_m=lever_arm_m, gnss_sigma_m=_ANY)
            )
            for s in shots
        ]
        tables.append(error_table(names, np.array(points), true))
    return tables[0], tables[1]


def remeasure_pedestrians(
    twin: Path,
    fitted: Transform,
    truth: Transform,
    *,
    lever_arm_m: tuple[float, float, float],
    cell_m: float,
    fill_distance_m: float,
    max_pitch_deg: float = -10.0,
    min_pitch_deg: float = -80.0,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, int]]:
    """Footpoints of the twin's people in its oblique shots, from their boxes, on the scanned surface.

    Every labelled person box (``truth/boxes.csv``) in an image whose true pitch lies in
    ``[min_pitch_deg, max_pitch_deg]`` is located by the ray through its bottom centre on
    the epoch's laser scan (a DEM), once with the fitted and once with the true transform,
    and compared with the person's true footpoint (``truth/targets.csv``).

    Returns
    -------
    fitted, floor : DataFrame
        :func:`~damwatch.localise.remeasure.error_table` of the footpoints located.
    counts : dict
        ``boxes`` considered, ``located``, ``missed`` (rays off the surface).
    """
    dam = DamData(Path(twin))
    feet = {(r["epoch"], r["id"]): [float(r[k]) for k in "XYZ"] for r in _csv(dam.truth.targets)}
    pitch = {Path(r["image"]).as_posix(): float(r["pitch_deg"]) for r in _csv(dam.truth.cameras)}
    boxes: dict[tuple[str, str], list[tuple[str, Detection]]] = {}
    for r in _csv(dam.truth.boxes):
        image = dam.image_key(r["epoch"], r["image"])
        if not min_pitch_deg <= pitch[image] <= max_pitch_deg:
            continue
        box = (float(r["x_min"]), float(r["y_min"]), float(r["x_max"]), float(r["y_max"]))
        boxes.setdefault((r["epoch"], r["image"]), []).append((r["id"], Detection("person", box)))
    surfaces: dict[str, Surface] = {}
    names: list[str] = []
    true: list[list[float]] = []
    found: list[list[FloatArray]] = [[], []]
    missed = 0
    for (epoch, image), items in sorted(boxes.items()):
        if epoch not in surfaces:
            surfaces[epoch] = Surface.read(
                dam.epoch(epoch).scan_ply, cell_m=cell_m, fill_distance_m=fill_distance_m
            )
        path = dam.epoch(epoch).rgb_image(image)
        meta = read_dji_metadata(path)
        intrinsics = image_intrinsics(meta)
        uv = np.array([d.bottom_centre_px for _, d in items])
        hits = []
        for transform in (fitted, truth):
            g = capture_geometry(path, meta, transform, lever_arm_m=lever_arm_m, gnss_sigma_m=_ANY)
            hits.append(
                locate_by_ray(g, intrinsics, uv, surfaces[epoch], SensorSigmas(), with_covariance=False)
            )
        for k, (pid, _) in enumerate(items):
            if not (hits[0].found[k] and hits[1].found[k]):
                missed += 1
                continue
            names.append(f"{epoch}/{pid}")
            true.append(feet[(epoch, pid)])
            found[0].append(hits[0].points_m[k])
            found[1].append(hits[1].points_m[k])
    counts = {"boxes": sum(len(v) for v in boxes.values()), "located": len(names), "missed": missed}
    tables = [error_table(names, np.array(f).reshape(-1, 3), np.array(true).reshape(-1, 3)) for f in found]
    return tables[0], tables[1], counts


def _csv(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))
    except OSError as exc:
        raise InputFileError(path, f"cannot read the twin's truth table: {exc}") from None


def remeasurement_report(
    twin: Path,
    fitted: Transform,
    *,
    per_gcp: int,
    seed: int,
    lever_arm_m: tuple[float, float, float],
    localise: LocaliseParams,
    pedestrians: bool = True,
) -> dict[str, Any]:
    """The whole protocol on a twin folder, as ``R.json`` holds it.

    GCPs by laser (the top-level keys ``mean_abs_dxy_m``, ``mean_abs_dz_m``,
    ``floor_mean_abs_dxy_m``, ``floor_mean_abs_dz_m``, ``ratio_dxy``, ``ratio_dz``,
    ``n_measurements`` and the per-GCP table ``gcps``) and, with ``pedestrians``, the
    people's footpoints in the oblique shots (the same keys under ``pedestrians``).
    """
    world = build_world(twin_params(twin))
    fitted_err, floor_err = remeasure_gcps(world, fitted, per_gcp=per_gcp, seed=seed, lever_arm_m=lever_arm_m)
    gcps = remeasurement_summary(fitted_err, floor_err)
    report: dict[str, Any] = {
        "damwatch_remeasure": 1,
        "twin": str(twin),
        "protocol": {
            "per_gcp": per_gcp,
            "seed": seed,
            "heights_above_gcp_m": [15.0, 80.0],
            "horizontal_distance_m": [5.0, 60.0],
            "laser": "aimed at the GCP centre",
        },
        **{k: v for k, v in gcps.items() if k != "per_point"},
        "gcps": gcps["per_point"],
    }
    if pedestrians:
        f, fl, counts = remeasure_pedestrians(
            twin,
            fitted,
            world.truth,
            lever_arm_m=lever_arm_m,
            cell_m=localise.surface_cell_m,
            fill_distance_m=localise.surface_fill_distance_m,
        )
        people = remeasurement_summary(f, fl) if len(f) else {"n_measurements": 0}
        report["pedestrians"] = {
            "method": "ray through the box's bottom centre on the epoch's laser-scan DEM, oblique shots",
            **counts,
            **{k: v for k, v in people.items() if k != "per_point"},
        }
    return report
