"""Reading DJI image metadata: the EXIF GPS block and the XMP ``drone-dji`` tags.

A DJI M300 RTK + H20T JPEG carries its pose twice:

* **XMP** (an APP1 segment starting ``http://ns.adobe.com/xap/1.0/``): an
  ``rdf:Description`` in the ``drone-dji`` namespace (``http://www.dji.com/drone-dji/1.0/``)
  whose attributes are signed decimal strings, as ``drone-dji:GpsLatitude="+29.600123450"``,
  ``drone-dji:GpsLongtitude`` (sic; DJI misspells it, some firmware writes
  ``GpsLongitude``), ``AbsoluteAltitude``, ``RelativeAltitude``, ``Gimbal{Roll,Yaw,Pitch}Degree``,
  ``Flight{Roll,Yaw,Pitch}Degree``, ``GpsStatus`` (``RTK`` or ``Normal``), ``RtkFlag``,
  ``RtkStd{Lon,Lat,Hgt}``, ``ImageSource`` and,
  where the laser rangefinder fired, ``LRFStatus``, ``LRFTargetDistance``,
  ``LRFTargetLat``, ``LRFTargetLon``, ``LRFTargetAbsAlt``. Some writers put the values in
  child elements instead of attributes; both are read.
* **EXIF** (an APP1 segment starting ``Exif\\0\\0``): IFD0 ``Make``/``Model``, the Exif
  IFD's ``DateTimeOriginal`` and ``FocalLength`` (a zoom image's field of view), and the
  GPS IFD's latitude/longitude as degree, minute, second rationals with N/S/E/W
  references and ``GPSAltitude`` with its reference; and,
  where a writer gives them, the GPS quality tags ``GPSStatus`` (A/V), ``GPSMeasureMode``
  (2/3), ``GPSDOP`` and ``GPSHPositioningError`` (Exif 2.31). DJI cameras without RTK write
  none of these; the position's σ is then a default (see :func:`damwatch.sfm.priors.prior_sigma`).

XMP values win (full precision); the EXIF GPS block is the fallback for files whose XMP
was stripped (by editing tools, for instance).

Frames and units
----------------
* ``lat_deg``, ``lon_deg``: WGS-84 degrees as the aircraft reports them (north, east
  positive).
* ``abs_alt_m``: DJI ``AbsoluteAltitude``, metres. Its datum (geoid or ellipsoid) depends
  on aircraft, firmware and positioning mode; check it against a GCP before trusting it.
* ``rel_alt_m``: height above the take-off point, metres.
* gimbal and flight angles: degrees; yaw from true north, clockwise positive; pitch
  negative downwards (-90 = nadir).

Safety
------
Only the segments before the first SOS (start of scan) are parsed; each is at most
64 KiB by the JPEG format. XMP is parsed with ``xml.etree`` after rejecting any
``<!DOCTYPE``/``<!ENTITY``, so no entity can be declared, let alone fetched. Files are
memory-mapped, not read whole.
"""

from __future__ import annotations

import math
import mmap
import os
import re
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from damwatch.errors import ImageMetadataError

__all__ = [
    "DRONE_DJI_NS",
    "EXIF_APP1_HEADER",
    "IMAGE_SUFFIXES",
    "RTK_FIXED",
    "RTK_FLAG_NAMES",
    "RTK_FLOAT",
    "RTK_NONE",
    "RTK_SINGLE",
    "XMP_APP1_HEADER",
    "ImageMetadata",
    "ImageRecord",
    "JpegLayout",
    "SkippedImage",
    "jpeg_layout",
    "list_dji_images",
    "read_dji_metadata",
    "read_dji_metadata_bytes",
    "rtk_flag_name",
    "scan_dji_folder",
]

DRONE_DJI_NS = "http://www.dji.com/drone-dji/1.0/"
"""XML namespace of DJI's XMP tags (prefix ``drone-dji``)."""

XMP_APP1_HEADER = b"http://ns.adobe.com/xap/1.0/\x00"
"""Start of the payload of an APP1 segment that holds an XMP packet."""
EXIF_APP1_HEADER = b"Exif\x00\x00"
"""Start of the payload of an APP1 segment that holds EXIF (a TIFF structure)."""

IMAGE_SUFFIXES = (".jpg", ".jpeg")
"""File name endings :func:`scan_dji_folder` reads (compared case-insensitively)."""

# RtkFlag is the solution type of DJI's RTK receiver, in NovAtel's numbering; DJI's Onboard
# SDK documents it for Telemetry::RTK::posHealthFlag, and states that only 50 is a fix.
RTK_NONE = 0
"""RtkFlag: no solution (no position)."""
RTK_SINGLE = 16
"""RtkFlag: single-point (autonomous GNSS) position, metre level."""
RTK_FLOAT = 34
"""RtkFlag: floating narrow-lane ambiguity solution (RTK float), decimetre level."""
RTK_FIXED = 50
"""RtkFlag: integer narrow-lane ambiguity solution (RTK fixed), centimetre level."""

RTK_FLAG_NAMES: Mapping[int, str] = {
    0: "none",
    1: "fixed position (FIX POSITION command)",
    2: "fixed height (FIX HEIGHT/AUTO command)",
    8: "Doppler velocity",
    16: "single point",
    17: "pseudorange differential",
    18: "SBAS",
    19: "propagated (Kalman filter, no new observations)",
    20: "OmniSTAR VBS",
    32: "float (L1)",
    33: "float (ionosphere-free)",
    34: "float (narrow-lane)",
    48: "fixed (L1 integer)",
    49: "fixed (wide-lane integer)",
    50: "fixed (narrow-lane integer)",
}
"""Meaning of every documented RtkFlag value (DJI OSDK ``posHealthFlag``, NovAtel codes)."""

_MAX_XMP_PACKET_BYTES = 65_535  # one APP1 segment; DJI does not use extended XMP
_MAX_IFD_ENTRIES = 512
_MAX_UNMAPPED_BYTES = 256 * 2**20  # an H20T zoom JPEG is about 10 MiB

_DECIMAL = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(r"[+-]?\d+")

# JPEG markers without a length field.
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})
# Start-of-frame markers (baseline, extended, progressive, lossless; Huffman or arithmetic).
_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_SOI = 0xD8
_EOI = 0xD9
_SOS = 0xDA


@dataclass(frozen=True)
class ImageMetadata:
    """What damwatch needs from one DJI image's metadata; ``None`` where absent.

    Attributes
    ----------
    lat_deg, lon_deg : float
        Camera position, WGS-84 degrees (north, east positive).
    abs_alt_m : float
        DJI ``AbsoluteAltitude``, metres (see the module notes on its datum).
    rel_alt_m : float
        DJI ``RelativeAltitude``: height above the take-off point, metres.
    gimbal_yaw_deg, gimbal_pitch_deg, gimbal_roll_deg : float
        Camera (gimbal) attitude, degrees; yaw from true north, clockwise; pitch -90 at nadir.
    flight_yaw_deg, flight_pitch_deg, flight_roll_deg : float
        Aircraft body attitude, degrees.
    rtk_flag : int
        DJI ``RtkFlag``: 50 RTK fixed, 34 RTK float, 16 single point, 0 none
        (all values in :data:`RTK_FLAG_NAMES`).
    rtk_std_lon_m, rtk_std_lat_m, rtk_std_hgt_m : float
        RTK standard deviations east, north and up, metres.
    lrf_distance_m : float
        Laser rangefinder slant distance to the target, metres; ``None`` when the laser
        did not fire or reported no valid range.
    lrf_target_lat_deg, lrf_target_lon_deg : float
        Target position DJI computed from the range, WGS-84 degrees.
    lrf_target_abs_alt_m : float
        Target altitude on the ``AbsoluteAltitude`` datum, metres.
    width, height : int
        Image size in pixels, from the JPEG frame header.
    camera_model, make : str
        EXIF ``Model`` (``"ZH20T"`` for an H20T) and ``Make`` (``"DJI"``).
    datetime_original : datetime
        EXIF ``DateTimeOriginal``, naive: DJI writes the controller's local time.
    image_source : str
        DJI ``ImageSource``: ``"WideCamera"``, ``"ZoomCamera"`` or ``"InfraredCamera"``.
    focal_length_mm : float
        EXIF ``FocalLength``, millimetres (a zoom image's decides its field of view).
    gps_status : str
        DJI ``GpsStatus``: ``"RTK"`` when the RTK module positioned the image, else
        ``"Normal"`` (the aircraft's own GNSS).
    exif_gps_status : str
        EXIF ``GPSStatus``: ``"A"`` (measurement active) or ``"V"`` (void: no valid fix).
    gps_measure_mode : str
        EXIF ``GPSMeasureMode``: ``"2"`` (2-D fix) or ``"3"`` (3-D fix).
    gps_dop : float
        EXIF ``GPSDOP``, dimensionless: HDOP for a 2-D fix, PDOP for a 3-D one (Exif 2.3).
    gps_h_error_m : float
        EXIF ``GPSHPositioningError``, horizontal positioning error, metres (Exif 2.31
        does not say which statistic).
    """

    lat_deg: float | None = None
    lon_deg: float | None = None
    abs_alt_m: float | None = None
    rel_alt_m: float | None = None
    gimbal_yaw_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_roll_deg: float | None = None
    flight_yaw_deg: float | None = None
    flight_pitch_deg: float | None = None
    flight_roll_deg: float | None = None
    rtk_flag: int | None = None
    rtk_std_lon_m: float | None = None
    rtk_std_lat_m: float | None = None
    rtk_std_hgt_m: float | None = None
    lrf_distance_m: float | None = None
    lrf_target_lat_deg: float | None = None
    lrf_target_lon_deg: float | None = None
    lrf_target_abs_alt_m: float | None = None
    width: int | None = None
    height: int | None = None
    camera_model: str | None = None
    make: str | None = None
    datetime_original: datetime | None = None
    image_source: str | None = None
    gps_status: str | None = None
    exif_gps_status: str | None = None
    gps_measure_mode: str | None = None
    gps_dop: float | None = None
    gps_h_error_m: float | None = None
    focal_length_mm: float | None = None

    @property
    def rtk_fixed(self) -> bool:
        """Whether the position is an RTK fixed solution (``rtk_flag == 50``)."""
        return self.rtk_flag == RTK_FIXED


@dataclass(frozen=True)
class ImageRecord:
    """One image that :func:`scan_dji_folder` read."""

    path: Path
    meta: ImageMetadata


@dataclass(frozen=True)
class SkippedImage:
    """One image that :func:`scan_dji_folder` could not read, and why."""

    path: Path
    reason: str


@dataclass(frozen=True)
class JpegLayout:
    """Marker segments of a JPEG up to its first scan.

    Attributes
    ----------
    segments : tuple of (marker, start, end)
        Each marker segment before the first SOS: its marker byte (``0xE1`` for APP1) and
        the byte range ``data[start:end]`` of its payload (after the two length bytes).
        ``start - 4`` is where the segment's ``FF xx`` begins.
    sos_offset : int
        Offset of the ``FF DA`` that starts the first scan.
    width, height : int
        Image size from the frame header, pixels.
    """

    segments: tuple[tuple[int, int, int], ...]
    sos_offset: int
    width: int
    height: int


def rtk_flag_name(flag: int) -> str:
    """Human-readable name of a DJI RtkFlag value, e.g. ``50 -> "fixed (narrow-lane integer)"``."""
    return RTK_FLAG_NAMES.get(flag, f"unknown ({flag})")


# --------------------------------------------------------------------------- public API
def read_dji_metadata(path: str | Path) -> ImageMetadata:
    """Read the position, attitude, RTK and laser metadata of one DJI JPEG.

    Parameters
    ----------
    path
        A JPEG written by a DJI camera (or by :func:`damwatch.synth.dji_metadata.write_dji_jpeg`).

    Returns
    -------
    ImageMetadata
        ``lat_deg``, ``lon_deg``, ``width`` and ``height`` are always set; every other
        field is ``None`` where the file does not carry it.

    Raises
    ------
    ImageMetadataError
        If the file cannot be read, is not a JPEG, is truncated, has a malformed EXIF or
        XMP block or a malformed tag value, or carries no GPS position.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size == 0:
                raise ImageMetadataError(path, "file is empty; copy it again from the aircraft's card")
            try:
                mapped = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            except (OSError, ValueError):  # some filesystems cannot map: read instead
                if size > _MAX_UNMAPPED_BYTES:
                    raise ImageMetadataError(
                        path, f"file of {size} bytes is too large for a DJI image and cannot be memory-mapped"
                    ) from None
                return _parse(fh.read(), path)
            with mapped:
                return _parse(mapped, path)
    except OSError as exc:
        raise ImageMetadataError(path, f"cannot read the file: {exc.strerror or exc}") from None


def read_dji_metadata_bytes(data: bytes, *, name: str | Path = "<bytes>") -> ImageMetadata:
    """Like :func:`read_dji_metadata`, from the bytes of a JPEG file held in memory.

    Parameters
    ----------
    data
        The whole JPEG file.
    name
        What error messages call the image (its file name, a URL...).
    """
    if not data:
        raise ImageMetadataError(name, "file is empty; copy it again from the aircraft's card")
    return _parse(data, Path(name))


def list_dji_images(
    folder: str | Path, *, suffixes: Iterable[str] = IMAGE_SUFFIXES
) -> tuple[list[Path], list[SkippedImage]]:
    """The image files of a folder, in name order, without reading them; a file that links
    outside the folder is put aside (with the reason), not followed.

    Parameters
    ----------
    folder
        The folder; not searched recursively.
    suffixes
        File name endings to take, case-insensitive; other files (DJI's ``.MRK``,
        ``.NAV``, ``.DNG`` ...) are ignored.

    Raises
    ------
    ImageMetadataError
        Only if ``folder`` itself is not a readable folder.
    """
    root = Path(folder)
    wanted = tuple(s.lower() for s in suffixes)
    try:
        entries = sorted(root.iterdir(), key=lambda p: p.name)
    except OSError as exc:
        raise ImageMetadataError(root, f"cannot list the image folder: {exc.strerror or exc}") from None
    root_resolved = root.resolve()
    files: list[Path] = []
    skipped: list[SkippedImage] = []
    for entry in entries:
        if not entry.name.lower().endswith(wanted) or entry.is_dir():
            continue
        if not entry.resolve().is_relative_to(root_resolved):
            skipped.append(SkippedImage(entry, f"{entry}: links outside {root}; copy the image in instead"))
            continue
        files.append(entry)
    return files, skipped


def scan_dji_folder(
    folder: str | Path, *, suffixes: Iterable[str] = IMAGE_SUFFIXES
) -> tuple[list[ImageRecord], list[SkippedImage]]:
    """Read every DJI JPEG in a folder (:func:`list_dji_images`); one bad file never stops
    the batch.

    Returns
    -------
    records, skipped
        The images read, and each image that could not be, with the reason (the message of
        the :class:`~damwatch.errors.ImageMetadataError`, which names the file).

    Raises
    ------
    ImageMetadataError
        Only if ``folder`` itself is not a readable folder.
    """
    files, skipped = list_dji_images(folder, suffixes=suffixes)
    records: list[ImageRecord] = []
    for entry in files:
        try:
            records.append(ImageRecord(entry, read_dji_metadata(entry)))
        except ImageMetadataError as exc:
            skipped.append(SkippedImage(entry, str(exc)))
    return records, sorted(skipped, key=lambda s: s.path.name)


# --------------------------------------------------------------------------- JPEG
def jpeg_layout(data: bytes | mmap.mmap, path: str | Path = "<bytes>") -> JpegLayout:
    """Walk a JPEG's marker segments up to the first scan and check that it is complete.

    Parameters
    ----------
    data
        The whole file.
    path
        What error messages call the file.

    Raises
    ------
    ImageMetadataError
        If the data are not a JPEG, a segment runs past the end, there is no frame header
        or no scan, or the image data end without an EOI marker (a truncated file).
    """
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != _SOI:
        raise ImageMetadataError(
            path,
            "not a JPEG file (no FF D8 start-of-image marker); DJI images are JPEGs: remove or convert it",
        )
    segments: list[tuple[int, int, int]] = []
    width = height = 0
    pos = 2
    while True:
        if pos >= n:
            raise ImageMetadataError(path, "JPEG is truncated before its image data; copy it again")
        if data[pos] != 0xFF:
            raise ImageMetadataError(path, f"JPEG is corrupt: expected a marker at byte {pos}")
        while pos < n and data[pos] == 0xFF:  # fill bytes may pad a marker
            pos += 1
        if pos >= n:
            raise ImageMetadataError(path, "JPEG is truncated before its image data; copy it again")
        marker = data[pos]
        pos += 1
        if marker in _STANDALONE:
            continue
        if marker == _EOI:
            raise ImageMetadataError(path, "JPEG has no image data (end-of-image before any scan)")
        if marker == _SOS:
            sos = pos - 2
            break
        if pos + 2 > n:
            raise ImageMetadataError(path, "JPEG is truncated inside a segment header; copy it again")
        length = (data[pos] << 8) | data[pos + 1]
        if length < 2 or pos + length > n:
            raise ImageMetadataError(
                path,
                f"JPEG is truncated or corrupt: segment FF {marker:02X} at byte {pos - 2} runs past the end; "
                "copy it again from the aircraft's card",
            )
        start, end = pos + 2, pos + length
        segments.append((marker, start, end))
        if marker in _SOF:
            if end - start < 6:
                raise ImageMetadataError(path, "JPEG frame header is too short")
            height = (data[start + 1] << 8) | data[start + 2]
            width = (data[start + 3] << 8) | data[start + 4]
            if width == 0 or height == 0:
                raise ImageMetadataError(path, f"JPEG frame header gives an image of {width}x{height} pixels")
        pos = end
    if width == 0:
        raise ImageMetadataError(path, "JPEG has no frame header (SOF); the file is corrupt")
    # Inside entropy-coded data an FF is always followed by 00 or a restart marker, so an
    # FF D9 after the first scan can only be the end-of-image marker.
    if data.rfind(b"\xff\xd9", sos + 2) < 0:
        raise ImageMetadataError(
            path,
            "JPEG is truncated: the image data have no end-of-image marker; "
            "copy it again from the aircraft's card",
        )
    return JpegLayout(tuple(segments), sos, width, height)


def _parse(data: bytes | mmap.mmap, path: Path) -> ImageMetadata:
    layout = jpeg_layout(data, path)
    exif: _Exif | None = None
    xmp: dict[str, str] | None = None
    for marker, start, end in layout.segments:
        if marker != 0xE1:
            continue
        head = data[start : start + len(XMP_APP1_HEADER)]
        if exif is None and head.startswith(EXIF_APP1_HEADER):
            exif = _parse_exif(data[start + len(EXIF_APP1_HEADER) : end], path)
        elif xmp is None and head == XMP_APP1_HEADER:
            xmp = _parse_xmp(data[start + len(XMP_APP1_HEADER) : end], path)
    return _combine(exif or _Exif(), xmp or {}, layout, path)


# --------------------------------------------------------------------------- XMP
def _parse_xmp(packet: bytes, path: Path) -> dict[str, str]:
    """The ``drone-dji`` properties of an XMP packet, local name -> stripped text."""
    if len(packet) > _MAX_XMP_PACKET_BYTES:
        raise ImageMetadataError(path, "XMP packet is larger than one APP1 segment can be", field="XMP")
    text = packet.strip(b"\x00 \t\r\n")
    upper = text.upper()
    if b"<!DOCTYPE" in upper or b"<!ENTITY" in upper:
        raise ImageMetadataError(
            path,
            "XMP packet declares a DOCTYPE or ENTITY, which DJI never writes; refusing to parse it",
            field="XMP",
        )
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ImageMetadataError(
            path,
            f"XMP packet is not well-formed XML ({exc}); the file was damaged or badly edited",
            field="XMP",
        ) from None
    prefix = "{" + DRONE_DJI_NS + "}"
    values: dict[str, str] = {}
    for desc in root.iter("{http://www.w3.org/1999/02/22-rdf-syntax-ns#}Description"):
        for key, value in desc.attrib.items():
            if key.startswith(prefix):
                values.setdefault(key[len(prefix) :], value.strip())
        for child in desc:
            if child.tag.startswith(prefix) and len(child) == 0:
                values.setdefault(child.tag[len(prefix) :], (child.text or "").strip())
    return values


def _xmp_float(xmp: Mapping[str, str], tag: str, path: Path) -> float | None:
    raw = xmp.get(tag)
    if raw is None:
        return None
    if not _DECIMAL.fullmatch(raw):
        raise ImageMetadataError(
            path, f"XMP drone-dji:{tag} is {raw!r}, not a decimal number; the file was damaged", field=tag
        )
    value = float(raw)
    if not math.isfinite(value):
        raise ImageMetadataError(path, f"XMP drone-dji:{tag} is {raw!r}, out of range", field=tag)
    return value


def _xmp_int(xmp: Mapping[str, str], tag: str, path: Path) -> int | None:
    raw = xmp.get(tag)
    if raw is None:
        return None
    if not _INTEGER.fullmatch(raw):
        raise ImageMetadataError(path, f"XMP drone-dji:{tag} is {raw!r}, not an integer", field=tag)
    return int(raw)


# --------------------------------------------------------------------------- EXIF
@dataclass(frozen=True)
class _Exif:
    make: str | None = None
    model: str | None = None
    datetime_original: str | None = None
    lat_ref: str | None = None
    lat_dms: tuple[float, ...] | None = None
    lon_ref: str | None = None
    lon_dms: tuple[float, ...] | None = None
    alt_ref: int | None = None
    alt: float | None = None
    gps_status: str | None = None
    measure_mode: str | None = None
    dop: float | None = None
    h_error: float | None = None
    focal_mm: float | None = None


_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8}
_Entry = tuple[int, int, bytes]  # type, count, raw value bytes


def _parse_exif(tiff: bytes, path: Path) -> _Exif:
    """IFD0 Make/Model, Exif DateTimeOriginal and the GPS tags of a TIFF-structured block."""
    if len(tiff) < 8 or tiff[:4] not in (b"II*\x00", b"MM\x00*"):
        raise ImageMetadataError(
            path, "EXIF block has no valid TIFF header; the file is damaged", field="EXIF"
        )
    bo = "<" if tiff[:2] == b"II" else ">"
    (ifd0_offset,) = struct.unpack_from(bo + "I", tiff, 4)
    ifd0 = _read_ifd(tiff, ifd0_offset, bo, path, "IFD0")
    exif_ifd = (
        _read_ifd(tiff, _pointer(ifd0, 0x8769, bo, path), bo, path, "Exif IFD") if 0x8769 in ifd0 else {}
    )
    gps = _read_ifd(tiff, _pointer(ifd0, 0x8825, bo, path), bo, path, "GPS IFD") if 0x8825 in ifd0 else {}
    alt = _rationals(gps, 0x0006, bo, path, "GPSAltitude", 1)
    alt_ref = _exif_int(gps, 0x0005, bo, path, "GPSAltitudeRef")
    dop = _advisory_rational(gps, 0x000B, bo, path, "GPSDOP")
    h_error = _advisory_rational(gps, 0x001F, bo, path, "GPSHPositioningError")
    focal = _advisory_rational(exif_ifd, 0x920A, bo, path, "FocalLength")
    return _Exif(
        make=_ascii(ifd0, 0x010F, path, "Make"),
        model=_ascii(ifd0, 0x0110, path, "Model"),
        datetime_original=_ascii(exif_ifd, 0x9003, path, "DateTimeOriginal"),
        lat_ref=_ascii(gps, 0x0001, path, "GPSLatitudeRef"),
        lat_dms=_rationals(gps, 0x0002, bo, path, "GPSLatitude", 3),
        lon_ref=_ascii(gps, 0x0003, path, "GPSLongitudeRef"),
        lon_dms=_rationals(gps, 0x0004, bo, path, "GPSLongitude", 3),
        alt_ref=alt_ref,
        alt=alt[0] if alt else None,
        gps_status=_ascii(gps, 0x0009, path, "GPSStatus"),
        measure_mode=_ascii(gps, 0x000A, path, "GPSMeasureMode"),
        dop=dop,
        h_error=h_error,
        focal_mm=focal if focal is not None and focal > 0 else None,
    )


def _read_ifd(tiff: bytes, offset: int, bo: str, path: Path, name: str) -> dict[int, _Entry]:
    if offset < 8 or offset + 2 > len(tiff):
        raise ImageMetadataError(
            path, f"EXIF {name} offset {offset} lies outside the EXIF block", field="EXIF"
        )
    (count,) = struct.unpack_from(bo + "H", tiff, offset)
    if count > _MAX_IFD_ENTRIES or offset + 2 + 12 * count > len(tiff):
        raise ImageMetadataError(path, f"EXIF {name} is truncated or corrupt ({count} entries)", field="EXIF")
    entries: dict[int, _Entry] = {}
    for i in range(count):
        tag, typ, n, value_or_offset = struct.unpack_from(bo + "HHI4s", tiff, offset + 2 + 12 * i)
        size = _TYPE_SIZES.get(typ)
        if size is None:
            continue  # unknown type: skip, as the TIFF spec says readers should
        nbytes = size * n
        if nbytes <= 4:
            raw = value_or_offset[:nbytes]
        else:
            (where,) = struct.unpack(bo + "I", value_or_offset)
            if where + nbytes > len(tiff):
                raise ImageMetadataError(
                    path, f"EXIF {name} tag 0x{tag:04X} points outside the EXIF block", field="EXIF"
                )
            raw = tiff[where : where + nbytes]
        entries.setdefault(tag, (typ, n, raw))
    return entries


def _pointer(ifd: Mapping[int, _Entry], tag: int, bo: str, path: Path) -> int:
    typ, n, raw = ifd[tag]
    if typ not in (4, 13) or n != 1:
        raise ImageMetadataError(path, f"EXIF sub-IFD pointer 0x{tag:04X} is malformed", field="EXIF")
    return int(struct.unpack(bo + "I", raw)[0])


def _ascii(ifd: Mapping[int, _Entry], tag: int, path: Path, name: str) -> str | None:
    if tag not in ifd:
        return None
    typ, _, raw = ifd[tag]
    if typ not in (2, 7):
        raise ImageMetadataError(path, f"EXIF {name} is not text", field=name)
    text = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace").strip()
    return text or None


def _exif_int(ifd: Mapping[int, _Entry], tag: int, bo: str, path: Path, name: str) -> int | None:
    if tag not in ifd:
        return None
    typ, n, raw = ifd[tag]
    fmt = {1: "B", 7: "B", 3: "H", 4: "I"}.get(typ)
    if fmt is None or n < 1:
        raise ImageMetadataError(path, f"EXIF {name} is not an integer", field=name)
    return int(struct.unpack_from(bo + fmt, raw)[0])


def _rationals(
    ifd: Mapping[int, _Entry], tag: int, bo: str, path: Path, name: str, count: int
) -> tuple[float, ...] | None:
    if tag not in ifd:
        return None
    typ, n, raw = ifd[tag]
    if typ not in (5, 10) or n != count:
        raise ImageMetadataError(
            path, f"EXIF {name} must be {count} rational(s), found type {typ} x{n}", field=name
        )
    pairs = struct.unpack(bo + ("II" if typ == 5 else "ii") * count, raw)
    out = []
    for num, den in zip(pairs[0::2], pairs[1::2], strict=True):
        if den == 0:
            raise ImageMetadataError(
                path, f"EXIF {name} has a zero denominator; the tag is corrupt", field=name
            )
        out.append(num / den)
    return tuple(out)


def _advisory_rational(ifd: Mapping[int, _Entry], tag: int, bo: str, path: Path, name: str) -> float | None:
    """A quality tag (one rational): ``None`` where absent or malformed (0/0 is a common
    "unknown"), so that a bad advisory tag never costs the image its position."""
    try:
        values = _rationals(ifd, tag, bo, path, name, 1)
    except ImageMetadataError:
        return None
    return values[0] if values and math.isfinite(values[0]) else None


def _dms_to_deg(
    dms: tuple[float, ...], ref: str | None, positive: str, negative: str, path: Path, name: str
) -> float:
    if ref not in (positive, negative):
        raise ImageMetadataError(
            path, f"EXIF {name}Ref is {ref!r}; expected '{positive}' or '{negative}'", field=f"{name}Ref"
        )
    d, m, s = dms
    if m >= 60 or s >= 60 or min(dms) < 0:
        raise ImageMetadataError(path, f"EXIF {name} {d}° {m}' {s}\" is not a valid angle", field=name)
    value = d + m / 60 + s / 3600
    return -value if ref == negative else value


# --------------------------------------------------------------------------- combine
def _combine(exif: _Exif, xmp: Mapping[str, str], layout: JpegLayout, path: Path) -> ImageMetadata:
    lat = _xmp_float(xmp, "GpsLatitude", path)
    lon_tag = "GpsLongtitude" if "GpsLongtitude" in xmp else "GpsLongitude"
    lon = _xmp_float(xmp, lon_tag, path)
    if lat is None or lon is None:
        if exif.lat_dms is not None and exif.lon_dms is not None:
            lat = _dms_to_deg(exif.lat_dms, exif.lat_ref, "N", "S", path, "GPSLatitude")
            lon = _dms_to_deg(exif.lon_dms, exif.lon_ref, "E", "W", path, "GPSLongitude")
        else:
            missing = "no XMP drone-dji:GpsLatitude/GpsLongtitude and no EXIF GPSLatitude/GPSLongitude"
            raise ImageMetadataError(
                path,
                f"image has no GPS position ({missing}); use the original file from the aircraft, "
                "or leave this image out",
                field="GpsLatitude",
            )
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise ImageMetadataError(path, f"GPS position ({lat}, {lon}) is out of range", field="GpsLatitude")
    if lat == 0.0 and lon == 0.0:
        # DJI writes zeros when the aircraft had no GNSS fix at capture.
        raise ImageMetadataError(
            path, "GPS position is 0°, 0° (no GNSS fix at capture); leave this image out", field="GpsLatitude"
        )

    abs_alt = _xmp_float(xmp, "AbsoluteAltitude", path)
    if abs_alt is None and exif.alt is not None:
        if exif.alt_ref not in (None, 0, 1):
            raise ImageMetadataError(
                path, f"EXIF GPSAltitudeRef is {exif.alt_ref}; expected 0 or 1", field="GPSAltitudeRef"
            )
        abs_alt = -exif.alt if exif.alt_ref == 1 else exif.alt

    lrf = {
        tag: _xmp_float(xmp, tag, path)
        for tag in ("LRFTargetDistance", "LRFTargetLat", "LRFTargetLon", "LRFTargetAbsAlt")
    }
    distance = lrf["LRFTargetDistance"]
    status = xmp.get("LRFStatus")
    if (status is not None and status != "Normal") or distance is None or distance <= 0.0:
        # DJI keeps the tags but writes a status such as "TooFar" and a zero range.
        lrf = dict.fromkeys(lrf)

    return ImageMetadata(
        lat_deg=lat,
        lon_deg=lon,
        abs_alt_m=abs_alt,
        rel_alt_m=_xmp_float(xmp, "RelativeAltitude", path),
        gimbal_yaw_deg=_xmp_float(xmp, "GimbalYawDegree", path),
        gimbal_pitch_deg=_xmp_float(xmp, "GimbalPitchDegree", path),
        gimbal_roll_deg=_xmp_float(xmp, "GimbalRollDegree", path),
        flight_yaw_deg=_xmp_float(xmp, "FlightYawDegree", path),
        flight_pitch_deg=_xmp_float(xmp, "FlightPitchDegree", path),
        flight_roll_deg=_xmp_float(xmp, "FlightRollDegree", path),
        rtk_flag=_xmp_int(xmp, "RtkFlag", path),
        rtk_std_lon_m=_xmp_float(xmp, "RtkStdLon", path),
        rtk_std_lat_m=_xmp_float(xmp, "RtkStdLat", path),
        rtk_std_hgt_m=_xmp_float(xmp, "RtkStdHgt", path),
        lrf_distance_m=lrf["LRFTargetDistance"],
        lrf_target_lat_deg=lrf["LRFTargetLat"],
        lrf_target_lon_deg=lrf["LRFTargetLon"],
        lrf_target_abs_alt_m=lrf["LRFTargetAbsAlt"],
        width=layout.width,
        height=layout.height,
        camera_model=exif.model,
        make=exif.make,
        datetime_original=_exif_datetime(exif.datetime_original, path),
        image_source=xmp.get("ImageSource") or None,
        gps_status=xmp.get("GpsStatus") or None,
        exif_gps_status=_one_of(exif.gps_status, ("A", "V")),
        gps_measure_mode=_one_of(exif.measure_mode, ("2", "3")),
        gps_dop=exif.dop,
        gps_h_error_m=exif.h_error,
        focal_length_mm=exif.focal_mm,
    )


def _one_of(text: str | None, allowed: tuple[str, ...]) -> str | None:
    # An advisory quality tag with a value the Exif standard does not define says nothing;
    # it is dropped rather than costing the image.
    value = None if text is None else text.strip().upper()
    return value if value in allowed else None


def _exif_datetime(text: str | None, path: Path) -> datetime | None:
    # EXIF writes an unknown time as blanks or zeros with the separators kept.
    if text is None or text.replace("0", "").replace(":", "").strip() == "":
        return None
    try:
        return datetime.strptime(text, "%Y:%m:%d %H:%M:%S")
    except ValueError:
        raise ImageMetadataError(
            path,
            f"EXIF DateTimeOriginal is {text!r}; expected 'YYYY:MM:DD HH:MM:SS'",
            field="DateTimeOriginal",
        ) from None
