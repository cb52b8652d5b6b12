"""Cold regions of a thermal image placed on the dam: footprints, outlines and status.

Every pixel's four corners are cast through the thermal camera (its intrinsics and its
pose in the dam's local frame) onto the surface model (:meth:`Surface.intersect`, as
:mod:`damwatch.localise` casts RGB pixels); a pixel's footprint is the quadrilateral
they span, its area ``½ |d₁ × d₂|`` of the quad's diagonals (m²). A region's area is the
sum of its pixels' footprints, its centroid the area-weighted mean of their centres'
hits (local X, Y, Z), its outline the cast of the region's pixel-boundary contour
(a plan polygon, local X, Y).

Status: ``outside`` when the centroid lies outside the dam's footprint (``dam.yaml``
``footprint``), ``excluded`` when it lies in an exclusion zone (the drainage channel),
else ``alarm``. Only ``alarm`` regions are potential seepage (and the anomaly they make
an alarm only when enough images found it: :mod:`damwatch.thermal.fuse`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray
from shapely import Point, Polygon
from shapely.geometry import mapping, shape

from damwatch.camera import Intrinsics, Pose, pixel_rays
from damwatch.damconfig import DamConfig
from damwatch.localise.surface import Surface
from damwatch.thermal.criterion import Detection

__all__ = ["Footprints", "PlacedRegion", "Status", "Zones", "pixel_footprints", "place_regions"]

FloatArray = NDArray[np.float64]
Status = Literal["alarm", "outside", "excluded"]


@dataclass(frozen=True, eq=False)
class Footprints:
    """Where each pixel of a thermal image lies on the surface.

    Attributes
    ----------
    centres_m
        Hit of each pixel centre, local frame, shape (H, W, 3), metres; NaN on a miss.
    area_m2
        Footprint area of each pixel, shape (H, W), m²; NaN where a corner misses.
    """

    centres_m: FloatArray
    area_m2: FloatArray

    @property
    def gsd_m(self) -> float:
        """Ground sampling distance: √ of the median finite pixel area, metres (NaN if none)."""
        a = self.area_m2[np.isfinite(self.area_m2)]
        return float(np.sqrt(np.median(a))) if a.size else float("nan")

    def coverage(self, step_px: int = 8) -> Polygon | None:
        """The image's plan outline on the surface: where the flight saw the dam in it.

        The boundary of the largest block of pixels whose centre meets the surface, every
        ``step_px``-th boundary pixel's hit (local X, Y, metres) as a polygon; ``None``
        when no block of pixels meets it.
        """
        mask = np.all(np.isfinite(self.centres_m), axis=2).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        ring = max(contours, key=cv2.contourArea).reshape(-1, 2)[:: max(1, step_px)]
        xy = self.centres_m[ring[:, 1], ring[:, 0], :2]
        return _valid_polygon(xy) if len(xy) >= 3 else None


def _cast(surface: Surface, intrinsics: Intrinsics, pose: Pose, uv: FloatArray) -> FloatArray:
    rays = pixel_rays(intrinsics, pose, uv)
    hits = surface.intersect(np.broadcast_to(pose.center_m, rays.shape), rays)
    return np.asarray(hits.points_m, dtype=np.float64)


def pixel_footprints(surface: Surface, intrinsics: Intrinsics, pose: Pose) -> Footprints:
    """Cast every pixel's centre and corners onto the surface (see the module)."""
    h, w = intrinsics.height, intrinsics.width
    vv, uu = np.mgrid[0 : h + 1, 0 : w + 1]
    corners = _cast(surface, intrinsics, pose, np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64))
    c = corners.reshape(h + 1, w + 1, 3)
    d1 = c[1:, 1:] - c[:-1, :-1]
    d2 = c[1:, :-1] - c[:-1, 1:]
    area = 0.5 * np.linalg.norm(np.cross(d1, d2), axis=2)
    vc, uc = np.mgrid[0:h, 0:w]
    centres = _cast(
        surface, intrinsics, pose, np.column_stack([uc.ravel() + 0.5, vc.ravel() + 0.5]).astype(np.float64)
    ).reshape(h, w, 3)
    return Footprints(centres, np.asarray(area, dtype=np.float64))


@dataclass(frozen=True)
class Zones:
    """The dam's footprint and exclusion zones as shapely polygons (local X, Y)."""

    footprint: Polygon | None
    exclusions: tuple[tuple[str, Polygon], ...]

    @classmethod
    def from_config(cls, cfg: DamConfig) -> Zones:
        """From ``dam.yaml``."""
        fp = Polygon(cfg.footprint) if cfg.footprint is not None else None
        return cls(fp, tuple((z.name, Polygon(z.polygon)) for z in cfg.exclusion_zones))

    def status(self, x_m: float, y_m: float) -> tuple[Status, str]:
        """Status of a point and the zone that decided it (``""`` for none)."""
        p = Point(x_m, y_m)
        for name, poly in self.exclusions:
            if poly.covers(p):
                return "excluded", name
        if self.footprint is not None and not self.footprint.covers(p):
            return "outside", ""
        return "alarm", ""


@dataclass(frozen=True, eq=False)
class PlacedRegion:
    """A cold region of one image, on the dam.

    Attributes
    ----------
    image
        The thermal image's name.
    centroid_px
        The region's mean pixel ``(u, v)`` in the image, in pixel indices (the first
        pixel's centre at 0), as :attr:`~damwatch.thermal.criterion.ColdRegion.centroid_px`.
    centroid_m
        Area-weighted centroid, local X, Y, Z, shape (3,), metres.
    outline
        Plan outline, local X, Y (a shapely polygon, metres).
    area_m2, dt_mean_k, dt_min_k, score
        As :class:`~damwatch.thermal.criterion.ColdRegion`'s.
    status, zone
        ``alarm``, ``outside`` or ``excluded``, and the exclusion zone's name.
    """

    image: str
    centroid_px: tuple[float, float]
    centroid_m: FloatArray
    outline: Polygon
    area_m2: float
    dt_mean_k: float
    dt_min_k: float
    score: float
    status: Status
    zone: str

    def record(self) -> dict[str, Any]:
        """The region as plain JSON values (the outline as GeoJSON coordinates); every float
        comes back bit for bit through :meth:`from_record`."""
        return {
            "image": self.image,
            "centroid_px": [float(c) for c in self.centroid_px],
            "centroid_m": [float(c) for c in self.centroid_m],
            "outline": mapping(self.outline),
            "area_m2": float(self.area_m2),
            "dt_mean_k": float(self.dt_mean_k),
            "dt_min_k": float(self.dt_min_k),
            "score": float(self.score),
            "status": self.status,
            "zone": self.zone,
        }

    @classmethod
    def from_record(cls, doc: dict[str, Any]) -> PlacedRegion:
        """The region :meth:`record` wrote."""
        outline = shape(doc["outline"])
        if not isinstance(outline, Polygon):
            raise ValueError(f"region of {doc['image']}: the outline is a {outline.geom_type}, not a polygon")
        u, v = doc["centroid_px"]
        return cls(
            image=str(doc["image"]),
            centroid_px=(float(u), float(v)),
            centroid_m=np.asarray(doc["centroid_m"], dtype=np.float64),
            outline=outline,
            area_m2=float(doc["area_m2"]),
            dt_mean_k=float(doc["dt_mean_k"]),
            dt_min_k=float(doc["dt_min_k"]),
            score=float(doc["score"]),
            status=doc["status"],
            zone=str(doc["zone"]),
        )


def _outline(mask: NDArray[np.bool_], surface: Surface, intrinsics: Intrinsics, pose: Pose) -> Polygon | None:
    """The region's outer pixel-boundary contour cast onto the surface (plan polygon)."""
    # contours of a mask upscaled ×2 run along pixel edges: vertex (x, y) → corner (x/2, y/2)
    big = cv2.resize(mask.astype(np.uint8), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(big, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    ring = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    uv = (ring + 0.5) / 2.0
    pts = _cast(surface, intrinsics, pose, uv)
    ok = np.all(np.isfinite(pts), axis=1)
    return _valid_polygon(pts[ok, :2]) if ok.sum() >= 3 else None


def _valid_polygon(xy: FloatArray) -> Polygon | None:
    """The ring ``xy`` (shape (n, 2), n ≥ 3) as a valid polygon: repaired where it crosses
    itself (the largest part kept); ``None`` when nothing of area is left."""
    poly = Polygon(xy)
    if not poly.is_valid:
        fixed = shapely.make_valid(poly)
        parts = (
            [fixed]
            if isinstance(fixed, Polygon)
            else [g for g in getattr(fixed, "geoms", []) if isinstance(g, Polygon)]
        )
        if not parts:
            return None
        poly = max(parts, key=lambda g: g.area)
    return poly if poly.area > 0 else None


def place_regions(
    image: str,
    detection: Detection,
    footprints: Footprints,
    surface: Surface,
    intrinsics: Intrinsics,
    pose: Pose,
    zones: Zones,
) -> list[PlacedRegion]:
    """Place each region of ``detection`` on the dam; regions that do not meet the surface are left out.

    Parameters
    ----------
    image
        The image's name (kept in the result).
    detection
        What :func:`damwatch.thermal.criterion.detect_cold` found in it.
    footprints
        :func:`pixel_footprints` of the same camera.
    surface, intrinsics, pose
        The surface and the thermal camera.
    zones
        Footprint and exclusion zones.
    """
    out: list[PlacedRegion] = []
    for r in detection.regions:
        rr, cc = r.pixels[:, 0], r.pixels[:, 1]
        a = footprints.area_m2[rr, cc]
        p = footprints.centres_m[rr, cc]
        ok = np.isfinite(a) & np.all(np.isfinite(p), axis=1)
        if not ok.any():
            continue
        centroid = np.average(p[ok], axis=0, weights=a[ok])
        mask = detection.labels == r.label
        outline = _outline(mask, surface, intrinsics, pose)
        if outline is None:
            continue
        status, zone = zones.status(float(centroid[0]), float(centroid[1]))
        out.append(
            PlacedRegion(
                image,
                r.centroid_px,
                centroid,
                outline,
                r.area_m2,
                r.dt_mean_k,
                r.dt_min_k,
                r.score,
                status,
                zone,
            )
        )
    return out
