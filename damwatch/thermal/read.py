"""Reading radiometric thermal images: one interface, four formats, told apart by content.

:func:`read_thermal` looks at a file's bytes, not its name, and returns a
:class:`ThermalImage`: temperatures in °C, float32, shape (rows, cols), and the
measurement parameters the conversion used, as recorded per image.

Formats
-------
* **16-bit TIFF, centi-kelvin** (what DJI Thermal Analysis Tool exports and the twin
  writes): ``T[°C] = value / 100 − 273.15``; 0 means no data (NaN).
* **32-bit float TIFF, °C** (tifffile): the values themselves; NaN is no data.
  A TIFF's temperatures are final: the tool that wrote it applied its own emissivity,
  distance and so on, and the file does not say which (recorded as ``None``).
* **FLIR radiometric JPEG** (Zenmuse XT2, FLIR cameras): APP1 segments starting
  ``FLIR\\0`` hold, split into numbered chunks, an FFF container whose record
  directory points at the ``RawData`` record (type 1: the raw sensor counts, as PNG,
  TIFF or bare 16-bit words) and the ``CameraInfo`` record (type 32: Planck R1, R2, B,
  F, O, emissivity, object distance, reflected apparent and atmospheric temperature,
  humidity, IR window, the atmospheric transmission constants, camera model, capture
  time). Layout as ExifTool documents it (``Image::ExifTool::FLIR``). The counts become
  temperatures with FLIR's radiometric equation, :func:`flir_raw_to_celsius`.
* **DJI R-JPEG** (H20T, H30T, M30T, M3T; EXIF ``Make`` DJI and the raw thermal data in
  APP3 segments): DJI's format is not published, so damwatch calls **the user's own
  copy of DJI Thermal SDK** (``libdirp.so``, located by ``thermal.dji_sdk`` or the
  environment variable ``DAMWATCH_DJI_TSDK``) through ctypes: ``dirp_create_from_rjpeg``,
  ``dirp_get_rjpeg_resolution``, ``dirp_get_measurement_params``, ``dirp_set_measurement_params``,
  ``dirp_measure_ex`` (float32 °C; ``dirp_measure``, int16 tenths of a degree, where the
  SDK supports only that for a camera), ``dirp_destroy``, as the SDK's ``dirp_api.h`` declares
  them. Without the SDK an R-JPEG is refused in one line naming the two ways forward.

Anything else with pixels but no temperatures (an 8-bit palette or greyscale JPEG, PNG
or TIFF; a DJI wide-camera JPEG) is refused as not radiometric.

Measurement parameters
----------------------
A radiometric JPEG records the emissivity, distance, humidity and reflected temperature
its camera was set to. By default those are used, and ``thermal.emissivity``,
``distance_m``, ``humidity_pct``, ``reflected_c`` fill in only what a file lacks;
``thermal.override_measurement: true`` makes the parameters replace the file's own.
:attr:`ThermalImage.measurement_from` says which happened.

Pairing
-------
A thermal image belongs to the capture its name gives (``DJI_0001_T.tif`` →
``DJI_0001``, :meth:`damwatch.dataset.EpochData.thermal_capture`), and takes the pose of
that capture's wide image (:mod:`damwatch.thermal.camera`).
"""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import contextlib
import ctypes
import functools
import hashlib
import io
import math
import multiprocessing
import os
import struct
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import tifffile
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from damwatch.dataset import EpochData
from damwatch.errors import InputFileError
from damwatch.ingest.dji import EXIF_APP1_HEADER, jpeg_layout
from damwatch.params import ThermalParams

__all__ = [
    "DJI_TSDK_ENV",
    "THERMAL_SUFFIXES",
    "DjiSdkError",
    "FlirAtmosphere",
    "NotRadiometricError",
    "PlanckConstants",
    "SkippedThermal",
    "ThermalError",
    "ThermalFolder",
    "ThermalImage",
    "ThermalSource",
    "dji_sdk_in_use",
    "flir_raw_to_celsius",
    "list_thermal_images",
    "read_thermal",
    "read_thermal_folder",
]

FloatArray = NDArray[np.float64]

DJI_TSDK_ENV = "DAMWATCH_DJI_TSDK"
"""Environment variable naming the DJI Thermal SDK's ``libdirp.so`` (or its folder)."""

THERMAL_SUFFIXES = (".tif", ".tiff", ".jpg", ".jpeg", ".png")
"""File name endings :func:`read_thermal_folder` tries (case-insensitive); content decides the format."""

ThermalSource = Literal["tiff_centikelvin", "tiff_celsius", "flir_jpeg", "dji_rjpeg"]

_KELVIN = 273.15
_PLAUSIBLE_C = (-60.0, 150.0)  # median of an outdoor survey image, °C
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MAX_THERMAL_PIXELS = 4096 * 4096
"""The most pixels a thermal image may declare (radiometric cameras have 640×512 or
1280×1024): a header that declares more is refused before anything is allocated."""
_FLIR_APP1 = b"FLIR\x00"
_APP1, _APP3 = 0xE1, 0xE3
_FFF_RAW_DATA, _FFF_CAMERA_INFO = 1, 32
_TWO_WAYS = (
    "point damwatch at your copy of DJI Thermal SDK (thermal.dji_sdk in params.yaml, or "
    f"{DJI_TSDK_ENV}, naming libdirp.so), or export TIFFs with DJI Thermal Analysis Tool and read those"
)


class ThermalError(InputFileError):
    """A thermal image cannot be read or turned into temperatures."""

    field_label = "field"


class NotRadiometricError(ThermalError):
    """The image holds palette colours or grey levels, not temperatures."""


class DjiSdkError(ThermalError):
    """A DJI R-JPEG needs DJI Thermal SDK, which is not given, not loadable or failed."""


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class PlanckConstants:
    """FLIR's calibration of raw counts against temperature: ``raw = R1 / (R2 (e^{B/T} − F)) − O``.

    Attributes
    ----------
    r1, r2, b, f, o
        PlanckR1 (counts), PlanckR2 (1/counts), PlanckB (kelvin), PlanckF, PlanckO (counts).
    """

    r1: float
    r2: float
    b: float
    f: float
    o: float

    def raw_from_kelvin(self, kelvin: ArrayLike) -> FloatArray:
        """Raw counts of a black body at ``kelvin``."""
        t = np.asarray(kelvin, dtype=np.float64)
        return np.asarray(self.r1 / (self.r2 * (np.exp(self.b / t) - self.f)) - self.o, dtype=np.float64)

    def kelvin_from_raw(self, raw: ArrayLike) -> FloatArray:
        """Black-body temperature of raw counts, kelvin; NaN where the counts are out of the curve."""
        r = np.asarray(raw, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            arg = self.r1 / (self.r2 * (r + self.o)) + self.f
            t = self.b / np.log(arg)
        return np.where((r + self.o > 0) & (arg > 1), t, np.nan)


@dataclass(frozen=True)
class FlirAtmosphere:
    """FLIR's atmospheric transmission model and external IR window.

    Attributes
    ----------
    alpha1, alpha2, beta1, beta2, x
        AtmosphericTransAlpha1/2, Beta1/2 and X of the two-band transmission model.
    ir_window_c
        IR window temperature, °C.
    ir_window_transmission
        IR window transmission, 0–1 (1: no window).
    """

    alpha1: float
    alpha2: float
    beta1: float
    beta2: float
    x: float
    ir_window_c: float
    ir_window_transmission: float


@dataclass(frozen=True, eq=False)
class ThermalImage:
    """Temperatures of one thermal image and how they were measured.

    Attributes
    ----------
    path
        The file.
    celsius
        Apparent surface temperature, °C, float32, shape (rows, cols); NaN: no data.
    source
        ``tiff_centikelvin``, ``tiff_celsius``, ``flir_jpeg`` or ``dji_rjpeg``.
    emissivity, distance_m, humidity_pct, reflected_c
        The measurement parameters the temperatures were computed with (emissivity 0–1,
        metres, percent, °C); ``None`` for a TIFF, whose writer applied its own.
    measurement_from
        ``file`` (the camera's recorded values), ``params`` (``params.yaml``'s),
        ``file+params`` (the file's, gaps filled from ``params.yaml``) or ``none`` (a TIFF).
    atmospheric_c
        Air temperature of the atmospheric model, °C (FLIR).
    planck
        The Planck constants used (FLIR).
    atmosphere
        The atmospheric transmission constants and IR window (FLIR).
    camera_model
        The camera's model name, where the file gives one (``ZH20T``, ``FLIR E8``).
    capture_time
        When the image was taken, where the file says (aware if the file gives a zone).
    """

    path: Path
    celsius: NDArray[np.float32]
    source: ThermalSource
    emissivity: float | None = None
    distance_m: float | None = None
    humidity_pct: float | None = None
    reflected_c: float | None = None
    measurement_from: Literal["file", "params", "file+params", "none"] = "none"
    atmospheric_c: float | None = None
    planck: PlanckConstants | None = None
    atmosphere: FlirAtmosphere | None = None
    camera_model: str | None = None
    capture_time: datetime | None = None

    @property
    def capture(self) -> str:
        """The capture this image belongs to (``DJI_0001_T.tif`` → ``DJI_0001``)."""
        return EpochData.thermal_capture(self.path)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (int(self.celsius.shape[0]), int(self.celsius.shape[1]))

    def record(self) -> dict[str, Any]:
        """What a table or JSON records of the image (no pixels): name, format, parameters."""
        return {
            "image": self.path.name,
            "capture": self.capture,
            "source": self.source,
            "rows": self.shape[0],
            "cols": self.shape[1],
            "emissivity": self.emissivity,
            "distance_m": self.distance_m,
            "humidity_pct": self.humidity_pct,
            "reflected_c": self.reflected_c,
            "measurement_from": self.measurement_from,
            "atmospheric_c": self.atmospheric_c,
            "planck": None if self.planck is None else vars(self.planck),
            "atmosphere": None if self.atmosphere is None else vars(self.atmosphere),
            "camera_model": self.camera_model,
            "capture_time": None if self.capture_time is None else self.capture_time.isoformat(),
        }


@dataclass(frozen=True)
class SkippedThermal:
    """A file :func:`read_thermal_folder` could not read, and why (one line)."""

    path: Path
    reason: str


@dataclass(frozen=True, eq=False)
class ThermalFolder:
    """What :func:`read_thermal_folder` read, in file-name order, and what it skipped."""

    images: list[ThermalImage]
    skipped: list[SkippedThermal]


# --------------------------------------------------------------------------- interface
def read_thermal(path: str | Path, params: ThermalParams | None = None) -> ThermalImage:
    """Read a radiometric thermal image as °C, whatever its format (see the module).

    Parameters
    ----------
    path
        The image: a TIFF, a FLIR radiometric JPEG or a DJI R-JPEG.
    params
        ``thermal:`` settings (the DJI SDK, the measurement parameters); default: the defaults.

    Raises
    ------
    NotRadiometricError
        An image of colours or grey levels (8-bit, palette, a visible-light JPEG).
    DjiSdkError
        A DJI R-JPEG without a usable DJI Thermal SDK, or the SDK refused it.
    ThermalError
        Any other file that cannot be read: missing, truncated, corrupt, of an unknown kind.
    """
    path = Path(path)
    p = params if params is not None else ThermalParams()
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ThermalError(path, "no such file") from None
    except IsADirectoryError:
        raise ThermalError(path, "is a folder, not an image; use read_thermal_folder") from None
    except OSError as exc:
        raise ThermalError(path, f"cannot read: {exc.strerror or exc}") from None
    if len(data) < 8:
        raise ThermalError(path, f"only {len(data)} bytes: the file is empty or truncated; copy it again")
    if data[:4] in _TIFF_MAGIC:
        return _in_range(_read_tiff(path, data), p)
    if data[:2] == b"\xff\xd8":
        return _in_range(_read_jpeg(path, data, p), p)
    if data[:8] == _PNG_MAGIC:
        return _read_png(path, data)
    raise ThermalError(
        path,
        f"not a TIFF, JPEG or PNG (it starts {data[:4]!r}); damwatch reads radiometric TIFFs, "
        "FLIR radiometric JPEGs and DJI R-JPEGs",
    )


def list_thermal_images(folder: str | Path, *, suffixes: Sequence[str] = THERMAL_SUFFIXES) -> list[Path]:
    """The thermal image files of a folder (by name ending, case-insensitive), in name order.

    Raises
    ------
    ThermalError
        If ``folder`` is not a readable folder.
    """
    root = Path(folder)
    try:
        entries = sorted(root.iterdir(), key=lambda e: e.name)
    except OSError as exc:
        raise ThermalError(root, f"cannot list the thermal image folder: {exc.strerror or exc}") from None
    wanted = tuple(s.lower() for s in suffixes)
    return [e for e in entries if e.name.lower().endswith(wanted) and not e.is_dir()]


def read_thermal_folder(
    folder: str | Path, params: ThermalParams | None = None, *, suffixes: Sequence[str] = THERMAL_SUFFIXES
) -> ThermalFolder:
    """Read every thermal image of a folder (:func:`list_thermal_images`); skip, and name,
    what cannot be read.

    Parameters
    ----------
    folder
        A flight's ``thermal/`` folder (or any folder of thermal images).
    params
        As for :func:`read_thermal`.
    suffixes
        File name endings to try (case-insensitive); other files are left alone.

    Returns
    -------
    ThermalFolder
        The images read, in file-name order, and a :class:`SkippedThermal` (file and
        one-line reason) for each file refused; one bad file costs nothing else.

    Raises
    ------
    ThermalError
        Only if ``folder`` is not a readable folder.
    """
    images: list[ThermalImage] = []
    skipped: list[SkippedThermal] = []
    for entry in list_thermal_images(folder, suffixes=suffixes):
        try:
            images.append(read_thermal(entry, params))
        except ThermalError as exc:
            skipped.append(SkippedThermal(entry, str(exc)))
    return ThermalFolder(images, skipped)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _not_radiometric(path: Path, what: str) -> NotRadiometricError:
    return NotRadiometricError(
        path,
        f"{what}: it holds palette colours or grey levels, not temperatures; use the camera's "
        "radiometric file (FLIR JPEG, DJI R-JPEG) or a 16-bit centi-kelvin or 32-bit °C TIFF export",
    )


def _check_pixels(path: Path, what: str, shape: tuple[int, ...]) -> None:
    if math.prod(int(d) for d in shape) > MAX_THERMAL_PIXELS:
        dims = "×".join(str(int(d)) for d in shape)
        raise ThermalError(
            path,
            f"{what} declares {dims} pixels, more than a thermal image has ({MAX_THERMAL_PIXELS:,} at "
            "most); the file is damaged or is not a thermal image",
        )


def _tiff_page(path: Path, data: bytes, what: str) -> tuple[NDArray[Any], dict[str, Any]]:
    """The first page of a TIFF held in ``data`` (its size checked before it is decoded) and
    its ``Model`` and ``DateTime`` tags; ``what`` names the TIFF in the refusals."""
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            page = tif.pages.first
            _check_pixels(path, what, page.shape)
            arr = np.asarray(page.asarray())
            tags = {t.name: t.value for t in page.tags.values() if t.name in ("Model", "DateTime")}
    except ThermalError:
        raise
    except Exception as exc:  # tifffile raises many kinds on a damaged file
        raise ThermalError(
            path, f"{what} cannot be decoded ({_one_line(exc)}); the file is damaged: copy or export it again"
        ) from None
    return arr, tags


def _read_tiff(path: Path, data: bytes) -> ThermalImage:
    arr, tags = _tiff_page(path, data, "TIFF")
    if arr.ndim == 3 and 1 in (arr.shape[0], arr.shape[-1]):
        arr = arr.reshape(arr.shape[1:] if arr.shape[0] == 1 else arr.shape[:-1])
    if arr.dtype == np.uint8 or arr.ndim == 3:
        kind = "an 8-bit TIFF" if arr.dtype == np.uint8 else f"a {arr.shape[-1]}-channel (colour) TIFF"
        raise _not_radiometric(path, kind)
    if arr.ndim != 2 or min(arr.shape) < 1:
        raise ThermalError(path, f"TIFF of shape {arr.shape} is not a single-band image")
    source: ThermalSource
    if arr.dtype == np.uint16:
        source = "tiff_centikelvin"
        celsius = arr.astype(np.float32) / np.float32(100.0) - np.float32(_KELVIN)
        celsius[arr == 0] = np.nan
    elif arr.dtype in (np.float32, np.float64):
        source = "tiff_celsius"
        celsius = arr.astype(np.float32)
    else:
        raise ThermalError(
            path,
            f"TIFF samples are {arr.dtype}; damwatch reads 16-bit unsigned centi-kelvin or 32-bit float °C "
            "(DJI Thermal Analysis Tool's exports)",
        )
    return ThermalImage(
        path,
        celsius,
        source,
        camera_model=_text(tags.get("Model")),
        capture_time=_exif_time(tags.get("DateTime")),
    )


def _read_png(path: Path, data: bytes) -> ThermalImage:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ThermalError(path, "PNG cannot be decoded; the file is damaged: copy or export it again")
    if img.dtype == np.uint8 or img.ndim == 3:
        raise _not_radiometric(path, "an 8-bit or colour PNG")
    raise ThermalError(
        path,
        "a 16-bit PNG states no temperature scale; export a 16-bit centi-kelvin or 32-bit °C TIFF instead",
    )


_TIFF_SCALES = {"tiff_centikelvin": "centi-kelvin", "tiff_celsius": "°C"}


def _in_range(image: ThermalImage, p: ThermalParams) -> ThermalImage:
    """The image, if its temperatures are physical: its median that of an outdoor scene
    (``_PLAUSIBLE_C``) and at most 1 % of its pixels outside ``thermal.plausible_c`` (those
    become no-data); else a :class:`ThermalError` naming the image."""
    path, celsius = image.path, image.celsius
    finite = np.isfinite(celsius)
    n = int(finite.sum())
    if n == 0:
        raise ThermalError(path, "image has no valid temperature (all no-data)")
    med = float(np.median(celsius[finite]))
    if not _PLAUSIBLE_C[0] <= med <= _PLAUSIBLE_C[1]:
        scale = _TIFF_SCALES.get(image.source)
        if scale is not None:  # a TIFF's numbers are final: most likely another export's scale
            raise ThermalError(
                path,
                f"values read as {scale} give a median of {med:.1f} °C, not an outdoor scene; "
                f"this TIFF is not in {scale} (a raw-count or other export?): export temperatures instead",
            )
        raise ThermalError(
            path,
            f"its temperatures have a median of {med:.1f} °C, not an outdoor scene "
            f"({_PLAUSIBLE_C[0]:g} … {_PLAUSIBLE_C[1]:g} °C); the file is damaged or its calibration misread",
        )
    lo, hi = p.plausible_c
    with np.errstate(invalid="ignore"):
        outside = finite & ((celsius < lo) | (celsius > hi))
    k = int(outside.sum())
    if k > 0.01 * n:
        bad = celsius[outside]
        raise ThermalError(
            path,
            f"{k} of {n} pixels ({k / n:.1%}) read as {float(bad.min()):.1f} … {float(bad.max()):.1f} °C, "
            f"outside the physical {lo:g} … {hi:g} °C (thermal.plausible_c); the file is damaged or misread",
        )
    if k:
        celsius[outside] = np.nan
    return image


def _text(value: object) -> str | None:
    if not isinstance(value, str):
        return None
    return value.strip("\x00 ") or None


def _exif_time(value: object) -> datetime | None:
    if not isinstance(value, str):
        return None
    text = value.strip("\x00 ")[:19]
    for layout in ("%Y:%m:%d %H:%M:%S", "%Y-%m-%d %H:%M:%S", "%Y-%m-%dT%H:%M:%S"):
        try:
            return datetime.strptime(text, layout)
        except ValueError:
            continue
    return None


# --------------------------------------------------------------------------- JPEG
@dataclass(frozen=True)
class _JpegExif:
    make: str | None = None
    model: str | None = None
    time: datetime | None = None


def _jpeg_exif(data: bytes, segments: Iterable[tuple[int, int, int]]) -> _JpegExif:
    for marker, start, end in segments:
        if marker == _APP1 and data[start : start + len(EXIF_APP1_HEADER)] == EXIF_APP1_HEADER:
            exif = Image.Exif()
            try:
                exif.load(data[start:end])
                sub = exif.get_ifd(0x8769)
            except Exception:  # a damaged EXIF block only costs the camera name and time
                return _JpegExif()
            return _JpegExif(_text(exif.get(0x010F)), _text(exif.get(0x0110)), _exif_time(sub.get(0x9003)))
    return _JpegExif()


def _read_jpeg(path: Path, data: bytes, p: ThermalParams) -> ThermalImage:
    try:
        layout = jpeg_layout(data, path)
    except InputFileError as exc:
        raise ThermalError(path, str(exc).removeprefix(f"{path}: ")) from None
    flir = [(s, e) for m, s, e in layout.segments if m == _APP1 and data[s : s + 5] == _FLIR_APP1]
    exif = _jpeg_exif(data, layout.segments)
    if flir:
        return _read_flir(path, data, flir, exif, p)
    app3 = [(s, e) for m, s, e in layout.segments if m == _APP3]
    if exif.make is not None and exif.make.upper().startswith("DJI") and app3:
        return _rjpeg_isolated(path, data, exif, p)
    camera = f" from a {exif.make} {exif.model or ''}".rstrip() if exif.make else ""
    raise _not_radiometric(
        path, f"an 8-bit JPEG{camera} without radiometric data (no FLIR segments, no DJI R-JPEG raw data)"
    )


def _measurement(
    p: ThermalParams, recorded: dict[str, float | None]
) -> tuple[dict[str, float], Literal["file", "params", "file+params"]]:
    """The file's recorded values, or ``params.yaml``'s where the file has none (or on override)."""
    defaults = {
        "emissivity": p.emissivity,
        "distance_m": p.distance_m,
        "humidity_pct": p.humidity_pct,
        "reflected_c": p.reflected_c,
    }
    if p.override_measurement:
        return defaults, "params"
    valid = {
        "emissivity": lambda v: 0.0 < v <= 1.0,
        "distance_m": lambda v: v >= 0.0,
        "humidity_pct": lambda v: 0.0 <= v <= 100.0,
        "reflected_c": lambda v: -_KELVIN < v < 2000.0,
    }
    out: dict[str, float] = {}
    filled = 0
    for key, default in defaults.items():
        v = recorded.get(key)
        if v is not None and math.isfinite(v) and valid[key](v):
            out[key] = float(v)
        else:
            out[key] = default
            filled += 1
    return out, "file" if filled == 0 else ("params" if filled == len(defaults) else "file+params")


# --------------------------------------------------------------------------- FLIR
def flir_raw_to_celsius(
    raw: ArrayLike,
    planck: PlanckConstants,
    atmosphere: FlirAtmosphere,
    *,
    emissivity: float,
    distance_m: float,
    reflected_c: float,
    atmospheric_c: float,
    humidity_pct: float,
) -> FloatArray:
    """FLIR's radiometric equation: raw sensor counts → object temperature, °C.

    The counts ``S`` the camera records are the object's radiance attenuated by the
    emissivity ``ε``, the air's transmission ``τ`` (on each side of an IR window of
    transmission ``τ_w``) plus what the surroundings add::

        S = ε τ τ_w τ (P(T_obj) + (1−ε)/ε P(T_refl) + (1−τ)/(ε τ) P(T_atm)
                       + (1−τ_w)/(ε τ τ_w) P(T_win) + (1−τ)/(ε τ τ_w τ) P(T_atm))

    with ``P(T) = R1 / (R2 (e^{B/T} − F)) − O``; inverted for ``T_obj``. The transmission
    of half the distance ``d`` through air holding ``H2O = RH · exp(1.5587 + 0.06939 t −
    0.00027816 t² + 0.00000068455 t³)`` (t the air temperature, °C) is
    ``τ = X e^{−√(d/2) (α1 + β1 √H2O)} + (1 − X) e^{−√(d/2) (α2 + β2 √H2O)}``.
    As in ExifTool's FLIR notes, Thermimage's ``raw2temp`` and flyr.

    Parameters
    ----------
    raw
        Raw counts, any shape.
    planck, atmosphere
        The camera's calibration and transmission constants.
    emissivity
        Of the object, 0–1.
    distance_m
        Object distance, metres.
    reflected_c, atmospheric_c
        Reflected apparent and air temperature, °C.
    humidity_pct
        Relative humidity, percent.

    Returns
    -------
    ndarray
        Temperatures, °C, the shape of ``raw``; NaN where the counts are off the curve.
    """
    t_atm = atmospheric_c + _KELVIN
    t_refl = reflected_c + _KELVIN
    t_win = atmosphere.ir_window_c + _KELVIN
    tau_w = atmosphere.ir_window_transmission
    tau = flir_transmission(atmosphere, distance_m, atmospheric_c, humidity_pct)
    e = emissivity
    p_refl, p_atm, p_win = (float(planck.raw_from_kelvin(t)) for t in (t_refl, t_atm, t_win))
    sub = (
        (1 - e) / e * p_refl
        + (1 - tau) / e / tau * p_atm
        + (1 - tau_w) / (e * tau * tau_w) * p_win
        + (1 - tau) / (e * tau * tau_w * tau) * p_atm
    )
    obj = np.asarray(raw, dtype=np.float64) / (e * tau * tau_w * tau) - sub
    return planck.kelvin_from_raw(obj) - _KELVIN


def flir_transmission(
    atmosphere: FlirAtmosphere, distance_m: float, air_c: float, humidity_pct: float
) -> float:
    """Transmission of the air over half the object distance (FLIR's two-band model)."""
    h2o = (humidity_pct / 100.0) * math.exp(
        1.5587 + 0.06939 * air_c - 0.00027816 * air_c**2 + 0.00000068455 * air_c**3
    )
    half = -math.sqrt(max(distance_m, 0.0) / 2.0)
    a = atmosphere
    return a.x * math.exp(half * (a.alpha1 + a.beta1 * math.sqrt(h2o))) + (1 - a.x) * math.exp(
        half * (a.alpha2 + a.beta2 * math.sqrt(h2o))
    )


def _flir_container(path: Path, data: bytes, segments: list[tuple[int, int]]) -> bytes:
    chunks: dict[int, bytes] = {}
    total = None
    for start, end in segments:
        seg = data[start:end]
        if len(seg) < 8:
            raise ThermalError(path, "FLIR segment is too short; the file is damaged")
        num, tot = seg[6], seg[7]
        if total is None:
            total = tot
        if tot != total or num > tot or num in chunks:
            raise ThermalError(path, "FLIR segments are inconsistent (numbering); the file is damaged")
        chunks[num] = seg[8:]
    assert total is not None
    missing = [i for i in range(total + 1) if i not in chunks]
    if missing:
        raise ThermalError(
            path,
            f"FLIR data incomplete: segment {missing[0] + 1} of {total + 1} is missing; copy the file again",
        )
    return b"".join(chunks[i] for i in range(total + 1))


def _fff_records(path: Path, fff: bytes) -> dict[int, tuple[int, int]]:
    if len(fff) < 0x40 or fff[:4] not in (b"FFF\x00", b"AFF\x00"):
        raise ThermalError(path, "FLIR segments do not hold an FFF container; the file is damaged")
    bo = ">"
    (version,) = struct.unpack_from(">I", fff, 0x14)
    if not 100 <= version < 200:
        bo = "<"
    dir_offset, count = struct.unpack_from(bo + "II", fff, 0x18)
    if dir_offset + 32 * count > len(fff):
        raise ThermalError(path, "FLIR record directory runs past the data; the file is damaged")
    records: dict[int, tuple[int, int]] = {}
    for i in range(count):
        rtype, _sub, _ver, _idx, offset, length = struct.unpack_from(bo + "HHIIII", fff, dir_offset + 32 * i)
        if rtype == 0:
            continue
        if offset + length > len(fff):
            raise ThermalError(path, f"FLIR record {rtype} runs past the data; the file is damaged")
        records.setdefault(rtype, (offset, length))
    return records


def _byte_order(record: bytes) -> str:
    """ExifTool's rule: the first 16-bit word is small (2) in the record's own byte order."""
    (first,) = struct.unpack_from(">H", record, 0)
    return "<" if first >= 0x100 else ">"


def _flir_raw(path: Path, rec: bytes) -> NDArray[np.uint16]:
    if len(rec) < 0x20:
        raise ThermalError(path, "FLIR RawData record is too short; the file is damaged")
    bo = _byte_order(rec)
    width, height = struct.unpack_from(bo + "HH", rec, 2)
    body = rec[0x20:]
    if width == 0 or height == 0:
        raise ThermalError(path, f"FLIR raw image is {width}×{height} pixels; the file is damaged")
    _check_pixels(path, "FLIR raw image", (width, height))
    if body[:8] == _PNG_MAGIC:
        img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise ThermalError(path, "FLIR raw PNG cannot be decoded; the file is damaged")
        raw = img.byteswap()  # FLIR writes its PNG's 16-bit words little-endian (ExifTool)
    elif body[:4] in _TIFF_MAGIC:
        raw, _ = _tiff_page(path, body, "FLIR raw TIFF")
    else:
        n = width * height * 2
        if len(body) < n:
            raise ThermalError(path, f"FLIR raw image has {len(body)} bytes, {n} needed; the file is damaged")
        raw = np.frombuffer(body[:n], dtype=np.dtype(bo + "u2")).reshape(height, width)
    if raw.shape != (height, width):
        raise ThermalError(path, f"FLIR raw image is {raw.shape}, its header says {height}×{width}")
    return np.asarray(raw, dtype=np.uint16)


def _flir_camera_info(path: Path, rec: bytes) -> dict[str, Any]:
    if len(rec) < 0x340:
        raise ThermalError(path, "FLIR CameraInfo record is too short; the file is damaged")
    bo = _byte_order(rec)

    def f32(offset: int) -> float:
        return float(struct.unpack_from(bo + "f", rec, offset)[0])

    def text(offset: int, size: int) -> str | None:
        return rec[offset : offset + size].split(b"\x00", 1)[0].decode("latin-1").strip() or None

    humidity = f32(0x3C)
    info: dict[str, Any] = {
        "emissivity": f32(0x20),
        "distance_m": f32(0x24),
        "reflected_c": f32(0x28) - _KELVIN,
        "atmospheric_c": f32(0x2C) - _KELVIN,
        "humidity_pct": humidity if humidity > 2.0 else 100.0 * humidity,  # a fraction, or percent
        "planck": PlanckConstants(
            r1=f32(0x58),
            r2=f32(0x30C),
            b=f32(0x5C),
            f=f32(0x60),
            o=float(struct.unpack_from(bo + "i", rec, 0x308)[0]),
        ),
        "atmosphere": FlirAtmosphere(
            alpha1=f32(0x70),
            alpha2=f32(0x74),
            beta1=f32(0x78),
            beta2=f32(0x7C),
            x=f32(0x80),
            ir_window_c=f32(0x30) - _KELVIN,
            ir_window_transmission=f32(0x34),
        ),
        "camera_model": text(0xD4, 32),
        "capture_time": None,
    }
    if len(rec) >= 0x38E:
        seconds, sub = struct.unpack_from(bo + "II", rec, 0x384)
        (tz_min,) = struct.unpack_from(bo + "h", rec, 0x38C)
        if seconds > 0:
            # the seconds are UTC; an offset beyond ±24 h is damage, and UTC is still the instant
            zone = timezone(timedelta(minutes=-tz_min)) if abs(tz_min) < 24 * 60 else UTC
            try:
                info["capture_time"] = datetime.fromtimestamp(seconds, zone) + timedelta(
                    milliseconds=sub & 0xFFFF
                )
            except (OverflowError, OSError, ValueError):  # a date no calendar holds: no time
                info["capture_time"] = None
    pl: PlanckConstants = info["planck"]
    if not (pl.r1 > 0 and pl.r2 > 0 and pl.b > 0 and all(map(math.isfinite, vars(pl).values()))):
        raise ThermalError(
            path, f"FLIR Planck constants {vars(pl)} are not a calibration; the file is damaged"
        )
    a: FlirAtmosphere = info["atmosphere"]
    if not 0.0 < a.ir_window_transmission <= 1.0:
        info["atmosphere"] = FlirAtmosphere(a.alpha1, a.alpha2, a.beta1, a.beta2, a.x, a.ir_window_c, 1.0)
    return info


def _read_flir(
    path: Path, data: bytes, segments: list[tuple[int, int]], exif: _JpegExif, p: ThermalParams
) -> ThermalImage:
    fff = _flir_container(path, data, segments)
    records = _fff_records(path, fff)
    for rtype, name in ((_FFF_RAW_DATA, "RawData"), (_FFF_CAMERA_INFO, "CameraInfo")):
        if rtype not in records:
            raise ThermalError(path, f"FLIR data have no {name} record; not a radiometric FLIR image")
    off, length = records[_FFF_RAW_DATA]
    raw = _flir_raw(path, fff[off : off + length])
    off, length = records[_FFF_CAMERA_INFO]
    info = _flir_camera_info(path, fff[off : off + length])
    values, source = _measurement(
        p, {k: info[k] for k in ("emissivity", "distance_m", "humidity_pct", "reflected_c")}
    )
    atmospheric_c = info["atmospheric_c"]
    if not -60.0 < atmospheric_c < 100.0:
        atmospheric_c = values["reflected_c"]
    try:
        with np.errstate(all="ignore"):
            celsius = flir_raw_to_celsius(
                raw, info["planck"], info["atmosphere"], atmospheric_c=atmospheric_c, **values
            ).astype(np.float32)
    except (OverflowError, ValueError, ZeroDivisionError) as exc:
        raise ThermalError(
            path, f"FLIR calibration constants give no temperature ({_one_line(exc)}); the file is damaged"
        ) from None
    celsius[~np.isfinite(celsius)] = np.nan
    if not np.isfinite(celsius).any():
        raise ThermalError(path, "FLIR raw counts give no valid temperature with the recorded constants")
    return ThermalImage(
        path,
        celsius,
        "flir_jpeg",
        measurement_from=source,
        atmospheric_c=atmospheric_c,
        planck=info["planck"],
        atmosphere=info["atmosphere"],
        camera_model=info["camera_model"] or exif.model,
        capture_time=info["capture_time"] or exif.time,
        emissivity=values["emissivity"],
        distance_m=values["distance_m"],
        humidity_pct=values["humidity_pct"],
        reflected_c=values["reflected_c"],
    )


# --------------------------------------------------------------------------- DJI
_DIRP_ERRORS = {
    -1: "DIRP_ERROR_MALLOC",
    -2: "DIRP_ERROR_POINTER_NULL",
    -3: "DIRP_ERROR_INVALID_PARAMS",
    -4: "DIRP_ERROR_INVALID_RAW",
    -5: "DIRP_ERROR_INVALID_HEADER",
    -6: "DIRP_ERROR_INVALID_CURVE",
    -7: "DIRP_ERROR_RJPEG_PARSE",
    -8: "DIRP_ERROR_SIZE",
    -9: "DIRP_ERROR_INVALID_HANDLE",
    -10: "DIRP_ERROR_FORMAT_INPUT",
    -11: "DIRP_ERROR_FORMAT_OUTPUT",
    -12: "DIRP_ERROR_UNSUPPORTED_FUNC",
    -13: "DIRP_ERROR_NOT_READY",
    -14: "DIRP_ERROR_ACTIVATION",
}
_DIRP_UNSUPPORTED = -12
_DIRP_LIB_NAMES = ("libdirp.so", "libdirp.dll", "libdirp.dylib")
_DIRP_SDK_SUBDIRS = ("", "utility/bin/linux/release_x64", "utility/bin/windows/release_x64")
# Newer SDKs may add fields after the documented four floats: the measurement struct is
# read into, and written back from, a zeroed buffer this large.
_MEASUREMENT_BUFFER_BYTES = 64


class _Resolution(ctypes.Structure):
    """``dirp_resolution_t``: ``int32_t width, height`` (``#pragma pack(1)``)."""

    _pack_ = 1
    _fields_ = (("width", ctypes.c_int32), ("height", ctypes.c_int32))


class _MeasurementParams(ctypes.Structure):
    """``dirp_measurement_params_t``: distance (m), humidity (%), emissivity, reflection (°C)."""

    _pack_ = 1
    _fields_ = (
        ("distance", ctypes.c_float),
        ("humidity", ctypes.c_float),
        ("emissivity", ctypes.c_float),
        ("reflection", ctypes.c_float),
    )


def _dirp_location(p: ThermalParams) -> tuple[Path, str] | None:
    if p.dji_sdk:
        return Path(p.dji_sdk).expanduser(), "thermal.dji_sdk"
    env = os.environ.get(DJI_TSDK_ENV, "").strip()
    return (Path(env).expanduser(), DJI_TSDK_ENV) if env else None


def dji_sdk_in_use(params: ThermalParams | None = None) -> dict[str, Any]:
    """The DJI Thermal SDK that reading an R-JPEG would load: for the console, ``thermal.json``
    and the cache keys (a result read without the SDK must not stand once it is set).

    Returns
    -------
    dict
        ``named_by`` (``thermal.dji_sdk``, ``DAMWATCH_DJI_TSDK`` or ``None``), ``library``
        (the ``libdirp`` file, or the location named where none is found there) and
        ``sha256`` (of ``libdirp`` and the libraries beside it, in name order; ``None``
        where there is no library).
    """
    where = _dirp_location(params if params is not None else ThermalParams())
    if where is None:
        return {"named_by": None, "library": None, "sha256": None}
    try:
        lib_path = _dirp_library(where[0], where[1])
    except DjiSdkError:
        return {"named_by": where[1], "library": str(where[0]), "sha256": None}
    h = hashlib.sha256()
    for part in [lib_path, *_sdk_parts(lib_path)]:
        with contextlib.suppress(OSError):
            h.update(part.name.encode() + b"\0" + part.read_bytes())
    return {"named_by": where[1], "library": str(lib_path), "sha256": h.hexdigest()}


def _dirp_library(where: Path, key: str) -> Path:
    """The ``libdirp`` file a location names (itself, or the one in the SDK's folders)."""
    if where.is_dir():
        found = [
            where / sub / n
            for sub in _DIRP_SDK_SUBDIRS
            for n in _DIRP_LIB_NAMES
            if (where / sub / n).is_file()
        ]
        if not found:
            raise DjiSdkError(
                where,
                f"no libdirp.so in this folder ({key}); point it at the libdirp.so of DJI Thermal SDK, "
                "or export TIFFs with DJI Thermal Analysis Tool",
            )
        return found[0]
    if where.is_file():
        return where
    raise DjiSdkError(
        where,
        f"no such file ({key}); point it at the libdirp.so of DJI Thermal SDK, "
        "or export TIFFs with DJI Thermal Analysis Tool",
    )


def _sdk_parts(lib_path: Path) -> list[Path]:
    """The libraries beside ``libdirp`` (``lib*.so*``), in name order."""
    return sorted(
        q
        for q in lib_path.parent.glob("lib*" + lib_path.suffix + "*")
        if q.name != lib_path.name and q.is_file()
    )


def _load_sdk_parts(lib_path: Path) -> list[Path]:
    """Load, globally, the libraries beside ``libdirp`` that it opens by name (``libv_*``,
    and SDK 1.7's ``libMicro*_Release_x64``), so that no ``LD_LIBRARY_PATH`` is needed.

    One part may need another: the parts are loaded in rounds until a round loads none
    more. Returns those loaded.
    """
    pending = _sdk_parts(lib_path)
    loaded: list[Path] = []
    while pending:
        failed = []
        for part in pending:
            try:
                ctypes.CDLL(str(part), mode=ctypes.RTLD_GLOBAL)
            except OSError:
                failed.append(part)
            else:
                loaded.append(part)
        if len(failed) == len(pending):
            break
        pending = failed
    return loaded


@functools.lru_cache(maxsize=4)
def _load_dirp(location: str, key: str) -> ctypes.CDLL:
    lib_path = _dirp_library(Path(location), key)
    _load_sdk_parts(lib_path)
    try:
        lib = ctypes.CDLL(str(lib_path))
    except OSError as exc:
        raise DjiSdkError(
            lib_path,
            f"not a loadable library ({_one_line(exc)}); set {key} to the libdirp.so of DJI Thermal SDK "
            "for this machine, or export TIFFs with DJI Thermal Analysis Tool",
        ) from None
    handle_p = ctypes.POINTER(ctypes.c_void_p)
    signatures: dict[str, list[Any]] = {
        "dirp_create_from_rjpeg": [ctypes.POINTER(ctypes.c_uint8), ctypes.c_int32, handle_p],
        "dirp_destroy": [ctypes.c_void_p],
        "dirp_get_rjpeg_resolution": [ctypes.c_void_p, ctypes.POINTER(_Resolution)],
        "dirp_get_measurement_params": [ctypes.c_void_p, ctypes.c_void_p],
        "dirp_set_measurement_params": [ctypes.c_void_p, ctypes.c_void_p],
        "dirp_measure_ex": [ctypes.c_void_p, ctypes.POINTER(ctypes.c_float), ctypes.c_int32],
    }
    for name, argtypes in signatures.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise DjiSdkError(
                lib_path, f"is a library but not DJI Thermal SDK's libdirp (it has no {name}); check {key}"
            ) from None
        fn.argtypes = argtypes
        fn.restype = ctypes.c_int32
    return lib


def _dirp_check(path: Path, call: str, ret: int) -> None:
    if ret != 0:
        name = _DIRP_ERRORS.get(ret, "an advanced error" if ret <= -32 else "an unknown error")
        hint = {
            -3: "the measurement parameters are outside the SDK's ranges (distance 1–25 m, humidity "
            "20–100 %, emissivity 0.1–1, reflection −40–500 °C): check thermal: in params.yaml",
            -7: "the SDK cannot parse this R-JPEG: is it an original file from the aircraft?",
            -14: "the SDK is not activated on this machine",
        }.get(ret, "check the file and the SDK version (DJI lists the cameras each version supports)")
        raise DjiSdkError(path, f"DJI Thermal SDK {call} failed with {ret} ({name}); {hint}")


SDK_IN_WORKER = True
"""Run DJI Thermal SDK in a worker process (``True``), so that the SDK's own crashes (it
segfaults on some damaged R-JPEGs) cost only that image; ``False`` runs it here."""
_ERRORS: dict[str, type[ThermalError]] = {
    c.__name__: c for c in (ThermalError, DjiSdkError, NotRadiometricError)
}


class _SdkWorker:
    """The one process DJI Thermal SDK runs in: made on first use, made again after a crash."""

    def __init__(self) -> None:
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def read(
        self, path: Path, data: bytes, exif: _JpegExif, p: ThermalParams, where: tuple[Path, str]
    ) -> ThermalImage:
        with self._lock:
            if self._pool is None:
                spawn = multiprocessing.get_context("spawn")
                self._pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn)
            pool = self._pool
        try:
            outcome = pool.submit(_rjpeg_in_worker, path, data, exif, p, where).result()
        except concurrent.futures.process.BrokenProcessPool:
            with self._lock:
                if self._pool is pool:
                    self._pool = None
            pool.shutdown(wait=False, cancel_futures=True)
            raise DjiSdkError(
                path,
                "DJI Thermal SDK crashed on this image (the SDK's own fault: it does so on some "
                "damaged R-JPEGs, e.g. one without its APP5 segment); the image is skipped: copy it "
                "from the aircraft again",
            ) from None
        if isinstance(outcome, ThermalImage):
            return outcome
        kind, named, message = outcome
        raise _ERRORS.get(kind, ThermalError)(named, message)


_SDK_WORKER = _SdkWorker()


def _rjpeg_isolated(path: Path, data: bytes, exif: _JpegExif, p: ThermalParams) -> ThermalImage:
    """:func:`_read_dji_rjpeg` in the SDK's worker process; here where :data:`SDK_IN_WORKER`
    is off or this is a daemonic process (a Dask worker) that may not have children."""
    where = _dirp_location(p)  # here: the worker's environment is the one it was started with
    if where is None:
        raise DjiSdkError(
            path,
            f"a DJI R-JPEG ({exif.model or 'DJI'}) needs DJI Thermal SDK, which damwatch cannot ship: "
            + _TWO_WAYS,
        )
    if not SDK_IN_WORKER or multiprocessing.current_process().daemon:
        return _read_dji_rjpeg(path, data, exif, p, where)
    return _SDK_WORKER.read(path, data, exif, p, where)


def _rjpeg_in_worker(
    path: Path, data: bytes, exif: _JpegExif, p: ThermalParams, where: tuple[Path, str]
) -> ThermalImage | tuple[str, str, str]:
    """The worker's side: the image, or its refusal as (class name, the file it names, the
    message) — damwatch's errors do not survive pickling with their fields."""
    try:
        return _read_dji_rjpeg(path, data, exif, p, where)
    except ThermalError as exc:
        return type(exc).__name__, str(exc.path), str(exc).removeprefix(f"{exc.path}: ")


def _read_dji_rjpeg(
    path: Path, data: bytes, exif: _JpegExif, p: ThermalParams, where: tuple[Path, str]
) -> ThermalImage:
    """An R-JPEG through the SDK at ``where`` (its location and who named it)."""
    lib = _load_dirp(str(where[0]), where[1])
    buf = (ctypes.c_uint8 * len(data)).from_buffer_copy(data)  # valid until dirp_destroy
    handle = ctypes.c_void_p()
    _dirp_check(
        path, "dirp_create_from_rjpeg", lib.dirp_create_from_rjpeg(buf, len(data), ctypes.byref(handle))
    )
    try:
        res = _Resolution()
        _dirp_check(
            path, "dirp_get_rjpeg_resolution", lib.dirp_get_rjpeg_resolution(handle, ctypes.byref(res))
        )
        if not (0 < res.width <= 16384 and 0 < res.height <= 16384):
            raise DjiSdkError(path, f"DJI Thermal SDK gives an image of {res.width}×{res.height} pixels")
        space = (ctypes.c_uint8 * _MEASUREMENT_BUFFER_BYTES)()
        mp = _MeasurementParams.from_buffer(space)
        recorded: dict[str, float | None] = dict.fromkeys(
            ("emissivity", "distance_m", "humidity_pct", "reflected_c")
        )
        if lib.dirp_get_measurement_params(handle, ctypes.byref(space)) == 0:
            recorded = {
                "emissivity": mp.emissivity,
                "distance_m": mp.distance,
                "humidity_pct": mp.humidity,
                "reflected_c": mp.reflection,
            }
        values, source = _measurement(p, recorded)
        if any(recorded[k] is None or abs(float(recorded[k] or 0.0) - v) > 1e-6 for k, v in values.items()):
            mp.distance, mp.humidity = values["distance_m"], values["humidity_pct"]
            mp.emissivity, mp.reflection = values["emissivity"], values["reflected_c"]
            ret = lib.dirp_set_measurement_params(handle, ctypes.byref(space))
            _dirp_check(path, f"dirp_set_measurement_params({values})", ret)
        out = np.empty((res.height, res.width), dtype=np.float32)
        ret = lib.dirp_measure_ex(handle, out.ctypes.data_as(ctypes.POINTER(ctypes.c_float)), out.nbytes)
        if ret == _DIRP_UNSUPPORTED and hasattr(lib, "dirp_measure"):
            # some cameras' R-JPEGs are measured in int16 tenths of a degree only
            tenths = np.empty((res.height, res.width), dtype=np.int16)
            fn = lib.dirp_measure
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int16), ctypes.c_int32]
            fn.restype = ctypes.c_int32
            ret = fn(handle, tenths.ctypes.data_as(ctypes.POINTER(ctypes.c_int16)), tenths.nbytes)
            _dirp_check(path, "dirp_measure", ret)
            out = tenths.astype(np.float32) / np.float32(10.0)
        else:
            _dirp_check(path, "dirp_measure_ex", ret)
    finally:
        lib.dirp_destroy(handle)
    return ThermalImage(
        path,
        out,
        "dji_rjpeg",
        measurement_from=source,
        camera_model=exif.model,
        capture_time=exif.time,
        emissivity=values["emissivity"],
        distance_m=values["distance_m"],
        humidity_pct=values["humidity_pct"],
        reflected_c=values["reflected_c"],
    )
