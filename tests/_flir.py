"""Test-side writers of radiometric JPEGs: a FLIR JPEG from a known temperature field, a DJI R-JPEG stand-in.

The FLIR writer follows the layout ExifTool documents (``Image::ExifTool::FLIR``): APP1
segments ``FLIR\\0 01 <chunk> <last chunk>`` holding an FFF container (64-byte header,
a directory of 32-byte big-endian entries, a ``RawData`` and a ``CameraInfo`` record,
both little-endian). The raw counts come from the *forward* radiometric model, written
here in its physical order (object → air → window → air → sensor), not as the reader's
inversion, and rounded to 16-bit counts as a camera records them.
"""

from __future__ import annotations

import io
import math
import struct
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np
import tifffile
from PIL import Image

# Constants of a FLIR camera's calibration and air model (values of the kind FLIR cameras
# record; what matters here is that encoder and decoder agree on their meaning).
PLANCK = {"r1": 17096.453, "r2": 0.046642166, "b": 1428.0, "f": 1.0, "o": -512}
ATMOSPHERE = {"alpha1": 0.006569, "alpha2": 0.012620, "beta1": -0.002276, "beta2": -0.006670, "x": 1.9}


def planck_raw(kelvin: np.ndarray | float) -> np.ndarray:
    """Counts of a black body: ``R1 / (R2 (exp(B/T) − F)) − O``."""
    t = np.asarray(kelvin, dtype=np.float64)
    p = PLANCK
    return np.asarray(p["r1"] / (p["r2"] * (np.exp(p["b"] / t) - p["f"])) - p["o"])


def air_transmission(distance_m: float, air_c: float, humidity: float) -> float:
    """FLIR's two-band transmission over half the distance (humidity as a fraction)."""
    h2o = humidity * math.exp(1.5587 + 0.06939 * air_c - 0.00027816 * air_c**2 + 0.00000068455 * air_c**3)
    a = ATMOSPHERE
    k = math.sqrt(distance_m / 2.0)
    return a["x"] * math.exp(-k * (a["alpha1"] + a["beta1"] * math.sqrt(h2o))) + (1 - a["x"]) * math.exp(
        -k * (a["alpha2"] + a["beta2"] * math.sqrt(h2o))
    )


def counts_from_celsius(
    celsius: np.ndarray,
    *,
    emissivity: float,
    distance_m: float,
    reflected_c: float,
    atmospheric_c: float,
    humidity: float,
    window_c: float,
    window_transmission: float,
) -> np.ndarray:
    """What the sensor records, in physical order: surface + reflection, air, window, air."""
    tau = air_transmission(distance_m, atmospheric_c, humidity)
    p_obj = planck_raw(np.asarray(celsius, dtype=np.float64) + 273.15)
    p_refl, p_air, p_win = (float(planck_raw(c + 273.15)) for c in (reflected_c, atmospheric_c, window_c))
    leaving = emissivity * p_obj + (1 - emissivity) * p_refl  # leaves the surface
    at_window = tau * leaving + (1 - tau) * p_air  # through the first half of the air
    behind_window = window_transmission * at_window + (1 - window_transmission) * p_win
    return tau * behind_window + (1 - tau) * p_air  # through the second half


def _fff(raw: np.ndarray, raw_format: str, info: bytes) -> bytes:
    h, w = raw.shape
    if raw_format == "png":
        ok, png = cv2.imencode(".png", raw.astype("<u2").byteswap())  # FLIR's byte order in PNG
        assert ok
        body, subtype = png.tobytes(), 3
    elif raw_format == "tiff":
        buf = io.BytesIO()
        tifffile.imwrite(buf, raw.astype(np.uint16))
        body, subtype = buf.getvalue(), 2
    else:
        body, subtype = raw.astype("<u2").tobytes(), 2
    raw_rec = struct.pack("<HHH", 2, w, h).ljust(0x20, b"\x00") + body
    records = [(1, subtype, raw_rec), (32, 1, info)]
    n_entries = len(records) + 2  # two empty entries after the records, as cameras leave them
    offset = 0x40 + 32 * n_entries
    directory = b""
    payload = b""
    for i, (rtype, sub, rec) in enumerate(records):
        directory += struct.pack(
            ">HHIIIIIII", rtype, sub, 0x64, i + 1, offset + len(payload), len(rec), 0, 0, 0
        )
        payload += rec
    directory += b"\x00" * 32 * (n_entries - len(records))
    header = (
        b"FFF\x00"
        + b"damwatch test\x00\x00\x00"
        + struct.pack(">IIII", 100, 0x40, n_entries, len(records) + 1)
        + b"\x00" * (0x40 - 36)
    )
    assert len(header) == 0x40
    return header + directory + payload


def _camera_info(
    *,
    emissivity: float,
    distance_m: float,
    reflected_c: float,
    atmospheric_c: float,
    humidity: float,
    window_c: float,
    window_transmission: float,
    model: str,
    when: datetime | None,
    tz_minutes: int,
) -> bytes:
    rec = bytearray(0x480)
    struct.pack_into("<H", rec, 0, 2)

    def f(offset: int, value: float) -> None:
        struct.pack_into("<f", rec, offset, value)

    f(0x20, emissivity)
    f(0x24, distance_m)
    f(0x28, reflected_c + 273.15)
    f(0x2C, atmospheric_c + 273.15)
    f(0x30, window_c + 273.15)
    f(0x34, window_transmission)
    f(0x3C, humidity)
    f(0x58, PLANCK["r1"])
    f(0x5C, PLANCK["b"])
    f(0x60, PLANCK["f"])
    for off, key in zip(
        (0x70, 0x74, 0x78, 0x7C, 0x80), ("alpha1", "alpha2", "beta1", "beta2", "x"), strict=True
    ):
        f(off, ATMOSPHERE[key])
    rec[0xD4 : 0xD4 + len(model)] = model.encode("ascii")
    struct.pack_into("<i", rec, 0x308, int(PLANCK["o"]))
    f(0x30C, PLANCK["r2"])
    if when is not None:
        struct.pack_into("<IIh", rec, 0x384, int(when.timestamp()), 250, -tz_minutes)
    return bytes(rec)


def app_segment(marker: int, payload: bytes) -> bytes:
    """One JPEG APPn segment (``marker`` 0xE0–0xEF)."""
    assert len(payload) + 2 <= 0xFFFF
    return bytes([0xFF, marker]) + struct.pack(">H", len(payload) + 2) + payload


def jpeg_with_segments(picture: np.ndarray, segments: list[bytes]) -> bytes:
    """An 8-bit JPEG of ``picture`` with ``segments`` inserted right after its start-of-image."""
    ok, jpg = cv2.imencode(".jpg", picture)
    assert ok
    data = jpg.tobytes()
    return data[:2] + b"".join(segments) + data[2:]


def exif_segment(make: str, model: str, when: datetime | None = None) -> bytes:
    """An APP1 EXIF segment with Make, Model and (Exif IFD) DateTimeOriginal."""
    ex = Image.Exif()
    ex[0x010F] = make
    ex[0x0110] = model
    if when is not None:
        ex.get_ifd(0x8769)[0x9003] = when.strftime("%Y:%m:%d %H:%M:%S")
    return app_segment(0xE1, ex.tobytes())


def write_flir_jpeg(
    path: Path,
    celsius: np.ndarray,
    *,
    raw_format: str = "png",
    emissivity: float = 0.95,
    distance_m: float = 30.0,
    reflected_c: float = 18.0,
    atmospheric_c: float = 22.0,
    humidity: float = 0.55,
    window_c: float = 22.0,
    window_transmission: float = 1.0,
    model: str = "FLIR T-damwatch",
    when: datetime | None = None,
    tz_minutes: int = 120,
    chunk: int = 60000,
) -> np.ndarray:
    """Write a FLIR radiometric JPEG of a known temperature field (°C); returns its raw counts.

    ``raw_format`` is ``png`` (most FLIR cameras), ``tiff`` or ``raw`` (bare 16-bit words).
    ``humidity`` is a fraction, as FLIR records it. The visible picture is a grey rendering.
    """
    kw = {
        "emissivity": emissivity,
        "distance_m": distance_m,
        "reflected_c": reflected_c,
        "atmospheric_c": atmospheric_c,
        "humidity": humidity,
        "window_c": window_c,
        "window_transmission": window_transmission,
    }
    counts = counts_from_celsius(celsius, **kw)
    assert counts.min() > 0 and counts.max() < 65535
    raw = np.rint(counts).astype(np.uint16)
    info = _camera_info(**kw, model=model, when=when, tz_minutes=tz_minutes)
    fff = _fff(raw, raw_format, info)
    pieces = [fff[i : i + chunk] for i in range(0, len(fff), chunk)]
    segments = [exif_segment("FLIR Systems AB", model)]
    segments += [
        app_segment(0xE1, b"FLIR\x00\x01" + bytes([i, len(pieces) - 1]) + p) for i, p in enumerate(pieces)
    ]
    grey = cv2.normalize(np.asarray(celsius, dtype=np.float64), None, 0, 255, cv2.NORM_MINMAX).astype(
        np.uint8
    )
    path.write_bytes(jpeg_with_segments(grey, segments))
    return raw


def write_dji_rjpeg_standin(path: Path, *, model: str = "ZH20T", raw: bool = True) -> None:
    """A JPEG laid out as a DJI R-JPEG: EXIF Make DJI and (with ``raw``) APP3 raw-data segments.

    Its APP3 payload is not DJI's (which is unpublished): enough to be recognised, and
    to be refused without the SDK; the stand-in SDK of the tests accepts it.
    """
    segments = [exif_segment("DJI", model, datetime(2024, 5, 6, 10, 15, 0))]
    if raw:
        segments += [app_segment(0xE3, b"FAKE-RAW" + bytes(4000)) for _ in range(3)]
    path.write_bytes(jpeg_with_segments(np.full((16, 20), 90, np.uint8), segments))


# A stand-in for libdirp.so written to DJI's dirp_api.h (the documented structs and six
# calls): it tests damwatch's ctypes binding (argument types, struct layout, byte sizes,
# parameters read and set, the handle always destroyed), not DJI's own library, which
# cannot be run here.
FAKE_DIRP_SOURCE = r"""
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#pragma pack(push, 1)
typedef struct { int32_t width; int32_t height; } dirp_resolution_t;
typedef struct {
    float distance; float humidity; float emissivity; float reflection;
} dirp_measurement_params_t;
#pragma pack(pop)
typedef struct { int32_t w, h; dirp_measurement_params_t m; int sets; } ctx_t;
static int destroyed = 0, sets = 0;
int fake_destroyed(void) { return destroyed; }
int fake_sets(void) { return sets; }
int32_t dirp_create_from_rjpeg(const uint8_t *data, int32_t size, void **ph) {
    if (!data || !ph) return -2;
    for (int32_t i = 0; i + 8 <= size; i++)  /* as DJI's SDK does on some damaged files */
        if (memcmp(data + i, "SEGFAULT", 8) == 0) { volatile int *p = 0; *p = 1; }
    if (size < 8 || data[0] != 0xFF || data[1] != 0xD8) return -10;
    int found = 0;
    for (int32_t i = 0; i + 8 <= size; i++) if (memcmp(data + i, "FAKE-RAW", 8) == 0) { found = 1; break; }
    if (!found) return -7;
    ctx_t *c = calloc(1, sizeof(ctx_t));
    c->w = 5; c->h = 3;
    c->m.distance = 5.0f; c->m.humidity = 70.0f; c->m.emissivity = 1.0f; c->m.reflection = 23.0f;
    *ph = c;
    return 0;
}
int32_t dirp_destroy(void *h) { if (!h) return -9; free(h); destroyed++; return 0; }
int32_t dirp_get_rjpeg_resolution(void *h, dirp_resolution_t *r) {
    ctx_t *c = h; r->width = c->w; r->height = c->h; return 0;
}
int32_t dirp_get_measurement_params(void *h, dirp_measurement_params_t *m) { *m = ((ctx_t *)h)->m; return 0; }
int32_t dirp_set_measurement_params(void *h, const dirp_measurement_params_t *m) {
    if (m->distance < 1 || m->distance > 25 || m->humidity < 20 || m->humidity > 100
        || m->emissivity < 0.1f || m->emissivity > 1.0f
        || m->reflection < -40 || m->reflection > 500) return -3;
    ((ctx_t *)h)->m = *m; sets++; return 0;
}
int32_t dirp_measure(void *h, int16_t *t, int32_t size) {
    ctx_t *c = h;
    if (size != c->w * c->h * (int32_t)sizeof(int16_t)) return -8;
    for (int i = 0; i < c->w * c->h; i++) t[i] = (int16_t)(200 + 5 * i);
    return 0;
}
int32_t dirp_measure_ex(void *h, float *t, int32_t size) {
    ctx_t *c = h;
#ifdef ONLY_INT16
    return -12;
#endif
    if (size != c->w * c->h * (int32_t)sizeof(float)) return -8;
    for (int i = 0; i < c->w * c->h; i++)
        t[i] = 20.0f + 0.5f * i + 10.0f * (1.0f - c->m.emissivity) + 0.01f * c->m.distance
               + 0.001f * c->m.humidity + 0.1f * c->m.reflection;
    return 0;
}
"""


def build_fake_dirp(folder: Path, cc: str, *defines: str) -> Path:
    """Compile :data:`FAKE_DIRP_SOURCE` into ``folder/libdirp.so`` with the C compiler ``cc``
    (``defines``: e.g. ``"ONLY_INT16"``); ``folder``."""
    import subprocess

    (folder / "fake_dirp.c").write_text(FAKE_DIRP_SOURCE)
    flags = [f"-D{d}" for d in defines]
    subprocess.run(
        [
            cc,
            "-shared",
            "-fPIC",
            "-O1",
            *flags,
            "-o",
            str(folder / "libdirp.so"),
            str(folder / "fake_dirp.c"),
        ],
        check=True,
    )
    return folder
