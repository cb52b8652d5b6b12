"""Coded GCP targets on the crest: printed ArUco markers that OpenCV finds automatically.

Each target is a white board with a black-bordered 4×4 ArUco code (dictionary
``DICT_4X4_50``) lying flat on the crest road. ``size_m`` is the side of the black
square (6 × 6 modules); a white margin of one module surrounds it. The GCP point is the
marker's centre on the road surface, which is what a total station measures on a real
target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from damwatch.synth.scene import DamGeometry, SceneError

__all__ = ["ARUCO_DICTIONARY", "GcpMarker", "layout_gcps", "marker_albedo"]

FloatArray = NDArray[np.float64]

ARUCO_DICTIONARY = cv2.aruco.DICT_4X4_50
"""OpenCV predefined dictionary of the targets' codes."""

_MODULES = 6  # black border + 4×4 code
_MARGIN_MODULES = 1
_BLACK, _WHITE = 0.04, 0.92  # albedo of the printed board


@dataclass(frozen=True)
class GcpMarker:
    """One crest target.

    Attributes
    ----------
    name
        GCP name (``GCP01`` …).
    marker_id
        ArUco id in :data:`ARUCO_DICTIONARY`.
    center_m
        Centre of the marker on the surface, local frame, metres, shape (3,).
    size_m
        Side of the black square, metres.
    yaw_deg
        Rotation of the board's rows from local +X, counter-clockwise seen from above.
    """

    name: str
    marker_id: int
    center_m: tuple[float, float, float]
    size_m: float
    yaw_deg: float

    def corners_m(self) -> FloatArray:
        """The black square's corners in ArUco order (top-left, top-right, bottom-right,
        bottom-left of the printed code), local frame, shape (4, 3), metres."""
        h = self.size_m / 2
        a = math.radians(self.yaw_deg)
        ex = np.array([math.cos(a), math.sin(a), 0.0])  # along the code's rows (image right)
        ey = np.array([-math.sin(a), math.cos(a), 0.0])  # code's "up" on the ground
        c = np.asarray(self.center_m)
        return np.stack([c - h * ex + h * ey, c + h * ex + h * ey, c + h * ex - h * ey, c - h * ex - h * ey])

    def board_corners_m(self) -> FloatArray:
        """The whole printed board's corners (the black square and its white margin), in
        the order of :meth:`corners_m`, local frame, shape (4, 3), metres."""
        c = np.asarray(self.center_m)
        return np.asarray(
            c + (self.corners_m() - c) * ((_MODULES + 2 * _MARGIN_MODULES) / _MODULES), dtype=np.float64
        )


def layout_gcps(geometry: DamGeometry, count: int, size_m: float) -> list[GcpMarker]:
    """Targets spread along the crest, alternating between its two halves.

    Parameters
    ----------
    geometry
        The dam (crest length, width and height).
    count
        Number of targets; ids 0 … count-1.
    size_m
        Marker side, metres.

    Raises
    ------
    SceneError
        If the boards do not fit on the crest.
    """
    board = size_m * (_MODULES + 2 * _MARGIN_MODULES) / _MODULES
    half_w = geometry.crest_width_m / 2
    if board > geometry.crest_width_m - 0.2:
        raise SceneError(
            f"GCP boards of {board:.2f} m do not fit on a {geometry.crest_width_m} m crest; "
            "use a smaller marker_size_m"
        )
    if count > 50:
        raise SceneError(f"{count} GCPs exceed the 50 codes of the ArUco dictionary")
    span = geometry.crest_length_m - 2 * board - 4.0
    xs = np.linspace(-span / 2, span / 2, count) if count > 1 else np.zeros(1)
    if count > 1 and xs[1] - xs[0] < board + 0.2:
        raise SceneError(
            f"{count} boards of {board:.2f} m do not fit along a {geometry.crest_length_m} m crest; "
            "use fewer GCPs or a smaller marker_size_m"
        )
    # alternate between the two halves of the crest, as far out as the board allows
    y_off = min(half_w / 2, half_w - board / 2 - 0.1)
    return [
        GcpMarker(
            f"GCP{i + 1:02d}", i, (float(x), y_off if i % 2 else -y_off, geometry.crest_z_m), size_m, 0.0
        )
        for i, x in enumerate(xs)
    ]


def _bitmaps(ids: list[int]) -> dict[int, NDArray[np.uint8]]:
    d = cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARY)
    return {
        i: np.asarray(cv2.aruco.generateImageMarker(d, i, _MODULES, borderBits=1), dtype=np.uint8)
        for i in ids
    }


def marker_albedo(markers: list[GcpMarker], points_m: FloatArray) -> tuple[NDArray[np.bool_], FloatArray]:
    """Albedo of the printed boards where surface points fall on one.

    Parameters
    ----------
    markers
        The targets.
    points_m
        Surface points, local frame, shape (n, 3), metres.

    Returns
    -------
    on_board : ndarray of bool, shape (n,)
        Points on a board (code or white margin), within 5 cm of its plane.
    rgb : ndarray, shape (n, 3)
        Albedo in [0, 1] for those points (undefined elsewhere).
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    on = np.zeros(len(pts), dtype=bool)
    rgb = np.zeros((len(pts), 3))
    bitmaps = _bitmaps([m.marker_id for m in markers])
    for m in markers:
        a = math.radians(m.yaw_deg)
        d = pts - np.asarray(m.center_m)
        u = d[:, 0] * math.cos(a) + d[:, 1] * math.sin(a)  # along rows, metres
        v = d[:, 0] * math.sin(a) - d[:, 1] * math.cos(a)  # down the code, metres
        module = m.size_m / _MODULES
        half_board = module * (_MODULES / 2 + _MARGIN_MODULES)
        inside = (np.abs(u) <= half_board) & (np.abs(v) <= half_board) & (np.abs(d[:, 2]) < 0.05)
        if not inside.any():
            continue
        col = np.floor(u[inside] / module + _MODULES / 2).astype(int)
        row = np.floor(v[inside] / module + _MODULES / 2).astype(int)
        in_code = (col >= 0) & (col < _MODULES) & (row >= 0) & (row < _MODULES)
        value = np.full(col.shape, _WHITE)
        bits = bitmaps[m.marker_id]
        value[in_code] = np.where(bits[row[in_code], col[in_code]] > 0, _WHITE, _BLACK)
        idx = np.flatnonzero(inside)
        on[idx] = True
        rgb[idx] = value[:, None]
    return on, rgb
