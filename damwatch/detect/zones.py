"""Which tiles of a frame can show someone in a fence zone: the rest need not be searched.

Each zone's outline (local X/Y, metres) is set on the surface model and raised by
:data:`PERSON_HEIGHT_M`, both outlines are projected through the capture's pose and
camera, and a tile is searched when it meets the image-space hull of the two, grown by a
margin. The rule is conservative: where it cannot tell — a zone's outline off the
surface model or behind the camera — every tile is searched.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray

from damwatch.camera import CameraError, Intrinsics, Pose, project
from damwatch.detect.sliced import tiles
from damwatch.errors import ImageMetadataError
from damwatch.fence.zones import ZoneShape
from damwatch.ingest.dji import ImageMetadata
from damwatch.localise.capture import capture_geometry
from damwatch.localise.surface import Surface
from damwatch.sfm.priors import image_intrinsics
from damwatch.transform.models import Transform

__all__ = ["PERSON_HEIGHT_M", "frame_tiles_to_search", "tiles_to_search", "zone_outlines"]

PERSON_HEIGHT_M = 2.0
"""Height above the ground up to which a person in a zone can show, metres."""

_STEP_M = 0.5  # outline points at most this far apart


def zone_outlines(zones: Sequence[ZoneShape], surface: Surface) -> list[NDArray[np.float64]] | None:
    """Each zone's outline on the surface, ``(2 n, 3)`` local metres: ``n`` points at most
    :data:`_STEP_M` apart, at the surface and :data:`PERSON_HEIGHT_M` above it.

    Returns ``None`` where some outline point lies off the surface model (no height).
    """
    out = []
    for zone in zones:
        ring = zone.polygon.exterior
        n = max(int(np.ceil(ring.length / _STEP_M)), 4)
        xy = shapely.get_coordinates(
            shapely.line_interpolate_point(ring, np.linspace(0.0, ring.length, n, endpoint=False))
        )
        z = surface.height_at(xy[:, 0], xy[:, 1])
        if not np.isfinite(z).all():
            return None
        ground = np.column_stack([xy, z])
        out.append(np.vstack([ground, ground + np.array([0.0, 0.0, PERSON_HEIGHT_M])]))
    return out


def tiles_to_search(
    origins: Sequence[tuple[int, int]],
    tile: int,
    intrinsics: Intrinsics,
    pose: Pose,
    outlines: Sequence[NDArray[np.float64]] | None,
    margin_px: float = 16.0,
) -> list[bool]:
    """Whether each tile (``(x0, y0)`` origins, ``tile`` px square) can show a zone.

    Parameters
    ----------
    origins, tile
        The frame's tiles (:func:`damwatch.detect.sliced.tiles`).
    intrinsics, pose
        The capture's camera and its pose in the local frame.
    outlines
        :func:`zone_outlines`; ``None`` (not known): every tile.
    margin_px
        The hulls grow by this much before the test, pixels.
    """
    if outlines is None or not origins:
        return [True] * len(origins)
    hulls = []
    for outline in outlines:
        uv, _, in_front = project(intrinsics, pose, outline)
        if not in_front.all():  # the zone reaches behind the camera: its image is unbounded
            return [True] * len(origins)
        hulls.append(shapely.convex_hull(shapely.multipoints(uv)).buffer(margin_px))
    if not hulls:
        return [False] * len(origins)
    seen = shapely.union_all(hulls)
    boxes = shapely.box(*np.array([(x, y, x + tile, y + tile) for x, y in origins], dtype=float).T)
    return [bool(b) for b in shapely.intersects(seen, boxes)]


def frame_tiles_to_search(
    image: Path,
    meta: ImageMetadata,
    transform: Transform,
    outlines: Sequence[NDArray[np.float64]] | None,
    *,
    tile: int,
    overlap: float,
    lever_arm_m: Sequence[float],
    gnss_sigma_m: tuple[float, float],
) -> list[bool] | None:
    """:func:`tiles_to_search` for one DJI capture: its pose from the metadata through the
    fitted ``transform`` (:func:`damwatch.localise.capture.capture_geometry`), its camera's
    intrinsics (:func:`damwatch.sfm.priors.image_intrinsics`); ``None`` (search every tile)
    where the metadata lack the size, the pose or (a zoom image) the focal length."""
    if not meta.width or not meta.height:
        return None
    try:
        g = capture_geometry(image, meta, transform, lever_arm_m=lever_arm_m, gnss_sigma_m=gnss_sigma_m)
        camera = image_intrinsics(meta)
    except (ImageMetadataError, CameraError):
        return None
    origins = tiles(max(meta.height, tile), max(meta.width, tile), tile, overlap)
    return tiles_to_search(origins, tile, camera, g.pose, outlines)
