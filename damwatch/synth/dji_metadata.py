"""Writing JPEGs whose metadata look as a DJI M300 RTK + H20T camera writes them.

The digital twin renders images; this module encodes them (OpenCV, deterministic for one
OpenCV build) and puts in front of the image data, where a DJI camera puts them:

1. an EXIF APP1: little-endian TIFF with IFD0 (``Make`` "DJI", ``Model`` "ZH20T",
   orientation, resolution, ``DateTime``), the Exif IFD (``ExifVersion`` 0230,
   ``DateTimeOriginal``/``DateTimeDigitized``, the tags exiftool's ``-validate`` requires
   of a JPEG, colour space, pixel dimensions) and the GPS IFD (``GPSVersionID`` 2.2.0.0,
   or 2.3.0.0 with ``GPSHPositioningError``; latitude/longitude as degrees/1, minutes/1,
   seconds/:data:`GPS_SECONDS_DENOMINATOR` with N/S/E/W references, ``GPSAltitudeRef`` and
   ``GPSAltitude`` in millimetres/1000; and, only where the metadata give them, the quality
   tags ``GPSStatus``, ``GPSMeasureMode``, ``GPSDOP`` (/1000) and ``GPSHPositioningError``
   (millimetres/1000), which DJI itself does not write);
2. an XMP APP1: one ``rdf:Description rdf:about="DJI Meta Data"`` carrying the namespaces
   DJI declares (tiff, exif, xmp, xmpMM, dc, crs, drone-dji) and the ``drone-dji`` tags as
   attributes, values printed as DJI prints them (:data:`XMP_FORMAT`), GpsLongtitude
   spelt as DJI spells it.

The JFIF APP0 that OpenCV writes is dropped: DJI files start ``FF D8 FF E1``.
:func:`damwatch.ingest.dji.read_dji_metadata` and exiftool read the result.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from pathlib import Path
from xml.sax.saxutils import quoteattr

import cv2
import numpy as np
from numpy.typing import NDArray

from damwatch.atomic import atomic_file
from damwatch.ingest.dji import (
    DRONE_DJI_NS,
    EXIF_APP1_HEADER,
    XMP_APP1_HEADER,
    ImageMetadata,
    jpeg_layout,
)

__all__ = [
    "DEFAULT_JPEG_QUALITY",
    "GPS_SECONDS_DENOMINATOR",
    "XMP_FORMAT",
    "dji_jpeg_bytes",
    "format_xmp_value",
    "write_dji_jpeg",
]

DEFAULT_JPEG_QUALITY = 95
"""OpenCV JPEG quality (1–100) used unless another is given."""

GPS_SECONDS_DENOMINATOR = 1_000_000
"""Denominator of the EXIF GPS seconds rational.

A microsecond of arc is 3 × 10⁻⁵ m on the ground, so rounding loses at most 0.015 mm
(DJI uses seconds over 10000 or more; 10000 alone would lose up to 1.5 mm). The numerator
stays below 6 × 10⁷, well inside an unsigned 32-bit integer.
"""

_ALTITUDE_DENOMINATOR = 1000  # EXIF GPSAltitude (and GPSHPositioningError) in millimetres
_DOP_DENOMINATOR = 1000

XMP_FORMAT: Mapping[str, tuple[int, bool]] = {
    "GpsLatitude": (9, True),
    "GpsLongtitude": (9, True),
    "AbsoluteAltitude": (3, True),
    "RelativeAltitude": (3, True),
    "GimbalRollDegree": (2, True),
    "GimbalYawDegree": (2, True),
    "GimbalPitchDegree": (2, True),
    "FlightRollDegree": (2, True),
    "FlightYawDegree": (2, True),
    "FlightPitchDegree": (2, True),
    "RtkStdLon": (5, False),
    "RtkStdLat": (5, False),
    "RtkStdHgt": (5, False),
    "LRFTargetDistance": (3, False),
    "LRFTargetLon": (7, False),
    "LRFTargetLat": (7, False),
    "LRFTargetAbsAlt": (3, False),
}
"""Decimals and explicit sign of each numeric ``drone-dji`` tag as written here.

Positions and attitudes are signed (``"+29.600123450"``, ``"-90.00"``), as DJI writes
them; standard deviations and laser values are plain (``"0.01234"``, ``"106.5012345"``).
"""

# ImageMetadata field -> drone-dji tag, in the order DJI writes the tags.
_POSE_TAGS = (
    ("lat_deg", "GpsLatitude"),
    ("lon_deg", "GpsLongtitude"),
    ("abs_alt_m", "AbsoluteAltitude"),
    ("rel_alt_m", "RelativeAltitude"),
    ("gimbal_roll_deg", "GimbalRollDegree"),
    ("gimbal_yaw_deg", "GimbalYawDegree"),
    ("gimbal_pitch_deg", "GimbalPitchDegree"),
    ("flight_roll_deg", "FlightRollDegree"),
    ("flight_yaw_deg", "FlightYawDegree"),
    ("flight_pitch_deg", "FlightPitchDegree"),
)
_RTK_STD_TAGS = (
    ("rtk_std_lon_m", "RtkStdLon"),
    ("rtk_std_lat_m", "RtkStdLat"),
    ("rtk_std_hgt_m", "RtkStdHgt"),
)
_LRF_TAGS = (
    ("lrf_distance_m", "LRFTargetDistance"),
    ("lrf_target_lon_deg", "LRFTargetLon"),
    ("lrf_target_lat_deg", "LRFTargetLat"),
    ("lrf_target_abs_alt_m", "LRFTargetAbsAlt"),
)
_FLOAT_FIELDS = tuple(f for f, _ in _POSE_TAGS + _RTK_STD_TAGS + _LRF_TAGS)

_MAX_SEGMENT_PAYLOAD = 65_533
_MAX_JPEG_SIDE = 65_500

# TIFF field types
_BYTE, _ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED = 1, 2, 3, 4, 5, 7

ImageInput = NDArray[np.uint8] | bytes


def format_xmp_value(tag: str, value: float) -> str:
    """A numeric ``drone-dji`` value printed as DJI prints it (see :data:`XMP_FORMAT`).

    Examples
    --------
    >>> format_xmp_value("GimbalPitchDegree", -90.0)
    '-90.00'
    >>> format_xmp_value("GimbalRollDegree", -0.001)
    '+0.00'
    >>> format_xmp_value("RtkStdLon", 0.012344)
    '0.01234'
    """
    decimals, signed = XMP_FORMAT[tag]
    text = f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"
    if float(text) == 0.0:  # no "-0.00": DJI writes zero with a plus sign
        text = f"{0.0:+.{decimals}f}" if signed else f"{0.0:.{decimals}f}"
    return text


def dji_jpeg_bytes(image: ImageInput, meta: ImageMetadata, *, quality: int = DEFAULT_JPEG_QUALITY) -> bytes:
    """A JPEG file, as bytes, with DJI-style EXIF and XMP metadata.

    Parameters
    ----------
    image
        Either an 8-bit image to encode, shape (h, w, 3) in BGR order or (h, w) grey (a
        thermal render), or the bytes of a JPEG, which are kept as they are (only their
        APP0 and EXIF/XMP APP1 segments are replaced).
    meta
        The metadata. ``lat_deg`` and ``lon_deg`` are required; every other ``None``
        field is left out of the file. ``make`` and ``camera_model`` default to "DJI" and
        "ZH20T". ``width``/``height``, where given, must match the image. The LRF tags are
        written, with ``LRFStatus="Normal"``, only where ``lrf_distance_m`` is set (the
        laser fired). ``GpsStatus`` is ``gps_status`` where given, else ``"RTK"`` with an
        ``rtk_flag`` and ``"Normal"`` without.
    quality
        OpenCV JPEG quality, 1–100; ignored for JPEG bytes.

    Returns
    -------
    bytes
        The file. The same inputs give the same bytes (for one OpenCV build).

    Raises
    ------
    ValueError
        If the image or the metadata cannot be written (wrong dtype or shape, missing or
        out-of-range position, non-finite value, LRF target without a distance, text
        that is not ASCII, size mismatch).
    """
    lat_deg, lon_deg = _check_meta(meta)
    jpeg = _encode(image, quality)
    layout = jpeg_layout(jpeg, "<image to write>")
    for label, given, actual in (("width", meta.width, layout.width), ("height", meta.height, layout.height)):
        if given is not None and given != actual:
            raise ValueError(
                f"meta.{label} is {given} but the image is {actual} pixels; leave it None or fix it"
            )
    kept = bytearray()
    for marker, start, end in layout.segments:
        payload = jpeg[start:end]
        if marker == 0xE0 or (
            marker == 0xE1 and (payload.startswith(EXIF_APP1_HEADER) or payload.startswith(XMP_APP1_HEADER))
        ):
            continue
        kept += jpeg[start - 4 : end]
    exif = _app1(EXIF_APP1_HEADER + _exif_tiff(meta, lat_deg, lon_deg, layout.width, layout.height))
    xmp = _app1(XMP_APP1_HEADER + _xmp_packet(meta).encode("utf-8"))
    return b"\xff\xd8" + exif + xmp + bytes(kept) + jpeg[layout.sos_offset :]


def write_dji_jpeg(
    path: str | Path, image: ImageInput, meta: ImageMetadata, *, quality: int = DEFAULT_JPEG_QUALITY
) -> Path:
    """Write a JPEG with DJI-style EXIF and XMP metadata (see :func:`dji_jpeg_bytes`).

    The file is written to a temporary name in the same folder and renamed, so a reader
    never sees half a file. Parent folders are created.

    Returns
    -------
    Path
        ``path``.
    """
    data = dji_jpeg_bytes(image, meta, quality=quality)
    path = Path(path)
    with atomic_file(path, durable=False) as fh:  # the twin's images can be made again
        fh.write(data)
    return path


# --------------------------------------------------------------------------- checks
def _check_meta(meta: ImageMetadata) -> tuple[float, float]:
    """Raise ValueError where ``meta`` cannot be written; return its latitude, longitude."""
    if meta.lat_deg is None or meta.lon_deg is None:
        raise ValueError(
            "meta.lat_deg and meta.lon_deg are required: a DJI image always carries its position"
        )
    for name in _FLOAT_FIELDS:
        value = getattr(meta, name)
        if value is not None and not math.isfinite(value):
            raise ValueError(f"meta.{name} is {value}; give a finite number or None")
    if not (-90.0 <= meta.lat_deg <= 90.0 and -180.0 <= meta.lon_deg <= 180.0):
        raise ValueError(
            f"position ({meta.lat_deg}, {meta.lon_deg}) is out of range; lat_deg first, then lon_deg"
        )
    if meta.rtk_flag is not None and not 0 <= meta.rtk_flag <= 255:
        raise ValueError(f"meta.rtk_flag is {meta.rtk_flag}; DJI's RtkFlag is 0–255 (50 = fixed)")
    for name, _ in _RTK_STD_TAGS:
        value = getattr(meta, name)
        if value is not None and value < 0:
            raise ValueError(f"meta.{name} is {value}; a standard deviation cannot be negative")
    if meta.lrf_distance_m is None:
        extra = [f for f, _ in _LRF_TAGS[1:] if getattr(meta, f) is not None]
        if extra:
            raise ValueError(f"{extra} given without lrf_distance_m; the laser target needs its range")
    elif meta.lrf_distance_m <= 0:
        raise ValueError(f"meta.lrf_distance_m is {meta.lrf_distance_m}; a laser range must be positive")
    for name in ("gps_dop", "gps_h_error_m"):
        value = getattr(meta, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ValueError(f"meta.{name} is {value}; give a finite, non-negative number or None")
    if meta.exif_gps_status not in (None, "A", "V"):
        raise ValueError(f"meta.exif_gps_status is {meta.exif_gps_status!r}; EXIF allows 'A' or 'V'")
    if meta.gps_measure_mode not in (None, "2", "3"):
        raise ValueError(f"meta.gps_measure_mode is {meta.gps_measure_mode!r}; EXIF allows '2' or '3'")
    for name in ("make", "camera_model", "image_source", "gps_status"):
        text = getattr(meta, name)
        if text is not None and not (text.isascii() and text.isprintable() and text.strip()):
            raise ValueError(f"meta.{name} is {text!r}; EXIF text must be printable ASCII")
    if meta.datetime_original is not None and meta.datetime_original.tzinfo is not None:
        raise ValueError(
            "meta.datetime_original must be naive local time: EXIF DateTimeOriginal has no offset"
        )
    return meta.lat_deg, meta.lon_deg


def _encode(image: ImageInput, quality: int) -> bytes:
    if isinstance(image, bytes | bytearray):
        return bytes(image)
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError("image must be a uint8 array (BGR or grey) or the bytes of a JPEG")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ValueError(f"image must have shape (h, w) or (h, w, 3), got {image.shape}")
    h, w = image.shape[:2]
    if not (0 < h <= _MAX_JPEG_SIDE and 0 < w <= _MAX_JPEG_SIDE):
        raise ValueError(f"image of {w}x{h} pixels cannot be a JPEG (1 to {_MAX_JPEG_SIDE} per side)")
    if isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100:
        raise ValueError(f"quality is {quality!r}; give an integer from 1 to 100")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("OpenCV could not encode the image as JPEG")
    return bytes(np.asarray(buf, dtype=np.uint8).tobytes())


def _app1(payload: bytes) -> bytes:
    if len(payload) > _MAX_SEGMENT_PAYLOAD:
        raise ValueError(f"APP1 payload of {len(payload)} bytes exceeds the JPEG segment limit")
    return b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload


# --------------------------------------------------------------------------- EXIF
_IfdEntry = tuple[int, int, int, bytes]  # tag, type, count, value bytes (little-endian)


def _ascii(text: str) -> _IfdEntry:
    raw = text.encode("ascii") + b"\x00"
    return (0, _ASCII, len(raw), raw)


def _entry(tag: int, value: _IfdEntry) -> _IfdEntry:
    return (tag, value[1], value[2], value[3])


def _short(tag: int, value: int) -> _IfdEntry:
    return (tag, _SHORT, 1, struct.pack("<H", value))


def _long(tag: int, value: int) -> _IfdEntry:
    return (tag, _LONG, 1, struct.pack("<I", value))


def _rationals(tag: int, pairs: list[tuple[int, int]]) -> _IfdEntry:
    return (tag, _RATIONAL, len(pairs), b"".join(struct.pack("<II", n, d) for n, d in pairs))


def _dms(value_deg: float) -> list[tuple[int, int]]:
    """|value| as degrees/1, minutes/1, seconds/GPS_SECONDS_DENOMINATOR, carried exactly."""
    units = round(abs(value_deg) * 3600 * GPS_SECONDS_DENOMINATOR)
    degrees, rest = divmod(units, 3600 * GPS_SECONDS_DENOMINATOR)
    minutes, seconds = divmod(rest, 60 * GPS_SECONDS_DENOMINATOR)
    return [(degrees, 1), (minutes, 1), (seconds, GPS_SECONDS_DENOMINATOR)]


def _ifd_bytes(entries: list[_IfdEntry], offset: int) -> bytes:
    """One IFD placed at ``offset`` in the TIFF, followed by its out-of-line values."""
    entries = sorted(entries)
    data_at = offset + 2 + 12 * len(entries) + 4
    head = bytearray(struct.pack("<H", len(entries)))
    data = bytearray()
    for tag, typ, count, value in entries:
        if len(value) <= 4:
            head += struct.pack("<HHI", tag, typ, count) + value.ljust(4, b"\x00")
        else:
            head += struct.pack("<HHII", tag, typ, count, data_at + len(data))
            data += value + (b"\x00" if len(value) % 2 else b"")  # keep offsets word-aligned
    head += struct.pack("<I", 0)  # no next IFD (no thumbnail)
    return bytes(head + data)


def _exif_tiff(meta: ImageMetadata, lat_deg: float, lon_deg: float, width: int, height: int) -> bytes:
    when = meta.datetime_original.strftime("%Y:%m:%d %H:%M:%S") if meta.datetime_original else None
    ifd0 = [
        _entry(0x010F, _ascii(meta.make or "DJI")),
        _entry(0x0110, _ascii(meta.camera_model or "ZH20T")),
        _short(0x0112, 1),  # orientation: top-left
        _rationals(0x011A, [(72, 1)]),
        _rationals(0x011B, [(72, 1)]),
        _short(0x0128, 2),  # resolution unit: inch
        _short(0x0213, 1),  # YCbCr positioning: centred
    ]
    if when:
        ifd0.append(_entry(0x0132, _ascii(when)))
    exif_ifd = [
        (0x9000, _UNDEFINED, 4, b"0230"),
        (0x9101, _UNDEFINED, 4, bytes([1, 2, 3, 0])),  # components: Y, Cb, Cr
        (0xA000, _UNDEFINED, 4, b"0100"),  # FlashpixVersion
        _short(0xA001, 1),  # colour space: sRGB
        _long(0xA002, width),
        _long(0xA003, height),
    ]
    if when:
        exif_ifd += [_entry(0x9003, _ascii(when)), _entry(0x9004, _ascii(when))]
    if meta.focal_length_mm is not None:
        exif_ifd.append(_rationals(0x920A, [(round(meta.focal_length_mm * 100), 100)]))
    gps = [
        # GPSHPositioningError came with GPS version 2.3 (Exif 2.31); without it, DJI's 2.2
        (0x0000, _BYTE, 4, bytes([2, 3 if meta.gps_h_error_m is not None else 2, 0, 0])),
        _entry(0x0001, _ascii("N" if lat_deg >= 0 else "S")),
        _rationals(0x0002, _dms(lat_deg)),
        _entry(0x0003, _ascii("E" if lon_deg >= 0 else "W")),
        _rationals(0x0004, _dms(lon_deg)),
    ]
    if meta.abs_alt_m is not None:
        gps += [
            (0x0005, _BYTE, 1, bytes([1 if meta.abs_alt_m < 0 else 0])),  # 1: below sea level
            _rationals(0x0006, [(round(abs(meta.abs_alt_m) * _ALTITUDE_DENOMINATOR), _ALTITUDE_DENOMINATOR)]),
        ]
    if meta.exif_gps_status is not None:
        gps.append(_entry(0x0009, _ascii(meta.exif_gps_status)))
    if meta.gps_measure_mode is not None:
        gps.append(_entry(0x000A, _ascii(meta.gps_measure_mode)))
    if meta.gps_dop is not None:
        gps.append(_rationals(0x000B, [(round(meta.gps_dop * _DOP_DENOMINATOR), _DOP_DENOMINATOR)]))
    if meta.gps_h_error_m is not None:
        error = round(meta.gps_h_error_m * _ALTITUDE_DENOMINATOR)
        gps.append(_rationals(0x001F, [(error, _ALTITUDE_DENOMINATOR)]))
    # IFD0's size does not depend on the pointer values, so lay out once with zeros.
    pointers = [_long(0x8769, 0), _long(0x8825, 0)]
    exif_at = 8 + len(_ifd_bytes(ifd0 + pointers, 8))
    exif_block = _ifd_bytes(exif_ifd, exif_at)
    gps_at = exif_at + len(exif_block)
    ifd0_block = _ifd_bytes([*ifd0, _long(0x8769, exif_at), _long(0x8825, gps_at)], 8)
    return b"II*\x00" + struct.pack("<I", 8) + ifd0_block + exif_block + _ifd_bytes(gps, gps_at)


# --------------------------------------------------------------------------- XMP
def _xmp_packet(meta: ImageMetadata) -> str:
    attrs: list[tuple[str, str]] = []
    if meta.datetime_original is not None:
        day = meta.datetime_original.strftime("%Y-%m-%d")
        attrs += [("xmp:ModifyDate", day), ("xmp:CreateDate", day)]
    attrs += [
        ("tiff:Make", meta.make or "DJI"),
        ("tiff:Model", meta.camera_model or "ZH20T"),
        ("dc:format", "image/jpg"),
        ("drone-dji:Version", "1.0"),
    ]
    if meta.image_source is not None:
        attrs.append(("drone-dji:ImageSource", meta.image_source))
    status = meta.gps_status or ("RTK" if meta.rtk_flag is not None else "Normal")
    attrs.append(("drone-dji:GpsStatus", status))
    for name, tag in _POSE_TAGS:
        value = getattr(meta, name)
        if value is not None:
            attrs.append((f"drone-dji:{tag}", format_xmp_value(tag, value)))
    attrs += [("drone-dji:CamReverse", "0"), ("drone-dji:GimbalReverse", "0")]
    if meta.rtk_flag is not None:
        attrs.append(("drone-dji:RtkFlag", str(meta.rtk_flag)))
    for name, tag in _RTK_STD_TAGS:
        value = getattr(meta, name)
        if value is not None:
            attrs.append((f"drone-dji:{tag}", format_xmp_value(tag, value)))
    if meta.lrf_distance_m is not None:
        attrs.append(("drone-dji:LRFStatus", "Normal"))
        for name, tag in _LRF_TAGS:
            value = getattr(meta, name)
            if value is not None:
                attrs.append((f"drone-dji:{tag}", format_xmp_value(tag, value)))
    attrs += [
        ("crs:Version", "7.0"),
        ("crs:HasSettings", "False"),
        ("crs:HasCrop", "False"),
        ("crs:AlreadyApplied", "False"),
    ]
    body = "\n".join(f"   {key}={quoteattr(value)}" for key, value in attrs)
    return (
        '<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n'
        '<x:xmpmeta xmlns:x="adobe:ns:meta/">\n'
        ' <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
        '  <rdf:Description rdf:about="DJI Meta Data"\n'
        '    xmlns:tiff="http://ns.adobe.com/tiff/1.0/"\n'
        '    xmlns:exif="http://ns.adobe.com/exif/1.0/"\n'
        '    xmlns:xmp="http://ns.adobe.com/xap/1.0/"\n'
        '    xmlns:xmpMM="http://ns.adobe.com/xap/1.0/mm/"\n'
        '    xmlns:dc="http://purl.org/dc/elements/1.1/"\n'
        '    xmlns:crs="http://ns.adobe.com/camera-raw-settings/1.0/"\n'
        f'    xmlns:drone-dji="{DRONE_DJI_NS}"\n'
        f"{body}>\n"
        "  </rdf:Description>\n"
        " </rdf:RDF>\n"
        "</x:xmpmeta>\n"
        '<?xpacket end="w"?>'
    )
