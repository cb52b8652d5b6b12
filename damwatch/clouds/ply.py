"""PLY point clouds, read with numpy: the header parsed here, the body checked against it.

:func:`read_ply_header` parses a PLY header (at most :data:`PLY_HEADER_MAX_BYTES`):
``format ascii|binary_little_endian|binary_big_endian 1.0``, ``comment``/``obj_info``
lines, ``element NAME COUNT`` and ``property TYPE NAME`` / ``property list T1 T2 NAME``
with the PLY types (``char uchar short ushort int uint float double`` and
``int8 uint8 int16 uint16 int32 uint32 float32 float64``). Anything else is refused.

:func:`read_ply` reads the ``vertex`` element of a point cloud:

* the vertex element must come first (an element before it with items is refused;
  elements after it are skipped), have scalar properties only, and ``x y z`` of type
  float or double;
* a ``face`` element with items makes the file a mesh, refused;
* binary: before anything is allocated, ``count × record size`` must fit in the bytes
  after the header ("truncated: …"); the records are read with one structured dtype;
* ascii: exactly ``count`` vertex lines are read, each with one number per property
  (the line and the column of a bad one are named);
* where no element with items follows the vertices, room for another record (binary)
  or another non-blank line (ascii) after them is refused: the count was damaged;
* colours: ``red green blue`` (or ``r g b``); uchar as is, ushort by its top byte,
  float/double as 0–1.

Coordinates are returned as float64 exactly as stored (a float32 coordinate widened).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds._tables import (
    check_body_size,
    check_no_surplus,
    colour_channel,
    quote,
    read_ascii_table,
)
from damwatch.errors import InputFileError

__all__ = [
    "PLY_HEADER_MAX_BYTES",
    "PLY_TYPES",
    "PlyElement",
    "PlyHeader",
    "PlyProperty",
    "read_ply",
    "read_ply_header",
]

FloatArray = NDArray[np.float64]

PLY_HEADER_MAX_BYTES = 1 << 16
"""Longest PLY header read, bytes (a longer one is refused)."""

PLY_TYPES: dict[str, str] = {
    "char": "i1",
    "uchar": "u1",
    "short": "i2",
    "ushort": "u2",
    "int": "i4",
    "uint": "u4",
    "float": "f4",
    "double": "f8",
    "int8": "i1",
    "uint8": "u1",
    "int16": "i2",
    "uint16": "u2",
    "int32": "i4",
    "uint32": "u4",
    "float32": "f4",
    "float64": "f8",
}
"""PLY property type → numpy kind and size (without the byte order)."""

_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"))
_COUNT = re.compile(rb"[0-9]+")


@dataclass(frozen=True)
class PlyProperty:
    """One property of a PLY element.

    Attributes
    ----------
    name
        The property's name.
    type
        The PLY type name as written (e.g. ``"float"``); for a list, the item type.
    code
        numpy kind and size of ``type`` (e.g. ``"f4"``).
    is_list
        Whether it is a ``property list``.
    """

    name: str
    type: str
    code: str
    is_list: bool = False


@dataclass(frozen=True)
class PlyElement:
    """One ``element`` of a PLY header: its name, item count, properties and header line."""

    name: str
    count: int
    properties: tuple[PlyProperty, ...]
    line: int


@dataclass(frozen=True)
class PlyHeader:
    """A parsed PLY header.

    Attributes
    ----------
    format
        ``"ascii"``, ``"binary_little_endian"`` or ``"binary_big_endian"``.
    elements
        The elements in file order.
    body_offset
        Byte offset of the first byte after the ``end_header`` line.
    n_lines
        Lines of the header, ``end_header`` included (the body's first line is
        ``n_lines + 1``).
    """

    format: str
    elements: tuple[PlyElement, ...]
    body_offset: int
    n_lines: int

    def count(self, name: str) -> int:
        """Items of the elements called ``name`` (0 if there is none)."""
        return sum(e.count for e in self.elements if e.name == name)


def read_ply_header(src: Path) -> PlyHeader:
    """Parse the header of a PLY file.

    Raises
    ------
    InputFileError
        If the file cannot be opened, does not start with ``ply``, has no ``end_header``
        within :data:`PLY_HEADER_MAX_BYTES`, or a header line is malformed (named by its
        line number).
    """
    try:
        with src.open("rb") as fh:
            head = fh.read(PLY_HEADER_MAX_BYTES + 1)
    except OSError as exc:
        raise InputFileError(src, f"cannot be opened ({exc.strerror}); check its permissions") from exc
    lines = head.split(b"\n")
    if lines[0].strip() != b"ply":
        raise InputFileError(
            src, "not a PLY file (its first line is not 'ply'); export the mesh or point cloud as PLY again"
        )
    fmt: str | None = None
    elements: list[tuple[str, int, list[PlyProperty], int]] = []
    offset = len(lines[0]) + 1
    for number, raw in enumerate(lines[1:], start=2):
        offset += len(raw) + 1
        if offset > len(head) and len(head) > PLY_HEADER_MAX_BYTES:
            break  # the last piece has no "\n" and the file goes on: the header is too long
        words = raw.split()
        if not words or words[0] in (b"comment", b"obj_info"):
            continue
        keyword = words[0]
        if keyword == b"end_header":
            if len(words) != 1:
                _bad(src, number, raw, "'end_header' takes nothing after it")
            if fmt is None:
                raise InputFileError(src, "malformed PLY header: no 'format' line; export the file again")
            done = tuple(PlyElement(n, c, tuple(p), ln) for n, c, p, ln in elements)
            return PlyHeader(fmt, done, min(offset, len(head)), number)
        if keyword == b"format":
            if fmt is not None:
                _bad(src, number, raw, "a second 'format' line")
            if len(words) != 3 or words[1].decode("latin-1") not in _FORMATS:
                _bad(src, number, raw, "need 'format ascii|binary_little_endian|binary_big_endian 1.0'")
            if not words[2].startswith(b"1"):
                _bad(src, number, raw, f"PLY version {quote(words[2])} is not 1.x")
            fmt = words[1].decode("latin-1")
        elif keyword == b"element":
            if len(words) != 3 or not _COUNT.fullmatch(words[2]):
                _bad(src, number, raw, "need 'element NAME COUNT' with COUNT a non-negative whole number")
            name = words[1].decode("latin-1")
            if any(e[0] == name for e in elements):
                _bad(src, number, raw, f"element '{name}' is declared twice")
            elements.append((name, int(words[2]), [], number))
        elif keyword == b"property":
            if not elements:
                _bad(src, number, raw, "a property before any 'element' line")
            props = elements[-1][2]
            prop = _property(src, number, raw, words)
            if any(p.name == prop.name for p in props):
                _bad(src, number, raw, f"property '{prop.name}' is declared twice in '{elements[-1][0]}'")
            props.append(prop)
        else:
            _bad(src, number, raw, f"unknown keyword {quote(keyword)}")
    if len(head) > PLY_HEADER_MAX_BYTES:
        raise InputFileError(
            src,
            f"malformed PLY header: no 'end_header' line within the first {PLY_HEADER_MAX_BYTES} "
            "bytes; export the file again",
        )
    raise InputFileError(src, "malformed PLY header: no 'end_header' line; export the file again")


def _property(src: Path, number: int, raw: bytes, words: list[bytes]) -> PlyProperty:
    if len(words) >= 2 and words[1] == b"list":
        if len(words) != 5:
            _bad(src, number, raw, "need 'property list COUNT_TYPE ITEM_TYPE NAME'")
        count_type, item_type = words[2].decode("latin-1"), words[3].decode("latin-1")
        for t in (count_type, item_type):
            if t not in PLY_TYPES:
                _bad(src, number, raw, f"unknown PLY type {quote(t)}")
        if PLY_TYPES[count_type][0] == "f":
            _bad(src, number, raw, f"a list count of type '{count_type}' (need an integer type)")
        return PlyProperty(words[4].decode("latin-1"), item_type, PLY_TYPES[item_type], is_list=True)
    if len(words) != 3:
        _bad(src, number, raw, "need 'property TYPE NAME'")
    kind = words[1].decode("latin-1")
    if kind not in PLY_TYPES:
        _bad(src, number, raw, f"unknown PLY type {quote(kind)} (use {', '.join(list(PLY_TYPES)[:8])})")
    return PlyProperty(words[2].decode("latin-1"), kind, PLY_TYPES[kind])


def _bad(src: Path, number: int, raw: bytes, why: str) -> NoReturn:
    raise InputFileError(
        src, f"malformed PLY header ({quote(raw.strip())}): {why}; export the file again", line=number
    )


def read_ply(src: Path) -> tuple[FloatArray, NDArray[np.uint8]]:
    """Read the vertices of a PLY point cloud.

    Parameters
    ----------
    src
        The file.

    Returns
    -------
    points
        Shape (n, 3), float64, as stored (metres in the file's frame).
    colours
        Shape (n, 3), uint8, or (0, 3) where the vertices have no colour.

    Raises
    ------
    InputFileError
        If the header is malformed, the file is a mesh, the vertex element is missing,
        comes after another element with items, has a list property or non-float
        coordinates, or the body is shorter than the header declares / holds a bad value.
    """
    header = read_ply_header(src)
    if header.count("face") > 0:
        raise InputFileError(src, "this PLY is a mesh (it has faces); give its vertices as a point cloud")
    vertex = next((e for e in header.elements if e.name == "vertex"), None)
    if vertex is None:
        raise InputFileError(src, "the PLY has no 'element vertex'; export the point cloud as PLY again")
    for element in header.elements:
        if element is vertex:
            break
        if element.count > 0:
            raise InputFileError(
                src,
                f"element '{element.name}' ({element.count} items) comes before the vertices; "
                "export the points as a plain PLY point cloud",
                line=element.line,
            )
    _check_vertex_properties(src, vertex)
    if header.format == "ascii":
        table = _read_ascii(src, header, vertex)
        columns = {p.name: table[:, k] for k, p in enumerate(vertex.properties)}
    else:
        records = _read_binary(src, header, vertex)
        columns = {p.name: records[p.name] for p in vertex.properties}
    points = np.column_stack([np.asarray(columns[a], dtype=np.float64) for a in "xyz"])
    colours = np.zeros((0, 3), dtype=np.uint8)
    kinds = {p.name: p.code for p in vertex.properties}
    for names in _COLOUR_NAMES:
        if all(n in columns for n in names):
            colours = np.column_stack([colour_channel(columns[n], kinds[n]) for n in names])
            break
    return points.reshape(-1, 3), colours.reshape(-1, 3)


def _check_vertex_properties(src: Path, vertex: PlyElement) -> None:
    for prop in vertex.properties:
        if prop.is_list:
            raise InputFileError(
                src,
                f"the vertex element has a list property '{prop.name}'; a point cloud's vertices "
                "must have scalar properties only",
                line=vertex.line,
            )
    names = {p.name: p for p in vertex.properties}
    for axis in "xyz":
        coord = names.get(axis)
        if coord is None:
            raise InputFileError(
                src, f"the vertex element has no property '{axis}'; export the point cloud as PLY again"
            )
        if coord.code[0] != "f":
            raise InputFileError(
                src,
                f"vertex property '{axis}' is of type '{coord.type}'; coordinates must be float or "
                "double (export the cloud again)",
            )


def _read_binary(src: Path, header: PlyHeader, vertex: PlyElement) -> NDArray[np.void]:
    order = _FORMATS[header.format]
    dtype = np.dtype([(p.name, order + p.code) for p in vertex.properties])
    size = src.stat().st_size
    check_body_size(
        src,
        count=vertex.count,
        record_bytes=dtype.itemsize,
        available=size - header.body_offset,
        offset=header.body_offset,
        noun="vertices",
    )
    with src.open("rb") as fh:
        fh.seek(header.body_offset)
        records = np.fromfile(fh, dtype=dtype, count=vertex.count)
    if len(records) != vertex.count:  # the file shrank while being read
        raise InputFileError(src, f"truncated: only {len(records)} of {vertex.count} vertices could be read")
    if _last_with_items(header, vertex):
        surplus = size - header.body_offset - vertex.count * dtype.itemsize
        check_no_surplus(
            src, count=vertex.count, record_bytes=dtype.itemsize, surplus=surplus, noun="vertices"
        )
    return records


def _last_with_items(header: PlyHeader, vertex: PlyElement) -> bool:
    """Whether no element after ``vertex`` has items (nothing may follow its data)."""
    after = header.elements[header.elements.index(vertex) + 1 :]
    return all(e.count == 0 for e in after)


def _read_ascii(src: Path, header: PlyHeader, vertex: PlyElement) -> FloatArray:
    with src.open("rb") as fh:
        fh.seek(header.body_offset)
        return read_ascii_table(
            src,
            fh,
            first_line=header.n_lines + 1,
            n_rows=vertex.count,
            names=[p.name for p in vertex.properties],
            noun="vertices",
            rest_blank=_last_with_items(header, vertex),
        )
