"""Control pairs: points known both geodetically and in the dam's local system.

A pair is (lat, lon, h) on one side — GNSS, WGS-84/CGCS2000 degrees and ellipsoidal
height in metres — and (X, Y, Z) on the other — the dam's local system, metres. Each
pair has a role: ``control`` pairs are fitted, ``check`` pairs are only scored.

The CSV form is ``name,lat,lon,h,X,Y,Z[,role]`` with a header line, read as every
control-point table is (:mod:`damwatch.control_points`); other columns are ignored.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.control_points import ROLES, read_control_table
from damwatch.errors import DegenerateGeometryError

__all__ = ["DUPLICATE_TOLERANCE_M", "ROLES", "ControlPairs", "read_pairs_csv", "write_pairs_csv"]

PAIR_COLUMNS = ("name", "lat", "lon", "h", "X", "Y", "Z")
DUPLICATE_TOLERANCE_M = 1e-3
"""Two pairs closer than this (in local X, Y, Z) are the same point measured twice."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ControlPairs:
    """Control and check pairs, one row each.

    Attributes
    ----------
    name : ndarray of str, shape (n,)
    lat_deg, lon_deg : ndarray, shape (n,)
        Geodetic latitude and longitude, degrees.
    h_ellps_m : ndarray, shape (n,)
        Ellipsoidal height, metres.
    local_m : ndarray, shape (n, 3)
        Local X, Y, Z, metres.
    role : ndarray of str, shape (n,)
        ``"control"`` or ``"check"``.
    """

    name: NDArray[np.str_]
    lat_deg: FloatArray
    lon_deg: FloatArray
    h_ellps_m: FloatArray
    local_m: FloatArray
    role: NDArray[np.str_]

    def __post_init__(self) -> None:
        n = self.name.shape[0]
        for label, arr, shape in (
            ("lat_deg", self.lat_deg, (n,)),
            ("lon_deg", self.lon_deg, (n,)),
            ("h_ellps_m", self.h_ellps_m, (n,)),
            ("local_m", self.local_m, (n, 3)),
            ("role", self.role, (n,)),
        ):
            if arr.shape != shape:
                raise ValueError(f"ControlPairs.{label} must have shape {shape}, got {arr.shape}")
        bad_roles = sorted(set(self.role.tolist()) - set(ROLES))
        if bad_roles:
            raise ValueError(f"unknown role(s) {bad_roles}; use one of {ROLES}")

    @classmethod
    def from_arrays(
        cls,
        name: Sequence[str],
        lat_deg: Sequence[float] | FloatArray,
        lon_deg: Sequence[float] | FloatArray,
        h_ellps_m: Sequence[float] | FloatArray,
        local_m: Sequence[Sequence[float]] | FloatArray,
        role: Sequence[str] | None = None,
    ) -> ControlPairs:
        """Build pairs from plain sequences; every role defaults to ``control``."""
        names = np.asarray(list(name), dtype=np.str_)
        roles = np.asarray(list(role) if role is not None else ["control"] * len(names), dtype=np.str_)
        return cls(
            name=names,
            lat_deg=np.asarray(lat_deg, dtype=np.float64),
            lon_deg=np.asarray(lon_deg, dtype=np.float64),
            h_ellps_m=np.asarray(h_ellps_m, dtype=np.float64),
            local_m=np.asarray(local_m, dtype=np.float64).reshape(-1, 3),
            role=roles,
        )

    def __len__(self) -> int:
        return int(self.name.shape[0])

    @property
    def is_control(self) -> NDArray[np.bool_]:
        """Boolean mask of the control pairs, shape (n,)."""
        return np.asarray(self.role == "control", dtype=np.bool_)

    def subset(self, mask: NDArray[np.bool_] | NDArray[np.intp]) -> ControlPairs:
        """The pairs selected by a boolean mask or an index array."""
        return ControlPairs(
            name=self.name[mask],
            lat_deg=self.lat_deg[mask],
            lon_deg=self.lon_deg[mask],
            h_ellps_m=self.h_ellps_m[mask],
            local_m=self.local_m[mask],
            role=self.role[mask],
        )

    def with_roles(self, role: Sequence[str] | NDArray[np.str_]) -> ControlPairs:
        """The same pairs with new roles."""
        return ControlPairs(
            self.name,
            self.lat_deg,
            self.lon_deg,
            self.h_ellps_m,
            self.local_m,
            np.asarray(role, dtype=np.str_),
        )

    def check_duplicates(self, tolerance_m: float = DUPLICATE_TOLERANCE_M) -> None:
        """Refuse the same point given twice.

        Raises
        ------
        DegenerateGeometryError
            If two pairs share a name, or their local positions lie within
            ``tolerance_m`` of each other.
        """
        seen: dict[str, int] = {}
        for i, nm in enumerate(self.name.tolist()):
            if nm in seen:
                raise DegenerateGeometryError(
                    f"pair name '{nm}' appears twice (rows {seen[nm] + 1} and {i + 1}); names must be unique"
                )
            seen[nm] = i
        if len(self) < 2:
            return
        from scipy.spatial import cKDTree

        close = cKDTree(self.local_m).query_pairs(tolerance_m, output_type="ndarray")
        if len(close):
            i, j = (int(v) for v in close[0])
            raise DegenerateGeometryError(
                f"pairs '{self.name[i]}' and '{self.name[j]}' are the same point (within "
                f"{tolerance_m * 1000:.0f} mm in X, Y, Z); remove one of them"
            )


def read_pairs_csv(path: str | Path) -> ControlPairs:
    """Read control pairs (:func:`damwatch.control_points.read_control_table`).

    Parameters
    ----------
    path
        CSV file with a header line naming ``name, lat, lon, h, X, Y, Z`` and optionally
        ``role`` — in any order, under any of their usual names, comma, semicolon or tab
        separated, as :func:`write_pairs_csv` writes them. Degrees for lat/lon, metres for
        h (ellipsoidal) and for X, Y, Z (local). ``role`` is ``control`` (default when absent
        or empty) or ``check``.

    Raises
    ------
    InputFileError
        Naming the file, line and column of a missing column or value, a non-numeric or
        non-finite value, a latitude outside ±90°, a name used twice or an unknown role.
    """
    rows = read_control_table(path, geodetic="required", what="control pairs")
    geo = np.array([r.geodetic for r in rows], dtype=np.float64).reshape(-1, 3)
    local = np.array([r.local_m for r in rows], dtype=np.float64).reshape(-1, 3)
    return ControlPairs.from_arrays(
        [r.name for r in rows], geo[:, 0], geo[:, 1], geo[:, 2], local, [r.role for r in rows]
    )


def write_pairs_csv(pairs: ControlPairs, path: str | Path) -> None:
    """Write pairs as ``name,lat,lon,h,X,Y,Z,role`` CSV (degrees to 1e-10, metres to 0.1 mm)."""
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*PAIR_COLUMNS, "role"])
        for i in range(len(pairs)):
            x, y, z = pairs.local_m[i]
            w.writerow(
                [
                    pairs.name[i],
                    f"{pairs.lat_deg[i]:.10f}",
                    f"{pairs.lon_deg[i]:.10f}",
                    f"{pairs.h_ellps_m[i]:.4f}",
                    f"{x:.4f}",
                    f"{y:.4f}",
                    f"{z:.4f}",
                    pairs.role[i],
                ]
            )
