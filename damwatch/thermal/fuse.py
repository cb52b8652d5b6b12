"""One flight's cold regions fused into anomalies in the dam frame, and the flight's detection.

The same patch seen in several images of a flight becomes one **anomaly**: two placed
regions (of different images) are the same when their plan outlines overlap by at
least ``fuse_overlap`` of the smaller one's area; anomalies are the connected groups.
An anomaly's centroid is the median of its views' centroids (local X, Y, Z), its area,
ΔT and score the medians of its views', and its outline that of the view whose area is
the median; the spread of the estimates (standard deviation over the views of the
plan centroid, of the area and of the mean ΔT) says how well the views agree.

Its status is that of its centroid (:meth:`damwatch.thermal.place.Zones.status`), with
one more rule for the dam itself: an ``alarm`` rests on at least ``alarm_min_views``
images that found it (2 by default); one seen in fewer is ``unconfirmed``, whatever its
contrast (a single frame's glint, the edge of a broad wet area or a misplaced frame can
fake one view, not two). ``covering`` counts the images whose plan coverage
(:meth:`damwatch.thermal.place.Footprints.coverage`) holds the centroid: an unconfirmed
anomaly that several images covered was missed by the others (likely not seepage); one
that a single image covered needs another flight over the spot.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from shapely import Point, Polygon, STRtree
from shapely.geometry import mapping, shape

from damwatch.camera import Intrinsics, Pose
from damwatch.localise.surface import Surface
from damwatch.params import ThermalParams
from damwatch.progress import advance
from damwatch.thermal.criterion import detect_cold
from damwatch.thermal.place import PlacedRegion, Zones, pixel_footprints, place_regions

__all__ = [
    "ANOMALY_COLUMNS",
    "Anomaly",
    "AnomalyStatus",
    "FlightSeepage",
    "ImageSeepage",
    "ThermalView",
    "anomalies_frame",
    "anomalies_geojson",
    "detect_flight",
    "detect_image",
    "fuse_flight",
    "fuse_regions",
    "regions_frame",
]

FloatArray = NDArray[np.float64]

AnomalyStatus = Literal["alarm", "unconfirmed", "excluded", "outside"]
"""An anomaly's status: a region's (:data:`damwatch.thermal.place.Status`) or ``unconfirmed``."""

_RANK: dict[str, int] = {"alarm": 0, "unconfirmed": 1, "excluded": 2, "outside": 3}

ANOMALY_COLUMNS = (
    "id",
    "X",
    "Y",
    "Z",
    "area_m2",
    "dt_mean_k",
    "dt_min_k",
    "views",
    "covering",
    "status",
    "zone",
    "score",
    "spread_xy_m",
    "spread_area_m2",
    "spread_dt_k",
    "images",
    "outline_wkt",
)
"""Columns of :func:`anomalies_frame` and of the ``seepage`` table (``outline_wkt``: the plan
outline as WKT, local X, Y metres)."""


@dataclass(frozen=True, eq=False)
class Anomaly:
    """One cold area of a flight, fused over the images that see it.

    Attributes
    ----------
    id
        ``A01``, ``A02``, … (alarms first, then unconfirmed, excluded, outside; by area).
    centroid_m
        Median of the views' centroids, local X, Y, Z, shape (3,), metres.
    outline
        Plan outline (the median-area view's), local X, Y.
    area_m2, dt_mean_k, dt_min_k, score
        Medians over the views (``dt_min_k``: the minimum).
    views
        Number of images it was found in.
    covering
        Number of images whose coverage holds the centroid (at least ``views``; ``views``
        when the images' coverage is not known).
    images
        Their names.
    status, zone
        As :meth:`Zones.status` of the centroid; ``unconfirmed`` for an alarm of fewer
        than ``min_views`` views (see the module).
    spread_xy_m, spread_area_m2, spread_dt_k
        Standard deviation over the views of the plan centroid (radial, metres), the area
        and the mean ΔT; 0 for one view.
    """

    id: str
    centroid_m: FloatArray
    outline: Polygon
    area_m2: float
    dt_mean_k: float
    dt_min_k: float
    score: float
    views: int
    covering: int
    images: tuple[str, ...]
    status: AnomalyStatus
    zone: str
    spread_xy_m: float
    spread_area_m2: float
    spread_dt_k: float


def _groups(placed: list[PlacedRegion], overlap: float) -> list[list[int]]:
    n = len(placed)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree = STRtree([p.outline for p in placed])
    for i, p in enumerate(placed):
        for jj in tree.query(p.outline, predicate="intersects"):
            j = int(jj)
            if j <= i or placed[j].image == p.image:
                continue
            q = placed[j]
            smaller = min(p.outline.area, q.outline.area)
            if smaller > 0 and p.outline.intersection(q.outline).area >= overlap * smaller:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def fuse_regions(
    placed: Iterable[PlacedRegion],
    zones: Zones,
    overlap: float,
    *,
    min_views: int = 1,
    coverage: Mapping[str, Polygon | None] | None = None,
) -> list[Anomaly]:
    """Fuse one flight's placed regions into anomalies (see the module).

    Parameters
    ----------
    placed
        Every image's placed regions.
    zones
        Footprint and exclusion zones.
    overlap
        Share of the smaller outline two regions must overlap by to be one anomaly.
    min_views
        Images an alarm must be found in; fewer make it ``unconfirmed``.
    coverage
        Image name → its plan coverage (local X, Y), for ``covering``; ``None``: not known.
    """
    regions = list(placed)
    if not regions:
        return []
    covers = [c for c in (coverage or {}).values() if c is not None]
    tree = STRtree(covers) if covers else None
    made: list[dict[str, Any]] = []
    for members in _groups(regions, overlap):
        views = [regions[i] for i in members]
        c = np.array([v.centroid_m for v in views])
        centre = np.median(c, axis=0)
        areas = np.array([v.area_m2 for v in views])
        dts = np.array([v.dt_mean_k for v in views])
        mid = views[int(np.argsort(areas)[len(areas) // 2])]
        spread = (
            float(np.sqrt(np.mean(np.sum((c[:, :2] - c[:, :2].mean(axis=0)) ** 2, axis=1))))
            if len(views) > 1
            else 0.0
        )
        images = tuple(sorted({v.image for v in views}))
        covering = len(images)
        if tree is not None:
            covering = max(covering, len(tree.query(Point(centre[0], centre[1]), predicate="intersects")))
        status: AnomalyStatus
        status, zone = zones.status(float(centre[0]), float(centre[1]))
        if status == "alarm" and len(images) < min_views:
            status = "unconfirmed"
        made.append(
            {
                "centroid_m": centre,
                "outline": mid.outline,
                "area_m2": float(np.median(areas)),
                "dt_mean_k": float(np.median(dts)),
                "dt_min_k": float(min(v.dt_min_k for v in views)),
                "score": float(np.median([v.score for v in views])),
                "views": len(images),
                "covering": covering,
                "images": images,
                "status": status,
                "zone": zone,
                "spread_xy_m": spread,
                "spread_area_m2": float(np.std(areas, ddof=1)) if len(views) > 1 else 0.0,
                "spread_dt_k": float(np.std(dts, ddof=1)) if len(views) > 1 else 0.0,
            }
        )
    made.sort(key=lambda a: (_RANK[a["status"]], -a["area_m2"]))
    width = max(2, len(str(len(made))))
    return [Anomaly(id=f"A{k:0{width}d}", **a) for k, a in enumerate(made, start=1)]


def anomalies_frame(anomalies: Iterable[Anomaly]) -> pd.DataFrame:
    """One row per anomaly, :data:`ANOMALY_COLUMNS` (``images`` joined by ``;``)."""
    rows = [
        {
            "id": a.id,
            "X": float(a.centroid_m[0]),
            "Y": float(a.centroid_m[1]),
            "Z": float(a.centroid_m[2]),
            "area_m2": a.area_m2,
            "dt_mean_k": a.dt_mean_k,
            "dt_min_k": a.dt_min_k,
            "views": a.views,
            "covering": a.covering,
            "status": a.status,
            "zone": a.zone,
            "score": a.score,
            "spread_xy_m": a.spread_xy_m,
            "spread_area_m2": a.spread_area_m2,
            "spread_dt_k": a.spread_dt_k,
            "images": ";".join(a.images),
            "outline_wkt": a.outline.wkt,
        }
        for a in anomalies
    ]
    df = pd.DataFrame(rows, columns=list(ANOMALY_COLUMNS))
    df["views"] = df["views"].astype("int64")
    df["covering"] = df["covering"].astype("int64")
    for col in (
        "X",
        "Y",
        "Z",
        "area_m2",
        "dt_mean_k",
        "dt_min_k",
        "score",
        "spread_xy_m",
        "spread_area_m2",
        "spread_dt_k",
    ):
        df[col] = df[col].astype("float64")
    return df


def regions_frame(placed: Iterable[PlacedRegion]) -> pd.DataFrame:
    """One row per placed region of every image.

    Columns ``image,X,Y,Z,area_m2,dt_mean_k,dt_min_k,score,status,zone,u_px,v_px`` (the
    pixel centroid in the corner convention).
    """
    rows = [
        {
            "image": p.image,
            "X": float(p.centroid_m[0]),
            "Y": float(p.centroid_m[1]),
            "Z": float(p.centroid_m[2]),
            "area_m2": p.area_m2,
            "dt_mean_k": p.dt_mean_k,
            "dt_min_k": p.dt_min_k,
            "score": p.score,
            "status": p.status,
            "zone": p.zone,
            "u_px": p.centroid_px[0] + 0.5,
            "v_px": p.centroid_px[1] + 0.5,
        }
        for p in placed
    ]
    cols = [
        "image",
        "X",
        "Y",
        "Z",
        "area_m2",
        "dt_mean_k",
        "dt_min_k",
        "score",
        "status",
        "zone",
        "u_px",
        "v_px",
    ]
    return pd.DataFrame(rows, columns=cols)


def anomalies_geojson(anomalies: Iterable[Anomaly], *, epoch: str = "") -> dict[str, Any]:
    """A FeatureCollection of the anomalies' outlines in the dam frame (local X, Y metres)."""
    from damwatch.fence.geojson import CRS_NOTE, json_safe

    features = []
    for a in anomalies:
        props = {
            "id": a.id,
            "epoch": epoch,
            "X": float(a.centroid_m[0]),
            "Y": float(a.centroid_m[1]),
            "Z": float(a.centroid_m[2]),
            "area_m2": a.area_m2,
            "dt_mean_k": a.dt_mean_k,
            "dt_min_k": a.dt_min_k,
            "views": a.views,
            "covering": a.covering,
            "status": a.status,
            "zone": a.zone,
            "spread_xy_m": a.spread_xy_m,
        }
        features.append(
            {
                "type": "Feature",
                "properties": {k: json_safe(v) for k, v in props.items()},
                "geometry": mapping(a.outline),
            }
        )
    return {"type": "FeatureCollection", "crs_note": CRS_NOTE, "features": features}


@dataclass(frozen=True, eq=False)
class ThermalView:
    """One thermal image with its camera: what :func:`detect_flight` needs of it.

    Attributes
    ----------
    name
        The image's file name.
    celsius
        Temperatures, °C, shape (H, W).
    intrinsics, pose
        The thermal camera and its pose in the dam's local frame.
    """

    name: str
    celsius: NDArray[np.float32] | FloatArray
    intrinsics: Intrinsics
    pose: Pose


@dataclass(frozen=True, eq=False)
class FlightSeepage:
    """What one flight's thermal images show.

    Attributes
    ----------
    anomalies
        Fused anomalies.
    regions
        Every placed region of every image.
    per_image
        Per image: ``image``, ``regions``, ``rejected`` counts, ``gsd_m``, ``seconds``.
    """

    anomalies: list[Anomaly]
    regions: list[PlacedRegion]
    per_image: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class ImageSeepage:
    """What one thermal image shows: its regions placed on the dam, and its figures.

    Attributes
    ----------
    regions
        The image's placed regions.
    figures
        ``image``, ``regions`` and ``rejected`` counts, ``gsd_m`` (``None`` when no pixel
        meets the surface), ``seconds``.
    coverage
        The image's plan coverage on the dam (:meth:`Footprints.coverage`), local X, Y;
        ``None`` when no pixel meets the surface.
    """

    regions: list[PlacedRegion]
    figures: dict[str, Any]
    coverage: Polygon | None = None

    @classmethod
    def from_record(cls, doc: Mapping[str, Any]) -> ImageSeepage:
        """From a searched image's task document (``regions`` as records, ``figures``,
        ``coverage`` as GeoJSON or ``None``: :func:`tasks.thermal.thermal_image_task`'s)."""
        cover = doc.get("coverage")
        return cls(
            [PlacedRegion.from_record(r) for r in doc["regions"]],
            dict(doc["figures"]),
            None if cover is None else shape(cover),
        )


def detect_image(view: ThermalView, surface: Surface, params: ThermalParams, zones: Zones) -> ImageSeepage:
    """The criterion in one image and its regions placed on the dam (the fan-out unit).

    Parameters
    ----------
    view
        The thermal image with its camera.
    surface
        The dam's surface model, local frame.
    params
        The ``thermal:`` section.
    zones
        Footprint and exclusion zones.
    """
    t0 = time.perf_counter()
    fp = pixel_footprints(surface, view.intrinsics, view.pose)
    gsd = fp.gsd_m
    if not math.isfinite(gsd):
        figures = {"image": view.name, "regions": 0, "rejected": {}, "gsd_m": None}
        return ImageSeepage([], figures | {"seconds": time.perf_counter() - t0})
    t = np.asarray(view.celsius, dtype=np.float64)
    valid = np.isfinite(t) & np.isfinite(fp.area_m2)
    det = detect_cold(t, params, pixel_area_m2=fp.area_m2, gsd_m=gsd, valid=valid)
    here = place_regions(view.name, det, fp, surface, view.intrinsics, view.pose, zones)
    figures = {"image": view.name, "regions": len(here), "rejected": det.rejected, "gsd_m": gsd}
    return ImageSeepage(here, figures | {"seconds": time.perf_counter() - t0}, fp.coverage())


def fuse_flight(images: Iterable[ImageSeepage], params: ThermalParams, zones: Zones) -> FlightSeepage:
    """A flight's images fused: every image's regions into anomalies (see the module)."""
    seen = list(images)
    placed = [r for img in seen for r in img.regions]
    coverage = {str(i.figures["image"]): i.coverage for i in seen}
    anomalies = fuse_regions(
        placed, zones, params.fuse_overlap, min_views=params.alarm_min_views, coverage=coverage
    )
    return FlightSeepage(anomalies, placed, [i.figures for i in seen])


def detect_flight(
    views: Iterable[ThermalView],
    surface: Surface,
    params: ThermalParams,
    zones: Zones,
    *,
    total: int | None = None,
) -> FlightSeepage:
    """:func:`detect_image` in each image of a flight, then :func:`fuse_flight`.

    Parameters
    ----------
    views
        The flight's thermal images with their cameras.
    surface
        The dam's surface model, local frame.
    params
        The ``thermal:`` section.
    zones
        Footprint and exclusion zones.
    total
        Number of views, for the progress display.
    """
    seen = []
    for k, v in enumerate(views):
        seen.append(detect_image(v, surface, params, zones))
        advance("thermal", k + 1, total)
    return fuse_flight(seen, params, zones)
