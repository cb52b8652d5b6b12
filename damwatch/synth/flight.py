"""Flight plans of the twin: where each image is taken from and where the camera looks.

A flight is what an inspection crew flies over a small dam with an M300 RTK + H20T:

* ``nadir`` — a serpentine grid over the dam and its surroundings, rows along the dam
  axis, with the profile's forward and side overlap;
* ``oblique`` — passes along the upstream and downstream faces, camera pitched down
  toward the dam;
* ``high`` — a sparser nadir grid higher up, and ``far`` — shots from well away from
  the dam looking back at it: the paper used such images to spread the control pairs
  of the transformation through the flight volume;
* ``inspection`` — shots aimed at chosen targets (GCPs, points on the faces, people,
  seepage) from varied positions and heights, with the laser rangefinder fired;
* ``zoom`` — a patrol's laser shot at each person seen: the zoom camera (coaxial with the
  laser) aimed at the person from 30–60 m, zoomed until they stand a sixth of the frame
  tall, the zoom image alone saved.

Everything is in the local dam frame; angles are the camera's azimuth (clockwise from
local +Y), pitch (0 horizontal, -90 nadir) and roll, as in :mod:`damwatch.camera`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

from damwatch.camera import H20T_ZOOM_FOCAL_RANGE_MM, Intrinsics, h20t_thermal, h20t_wide, h20t_zoom
from damwatch.synth.scene import DamGeometry

__all__ = ["PROFILES", "Capture", "FlightProfile", "aim", "plan_flight", "zoom_focal_mm"]

FloatArray = NDArray[np.float64]
CaptureKind = Literal["nadir", "oblique", "high", "far", "inspection", "zoom"]

PERSON_HEIGHT_M = 1.7
"""Height of a standing person the zoom frames a shot for, metres."""

ZOOM_PERSON_SHARE = 1 / 6
"""Share of the zoom frame's height a standing person is zoomed to."""


@dataclass(frozen=True)
class FlightProfile:
    """Size of a twin flight.

    Attributes
    ----------
    name
        ``tiny``, ``small`` or ``full``.
    image_width
        Width of the RGB (wide camera) images, pixels; the H20T's 4056 at ``full``.
    thermal_width
        Width of the thermal images, pixels; the H20T's 640 at ``full``.
    nadir_height_m
        Nadir grid height above the crest, metres.
    forward_overlap, side_overlap
        Overlap of consecutive nadir images and of neighbouring rows.
    oblique_height_m, oblique_pitch_deg, oblique_per_side
        Oblique passes: height above the crest, pitch, images per side of the dam.
    high_factor, high_count
        The high grid flies ``high_factor`` × the nadir height, with this many images.
    far_count, far_distance_m
        Shots from this horizontal distance from the dam centre, looking at it.
    inspection_count
        Shots aimed at targets with the laser fired.
    gcp_marker_m
        Side of the printed GCP markers, metres, large enough to be found in these images.
    """

    name: str
    image_width: int
    thermal_width: int
    nadir_height_m: float
    forward_overlap: float
    side_overlap: float
    oblique_height_m: float
    oblique_pitch_deg: float
    oblique_per_side: int
    high_factor: float
    high_count: int
    far_count: int
    far_distance_m: float
    inspection_count: int
    gcp_marker_m: float

    def rgb_camera(self) -> Intrinsics:
        """The wide camera at this profile's image size."""
        return h20t_wide().scaled(self.image_width)

    def thermal_camera(self) -> Intrinsics:
        """The thermal camera at this profile's image size."""
        return h20t_thermal().scaled(self.thermal_width)

    def zoom_camera(self, focal_mm: float) -> Intrinsics:
        """The zoom camera at a focal length, scaled as the wide camera is (5184 px wide at
        ``full``)."""
        zoom = h20t_zoom(focal_mm)
        return zoom.scaled(round(zoom.width * self.image_width / h20t_wide().width))

    def camera_for(self, capture: Capture) -> Intrinsics:
        """The camera a capture's RGB image is taken with: the zoom at its focal length for
        a ``zoom`` shot, else the wide camera."""
        if capture.kind == "zoom" and capture.focal_mm is not None:
            return self.zoom_camera(capture.focal_mm)
        return self.rgb_camera()


PROFILES: dict[str, FlightProfile] = {
    "tiny": FlightProfile("tiny", 800, 320, 70.0, 0.75, 0.6, 45.0, -45.0, 2, 1.6, 2, 2, 160.0, 3, 2.0),
    "small": FlightProfile("small", 1600, 640, 60.0, 0.8, 0.7, 40.0, -45.0, 4, 1.6, 6, 4, 180.0, 12, 1.2),
    "full": FlightProfile("full", 4056, 640, 35.0, 0.8, 0.7, 35.0, -45.0, 12, 2.0, 16, 8, 200.0, 60, 0.8),
}
"""Flight sizes: ``tiny`` for tests (≈ 20 images), ``small``, ``full`` (hundreds)."""


@dataclass(frozen=True)
class Capture:
    """One image of a flight, with its true pose.

    Attributes
    ----------
    name
        Image stem, as DJI numbers them (``DJI_0001``).
    kind
        ``nadir``, ``oblique``, ``high``, ``far`` or ``inspection``.
    center_m
        True camera centre, local frame, metres, shape (3,).
    azimuth_deg, pitch_deg, roll_deg
        True camera angles in the local frame, degrees.
    heading_deg
        Aircraft heading (body x axis), local azimuth, degrees: it turns the lever arm.
    target
        Name of what an inspection or zoom shot aims at (its laser fires), else ``None``.
    focal_mm
        The zoom camera's focal length, millimetres, for a ``zoom`` shot, else ``None``.
    """

    name: str
    kind: CaptureKind
    center_m: tuple[float, float, float]
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float
    heading_deg: float
    target: str | None = None
    focal_mm: float | None = None


def aim(center_m: FloatArray, target_m: FloatArray) -> tuple[float, float]:
    """Azimuth and pitch, degrees, that point the optical axis from a centre at a target."""
    d = np.asarray(target_m, dtype=np.float64) - np.asarray(center_m, dtype=np.float64)
    azimuth = math.degrees(math.atan2(d[0], d[1])) % 360.0
    pitch = math.degrees(math.atan2(d[2], math.hypot(d[0], d[1])))
    return azimuth, pitch


def _footprint(camera: Intrinsics, height_m: float) -> tuple[float, float]:
    """Ground footprint (across track along image x, along track along image y), metres."""
    return height_m * camera.width / camera.fx, height_m * camera.height / camera.fy


def _grid(
    geometry: DamGeometry, camera: Intrinsics, height_m: float, forward: float, side: float
) -> list[tuple[float, float, float]]:
    """Serpentine nadir grid over the dam and 10 m around it: stations ``(x, y, heading)``.

    Rows run along X (heading 90° or 270°), so the image's x axis, across track, lies
    along Y; rows are spaced by ``(1 - side)`` of the footprint's width and shots by
    ``(1 - forward)`` of its length.
    """
    across, along = _footprint(camera, height_m)
    x0, x1 = -geometry.crest_length_m / 2 - 10.0, geometry.crest_length_m / 2 + 10.0
    y0, y1 = geometry.upstream_toe_y_m - 10.0, geometry.drain_edges_y_m[3] + 10.0
    n_rows = max(1, math.ceil((y1 - y0 - across) / (across * (1.0 - side))) + 1)
    n_shots = max(2, math.ceil((x1 - x0) / (along * (1.0 - forward))) + 1)
    inset = min(across, y1 - y0) / 2
    ys = np.linspace(y0 + inset, y1 - inset, n_rows) if n_rows > 1 else np.array([(y0 + y1) / 2])
    xs = np.linspace(x0, x1, n_shots)
    out: list[tuple[float, float, float]] = []
    for i, y in enumerate(ys):
        heading = 90.0 if i % 2 == 0 else 270.0
        out.extend((float(x), float(y), heading) for x in (xs if i % 2 == 0 else xs[::-1]))
    return out


def zoom_focal_mm(distance_m: float) -> float:
    """The zoom camera's focal length, millimetres (0.1 mm steps, within its range), at
    which a standing person ``distance_m`` away is :data:`ZOOM_PERSON_SHARE` of the frame tall."""
    lo, hi = H20T_ZOOM_FOCAL_RANGE_MM
    widest = h20t_zoom(lo)
    f_px = ZOOM_PERSON_SHARE * widest.height * distance_m / PERSON_HEIGHT_M
    return float(min(max(round(lo * f_px / widest.fy, 1), lo), hi))


def plan_flight(
    geometry: DamGeometry,
    profile: FlightProfile,
    rng: Generator,
    *,
    targets: list[tuple[str, FloatArray]],
    people: list[tuple[str, FloatArray]] | None = None,
    name_start: int = 1,
) -> list[Capture]:
    """Plan one flight over a dam.

    Parameters
    ----------
    geometry
        The dam.
    profile
        The flight's size.
    rng
        Source of the inspection positions and of small attitude jitter.
    targets
        ``(name, local point (3,))`` that inspection shots aim at, used in turn.
    people
        ``(name, local centre (3,))`` of the people a zoom shot is taken of, one each.
    name_start
        Number of the first image (``DJI_0001`` …).

    Returns
    -------
    list of Capture
        In flight order: nadir grid, obliques, high grid, far shots, inspection shots,
        zoom shots.
    """
    camera = profile.rgb_camera()
    crest = geometry.crest_z_m
    dam_centre = np.array(
        [0.0, (geometry.upstream_toe_y_m + geometry.downstream_toe_y_m) / 2, crest - geometry.height_m / 2]
    )
    captures: list[Capture] = []

    def add(
        kind: CaptureKind,
        c: FloatArray,
        azimuth: float,
        pitch: float,
        target: str | None = None,
        focal_mm: float | None = None,
    ) -> None:
        centre = (float(c[0]), float(c[1]), float(c[2]))
        name = f"DJI_{name_start + len(captures):04d}"
        captures.append(
            Capture(name, kind, centre, azimuth % 360.0, pitch, 0.0, azimuth % 360.0, target, focal_mm)
        )

    def around(point: FloatArray, distance: float, elevation_deg: float, bearing: float) -> FloatArray:
        elevation = math.radians(elevation_deg)
        return np.asarray(point, dtype=np.float64) + distance * np.array(
            [
                math.cos(elevation) * math.sin(bearing),
                math.cos(elevation) * math.cos(bearing),
                math.sin(elevation),
            ]
        )

    grid = _grid(geometry, camera, profile.nadir_height_m, profile.forward_overlap, profile.side_overlap)
    for x, y, heading in grid:
        add("nadir", np.array([x, y, crest + profile.nadir_height_m]), heading, -90.0)

    # obliques: from upstream looking downstream (+Y), from downstream looking upstream
    h_o = profile.oblique_height_m
    reach = h_o / math.tan(math.radians(-profile.oblique_pitch_deg))
    xs = np.linspace(-geometry.crest_length_m / 2, geometry.crest_length_m / 2, profile.oblique_per_side)
    for y_cam, azimuth in (
        (geometry.upstream_toe_y_m / 2 - reach, 0.0),
        (geometry.downstream_toe_y_m / 2 + reach, 180.0),
    ):
        for x in xs:
            add("oblique", np.array([x, y_cam, crest + h_o]), azimuth, profile.oblique_pitch_deg)

    h_hi = profile.nadir_height_m * profile.high_factor
    for x in np.linspace(-geometry.crest_length_m / 3, geometry.crest_length_m / 3, profile.high_count):
        add("high", np.array([x, dam_centre[1], crest + h_hi]), 90.0, -90.0)

    for k in range(profile.far_count):
        bearing = math.radians(150.0 + 60.0 * k / max(profile.far_count - 1, 1))  # downstream, spread out
        c = dam_centre + np.array(
            [profile.far_distance_m * math.sin(bearing), -profile.far_distance_m * math.cos(bearing), 0.0]
        )
        c[2] = crest + h_hi
        add("far", c, *aim(c, dam_centre))

    for k in range(profile.inspection_count if targets else 0):
        name, point = targets[k % len(targets)]
        distance = rng.uniform(25.0, 70.0)
        elevation = rng.uniform(25.0, 65.0)
        c = around(point, distance, elevation, rng.uniform(0.0, 2 * math.pi))
        add("inspection", c, *aim(c, point), target=name)

    for name, point in people or []:
        distance = rng.uniform(30.0, 60.0)
        c = around(point, distance, rng.uniform(25.0, 50.0), rng.uniform(0.0, 2 * math.pi))
        add("zoom", c, *aim(c, point), target=name, focal_mm=zoom_focal_mm(distance))
    return captures
