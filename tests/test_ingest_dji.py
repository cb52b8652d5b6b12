"""DJI image metadata: the twin's writer, the ingest reader, exiftool, real-layout XMP, bad files."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import struct
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from damwatch.errors import ImageMetadataError, InputFileError
from damwatch.ingest import (
    RTK_FIXED,
    ImageMetadata,
    read_dji_metadata,
    read_dji_metadata_bytes,
    rtk_flag_name,
    scan_dji_folder,
)
from damwatch.ingest.dji import XMP_APP1_HEADER, jpeg_layout
from damwatch.synth.dji_metadata import XMP_FORMAT, dji_jpeg_bytes, format_xmp_value, write_dji_jpeg

EXIFTOOL = shutil.which("exiftool")
needs_exiftool = pytest.mark.skipif(
    EXIFTOOL is None, reason="exiftool not installed (apt-get install -y libimage-exiftool-perl)"
)

META = ImageMetadata(
    lat_deg=29.600123456789,
    lon_deg=106.500987654321,
    abs_alt_m=350.12345,
    rel_alt_m=80.0456,
    gimbal_yaw_deg=-45.337,
    gimbal_pitch_deg=-89.9,
    gimbal_roll_deg=-0.001,
    flight_yaw_deg=-44.81,
    flight_pitch_deg=-2.14,
    flight_roll_deg=1.26,
    rtk_flag=50,
    rtk_std_lon_m=0.012344,
    rtk_std_lat_m=0.0145,
    rtk_std_hgt_m=0.02346,
    lrf_distance_m=87.5123,
    lrf_target_lat_deg=29.60041234567,
    lrf_target_lon_deg=106.50123456789,
    lrf_target_abs_alt_m=270.1004,
    camera_model="ZH20T",
    make="DJI",
    datetime_original=datetime(2024, 5, 1, 10, 30, 15),
    image_source="WideCamera",
)

# ImageMetadata field -> drone-dji tag, for every numeric tag the writer prints.
FIELD_TAGS = {
    "lat_deg": "GpsLatitude",
    "lon_deg": "GpsLongtitude",
    "abs_alt_m": "AbsoluteAltitude",
    "rel_alt_m": "RelativeAltitude",
    "gimbal_yaw_deg": "GimbalYawDegree",
    "gimbal_pitch_deg": "GimbalPitchDegree",
    "gimbal_roll_deg": "GimbalRollDegree",
    "flight_yaw_deg": "FlightYawDegree",
    "flight_pitch_deg": "FlightPitchDegree",
    "flight_roll_deg": "FlightRollDegree",
    "rtk_std_lon_m": "RtkStdLon",
    "rtk_std_lat_m": "RtkStdLat",
    "rtk_std_hgt_m": "RtkStdHgt",
    "lrf_distance_m": "LRFTargetDistance",
    "lrf_target_lat_deg": "LRFTargetLat",
    "lrf_target_lon_deg": "LRFTargetLon",
    "lrf_target_abs_alt_m": "LRFTargetAbsAlt",
}

# A DJI M300 RTK + H20T zoom-camera XMP packet in the layout the camera writes: every value
# an attribute of one rdf:Description, signed strings, the misspelt GpsLongtitude, the crs
# and drone-dji namespaces, a laser shot; padded with blanks as packets often are.
REAL_LAYOUT_XMP = (
    """<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>
<x:xmpmeta xmlns:x="adobe:ns:meta/">
 <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">
  <rdf:Description rdf:about="DJI Meta Data"
    xmlns:tiff="http://ns.adobe.com/tiff/1.0/"
    xmlns:exif="http://ns.adobe.com/exif/1.0/"
    xmlns:xmp="http://ns.adobe.com/xap/1.0/"
    xmlns:xmpMM="http://ns.adobe.com/xap/1.0/mm/"
    xmlns:dc="http://purl.org/dc/elements/1.1/"
    xmlns:crs="http://ns.adobe.com/camera-raw-settings/1.0/"
    xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"
   xmp:ModifyDate="2023-04-18"
   xmp:CreateDate="2023-04-18"
   tiff:Make="DJI"
   tiff:Model="ZH20T"
   dc:format="image/jpg"
   drone-dji:Version="1.0"
   drone-dji:ImageSource="ZoomCamera"
   drone-dji:GpsStatus="RTK"
   drone-dji:AltitudeType="RtkAlt"
   drone-dji:GpsLatitude="+29.533720589"
   drone-dji:GpsLongtitude="+106.451285648"
   drone-dji:AbsoluteAltitude="+327.802"
   drone-dji:RelativeAltitude="+101.130"
   drone-dji:GimbalRollDegree="+0.00"
   drone-dji:GimbalYawDegree="-123.40"
   drone-dji:GimbalPitchDegree="-27.30"
   drone-dji:FlightRollDegree="+2.20"
   drone-dji:FlightYawDegree="-121.90"
   drone-dji:FlightPitchDegree="-1.50"
   drone-dji:CamReverse="0"
   drone-dji:GimbalReverse="0"
   drone-dji:RtkFlag="50"
   drone-dji:RtkStdLon="0.01234"
   drone-dji:RtkStdLat="0.01456"
   drone-dji:RtkStdHgt="0.02345"
   drone-dji:RtkDiffAge="1.000"
   drone-dji:DewarpFlag="0"
   drone-dji:LRFStatus="Normal"
   drone-dji:LRFTargetDistance="143.218"
   drone-dji:LRFTargetLon="106.4502121"
   drone-dji:LRFTargetLat="29.5331210"
   drone-dji:LRFTargetAlt="248.361"
   drone-dji:LRFTargetAbsAlt="248.361"
   crs:Version="7.0"
   crs:HasSettings="False"
   crs:HasCrop="False"
   crs:AlreadyApplied="False">
  </rdf:Description>
 </rdf:RDF>
</x:xmpmeta>
"""
    + " " * 200
    + '\n<?xpacket end="w"?>'
)

# The same kind of packet with values as child elements and the correct spelling.
CHILD_ELEMENT_XMP = """<x:xmpmeta xmlns:x="adobe:ns:meta/">
 <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">
  <rdf:Description rdf:about="" xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/">
   <drone-dji:GpsLatitude>-33.865143211</drone-dji:GpsLatitude>
   <drone-dji:GpsLongitude> -70.209876543 </drone-dji:GpsLongitude>
   <drone-dji:AbsoluteAltitude>-12.500</drone-dji:AbsoluteAltitude>
   <drone-dji:GimbalYawDegree>+179.90</drone-dji:GimbalYawDegree>
   <drone-dji:RtkFlag>34</drone-dji:RtkFlag>
   <drone-dji:ImageSource>InfraredCamera</drone-dji:ImageSource>
  </rdf:Description>
 </rdf:RDF>
</x:xmpmeta>"""


# --------------------------------------------------------------------------- helpers
def _image(h: int = 96, w: int = 128) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def _plain_jpeg(h: int = 32, w: int = 48) -> bytes:
    ok, buf = cv2.imencode(".jpg", _image(h, w))
    assert ok
    return bytes(buf.tobytes())


def _app1(payload: bytes) -> bytes:
    return b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload


def _with_app1(jpeg: bytes, *payloads: bytes) -> bytes:
    """A JPEG with extra APP1 segments right after its SOI."""
    return jpeg[:2] + b"".join(_app1(p) for p in payloads) + jpeg[2:]


def _xmp_jpeg(packet: str | bytes) -> bytes:
    raw = packet.encode("utf-8") if isinstance(packet, str) else packet
    return _with_app1(_plain_jpeg(), XMP_APP1_HEADER + raw)


def _strip_xmp(jpeg: bytes) -> bytes:
    layout = jpeg_layout(jpeg)
    out = bytearray(jpeg)
    for marker, start, end in reversed(layout.segments):
        if marker == 0xE1 and jpeg[start:end].startswith(XMP_APP1_HEADER):
            del out[start - 4 : end]
    return bytes(out)


def _printed(field: str, value: float) -> float:
    return float(format_xmp_value(FIELD_TAGS[field], value))


def _exiftool_json(path: Path) -> dict[str, Any]:
    assert EXIFTOOL is not None
    out = subprocess.run([EXIFTOOL, "-j", "-n", "-G", str(path)], capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    assert isinstance(doc, list) and len(doc) == 1
    return dict(doc[0])


def _big_endian_gps_tiff(lat: tuple[int, ...], lat_ref: bytes, lon: tuple[int, ...], lon_ref: bytes) -> bytes:
    """A Motorola-order TIFF with IFD0 -> GPS IFD only (lat/lon as num, den, num, den, ...)."""
    gps_at = 8 + 2 + 12 + 4
    n = 4
    data_at = gps_at + 2 + 12 * n + 4
    ifd0 = struct.pack(">H", 1) + struct.pack(">HHII", 0x8825, 4, 1, gps_at) + struct.pack(">I", 0)
    entries = [
        struct.pack(">HHI", 0x0001, 2, 2) + lat_ref.ljust(4, b"\x00"),
        struct.pack(">HHII", 0x0002, 5, 3, data_at),
        struct.pack(">HHI", 0x0003, 2, 2) + lon_ref.ljust(4, b"\x00"),
        struct.pack(">HHII", 0x0004, 5, 3, data_at + 24),
    ]
    gps = struct.pack(">H", n) + b"".join(entries) + struct.pack(">I", 0)
    values = struct.pack(">6I", *lat) + struct.pack(">6I", *lon)
    return b"MM\x00*" + struct.pack(">I", 8) + ifd0 + gps + values


# --------------------------------------------------------------------------- round trip
def test_round_trip_every_field(tmp_path: Path) -> None:
    path = write_dji_jpeg(tmp_path / "DJI_0001_W.JPG", _image(), META)
    got = read_dji_metadata(path)
    for field in FIELD_TAGS:
        assert getattr(got, field) == _printed(field, getattr(META, field)), field
    assert got.rtk_flag == RTK_FIXED and got.rtk_fixed
    assert (got.width, got.height) == (128, 96)
    assert (got.make, got.camera_model, got.image_source) == ("DJI", "ZH20T", "WideCamera")
    assert got.datetime_original == datetime(2024, 5, 1, 10, 30, 15)
    # The printed precision is what DJI prints: 1e-9 deg, 1 mm, 0.01 deg.
    assert got.lat_deg == 29.600123457 and got.lon_deg == 106.500987654
    assert got.abs_alt_m == 350.123 and got.gimbal_yaw_deg == -45.34 and got.gimbal_roll_deg == 0.0
    assert read_dji_metadata_bytes(path.read_bytes(), name=path) == got


def test_a_zoom_image_carries_its_focal_length_and_gets_the_zoom_camera(tmp_path: Path) -> None:
    import dataclasses

    from damwatch.camera import CameraError, h20t_wide, h20t_zoom
    from damwatch.sfm.priors import image_intrinsics

    zoom = dataclasses.replace(META, image_source="ZoomCamera", focal_length_mm=27.9)
    got = read_dji_metadata(write_dji_jpeg(tmp_path / "DJI_0001_Z.JPG", _image(), zoom))
    assert (got.image_source, got.focal_length_mm) == ("ZoomCamera", 27.9)
    cam = image_intrinsics(got)
    assert (cam.width, cam.height) == (128, 96)
    assert cam.fx == pytest.approx(h20t_zoom(27.9).fx * 128 / 5184)
    if EXIFTOOL is not None:
        assert _exiftool_json(tmp_path / "DJI_0001_Z.JPG")["EXIF:FocalLength"] == 27.9
    # the wide camera's intrinsics do not depend on a focal length tag
    assert image_intrinsics(read_dji_metadata(write_dji_jpeg(tmp_path / "w.JPG", _image(), META))).fx == (
        pytest.approx(h20t_wide().fx * 128 / 4056)
    )
    # without it (a stripped file) the pose and laser still read; the field of view does not
    stripped = dataclasses.replace(zoom, focal_length_mm=None)
    bare = read_dji_metadata(write_dji_jpeg(tmp_path / "z.JPG", _image(), stripped))
    assert bare.focal_length_mm is None and bare.lrf_distance_m == 87.512
    with pytest.raises(CameraError, match="focal length"):
        image_intrinsics(bare)
    with pytest.raises(CameraError, match="outside"):
        image_intrinsics(dataclasses.replace(got, focal_length_mm=300.0))


def test_values_are_printed_as_dji_prints_them(tmp_path: Path) -> None:
    data = dji_jpeg_bytes(_image(), META)
    for needle in (
        b'drone-dji:GpsLatitude="+29.600123457"',
        b'drone-dji:GpsLongtitude="+106.500987654"',
        b'drone-dji:AbsoluteAltitude="+350.123"',
        b'drone-dji:GimbalYawDegree="-45.34"',
        b'drone-dji:GimbalRollDegree="+0.00"',
        b'drone-dji:RtkFlag="50"',
        b'drone-dji:RtkStdLon="0.01234"',
        b'drone-dji:LRFStatus="Normal"',
        b'drone-dji:LRFTargetDistance="87.512"',
        b'xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"',
        b'xmlns:crs="http://ns.adobe.com/camera-raw-settings/1.0/"',
    ):
        assert needle in data, needle
    # DJI files start with the EXIF APP1; OpenCV's JFIF APP0 is gone.
    assert data[:4] == b"\xff\xd8\xff\xe1" and data[6:12] == b"Exif\x00\x00"
    assert b"JFIF" not in data[:200]
    assert set(XMP_FORMAT) == set(FIELD_TAGS.values())


def test_same_inputs_give_identical_bytes(tmp_path: Path) -> None:
    a = write_dji_jpeg(tmp_path / "a.jpg", _image(), META, quality=90)
    b = write_dji_jpeg(tmp_path / "b.jpg", _image(), META, quality=90)
    assert a.read_bytes() == b.read_bytes()
    assert dji_jpeg_bytes(_image(), META, quality=90) == a.read_bytes()
    assert dji_jpeg_bytes(_image(), META, quality=80) != a.read_bytes()


def test_exif_gps_fallback_when_xmp_is_stripped(tmp_path: Path) -> None:
    stripped = _strip_xmp(dji_jpeg_bytes(_image(), META))
    assert b"drone-dji" not in stripped
    got = read_dji_metadata_bytes(stripped)
    assert META.lat_deg is not None and META.lon_deg is not None and got.lat_deg is not None
    assert got.lon_deg is not None and got.abs_alt_m is not None
    assert abs(got.lat_deg - META.lat_deg) < 1e-8
    assert abs(got.lon_deg - META.lon_deg) < 1e-8
    # < 1 mm on the ground: 1e-8 deg of latitude is 1.1 mm, the bound is far tighter
    assert abs(got.lat_deg - META.lat_deg) * 111_320 < 1e-4
    assert abs(got.abs_alt_m - 350.123) < 1e-9
    assert got.gimbal_yaw_deg is None and got.rtk_flag is None and got.lrf_distance_m is None
    assert (got.make, got.camera_model, got.width) == ("DJI", "ZH20T", 128)


@pytest.mark.parametrize(
    ("lat", "lon", "alt"),
    [
        (-33.865143211, -70.209876543, -12.5),  # south, west, below sea level
        (29.99999999999, 106.99999999999, 0.0),  # seconds round up to 60: carried into minutes
        (0.0000001, -0.0000001, 1.0),
    ],
)
def test_hemispheres_and_carries_through_exif(lat: float, lon: float, alt: float) -> None:
    meta = ImageMetadata(lat_deg=lat, lon_deg=lon, abs_alt_m=alt)
    data = dji_jpeg_bytes(_image(16, 16), meta)
    xmp = read_dji_metadata_bytes(data)
    assert xmp.lat_deg == _printed("lat_deg", lat) and xmp.abs_alt_m == alt
    exif = read_dji_metadata_bytes(_strip_xmp(data))
    assert exif.lat_deg is not None and exif.lon_deg is not None
    assert abs(exif.lat_deg - lat) < 1e-8 and abs(exif.lon_deg - lon) < 1e-8
    assert exif.abs_alt_m == alt


def test_no_laser_tags_when_the_laser_did_not_fire() -> None:
    meta = dataclasses.replace(
        META, lrf_distance_m=None, lrf_target_lat_deg=None, lrf_target_lon_deg=None, lrf_target_abs_alt_m=None
    )
    data = dji_jpeg_bytes(_image(), meta)
    assert b"LRF" not in data
    got = read_dji_metadata_bytes(data)
    assert (got.lrf_distance_m, got.lrf_target_lat_deg, got.lrf_target_abs_alt_m) == (None, None, None)
    assert got.gimbal_pitch_deg == -89.9


def test_minimal_metadata_and_grey_thermal_image() -> None:
    grey = np.full((512, 640), 128, dtype=np.uint8)
    got = read_dji_metadata_bytes(dji_jpeg_bytes(grey, ImageMetadata(lat_deg=29.6, lon_deg=106.5)))
    assert (got.lat_deg, got.lon_deg, got.width, got.height) == (29.6, 106.5, 640, 512)
    assert got.abs_alt_m is None and got.datetime_original is None and got.image_source is None
    assert (got.make, got.camera_model) == ("DJI", "ZH20T")


def test_rewrapping_jpeg_bytes_replaces_metadata_and_keeps_image_data() -> None:
    first = dji_jpeg_bytes(_image(), META)
    moved = dataclasses.replace(META, lat_deg=30.1, image_source="ZoomCamera")
    second = dji_jpeg_bytes(first, moved)
    got = read_dji_metadata_bytes(second)
    assert got.lat_deg == 30.1 and got.image_source == "ZoomCamera"
    assert second.count(b"Exif\x00\x00") == 1 and second.count(XMP_APP1_HEADER) == 1
    assert first[jpeg_layout(first).sos_offset :] == second[jpeg_layout(second).sos_offset :]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"lat_deg": None}, "lat_deg and meta.lon_deg are required"),
        ({"lat_deg": 106.5, "lon_deg": 29.6}, "out of range"),
        ({"gimbal_yaw_deg": math.nan}, "gimbal_yaw_deg is nan"),
        ({"lrf_distance_m": None}, "without lrf_distance_m"),
        ({"lrf_distance_m": 0.0}, "must be positive"),
        ({"rtk_std_hgt_m": -0.1}, "cannot be negative"),
        ({"width": 4056}, "meta.width is 4056"),
        ({"camera_model": "ZH20T\u00e9"}, "printable ASCII"),
        ({"datetime_original": datetime(2024, 5, 1, tzinfo=UTC)}, "naive local time"),
    ],
)
def test_writer_rejects_bad_metadata(change: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dji_jpeg_bytes(_image(), dataclasses.replace(META, **change))


def test_writer_rejects_bad_images() -> None:
    with pytest.raises(ValueError, match="uint8"):
        dji_jpeg_bytes(_image().astype(np.float32), META)
    with pytest.raises(ValueError, match="shape"):
        dji_jpeg_bytes(np.zeros((4, 4, 2), dtype=np.uint8), META)
    with pytest.raises(ValueError, match="quality"):
        dji_jpeg_bytes(_image(), META, quality=0)
    with pytest.raises(ImageMetadataError, match="not a JPEG"):
        dji_jpeg_bytes(b"GIF89a....", META)


# --------------------------------------------------------------------------- exiftool
@needs_exiftool
def test_exiftool_reads_what_was_written(tmp_path: Path) -> None:
    path = write_dji_jpeg(tmp_path / "DJI_0002_W.JPG", _image(), META)
    tags = _exiftool_json(path)
    assert META.lat_deg is not None and META.lon_deg is not None
    # EXIF GPS block (rationals) and the XMP strings both agree with what damwatch reads.
    assert tags["EXIF:GPSLatitudeRef"] == "N" and tags["EXIF:GPSLongitudeRef"] == "E"
    assert abs(float(tags["EXIF:GPSLatitude"]) - META.lat_deg) < 1e-8
    assert abs(float(tags["EXIF:GPSLongitude"]) - META.lon_deg) < 1e-8
    assert abs(float(tags["Composite:GPSLatitude"]) - META.lat_deg) < 1e-8
    got = read_dji_metadata(path)
    assert float(tags["XMP:GPSLatitude"]) == got.lat_deg
    assert float(tags["XMP:GPSLongtitude"]) == got.lon_deg
    assert float(tags["XMP:AbsoluteAltitude"]) == got.abs_alt_m == 350.123
    assert float(tags["XMP:GimbalYawDegree"]) == got.gimbal_yaw_deg == -45.34
    assert float(tags["XMP:LRFTargetDistance"]) == got.lrf_distance_m == 87.512
    assert int(tags["XMP:RtkFlag"]) == 50
    assert float(tags["EXIF:GPSAltitude"]) == 350.123 and tags["EXIF:GPSAltitudeRef"] == 0
    assert (tags["EXIF:Make"], tags["EXIF:Model"]) == ("DJI", "ZH20T")
    assert tags["EXIF:DateTimeOriginal"] == "2024:05:01 10:30:15"
    assert tags["EXIF:GPSVersionID"] == "2 2 0 0"
    assert (tags["File:ImageWidth"], tags["File:ImageHeight"]) == (128, 96)


@needs_exiftool
def test_exiftool_validates_the_file_without_warnings(tmp_path: Path) -> None:
    assert EXIFTOOL is not None
    path = write_dji_jpeg(tmp_path / "v.jpg", _image(), META)
    out = subprocess.run(
        [EXIFTOOL, "-validate", "-warning", "-a", str(path)], capture_output=True, text=True, check=True
    )
    assert "Validate" in out.stdout and ": OK" in out.stdout, out.stdout


@needs_exiftool
def test_exiftool_and_damwatch_agree_on_the_real_layout_sample(tmp_path: Path) -> None:
    path = tmp_path / "DJI_20230418101500_0042_Z.JPG"
    path.write_bytes(_xmp_jpeg(REAL_LAYOUT_XMP))
    tags = _exiftool_json(path)
    got = read_dji_metadata(path)
    assert float(tags["XMP:GPSLatitude"]) == got.lat_deg
    assert float(tags["XMP:GPSLongtitude"]) == got.lon_deg
    assert float(tags["XMP:GimbalYawDegree"]) == got.gimbal_yaw_deg
    assert float(tags["XMP:LRFTargetDistance"]) == got.lrf_distance_m


# --------------------------------------------------------------------------- real layouts
def test_parses_dji_real_layout_xmp() -> None:
    got = read_dji_metadata_bytes(_xmp_jpeg(REAL_LAYOUT_XMP), name="DJI_0042_Z.JPG")
    assert (got.lat_deg, got.lon_deg) == (29.533720589, 106.451285648)
    assert (got.abs_alt_m, got.rel_alt_m) == (327.802, 101.13)
    assert (got.gimbal_roll_deg, got.gimbal_yaw_deg, got.gimbal_pitch_deg) == (0.0, -123.4, -27.3)
    assert (got.flight_roll_deg, got.flight_yaw_deg, got.flight_pitch_deg) == (2.2, -121.9, -1.5)
    assert got.rtk_flag == 50 and rtk_flag_name(got.rtk_flag) == "fixed (narrow-lane integer)"
    assert (got.rtk_std_lon_m, got.rtk_std_lat_m, got.rtk_std_hgt_m) == (0.01234, 0.01456, 0.02345)
    assert got.lrf_distance_m == 143.218
    assert (got.lrf_target_lat_deg, got.lrf_target_lon_deg, got.lrf_target_abs_alt_m) == (
        29.533121,
        106.4502121,
        248.361,
    )
    assert got.image_source == "ZoomCamera"
    assert (got.width, got.height) == (48, 32)
    assert got.make is None and got.datetime_original is None  # no EXIF block in this sample


def test_parses_child_elements_and_the_correct_spelling() -> None:
    got = read_dji_metadata_bytes(_xmp_jpeg(CHILD_ELEMENT_XMP))
    assert (got.lat_deg, got.lon_deg, got.abs_alt_m) == (-33.865143211, -70.209876543, -12.5)
    assert got.gimbal_yaw_deg == 179.9 and got.rtk_flag == 34 and got.image_source == "InfraredCamera"
    assert rtk_flag_name(34) == "float (narrow-lane)" and rtk_flag_name(99) == "unknown (99)"


def test_laser_status_other_than_normal_means_no_range() -> None:
    packet = REAL_LAYOUT_XMP.replace('LRFStatus="Normal"', 'LRFStatus="TooFar"')
    got = read_dji_metadata_bytes(_xmp_jpeg(packet))
    assert got.lrf_distance_m is None and got.lrf_target_lat_deg is None and got.lrf_target_abs_alt_m is None
    zero = REAL_LAYOUT_XMP.replace('LRFTargetDistance="143.218"', 'LRFTargetDistance="0.000"')
    assert read_dji_metadata_bytes(_xmp_jpeg(zero)).lrf_distance_m is None


def test_big_endian_exif_gps() -> None:
    # 33° 51' 54.5156" S, 70° 12' 35.5555" W
    tiff = _big_endian_gps_tiff(
        (33, 1, 51, 1, 545156, 10000), b"S\x00", (70, 1, 12, 1, 355555, 10000), b"W\x00"
    )
    got = read_dji_metadata_bytes(_with_app1(_plain_jpeg(), b"Exif\x00\x00" + tiff))
    assert got.lat_deg == pytest.approx(-(33 + 51 / 60 + 54.5156 / 3600), abs=1e-12)
    assert got.lon_deg == pytest.approx(-(70 + 12 / 60 + 35.5555 / 3600), abs=1e-12)
    assert got.abs_alt_m is None


# --------------------------------------------------------------------------- bad files
def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Bad images, each with the words its error must contain."""
    good = dji_jpeg_bytes(_image(), META)
    files = {
        "truncated.jpg": (good[: len(good) // 2], "truncated"),
        "cut_in_header.jpg": (good[:300], "truncated"),
        "no_gps.jpg": (_plain_jpeg(), "no GPS position"),
        "not_a_jpeg.jpg": (bytes(cv2.imencode(".png", _image(8, 8))[1].tobytes()), "not a JPEG"),
        "bad_xmp.jpg": (
            _xmp_jpeg(REAL_LAYOUT_XMP.replace("</rdf:Description>", "</rdf:Descr>")),
            "not well-formed",
        ),
        "doctype.jpg": (
            _xmp_jpeg('<!DOCTYPE x [<!ENTITY a "aaaa">]><x:xmpmeta xmlns:x="adobe:ns:meta/">&a;</x:xmpmeta>'),
            "DOCTYPE",
        ),
        "bad_value.jpg": (
            _xmp_jpeg(REAL_LAYOUT_XMP.replace("+29.533720589", "+29.53x")),
            "not a decimal number",
        ),
        "zero_fix.jpg": (
            _xmp_jpeg(
                REAL_LAYOUT_XMP.replace("+29.533720589", "+0.000000000").replace(
                    "+106.451285648", "+0.000000000"
                )
            ),
            "no GNSS fix",
        ),
        "empty.jpg": (b"", "empty"),
    }
    out = {}
    for name, (data, words) in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        out[name] = (path, words)
    return out


def test_each_bad_file_gives_an_error_naming_it(tmp_path: Path) -> None:
    for name, (path, words) in _bad_files(tmp_path).items():
        with pytest.raises(ImageMetadataError) as info:
            read_dji_metadata(path)
        message = str(info.value)
        assert str(path) in message and words in message, (name, message)
        assert isinstance(info.value, InputFileError) and info.value.path == path


def test_error_fields_name_the_tag(tmp_path: Path) -> None:
    files = _bad_files(tmp_path)
    with pytest.raises(ImageMetadataError) as info:
        read_dji_metadata(files["bad_value.jpg"][0])
    assert info.value.field == "GpsLatitude"
    with pytest.raises(ImageMetadataError) as info:
        read_dji_metadata(files["bad_xmp.jpg"][0])
    assert info.value.field == "XMP"


def test_missing_file_is_an_image_metadata_error(tmp_path: Path) -> None:
    with pytest.raises(ImageMetadataError, match="cannot read the file"):
        read_dji_metadata(tmp_path / "nope.jpg")


def test_folder_scan_reads_the_good_and_lists_the_bad(tmp_path: Path) -> None:
    bad = _bad_files(tmp_path)
    write_dji_jpeg(tmp_path / "DJI_0001_W.JPG", _image(), META)
    write_dji_jpeg(
        tmp_path / "DJI_0002_Z.jpeg", _image(), dataclasses.replace(META, image_source="ZoomCamera")
    )
    (tmp_path / "DJI_202405011030_001_Timestamp.MRK").write_text("1\t1\t1\n", encoding="utf-8")
    (tmp_path / "sub.jpg").mkdir()
    records, skipped = scan_dji_folder(tmp_path)
    assert [r.path.name for r in records] == ["DJI_0001_W.JPG", "DJI_0002_Z.jpeg"]
    assert [r.meta.image_source for r in records] == ["WideCamera", "ZoomCamera"]
    assert sorted(s.path.name for s in skipped) == sorted(bad)
    for s in skipped:
        assert str(s.path) in s.reason and bad[s.path.name][1] in s.reason


def test_folder_scan_of_a_missing_folder_raises(tmp_path: Path) -> None:
    with pytest.raises(ImageMetadataError, match="cannot list the image folder"):
        scan_dji_folder(tmp_path / "missing")


def test_exif_gps_round_trip_over_random_positions() -> None:
    rng = np.random.default_rng(2024)
    image = _image(8, 8)
    for lat, lon, alt in zip(
        rng.uniform(-90, 90, 200), rng.uniform(-180, 180, 200), rng.uniform(-400, 8000, 200), strict=True
    ):
        meta = ImageMetadata(lat_deg=float(lat), lon_deg=float(lon), abs_alt_m=float(alt))
        got = read_dji_metadata_bytes(_strip_xmp(dji_jpeg_bytes(image, meta)))
        assert got.lat_deg is not None and got.lon_deg is not None and got.abs_alt_m is not None
        assert abs(got.lat_deg - lat) < 1e-8 and abs(got.lon_deg - lon) < 1e-8
        assert abs(got.abs_alt_m - alt) <= 5e-4


def test_reads_files_that_cannot_be_memory_mapped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import mmap

    path = write_dji_jpeg(tmp_path / "a.jpg", _image(), META)
    expected = read_dji_metadata(path)

    def refuse(*args: object, **kwargs: object) -> mmap.mmap:
        raise OSError("mmap not supported")

    monkeypatch.setattr(mmap, "mmap", refuse)
    assert read_dji_metadata(path) == expected


# --------------------------------------------------------------------------- GPS quality tags
PLAIN = ImageMetadata(
    lat_deg=29.6001234,
    lon_deg=106.5004321,
    abs_alt_m=412.5,
    gps_status="Normal",
    exif_gps_status="A",
    gps_measure_mode="3",
    gps_dop=1.6,
    gps_h_error_m=2.345,
)


def test_gps_quality_tags_round_trip_through_exif() -> None:
    data = dji_jpeg_bytes(_image(), PLAIN)
    got = read_dji_metadata_bytes(data)
    assert (got.gps_status, got.exif_gps_status, got.gps_measure_mode) == ("Normal", "A", "3")
    assert (got.gps_dop, got.gps_h_error_m) == (1.6, 2.345)
    assert got.rtk_flag is None and got.rtk_std_lon_m is None
    assert b'drone-dji:GpsStatus="Normal"' in data and b"RtkFlag" not in data
    stripped = read_dji_metadata_bytes(_strip_xmp(data))  # the EXIF tags need no XMP
    assert (stripped.gps_dop, stripped.gps_h_error_m, stripped.gps_status) == (1.6, 2.345, None)


def test_gps_quality_tags_are_left_out_unless_given() -> None:
    data = dji_jpeg_bytes(_image(), META)
    got = read_dji_metadata_bytes(data)
    assert (got.gps_dop, got.gps_h_error_m, got.exif_gps_status, got.gps_measure_mode) == (None,) * 4
    assert got.gps_status == "RTK"  # the writer's GpsStatus for an image with an RtkFlag
    # DJI's own XMP GpsStatus is read as written
    assert read_dji_metadata_bytes(_xmp_jpeg(REAL_LAYOUT_XMP)).gps_status == "RTK"


def test_malformed_gps_quality_tags_cost_nothing_but_themselves() -> None:
    data = dji_jpeg_bytes(_image(), PLAIN)
    # GPSDOP 0/0 ("unknown", as some writers put it) and a GPSStatus EXIF does not define
    dop = struct.pack("<II", 1600, 1000)
    assert data.count(dop) == 1
    status = b"\x09\x00\x02\x00\x02\x00\x00\x00A\x00"
    assert data.count(status) == 1
    bad = data.replace(dop, struct.pack("<II", 0, 0)).replace(status, status[:-2] + b"X\x00")
    got = read_dji_metadata_bytes(bad)
    assert got.gps_dop is None and got.exif_gps_status is None
    assert got.gps_h_error_m == 2.345 and got.lat_deg == PLAIN.lat_deg


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"gps_dop": -1.0}, "gps_dop"),
        ({"gps_h_error_m": math.inf}, "gps_h_error_m"),
        ({"exif_gps_status": "X"}, "exif_gps_status"),
        ({"gps_measure_mode": "4"}, "gps_measure_mode"),
        ({"gps_status": "RTK\u00e9"}, "gps_status"),
    ],
)
def test_writer_rejects_bad_gps_quality_tags(change: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dji_jpeg_bytes(_image(), dataclasses.replace(PLAIN, **change))


@needs_exiftool
def test_exiftool_reads_the_gps_quality_tags(tmp_path: Path) -> None:
    assert EXIFTOOL is not None
    path = write_dji_jpeg(tmp_path / "DJI_0003_W.JPG", _image(), PLAIN)
    tags = _exiftool_json(path)
    assert tags["EXIF:GPSStatus"] == "A" and tags["EXIF:GPSMeasureMode"] == 3
    assert float(tags["EXIF:GPSDOP"]) == 1.6 and float(tags["EXIF:GPSHPositioningError"]) == 2.345
    assert tags["XMP:GpsStatus"] == "Normal" and "XMP:RtkFlag" not in tags
    out = subprocess.run(
        [EXIFTOOL, "-validate", "-warning", "-a", str(path)], capture_output=True, text=True, check=True
    )
    assert ": OK" in out.stdout, out.stdout
