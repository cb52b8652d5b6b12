"""A reconstructed flight, independent of pycolmap's objects: views, points, frame.

Every stage after SfM (registration, control pairs, the cloud) works on this, so that it
can be built from a pycolmap reconstruction, read back from disk, or made by a test.

Frames
------
``frame`` names the coordinates of poses and points: ``"prior"`` — the images' GNSS
positions projected onto the dam's Gauss–Krüger plane with ellipsoidal heights,
``(E, N, h)`` metres, minus ``offset_m`` (kept so that float32 stays exact to well below
a millimetre), with the plan coordinates divided by the map's point scale at the flight
(see :func:`damwatch.sfm.priors.sfm_inputs`); ``"local"`` — the dam's local (X, Y, Z) after registration; or
``"arbitrary"`` for an unaligned reconstruction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from damwatch.camera import Intrinsics, Pose

__all__ = ["SfmModel", "Similarity", "View"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class View:
    """One registered image.

    Attributes
    ----------
    name
        Image file name (``DJI_0001_W.JPG``).
    camera
        Intrinsics as refined by bundle adjustment.
    pose
        Pose in the model's frame.
    reprojection_error_px
        Mean reprojection error of the image's observations, pixels.
    """

    name: str
    camera: Intrinsics
    pose: Pose
    reprojection_error_px: float = float("nan")


@dataclass(frozen=True)
class Similarity:
    """``y = scale · R · x + t``: a 3-D similarity between frames.

    Attributes
    ----------
    scale : float
    rotation : ndarray, shape (3, 3)
    translation_m : ndarray, shape (3,)
    """

    scale: float
    rotation: FloatArray
    translation_m: FloatArray

    def apply(self, points_m: FloatArray) -> FloatArray:
        """Transform points of shape (n, 3)."""
        return np.asarray(
            self.scale * np.asarray(points_m) @ self.rotation.T + self.translation_m, dtype=np.float64
        )

    def apply_pose(self, pose: Pose) -> Pose:
        """The same camera in the target frame (centre moved, orientation turned)."""
        return Pose(pose.R @ self.rotation.T, self.apply(pose.center_m[None, :])[0])

    def inverse(self) -> Similarity:
        """The similarity back."""
        r_inv = self.rotation.T
        return Similarity(1.0 / self.scale, r_inv, -(r_inv @ self.translation_m) / self.scale)


@dataclass(frozen=True, eq=False)
class SfmModel:
    """A reconstruction: registered views and a sparse cloud in one frame.

    Attributes
    ----------
    views
        Registered images by name.
    points_m
        Sparse points, shape (n, 3), in ``frame``.
    colours
        RGB of each point, shape (n, 3), uint8.
    point_errors_px
        Mean reprojection error of each point, pixels, shape (n,).
    frame
        ``"prior"``, ``"local"`` or ``"arbitrary"`` (see the module notes).
    offset_m
        For ``"prior"``: ``(E0, N0, h0)`` subtracted from the projected GNSS coordinates.
    unregistered
        Names of the images given to SfM that did not register, with the reason.
    """

    views: dict[str, View]
    points_m: FloatArray
    colours: NDArray[np.uint8]
    point_errors_px: FloatArray
    frame: str
    offset_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    unregistered: dict[str, str] = field(default_factory=dict)

    def transformed(self, sim: Similarity, frame: str) -> SfmModel:
        """The model moved into another frame by a similarity."""
        return SfmModel(
            {
                k: View(v.name, v.camera, sim.apply_pose(v.pose), v.reprojection_error_px)
                for k, v in self.views.items()
            },
            sim.apply(self.points_m) if len(self.points_m) else self.points_m,
            self.colours,
            self.point_errors_px,
            frame,
            np.zeros(3),
            dict(self.unregistered),
        )

    def centres_m(self) -> tuple[list[str], FloatArray]:
        """Names and camera centres, shape (n, 3), in ``frame``."""
        names = sorted(self.views)
        return names, np.array([self.views[n].pose.center_m for n in names]).reshape(-1, 3)
