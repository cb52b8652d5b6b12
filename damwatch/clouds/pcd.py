"""PCD point clouds (PCL's format, v0.5–0.7), read with numpy: the header parsed and
checked here, the body checked against it.

Header lines (``#`` lines are comments): ``VERSION``, ``FIELDS``, ``SIZE``, ``TYPE``,
``COUNT``, ``WIDTH``, ``HEIGHT``, ``VIEWPOINT``, ``POINTS`` and last ``DATA``. Checks:
``FIELDS``/``SIZE``/``TYPE``/``COUNT`` of one length (``COUNT`` defaults to 1s), sizes of
1, 2, 4 or 8 bytes fitting the type (``F``: 4 or 8; ``I``/``U``: 1, 2, 4, 8), counts ≥ 1,
``POINTS == WIDTH × HEIGHT`` (either may be missing), ``x y z`` present, of type ``F`` and
count 1. The viewpoint is checked but not applied (PCL and open3d do not apply it either).

Bodies:

* ``DATA ascii``: exactly ``POINTS`` lines of ``sum(COUNT)`` numbers each (then only
  blank lines);
* ``DATA binary``: ``POINTS`` little-endian records; their size is checked against the
  bytes after the header before anything is allocated ("truncated: …"), and room for
  another record after them is refused (a damaged count);
* ``DATA binary_compressed``: ``uint32`` compressed size, ``uint32`` uncompressed size,
  then one LZF block (:mod:`damwatch.clouds.lzf`) holding the fields one after the
  other (all ``x``, then all ``y``, …). The uncompressed size must be ``POINTS ×``
  the record size and the compressed size must fit in the file, before decompressing.

Colours come from a packed ``rgb``/``rgba`` field (4 bytes, ``F``, ``U`` or ``I``; the
bits are ``0x00RRGGBB``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds import lzf
from damwatch.clouds._tables import check_body_size, check_no_surplus, quote, read_ascii_table
from damwatch.errors import InputFileError

__all__ = ["PCD_HEADER_MAX_BYTES", "PcdField", "PcdHeader", "read_pcd", "read_pcd_header"]

FloatArray = NDArray[np.float64]

PCD_HEADER_MAX_BYTES = 1 << 16
"""Longest PCD header read, bytes (a longer one is refused)."""
PCD_COUNT_MAX = 1 << 16
"""Largest ``COUNT`` of one field (PCL's descriptors have a few hundred)."""

_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_DATA = ("ascii", "binary", "binary_compressed")
_SIZES = {"F": (4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}


@dataclass(frozen=True)
class PcdField:
    """One field of a PCD file: name, bytes per value, type letter (F, I, U), values per point."""

    name: str
    size: int
    type: str
    count: int

    @property
    def code(self) -> str:
        """numpy kind and size, little-endian (e.g. ``"<f4"``)."""
        return "<" + {"F": "f", "I": "i", "U": "u"}[self.type] + str(self.size)


@dataclass(frozen=True)
class PcdHeader:
    """A parsed and checked PCD header.

    Attributes
    ----------
    fields
        The fields in record order.
    n_points
        Points in the file.
    data
        ``"ascii"``, ``"binary"`` or ``"binary_compressed"``.
    body_offset
        Byte offset of the first byte after the ``DATA`` line.
    n_lines
        Lines of the header, the ``DATA`` line included.
    """

    fields: tuple[PcdField, ...]
    n_points: int
    data: str
    body_offset: int
    n_lines: int

    def dtype(self) -> np.dtype[np.void]:
        """The record's structured dtype (padding fields ``_`` named ``_1``, ``_2``, …)."""
        return np.dtype(
            [
                (_key(k, f), f.code) if f.count == 1 else (_key(k, f), f.code, (f.count,))
                for k, f in enumerate(self.fields)
            ]
        )


def _key(k: int, field: PcdField) -> str:
    return f"_{k}" if field.name == "_" else field.name


def read_pcd_header(src: Path) -> PcdHeader:
    """Parse and check the header of a PCD file.

    Raises
    ------
    InputFileError
        If the file cannot be opened, has no ``DATA`` line within
        :data:`PCD_HEADER_MAX_BYTES`, or a header line is malformed or inconsistent with
        another (named by its line number where there is one).
    """
    try:
        with src.open("rb") as fh:
            head = fh.read(PCD_HEADER_MAX_BYTES + 1)
    except OSError as exc:
        raise InputFileError(src, f"cannot be opened ({exc.strerror}); check its permissions") from exc
    values: dict[str, tuple[list[str], int]] = {}
    offset = 0
    for number, raw in enumerate(head.split(b"\n"), start=1):
        offset += len(raw) + 1
        if offset > len(head) and len(head) > PCD_HEADER_MAX_BYTES:
            break
        text = raw.decode("latin-1").strip()
        if not text or text.startswith("#"):
            continue
        words = text.split()
        key = words[0].upper()
        if key not in _KEYS:
            if not values:
                raise InputFileError(
                    src,
                    f"not a PCD file, it holds no points (its first line {quote(text)} is no PCD header "
                    "line); export it as PCD again",
                )
            _bad(src, number, text, f"unknown header key {quote(words[0])}")
        if key in values:
            _bad(src, number, text, f"'{key}' is given twice")
        values[key] = (words[1:], number)
        if key == "DATA":
            return _checked(src, values, min(offset, len(head)), number)
    if len(head) > PCD_HEADER_MAX_BYTES:
        raise InputFileError(
            src, f"malformed PCD header: no 'DATA' line within the first {PCD_HEADER_MAX_BYTES} bytes"
        )
    raise InputFileError(src, "malformed PCD header: no 'DATA' line; export the file again")


def _bad(src: Path, number: int | None, text: str, why: str) -> NoReturn:
    shown = f" ({quote(text)})" if text else ""
    raise InputFileError(src, f"malformed PCD header{shown}: {why}; export the file again", line=number)


def _ints(src: Path, values: dict[str, tuple[list[str], int]], key: str) -> list[int] | None:
    if key not in values:
        return None
    words, number = values[key]
    try:
        out = [int(w) for w in words]
    except ValueError:
        _bad(src, number, " ".join([key, *words]), f"'{key}' needs whole numbers")
    if not out or any(v < 0 for v in out):
        _bad(src, number, " ".join([key, *words]), f"'{key}' needs non-negative whole numbers")
    return out


def _one(src: Path, values: dict[str, tuple[list[str], int]], key: str) -> int | None:
    out = _ints(src, values, key)
    if out is not None and len(out) != 1:
        words, number = values[key]
        _bad(src, number, " ".join([key, *words]), f"'{key}' takes one number")
    return None if out is None else out[0]


def _checked(
    src: Path, values: dict[str, tuple[list[str], int]], body_offset: int, n_lines: int
) -> PcdHeader:
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in values or not values[key][0]:
            raise InputFileError(src, f"malformed PCD header: no '{key}' line; export the file again")
    names, names_line = values["FIELDS"]
    sizes = _ints(src, values, "SIZE") or []
    types = [t.upper() for t in values["TYPE"][0]]
    counts = _ints(src, values, "COUNT") or [1] * len(names)
    for key, seq in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(seq) != len(names):
            _bad(
                src,
                values[key][1] if key in values else None,
                "",
                f"'{key}' has {len(seq)} entries for {len(names)} fields ({' '.join(names)})",
            )
    fields: list[PcdField] = []
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        if kind not in _SIZES:
            _bad(src, values["TYPE"][1], "", f"field '{name}' has TYPE {quote(kind)}, not F, I or U")
        if size not in _SIZES[kind]:
            _bad(
                src,
                values["SIZE"][1],
                "",
                f"field '{name}' of TYPE {kind} has SIZE {size} "
                f"(allowed: {', '.join(map(str, _SIZES[kind]))})",
            )
        if not 1 <= count <= PCD_COUNT_MAX:
            _bad(src, values["COUNT"][1], "", f"field '{name}' has COUNT {count} (need 1 … {PCD_COUNT_MAX})")
        if name != "_" and any(f.name == name for f in fields):
            _bad(src, names_line, "", f"field '{name}' is given twice")
        fields.append(PcdField(name, size, kind, count))
    width, height, points = (
        _one(src, values, "WIDTH"),
        _one(src, values, "HEIGHT"),
        _one(src, values, "POINTS"),
    )
    if width is not None:
        n = width * (1 if height is None else height)
        if points is not None and points != n:
            _bad(src, values["POINTS"][1], "", f"POINTS {points} is not WIDTH × HEIGHT = {n}")
    elif points is not None:
        n = points
    else:
        raise InputFileError(src, "malformed PCD header: neither WIDTH nor POINTS; export the file again")
    if "VIEWPOINT" in values:
        words, number = values["VIEWPOINT"]
        try:
            ok = len(words) == 7 and all(math.isfinite(float(w)) for w in words)
        except ValueError:
            ok = False
        if not ok:
            _bad(src, number, " ".join(["VIEWPOINT", *words]), "VIEWPOINT needs 7 finite numbers")
    data_words, data_line = values["DATA"]
    if len(data_words) != 1 or data_words[0].lower() not in _DATA:
        _bad(src, data_line, " ".join(["DATA", *data_words]), f"DATA must be one of {', '.join(_DATA)}")
    for axis in "xyz":
        field = next((f for f in fields if f.name == axis), None)
        if field is None:
            raise InputFileError(src, f"the PCD has no field '{axis}'; export the point cloud with x y z")
        if field.type != "F" or field.count != 1:
            raise InputFileError(
                src,
                f"field '{axis}' is TYPE {field.type} SIZE {field.size} COUNT {field.count}; coordinates "
                "must be one float or double (TYPE F, COUNT 1)",
            )
    return PcdHeader(tuple(fields), n, data_words[0].lower(), body_offset, n_lines)


def read_pcd(src: Path) -> tuple[FloatArray, NDArray[np.uint8]]:
    """Read the points of a PCD file.

    Parameters
    ----------
    src
        The file.

    Returns
    -------
    points
        Shape (n, 3), float64, as stored (metres in the file's frame).
    colours
        Shape (n, 3), uint8, or (0, 3) where there is no ``rgb``/``rgba`` field.

    Raises
    ------
    InputFileError
        If the header is malformed, or the body is shorter than it declares, holds a bad
        value or (compressed) cannot be decompressed.
    """
    header = read_pcd_header(src)
    keys = [_key(k, f) for k, f in enumerate(header.fields)]
    columns: dict[str, NDArray[np.generic]]
    if header.data == "ascii":
        columns = _read_ascii(src, header, keys)
    elif header.data == "binary":
        records = _read_binary(src, header)
        columns = {k: records[k] for k in keys}
    else:
        columns = _read_compressed(src, header, keys)
    points = np.column_stack([np.asarray(columns[a], dtype=np.float64).reshape(-1) for a in "xyz"])
    colours = np.zeros((0, 3), dtype=np.uint8)
    for k, field in enumerate(header.fields):
        if field.name in ("rgb", "rgba") and field.size == 4 and field.count == 1:
            colours = _unpack_rgb(columns[keys[k]], field)
            break
    return points.reshape(-1, 3), colours


def _read_ascii(src: Path, header: PcdHeader, keys: list[str]) -> dict[str, NDArray[np.generic]]:
    names = [f.name if f.count == 1 else f"{f.name}[{i}]" for f in header.fields for i in range(f.count)]
    with src.open("rb") as fh:
        fh.seek(header.body_offset)
        table = read_ascii_table(
            src,
            fh,
            first_line=header.n_lines + 1,
            n_rows=header.n_points,
            names=names,
            noun="points",
            rest_blank=True,
        )
    out: dict[str, NDArray[np.generic]] = {}
    col = 0
    for key, field in zip(keys, header.fields, strict=True):
        out[key] = table[:, col : col + field.count]
        col += field.count
    return out


def _read_binary(src: Path, header: PcdHeader) -> NDArray[np.void]:
    dtype = header.dtype()
    available = src.stat().st_size - header.body_offset
    check_body_size(
        src,
        count=header.n_points,
        record_bytes=dtype.itemsize,
        available=available,
        offset=header.body_offset,
        noun="points",
    )
    check_no_surplus(
        src,
        count=header.n_points,
        record_bytes=dtype.itemsize,
        surplus=available - header.n_points * dtype.itemsize,
        noun="points",
    )
    with src.open("rb") as fh:
        fh.seek(header.body_offset)
        records = np.fromfile(fh, dtype=dtype, count=header.n_points)
    if len(records) != header.n_points:
        raise InputFileError(src, f"truncated: only {len(records)} of {header.n_points} points could be read")
    return records


def _read_compressed(src: Path, header: PcdHeader, keys: list[str]) -> dict[str, NDArray[np.generic]]:
    record = header.dtype().itemsize
    expected = header.n_points * record
    available = src.stat().st_size - header.body_offset
    if available < 8:
        raise InputFileError(
            src,
            f"truncated: binary_compressed data needs 8 bytes of sizes after the header but only "
            f"{max(available, 0)} follow (at byte offset {header.body_offset})",
        )
    with src.open("rb") as fh:
        fh.seek(header.body_offset)
        compressed_size, uncompressed_size = struct.unpack("<II", fh.read(8))
        if uncompressed_size != expected:
            raise InputFileError(
                src,
                f"the header declares {header.n_points} points of {record} bytes ({expected} bytes) but "
                f"the compressed block says {uncompressed_size} bytes; the file is damaged",
            )
        if compressed_size > available - 8:
            raise InputFileError(
                src,
                f"truncated: the compressed block is {compressed_size} bytes but only {available - 8} "
                f"follow (at byte offset {header.body_offset + 8}); export the file again",
            )
        block = fh.read(compressed_size)
    try:
        raw = lzf.decompress(block, uncompressed_size) if expected else b""
    except lzf.LzfError as exc:
        raise InputFileError(
            src, f"the compressed points cannot be decompressed ({exc}); the file is damaged"
        ) from None
    out: dict[str, NDArray[np.generic]] = {}
    start = 0
    for key, field in zip(keys, header.fields, strict=True):
        nbytes = header.n_points * field.size * field.count
        values = np.frombuffer(
            raw, dtype=np.dtype(field.code), count=header.n_points * field.count, offset=start
        )
        out[key] = values.reshape(header.n_points, field.count)
        start += nbytes
    return out


def _unpack_rgb(values: NDArray[np.generic], field: PcdField) -> NDArray[np.uint8]:
    v = np.asarray(values).reshape(-1)
    if v.dtype.kind == "f" and field.type != "F":  # an ascii integer read as float64
        bits = np.asarray(np.clip(np.nan_to_num(v), 0, 2**32 - 1), dtype=np.uint32)
    elif field.type == "F":  # the float's bits are the colour
        bits = np.asarray(v, dtype=np.float32).view(np.uint32)
    else:
        bits = np.asarray(v).astype(np.uint32)
    rgb = np.column_stack([(bits >> 16) & 0xFF, (bits >> 8) & 0xFF, bits & 0xFF])
    return np.asarray(rgb, dtype=np.uint8)
