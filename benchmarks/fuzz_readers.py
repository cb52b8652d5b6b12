"""Benchmark: a seeded mutation fuzzer over every damwatch reader that takes a user's file —
how many damaged files each one refuses cleanly, and how many crash, hang, raise an
uncaught exception or come back with wrong data.

Usage::

    python benchmarks/fuzz_readers.py [--cases 500] [--seed 0] \\
        [--readers clouds thermal images gcps] [--timeout-s 10] [--memory-gb 2] \\
        [--out benchmarks/results/fuzz_readers.json] [--keep /tmp/fuzz-keep]

Readers and their seed files (written once, small, under a temporary folder):

* ``clouds``: :func:`damwatch.clouds.io.read_cloud` on PLY (ascii, binary little- and
  big-endian), PCD (ascii, binary, binary_compressed; open3d's writer), XYZ, CSV, LAS 1.2,
  1.3, 1.4 and LAZ (laspy, lazrs): a few hundred float64 points at UTM-sized coordinates;
* ``thermal``: :func:`damwatch.thermal.read.read_thermal` on a 16-bit centi-kelvin TIFF, a
  float32 °C TIFF, a FLIR radiometric JPEG and a DJI R-JPEG stand-in (the tests' writers;
  read without DJI's SDK, so the seed itself is refused), and another R-JPEG stand-in read
  through the tests' stand-in SDK (``libdirp.so`` compiled from ``tests/_flir.py``, where a
  C compiler is found; run in damwatch's SDK worker process, as a real SDK is);
* ``images``: :func:`damwatch.ingest.dji.read_dji_metadata` and
  :func:`damwatch.detect.data.load_image` on a small wide JPEG with DJI EXIF/XMP metadata;
* ``gcps``: :func:`damwatch.sfm.gcps.read_gcp_table` (the twin's ``gcps.csv``),
  :func:`~damwatch.sfm.gcps.read_odm_gcp_list` (an ODM ``gcp_list.txt``) and
  :func:`~damwatch.sfm.gcps.read_metashape_markers` (a marker-projection CSV).

Each seed file gets ``--cases`` mutants, case ``k`` drawn from
``numpy.random.default_rng((seed, crc32(seed file name), k))``, so a run is reproducible:
byte flips (1–16 bytes), truncation at a random offset, truncation to the header,
insertion or deletion of a run of bytes, overwritten header numbers (a number token of the
first 40 lines of text, or of a PLY/PCD text header, set to −1, 0, 2³¹−1, 4·10⁹, 1e308 or
nan; packed values in a LAS header's point count, VLR count, offsets and scales; a TIFF IFD
entry's count or value; a JPEG segment's length, frame size or payload word), a duplicated
chunk, appended garbage and, for text, a dropped final newline, an inserted non-number
token and a deleted column.

Each mutant is read by a worker process (``--worker``: imports the readers once, caps its
own address space with ``RLIMIT_AS`` at ``--memory-gb``, reads one request per stdin line
and answers one JSON line each). Outcomes:

* ``accepted``: the reader returned, and the oracle found nothing wrong;
* ``accepted_wrong``: it returned, but (clouds) a truncated file came back with all of the
  seed's points (for text, only where the cut removed at least one whole line: a number cut
  short on the last line cannot be told from a shorter number), rows of exactly (0, 0, 0)
  appeared, a coordinate is not finite, or (LAS/LAZ) one lies outside the seed header's
  min/max by more than 3 scale steps (its own header's: a fault; only the seed's:
  ``accepted_changed``); (thermal) a finite temperature outside −60…500 °C, a
  median outside −60…150 °C, or no finite temperature; (images) a width or height ≤ 0, a
  non-finite or out-of-range latitude/longitude, an image tensor not of shape (3, H, W);
  (GCPs) a non-finite coordinate, a latitude/longitude out of range, a pixel outside its
  image (ODM) or negative (Metashape);
* ``accepted_changed``: (LAS/LAZ) it returned points inside the file's own header bounds
  but outside the seed's: the mutation changed the header's offset or scale and its
  bounds together, a file no reader can tell from a survey's true numbers (not a fault;
  counted and listed apart);
* ``refused``: a :class:`damwatch.errors.DamwatchError` on one line naming the file (its
  type and the internal exception it translates, if any, are counted);
  ``refused_unnamed`` where the message lacks the file's name, ``refused_multiline``
  where it spans lines;
* ``uncaught``: any other exception (type and the first 200 characters of the message);
* ``crash``: the worker died (return code or signal, and the tail of its stderr); it is
  restarted;
* ``hang``: no answer within ``--timeout-s``; the worker (and any child it started, e.g.
  the LAZ decoder) is killed and restarted;
* ``memory``: a ``MemoryError`` under the cap (also when a reader translated it into a
  refusal): the cap working, counted apart.

The JSON gives, per reader and seed file, the count of every outcome, a table of outcomes
by mutation, up to 5 examples of each outcome other than ``accepted``/``refused`` (case,
mutation, offset, message), the refusals' exception types and translated causes, cases,
wall time and cases per second; the totals; and :func:`machine`. ``--keep DIR`` copies
each case file of an outcome other than ``accepted``/``refused`` there, named
``<seed file stem>-<case>-<mutation>-<outcome><suffix>`` with a ``.json`` beside it
(mutation, offset, message), so that a fault can be reproduced. The exit status is 0
whatever is found: it is a benchmark; the last line gives the counts of faults.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import os
import re
import resource
import selectors
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.random import Generator

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

READER_GROUPS = ("clouds", "thermal", "images", "gcps")
OUTCOMES = (
    "accepted",
    "accepted_wrong",
    "accepted_changed",
    "refused",
    "refused_unnamed",
    "refused_multiline",
    "uncaught",
    "crash",
    "hang",
    "memory",
)
CLEAN = ("accepted", "refused")
MAX_EXAMPLES = 5
TEXT_NUMBERS = (b"-1", b"0", b"2147483647", b"4000000000", b"1e308", b"nan")
NON_NUMBERS = (b"abc", b"1.2.3", b"--", b"0x1F", b"1e", b"NaNx", b"\xe2\x88\x9e", b"\x00", b'"', b"1e99999")
TRUNCATIONS = ("truncate", "truncate_header")
BOUNDS_STEPS = 3
WORKER_START_S = 180.0

# Where the oracle's reference values come from: the seed read by the worker itself.
Facts = dict[str, Any]


# ============================================================================ seeds
@dataclass
class Seed:
    """One seed file and what the oracle knows of it.

    Attributes
    ----------
    group
        ``clouds``, ``thermal``, ``images`` or ``gcps``.
    reader
        The worker's reader key (:data:`WORKER_READERS`).
    path
        The seed file.
    kind
        ``text``, ``text_header`` (text header, binary body), ``las``, ``tiff`` or ``jpeg``.
    header_end
        Byte offset where the header ends (truncation to header only).
    last_line_start
        Text: offset of the last non-empty line (for the truncation oracle); else 0.
    las_bounds
        LAS/LAZ: (mins, maxs, scales) of the seed's header.
    ref
        The seed's own facts as the worker read them (set before fuzzing).
    """

    group: str
    reader: str
    path: Path
    kind: str
    header_end: int = 0
    last_line_start: int = 0
    las_bounds: tuple[list[float], list[float], list[float]] | None = None
    ref: Facts = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The seed's name in the JSON and the printed lines (``<reader>:<file>``)."""
        return f"{self.reader}:{self.path.name}"


def _utm_points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.array([500_000.0, 3_300_000.0, 300.0]) + rng.uniform(0.0, 60.0, (n, 3))
    return np.round(pts, 3)


def _text_header_end(data: bytes, marker: bytes) -> int:
    """Offset just after the line starting with ``marker`` (``end_header``, ``DATA``)."""
    for m in re.finditer(rb"[^\n]*\n", data):
        if m.group().startswith(marker):
            return m.end()
    return 0


def _last_line_start(data: bytes) -> int:
    body = data.rstrip(b"\r\n")
    return body.rfind(b"\n") + 1


def _first_line_end(data: bytes) -> int:
    return data.find(b"\n") + 1


def jpeg_segments(data: bytes) -> list[tuple[int, int, int]]:
    """``(marker, offset of 0xFF, segment length field)`` of each segment up to the first SOS."""
    out: list[tuple[int, int, int]] = []
    i = 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:
            i += 2
            continue
        (length,) = struct.unpack_from(">H", data, i + 2)
        out.append((marker, i, length))
        if marker == 0xDA:
            break
        i += 2 + length
    return out


def _jpeg_header_end(data: bytes) -> int:
    sos = [off for marker, off, _ in jpeg_segments(data) if marker == 0xDA]
    return sos[0] if sos else 2


def tiff_entries(data: bytes) -> tuple[str, list[tuple[int, int, int, int]]]:
    """Byte order and ``(offset, tag, type, count)`` of each entry of a classic TIFF's first IFD."""
    order = "<" if data[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack_from(order + "I", data, 4)
        (n,) = struct.unpack_from(order + "H", data, ifd)
        entries = []
        for k in range(n):
            at = ifd + 2 + 12 * k
            tag, typ, count = struct.unpack_from(order + "HHI", data, at)
            entries.append((at, tag, typ, count))
    except struct.error:
        return order, []
    return order, entries


def _tiff_header_end(data: bytes) -> int:
    """Where the first strip or tile of pixels starts (the header and IFD lie before)."""
    order, entries = tiff_entries(data)
    starts: list[int] = []
    for at, tag, typ, count in entries:
        if tag not in (273, 324):  # StripOffsets, TileOffsets
            continue
        size = 2 if typ == 3 else 4
        code = "H" if typ == 3 else "I"
        where = at + 8 if count * size <= 4 else struct.unpack_from(order + "I", data, at + 8)[0]
        starts += list(struct.unpack_from(order + code * count, data, where))
    return min(starts) if starts else 8


def _las_seed(folder: Path, name: str, version: str, point_format: int, n: int) -> Seed:
    import laspy

    pts = _utm_points(n, 3 + point_format)
    header = laspy.LasHeader(point_format=point_format, version=version)
    header.scales = np.full(3, 0.001)
    header.offsets = np.floor(pts.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    if "red" in las.point_format.dimension_names:
        rgb = np.random.default_rng(point_format).integers(0, 65536, (n, 3))
        las.red, las.green, las.blue = rgb.T
    path = folder / name
    las.write(str(path))
    head = laspy.read(str(path)).header
    bounds = ([float(v) for v in head.mins], [float(v) for v in head.maxs], [float(v) for v in head.scales])
    (offset_to_points,) = struct.unpack_from("<I", path.read_bytes(), 96)
    return Seed("clouds", "cloud", path, "las", header_end=offset_to_points, las_bounds=bounds)


def cloud_seeds(folder: Path, n: int = 300) -> list[Seed]:
    """PLY, PCD, XYZ, CSV, LAS 1.2/1.3/1.4 and LAZ of ``n`` UTM-sized float64 points."""
    import open3d as o3d

    pts = _utm_points(n, 1)
    seeds: list[Seed] = []

    def o3d_write(name: str, **kw: bool) -> Path:
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, o3d.core.float64))
        path = folder / name
        if not o3d.t.io.write_point_cloud(str(path), pc, **kw):
            raise OSError(f"open3d could not write {path}")
        return path

    for name, kw in (("ply_ascii.ply", {"write_ascii": True}), ("ply_binary_le.ply", {"write_ascii": False})):
        path = o3d_write(name, **kw)
        data = path.read_bytes()
        kind = "text" if kw["write_ascii"] else "text_header"
        end = _text_header_end(data, b"end_header")
        seeds.append(Seed("clouds", "cloud", path, kind, end, _last_line_start(data)))

    path = folder / "ply_binary_be.ply"
    head = f"ply\nformat binary_big_endian 1.0\nelement vertex {n}\n"
    head += "property double x\nproperty double y\nproperty double z\nend_header\n"
    path.write_bytes(head.encode("ascii") + pts.astype(">f8").tobytes())
    seeds.append(Seed("clouds", "cloud", path, "text_header", len(head)))

    for name, kw in (
        ("pcd_ascii.pcd", {"write_ascii": True}),
        ("pcd_binary.pcd", {"write_ascii": False}),
        ("pcd_binary_compressed.pcd", {"write_ascii": False, "compressed": True}),
    ):
        path = o3d_write(name, **kw)
        data = path.read_bytes()
        kind = "text" if kw["write_ascii"] else "text_header"
        seeds.append(
            Seed("clouds", "cloud", path, kind, _text_header_end(data, b"DATA"), _last_line_start(data))
        )

    for name, header, delimiter in (("cloud.xyz", "", " "), ("cloud.csv", "x,y,z\n", ",")):
        path = folder / name
        body = "".join(delimiter.join(f"{v:.3f}" for v in p) + "\n" for p in pts)
        path.write_text(header + body, encoding="ascii")
        data = path.read_bytes()
        seeds.append(Seed("clouds", "cloud", path, "text", _first_line_end(data), _last_line_start(data)))

    seeds += [
        _las_seed(folder, "las12.las", "1.2", 3, n),
        _las_seed(folder, "las13.las", "1.3", 1, n),
        _las_seed(folder, "las14.las", "1.4", 7, n),
        _las_seed(folder, "laz14.laz", "1.4", 6, n),
    ]
    return seeds


def thermal_seeds(folder: Path) -> list[Seed]:
    """Centi-kelvin and °C TIFFs, a FLIR radiometric JPEG, a DJI R-JPEG stand-in (64×80)."""
    import tifffile

    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))  # the tests' FLIR and DJI writers
    from damwatch.synth.thermal import write_thermal_tiff
    from tests._flir import write_dji_rjpeg_standin, write_flir_jpeg

    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:64, 0:80].astype(np.float64)
    celsius = 24.0 + 0.05 * xx - 0.03 * yy + 0.05 * rng.standard_normal(xx.shape)
    ck = write_thermal_tiff(celsius, folder / "ck_T.tif")
    c32 = folder / "c32_T.tif"
    tifffile.imwrite(c32, celsius.astype(np.float32))
    flir = folder / "flir_T.jpg"
    write_flir_jpeg(flir, celsius)
    dji = folder / "dji_rjpeg_T.jpg"
    write_dji_rjpeg_standin(dji)
    seeds = [Seed("thermal", "thermal", p, "tiff", _tiff_header_end(p.read_bytes())) for p in (ck, c32)]
    seeds += [Seed("thermal", "thermal", p, "jpeg", _jpeg_header_end(p.read_bytes())) for p in (flir, dji)]
    if os.environ.get(FAKE_DIRP_ENV):  # the same kind of file, read through the stand-in SDK
        sdk_file = folder / "dji_rjpeg_sdk_T.jpg"
        write_dji_rjpeg_standin(sdk_file)
        seeds.append(
            Seed("thermal", "thermal_sdk", sdk_file, "jpeg", _jpeg_header_end(sdk_file.read_bytes()))
        )
    return seeds


FAKE_DIRP_ENV = "DAMWATCH_FUZZ_FAKE_DIRP"
"""Names the tests' stand-in ``libdirp.so`` (built by :func:`build_fake_sdk`) to the workers."""


def build_fake_sdk(folder: Path) -> Path | None:
    """Compile the tests' stand-in DJI Thermal SDK into ``folder`` (``None`` without a C
    compiler) and name it to the workers started after (:data:`FAKE_DIRP_ENV`)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from tests._flir import build_fake_dirp

    folder.mkdir(parents=True, exist_ok=True)
    lib = build_fake_dirp(folder, cc) / "libdirp.so"
    os.environ[FAKE_DIRP_ENV] = str(lib)
    return lib


DJI_LAT, DJI_LON = 29.600123456789, 106.500987654321


def image_seeds(folder: Path) -> list[Seed]:
    """A 96×128 wide JPEG with DJI EXIF/XMP (the synth writer), for both image readers."""
    from datetime import datetime

    from damwatch.ingest.dji import ImageMetadata
    from damwatch.synth.dji_metadata import write_dji_jpeg

    meta = ImageMetadata(
        lat_deg=DJI_LAT,
        lon_deg=DJI_LON,
        abs_alt_m=350.12,
        rel_alt_m=80.05,
        gimbal_yaw_deg=-45.3,
        gimbal_pitch_deg=-89.9,
        gimbal_roll_deg=0.0,
        flight_yaw_deg=-44.8,
        flight_pitch_deg=-2.1,
        flight_roll_deg=1.3,
        rtk_flag=50,
        rtk_std_lon_m=0.012,
        rtk_std_lat_m=0.015,
        rtk_std_hgt_m=0.023,
        lrf_distance_m=87.5,
        lrf_target_lat_deg=29.6004,
        lrf_target_lon_deg=106.5012,
        lrf_target_abs_alt_m=270.1,
        camera_model="ZH20T",
        make="DJI",
        datetime_original=datetime(2024, 5, 1, 10, 30, 15),
        image_source="WideCamera",
    )
    image = np.random.default_rng(7).integers(0, 256, (96, 128, 3), dtype=np.uint8)
    seeds = []
    for reader in ("dji_metadata", "load_image"):
        path = write_dji_jpeg(folder / f"{reader}_DJI_0001_W.JPG", image, meta)
        seeds.append(Seed("images", reader, path, "jpeg", _jpeg_header_end(path.read_bytes())))
    return seeds


ODM_IMAGES = {"DJI_0001_W.JPG": (4056, 3040), "DJI_0002_W.JPG": (4056, 3040), "DJI_0003_W.JPG": (4056, 3040)}
ODM_EPSG = 32648  # UTM 48N, where DJI_LAT, DJI_LON lie


def gcp_seeds(folder: Path) -> list[Seed]:
    """The twin's ``gcps.csv`` form, an ODM ``gcp_list.txt`` and a Metashape marker CSV (6 GCPs)."""
    import pyproj

    rng = np.random.default_rng(11)
    n = 6
    local = rng.uniform(-100.0, 100.0, (n, 3)) + np.array([0.0, 0.0, 50.0])
    lat = DJI_LAT + local[:, 1] / 111_000.0
    lon = DJI_LON + local[:, 0] / 96_800.0
    h = 300.0 + local[:, 2]
    names = [f"GCP{k + 1:02d}" for k in range(n)]
    # As damwatch.synth.twin.write_csv writes the twin's gcps.csv: csv, "\n" line ends.
    rows = ["name,X,Y,Z,lat,lon,h,marker_id"]
    rows += [
        f"{names[k]},{local[k, 0]:.4f},{local[k, 1]:.4f},{local[k, 2]:.4f},"
        f"{lat[k]:.10f},{lon[k]:.10f},{h[k]:.4f},{k}"
        for k in range(n)
    ]
    table = folder / "gcps.csv"
    table.write_text("\n".join(rows) + "\n", encoding="utf-8")

    e, nn = pyproj.Transformer.from_crs(4326, ODM_EPSG, always_xy=True).transform(lon, lat)
    odm_rows = [f"EPSG:{ODM_EPSG}"]
    ms_rows = ["# marker,camera,x,y"]
    for image, (w, hh) in ODM_IMAGES.items():
        for k in range(n):
            u, v = rng.uniform(50.0, w - 50.0), rng.uniform(50.0, hh - 50.0)
            odm_rows.append(
                f"{e[k]:.4f} {nn[k]:.4f} {h[k]:.4f} {u - 0.5:.3f} {v - 0.5:.3f} {image} {names[k]}"
            )
            ms_rows.append(f"{names[k]},{image},{u:.3f},{v:.3f}")
    odm = folder / "gcp_list.txt"
    odm.write_text("\n".join(odm_rows) + "\n", encoding="utf-8")
    markers = folder / "markers.csv"
    markers.write_text("\n".join(ms_rows) + "\n", encoding="utf-8")
    seeds = []
    for reader, path in (("gcp_table", table), ("odm_gcp_list", odm), ("metashape_markers", markers)):
        data = path.read_bytes()
        seeds.append(Seed("gcps", reader, path, "text", _first_line_end(data), _last_line_start(data)))
    return seeds


SEED_WRITERS: dict[str, Callable[[Path], list[Seed]]] = {
    "clouds": cloud_seeds,
    "thermal": thermal_seeds,
    "images": image_seeds,
    "gcps": gcp_seeds,
}


# ============================================================================ mutations
@dataclass(frozen=True)
class Mutation:
    """What was done to a seed file: the mutation's name, the byte offset it acted at, details."""

    name: str
    offset: int
    detail: str = ""


def mutations_for(kind: str) -> tuple[str, ...]:
    """The mutations that apply to a seed of this kind."""
    common = (
        "flip_bytes",
        "truncate",
        "truncate_header",
        "insert_bytes",
        "delete_bytes",
        "header_numbers",
        "duplicate_chunk",
        "append_garbage",
    )
    if kind == "text":
        return (*common, "drop_final_newline", "insert_token", "delete_column")
    return common


def _offset(rng: Generator, size: int, header_end: int) -> int:
    """A byte offset: half the time in the header (at least the first 64 bytes), else anywhere."""
    if size <= 1:
        return 0
    top = max(min(size, max(header_end, 64)), 1) if rng.random() < 0.5 else size
    return int(rng.integers(0, top))


def _flip(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    out = bytearray(data)
    k = int(rng.integers(1, 17))
    offsets = sorted(_offset(rng, len(out), seed.header_end) for _ in range(k))
    for at in offsets:
        out[at] ^= int(rng.integers(1, 256))
    return bytes(out), Mutation("flip_bytes", offsets[0], f"{k} bytes at {offsets}")


def _truncate(data: bytes, rng: Generator, _seed: Seed) -> tuple[bytes, Mutation]:
    at = int(rng.integers(0, len(data)))
    return data[:at], Mutation("truncate", at, f"kept {at} of {len(data)} bytes")


def _truncate_header(data: bytes, _rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    return data[: seed.header_end], Mutation("truncate_header", seed.header_end, "kept the header only")


def _insert(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    at = _offset(rng, len(data) + 1, seed.header_end)
    run = rng.integers(0, 256, int(rng.integers(1, 257)), dtype=np.uint8).tobytes()
    return data[:at] + run + data[at:], Mutation("insert_bytes", at, f"{len(run)} random bytes")


def _delete(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    at = _offset(rng, len(data), seed.header_end)
    k = int(rng.integers(1, 257))
    return data[:at] + data[at + k :], Mutation("delete_bytes", at, f"{len(data[at : at + k])} bytes")


def _duplicate(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    at = _offset(rng, len(data), seed.header_end)
    chunk = data[at : at + int(rng.integers(1, 1025))]
    to = int(rng.integers(0, len(data) + 1)) if rng.random() < 0.5 else at + len(chunk)
    detail = f"{len(chunk)} bytes from {at} inserted at {to}"
    return data[:to] + chunk + data[to:], Mutation("duplicate_chunk", to, detail)


def _append(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    k = int(rng.integers(1, 4097))
    if seed.kind == "text" and rng.random() < 0.5:
        alphabet = np.frombuffer(b"0123456789.,;-+eE \t\nabcnaNIf#", dtype=np.uint8)
        garbage = rng.choice(alphabet, k).tobytes()
        what = "text garbage"
    else:
        garbage = rng.integers(0, 256, k, dtype=np.uint8).tobytes()
        what = "random bytes"
    return data + garbage, Mutation("append_garbage", len(data), f"{k} {what}")


_NUMBER = re.compile(rb"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def _text_numbers(data: bytes, rng: Generator, region_end: int) -> tuple[bytes, Mutation]:
    hits = list(_NUMBER.finditer(data, 0, region_end))
    if not hits:
        return data, Mutation("header_numbers", 0, "no number token in the header (unchanged)")
    m = hits[int(rng.integers(0, len(hits)))]
    new = TEXT_NUMBERS[int(rng.integers(0, len(TEXT_NUMBERS)))]
    line = data.count(b"\n", 0, m.start()) + 1
    detail = f"line {line}: {m.group().decode('latin-1')} -> {new.decode()}"
    return data[: m.start()] + new + data[m.end() :], Mutation("header_numbers", m.start(), detail)


def _las_fields(data: bytes) -> list[tuple[int, str, str]]:
    fields = [
        (94, "<H", "header_size"),
        (96, "<I", "offset_to_points"),
        (100, "<I", "vlr_count"),
        (104, "<B", "point_format"),
        (105, "<H", "record_length"),
        (107, "<I", "legacy_point_count"),
        *((131 + 8 * k, "<d", f"scale_{a}") for k, a in enumerate("xyz")),
        *((155 + 8 * k, "<d", f"offset_{a}") for k, a in enumerate("xyz")),
    ]
    if data[25:26] == b"\x04":  # LAS 1.4
        fields += [(235, "<Q", "evlr_start"), (243, "<I", "evlr_count"), (247, "<Q", "point_count_64")]
    return [f for f in fields if f[0] + struct.calcsize(f[1]) <= len(data)]


def _las_numbers(data: bytes, rng: Generator) -> tuple[bytes, Mutation]:
    fields = _las_fields(data)
    if not fields:
        return data, Mutation("header_numbers", 0, "header too short (unchanged)")
    at, code, name = fields[int(rng.integers(0, len(fields)))]
    (old,) = struct.unpack_from(code, data, at)
    value: float | int
    if code == "<d":
        doubles = [0.0, -0.001, 1e-300, 1e308, float("nan"), float("inf"), -float("inf"), old * 10.0, -old]
        doubles.append(float(10.0 ** rng.uniform(-6, 7)))
        value = doubles[int(rng.integers(0, len(doubles)))]
    else:
        top = 2 ** (8 * struct.calcsize(code)) - 1
        ints = [0, 1, old - 1, old + 1, 2 * old, 2**31 - 1, 4_000_000_000, top]
        ints.append(int(rng.integers(0, min(top, 2**62) + 1)))
        if code == "<B":
            ints += [old | 0x80, old | 0x40, 11]
        value = min(max(ints[int(rng.integers(0, len(ints)))], 0), top)
    out = bytearray(data)
    struct.pack_into(code, out, at, value)
    return bytes(out), Mutation("header_numbers", at, f"{name}: {old} -> {value}")


def _tiff_numbers(data: bytes, rng: Generator) -> tuple[bytes, Mutation]:
    order, entries = tiff_entries(data)
    if not entries:
        return _binary_words(data, rng, "no IFD")
    at, tag, typ, count = entries[int(rng.integers(0, len(entries)))]
    what = "count" if rng.random() < 0.4 else "value"
    choices = [0, 1, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, len(data), len(data) + 1, int(rng.integers(0, 2**32))]
    value = choices[int(rng.integers(0, len(choices)))]
    out = bytearray(data)
    where = at + 4 if what == "count" else at + 8
    if what == "value" and typ == 3 and count == 1:  # a SHORT value sits in the first 2 bytes
        struct.pack_into(order + "H", out, where, value & 0xFFFF)
    else:
        struct.pack_into(order + "I", out, where, value)
    return bytes(out), Mutation("header_numbers", where, f"IFD tag {tag} (type {typ}) {what} -> {value}")


def _binary_words(data: bytes, rng: Generator, why: str) -> tuple[bytes, Mutation]:
    at = int(rng.integers(0, max(min(len(data), 512) - 4, 1)))
    value = [0, 0xFFFFFFFF, 0x7FFFFFFF, int(rng.integers(0, 2**32))][int(rng.integers(0, 4))]
    out = bytearray(data)
    if at + 4 <= len(out):
        struct.pack_into(">I", out, at, value)
    return bytes(out), Mutation("header_numbers", at, f"{why}: word -> {value:#x}")


def _jpeg_numbers(data: bytes, rng: Generator) -> tuple[bytes, Mutation]:
    segments = jpeg_segments(data)
    if not segments:
        return _binary_words(data, rng, "no JPEG segments")
    marker, at, length = segments[int(rng.integers(0, len(segments)))]
    out = bytearray(data)
    pick = rng.random()
    if marker in (0xC0, 0xC1, 0xC2) and pick < 0.5:  # frame height or width
        where = at + 5 + 2 * int(rng.integers(0, 2))
        value = [0, 1, 0xFFFF, 0x7FFF][int(rng.integers(0, 4))]
        struct.pack_into(">H", out, where, value)
        detail = f"SOF{marker - 0xC0} {'height' if where == at + 5 else 'width'} -> {value}"
    elif pick < 0.75 or length < 8:  # the segment's length
        where = at + 2
        value = [0, 1, 2, 0xFFFF, max(length - 1, 0), min(length + 1, 0xFFFF)][int(rng.integers(0, 6))]
        struct.pack_into(">H", out, where, value)
        detail = f"APP/marker 0x{marker:02X} length {length} -> {value}"
    else:  # a 4-byte word inside the payload (FLIR directory, EXIF offsets, APP3 raw data)
        where = at + 4 + int(rng.integers(0, max(length - 6, 1)))
        value = [0, 0xFFFFFFFF, 0x7FFFFFFF, int(rng.integers(0, 2**32))][int(rng.integers(0, 4))]
        if where + 4 <= len(out):
            struct.pack_into(">I", out, where, value)
        detail = f"marker 0x{marker:02X} payload word at +{where - at} -> {value:#x}"
    return bytes(out), Mutation("header_numbers", where, detail)


def _header_numbers(data: bytes, rng: Generator, seed: Seed) -> tuple[bytes, Mutation]:
    if seed.kind == "las":
        return _las_numbers(data, rng)
    if seed.kind == "tiff":
        return _tiff_numbers(data, rng)
    if seed.kind == "jpeg":
        return _jpeg_numbers(data, rng)
    if seed.kind == "text_header":
        return _text_numbers(data, rng, seed.header_end)
    forty = [m.end() for m in re.finditer(rb"\n", data)][:40]
    return _text_numbers(data, rng, forty[-1] if forty else len(data))


def _drop_final_newline(data: bytes, _rng: Generator, _seed: Seed) -> tuple[bytes, Mutation]:
    out = data.rstrip(b"\r\n")
    return out, Mutation("drop_final_newline", len(out), f"removed {len(data) - len(out)} bytes")


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def _separator(line: bytes) -> bytes:
    for sep in (b",", b";", b"\t"):
        if sep in line:
            return sep
    return b" "


def _insert_token(data: bytes, rng: Generator, _seed: Seed) -> tuple[bytes, Mutation]:
    lines = _lines(data)
    if not lines:
        return data, Mutation("insert_token", 0, "empty file (unchanged)")
    k = int(rng.integers(0, len(lines)))
    line = lines[k]
    sep = _separator(line)
    body = line.rstrip(b"\r\n")
    cells = body.split(sep)
    token = NON_NUMBERS[int(rng.integers(0, len(NON_NUMBERS)))]
    if rng.random() < 0.5:  # replace a cell
        j = int(rng.integers(0, len(cells)))
        cells[j] = token
        how = f"replaced cell {j}"
    else:  # insert a new cell
        j = int(rng.integers(0, len(cells) + 1))
        cells.insert(j, token)
        how = f"inserted as cell {j}"
    lines[k] = sep.join(cells) + line[len(body) :]
    at = sum(len(x) for x in lines[:k])
    detail = f"line {k + 1}: {token!r} {how}"
    return b"".join(lines), Mutation("insert_token", at, detail)


def _delete_column(data: bytes, rng: Generator, _seed: Seed) -> tuple[bytes, Mutation]:
    lines = _lines(data)
    if not lines:
        return data, Mutation("delete_column", 0, "empty file (unchanged)")
    width = max(len(x.rstrip(b"\r\n").split(_separator(x))) for x in lines)
    j = int(rng.integers(0, width))
    one = rng.random() < 0.5
    k = int(rng.integers(0, len(lines)))
    targets = [k] if one else range(len(lines))
    for i in targets:
        line = lines[i]
        body = line.rstrip(b"\r\n")
        sep = _separator(line)
        cells = body.split(sep)
        if j < len(cells):
            del cells[j]
        lines[i] = sep.join(cells) + line[len(body) :]
    at = sum(len(x) for x in lines[:k]) if one else 0
    detail = f"column {j} of line {k + 1}" if one else f"column {j} of every line"
    return b"".join(lines), Mutation("delete_column", at, detail)


MUTATORS: dict[str, Callable[[bytes, Generator, Seed], tuple[bytes, Mutation]]] = {
    "flip_bytes": _flip,
    "truncate": _truncate,
    "truncate_header": _truncate_header,
    "insert_bytes": _insert,
    "delete_bytes": _delete,
    "header_numbers": _header_numbers,
    "duplicate_chunk": _duplicate,
    "append_garbage": _append,
    "drop_final_newline": _drop_final_newline,
    "insert_token": _insert_token,
    "delete_column": _delete_column,
}


def case_rng(seed: int, seed_file: str, case: int) -> Generator:
    """The generator of one case: ``default_rng((seed, crc32(seed file name), case))``."""
    return np.random.default_rng((seed, zlib.crc32(seed_file.encode("utf-8")), case))


def mutate(data: bytes, seed: Seed, rng: Generator) -> tuple[bytes, Mutation]:
    """One mutant of a seed file's bytes, drawn with ``rng``."""
    names = mutations_for(seed.kind)
    name = names[int(rng.integers(0, len(names)))]
    return MUTATORS[name](data, rng, seed)


# ============================================================================ the oracle
def _cloud_wrong(facts: Facts, seed: Seed, mutation: Mutation) -> str | None:
    ref = seed.ref
    if facts["nonfinite"]:
        return f"{facts['nonfinite']} point(s) with a non-finite coordinate"
    if facts["zero_rows"] > ref.get("zero_rows", 0):
        return f"{facts['zero_rows']} rows of exactly (0, 0, 0) (the seed has {ref.get('zero_rows', 0)})"
    whole_line_cut = seed.kind != "text" or mutation.offset < seed.last_line_start
    if mutation.name in TRUNCATIONS and whole_line_cut and "n" in ref and facts["n"] >= ref["n"]:
        return f"truncated at byte {mutation.offset} but all {facts['n']} points came back"
    if seed.las_bounds is not None and facts["n"]:
        return _outside(facts, facts["header_bounds"], "its own")
    return None


def _outside(facts: Facts, bounds: Any, whose: str) -> str | None:
    """Where an accepted LAS/LAZ's points lie beyond ``bounds`` (mins, maxs, scales) by more
    than :data:`BOUNDS_STEPS` scale steps, or None."""
    lo, hi = np.asarray(facts["mins"]), np.asarray(facts["maxs"])
    mins, maxs, scales = (np.asarray(v) for v in bounds)
    tol = BOUNDS_STEPS * np.abs(scales) + 1e-9 * np.abs(maxs)
    if np.any(lo < mins - tol) or np.any(hi > maxs + tol):
        box = f"{mins.tolist()}…{maxs.tolist()}"
        return f"coordinates {lo.tolist()}…{hi.tolist()} outside {whose} header's {box}"
    return None


def _las_changed(facts: Facts, seed: Seed) -> str | None:
    """An accepted LAS/LAZ whose points lie inside its own header's bounds but not the
    seed's: the mutation changed the header's offset or scale and its bounds together,
    which no reader can tell from a survey's true numbers (``accepted_changed``)."""
    if seed.las_bounds is None or not facts["n"]:
        return None
    return _outside(facts, seed.las_bounds, "the seed")


def _thermal_wrong(facts: Facts) -> str | None:
    if facts["n_finite"] == 0:
        return "no finite temperature"
    if facts["min_c"] < -60.0 or facts["max_c"] > 500.0:
        return f"temperatures {facts['min_c']:.6g}…{facts['max_c']:.6g} °C outside −60…500 °C"
    if not -60.0 <= facts["median_c"] <= 150.0:
        return f"median {facts['median_c']:.6g} °C outside −60…150 °C"
    return None


def _latlon_wrong(lat: float | None, lon: float | None) -> str | None:
    if lat is None or lon is None:
        return None
    if not (np.isfinite(lat) and np.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        return f"position ({lat}, {lon}) is not a finite latitude, longitude"
    return None


def _image_wrong(facts: Facts) -> str | None:
    if "shape" in facts:
        shape = facts["shape"]
        if len(shape) != 3 or shape[0] != 3 or shape[1] <= 0 or shape[2] <= 0:
            return f"image tensor of shape {shape}"
        if not facts["finite"]:
            return "image tensor holds non-finite values"
        return None
    if facts["width"] is None or facts["height"] is None or facts["width"] <= 0 or facts["height"] <= 0:
        return f"width {facts['width']}, height {facts['height']}"
    return _latlon_wrong(facts["lat"], facts["lon"])


def _gcp_wrong(facts: Facts) -> str | None:
    if not facts["finite"]:
        return "a non-finite coordinate or pixel"
    for lat, lon in facts.get("latlon", []):
        if (why := _latlon_wrong(lat, lon)) is not None:
            return why
    if facts.get("pixel_outside"):
        return f"{facts['pixel_outside']} pixel(s) outside the image"
    if facts.get("negative_pixels"):
        return f"{facts['negative_pixels']} negative pixel(s)"
    return None


def accepted_wrong(facts: Facts, seed: Seed, mutation: Mutation) -> str | None:
    """Why an accepted mutant's result is wrong, or None (see the module for the checks)."""
    if seed.group == "clouds":
        return _cloud_wrong(facts, seed, mutation)
    if seed.group == "thermal":
        return _thermal_wrong(facts)
    if seed.group == "images":
        return _image_wrong(facts)
    return _gcp_wrong(facts)


def _refused_outcome(result: dict[str, Any], case_path: Path) -> tuple[str, str]:
    text = f"{result['type']}: {result['message']}"
    if result.get("memory"):
        return "memory", text[:200]
    if "\n" in result["message"]:
        return "refused_multiline", text[:400]
    if case_path.name not in result["message"]:
        return "refused_unnamed", text[:400]
    return "refused", text[:200]


def _accepted_outcome(facts: Facts, seed: Seed, mutation: Mutation) -> tuple[str, str]:
    if (why := accepted_wrong(facts, seed, mutation)) is not None:
        return "accepted_wrong", why
    if (why := _las_changed(facts, seed)) is not None:
        return "accepted_changed", why
    return "accepted", ""


def classify(result: dict[str, Any], seed: Seed, mutation: Mutation, case_path: Path) -> tuple[str, str]:
    """The outcome of one case (:data:`OUTCOMES`) and its message, from the worker's answer."""
    status = result["status"]
    if status == "ok":
        return _accepted_outcome(result["facts"], seed, mutation)
    if status == "refused":
        return _refused_outcome(result, case_path)
    if status == "memory":
        return "memory", f"MemoryError: {result['message']}"[:200]
    if status == "uncaught":
        return "uncaught", f"{result['type']}: {result['message']}"[:200]
    if status == "crash":
        tail = result.get("stderr_tail", "")
        return "crash", f"worker died ({result['how']}); stderr: {tail}"[:600]
    if status == "hang":
        return "hang", f"no answer in {result['timeout_s']} s"
    raise ValueError(f"unknown worker status {status!r}")


# ============================================================================ the worker
def _vm_bytes() -> int:
    text = Path("/proc/self/status").read_text(encoding="ascii")
    match = re.search(r"VmSize:\s+(\d+) kB", text)
    return int(match.group(1)) * 1024 if match else 0


def _cloud_facts(path: Path) -> Facts:
    from damwatch.clouds.io import read_cloud

    pts = read_cloud(path).points_m
    finite = np.all(np.isfinite(pts), axis=1)
    good = pts[finite]
    facts: Facts = {
        "n": len(pts),
        "nonfinite": int((~finite).sum()),
        "zero_rows": int(np.all(pts == 0.0, axis=1).sum()),
        "mins": good.min(axis=0).tolist() if len(good) else [],
        "maxs": good.max(axis=0).tolist() if len(good) else [],
    }
    if path.suffix.lower() in (".las", ".laz"):  # the bounds this file's own header states
        from damwatch.clouds.las import read_las_header

        head = read_las_header(path)
        facts["header_bounds"] = [list(head.mins), list(head.maxs), list(head.scales)]
    return facts


def _thermal_facts(path: Path) -> Facts:
    from damwatch.thermal.read import read_thermal

    return _temperature_facts(read_thermal(path, None).celsius)


def _temperature_facts(celsius: Any) -> Facts:
    c = np.asarray(celsius, dtype=np.float64)
    good = c[np.isfinite(c)]
    if not good.size:
        return {"n_finite": 0, "shape": list(c.shape)}
    return {
        "n_finite": int(good.size),
        "shape": list(c.shape),
        "min_c": float(good.min()),
        "max_c": float(good.max()),
        "median_c": float(np.median(good)),
    }


def _thermal_sdk_facts(path: Path) -> Facts:
    from damwatch.params import ThermalParams
    from damwatch.thermal.read import read_thermal

    return _temperature_facts(read_thermal(path, ThermalParams(dji_sdk=os.environ[FAKE_DIRP_ENV])).celsius)


def _dji_facts(path: Path) -> Facts:
    from damwatch.ingest.dji import read_dji_metadata

    meta = read_dji_metadata(path)
    return {"width": meta.width, "height": meta.height, "lat": meta.lat_deg, "lon": meta.lon_deg}


def _load_image_facts(path: Path) -> Facts:
    from damwatch.detect.data import load_image

    image = load_image(path)
    return {"shape": list(image.shape), "finite": bool(image.isfinite().all())}


def _gcp_table_facts(path: Path) -> Facts:
    from damwatch.sfm.gcps import read_gcp_table

    gcps = read_gcp_table(path)
    local = np.array([g.local_m for g in gcps], dtype=np.float64)
    geo = np.array([g.geodetic for g in gcps if g.geodetic is not None], dtype=np.float64).reshape(-1, 3)
    return {
        "n": len(gcps),
        "finite": bool(np.isfinite(local).all() and np.isfinite(geo).all()),
        "latlon": geo[:, :2].tolist(),
    }


def _odm_facts(path: Path) -> Facts:
    from damwatch.sfm.gcps import read_odm_gcp_list

    odm = read_odm_gcp_list(path, image_sizes=ODM_IMAGES, image_positions=(DJI_LAT, DJI_LON))
    geo = np.array([r.geo for r in odm.rows], dtype=np.float64).reshape(-1, 3)
    px = np.array([(r.observation.u_px, r.observation.v_px) for r in odm.rows], dtype=np.float64).reshape(
        -1, 2
    )
    size = np.array([ODM_IMAGES.get(Path(r.observation.image).name, (0, 0)) for r in odm.rows]).reshape(-1, 2)
    outside = int(np.any((px < 0) | (px > size), axis=1).sum())
    return {
        "n": len(odm.rows),
        "skipped": len(odm.skipped),
        "finite": bool(np.isfinite(geo).all() and np.isfinite(px).all()),
        "pixel_outside": outside,
    }


def _metashape_facts(path: Path) -> Facts:
    from damwatch.sfm.gcps import read_metashape_markers

    obs = read_metashape_markers(path)
    px = np.array([(o.u_px, o.v_px) for o in obs], dtype=np.float64).reshape(-1, 2)
    return {
        "n": len(obs),
        "finite": bool(np.isfinite(px).all()),
        "negative_pixels": int((px < 0).any(axis=1).sum()),
    }


WORKER_READERS: dict[str, Callable[[Path], Facts]] = {
    "cloud": _cloud_facts,
    "thermal": _thermal_facts,
    "thermal_sdk": _thermal_sdk_facts,
    "dji_metadata": _dji_facts,
    "load_image": _load_image_facts,
    "gcp_table": _gcp_table_facts,
    "odm_gcp_list": _odm_facts,
    "metashape_markers": _metashape_facts,
}


def _chain(exc: BaseException) -> list[BaseException]:
    out: list[BaseException] = []
    cur: BaseException | None = exc
    while cur is not None and cur not in out:
        out.append(cur)
        cur = cur.__cause__ or cur.__context__
    return out


def run_one(reader: str, path: Path) -> dict[str, Any]:
    """Read one file with one reader and describe what happened (the worker's answer)."""
    from damwatch.errors import DamwatchError

    try:
        return {"status": "ok", "facts": WORKER_READERS[reader](path)}
    except DamwatchError as exc:
        chain = _chain(exc)[1:]
        cause = next((type(c).__name__ for c in chain if not isinstance(c, DamwatchError)), None)
        return {
            "status": "refused",
            "type": type(exc).__name__,
            "message": str(exc),
            "cause": cause,
            "memory": any(isinstance(c, MemoryError) for c in chain),
        }
    except MemoryError as exc:
        return {"status": "memory", "message": str(exc)[:200]}
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # everything else is a reader's fault, SystemExit included
        return {"status": "uncaught", "type": type(exc).__name__, "message": str(exc)[:200]}


def worker_main(memory_gb: float) -> None:
    """The ``--worker`` loop: import the readers, cap the address space, answer stdin lines.

    Each request line is JSON ``{"reader": key, "path": file}``; each answer one JSON line.
    The first line written is ``{"ready": true, "vm_bytes": …, "cap_bytes": …}``.
    """
    os.environ.pop("DAMWATCH_DJI_TSDK", None)  # R-JPEGs are read without DJI's SDK
    faulthandler.enable()  # a crash leaves its traceback in the worker's stderr (the crash's message)
    import torch

    import damwatch.clouds.io
    import damwatch.detect.data
    import damwatch.ingest.dji
    import damwatch.sfm.gcps
    import damwatch.thermal.read  # noqa: F401

    torch.set_num_threads(1)
    vm = _vm_bytes()
    cap = int(memory_gb * 2**30)
    cap = max(cap, vm + 2**28)  # never below what the imports already mapped, plus 256 MiB
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    answers = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)  # whatever a reader prints goes to stderr, not into the answers
    sys.stdout = sys.stderr
    answers.write(json.dumps({"ready": True, "vm_bytes": vm, "cap_bytes": cap}) + "\n")
    for line in sys.stdin:
        if not line.strip():
            continue
        request = json.loads(line)
        answer = run_one(request["reader"], Path(request["path"]))
        answers.write(json.dumps(answer, default=str) + "\n")


class Worker:
    """The worker subprocess, restarted after a crash or a hang."""

    def __init__(self, memory_gb: float, log: Path) -> None:
        self.memory_gb = memory_gb
        self.log = log
        self.proc: subprocess.Popen[bytes] | None = None
        self.restarts = -1
        self.ready: dict[str, Any] = {}
        self.start_s = 0.0
        self._buffer = b""

    def start(self) -> None:
        """Start a worker and wait for its ready line."""
        t0 = time.perf_counter()
        env = os.environ | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        with self.log.open("ab") as err:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    str(Path(__file__).resolve()),
                    "--worker",
                    "--memory-gb",
                    str(self.memory_gb),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                start_new_session=True,  # a hang kills the worker's whole group (the LAZ child too)
                env=env,
            )
        self.restarts += 1
        self._buffer = b""
        line = self._read_line(WORKER_START_S)
        if not line:
            raise RuntimeError(f"the fuzz worker did not start; see {self.log}")
        self.ready = json.loads(line)
        self.start_s += time.perf_counter() - t0

    def _read_line(self, timeout_s: float) -> bytes | None:
        """One line from the worker; None after ``timeout_s``, ``b""`` at end of file (it died)."""
        assert self.proc is not None and self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in self._buffer:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    return None
                chunk = os.read(fd, 65536)
                if not chunk:
                    return b""
                self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line

    def _kill(self, *, dying: bool = False) -> int | None:
        """Kill the worker's process group; its return code (``dying``: let it end by itself first)."""
        assert self.proc is not None
        rc: int | None = None
        if dying:  # its pipe closed: it is exiting, so its own status (signal) is the one to record
            with contextlib.suppress(subprocess.TimeoutExpired):
                rc = self.proc.wait(timeout=10)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)  # also any child left, e.g. the LAZ decoder
        if rc is None:
            rc = self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None:
                pipe.close()
        return rc

    def ask(self, reader: str, path: Path, timeout_s: float) -> dict[str, Any]:
        """Read ``path`` with ``reader`` in the worker; a crash or hang restarts it."""
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        assert self.proc is not None and self.proc.stdin is not None
        log_at = self.log.stat().st_size
        try:
            self.proc.stdin.write((json.dumps({"reader": reader, "path": str(path)}) + "\n").encode("utf-8"))
            self.proc.stdin.flush()
            line = self._read_line(timeout_s)
        except OSError:  # BrokenPipeError: it died before reading the request
            line = b""
        if line:
            return dict(json.loads(line))
        hung = line is None  # no answer in time; b"": its end of the pipe closed, it died
        rc = self._kill(dying=not hung)
        answer: dict[str, Any]
        if hung:
            answer = {"status": "hang", "timeout_s": timeout_s}
        else:
            how = f"signal {signal.Signals(-rc).name}" if rc is not None and rc < 0 else f"exit status {rc}"
            with self.log.open("rb") as fh:
                fh.seek(log_at)
                tail = " ".join(fh.read().decode("utf-8", "replace").split())[-400:]
            answer = {"status": "crash", "how": how, "returncode": rc, "stderr_tail": tail}
        self.start()
        return answer

    def close(self) -> None:
        """Stop the worker (end of input, then a kill if it lingers)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._kill()


# ============================================================================ the run
def _seed_record(seed: Seed, seed_result: dict[str, Any]) -> dict[str, Any]:
    return {
        "reader": seed.reader,
        "seed_file": seed.path.name,
        "seed_kind": seed.kind,
        "seed_bytes": seed.path.stat().st_size,
        "seed_result": seed_result,
        "counts": dict.fromkeys(OUTCOMES, 0),
        "by_mutation": {},
        "refused_types": Counter(),
        "refused_causes": Counter(),
        "examples": {},
    }


def fuzz_seed(
    seed: Seed, worker: Worker, cases: int, rng_seed: int, timeout_s: float, work: Path, keep: Path | None
) -> dict[str, Any]:
    """Run ``cases`` mutants of one seed file through the worker; the seed's JSON record."""
    first = worker.ask(seed.reader, seed.path, timeout_s)
    if first["status"] == "ok":
        seed.ref = first["facts"]
    rec = _seed_record(seed, first)
    data = seed.path.read_bytes()
    case_dir = work / "case"
    case_dir.mkdir(exist_ok=True)
    case_path = case_dir / seed.path.name
    t0 = time.perf_counter()
    for case in range(cases):
        mutant, mutation = mutate(data, seed, case_rng(rng_seed, seed.path.name, case))
        case_path.write_bytes(mutant)
        result = worker.ask(seed.reader, case_path, timeout_s)
        outcome, message = classify(result, seed, mutation, case_path)
        rec["counts"][outcome] += 1
        by = rec["by_mutation"].setdefault(mutation.name, Counter())
        by[outcome] += 1
        if result["status"] == "refused":
            rec["refused_types"][result["type"]] += 1
            if result.get("cause"):
                rec["refused_causes"][result["cause"]] += 1
        if outcome in CLEAN:
            continue
        example = {
            "case": case,
            "mutation": mutation.name,
            "offset": mutation.offset,
            "detail": mutation.detail,
            "message": message,
        }
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            kept = keep / f"{seed.path.stem}-{case:04d}-{mutation.name}-{outcome}{seed.path.suffix}"
            shutil.copyfile(case_path, kept)
            sidecar = {"reader": seed.reader, "seed_file": seed.path.name, "outcome": outcome, **example}
            kept.with_name(kept.name + ".json").write_text(
                json.dumps(sidecar, indent=2) + "\n", encoding="utf-8"
            )
            example["kept"] = str(kept)
        examples = rec["examples"].setdefault(outcome, [])
        if len(examples) < MAX_EXAMPLES:
            examples.append(example)
    wall = time.perf_counter() - t0
    rec["cases"] = cases
    rec["wall_s"] = wall
    rec["cases_per_s"] = cases / wall if wall > 0 else None
    rec["by_mutation"] = {k: dict(v) for k, v in sorted(rec["by_mutation"].items())}
    rec["refused_types"] = dict(rec["refused_types"].most_common())
    rec["refused_causes"] = dict(rec["refused_causes"].most_common())
    return rec


def summary_line(label: str, rec: dict[str, Any]) -> str:
    """``reader:file: N cases in T s — outcome count, …`` (outcomes with a count only)."""
    counts = ", ".join(f"{k} {v}" for k, v in rec["counts"].items() if v)
    return f"{label}: {rec['cases']} cases in {rec['wall_s']:.1f} s — {counts}"


def totals(doc_readers: dict[str, dict[str, dict[str, Any]]]) -> dict[str, int]:
    """Every outcome's count over all readers and seed files, and ``cases``."""
    out = dict.fromkeys(OUTCOMES, 0)
    cases = 0
    for seeds in doc_readers.values():
        for rec in seeds.values():
            cases += rec["cases"]
            for k, v in rec["counts"].items():
                out[k] += v
    return {"cases": cases, **out}


def final_line(t: dict[str, int]) -> str:
    """``N cases: X crashes, Y hangs, Z uncaught, W accepted-but-wrong`` and the other faults."""
    line = (
        f"{t['cases']} cases: {t['crash']} crashes, {t['hang']} hangs, {t['uncaught']} uncaught, "
        f"{t['accepted_wrong']} accepted-but-wrong"
    )
    return line + (
        f" (also {t['refused_unnamed']} refused-unnamed, {t['refused_multiline']} refused-multiline, "
        f"{t['memory']} memory, {t['accepted_changed']} accepted with a consistently changed LAS header)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--cases", type=int, default=500, help="mutants per seed file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--readers", nargs="+", choices=READER_GROUPS, default=list(READER_GROUPS))
    ap.add_argument("--timeout-s", type=float, default=10.0, help="per case")
    ap.add_argument("--memory-gb", type=float, default=2.0, help="the worker's address-space cap")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/fuzz_readers.json"))
    ap.add_argument("--keep", type=Path, default=None, help="copy faulty case files here")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker_main(args.memory_gb)
        return

    from _common import machine, write_result

    t_start = time.perf_counter()
    doc_readers: dict[str, dict[str, dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="damwatch-fuzz-") as tmp:
        work = Path(tmp)
        fake_sdk = build_fake_sdk(work / "tsdk") if "thermal" in args.readers else None
        worker = Worker(args.memory_gb, work / "worker.log")
        try:
            for group in args.readers:
                folder = work / "seeds" / group
                folder.mkdir(parents=True)
                seeds = SEED_WRITERS[group](folder)
                for seed in seeds:
                    rec = fuzz_seed(seed, worker, args.cases, args.seed, args.timeout_s, work, args.keep)
                    doc_readers.setdefault(group, {})[seed.label] = rec
                    print(summary_line(seed.label, rec), flush=True)
        finally:
            worker.close()
    wall = time.perf_counter() - t_start
    t = totals(doc_readers)
    doc = {
        "benchmark": "fuzz_readers",
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "worker"},
        "machine": machine(),
        "worker": {
            "vm_after_imports_bytes": worker.ready.get("vm_bytes"),
            "memory_cap_bytes": worker.ready.get("cap_bytes"),
            "restarts": worker.restarts,
            "start_s_total": worker.start_s,
        },
        "fake_sdk": fake_sdk is not None,  # R-JPEGs also read through the tests' stand-in SDK
        "outcomes": list(OUTCOMES),
        "totals": t,
        "faults": t["crash"] + t["hang"] + t["uncaught"] + t["accepted_wrong"],
        "wall_s": wall,
        "cases_per_s": t["cases"] / wall if wall > 0 else None,
        "readers": doc_readers,
    }
    write_result(doc, args.out, default=str)
    print(final_line(t))


if __name__ == "__main__":
    main()
