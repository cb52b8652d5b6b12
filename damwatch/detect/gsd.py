"""How finely a frame samples the ground: whether a person can be found in it at all.

A person seen from above is their shoulders, about half a metre across; a frame whose
ground sampling distance (GSD) at its centre is coarser than a few centimetres a pixel
shows them a few pixels wide, below what a detector can tell from a stone or a post (the
false detections such frames give sit on GCP boards and distractors). The inspection
searches only frames finer than ``detect.predict.max_gsd_m``; the others are named and
counted, not searched.

The GSD is the range to the ground along the optical axis over the focal length in
pixels: the laser's range where it fired, else the height above the take-off point over
the sine of the camera's depression (flat ground at the take-off's height) — from the
image's own metadata, with no reconstruction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from damwatch.camera import CameraError
from damwatch.errors import ImageMetadataError
from damwatch.ingest.dji import ImageMetadata, read_dji_metadata
from damwatch.sfm.priors import image_intrinsics

__all__ = ["MIN_DEPRESSION_DEG", "frame_gsd_m", "too_coarse"]

MIN_DEPRESSION_DEG = 5.0
"""Below this depression the axis meets flat ground too far out to tell a range from."""


def frame_gsd_m(meta: ImageMetadata) -> float | None:
    """Ground sampling distance at the frame's centre, metres per pixel; ``None`` where
    the metadata cannot tell (no laser range, no height above the take-off point or no
    gimbal pitch, a camera nearly level, unknown intrinsics).

    >>> from damwatch.ingest.dji import ImageMetadata
    >>> round(frame_gsd_m(ImageMetadata(rel_alt_m=70.0, gimbal_pitch_deg=-90.0, width=4056, height=3040)), 4)
    0.0244
    """
    try:
        fx = image_intrinsics(meta).fx
    except CameraError:
        return None
    if meta.lrf_distance_m is not None and meta.lrf_distance_m > 0:
        return meta.lrf_distance_m / fx
    if meta.rel_alt_m is None or meta.gimbal_pitch_deg is None or meta.rel_alt_m <= 0:
        return None
    depression = -meta.gimbal_pitch_deg
    if depression < MIN_DEPRESSION_DEG:
        return None
    return meta.rel_alt_m / math.sin(math.radians(min(depression, 90.0))) / fx


def too_coarse(images: Sequence[Path], max_gsd_m: float | None) -> dict[str, float]:
    """The images coarser than ``max_gsd_m`` at their centre (:func:`frame_gsd_m`): file
    name → GSD, metres a pixel (rounded to 0.1 mm). An image whose GSD its metadata cannot
    tell, or that is no DJI image, is not among them (it is searched); ``None``: none."""
    if max_gsd_m is None:
        return {}
    out = {}
    for path in images:
        try:
            gsd = frame_gsd_m(read_dji_metadata(path))
        except ImageMetadataError:
            continue
        if gsd is not None and gsd > max_gsd_m:
            out[path.name] = round(gsd, 4)
    return out
