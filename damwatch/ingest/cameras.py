"""The cameras table: one row per readable image of a flight, as the later stages need it.

Columns (empty where a tag is absent): ``image, lat, lon, abs_alt_m, rel_alt_m,
gimbal_yaw_deg, gimbal_pitch_deg, gimbal_roll_deg, flight_yaw_deg, flight_pitch_deg,
flight_roll_deg, rtk_flag, rtk_std_lon_m, rtk_std_lat_m, rtk_std_hgt_m, lrf_distance_m,
lrf_target_lat, lrf_target_lon, lrf_target_abs_alt_m, width, height, camera_model,
image_source, focal_length_mm, datetime_original``. Positions are the RTK antenna's, as DJI records them.

Images that cannot be read, or that carry no GPS, are skipped with their reason; an RTK
solution below *fixed* is kept but reported, and — by the ``ingest.require_rtk_fixed``
parameter — kept out of the control pairs later.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from damwatch.ingest.dji import ImageRecord, SkippedImage, rtk_flag_name, scan_dji_folder

__all__ = ["CAMERA_COLUMNS", "CameraTable", "read_cameras", "write_cameras_csv"]

CAMERA_COLUMNS = (
    "image",
    "lat",
    "lon",
    "abs_alt_m",
    "rel_alt_m",
    "gimbal_yaw_deg",
    "gimbal_pitch_deg",
    "gimbal_roll_deg",
    "flight_yaw_deg",
    "flight_pitch_deg",
    "flight_roll_deg",
    "rtk_flag",
    "rtk_std_lon_m",
    "rtk_std_lat_m",
    "rtk_std_hgt_m",
    "lrf_distance_m",
    "lrf_target_lat",
    "lrf_target_lon",
    "lrf_target_abs_alt_m",
    "width",
    "height",
    "camera_model",
    "image_source",
    "focal_length_mm",
    "datetime_original",
)
_FIELDS = {  # column -> ImageMetadata attribute, where the names differ
    "lat": "lat_deg",
    "lon": "lon_deg",
    "lrf_target_lat": "lrf_target_lat_deg",
    "lrf_target_lon": "lrf_target_lon_deg",
}
_DIGITS = {"lat": 10, "lon": 10, "lrf_target_lat": 10, "lrf_target_lon": 10}


@dataclass(frozen=True)
class CameraTable:
    """The readable images of a flight, and those that were skipped.

    Attributes
    ----------
    records
        One per readable image, in name order.
    skipped
        Each unreadable image with its reason.
    """

    records: list[ImageRecord]
    skipped: list[SkippedImage]

    @property
    def not_fixed(self) -> list[tuple[str, str]]:
        """Images whose RTK solution is not *fixed*: ``(image, solution name)``."""
        return [
            (r.path.name, rtk_flag_name(r.meta.rtk_flag) if r.meta.rtk_flag is not None else "no RTK flag")
            for r in self.records
            if not r.meta.rtk_fixed
        ]

    def for_mapping(self) -> CameraTable:
        """The images a reconstruction maps the flight with: all but the zoom camera's
        (a narrow, changing field of view that SfM cannot calibrate from a few shots;
        they are placed through their capture's pose instead)."""
        return CameraTable([r for r in self.records if r.meta.image_source != "ZoomCamera"], self.skipped)

    @property
    def zoom(self) -> list[ImageRecord]:
        """The zoom camera's images (laser shots aimed at a target)."""
        return [r for r in self.records if r.meta.image_source == "ZoomCamera"]

    def rows(self) -> list[dict[str, object]]:
        """The table as dicts with :data:`CAMERA_COLUMNS` keys (``None`` where absent)."""
        out = []
        for r in self.records:
            row: dict[str, object] = {"image": r.path.name}
            for col in CAMERA_COLUMNS[1:]:
                row[col] = getattr(r.meta, _FIELDS.get(col, col))
            out.append(row)
        return out


def read_cameras(folder: str | Path) -> CameraTable:
    """Read the metadata of every JPEG in a folder (not recursive).

    Raises
    ------
    ImageMetadataError
        Only if the folder itself cannot be read.
    """
    records, skipped = scan_dji_folder(folder)
    return CameraTable(records, skipped)


def _fmt(col: str, value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.{_DIGITS.get(col, 4)}f}"
    if hasattr(value, "isoformat"):
        return str(value.isoformat())
    return str(value)


def write_cameras_csv(table: CameraTable, path: str | Path, columns: Sequence[str] = CAMERA_COLUMNS) -> Path:
    """Write the table as CSV; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in table.rows():
            w.writerow([_fmt(c, row[c]) for c in columns])
    return path
