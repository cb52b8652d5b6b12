"""A fitted transformation scored against a known one over the flight volume (paper Fig. 5).

The paper's Fig. 5 shows how the GCP-coordinate-based transformation degrades with
height above the crest while the UAV-coordinate-based one does not. Here a fitted
transform is scored at random points spread over the volume the UAV flew in — the plan
extent of the camera centres, from the crest to the highest camera — whose exact WGS-84
and local coordinates come from the true transform (the twin's, or any trusted one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

from damwatch.errors import DegenerateGeometryError
from damwatch.transform.models import Transform

__all__ = ["HEIGHT_BANDS_M", "VolumePoints", "accuracy_by_height", "volume_points"]

FloatArray = NDArray[np.float64]

HEIGHT_BANDS_M: tuple[tuple[float, float], ...] = (
    (0.0, 20.0),
    (20.0, 40.0),
    (40.0, 60.0),
    (60.0, 90.0),
    (90.0, 150.0),
)
"""Height bands above the crest, metres, of the accuracy table and Fig. 5."""


@dataclass(frozen=True)
class VolumePoints:
    """Points with exact coordinates in both systems.

    Attributes
    ----------
    local_m
        ``(n, 3)`` local X, Y, Z, metres.
    lat_deg, lon_deg, h_ellps_m
        ``(n,)`` WGS-84 latitude, longitude (degrees) and ellipsoidal height (metres) of the
        same points through the true transform.
    crest_z_m
        The crest's local height, metres: heights are reported above it.
    """

    local_m: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    h_ellps_m: FloatArray
    crest_z_m: float

    @property
    def above_crest_m(self) -> FloatArray:
        """``(n,)`` height above the crest, metres."""
        return self.local_m[:, 2] - self.crest_z_m


def volume_points(
    truth: Transform, camera_centres_m: FloatArray, crest_z_m: float, n: int, rng: Generator
) -> VolumePoints:
    """``n`` uniform random points over the flight volume, with exact geodetic coordinates.

    Parameters
    ----------
    truth
        The transform taken as exact.
    camera_centres_m
        ``(m, 3)`` local camera centres of the flight, metres: their X, Y extent and
        highest Z bound the volume.
    crest_z_m
        Local crest height, metres: the volume's floor.
    n
        Number of points.
    rng
        Source of the draws (X, then Y, then Z, each ``n`` uniform draws).

    Raises
    ------
    DegenerateGeometryError
        If there are no camera centres or none above the crest.
    """
    c = np.asarray(camera_centres_m, dtype=np.float64).reshape(-1, 3)
    if len(c) == 0 or c[:, 2].max() <= crest_z_m:
        raise DegenerateGeometryError(
            f"the flight volume is empty: {len(c)} camera centres, none above the crest at {crest_z_m} m"
        )
    local = np.column_stack(
        [
            rng.uniform(c[:, 0].min(), c[:, 0].max(), n),
            rng.uniform(c[:, 1].min(), c[:, 1].max(), n),
            rng.uniform(crest_z_m, c[:, 2].max(), n),
        ]
    )
    lat, lon, h = truth.inverse(local)
    return VolumePoints(local, lat, lon, h, float(crest_z_m))


def accuracy_by_height(
    fitted: Transform, points: VolumePoints, bands_m: tuple[tuple[float, float], ...] = HEIGHT_BANDS_M
) -> dict[str, Any]:
    """RMSE of a fitted transform at the points, overall and per height band above the crest.

    Returns
    -------
    dict
        ``rmse_planar_m``, ``rmse_vertical_m``, ``p90_planar_m`` over all points, and
        ``by_height``: one entry per band that holds points, ``{above_crest_m: [lo, hi],
        n, rmse_planar_m, rmse_vertical_m}``. Metres.
    """
    err = fitted.forward(points.lat_deg, points.lon_deg, points.h_ellps_m) - points.local_m
    planar = np.hypot(err[:, 0], err[:, 1])
    above = points.above_crest_m
    bands = []
    for lo, hi in bands_m:
        sel = (above >= lo) & (above < hi)
        if sel.any():
            bands.append(
                {
                    "above_crest_m": [lo, hi],
                    "n": int(sel.sum()),
                    "rmse_planar_m": float(np.sqrt((planar[sel] ** 2).mean())),
                    "rmse_vertical_m": float(np.sqrt((err[sel, 2] ** 2).mean())),
                }
            )
    return {
        "rmse_planar_m": float(np.sqrt((planar**2).mean())),
        "rmse_vertical_m": float(np.sqrt((err[:, 2] ** 2).mean())),
        "p90_planar_m": float(np.percentile(planar, 90)),
        "by_height": bands,
    }
