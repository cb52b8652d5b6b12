"""damwatch.compare's own point-cloud readers against damaged and hostile files.

Every file is built in ``tmp_path`` (seeded). Valid files must read back the written
float64 coordinates exactly; each fault found by fuzzing the old open3d-based readers
must be refused with one :class:`InputFileError` line naming the file and the fault.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

import laspy
import numpy as np
import open3d as o3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from damwatch.clouds import io as cio
from damwatch.clouds import las as clas
from damwatch.clouds import lzf
from damwatch.clouds.io import CLOUD_SUFFIXES, ply_face_count, read_cloud
from damwatch.errors import InputFileError

UTM = np.array([512_345.0, 3_456_789.0, 1_234.0])  # coordinates where float32 loses decimetres


def _pts(n: int, seed: int, *, decimals: int | None = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 50, (n, 3)) + UTM
    return np.round(pts, decimals) if decimals is not None else pts


def _refused(path: Path, match: str) -> InputFileError:
    with pytest.raises(InputFileError, match=match) as info:
        read_cloud(path)
    text = str(info.value)
    assert text.startswith(str(path)) and "\n" not in text, text
    return info.value


# ---------------------------------------------------------------------- PLY
def _ply_header(fmt: str, n: int, props: list[tuple[str, str]], *, extra: str = "") -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment made by the tests", f"element vertex {n}"]
    lines += [f"property {t} {name}" for t, name in props]
    return ("\n".join([*lines, *([extra] if extra else []), "end_header"]) + "\n").encode("ascii")


_PLY_CODES = {"float": "f4", "double": "f8", "uchar": "u1", "int": "i4", "ushort": "u2", "char": "i1"}


def _ply_binary(path: Path, pts: np.ndarray, *, coord: str = "double", order: str = "<") -> Path:
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    dtype = np.dtype([(a, order + _PLY_CODES[coord]) for a in "xyz"])
    data = np.empty(len(pts), dtype=dtype)
    data["x"], data["y"], data["z"] = pts.T
    path.write_bytes(_ply_header(fmt, len(pts), [(coord, a) for a in "xyz"]) + data.tobytes())
    return path


@pytest.mark.parametrize("write_ascii", [False, True])
def test_open3d_ply_reads_back_exactly(tmp_path: Path, write_ascii: bool) -> None:
    pts = _pts(300, 1)
    rgb = np.random.default_rng(1).integers(0, 256, (300, 3)).astype(np.uint8)
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, o3d.core.float64))
    pc.point["colors"] = o3d.core.Tensor(rgb)
    path = tmp_path / "cloud.ply"
    assert o3d.t.io.write_point_cloud(str(path), pc, write_ascii=write_ascii)
    cloud = read_cloud(path)
    theirs = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(cloud.points_m, theirs.point["positions"].numpy())
    np.testing.assert_array_equal(cloud.colours, rgb)
    if not write_ascii:  # open3d's ascii writer keeps 6 significant digits
        np.testing.assert_array_equal(cloud.points_m, pts)


@pytest.mark.parametrize("order", ["<", ">"])
def test_binary_ply_of_either_byte_order_reads_back_exactly(tmp_path: Path, order: str) -> None:
    pts = _pts(50, 2, decimals=None)
    cloud = read_cloud(_ply_binary(tmp_path / "c.ply", pts, order=order))
    assert cloud.points_m.dtype == np.float64
    np.testing.assert_array_equal(cloud.points_m, pts)


def test_float_ply_coordinates_are_widened_as_stored(tmp_path: Path) -> None:
    pts = _pts(20, 3)
    cloud = read_cloud(_ply_binary(tmp_path / "f.ply", pts, coord="float"))
    np.testing.assert_array_equal(cloud.points_m, pts.astype(np.float32).astype(np.float64))


_PROP_TYPES = [
    "char",
    "uchar",
    "short",
    "ushort",
    "int",
    "uint",
    "float",
    "double",
    "int8",
    "uint16",
    "float32",
]
_NP = {"char": "i1", "int8": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "uint16": "u2", "int": "i4"}
_NP |= {"uint": "u4", "float": "f4", "float32": "f4", "double": "f8"}


@settings(max_examples=40, deadline=None)
@given(
    fmt=st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian"]),
    coord=st.sampled_from(["float", "double", "float64"]),
    extras=st.lists(st.sampled_from(_PROP_TYPES), max_size=4),
    position=st.integers(0, 4),
    data=st.data(),
)
def test_ply_round_trip_property(
    tmp_path_factory: pytest.TempPathFactory,
    fmt: str,
    coord: str,
    extras: list[str],
    position: int,
    data: st.DataObject,
) -> None:
    width = 32 if coord == "float" else 64
    n = data.draw(st.integers(1, 30))
    pts = np.array(
        data.draw(
            st.lists(
                st.tuples(*[st.floats(allow_nan=False, allow_infinity=False, width=width)] * 3),
                min_size=n,
                max_size=n,
            )
        ),
        dtype=np.float64,
    ).reshape(n, 3)
    props = [(t, f"p{k}") for k, t in enumerate(extras)]
    at = min(position, len(props))
    props[at:at] = [(coord, a) for a in "xyz"]
    order = ">" if fmt == "binary_big_endian" else "<"
    codes = {"float64": "f8"} | _NP
    dtype = np.dtype([(name, order + codes[t]) for t, name in props])
    rec = np.zeros(n, dtype=dtype)
    for a, col in zip("xyz", pts.T, strict=True):
        rec[a] = col
    for t, name in props:
        if name.startswith("p"):
            rec[name] = 1 if codes[t][0] in "iu" else 0.5
    head = _ply_header(fmt, n, props)
    if fmt == "ascii":
        body = "".join(" ".join(repr(v.item()) for v in row) + "\n" for row in rec).encode("ascii")
    else:
        body = rec.tobytes()
    path = tmp_path_factory.mktemp("ply") / "p.ply"
    path.write_bytes(head + body)
    np.testing.assert_array_equal(read_cloud(path).points_m, np.column_stack([rec[a] for a in "xyz"]))


@pytest.mark.parametrize("kind", ["int", "uchar", "short"])
def test_integer_ply_coordinates_are_refused(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "int.ply"
    dtype = np.dtype([(a, "<" + _PLY_CODES.get(kind, "i2")) for a in "xyz"])
    path.write_bytes(
        _ply_header("binary_little_endian", 4, [(kind, a) for a in "xyz"]) + np.zeros(4, dtype).tobytes()
    )
    _refused(path, f"vertex property 'x' is of type '{kind}'; coordinates must be float or double")


def test_binary_ply_cut_to_half_is_refused_as_truncated(tmp_path: Path) -> None:
    path = _ply_binary(tmp_path / "half.ply", _pts(400, 4))
    data = path.read_bytes()
    head = data.index(b"end_header\n") + len(b"end_header\n")
    path.write_bytes(data[: len(data) // 2])
    follow = len(data) // 2 - head
    _refused(
        path,
        rf"truncated: the header declares 400 vertices \(9600 bytes\) but only {follow} bytes follow "
        rf"\(at byte offset {head}\)",
    )


@pytest.mark.parametrize("count", [20_000_000, 4_000_000_000])
def test_a_huge_vertex_count_is_refused_before_allocating(tmp_path: Path, count: int) -> None:
    pts = _pts(3_000, 5)
    path = _ply_binary(tmp_path / "huge.ply", pts, coord="float")  # ~36 KB of body
    path.write_bytes(path.read_bytes().replace(b"element vertex 3000", f"element vertex {count}".encode()))
    start = time.perf_counter()
    _refused(path, f"truncated: the header declares {count} vertices")
    assert time.perf_counter() - start < 1.0


def test_ascii_ply_faults_name_the_line(tmp_path: Path) -> None:
    props = [("double", "x"), ("double", "y"), ("double", "z"), ("uchar", "red")]
    head = _ply_header("ascii", 4, props)  # 9 header lines: the vertices start at line 10
    path = tmp_path / "a.ply"
    path.write_bytes(head + b"1 2 3 4\n1 2 3 4\n")
    _refused(path, r"the header declares 4 vertices but only 2 line\(s\) of them follow")
    path.write_bytes(head + b"1 2 3 4\n1 2 3 4\n1 2 3\n1 2 3 4\n")
    assert _refused(path, r"line 12: 3 value\(s\), the header declares 4 per row").line == 12
    path.write_bytes(head + b"1 2 3 4\n1 abc 3 4\n1 2 3 4\n1 2 3 4\n")
    err = _refused(path, r"line 11, column 'y': 'abc' is not a number")
    assert (err.line, err.field) == (11, "y")


def test_ascii_ply_reads_only_the_declared_vertices_crlf_and_no_last_newline(tmp_path: Path) -> None:
    head = _ply_header(
        "ascii", 2, [("double", "x"), ("double", "y"), ("double", "z")], extra="element camera 1"
    )
    path = tmp_path / "a.ply"
    path.write_bytes(
        head.replace(b"\n", b"\r\n") + b"512345.678 3456789.123 1.5\r\n1e3 -2 0.25\r\nanything else"
    )
    np.testing.assert_array_equal(
        read_cloud(path).points_m, [[512345.678, 3456789.123, 1.5], [1e3, -2, 0.25]]
    )


@pytest.mark.parametrize(
    ("header_extra", "match"),
    [
        ("property list uchar int neighbours", "list property 'neighbours'"),
        ("element face 2\nproperty list uchar int vertex_indices", "this PLY is a mesh"),
    ],
)
def test_ply_vertex_lists_and_faces_are_refused(tmp_path: Path, header_extra: str, match: str) -> None:
    path = tmp_path / "l.ply"
    path.write_bytes(
        _ply_header("ascii", 1, [("float", a) for a in "xyz"], extra=header_extra) + b"1 2 3 1 7\n"
    )
    _refused(path, match)


def test_an_element_before_the_vertices_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "b.ply"
    path.write_bytes(
        b"ply\nformat ascii 1.0\nelement camera 1\nproperty float f\nelement vertex 1\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n1\n1 2 3\n"
    )
    err = _refused(path, r"element 'camera' \(1 items\) comes before the vertices")
    assert err.line == 3


@pytest.mark.parametrize(
    ("head", "match"),
    [
        (b"plx\n", "not a PLY file"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no 'end_header' line"),
        (b"ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", "line 3.*COUNT a non-negative"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "unknown PLY type"),
        (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "a property before any 'element'"),
        (b"ply\nformat ebcdic 1.0\nend_header\n", "need 'format ascii"),
        (b"ply\nelement vertex 0\nend_header\n", "no 'format' line"),
        (b"ply\nformat ascii 1.0\nbogus\nend_header\n", "unknown keyword 'bogus'"),
        (b"ply\nformat ascii 1.0\nelement face 1\nend_header\n", "this PLY is a mesh"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            "no property 'z'",
        ),
        (
            b"ply\nformat ascii 1.0\n" + b"comment " + b"x" * 70_000 + b"\nend_header\n",
            "within the first 65536 bytes",
        ),
    ],
)
def test_malformed_ply_headers_are_refused(tmp_path: Path, head: bytes, match: str) -> None:
    path = tmp_path / "m.ply"
    path.write_bytes(head)
    _refused(path, match)


def test_ply_colours_from_uchar_and_float(tmp_path: Path) -> None:
    path = tmp_path / "c.ply"
    props = [
        ("double", "x"),
        ("double", "y"),
        ("double", "z"),
        ("float", "r"),
        ("float", "g"),
        ("float", "b"),
    ]
    path.write_bytes(_ply_header("ascii", 2, props) + b"0 0 0 0 0.5 1\n1 1 1 1 1 0\n")
    np.testing.assert_array_equal(read_cloud(path).colours, [[0, 128, 255], [255, 255, 0]])


def test_ply_face_count_of_a_mesh_and_a_cloud(tmp_path: Path) -> None:
    mesh = o3d.geometry.TriangleMesh.create_box()
    path = tmp_path / "box.ply"
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    assert ply_face_count(path) == 12
    assert ply_face_count(_ply_binary(tmp_path / "c.ply", _pts(5, 6))) == 0


# ---------------------------------------------------------------------- PCD
def _o3d_pcd(path: Path, pts: np.ndarray, rgb: np.ndarray | None, **kw: bool) -> Path:
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, o3d.core.float64))
    if rgb is not None:
        pc.point["colors"] = o3d.core.Tensor(rgb)
    assert o3d.t.io.write_point_cloud(str(path), pc, **kw)
    return path


@pytest.mark.parametrize(
    ("kw", "constant"),
    [
        ({"write_ascii": True}, False),
        ({}, False),
        ({"compressed": True}, False),
        ({"compressed": True}, True),
    ],
)
def test_open3d_pcd_reads_back_exactly_and_like_open3d(
    tmp_path: Path, kw: dict[str, bool], constant: bool
) -> None:
    rng = np.random.default_rng(7)
    pts = _pts(2_000, 7)
    rgb = rng.integers(0, 256, (2_000, 3)).astype(np.uint8)
    if constant:  # long runs: LZF's overlapping back-references
        pts[:1500] = pts[0]
        rgb[:] = 17
    path = _o3d_pcd(tmp_path / "c.pcd", pts, rgb, **kw)
    cloud = read_cloud(path)
    theirs = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(cloud.points_m, theirs.point["positions"].numpy())
    np.testing.assert_array_equal(cloud.colours, theirs.point["colors"].numpy())
    np.testing.assert_array_equal(cloud.colours, rgb)
    if not kw.get("write_ascii"):
        np.testing.assert_array_equal(cloud.points_m, pts)


def _pcd(
    fields: str, size: str, type_: str, count: str, n: int, data: str = "ascii", extra: str = ""
) -> bytes:
    lines = ["# .PCD v0.7", "VERSION 0.7", f"FIELDS {fields}", f"SIZE {size}", f"TYPE {type_}"]
    lines += [f"COUNT {count}"] if count else []
    lines += [f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", *([extra] if extra else [])]
    return ("\n".join([*lines, f"DATA {data}"]) + "\n").encode("ascii")


def test_pcd_binary_with_padding_and_a_packed_float_rgb(tmp_path: Path) -> None:
    pts = _pts(10, 8, decimals=None)
    dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("_", "u1", (4,)), ("rgb", "<f4")])
    rec = np.zeros(10, dtype)
    rec["x"], rec["y"], rec["z"] = pts.T
    rec["rgb"] = np.full(10, (10 << 16) | (20 << 8) | 30, dtype=np.uint32).view(np.float32)
    path = tmp_path / "p.pcd"
    path.write_bytes(_pcd("x y z _ rgb", "8 8 8 1 4", "F F F U F", "1 1 1 4 1", 10, "binary") + rec.tobytes())
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.points_m, pts)
    np.testing.assert_array_equal(cloud.colours, np.tile([10, 20, 30], (10, 1)))


@pytest.mark.parametrize(
    ("header", "match"),
    [
        (_pcd("x y z", "4 4 4", "F F F", "1 -1 1", 1), "'COUNT' needs non-negative whole numbers"),
        (_pcd("x y z", "4 4 4", "F F F", "1 0 1", 1), r"field 'y' has COUNT 0"),
        (_pcd("x y z", "4 4 3", "F F F", "", 1), r"field 'z' of TYPE F has SIZE 3"),
        (_pcd("x y z", "4 4 2", "F F F", "", 1), r"field 'z' of TYPE F has SIZE 2 \(allowed: 4, 8\)"),
        (_pcd("x y z", "4 4", "F F F", "", 1), "'SIZE' has 2 entries for 3 fields"),
        (_pcd("x y z", "4 4 4", "F F F", "1 1", 1), "'COUNT' has 2 entries for 3 fields"),
        (_pcd("x y z", "4 4 4", "F F X", "", 1), "TYPE 'X', not F, I or U"),
        (_pcd("x y z", "4 4 4", "I F F", "", 1), "field 'x' is TYPE I SIZE 4 COUNT 1; coordinates must be"),
        (_pcd("x y", "4 4", "F F", "", 1), "has no field 'z'"),
        (_pcd("x y z", "4 4 4", "F F F", "", 1, "zip"), "DATA must be one of"),
        (_pcd("x y z", "4 4 4", "F F F", "", 1).replace(b"POINTS 1", b"POINTS 7"), "POINTS 7 is not WIDTH"),
        (_pcd("x y z", "4 4 4", "F F F", "", 1, extra="BOGUS 1"), "unknown header key 'BOGUS'"),
        (_pcd("x y z", "4 4 4", "F F F", "", 1, extra="WIDTH 1"), "'WIDTH' is given twice"),
        (
            _pcd("x y z", "4 4 4", "F F F", "", 1).replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0"),
            "7 finite",
        ),
        (
            _pcd("x y z", "4 4 4", "F F F", "", 1).replace(b"DATA ascii\n", b""),
            "line 10: malformed PCD header .*unknown header key '1'",
        ),
        (b"hello\n", "not a PCD file, it holds no points"),
    ],
)
def test_malformed_pcd_headers_are_refused(tmp_path: Path, header: bytes, match: str) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(header + b"1 2 3\n")
    _refused(path, match)


def test_pcd_binary_truncated_and_ascii_short_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "t.pcd"
    head = _pcd("x y z", "8 8 8", "F F F", "", 1_000, "binary")
    path.write_bytes(head + np.zeros(500 * 3).tobytes())
    _refused(
        path,
        r"truncated: the header declares 1000 points \(24000 bytes\) but only 12000 bytes follow "
        rf"\(at byte offset {len(head)}\)",
    )
    path.write_bytes(_pcd("x y z", "8 8 8", "F F F", "", 3) + b"1 2 3\n4 5 6")
    _refused(path, r"declares 3 points but only 2 line\(s\)")
    path.write_bytes(_pcd("x y z", "8 8 8", "F F F", "", 2) + b"1 2 3\n4 nope 6\n")
    assert _refused(path, r"line 12, column 'y': 'nope' is not a number").line == 12


def _compressed_pcd(tmp_path: Path) -> tuple[Path, int]:
    path = _o3d_pcd(tmp_path / "c.pcd", _pts(300, 9), None, compressed=True)
    data = path.read_bytes()
    return path, data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")


def test_compressed_pcd_sizes_are_checked_before_decompressing(tmp_path: Path) -> None:
    path, at = _compressed_pcd(tmp_path)
    data = bytearray(path.read_bytes())
    compressed, uncompressed = struct.unpack_from("<II", data, at)
    assert uncompressed == 300 * 24
    bad = bytearray(data)
    struct.pack_into("<I", bad, at + 4, 2**32 - 1)
    path.write_bytes(bad)
    _refused(path, r"declares 300 points of 24 bytes \(7200 bytes\) but the compressed block says 4294967295")
    bad = bytearray(data)
    struct.pack_into("<I", bad, at, compressed + 10)
    path.write_bytes(bad)
    _refused(
        path, rf"truncated: the compressed block is {compressed + 10} bytes but only {compressed} follow"
    )
    path.write_bytes(data[: at + 5])
    _refused(path, "needs 8 bytes of sizes after the header but only 5 follow")


def test_a_damaged_lzf_block_is_refused(tmp_path: Path) -> None:
    path, at = _compressed_pcd(tmp_path)
    data = bytearray(path.read_bytes())
    data[at + 8] = 0xFF  # the first token: a back-reference with nothing before it
    path.write_bytes(data)
    _refused(path, r"the compressed points cannot be decompressed \(a back-reference at byte 0 points")
    rng = np.random.default_rng(10)
    for _ in range(30):  # random damage: refused or, where it hit only literal bytes, read
        d = bytearray(path.read_bytes())
        d[at + 8 + int(rng.integers(0, len(d) - at - 8))] ^= 1 << int(rng.integers(0, 8))
        path.write_bytes(d)
        try:
            read_cloud(path)
        except InputFileError as exc:
            assert "\n" not in str(exc)


@pytest.mark.parametrize(
    ("block", "size", "match"),
    [
        (bytes([5]) + b"abc", 6, "literal run of 6 bytes at byte 0 runs past the end"),
        (bytes([2]) + b"abc", 2, "would make the output longer than 2"),
        (bytes([2]) + b"abc" + bytes([0x20]), 6, "cut off by the end"),
        (bytes([2]) + b"abc" + bytes([0xE0]), 6, "cut off by the end"),
        (bytes([2]) + b"abc" + bytes([0x20, 0x05]), 6, "points 6 bytes back, before the start"),
        (bytes([2]) + b"abc" + bytes([0x20, 0x02]), 5, "longer than 5"),
        (bytes([2]) + b"abc", 4, "decompresses to 3 bytes, not the 4"),
    ],
)
def test_lzf_refuses_out_of_range_runs_and_references(block: bytes, size: int, match: str) -> None:
    with pytest.raises(lzf.LzfError, match=match):
        lzf.decompress(block, size)


def test_lzf_overlapping_and_long_references() -> None:
    assert lzf.decompress(bytes([0]) + b"a" + bytes([0xE0, 10, 0]), 20) == b"a" * 20  # 7 + 10 + 2 = 19 more
    assert lzf.decompress(bytes([1]) + b"ab" + bytes([0x40, 1]), 6) == b"ababab"


# ---------------------------------------------------------------------- text
def test_big_coordinates_in_xyz_read_exactly_and_last_line_without_newline(tmp_path: Path) -> None:
    pts = _pts(100, 11, decimals=None)
    path = tmp_path / "utm.xyz"
    path.write_text("\n".join(" ".join(repr(float(v)) for v in row) for row in pts))  # no final newline
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.points_m, pts)
    assert np.abs(pts.astype(np.float32) - pts).max() > 0.01  # what float32 would have lost


@pytest.mark.parametrize(
    ("content", "line", "match"),
    [
        ("1 2 3\n" * 6 + "1 abc 3\n", 7, r"line 7, column '2': 'abc' is not a number"),
        ("1 2 3\n" * 8 + "1 2\n", 9, r"line 9: 2 value\(s\), need X Y Z"),
        ("1 2 3\n\x00\x01 2 3\n", 2, r"line 2, column '1': '\\x00\\x01' is not a number"),
    ],
)
def test_text_faults_name_line_and_column(tmp_path: Path, content: str, line: int, match: str) -> None:
    path = tmp_path / "bad.xyz"
    path.write_text(content)
    assert _refused(path, match).line == line


def test_pts_count_line_and_colours(tmp_path: Path) -> None:
    path = tmp_path / "s.pts"
    path.write_text("2\n512345.678 3456789.123 1.5 -1200 10 20 30\n1 2 3 0 40 50 60")
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.points_m, [[512345.678, 3456789.123, 1.5], [1, 2, 3]])
    np.testing.assert_array_equal(cloud.colours, [[10, 20, 30], [40, 50, 60]])
    path.write_text("5\n1 2 3\n4 5 6\n")
    _refused(path, "line 1: the first line declares 5 points but 2 follow")


def test_xyzrgb_colours_as_open3d_writes_them(tmp_path: Path) -> None:
    pts = _pts(20, 12)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.colors = o3d.utility.Vector3dVector(np.tile([0.0, 0.5, 1.0], (20, 1)))
    path = tmp_path / "c.xyzrgb"
    assert o3d.io.write_point_cloud(str(path), pc)
    cloud = read_cloud(path)
    np.testing.assert_allclose(cloud.points_m, pts, atol=1e-9)
    np.testing.assert_array_equal(cloud.colours, np.tile([0, 128, 255], (20, 1)))


# ---------------------------------------------------------------------- LAS / LAZ
def _las(path: Path, pts: np.ndarray, *, version: str = "1.2", point_format: int = 3) -> Path:
    header = laspy.LasHeader(point_format=point_format, version=version)
    header.scales = np.full(3, 0.001)
    header.offsets = np.floor(pts.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    las.write(str(path))
    return path


@pytest.mark.parametrize(
    ("suffix", "version", "fmt"), [(".las", "1.2", 3), (".las", "1.4", 6), (".laz", "1.4", 7)]
)
def test_las_and_laz_read_back_exactly(tmp_path: Path, suffix: str, version: str, fmt: int) -> None:
    pts = _pts(1_000, 13)
    path = _las(tmp_path / f"c{suffix}", pts, version=version, point_format=fmt)
    cloud = read_cloud(path)
    theirs = laspy.read(str(path))
    np.testing.assert_array_equal(cloud.points_m, np.column_stack([theirs.x, theirs.y, theirs.z]))
    np.testing.assert_allclose(cloud.points_m, pts, atol=1e-6)
    assert cloud.n_read == 1_000


def _patched(path: Path, fmt: str, offset: int, *values: float) -> Path:
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, offset, *values)
    out = path.with_name("patched" + path.suffix)
    out.write_bytes(data)
    return out


@pytest.mark.parametrize(
    ("fmt", "offset", "value", "match"),
    [
        ("<4s", 0, b"LASX", "does not start with 'LASF'"),
        ("<B", 24, 2, r"LAS version 2\.2 is not one damwatch reads"),
        ("<B", 25, 9, r"LAS version 1\.9"),
        ("<H", 94, 100, "header size 100 is below LAS 1.2's 227 bytes"),
        ("<H", 94, 60_000, "truncated: the header size is 60000 bytes"),
        ("<I", 96, 10**9, r"offset to the point data \(1000000000\) lies outside the file"),
        ("<I", 100, 2**31 - 1, "declares 2147483647 VLRs"),
        ("<B", 104, 42, "point data format 42 is not one of"),
        ("<B", 104, 0x83, "marks the points as LAZ-compressed but there is no laszip VLR"),
        ("<H", 105, 20, "point record length 20 is below point format 3's 34 bytes"),
        (
            "<I",
            107,
            4_000_000_000,
            r"truncated: the header declares 4000000000 points \(136000000000 bytes\)",
        ),
        ("<d", 131, 0.0, "X scale factor 0.0 is not a positive number"),
        ("<d", 147, float("nan"), "Z scale factor nan"),
        ("<d", 163, float("inf"), "Y offset inf is not finite"),
        ("<d", 179, float("nan"), "bounds are not finite"),
        ("<d", 179, UTM[0] + 10, r"point \d+ \(.*\) lies outside the header's bounds"),
    ],
)
def test_damaged_las_headers_are_refused(
    tmp_path: Path, fmt: str, offset: int, value: float, match: str
) -> None:
    src = _las(tmp_path / "c.las", _pts(300, 14))
    start = time.perf_counter()
    _refused(_patched(src, fmt, offset, value), match)
    assert time.perf_counter() - start < 2.0


def test_las_14_point_counts_must_agree(tmp_path: Path) -> None:
    src = _las(tmp_path / "c.las", _pts(100, 15), version="1.4", point_format=6)  # legacy count 0
    _refused(_patched(src, "<I", 107, 99), r"point counts disagree \(legacy 99, 64-bit 100\)")
    _refused(_patched(src, "<Q", 247, 10**12), r"truncated: the header declares 1000000000000 points")
    _refused(
        _patched(src, "<Q", 247, 98),
        r"holds 60 bytes after the 98 points the header declares \(room for 2 more\)",
    )


def test_a_vlr_running_into_the_points_is_refused(tmp_path: Path) -> None:
    src = _las(tmp_path / "c.laz", _pts(100, 24))  # one VLR: laszip's
    header_size = struct.unpack_from("<H", src.read_bytes(), 94)[0]
    _refused(
        _patched(src, "<H", header_size + 20, 60_000),
        r"VLR 1 of 1 \(60000 bytes at byte offset 227\) runs into",
    )
    _refused(_patched(src, "<I", 100, 2), "declares 2 VLRs")


def test_short_and_truncated_las_files_are_refused(tmp_path: Path) -> None:
    src = _las(tmp_path / "c.las", _pts(300, 16))
    data = src.read_bytes()
    short = tmp_path / "short.las"
    short.write_bytes(data[:100])
    _refused(short, "truncated: a LAS header needs at least 227 bytes but the file has only 100")
    cut = tmp_path / "cut.las"
    cut.write_bytes(data[: len(data) - 1000])
    offset = struct.unpack_from("<I", data, 96)[0]
    _refused(
        cut,
        rf"truncated: the header declares 300 points \(10200 bytes\) but only {len(data) - 1000 - offset} "
        rf"bytes follow \(at byte offset {offset}\)",
    )


def test_laz_with_an_implausible_point_count_is_refused(tmp_path: Path) -> None:
    src = _las(tmp_path / "c.laz", _pts(300, 17))
    _refused(
        _patched(src, "<I", 107, 4_000_000_000), "declares 4000000000 points but only .* bytes of compressed"
    )


def test_damaged_laz_is_refused_not_crashed(tmp_path: Path) -> None:
    pts = _pts(3_000, 18)
    src = _las(tmp_path / "c.laz", pts)
    good = read_cloud(src).points_m
    data = src.read_bytes()
    offset = struct.unpack_from("<I", data, 96)[0]
    rng = np.random.default_rng(19)
    damaged = [data[: offset + (len(data) - offset) // 2]]  # cut in half
    for _ in range(5):
        d = bytearray(data)
        for _ in range(3):
            d[int(rng.integers(offset, len(d)))] ^= 1 << int(rng.integers(0, 8))
        damaged.append(bytes(d))
    refused = 0
    for k, d in enumerate(damaged):
        path = tmp_path / f"d{k}.laz"
        path.write_bytes(d)
        try:
            cloud = read_cloud(path)
        except InputFileError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)
            refused += 1
        else:  # a flip the decoder cannot notice must not change the points
            np.testing.assert_array_equal(cloud.points_m, good)
    assert refused >= 5
    _refused(tmp_path / "d0.laz", r"the LAZ data cannot be decoded \(.*\); the file is damaged")


def test_a_crashed_laz_decoder_is_reported(tmp_path: Path) -> None:
    src = _las(tmp_path / "c.laz", _pts(100, 20))
    with pytest.raises(
        InputFileError, match=r"the LAZ decoder crashed \(signal 6, SIGABRT\) on this file"
    ) as info:
        clas.read_las(src, None, 1_000, crash_child_for_test=True)
    assert "\n" not in str(info.value)


def test_laz_voxel_thinning_in_the_child_matches_in_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pts = _pts(4_000, 21)
    las_path, laz_path = _las(tmp_path / "c.las", pts), _las(tmp_path / "c.laz", pts)
    monkeypatch.setattr(cio, "LAS_CHUNK_POINTS", 900)
    a, b = read_cloud(las_path, voxel_m=2.0), read_cloud(laz_path, voxel_m=2.0)
    assert a.n_read == b.n_read == 4_000 and len(a) < 4_000
    np.testing.assert_array_equal(a.points_m, b.points_m)


# ---------------------------------------------------------------------- anything else
@pytest.mark.parametrize("suffix", CLOUD_SUFFIXES)
def test_random_bytes_are_refused_for_every_type(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(22)
    for k, head in enumerate([b"", b"ply\n", b"LASF", b"VERSION 0.7\n", b"1 2 3\n"]):
        path = tmp_path / f"r{k}{suffix}"
        path.write_bytes(head + rng.integers(0, 256, 2_000).astype(np.uint8).tobytes())
        try:
            read_cloud(path)
        except InputFileError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)


def test_an_unexpected_exception_still_becomes_an_input_file_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(src: Path) -> None:
        raise struct.error("unpack requires a buffer of 4 bytes")

    monkeypatch.setattr(cio, "read_ply", boom)
    path = _ply_binary(tmp_path / "c.ply", _pts(3, 23))
    _refused(path, r"cannot be read \(error: unpack requires a buffer of 4 bytes\); the file may be damaged")


def test_a_lowered_count_is_refused_where_nothing_else_follows(tmp_path: Path) -> None:
    path = _ply_binary(tmp_path / "b.ply", _pts(400, 25))
    path.write_bytes(path.read_bytes().replace(b"element vertex 400", b"element vertex 40 "))
    _refused(path, r"holds 8640 bytes after the 40 vertices the header declares \(room for 360 more\)")
    head = _ply_header("ascii", 2, [("double", a) for a in "xyz"])  # 8 header lines
    path.write_bytes(head + b"1 2 3\n4 5 6\n\n7 8 9\n")
    assert _refused(path, "more rows follow the 2 vertices the header declares").line == 12
    path.write_bytes(head + b"1 2 3\n4 5 6\n\r\n  \n")  # blank lines after the data are fine
    assert len(read_cloud(path)) == 2
    pcd = _o3d_pcd(tmp_path / "b.pcd", _pts(100, 26), None)
    pcd.write_bytes(pcd.read_bytes().replace(b"WIDTH 100", b"WIDTH 99").replace(b"POINTS 100", b"POINTS 99"))
    _refused(pcd, r"holds 24 bytes after the 99 points the header declares \(room for 1 more\)")


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_14_with_extra_bytes_vlrs_and_evlrs_reads_exactly(tmp_path: Path, suffix: str) -> None:
    from laspy.vlrs.vlrlist import VLRList

    pts = _pts(200, 27)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.add_extra_dim(laspy.ExtraBytesParams(name="material", type=np.uint8))
    header.scales, header.offsets = np.full(3, 0.001), np.floor(pts.min(axis=0))
    header.vlrs.append(laspy.VLR(user_id="damwatch", record_id=1, description="t", record_data=b"x" * 100))
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts.T
    las.material = np.arange(200) % 7
    las.evlrs = VLRList([laspy.VLR(user_id="damwatch", record_id=2, description="e", record_data=b"y" * 500)])
    path = tmp_path / f"x{suffix}"
    las.write(str(path))
    np.testing.assert_allclose(read_cloud(path).points_m, pts, atol=1e-6)


def test_a_written_cloud_reads_back_exactly(tmp_path: Path) -> None:
    """The SfM stage's coloured PLY (write_cloud): the same points and colours through our
    reader and open3d's; without colours, none; an unwritable place is a damwatch error."""
    from damwatch.clouds.io import write_cloud
    from damwatch.errors import DamwatchError

    rng = np.random.default_rng(4)
    pts = rng.normal(size=(50, 3)) * 100.0
    rgb = rng.integers(0, 256, size=(50, 3), dtype=np.uint8)
    path = write_cloud(pts, rgb, tmp_path / "sub" / "cloud.ply")
    back = read_cloud(path)
    np.testing.assert_array_equal(back.points_m, pts)
    np.testing.assert_array_equal(back.colours, rgb)
    np.testing.assert_array_equal(o3d.t.io.read_point_cloud(str(path)).point["positions"].numpy(), pts)
    bare = read_cloud(write_cloud(pts, np.zeros((0, 3), np.uint8), tmp_path / "bare.ply"))
    assert bare.colours.shape == (0, 3)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DamwatchError, match="could not be written"):
        write_cloud(pts, rgb, tmp_path / "file" / "cloud.ply")
