"""Point clouds in and out: PLY, PCD, XYZ/CSV, LAS and LAZ; the distance-coloured PLY.

Every reader returns a :class:`Cloud` of float64 coordinates, metres, in whatever frame
the file holds: this module does not move points between frames. What frame a file is
in is stated by whoever hands it over (the sfm flow's ``cloud_local.ply`` and the twin's
``scan/scan.{ply,las}`` are in the dam's local frame); :func:`damwatch.compare.prepare.check_same_frame`
refuses two clouds whose centroids lie kilometres apart.

Formats
-------
Every reader is damwatch's own (numpy and the standard library; laspy for LAS/LAZ) and
checks a file's header against its size before allocating anything, so that a damaged
or hostile file is refused with an :class:`~damwatch.errors.InputFileError` (one line,
naming the file and what is wrong) and never crashes the process or comes back with
made-up points:

* ``.ply`` (without faces): :mod:`damwatch.clouds.ply`, ascii and binary (both byte
  orders); ``x y z`` float or double, read as stored into float64; colours where present.
* ``.pcd``: :mod:`damwatch.clouds.pcd`, ``DATA ascii``, ``binary`` and
  ``binary_compressed`` (LZF, :mod:`damwatch.clouds.lzf`); colours from ``rgb``.
* ``.xyz``, ``.xyzn``, ``.xyzrgb``, ``.pts``, ``.csv``, ``.txt``:
  :mod:`damwatch.clouds.text`, delimited text (comma, semicolon, tab or blanks), the
  first three numeric columns are X, Y, Z read as float64; a first line that is not
  numbers is a header (a ``.pts`` count line is checked); colours of ``.xyzrgb`` and
  ``.pts``.
* ``.las``, ``.laz``: :mod:`damwatch.clouds.las`, the public header and VLRs checked
  first, then laspy (LAZ through the ``lazrs`` backend, decoded in a child process so
  that a decoder crash is an error, not the end of the run), read in chunks of
  :data:`LAS_CHUNK_POINTS`; with ``voxel_m`` each chunk is thinned as it is read (one
  point per voxel, the first met), and once more over the thinned chunks, so a large
  file is never held whole at full density. Points outside the header's bounds are
  refused.

open3d is not used to read files here (it crashed on some damaged files and silently
zero-filled truncated ones); it still writes them in the tests and computes normals and
neighbours elsewhere.

A non-finite coordinate is an error naming the file and the first bad point: a cloud
with NaNs is a broken export, not something to guess around.

The coloured PLY
----------------
:func:`write_scalar_ply` writes a binary little-endian PLY with ``x y z`` (double),
``red green blue`` (uchar) and one ``float`` vertex property per scalar field (e.g.
``c2c_m``, ``signed_m``, ``m3c2_m``, ``lod_m``, ``region``). CloudCompare opens every
extra vertex property of a PLY as a scalar field (it asks which to show first).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds.las import one_line, read_las
from damwatch.clouds.pcd import read_pcd
from damwatch.clouds.ply import read_ply, read_ply_header
from damwatch.clouds.text import read_text
from damwatch.clouds.voxel import voxel_subsample
from damwatch.errors import DamwatchError, InputFileError

__all__ = [
    "CLOUD_SUFFIXES",
    "LAS_CHUNK_POINTS",
    "LAS_SUFFIXES",
    "PLY_PCD_XYZ_SUFFIXES",
    "TEXT_SUFFIXES",
    "Cloud",
    "diverging_colours",
    "ply_face_count",
    "read_cloud",
    "read_points",
    "voxel_subsample",
    "write_cloud",
    "write_scalar_ply",
]

FloatArray = NDArray[np.float64]

PLY_PCD_XYZ_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
"""PLY, PCD and the XYZ-like text types (a ``.ply`` with faces is a mesh, not read here)."""
LAS_SUFFIXES = (".las", ".laz")
"""Point-cloud files read with laspy (LAZ through the ``lazrs`` backend)."""
TEXT_SUFFIXES = (".csv", ".txt")
"""Delimited text, X, Y, Z in the first three numeric columns."""
CLOUD_SUFFIXES = PLY_PCD_XYZ_SUFFIXES + TEXT_SUFFIXES + LAS_SUFFIXES
"""Every point-cloud file type :func:`read_cloud` reads."""

LAS_CHUNK_POINTS = 2_000_000
"""Points read from a LAS/LAZ file at a time."""


@dataclass(frozen=True, eq=False)
class Cloud:
    """Points read from a file.

    Attributes
    ----------
    points_m
        Coordinates, shape (n, 3), float64, metres, in the file's own frame.
    colours
        RGB, shape (n, 3), uint8, or shape (0, 3) where the file has none.
    source
        The file (or a label) the points came from.
    n_read
        Points in the file, before any voxel thinning.
    """

    points_m: FloatArray
    colours: NDArray[np.uint8]
    source: str
    n_read: int

    def __len__(self) -> int:
        return int(self.points_m.shape[0])


def read_points(path: str | Path, *, voxel_m: float | None = None) -> FloatArray:
    """The coordinates of :func:`read_cloud`, shape (n, 3), metres."""
    return read_cloud(path, voxel_m=voxel_m).points_m


def read_cloud(path: str | Path, *, voxel_m: float | None = None) -> Cloud:
    """Read a point cloud file (see the module for the formats).

    Parameters
    ----------
    path
        The file.
    voxel_m
        Keep one point per cube of this side, metres (the first met in the file); ``None``
        keeps every point.

    Returns
    -------
    Cloud

    Raises
    ------
    InputFileError
        If the file is missing, of an unknown type, unreadable, damaged (its header does
        not fit its body, a value is not a number, …), holds no points, or holds a
        non-finite coordinate (the message names the first). No other exception leaves
        this function, whatever the file's bytes.
    """
    src = Path(path)
    if voxel_m is not None and not (math.isfinite(voxel_m) and voxel_m > 0):
        raise InputFileError(src, f"voxel size {voxel_m} must be a positive number of metres")
    try:
        return _read_cloud(src, voxel_m)
    except InputFileError:
        raise
    except MemoryError:
        raise InputFileError(src, "cannot be read (out of memory); give a thinned cloud") from None
    except Exception as exc:  # a reader's bug or an unforeseen damage: still one line, naming the file
        raise InputFileError(src, f"cannot be read ({one_line(exc)}); the file may be damaged") from exc


def _read_cloud(src: Path, voxel_m: float | None) -> Cloud:
    if not src.is_file():
        raise InputFileError(
            src, f"no such file; give a point cloud ({', '.join(CLOUD_SUFFIXES)}) in the dam's frame"
        )
    suffix = src.suffix.lower()
    colours = np.zeros((0, 3), dtype=np.uint8)
    if suffix in LAS_SUFFIXES:
        points, colours, n_read = read_las(src, voxel_m, LAS_CHUNK_POINTS)
    elif suffix == ".ply":
        points, colours = read_ply(src)
    elif suffix == ".pcd":
        points, colours = read_pcd(src)
    elif suffix in PLY_PCD_XYZ_SUFFIXES + TEXT_SUFFIXES:
        points, colours = read_text(src)
    else:
        raise InputFileError(
            src, f"unknown point-cloud type '{src.suffix}'; give one of {', '.join(CLOUD_SUFFIXES)}"
        )
    if suffix not in LAS_SUFFIXES:
        n_read = len(points)
    if len(points) == 0:
        raise InputFileError(src, "the file holds no points; export the cloud again")
    _check_finite(points, src)
    if len(colours) != len(points):
        colours = np.zeros((0, 3), dtype=np.uint8)
    if voxel_m is not None and suffix not in LAS_SUFFIXES:
        keep = voxel_subsample(points, voxel_m)
        points = points[keep]
        colours = colours[keep] if len(colours) else colours
    return Cloud(np.ascontiguousarray(points, dtype=np.float64), colours, str(src), n_read)


def _check_finite(points: FloatArray, src: Path) -> None:
    bad = ~np.all(np.isfinite(points), axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputFileError(
            src,
            f"{int(bad.sum())} point(s) have a non-finite coordinate (NaN or inf), the first is "
            f"point {k} {points[k].tolist()}; remove them from the export",
        )


def ply_face_count(path: Path) -> int:
    """Number of faces a PLY's header declares (0 for a point cloud).

    Raises
    ------
    InputFileError
        If the file does not start like a PLY or its header is malformed (see
        :func:`damwatch.clouds.ply.read_ply_header`).
    """
    return read_ply_header(Path(path)).count("face")


def diverging_colours(values: FloatArray, limit: float) -> NDArray[np.uint8]:
    """Blue (−limit) … white (0) … red (+limit) RGB of each value, shape (n, 3); grey for NaN."""
    v = np.asarray(values, dtype=np.float64)
    t = np.clip(np.nan_to_num(v, nan=0.0) / max(limit, 1e-12), -1.0, 1.0)
    red = np.where(t > 0, 1.0, 1.0 + t)
    blue = np.where(t < 0, 1.0, 1.0 - t)
    green = 1.0 - np.abs(t)
    rgb = np.column_stack([red, green, blue])
    rgb[~np.isfinite(v)] = 0.6
    return np.asarray(np.rint(255.0 * rgb), dtype=np.uint8)


def write_scalar_ply(
    path: str | Path,
    points_m: FloatArray,
    fields: Mapping[str, FloatArray],
    *,
    colours: NDArray[np.uint8] | None = None,
    comment: str = "",
) -> Path:
    """Write a binary PLY with per-point scalar fields that CloudCompare opens.

    Parameters
    ----------
    path
        Output file; its folder is created.
    points_m
        Coordinates, shape (n, 3), metres (stored as double).
    fields
        Name → values, each shape (n,), stored as ``float`` vertex properties (NaN kept).
        Names must be letters, digits and ``_``.
    colours
        RGB, shape (n, 3), uint8; ``None`` for none.
    comment
        One line written as a PLY comment (e.g. the frame); ASCII (others become ``?``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        If a field's length differs from the points', or a name is not a plain identifier.
    """
    out = Path(path)
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    dtype: list[tuple[str, str]] = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if colours is not None:
        dtype += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    for name, values in fields.items():
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise ValueError(f"scalar field name '{name}' must be letters, digits and '_'")
        if np.asarray(values).shape != (n,):
            raise ValueError(f"scalar field '{name}' has shape {np.asarray(values).shape}, need ({n},)")
        dtype.append((name, "<f4"))
    data = np.empty(n, dtype=dtype)
    data["x"], data["y"], data["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colours is not None:
        c = np.asarray(colours, dtype=np.uint8).reshape(-1, 3)
        data["red"], data["green"], data["blue"] = c[:, 0], c[:, 1], c[:, 2]
    for name, values in fields.items():
        data[name] = np.asarray(values, dtype=np.float32)
    header = ["ply", "format binary_little_endian 1.0"]
    if comment:
        text = comment.splitlines()[0].replace("→", "->")
        header.append(f"comment {text.encode('ascii', 'replace').decode('ascii')}")
    header.append(f"element vertex {n}")
    kinds = {"<f8": "double", "u1": "uchar", "<f4": "float"}
    header += [f"property {kinds[t]} {name}" for name, t in dtype]
    header.append("end_header")
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(data.tobytes())
    return out


def write_cloud(points_m: FloatArray, colours: NDArray[np.uint8], path: Path) -> Path:
    """Write a coloured point cloud as a binary PLY (:func:`write_scalar_ply` without fields).

    Parameters
    ----------
    points_m
        ``(n, 3)`` coordinates, metres, in whatever frame the caller names in the file's name.
    colours
        ``(n, 3)`` RGB, 0–255, or empty for none.
    path
        Output file; its folder is created.

    Raises
    ------
    DamwatchError
        The file cannot be written.
    """
    try:
        return write_scalar_ply(path, points_m, {}, colours=colours if len(colours) else None)
    except OSError as exc:
        raise DamwatchError(
            f"{path}: the cloud could not be written ({exc.strerror or exc}); is the folder writable?"
        ) from None
