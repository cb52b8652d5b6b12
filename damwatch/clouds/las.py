"""LAS and LAZ point clouds: the header checked here first, then laspy (LAZ in a child process).

:func:`read_las_header` unpacks the public header block of LAS 1.0–1.4 itself and checks
it against the file's size before laspy reads a byte of it: the signature ``LASF``,
version 1.0–1.4, the header size (at least the version's 227/235/375 bytes) and the
offset to the point data within the file, the VLRs (each of at least 54 bytes) between
the two, the point data format (0–10) and a record length at least that format's size,
finite positive scales, finite offsets and bounds, and the point count (LAS 1.4's 64-bit
count; a legacy count that is neither 0 nor equal is refused):

* uncompressed LAS: ``count × record length`` must fit in the bytes after the offset
  ("truncated: …");
* LAZ (point format id with bit 7 or 6 set, and the ``laszip encoded`` VLR): at most
  :data:`LAZ_POINTS_PER_BYTE_MAX` points per byte of point data.

:func:`read_las` then reads the points with laspy in chunks (thinning each by voxel as
it goes, see :func:`damwatch.clouds.io.read_cloud`): an uncompressed LAS in this
process; a LAZ in a child Python process (:mod:`damwatch.clouds._laz_child`), because
a damaged LAZ can make the ``lazrs`` decoder raise, panic or abort the whole process.
The child hands back float64 arrays through ``.npy`` files; an exception there becomes
"the LAZ data cannot be decoded (…)", a child killed by a signal "the LAZ decoder
crashed (signal N) …". Either way a point outside the header's bounds by more than
:data:`BOUNDS_TOLERANCE_STEPS` scale steps, or fewer points than the header counts, is
refused.
"""

from __future__ import annotations

import importlib.util
import json
import math
import signal
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds._tables import check_body_size, quote
from damwatch.clouds.voxel import voxel_subsample
from damwatch.errors import InputFileError

__all__ = [
    "BOUNDS_TOLERANCE_STEPS",
    "LAZ_POINTS_PER_BYTE_MAX",
    "LasHeaderInfo",
    "read_las",
    "read_las_header",
    "read_points_chunked",
]

FloatArray = NDArray[np.float64]

LAZ_POINTS_PER_BYTE_MAX = 1000
"""Most points a LAZ may declare per byte of point data (1 M identical points compress to
about 150 per byte; real scans to under 1)."""
BOUNDS_TOLERANCE_STEPS = 3
"""Scale steps a coordinate may lie outside the header's min/max."""
LAZ_TIMEOUT_S = 60.0
LAZ_TIMEOUT_S_PER_MB = 20.0
"""The child decoder's time limit: this much plus so much per MB of file."""

_HEADER_SIZES = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}
_RECORD_SIZES = (20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67)
_VLR_HEADER_BYTES = 54
_LASZIP_USER_ID = b"laszip encoded"
_LASZIP_RECORD_ID = 22204


@dataclass(frozen=True)
class LasHeaderInfo:
    """The fields of a LAS/LAZ public header that :func:`read_las` relies on.

    Attributes
    ----------
    version
        (major, minor), e.g. ``(1, 4)``.
    header_size
        Bytes of the public header block.
    offset_to_points
        Byte offset of the first point record.
    n_vlrs
        Variable length records between the header and the points.
    point_format
        Point data format, 0–10 (the compression bits cleared).
    record_length
        Bytes per point record (uncompressed).
    point_count
        Points in the file.
    scales, offsets
        Per axis X, Y, Z: coordinate = integer × scale + offset, metres.
    mins, maxs
        Per axis X, Y, Z, the bounds of the points as the header states them, metres.
    compressed
        Whether the points are LAZ-compressed.
    file_size
        Bytes of the file.
    """

    version: tuple[int, int]
    header_size: int
    offset_to_points: int
    n_vlrs: int
    point_format: int
    record_length: int
    point_count: int
    scales: tuple[float, float, float]
    offsets: tuple[float, float, float]
    mins: tuple[float, float, float]
    maxs: tuple[float, float, float]
    compressed: bool
    file_size: int


def read_las_header(src: Path) -> LasHeaderInfo:
    """Unpack and check a LAS/LAZ public header (and the VLR headers) against the file.

    Raises
    ------
    InputFileError
        If the file is not LAS, too short for its header, or a header field is out of
        range or inconsistent with the file's size (see the module).
    """
    try:
        size = src.stat().st_size
        with src.open("rb") as fh:
            head = fh.read(375)
    except OSError as exc:
        raise InputFileError(src, f"cannot be opened ({exc.strerror}); check its permissions") from exc
    if head[:4] != b"LASF":
        raise InputFileError(
            src, "cannot read as LAS/LAZ: it does not start with 'LASF' (not a LAS file); export it again"
        )
    if len(head) < 227:
        raise InputFileError(
            src, f"truncated: a LAS header needs at least 227 bytes but the file has only {len(head)}"
        )
    major, minor = head[24], head[25]
    if major != 1 or minor not in _HEADER_SIZES:
        raise InputFileError(src, f"LAS version {major}.{minor} is not one damwatch reads (1.0–1.4)")
    (header_size, offset, n_vlrs, raw_format, record_length, legacy_count) = struct.unpack_from(
        "<HIIBHI", head, 94
    )
    scales = struct.unpack_from("<3d", head, 131)
    offsets = struct.unpack_from("<3d", head, 155)
    max_x, min_x, max_y, min_y, max_z, min_z = struct.unpack_from("<6d", head, 179)
    need = _HEADER_SIZES[minor]
    if header_size < need:
        raise InputFileError(src, f"the header size {header_size} is below LAS 1.{minor}'s {need} bytes")
    if len(head) < need:
        raise InputFileError(
            src, f"truncated: a LAS 1.{minor} header needs {need} bytes but the file has only {len(head)}"
        )
    if header_size > size:
        raise InputFileError(
            src, f"truncated: the header size is {header_size} bytes but the file has {size}"
        )
    if not header_size <= offset <= size:
        raise InputFileError(
            src,
            f"the offset to the point data ({offset}) lies outside the file (header {header_size} "
            f"bytes, file {size} bytes); the header is damaged",
        )
    if n_vlrs * _VLR_HEADER_BYTES > offset - header_size:
        raise InputFileError(
            src,
            f"the header declares {n_vlrs} VLRs (at least {n_vlrs * _VLR_HEADER_BYTES} bytes) but only "
            f"{offset - header_size} bytes lie between the header and the points; the header is damaged",
        )
    point_count = legacy_count
    if minor >= 4:
        (point_count,) = struct.unpack_from("<Q", head, 247)
        if legacy_count not in (0, point_count):
            raise InputFileError(
                src,
                f"the header's point counts disagree (legacy {legacy_count}, 64-bit {point_count}); "
                "the header is damaged",
            )
    point_format = raw_format & 0x3F
    compressed_bits = bool(raw_format & 0xC0)
    if point_format >= len(_RECORD_SIZES):
        raise InputFileError(src, f"point data format {point_format} is not one of LAS 1.4's 0–10")
    if record_length < _RECORD_SIZES[point_format]:
        raise InputFileError(
            src,
            f"the point record length {record_length} is below point format {point_format}'s "
            f"{_RECORD_SIZES[point_format]} bytes; the header is damaged",
        )
    for axis, s, o in zip("XYZ", scales, offsets, strict=True):
        if not (math.isfinite(s) and s > 0):
            raise InputFileError(
                src, f"the {axis} scale factor {s} is not a positive number; the header is damaged"
            )
        if not math.isfinite(o):
            raise InputFileError(src, f"the {axis} offset {o} is not finite; the header is damaged")
    mins, maxs = (min_x, min_y, min_z), (max_x, max_y, max_z)
    if not all(math.isfinite(v) for v in mins + maxs):
        raise InputFileError(src, "the header's min/max bounds are not finite; the header is damaged")
    has_laszip = _check_vlrs(src, header_size, offset, n_vlrs)
    if compressed_bits != has_laszip:
        raise InputFileError(
            src,
            "the header's point format marks the points as LAZ-compressed but there is no laszip VLR"
            if compressed_bits
            else f"the file has a laszip VLR but its point format id ({raw_format}) does not mark "
            "compressed points",
        )
    available = size - offset
    if compressed_bits:
        if point_count > LAZ_POINTS_PER_BYTE_MAX * max(available, 1):
            raise InputFileError(
                src,
                f"the header declares {point_count} points but only {available} bytes of compressed "
                f"points follow (at byte offset {offset}); the file is truncated or the header damaged",
            )
    else:
        check_body_size(
            src,
            count=point_count,
            record_bytes=record_length,
            available=available,
            offset=offset,
            noun="points",
        )
        _check_no_surplus(src, head, minor, offset + point_count * record_length, record_length, point_count)
    return LasHeaderInfo(
        version=(major, minor),
        header_size=header_size,
        offset_to_points=offset,
        n_vlrs=n_vlrs,
        point_format=point_format,
        record_length=record_length,
        point_count=point_count,
        scales=(scales[0], scales[1], scales[2]),
        offsets=(offsets[0], offsets[1], offsets[2]),
        mins=mins,
        maxs=maxs,
        compressed=compressed_bits,
        file_size=size,
    )


def _check_no_surplus(src: Path, head: bytes, minor: int, end: int, record_length: int, count: int) -> None:
    """Refuse whole point records' worth of bytes after the points the header counts.

    The points end at the EVLRs (LAS 1.4), at internal waveform data (1.3+, global
    encoding bit 1) or at the end of the file; a record's worth of bytes or more before
    that means the point count (or the offset) was damaged.
    """
    size = src.stat().st_size
    limits = [size]
    (encoding,) = struct.unpack_from("<H", head, 6)
    if minor >= 3 and encoding & 0x2:
        (waveform,) = struct.unpack_from("<Q", head, 227)
        if end <= waveform <= size:
            limits.append(waveform)
    if minor >= 4:
        start_evlr, n_evlrs = struct.unpack_from("<QI", head, 235)
        if n_evlrs and end <= start_evlr <= size:
            limits.append(start_evlr)
    surplus = min(limits) - end
    if surplus >= record_length:
        raise InputFileError(
            src,
            f"the file holds {surplus} bytes after the {count} points the header declares (room for "
            f"{surplus // record_length} more); the point count or the offset to the points is damaged",
        )


def _check_vlrs(src: Path, header_size: int, offset: int, n_vlrs: int) -> bool:
    """Walk the VLR headers; whether one is the laszip VLR. Each must end by ``offset``."""
    has_laszip = False
    pos = header_size
    with src.open("rb") as fh:
        for k in range(n_vlrs):
            fh.seek(pos)
            vlr = fh.read(_VLR_HEADER_BYTES)
            if pos + _VLR_HEADER_BYTES > offset or len(vlr) < _VLR_HEADER_BYTES:
                raise InputFileError(
                    src, f"VLR {k + 1} of {n_vlrs} runs into the point data; the file is damaged"
                )
            user_id, record_id, length = struct.unpack_from("<16sHH", vlr, 2)
            end = pos + _VLR_HEADER_BYTES + length
            if end > offset:
                raise InputFileError(
                    src,
                    f"VLR {k + 1} of {n_vlrs} ({length} bytes at byte offset {pos}) runs into the point "
                    f"data at {offset}; the file is damaged",
                )
            if user_id.split(b"\0")[0] == _LASZIP_USER_ID and record_id == _LASZIP_RECORD_ID:
                has_laszip = True
            pos = end
    return has_laszip


def read_points_chunked(
    src: Path, info: LasHeaderInfo, voxel_m: float | None, chunk_points: int
) -> tuple[FloatArray, NDArray[np.uint8], int]:
    """Read the points with laspy, ``chunk_points`` at a time, each chunk voxel-thinned.

    Parameters
    ----------
    src
        The file (its header checked by :func:`read_las_header`, giving ``info``).
    info
        Its header.
    voxel_m
        Voxel side, metres, or None for every point (see
        :func:`damwatch.clouds.voxel.voxel_subsample`).
    chunk_points
        Points per chunk.

    Returns
    -------
    points
        Shape (n, 3), float64, metres.
    colours
        Shape (n, 3), uint8 (the top byte of LAS's 16-bit RGB), or (0, 3).
    n_read
        Points in the file.

    Raises
    ------
    InputFileError
        If fewer points than the header counts come out, or a point lies outside the
        header's bounds. laspy's own exceptions pass through (the callers wrap them).
    """
    import laspy

    parts: list[FloatArray] = []
    colour_parts: list[NDArray[np.uint8]] = []
    n_read = 0
    with laspy.open(str(src), read_evlrs=False) as reader:
        has_rgb = "red" in reader.header.point_format.dimension_names
        for chunk in reader.chunk_iterator(max(int(chunk_points), 1)):
            xyz = np.column_stack([np.asarray(chunk.x), np.asarray(chunk.y), np.asarray(chunk.z)])
            xyz = xyz.astype(np.float64)
            _check_bounds(src, info, xyz, n_read)
            n_read += len(xyz)
            rgb = (
                (np.column_stack([chunk.red, chunk.green, chunk.blue]) >> 8).astype(np.uint8)
                if has_rgb
                else np.zeros((0, 3), dtype=np.uint8)
            )
            if voxel_m is not None and len(xyz):
                keep = voxel_subsample(xyz, voxel_m)
                xyz = xyz[keep]
                rgb = rgb[keep] if has_rgb else rgb
            parts.append(xyz)
            colour_parts.append(rgb)
            if n_read >= info.point_count:
                break
    if n_read != info.point_count:
        raise InputFileError(
            src,
            f"truncated: only {n_read} of the {info.point_count} points the header declares could be read",
        )
    points = np.concatenate(parts) if parts else np.zeros((0, 3))
    colours = np.concatenate(colour_parts) if colour_parts else np.zeros((0, 3), dtype=np.uint8)
    colours = colours.reshape(-1, 3)
    if voxel_m is not None and len(parts) > 1:  # a voxel met in two chunks keeps its first point
        keep = voxel_subsample(points, voxel_m)
        points = points[keep]
        colours = colours[keep] if len(colours) else colours
    return points.reshape(-1, 3), colours, n_read


def _check_bounds(src: Path, info: LasHeaderInfo, xyz: FloatArray, first_index: int) -> None:
    """Refuse a point outside the header's min/max (unless the header leaves them all 0)."""
    if len(xyz) == 0 or not any(info.mins + info.maxs):
        return
    tol = BOUNDS_TOLERANCE_STEPS * np.asarray(info.scales)
    lo, hi = np.asarray(info.mins) - tol, np.asarray(info.maxs) + tol
    outside = np.any((xyz < lo) | (xyz > hi) | ~np.isfinite(xyz), axis=1)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        p = xyz[k]
        raise InputFileError(
            src,
            f"point {first_index + k} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) lies outside the header's bounds "
            f"X {info.mins[0]:.3f}…{info.maxs[0]:.3f}, Y {info.mins[1]:.3f}…{info.maxs[1]:.3f}, "
            f"Z {info.mins[2]:.3f}…{info.maxs[2]:.3f} ({int(outside.sum())} such in this chunk); "
            "the file is damaged",
        )


def read_las(
    src: Path, voxel_m: float | None, chunk_points: int, *, crash_child_for_test: bool = False
) -> tuple[FloatArray, NDArray[np.uint8], int]:
    """Read a LAS or LAZ file: header checked here, LAS in-process, LAZ in a child process.

    Parameters
    ----------
    src
        The file.
    voxel_m
        Voxel side, metres, or None (see :func:`read_points_chunked`).
    chunk_points
        Points read at a time.
    crash_child_for_test
        Test hook only: the LAZ child aborts (``os.abort()``) before decoding, so that a
        test can check how a decoder killed by a signal is reported.

    Returns
    -------
    tuple
        ``(points, colours, n_read)`` as :func:`read_points_chunked` returns them.

    Raises
    ------
    InputFileError
        For any damaged or unreadable file: the header checks, laspy's or lazrs's errors,
        a crashed decoder, points outside the header's bounds or too few points.
    """
    info = read_las_header(src)
    if info.compressed:
        return _read_laz_in_child(src, voxel_m, chunk_points, crash_child_for_test)
    try:
        return read_points_chunked(src, info, voxel_m, chunk_points)
    except InputFileError:
        raise
    except MemoryError:
        raise InputFileError(src, "cannot be read (out of memory); give a thinned cloud") from None
    except Exception as exc:
        raise InputFileError(src, f"cannot be read as LAS ({one_line(exc)}); the file is damaged") from exc


def one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception on one line, at most 200 characters."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text[:200] + ("…" if len(text) > 200 else "")


_CHILD_CODE = (
    "import sys; sys.path.insert(0, sys.argv[1]); "
    "from damwatch.clouds._laz_child import main; sys.exit(main(sys.argv[2:]))"
)


def _read_laz_in_child(
    src: Path, voxel_m: float | None, chunk_points: int, crash: bool
) -> tuple[FloatArray, NDArray[np.uint8], int]:
    if importlib.util.find_spec("lazrs") is None:
        raise InputFileError(src, "LAZ needs the lazrs backend (pip install lazrs); or give LAS")
    root = str(Path(__file__).resolve().parents[2])
    timeout = LAZ_TIMEOUT_S + LAZ_TIMEOUT_S_PER_MB * src.stat().st_size / 1e6
    with tempfile.TemporaryDirectory(prefix="damwatch-laz-") as tmp:
        args = [str(src), tmp, "none" if voxel_m is None else repr(float(voxel_m)), str(int(chunk_points))]
        if crash:
            args.append("--abort-for-test")
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _CHILD_CODE, root, *args],
                stdin=subprocess.DEVNULL,
                capture_output=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired:
            raise InputFileError(
                src, f"the LAZ decoder did not finish within {timeout:.0f} s; the file is damaged"
            ) from None
        except OSError as exc:
            raise InputFileError(src, f"cannot start the LAZ decoder ({one_line(exc)})") from exc
        if proc.returncode < 0:
            number = -proc.returncode
            try:
                name = f", {signal.Signals(number).name}"
            except ValueError:
                name = ""
            raise InputFileError(
                src,
                f"the LAZ decoder crashed (signal {number}{name}) on this file{_last_line(proc.stderr)}; "
                "it is damaged",
            )
        result_path = Path(tmp) / "result.json"
        try:
            result = json.loads(result_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise InputFileError(
                src,
                f"the LAZ decoder failed (exit status {proc.returncode}){_last_line(proc.stderr)}; "
                "the file is damaged",
            ) from None
        error = result.get("error")
        if error is not None:
            if error.get("kind") == "input":
                raise InputFileError(src, str(error.get("message")))
            raise InputFileError(
                src, f"the LAZ data cannot be decoded ({error.get('message')}); the file is damaged"
            )
        points = np.load(Path(tmp) / "points.npy", allow_pickle=False)
        colours = np.load(Path(tmp) / "colours.npy", allow_pickle=False)
    return (
        np.asarray(points, dtype=np.float64).reshape(-1, 3),
        np.asarray(colours, dtype=np.uint8).reshape(-1, 3),
        int(result["n_read"]),
    )


def _last_line(stderr: bytes) -> str:
    lines = [ln for ln in stderr.decode("utf-8", errors="replace").splitlines() if ln.strip()]
    return f" ({quote(lines[-1].strip(), limit=160)})" if lines else ""
