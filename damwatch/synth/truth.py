"""The twin's true geodetic ↔ local relation, and check points drawn from it.

The truth is a rotation, a small anisotropic scale and a shift of the Gauss–Krüger plane
(paper Eq. 10 with the parameters of :class:`~damwatch.params.SiteParams`), and an
altitude anomaly that is a gentle quadratic *plus a sinusoid* — smooth, but not exactly
any polynomial, so that fitted models are tested honestly.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.params import SiteParams
from damwatch.projection import Projection
from damwatch.transform.models import AnomalySurface, PlaneAnomalyTransform

__all__ = [
    "WAVE_AZIMUTH_DEG",
    "check_points",
    "read_true_cameras",
    "site_projection",
    "site_transform",
    "true_transform",
]

FloatArray = NDArray[np.float64]

WAVE_AZIMUTH_DEG = 63.0
"""Direction of the anomaly's sinusoid, clockwise from local +Y."""


def site_projection(site: SiteParams) -> Projection:
    """The CGCS2000 3-degree Gauss–Krüger zone of the site."""
    return Projection.from_spec("auto", lon_hint_deg=site.lon_deg)


def true_transform(
    projection: Projection,
    *,
    origin_lat_deg: float = 29.6,
    origin_lon_deg: float = 106.5,
    theta_deg: float = 32.0,
    mx_ppm: float = 180.0,
    my_ppm: float = -120.0,
    anomaly_m: tuple[float, ...] = (28.4, 2.1e-4, -3.5e-4, 4e-8, -6e-8, 9e-8),
    waves: tuple[tuple[float, float, float, float], ...] = (),
    mirror: bool = False,
) -> PlaneAnomalyTransform:
    """A transform whose local origin lies at a given point.

    Parameters
    ----------
    projection
        The plane.
    origin_lat_deg, origin_lon_deg
        Where local (0, 0) lies, degrees.
    theta_deg, mx_ppm, my_ppm, mirror
        Plane parameters of Eq. 10.
    anomaly_m, waves
        ``a0 … a5`` of Eq. 11 about the local origin (metres, m/m, m/m²), and harmonic
        terms (see :class:`~damwatch.transform.models.AnomalySurface`).
    """
    anomaly = AnomalySurface(tuple(anomaly_m), (0.0, 0.0), waves)
    plane = PlaneAnomalyTransform(
        projection, math.radians(theta_deg), mx_ppm * 1e-6, my_ppm * 1e-6, 0.0, 0.0, mirror, anomaly
    )
    e0, n0 = projection.forward([origin_lat_deg], [origin_lon_deg])
    shift = -plane.matrix @ np.array([e0[0], n0[0]])
    return PlaneAnomalyTransform(
        projection, plane.theta_rad, plane.mx, plane.my, float(shift[0]), float(shift[1]), mirror, anomaly
    )


def site_transform(site: SiteParams, projection: Projection | None = None) -> PlaneAnomalyTransform:
    """The twin's true transform: local (0, 0) at the site's latitude/longitude.

    Parameters
    ----------
    site
        Position, plane parameters and anomaly of the twin.
    projection
        The plane; the site's CGCS2000 zone by default.
    """
    a1, a2 = (v * 1e-6 for v in site.anomaly_tilt_ppm)
    c3, c4, c5 = (v * 1e-6 for v in site.anomaly_curvature_per_km2_m)
    waves = ((site.anomaly_wave_amplitude_m, site.anomaly_wave_length_m, WAVE_AZIMUTH_DEG, 0.0),)
    return true_transform(
        projection or site_projection(site),
        origin_lat_deg=site.lat_deg,
        origin_lon_deg=site.lon_deg,
        theta_deg=site.theta_deg,
        mx_ppm=site.mx_ppm,
        my_ppm=site.my_ppm,
        anomaly_m=(site.anomaly_m, a1, a2, c3, c4, c5),
        waves=waves if site.anomaly_wave_amplitude_m > 0 else (),
    )


def check_points(
    truth: PlaneAnomalyTransform,
    rng: np.random.Generator,
    n: int,
    *,
    x_range_m: tuple[float, float],
    y_range_m: tuple[float, float],
    z_range_m: tuple[float, float],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Random exact check points in a box of the local frame.

    Returns
    -------
    local_m, lat_deg, lon_deg, h_ellps_m
        (n, 3) and three (n,) arrays.
    """
    local = np.column_stack(
        [
            rng.uniform(*x_range_m, n),
            rng.uniform(*y_range_m, n),
            rng.uniform(*z_range_m, n),
        ]
    )
    lat, lon, h = truth.inverse(local)
    return local, lat, lon, h


def read_true_cameras(path: Path) -> dict[str, FloatArray]:
    """A twin's true camera centres (``truth/cameras.csv``): image file name → local X, Y, Z, metres."""
    with path.open(newline="", encoding="utf-8") as fh:
        return {Path(r["image"]).name: np.array([float(r[k]) for k in "XYZ"]) for r in csv.DictReader(fh)}
