"""Locating a flight's targets: every laser shot and every detection, as the targets table.

For each image whose pose can be known (position and gimbal tags):

- a laser shot (``LRFTargetDistance``) gives a ``laser`` target by Eq. 12;
- each detection gives a footpoint — the ray through the box's lower end (its bottom
  centre in an oblique shot; see :func:`foot_pixel`) on the surface model
  (``method = "footpoint"``) or, without a surface, by the pixel offsets of Eq. 13 in a
  near-nadir laser shot (``method = "offsets"``) — and the paper's centre point
  (``X_center, Y_center, Z_center``): the laser point where the laser fired into the box,
  else the point of the box-centre ray nearest the vertical through the footpoint (in a
  near-nadir view, the footpoint raised by ``localise.person_centre_height_m``).

What cannot be located is listed with the reason (an image without gimbal tags, a
detection whose ray misses the surface, a detection in an oblique shot with no surface),
and the rest goes on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from damwatch.camera import Intrinsics, Pose, pixel_rays, project
from damwatch.errors import ImageMetadataError
from damwatch.fence.zones import error_ellipses
from damwatch.ingest.dji import ImageMetadata, ImageRecord
from damwatch.localise.capture import CaptureGeometry, capture_geometry
from damwatch.localise.detections import Detection
from damwatch.localise.locate import (
    Located,
    SensorSigmas,
    locate_by_laser,
    locate_by_offsets,
    locate_by_ray,
)
from damwatch.localise.surface import Surface
from damwatch.params import LocaliseParams
from damwatch.progress import advance
from damwatch.store import TABLES
from damwatch.transform.models import Transform

__all__ = [
    "TARGET_COLUMNS",
    "ImageTargets",
    "LocaliseResult",
    "Unlocated",
    "foot_pixel",
    "localise_flight",
    "localise_image",
    "targets_table",
]

FloatArray = NDArray[np.float64]

TARGET_COLUMNS: tuple[str, ...] = ("dam", "epoch", *TABLES["targets"].columns)
"""Columns of the targets table (local metres; covariances m²; the planar error ellipse's
semi-axes, metres, and major-axis azimuth from local +Y, degrees, at ``localise.confidence``;
pixels in the corner convention)."""


@dataclass(frozen=True)
class Unlocated:
    """Something that could not be located, and why."""

    image: str
    item: str
    reason: str


@dataclass(frozen=True)
class LocaliseResult:
    """The targets table of a flight and what was left out.

    Attributes
    ----------
    targets : DataFrame
        :data:`TARGET_COLUMNS`, one row per laser shot and per located detection.
    unlocated : list of Unlocated
        Images and detections left out, with their reasons.
    images_used : int
        Images whose pose was known.
    no_range : list of str
        Images whose laser did not fire (no ``LRFTargetDistance``): no laser target, only
        their detections.
    """

    targets: pd.DataFrame
    unlocated: list[Unlocated] = field(default_factory=list)
    images_used: int = 0
    no_range: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class ImageTargets:
    """What one image gives the targets table (the fan-out unit of :func:`localise_flight`).

    Attributes
    ----------
    image : str
        The image's file name.
    rows : list of dict
        Its rows of the targets table, :data:`TARGET_COLUMNS` (before the error ellipses,
        which :func:`targets_table` adds).
    unlocated : list of Unlocated
        The image, or its detections, left out with the reasons.
    used : bool
        Whether its pose was known.
    no_range : bool
        Whether its laser did not fire.
    """

    image: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    unlocated: list[Unlocated] = field(default_factory=list)
    used: bool = False
    no_range: bool = False

    def record(self) -> dict[str, Any]:
        """The image's targets as plain JSON values: times as ISO strings, numbers as
        Python floats (``"nan"``, ``"inf"``, ``"-inf"`` for the non-finite ones), so that
        :meth:`from_record` gives back every value bit for bit."""
        return {
            "image": self.image,
            "rows": [{k: _to_json(v) for k, v in row.items()} for row in self.rows],
            "unlocated": [vars(u) for u in self.unlocated],
            "used": self.used,
            "no_range": self.no_range,
        }

    @classmethod
    def from_record(cls, doc: Mapping[str, Any]) -> ImageTargets:
        """The image's targets :meth:`record` wrote."""
        rows = [{k: _from_json(k, v) for k, v in row.items()} for row in doc["rows"]]
        unlocated = [Unlocated(**u) for u in doc["unlocated"]]
        return cls(str(doc["image"]), rows, unlocated, bool(doc["used"]), bool(doc["no_range"]))


_NON_FINITE = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf")}


def _to_json(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def _from_json(column: str, value: Any) -> Any:
    if column == "time":
        return None if value is None else datetime.fromisoformat(value)
    if column in TARGET_COLUMNS[7:] and isinstance(value, str):
        return _NON_FINITE[value]
    return value


def localise_image(
    record: ImageRecord,
    transform: Transform,
    *,
    detections: Sequence[Detection],
    intrinsics: Intrinsics,
    surface: Surface | None,
    params: LocaliseParams,
    lever_arm_m: ArrayLike,
    surface_sigma_m: float = 0.0,
    transform_cov_m2: ArrayLike | None = None,
    dam: str = "",
    epoch: str = "",
) -> ImageTargets:
    """Locate one image's laser shot and detections (the parameters as :func:`localise_flight`'s;
    ``detections`` and ``intrinsics`` are this image's)."""
    name = record.path.name
    try:
        g = capture_geometry(
            record.path,
            record.meta,
            transform,
            lever_arm_m=lever_arm_m,
            gnss_sigma_m=(params.gnss_horizontal_m, params.gnss_vertical_m),
        )
    except ImageMetadataError as exc:
        return ImageTargets(name, unlocated=[Unlocated(name, "image", str(exc))])
    sigmas = SensorSigmas.from_params(params, surface_m=surface_sigma_m)
    base = {"dam": dam, "epoch": epoch, "time": g.time, "image": name, "range_m": g.range_m}
    base |= dict(zip(("camera_X", "camera_Y", "camera_Z"), g.camera_m.tolist(), strict=True))
    rows: list[dict[str, Any]] = []
    unlocated: list[Unlocated] = []
    laser = None
    if g.range_m is not None:
        laser = locate_by_laser(g, sigmas, transform_cov_m2=transform_cov_m2)
        c = intrinsics
        rows.append(
            _row(base, f"{name}#laser", "laser", "laser", laser, 0, laser.points_m[0], c.cx, c.cy, None)
        )
    boxes = list(detections)
    if boxes:
        rows += _locate_boxes(
            g, intrinsics, boxes, laser, surface, sigmas, params, transform_cov_m2, base, unlocated
        )
    return ImageTargets(name, rows, unlocated, used=True, no_range=g.range_m is None)


def targets_table(images: Sequence[ImageTargets], confidence: float) -> LocaliseResult:
    """The flight's targets table from its images' (in the order given), with the planar
    error ellipses at ``confidence``."""
    table = pd.DataFrame([r for img in images for r in img.rows], columns=list(TARGET_COLUMNS))
    table["time"] = pd.to_datetime(table["time"])
    for col in TARGET_COLUMNS[7:]:
        table[col] = table[col].astype("float64")
    major, minor, azimuth = error_ellipses(
        table["cov_xx"].to_numpy(), table["cov_xy"].to_numpy(), table["cov_yy"].to_numpy(), confidence
    )
    table["ellipse_major_m"], table["ellipse_minor_m"], table["ellipse_azimuth_deg"] = major, minor, azimuth
    return LocaliseResult(
        table,
        [u for img in images for u in img.unlocated],
        sum(img.used for img in images),
        [img.image for img in images if img.no_range],
    )


def localise_flight(
    records: Sequence[ImageRecord],
    transform: Transform,
    *,
    detections: Mapping[str, Sequence[Detection]],
    intrinsics_for: Callable[[ImageMetadata], Intrinsics],
    surface: Surface | None,
    params: LocaliseParams,
    lever_arm_m: ArrayLike,
    surface_sigma_m: float = 0.0,
    transform_cov_m2: ArrayLike | None = None,
    dam: str = "",
    epoch: str = "",
) -> LocaliseResult:
    """Locate the laser shots and detections of one flight: :func:`localise_image` in each
    image, then :func:`targets_table`.

    Parameters
    ----------
    records
        The flight's images and their metadata (from :func:`damwatch.ingest.read_cameras`).
    transform
        Fitted geodetic → local transform.
    detections
        Image file name → its detections (images not named have none).
    intrinsics_for
        The camera of an image, from its metadata.
    surface
        Surface model for the camera rays, or ``None`` (then only near-nadir laser shots'
        detections are located, by Eq. 13).
    params
        The ``localise:`` section (σ, near-nadir limit).
    lever_arm_m
        Camera from antenna, body frame, metres.
    surface_sigma_m
        Height σ of the surface model, metres.
    transform_cov_m2
        Covariance (3, 3) of the transform near the flight, m².
    dam, epoch
        Written into every row.
    """
    images = []
    for k, record in enumerate(records):
        advance("localise", k + 1, len(records))
        images.append(
            localise_image(
                record,
                transform,
                detections=detections.get(record.path.name, ()),
                intrinsics=intrinsics_for(record.meta),
                surface=surface,
                params=params,
                lever_arm_m=lever_arm_m,
                surface_sigma_m=surface_sigma_m,
                transform_cov_m2=transform_cov_m2,
                dam=dam,
                epoch=epoch,
            )
        )
    return targets_table(images, params.confidence)


def _locate_boxes(
    g: CaptureGeometry,
    intr: Intrinsics,
    boxes: list[Detection],
    laser: Located | None,
    surface: Surface | None,
    sigmas: SensorSigmas,
    params: LocaliseParams,
    transform_cov_m2: ArrayLike | None,
    base: dict[str, Any],
    unlocated: list[Unlocated],
) -> list[dict[str, Any]]:
    feet = np.array([foot_pixel(b, g.pose, intr) for b in boxes])
    near_nadir = g.pitch_deg <= -90.0 + params.near_nadir_deg
    if surface is not None:
        found = locate_by_ray(g, intr, feet, surface, sigmas, transform_cov_m2=transform_cov_m2)
        method = "footpoint"
    elif near_nadir and laser is not None:
        found = locate_by_offsets(g, intr, feet, sigmas, transform_cov_m2=transform_cov_m2)
        method = "offsets"
    else:
        why = "no surface model, and not a near-nadir laser shot (Eq. 13 needs one)"
        unlocated += [Unlocated(g.image, f"detection {k + 1}", why) for k in range(len(boxes))]
        return []
    rows = []
    for k, (box, point) in enumerate(zip(boxes, found.points_m, strict=True)):
        if not np.isfinite(point).all():
            unlocated.append(Unlocated(g.image, f"detection {k + 1}", "its ray misses the surface model"))
            continue
        centre = _centre_point(g, intr, box, point, laser, params.person_centre_height_m)
        u, v = feet[k]
        rows.append(_row(base, f"{g.image}#{k + 1}", box.kind, method, found, k, centre, u, v, box.score))
    return rows


def foot_pixel(box: Detection, pose: Pose, intrinsics: Intrinsics) -> tuple[float, float]:
    """Where a standing person's feet are in the box: its lower end along the image of the vertical.

    The vertical through the person images as a line from the box centre toward the
    vanishing point of the downward vertical. The feet are where that line leaves the
    box: the bottom centre of an oblique shot's box (the vertical points down the image),
    the edge toward the nadir point in a near-nadir shot (where relief displacement
    throws the head outward). A person right below the camera is seen from above: the
    box centre.
    """
    c = np.array(box.centre_px)
    ray = pixel_rays(intrinsics, pose, c[None, :])[0]
    point = pose.center_m + 10.0 * ray
    uv, _, front = project(intrinsics, pose, np.stack([point, point - np.array([0.0, 0.0, 1.0])]))
    d = uv[1] - uv[0]
    length = float(np.linalg.norm(d))
    if not front.all() or not np.isfinite(d).all() or length < 1e-3:
        return float(c[0]), float(c[1])
    d /= length
    x0, y0, x1, y1 = box.box_px
    steps = [
        (hi - c[i]) / d[i] if d[i] > 0 else (lo - c[i]) / d[i]
        for i, (lo, hi) in enumerate(((x0, x1), (y0, y1)))
        if abs(d[i]) > 1e-12
    ]
    foot = c + min(steps) * d
    return float(foot[0]), float(foot[1])


def _centre_point(
    g: CaptureGeometry,
    intr: Intrinsics,
    box: Detection,
    foot: FloatArray,
    laser: Located | None,
    centre_height_m: float,
) -> FloatArray:
    """The paper's target point: the laser's, if it fired into the box; else on the body's vertical.

    Without the laser, the point of the box-centre ray nearest the vertical through the
    footpoint; where that ray is within 45° of the vertical (a near-nadir view, where it
    runs along the body) the footpoint raised by ``centre_height_m``.
    """
    if laser is not None and box.contains(intr.cx, intr.cy):
        return np.asarray(laser.points_m[0], dtype=np.float64)
    ray = pixel_rays(intr, g.pose, np.array([box.centre_px]))[0]
    horizontal = ray[:2]
    if float(np.hypot(*horizontal)) < abs(float(ray[2])):
        return np.asarray(foot + np.array([0.0, 0.0, centre_height_m]), dtype=np.float64)
    c = g.camera_m
    t = float(horizontal @ (foot[:2] - c[:2])) / float(horizontal @ horizontal)
    return np.asarray(c + t * ray, dtype=np.float64)


def _row(
    base: dict[str, Any],
    target_id: str,
    kind: str,
    method: str,
    found: Located,
    k: int,
    centre: FloatArray,
    u: float,
    v: float,
    score: float | None,
) -> dict[str, Any]:
    p, c = found.points_m[k], found.cov_m2[k]
    return base | {
        "target_id": target_id,
        "kind": kind,
        "method": method,
        "X": p[0],
        "Y": p[1],
        "Z": p[2],
        "cov_xx": c[0, 0],
        "cov_xy": c[0, 1],
        "cov_yy": c[1, 1],
        "cov_zz": c[2, 2],
        "cov_xz": c[0, 2],
        "cov_yz": c[1, 2],
        "X_center": centre[0],
        "Y_center": centre[1],
        "Z_center": centre[2],
        "u_px": u,
        "v_px": v,
        "score": score,
    }
