"""The control-point table: the one reader of a dam's GCP file and of control pairs.

Both are CSV tables of points known in the dam's local frame (``X, Y, Z``, metres, by total
station) and, for a pair or an RTK-surveyed GCP, geodetically too (``lat, lon`` degrees,
``h`` ellipsoidal metres), each ``control`` (fitted) or ``check`` (scored only). Columns
come in any order under any of their usual names (:data:`COLUMN_ALIASES`,
case-insensitive), other columns are ignored, comma, semicolon or tab separated; blank
lines and ``#`` lines are skipped. Every error names the file, the line and the column.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from damwatch.csvtext import (
    column_index,
    looks_numeric,
    numbered_lines,
    parse_number,
    sniff_delimiter,
    split_csv,
)
from damwatch.errors import InputFileError

__all__ = ["COLUMN_ALIASES", "ROLES", "ControlPoint", "read_control_table"]

ROLES = ("control", "check")
"""``control`` points are fitted; ``check`` points are only scored."""

COLUMN_ALIASES = {
    "name": ("name", "gcp", "id", "label"),
    "X": ("x", "x_local_m", "x_m"),
    "Y": ("y", "y_local_m", "y_m"),
    "Z": ("z", "z_local_m", "z_m"),
    "lat": ("lat", "lat_deg", "latitude"),
    "lon": ("lon", "lon_deg", "longitude"),
    "h": ("h", "h_ellps_m", "height", "ellipsoidal_height"),
    "role": ("role",),
}
"""Each column's accepted names (lower case)."""

_GEODETIC = ("lat", "lon", "h")


@dataclass(frozen=True)
class ControlPoint:
    """One row of a control-point table.

    Attributes
    ----------
    name
        Unique within the table.
    local_m
        Local ``(X, Y, Z)``, metres, shape (3,).
    geodetic
        ``(lat_deg, lon_deg, h_ellps_m)``, or ``None`` where the row has none.
    role
        ``control`` or ``check``.
    line
        The 1-based line it was read from.
    """

    name: str
    local_m: NDArray[np.float64]
    geodetic: tuple[float, float, float] | None
    role: str
    line: int


def read_control_table(
    path: str | Path, *, geodetic: Literal["optional", "required"], what: str
) -> list[ControlPoint]:
    """Read a control-point table.

    Parameters
    ----------
    path
        The CSV file (a header line naming ``name, X, Y, Z`` and ``lat, lon, h`` — all
        three or none, unless required — and optionally ``role``; an empty role means
        ``control``).
    geodetic
        ``required``: every row must hold ``lat, lon, h`` (control pairs); ``optional``:
        a row may leave all three empty (a GCP surveyed locally only).
    what
        What the rows are, for the messages (``"GCPs"``, ``"control pairs"``).

    Returns
    -------
    list of ControlPoint
        In file order.

    Raises
    ------
    InputFileError
        The file cannot be read, has no header or no rows, or a row holds a missing,
        non-numeric or out-of-range value, an unknown role, or a name used before — with
        the line number and column.
    """
    p = Path(path)
    layout = "name,X,Y,Z,lat,lon,h[,role]" if geodetic == "required" else "name,X,Y,Z[,lat,lon,h][,role]"
    lines = numbered_lines(p)
    if not lines:
        raise InputFileError(p, f"no {what}: the file is empty; write a header {layout}")
    head_no, head_text = lines[0]
    delimiter = sniff_delimiter(head_text)
    header = [c.strip().lstrip("\ufeff") for c in split_csv(head_text, delimiter)]
    index = column_index(header, COLUMN_ALIASES)
    if looks_numeric(header[1:4]):
        raise InputFileError(
            p, f"the first line holds numbers: {what} need a header line {layout}", line=head_no
        )
    needed = ("name", "X", "Y", "Z", *(_GEODETIC if geodetic == "required" else ()))
    missing = [k for k in needed if k not in index]
    if missing:
        raise InputFileError(
            p,
            f"the header {head_text.strip()!r} lacks column(s) {', '.join(missing)}; {what} need a "
            f"header line {layout}",
            line=head_no,
        )
    geo_cols = [k for k in _GEODETIC if k in index]
    if geo_cols and len(geo_cols) != len(_GEODETIC):
        lacking = sorted(set(_GEODETIC) - set(geo_cols))
        raise InputFileError(
            p, f"geodetic columns come as lat,lon,h together; missing {', '.join(lacking)}", line=head_no
        )
    out: list[ControlPoint] = []
    seen: dict[str, int] = {}
    for line_no, text in lines[1:]:
        cells = split_csv(text, delimiter)

        def cell(key: str, cells: list[str] = cells) -> str:
            i = index[key]
            return cells[i].strip() if i < len(cells) else ""

        name = cell("name")
        if not name:
            raise InputFileError(p, "empty name", line=line_no, field=header[index["name"]])
        if name in seen:
            raise InputFileError(
                p, f"name {name!r} was already used on line {seen[name]}; names must be unique", line=line_no
            )
        seen[name] = line_no
        local = [parse_number(p, line_no, header[index[k]], cell(k)) for k in ("X", "Y", "Z")]
        position: tuple[float, float, float] | None = None
        raw = [cell(k) for k in geo_cols]
        if any(raw) or geodetic == "required":
            lat, lon, h = (
                parse_number(p, line_no, header[index[k]], v) for k, v in zip(_GEODETIC, raw, strict=True)
            )
            if abs(lat) > 90.0:
                raise InputFileError(
                    p,
                    f"latitude {lat} is outside ±90°; are lat and lon swapped?",
                    line=line_no,
                    field=header[index["lat"]],
                )
            if abs(lon) > 180.0:
                raise InputFileError(
                    p, f"longitude {lon} is outside ±180°", line=line_no, field=header[index["lon"]]
                )
            position = (lat, lon, h)
        role = (cell("role").lower() if "role" in index else "") or "control"
        if role not in ROLES:
            raise InputFileError(
                p,
                f"role {role!r} is not one of {', '.join(ROLES)}",
                line=line_no,
                field=header[index["role"]],
            )
        out.append(ControlPoint(name, np.array(local, dtype=np.float64), position, role, line_no))
    if not out:
        raise InputFileError(p, f"no {what}: the file has a header but no rows")
    return out
