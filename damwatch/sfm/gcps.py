"""Ground control: the dam's GCP table, GCP image observations, and ArUco marker detection.

GCPs are known in two ways. Their *positions* come from the dam's GCP table
(:func:`read_gcp_table`): local (X, Y, Z) by total station, optionally geodetic by RTK.
Where they appear in the images (*observations*) comes from a file somebody clicked —
ODM's ``gcp_list.txt`` (:func:`read_odm_gcp_list`), a Metashape marker-projection CSV
(:func:`read_metashape_markers`) — or from the coded targets themselves
(:func:`detect_markers`, :func:`detect_in_folder`).

Pixels
------
Every :class:`GcpObservation` is in the COLMAP/damwatch convention: origin at the
top-left *corner* of the image, the centre of pixel (row i, col j) at ``(j + 0.5, i + 0.5)``
(see :mod:`damwatch.camera`). Inputs in other conventions are converted on reading:

* OpenCV returns corners with the origin at the centre of the top-left pixel: +0.5.
* ODM hands ``gcp_list.txt`` to OpenSfM, whose ``features.normalized_image_coordinates``
  takes ``im_x, im_y`` with the origin at the centre of the top-left pixel (it adds 0.5
  before centring): +0.5 by default, ``pixel_origin="corner"`` for files written in the
  corner convention.
* Metashape's image coordinates (user manual, camera-model appendix) put the centre of
  the top-left pixel at (0.5, 0.5), the corner convention: unchanged by default.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import cv2
import numpy as np
import pyproj
from numpy.typing import ArrayLike, NDArray
from pyproj.exceptions import CRSError, ProjError

from damwatch.control_points import ROLES, read_control_table
from damwatch.csvtext import (
    column_index,
    looks_numeric,
    numbered_lines,
    parse_number,
    sniff_delimiter,
    split_csv,
)
from damwatch.errors import DamwatchError, InputFileError, ProjectionError
from damwatch.ingest.dji import jpeg_layout
from damwatch.progress import advance

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "GCP_ROLES",
    "MAX_GCP_DISTANCE_M",
    "GcpObservation",
    "GroundControl",
    "OdmGcpList",
    "OdmGcpRow",
    "Skipped",
    "detect_in_folder",
    "detect_markers",
    "parse_odm_crs",
    "read_gcp_table",
    "read_metashape_markers",
    "read_odm_gcp_list",
]

FloatArray = NDArray[np.float64]
PixelOrigin = Literal["pixel_center", "corner"]

GCP_ROLES = ROLES
"""``control`` GCPs are fitted; ``check`` GCPs are only scored."""

MAX_GCP_DISTANCE_M = 5000.0
"""GCPs further than this from the images' GPS positions cannot belong to the flight."""

DEFAULT_MAX_PIXELS = 120_000_000
"""Largest image :func:`detect_markers` decodes (the H20T zoom's 20 MP six times over)."""

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")

_ODM_FIELDS = ("geo_x", "geo_y", "geo_z", "im_x", "im_y")
_UTM_HEADER = re.compile(r"^WGS\s*84\s+UTM\s+(\d{1,2})\s*([NS])?$", re.IGNORECASE)
_NAME_TOLERANCE_M = 1e-3  # one GCP's coordinates repeated on several lines agree to this


# ============================================================================ records
@dataclass(frozen=True)
class GcpObservation:
    """Where one GCP appears in one image.

    Attributes
    ----------
    gcp
        GCP name, as in the GCP table.
    image
        Image file name (``DJI_0001_W.JPG``); matched to the model's views by name.
    u_px, v_px
        Pixel coordinates, corner convention (origin at the image's top-left corner).
    """

    gcp: str
    image: str
    u_px: float
    v_px: float


@dataclass(frozen=True, eq=False)
class GroundControl:
    """A GCP as surveyed.

    Attributes
    ----------
    name
        Unique name.
    local_m
        Local (X, Y, Z), metres, shape (3,) (read-only copy).
    geodetic
        ``(lat_deg, lon_deg, h_ellps_m)`` from RTK, or ``None``.
    role
        ``"control"`` (fitted) or ``"check"`` (scored only).
    """

    name: str
    local_m: FloatArray
    geodetic: tuple[float, float, float] | None = None
    role: str = "control"

    def __post_init__(self) -> None:
        p = np.array(self.local_m, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"GCP {self.name!r}: local_m must be 3 finite numbers, got {self.local_m!r}")
        if self.role not in GCP_ROLES:
            raise ValueError(f"GCP {self.name!r}: role {self.role!r} is not one of {GCP_ROLES}")
        p.setflags(write=False)
        object.__setattr__(self, "local_m", p)


@dataclass(frozen=True)
class Skipped:
    """Something a reader left out, and why (the rest of the batch goes on).

    Attributes
    ----------
    source
        The file (or image) concerned.
    reason
        What was wrong and what to do.
    line
        1-based line in ``source``, where one is at fault.
    """

    source: str
    reason: str
    line: int | None = None


# ============================================================================ GCP table
def read_gcp_table(path: str | Path) -> list[GroundControl]:
    """Read the dam's GCP file (:func:`damwatch.control_points.read_control_table`).

    Parameters
    ----------
    path
        CSV with a header line naming ``name,X,Y,Z`` and optionally ``lat,lon,h`` (all three
        or none) and ``role`` (``control`` or ``check``; empty means ``control``), in any
        order, under any of their usual names, case-insensitive; other columns are
        ignored. The twin's ``gcps.csv`` has this form. ``X, Y, Z`` are local metres;
        ``lat, lon`` degrees, ``h`` ellipsoidal metres. Blank lines and lines starting
        with ``#`` are skipped. Comma, semicolon or tab separated.

    Returns
    -------
    list of GroundControl
        In file order. A row whose ``lat, lon, h`` are all empty has ``geodetic=None``.

    Raises
    ------
    InputFileError
        The file cannot be read, has no header or no GCPs, or a row holds a missing,
        non-numeric or out-of-range value, an unknown role, or a name used before — with
        the line number and column.
    """
    rows = read_control_table(path, geodetic="optional", what="GCPs")
    return [GroundControl(r.name, r.local_m, r.geodetic, r.role) for r in rows]


# ============================================================================ ODM gcp_list.txt
class OdmGcpRow(NamedTuple):
    """One observation line of a ``gcp_list.txt``.

    ``geo_x, geo_y, geo_z`` are in the file's CRS (easting, northing and height for a
    projected CRS; longitude, latitude, height for a geographic one); ``observation`` is
    in the corner convention; ``line`` is the 1-based line number.
    """

    geo_x: float
    geo_y: float
    geo_z: float
    observation: GcpObservation
    line: int

    @property
    def geo(self) -> tuple[float, float, float]:
        """``(geo_x, geo_y, geo_z)`` in the file's CRS."""
        return (self.geo_x, self.geo_y, self.geo_z)


@dataclass(frozen=True)
class OdmGcpList:
    """A parsed ``gcp_list.txt``.

    Attributes
    ----------
    crs
        The CRS of the first line.
    header
        The first line as written.
    rows
        The observation lines kept, in file order.
    skipped
        Lines left out (an image not in the flight, a GCP far from the others), with why.
    """

    crs: pyproj.CRS
    header: str
    rows: list[OdmGcpRow]
    skipped: list[Skipped] = field(default_factory=list)

    @property
    def observations(self) -> list[GcpObservation]:
        """The image observations of every row."""
        return [r.observation for r in self.rows]

    def points(self) -> dict[str, tuple[float, float, float]]:
        """Each GCP's ``(geo_x, geo_y, geo_z)`` in the file's CRS, by name."""
        return {r.observation.gcp: r.geo for r in self.rows}


def parse_odm_crs(text: str) -> pyproj.CRS:
    """The CRS of a ``gcp_list.txt`` header line.

    Parameters
    ----------
    text
        ``EPSG:NNNN``, a PROJ string (``+proj=utm +zone=48 …``), ODM's ``WGS84 UTM 48N``
        (``S`` for the south, no letter for the north), ``WGS84`` (then
        ``geo_x, geo_y`` are longitude, latitude), or WKT.

    Raises
    ------
    ValueError
        If the text is none of these (the caller adds file and line).

    Examples
    --------
    >>> parse_odm_crs("WGS84 UTM 48N").to_epsg()
    32648
    """
    t = text.strip()
    m = _UTM_HEADER.match(t)
    if m:
        zone = int(m.group(1))
        if not 1 <= zone <= 60:
            raise ValueError(f"UTM zone {zone} is outside 1–60")
        south = (m.group(2) or "N").upper() == "S"
        return pyproj.CRS.from_epsg((32700 if south else 32600) + zone)
    if re.fullmatch(r"WGS\s*84", t, re.IGNORECASE):
        return pyproj.CRS.from_epsg(4326)
    if looks_numeric(t.split()[:1]):
        raise ValueError("the first line holds numbers, not a coordinate system")
    try:
        return pyproj.CRS.from_user_input(t)
    except CRSError as exc:
        raise ValueError(str(exc)) from None


def read_odm_gcp_list(
    path: str | Path,
    *,
    image_sizes: Mapping[str, tuple[int, int]],
    image_positions: Mapping[str, tuple[float, float]] | tuple[float, float] | None,
    pixel_origin: PixelOrigin = "pixel_center",
    max_distance_m: float = MAX_GCP_DISTANCE_M,
) -> OdmGcpList:
    """Read an ODM ``gcp_list.txt``.

    Parameters
    ----------
    path
        The file: first line the CRS (see :func:`parse_odm_crs`), then one line per
        observation, ``geo_x geo_y geo_z im_x im_y image_name [gcp_name] [extra …]``,
        whitespace-separated. Blank lines and lines starting with ``#`` are skipped.
        Without ``gcp_name`` a GCP is named by its coordinates (``"E,N,Z"`` to the mm), as
        ODM groups unnamed points by identical coordinates.
    image_sizes
        ``(width, height)`` in pixels of each image of the flight, by file name. A line's
        image is looked up by its name, then by its base name.
    image_positions
        The images' GPS ``(lat_deg, lon_deg)``, by file name, or one mean position of the
        flight; ``None`` skips the check that the GCPs belong to the flight.
    pixel_origin
        Convention of ``im_x, im_y``: ``"pixel_center"`` (ODM/OpenSfM, origin at the centre
        of the top-left pixel; 0.5 is added) or ``"corner"`` (COLMAP/damwatch).
    max_distance_m
        GCPs further than this from the images' positions cannot belong to the flight.

    Returns
    -------
    OdmGcpList
        Rows kept, and the lines skipped with why: an image not in ``image_sizes``; a GCP
        far from the flight while most others are near (a typo in its coordinates).

    Raises
    ------
    InputFileError
        The file cannot be read; the first line is no CRS; a line has fewer than six
        fields, a value that is not a finite number, a pixel outside its image, the same
        GCP twice in one image, or a GCP name whose coordinates differ from an earlier line.
    ProjectionError
        The GCPs, read in the header's CRS, lie more than ``max_distance_m`` from the
        images: the CRS or its zone is wrong. The message names the CRS that fits, if one
        of the usual ones near the images does (UTM, CGCS2000 3° and 6° Gauss–Krüger, with
        and without zone prefix, or x and y swapped).
    """
    p = Path(path)
    lines = numbered_lines(p)
    if not lines:
        raise InputFileError(p, "the file is empty; its first line must be the CRS, e.g. EPSG:4544")
    head_no, header = lines[0]
    try:
        crs = parse_odm_crs(header)
    except ValueError as exc:
        raise InputFileError(
            p,
            f"the first line {header.strip()!r} is not a coordinate system ({exc}); write EPSG:NNNN, "
            "a PROJ string or 'WGS84 UTM 48N'",
            line=head_no,
        ) from None
    by_base = {Path(k).name: k for k in image_sizes}
    rows: list[OdmGcpRow] = []
    skipped: list[Skipped] = []
    seen_obs: dict[tuple[str, str], int] = {}
    seen_geo: dict[str, tuple[tuple[float, float, float], int]] = {}
    shift = 0.5 if pixel_origin == "pixel_center" else 0.0
    for line_no, text in lines[1:]:
        tokens = text.split()
        if len(tokens) < 6:
            raise InputFileError(
                p,
                f"expected 'geo_x geo_y geo_z im_x im_y image_name [gcp_name]', found {len(tokens)} field(s)",
                line=line_no,
            )
        values = [parse_number(p, line_no, f, t) for f, t in zip(_ODM_FIELDS, tokens[:5], strict=True)]
        gx, gy, gz, im_x, im_y = values
        image = tokens[5]
        name = tokens[6] if len(tokens) > 6 else f"{gx:.3f},{gy:.3f},{gz:.3f}"
        key = image if image in image_sizes else by_base.get(Path(image).name)
        if key is None:
            skipped.append(Skipped(str(p), f"image {image!r} is not in this flight; line left out", line_no))
            continue
        w, h = image_sizes[key]
        u, v = im_x + shift, im_y + shift
        if not (0.0 <= u <= w and 0.0 <= v <= h):
            raise InputFileError(
                p,
                f"pixel ({im_x}, {im_y}) lies outside image {image!r} of {w}×{h} pixels; "
                "check the column order (im_x is the column) and that the image was not resized",
                line=line_no,
            )
        if (name, key) in seen_obs:
            raise InputFileError(
                p,
                f"GCP {name!r} is marked twice in image {image!r} (also line {seen_obs[name, key]}); "
                "keep one of the two lines",
                line=line_no,
            )
        seen_obs[name, key] = line_no
        geo = (gx, gy, gz)
        if name in seen_geo:
            before, first_line = seen_geo[name]
            if max(abs(a - b) for a, b in zip(geo, before, strict=True)) > _NAME_TOLERANCE_M:
                raise InputFileError(
                    p,
                    f"GCP {name!r} has coordinates {geo} here but {before} on line {first_line}; "
                    "one GCP has one position: correct the coordinates or the name",
                    line=line_no,
                )
        else:
            seen_geo[name] = (geo, line_no)
        rows.append(OdmGcpRow(gx, gy, gz, GcpObservation(name, key, u, v), line_no))
    if image_positions is not None and rows:
        rows = _check_flight(p, crs, header, rows, image_positions, max_distance_m, skipped)
    return OdmGcpList(crs, header.strip(), rows, skipped)


# ---------------------------------------------------------------------------- zone check
def _unproject(crs: pyproj.CRS, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(lat, lon)`` degrees on the CRS's own datum; NaN where the CRS cannot invert a point."""
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    if horizontal.is_geographic:
        t = pyproj.Transformer.from_crs(horizontal, horizontal, always_xy=True)
    else:
        t = pyproj.Transformer.from_crs(horizontal, horizontal.geodetic_crs, always_xy=True)
    try:
        lon, lat = t.transform(x, y, errcheck=True)
    except ProjError:
        lon, lat = t.transform(x, y, errcheck=False)
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    bad = ~(np.isfinite(lat) & np.isfinite(lon)) | (np.abs(lat) > 90.0) | (np.abs(lon) > 360.0)
    return np.where(bad, np.nan, lat), np.where(bad, np.nan, lon)


def _distance_m(lat: FloatArray, lon: FloatArray, ref_lat: FloatArray, ref_lon: FloatArray) -> FloatArray:
    geod = pyproj.Geod(ellps="WGS84")
    ok = np.isfinite(lat) & np.isfinite(lon)
    d = np.full(lat.shape, np.inf)
    if ok.any():
        _, _, dist = geod.inv(ref_lon[ok], ref_lat[ok], lon[ok], lat[ok])
        d[ok] = np.asarray(dist, dtype=np.float64)
    return d


def _check_flight(
    path: Path,
    crs: pyproj.CRS,
    header: str,
    rows: list[OdmGcpRow],
    positions: Mapping[str, tuple[float, float]] | tuple[float, float],
    max_distance_m: float,
    skipped: list[Skipped],
) -> list[OdmGcpRow]:
    if isinstance(positions, Mapping):
        if not positions:
            return rows
        ll = np.array(list(positions.values()), dtype=np.float64).reshape(-1, 2)
        mean = (float(ll[:, 0].mean()), float(ll[:, 1].mean()))
        ref = [positions.get(r.observation.image, mean) for r in rows]
    else:
        mean = (float(positions[0]), float(positions[1]))
        ref = [mean] * len(rows)
    x = np.array([r.geo_x for r in rows])
    y = np.array([r.geo_y for r in rows])
    ref_a = np.array(ref, dtype=np.float64)
    lat, lon = _unproject(crs, x, y)
    d = _distance_m(lat, lon, ref_a[:, 0], ref_a[:, 1])
    far = d > max_distance_m
    if not far.any():
        return rows
    if far.mean() <= 0.5:
        kept = []
        for r, is_far, dist in zip(rows, far, d, strict=True):
            if is_far:
                where = "cannot be placed" if not math.isfinite(dist) else f"lies {dist / 1000:.1f} km"
                skipped.append(
                    Skipped(
                        str(path),
                        f"GCP {r.observation.gcp!r} {where} from the image of its line, unlike the other "
                        "GCPs: a typo in its coordinates? line left out",
                        r.line,
                    )
                )
            else:
                kept.append(r)
        return kept
    i = int(np.argmax(far))
    seen = (
        f"falls at lat {lat[i]:.5f}°, lon {lon[i]:.5f}°, {d[i] / 1000:.0f} km away from"
        if math.isfinite(d[i])
        else "cannot be un-projected at all (outside the CRS's area), let alone lie near"
    )
    raise ProjectionError(
        f"{path}, line {rows[i].line}: GCP {rows[i].observation.gcp!r} read in the header's CRS "
        f"{header.strip()!r} ({crs.name}) {seen} the images' GPS positions "
        f"(lat {mean[0]:.5f}°, lon {mean[1]:.5f}°; limit {max_distance_m / 1000:g} km): the CRS line "
        f"does not fit this flight (wrong zone or CRS). {_suggest_crs(crs, x, y, mean, max_distance_m)}"
    )


def _candidate_crs(lat: float, lon: float, first: str = "utm") -> list[tuple[str, pyproj.CRS]]:
    """The usual CRSs around a position: UTM, CGCS2000 3° and 6° Gauss–Krüger (±1 zone).

    ``first`` (``"utm"``, ``"gk3"`` or ``"gk6"``) puts that family first, so that of two
    equivalent CRSs (the 3° and 6° zones share every other central meridian) the one of
    the header's family is named.
    """
    families: dict[str, list[int]] = {"utm": [], "gk3": [], "gk6": []}
    zone = min(max(int((lon + 180.0) // 6) + 1, 1), 60)
    base = 32700 if lat < 0 else 32600
    families["utm"] = [base + z for z in (zone, zone - 1, zone + 1) if 1 <= z <= 60]
    if 73.5 <= lon <= 136.5:
        cm3 = 3 * math.ceil(lon / 3 - 0.5)
        for cm in (cm3, cm3 - 3, cm3 + 3):
            if 75 <= cm <= 135:
                families["gk3"] += [4534 + (cm - 75) // 3, 4513 + (cm - 75) // 3]
        n6 = int(lon // 6) + 1
        for n in (n6, n6 - 1, n6 + 1):
            if 13 <= n <= 23:
                families["gk6"] += [4502 + n - 13, 4491 + n - 13]
    order = [first, *(f for f in ("utm", "gk3", "gk6") if f != first)]
    out = []
    for c in dict.fromkeys(c for f in order for c in families[f]):
        crs = pyproj.CRS.from_epsg(c)
        out.append((f"EPSG:{c} ({crs.name})", crs))
    return out


def _family(crs: pyproj.CRS) -> str:
    name = str(crs.name)
    if "3-degree" in name:
        return "gk3"
    if "Gauss-Kruger" in name or "Gauss-Krüger" in name:
        return "gk6"
    return "utm"


def _suggest_crs(
    crs: pyproj.CRS, x: FloatArray, y: FloatArray, mean: tuple[float, float], max_distance_m: float
) -> str:
    """A sentence naming the CRS in which the coordinates do fall on the flight, if one does."""
    ref_lat = np.full(x.shape, mean[0])
    ref_lon = np.full(x.shape, mean[1])
    header_code = crs.to_epsg()
    fits: list[tuple[float, str, str]] = []
    for label, cand in _candidate_crs(*mean, first=_family(crs)):
        code = cand.to_epsg()
        if header_code is not None and code == header_code:
            continue
        d = float(np.median(_distance_m(*_unproject(cand, x, y), ref_lat, ref_lon)))
        if d <= max_distance_m:
            fits.append((d, f"EPSG:{code}", label))
    if fits:
        best = min(f[0] for f in fits)
        same = [f for f in fits if f[0] <= best + 10.0]  # equivalent CRSs, in family order
        also = f" (equivalently {', '.join(f[1] for f in same[1:])})" if len(same) > 1 else ""
        return f"Likely fix: the coordinates fit {same[0][2]}{also}: write {same[0][1]} on the first line."
    d = float(np.median(_distance_m(*_unproject(crs, y, x), ref_lat, ref_lon)))
    if d <= max_distance_m:
        return (
            "Likely fix: the coordinates fit the header's CRS with x and y swapped: write easting (x) first."
        )
    around = ", ".join(label for label, _ in _candidate_crs(*mean)[:1] + _cgcs_hint(*mean))
    return f"The images lie in {around}; check the CRS line and the coordinates' units and axis order."


def _cgcs_hint(lat: float, lon: float) -> list[tuple[str, pyproj.CRS]]:
    if not 73.5 <= lon <= 136.5:
        return []
    c = 4534 + (3 * math.ceil(lon / 3 - 0.5) - 75) // 3
    crs = pyproj.CRS.from_epsg(c)
    return [(f"EPSG:{c} ({crs.name})", crs)]


# ============================================================================ Metashape
_MARKER_ALIASES = {
    "marker": ("marker", "label", "marker_label", "name", "gcp", "point"),
    "image": ("image", "camera", "camera_label", "photo", "image_name", "filename", "file"),
    "x": ("x", "u", "x_px", "u_px", "im_x", "pixel_x"),
    "y": ("y", "v", "y_px", "v_px", "im_y", "pixel_y"),
}


def read_metashape_markers(path: str | Path, *, pixel_origin: PixelOrigin = "corner") -> list[GcpObservation]:
    """Read a Metashape marker-projection CSV.

    Parameters
    ----------
    path
        One projection per row. Accepted forms:

        * a header naming the columns, in any order, case-insensitive: the marker
          (``marker``, ``label``, ``name``), the image (``camera``, ``image``, ``photo``)
          and the pixel (``x``/``u``, ``y``/``v``) — e.g. ``label,camera,x,y``; other
          columns are ignored. The header may be a ``#`` comment line (``# marker,camera,x,y``),
          as Metashape's exports start with one;
        * no header: ``marker,image,x,y`` in that order.

        Comma, semicolon or tab separated; blank lines and other ``#`` lines are skipped.
    pixel_origin
        ``"corner"`` (Metashape: the centre of the top-left pixel is at (0.5, 0.5)) or
        ``"pixel_center"`` (0.5 is added).

    Returns
    -------
    list of GcpObservation
        In file order.

    Raises
    ------
    InputFileError
        The file cannot be read or holds no projections; a row lacks a field or holds a
        pixel that is not a finite, non-negative number; a marker is given twice in one
        image — with the line number.
    """
    p = Path(path)
    raw = numbered_lines(p, keep_comments=True)
    data = [(n, t) for n, t in raw if not t.lstrip().startswith("#")]
    if not data:
        raise InputFileError(p, "no marker projections in the file; expected rows marker,image,x,y")
    delimiter = sniff_delimiter(data[0][1])
    index = {"marker": 0, "image": 1, "x": 2, "y": 3}
    header_cols: list[str] = ["marker", "image", "x", "y"]
    start = 0
    comments = [
        (n, t.lstrip().lstrip("#").strip()) for n, t in raw if t.lstrip().startswith("#") and n < data[0][0]
    ]
    first = split_csv(data[0][1], delimiter)
    if len(first) >= 4 and not looks_numeric(first[2:4]):
        header_cols = [c.strip() for c in first]
        index = column_index(header_cols, _MARKER_ALIASES)
        start = 1
        missing = [k for k in ("marker", "image", "x", "y") if k not in index]
        if missing:
            raise InputFileError(
                p,
                f"the header {data[0][1].strip()!r} lacks column(s) for {', '.join(missing)}; "
                "name them e.g. label,camera,x,y",
                line=data[0][0],
            )
    elif comments:
        cols = [c.strip() for c in split_csv(comments[-1][1], delimiter)]
        found = column_index(cols, _MARKER_ALIASES)
        if all(k in found for k in index):
            header_cols, index = cols, found
    shift = 0.5 if pixel_origin == "pixel_center" else 0.0
    out: list[GcpObservation] = []
    seen: dict[tuple[str, str], int] = {}
    for line_no, text in data[start:]:
        cells = [c.strip() for c in split_csv(text, delimiter)]
        if len(cells) <= max(index.values()):
            raise InputFileError(
                p,
                f"expected {len(header_cols)} fields ({', '.join(header_cols)}), found {len(cells)}",
                line=line_no,
            )
        marker, image = cells[index["marker"]], cells[index["image"]]
        if not marker or not image:
            raise InputFileError(p, "empty marker or image name", line=line_no)
        u = parse_number(p, line_no, header_cols[index["x"]], cells[index["x"]]) + shift
        v = parse_number(p, line_no, header_cols[index["y"]], cells[index["y"]]) + shift
        if u < 0 or v < 0:
            raise InputFileError(
                p, f"pixel ({u}, {v}) is negative: it lies outside image {image!r}", line=line_no
            )
        if (marker, image) in seen:
            raise InputFileError(
                p,
                f"marker {marker!r} is given twice in image {image!r} "
                f"(also line {seen[marker, image]}); keep one",
                line=line_no,
            )
        seen[marker, image] = line_no
        out.append(GcpObservation(marker, image, u, v))
    if not out:
        raise InputFileError(p, "no marker projections after the header")
    return out


# ============================================================================ ArUco detection
def detect_markers(
    image: str | Path | ArrayLike,
    *,
    names: Mapping[int, str],
    dictionary: int = cv2.aruco.DICT_4X4_50,
    image_name: str | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
) -> list[GcpObservation]:
    """Find coded GCP targets in an image and return their centres.

    Parameters
    ----------
    image
        An image file (JPEG, PNG, TIFF) or an array, (h, w) grey or (h, w, 3) RGB, uint8.
    names
        GCP name of each marker id; markers with other ids are ignored.
    dictionary
        OpenCV predefined ArUco dictionary (the twin's boards use ``DICT_4X4_50``).
    image_name
        Name for the observations; by default the file's name (required for arrays).
    max_pixels
        Larger images are refused before decoding (JPEG and PNG sizes are read from the
        header).

    Returns
    -------
    list of GcpObservation
        One per marker id found exactly once (an id found twice is ambiguous and left out),
        by id. The position is where the diagonals of the four sub-pixel refined corners
        cross — the image of the square's centre, exact for a plane under a pinhole and
        within a small fraction of a pixel under mild lens distortion — in the corner
        convention (OpenCV's corners + 0.5).

    Raises
    ------
    InputFileError
        The file cannot be read or decoded, or is larger than ``max_pixels``.
    """
    if isinstance(image, (str, Path)):
        path = Path(image)
        grey = _load_grey(path, max_pixels)
        name = image_name or path.name
    else:
        if image_name is None:
            raise ValueError("detect_markers needs image_name for an array")
        grey = _as_grey(np.asarray(image))
        name = image_name
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 100
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(grey)
    if ids is None:
        return []
    found: dict[int, list[FloatArray]] = {}
    for c, i in zip(corners, ids.ravel().tolist(), strict=True):
        found.setdefault(int(i), []).append(np.asarray(c, dtype=np.float64).reshape(4, 2) + 0.5)
    out = []
    for marker_id in sorted(found):
        if marker_id not in names or len(found[marker_id]) != 1:
            continue
        centre = _diagonal_crossing(found[marker_id][0])
        if centre is not None:
            out.append(GcpObservation(names[marker_id], name, float(centre[0]), float(centre[1])))
    return out


def detect_in_folder(
    paths: str | Path | Iterable[str | Path],
    *,
    names: Mapping[int, str],
    dictionary: int = cv2.aruco.DICT_4X4_50,
    max_pixels: int = DEFAULT_MAX_PIXELS,
) -> tuple[list[GcpObservation], list[Skipped]]:
    """Detect GCP markers in many images; an unreadable image never stops the batch.

    Parameters
    ----------
    paths
        A folder (its images ending in .jpg/.jpeg/.png/.tif/.tiff, any case, in name
        order, not recursive) or the image files themselves.
    names, dictionary, max_pixels
        As for :func:`detect_markers`.

    Returns
    -------
    observations, skipped
        Every marker found, and each image that could not be read, with why.
    """
    if isinstance(paths, (str, Path)) and Path(paths).is_dir():
        root = Path(paths)
        files: Sequence[Path] = sorted(
            (e for e in root.iterdir() if e.suffix.lower() in IMAGE_SUFFIXES and e.is_file()),
            key=lambda e: e.name,
        )
    elif isinstance(paths, (str, Path)):
        files = [Path(paths)]
    else:
        files = [Path(x) for x in paths]
    observations: list[GcpObservation] = []
    skipped: list[Skipped] = []
    for k, f in enumerate(files):
        try:
            observations += detect_markers(f, names=names, dictionary=dictionary, max_pixels=max_pixels)
        except DamwatchError as exc:
            skipped.append(Skipped(str(f), str(exc)))
        advance("gcp targets", k + 1, len(files))
    return observations, skipped


def _diagonal_crossing(c: FloatArray) -> FloatArray | None:
    """Where the diagonals c0–c2 and c1–c3 of a quadrilateral (4, 2) cross."""
    d1, d2 = c[2] - c[0], c[3] - c[1]
    a = np.column_stack([d1, -d2])
    if abs(float(np.linalg.det(a))) < 1e-9:
        return None
    s, _ = np.linalg.solve(a, c[1] - c[0])
    return np.asarray(c[0] + s * d1, dtype=np.float64)


def _image_size(data: bytes, path: Path) -> tuple[int, int] | None:
    if data[:2] == b"\xff\xd8":
        layout = jpeg_layout(data, path)
        return layout.width, layout.height
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return None


def _load_grey(path: Path, max_pixels: int) -> NDArray[np.uint8]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(path, f"cannot read the image: {exc.strerror or exc}") from None
    size = _image_size(data, path)
    if size is not None and size[0] * size[1] > max_pixels:
        raise InputFileError(
            path, f"image of {size[0]}×{size[1]} pixels exceeds the {max_pixels} pixels allowed; resize it"
        )
    grey = cv2.imdecode(
        np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION
    )
    if grey is None:
        raise InputFileError(path, "cannot decode the image (not a JPEG/PNG/TIFF, or corrupt)")
    if grey.shape[0] * grey.shape[1] > max_pixels:
        raise InputFileError(
            path, f"image of {grey.shape[1]}×{grey.shape[0]} pixels exceeds {max_pixels} pixels"
        )
    return _as_grey(grey)


def _as_grey(a: NDArray[np.generic]) -> NDArray[np.uint8]:
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = cv2.cvtColor(np.ascontiguousarray(a[:, :, :3]), cv2.COLOR_RGB2GRAY)
    if a.ndim != 2:
        raise ValueError(f"image must be (h, w) or (h, w, 3), got shape {a.shape}")
    if a.dtype != np.uint8:
        f = np.asarray(a, dtype=np.float64)
        lo, hi = float(f.min(initial=0.0)), float(f.max(initial=0.0))
        a = np.round((f - lo) * (255.0 / (hi - lo)) if hi > lo else f * 0.0).astype(np.uint8)
    return np.ascontiguousarray(a, dtype=np.uint8)
