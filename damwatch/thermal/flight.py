"""A flight's thermal images with their cameras: each paired to its wide capture and posed.

A thermal image has no pose of its own: it pairs by name with the wide image of the
same capture (:meth:`damwatch.dataset.EpochData.thermal_capture`: ``DJI_0001_T`` ↔
``DJI_0001_W``), whose DJI metadata give, through the fitted transform, the wide
camera's pose in the dam's local frame (:func:`damwatch.localise.capture.capture_geometry`,
as ``damwatch localise`` does); the thermal camera's pose follows from the lens offset
and rotation (:meth:`damwatch.thermal.camera.ThermalCamera.pose`), its intrinsics from
the image size (:meth:`~damwatch.thermal.camera.ThermalCamera.at_size`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from numpy.typing import ArrayLike

from damwatch.camera import CameraError
from damwatch.dataset import EpochData
from damwatch.errors import ImageMetadataError
from damwatch.ingest.dji import ImageRecord
from damwatch.localise.capture import capture_geometry
from damwatch.thermal.camera import ThermalCamera
from damwatch.thermal.fuse import ThermalView
from damwatch.thermal.read import ThermalImage
from damwatch.transform.models import Transform

__all__ = ["PosedFlight", "pose_thermal_images"]


@dataclass(frozen=True, eq=False)
class PosedFlight:
    """The thermal images that could be posed, and the ones that could not (with why)."""

    views: list[ThermalView]
    unposed: dict[str, str]


def pose_thermal_images(
    images: Sequence[ThermalImage],
    records: Sequence[ImageRecord],
    transform: Transform,
    camera: ThermalCamera,
    *,
    lever_arm_m: ArrayLike,
    gnss_sigma_m: tuple[float, float] = (0.012, 0.017),
) -> PosedFlight:
    """Pair each thermal image with its wide capture and pose it (see the module).

    Parameters
    ----------
    images
        The flight's thermal images.
    records
        The flight's wide images with their metadata.
    transform
        Fitted geodetic → local transform.
    camera
        The thermal camera.
    lever_arm_m
        Camera from antenna, body frame, metres.
    gnss_sigma_m
        Antenna σ where an image carries none (not used for the pose itself).
    """
    by_capture = {EpochData.wide_capture(r.path): r for r in records}
    views: list[ThermalView] = []
    unposed: dict[str, str] = {}
    for img in images:
        name = img.path.name
        record = by_capture.get(img.capture)
        if record is None:
            unposed[name] = f"no wide image of capture {img.capture} (expected rgb/{img.capture}_W.JPG)"
            continue
        try:
            g = capture_geometry(
                record.path, record.meta, transform, lever_arm_m=lever_arm_m, gnss_sigma_m=gnss_sigma_m
            )
            intr = camera.at_size(img.shape[1], img.shape[0])
        except (ImageMetadataError, CameraError) as exc:
            unposed[name] = str(exc)
            continue
        views.append(ThermalView(name, img.celsius, intr, camera.pose(g.pose)))
    return PosedFlight(views, unposed)
