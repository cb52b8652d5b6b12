"""Thermal readers: TIFFs, FLIR JPEGs made from known temperatures (exiftool, flyr), DJI R-JPEGs, refusals."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st

from damwatch.errors import InputFileError
from damwatch.params import ThermalParams
from damwatch.synth.thermal import write_thermal_tiff
from damwatch.thermal.read import (
    DJI_TSDK_ENV,
    DjiSdkError,
    FlirAtmosphere,
    NotRadiometricError,
    PlanckConstants,
    ThermalError,
    flir_raw_to_celsius,
    read_thermal,
    read_thermal_folder,
)
from tests._flir import (
    ATMOSPHERE,
    FAKE_DIRP_SOURCE,
    PLANCK,
    build_fake_dirp,
    counts_from_celsius,
    write_dji_rjpeg_standin,
    write_flir_jpeg,
)

EXIFTOOL = shutil.which("exiftool")
CC = shutil.which("cc") or shutil.which("gcc")
try:
    import flyr  # type: ignore[import-untyped]
except ImportError:  # pragma: no cover - flyr is a dev dependency
    flyr = None


def _field(rows: int = 48, cols: int = 64, seed: int = 0) -> np.ndarray:
    """A smooth summer field, °C: a gradient, a cold disc (−5 K) and a little texture."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    disc = np.exp(-((xx - cols / 2) ** 2 + (yy - rows / 2) ** 2) / (2 * 4.0**2))
    return 24.0 + 0.15 * xx - 0.1 * yy - 5.0 * disc + 0.2 * rng.standard_normal((rows, cols))


@pytest.fixture(autouse=True)
def _no_sdk_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(DJI_TSDK_ENV, raising=False)


def _one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# --------------------------------------------------------------------------- TIFF
def test_the_twins_centikelvin_tiff_reads_back_through_the_reader(tmp_path: Path) -> None:
    c = _field().astype(np.float32)
    path = write_thermal_tiff(c, tmp_path / "DJI_0003_T.tif")
    img = read_thermal(path)
    assert img.source == "tiff_centikelvin"
    assert img.celsius.dtype == np.float32 and img.shape == c.shape
    np.testing.assert_allclose(img.celsius, c, atol=0.005 + 1e-4)  # 0.01 K steps
    assert img.capture == "DJI_0003"
    assert img.emissivity is None and img.measurement_from == "none"
    rec = img.record()
    assert rec["source"] == "tiff_centikelvin" and (rec["rows"], rec["cols"]) == c.shape
    json.dumps(rec)


def test_centikelvin_zero_is_no_data(tmp_path: Path) -> None:
    ck = np.full((8, 10), 29815, np.uint16)  # 25.00 °C
    ck[2, 3] = 0
    tifffile.imwrite(tmp_path / "a.tif", ck)
    img = read_thermal(tmp_path / "a.tif")
    assert np.isnan(img.celsius[2, 3])
    assert np.nanmax(np.abs(img.celsius - 25.0)) < 1e-4


def test_float_celsius_tiff_with_its_tags(tmp_path: Path) -> None:
    c = _field(seed=1).astype(np.float32)
    c[0, 0] = np.nan
    tifffile.imwrite(
        tmp_path / "x_T.tiff",
        c,
        metadata=None,
        extratags=[(272, "s", 0, "ZH20T", True), (306, "s", 0, "2024:05:06 10:15:30", True)],
    )
    img = read_thermal(tmp_path / "x_T.tiff")
    assert img.source == "tiff_celsius"
    np.testing.assert_array_equal(img.celsius, c)  # exact, NaN kept
    assert img.camera_model == "ZH20T"
    assert img.capture_time == datetime(2024, 5, 6, 10, 15, 30)
    assert img.capture == "x"


def test_content_not_the_name_decides(tmp_path: Path) -> None:
    c = _field(seed=2)
    named_jpg = tmp_path / "really_a_tiff.jpg"
    tifffile.imwrite(named_jpg, c.astype(np.float32))
    assert read_thermal(named_jpg).source == "tiff_celsius"
    named_tif = tmp_path / "really_flir.tif"
    write_flir_jpeg(named_tif, c)
    assert read_thermal(named_tif).source == "flir_jpeg"


@pytest.mark.parametrize(
    ("values", "scale", "median"),
    [
        (np.full((6, 6), 3000, np.uint16), "centi-kelvin", "-243.1"),  # raw counts, not centi-kelvin
        (np.full((6, 6), 300.0, np.float32), "°C", "300.0"),  # kelvin, not °C
    ],
)
def test_a_tiff_on_another_scale_is_refused(
    tmp_path: Path, values: np.ndarray, scale: str, median: str
) -> None:
    tifffile.imwrite(tmp_path / "s.tif", values)
    with pytest.raises(ThermalError, match=rf"read as {scale} give a median of {median} °C") as exc:
        read_thermal(tmp_path / "s.tif")
    assert _one_line(exc).startswith(str(tmp_path / "s.tif"))


def test_other_tiff_sample_formats_are_refused(tmp_path: Path) -> None:
    tifffile.imwrite(tmp_path / "i.tif", np.zeros((4, 4), np.int32))
    with pytest.raises(ThermalError, match="samples are int32; damwatch reads 16-bit unsigned centi-kelvin"):
        read_thermal(tmp_path / "i.tif")


# --------------------------------------------------------------------------- not radiometric
def test_eight_bit_and_colour_images_are_refused_as_not_radiometric(tmp_path: Path) -> None:
    grey = (np.arange(12 * 16).reshape(12, 16) % 256).astype(np.uint8)
    colour = np.dstack([grey, 255 - grey, grey // 2])
    cv2.imwrite(str(tmp_path / "palette.jpg"), colour)
    cv2.imwrite(str(tmp_path / "grey.png"), grey)
    tifffile.imwrite(tmp_path / "grey.tif", grey)
    tifffile.imwrite(tmp_path / "rgb16.tif", np.dstack([grey.astype(np.uint16)] * 3), photometric="rgb")
    expected = {
        "palette.jpg": "an 8-bit JPEG without radiometric data (no FLIR segments, no DJI R-JPEG raw data)",
        "grey.png": "an 8-bit or colour PNG",
        "grey.tif": "an 8-bit TIFF",
        "rgb16.tif": "a 3-channel (colour) TIFF",
    }
    for name, what in expected.items():
        with pytest.raises(NotRadiometricError) as exc:
            read_thermal(tmp_path / name)
        text = _one_line(exc)
        assert text == (
            f"{tmp_path / name}: {what}: it holds palette colours or grey levels, not temperatures; "
            "use the camera's radiometric file (FLIR JPEG, DJI R-JPEG) or a 16-bit centi-kelvin "
            "or 32-bit °C TIFF export"
        )


def test_a_dji_wide_camera_jpeg_is_not_radiometric(tmp_path: Path) -> None:
    write_dji_rjpeg_standin(tmp_path / "DJI_0001_W.JPG", raw=False)
    with pytest.raises(NotRadiometricError, match="8-bit JPEG from a DJI ZH20T without radiometric data"):
        read_thermal(tmp_path / "DJI_0001_W.JPG")


def test_unknown_missing_and_truncated_files(tmp_path: Path) -> None:
    (tmp_path / "notes.tif").write_text("hello world, not an image")
    with pytest.raises(ThermalError, match=r"not a TIFF, JPEG or PNG \(it starts b'hell'\)"):
        read_thermal(tmp_path / "notes.tif")
    with pytest.raises(ThermalError, match="no such file"):
        read_thermal(tmp_path / "absent.tif")
    (tmp_path / "tiny.tif").write_bytes(b"II*")
    with pytest.raises(ThermalError, match="only 3 bytes"):
        read_thermal(tmp_path / "tiny.tif")
    good = tmp_path / "f.jpg"
    write_flir_jpeg(good, _field())
    data = good.read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(ThermalError, match="JPEG is truncated") as exc:
        read_thermal(tmp_path / "cut.jpg")
    assert issubclass(exc.type, InputFileError)


def test_a_tiff_declaring_more_pixels_than_a_thermal_image_is_refused_before_decoding(
    tmp_path: Path,
) -> None:
    import io
    import struct

    import tifffile

    buf = io.BytesIO()
    tifffile.imwrite(buf, np.full((8, 8), 30000, np.uint16))
    data = bytearray(buf.getvalue())
    page = tifffile.TiffFile(io.BytesIO(bytes(data))).pages.first
    for tag in page.tags.values():  # the header says 60000 × 60000 (7.2 GB of samples)
        if tag.name in ("ImageWidth", "ImageLength"):
            struct.pack_into({3: "<H", 4: "<I"}[int(tag.dtype)], data, tag.valueoffset, 60000)
    (tmp_path / "big.tif").write_bytes(bytes(data))
    with pytest.raises(
        ThermalError, match=r"TIFF declares 60000×60000 pixels, more than a thermal image has"
    ):
        read_thermal(tmp_path / "big.tif")


# --------------------------------------------------------------------------- FLIR
@pytest.mark.parametrize("raw_format", ["png", "tiff", "raw"])
def test_flir_jpeg_decodes_to_the_temperatures_it_was_made_from(tmp_path: Path, raw_format: str) -> None:
    c = _field(60, 80, seed=3)
    when = datetime(2024, 7, 1, 12, 30, tzinfo=UTC)
    path = tmp_path / f"FLIR_{raw_format}.jpg"
    raw = write_flir_jpeg(path, c, raw_format=raw_format, when=when, tz_minutes=120, chunk=5000)
    img = read_thermal(path)
    assert img.source == "flir_jpeg" and img.shape == c.shape
    assert np.abs(img.celsius - c).max() < 0.05
    # what limits it is the camera's 16-bit counts: half a count in kelvin
    k_per_count = 1.0 / np.gradient(raw.astype(np.float64).ravel(), c.ravel()).mean()
    assert np.abs(img.celsius - c).max() < 0.6 * abs(k_per_count) + 1e-3
    assert img.emissivity == pytest.approx(0.95) and img.distance_m == pytest.approx(30.0)
    assert img.humidity_pct == pytest.approx(55.0) and img.reflected_c == pytest.approx(18.0, abs=1e-4)
    assert img.atmospheric_c == pytest.approx(22.0, abs=1e-4)
    assert img.measurement_from == "file"
    assert img.planck is not None
    for key, value in PLANCK.items():
        assert getattr(img.planck, key) == pytest.approx(value, rel=1e-6)
    assert img.atmosphere is not None and img.atmosphere.x == pytest.approx(ATMOSPHERE["x"])
    assert img.camera_model == "FLIR T-damwatch"
    assert img.capture_time == when + timedelta(milliseconds=250)
    assert img.capture_time is not None and img.capture_time.utcoffset() == timedelta(minutes=120)


def test_flir_window_and_humidity_in_percent(tmp_path: Path) -> None:
    c = _field(seed=4)
    write_flir_jpeg(
        tmp_path / "w.jpg", c, window_transmission=0.8, window_c=35.0, humidity=0.9, distance_m=80.0
    )
    img = read_thermal(tmp_path / "w.jpg")
    assert np.abs(img.celsius - c).max() < 0.05
    assert img.atmosphere is not None and img.atmosphere.ir_window_transmission == pytest.approx(0.8)


@pytest.mark.skipif(flyr is None, reason="flyr not installed (pip install flyr)")
@pytest.mark.parametrize("raw_format", ["png", "raw"])
def test_flir_decode_matches_flyr(tmp_path: Path, raw_format: str) -> None:
    c = _field(40, 56, seed=5)
    path = tmp_path / "f.jpg"
    write_flir_jpeg(path, c, raw_format=raw_format, distance_m=60.0, humidity=0.7)
    ours = read_thermal(path).celsius
    theirs = flyr.unpack(str(path)).celsius
    # flyr rounds the recorded temperatures to 0.01 K and writes 273.17 in one term of the
    # humidity formula: millikelvin apart
    assert np.abs(ours - theirs).max() < 0.005


@pytest.mark.skipif(
    EXIFTOOL is None, reason="exiftool not installed (apt-get install -y libimage-exiftool-perl)"
)
def test_exiftool_reads_the_test_flir_jpeg_as_written(tmp_path: Path) -> None:
    c = _field(seed=6)
    path = tmp_path / "f.jpg"
    raw = write_flir_jpeg(path, c, when=datetime(2024, 7, 1, 12, 30, tzinfo=UTC), chunk=3000)
    assert EXIFTOOL is not None
    meta = json.loads(
        subprocess.run([EXIFTOOL, "-j", "-n", "-FLIR:all", str(path)], capture_output=True, check=True).stdout
    )[0]
    assert meta["RawThermalImageType"] == "PNG"
    assert (meta["RawThermalImageWidth"], meta["RawThermalImageHeight"]) == (c.shape[1], c.shape[0])
    assert meta["PlanckR1"] == pytest.approx(PLANCK["r1"]) and meta["PlanckO"] == PLANCK["o"]
    assert meta["PlanckR2"] == pytest.approx(PLANCK["r2"]) and meta["PlanckB"] == PLANCK["b"]
    assert meta["Emissivity"] == pytest.approx(0.95) and meta["ObjectDistance"] == pytest.approx(30.0)
    assert meta["ReflectedApparentTemperature"] == pytest.approx(18.0, abs=1e-3)
    assert meta["CameraModel"] == "FLIR T-damwatch"
    assert meta["DateTimeOriginal"].startswith("2024:07:01 14:30:00")
    png = subprocess.run(
        [EXIFTOOL, "-b", "-RawThermalImage", str(path)], capture_output=True, check=True
    ).stdout
    counts = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED).byteswap()
    np.testing.assert_array_equal(counts, raw)


def test_flir_measurement_override_and_the_equation(tmp_path: Path) -> None:
    c = _field(seed=7)
    raw = write_flir_jpeg(tmp_path / "f.jpg", c, emissivity=0.95, reflected_c=18.0)
    p = ThermalParams(
        override_measurement=True, emissivity=0.90, reflected_c=0.0, distance_m=10.0, humidity_pct=40
    )
    img = read_thermal(tmp_path / "f.jpg", p)
    assert img.measurement_from == "params"
    assert (img.emissivity, img.reflected_c, img.distance_m, img.humidity_pct) == (0.90, 0.0, 10.0, 40.0)
    assert img.planck is not None and img.atmosphere is not None and img.atmospheric_c is not None
    direct = flir_raw_to_celsius(
        raw,
        img.planck,
        img.atmosphere,
        emissivity=0.90,
        distance_m=10.0,
        reflected_c=0.0,
        atmospheric_c=img.atmospheric_c,
        humidity_pct=40.0,
    )
    np.testing.assert_allclose(img.celsius, direct, atol=1e-4)
    # a lower emissivity and a colder reflection both mean a warmer surface for the same counts
    assert (img.celsius > c + 0.3).all()


def test_a_value_the_flir_file_lacks_comes_from_params(tmp_path: Path) -> None:
    c = _field(seed=9)
    write_flir_jpeg(tmp_path / "f.jpg", c, emissivity=0.93)
    data = (tmp_path / "f.jpg").read_bytes()
    info = data.rindex(b"FLIR T-damwatch\x00") - 0xD4  # the CameraInfo record's start (after EXIF's Model)
    assert struct.unpack_from("<f", data, info + 0x20)[0] == pytest.approx(0.93)
    spoilt = data[: info + 0x20] + struct.pack("<f", float("nan")) + data[info + 0x24 :]
    (tmp_path / "nan.jpg").write_bytes(spoilt)
    img = read_thermal(tmp_path / "nan.jpg", ThermalParams(emissivity=0.93))
    assert img.measurement_from == "file+params"
    assert img.emissivity == 0.93 and img.distance_m == pytest.approx(30.0)
    assert np.abs(img.celsius - c).max() < 0.05


def test_flir_equation_is_the_inverse_of_the_forward_model() -> None:
    planck = PlanckConstants(**{k: float(v) for k, v in PLANCK.items()})
    atmosphere = FlirAtmosphere(**ATMOSPHERE, ir_window_c=20.0, ir_window_transmission=1.0)
    t = np.linspace(-30.0, 80.0, 23)
    # a black body seen from 0 m through nothing: the counts are Planck's curve itself
    counts = planck.raw_from_kelvin(t + 273.15)
    back = flir_raw_to_celsius(
        counts,
        planck,
        atmosphere,
        emissivity=1.0,
        distance_m=0.0,
        reflected_c=5.0,
        atmospheric_c=20.0,
        humidity_pct=50,
    )
    np.testing.assert_allclose(back, t, atol=1e-9)
    # counts below the curve's offset are no temperature
    assert np.isnan(planck.kelvin_from_raw(np.array([-600.0]))).all()


@settings(max_examples=80, deadline=None)
@given(
    emissivity=st.floats(0.3, 1.0),
    distance_m=st.floats(0.0, 150.0),
    reflected_c=st.floats(-30.0, 40.0),
    atmospheric_c=st.floats(-20.0, 40.0),
    humidity=st.floats(0.05, 1.0),
    window_c=st.floats(-10.0, 50.0),
    window_transmission=st.floats(0.5, 1.0),
)
def test_flir_equation_inverts_the_physical_model_everywhere(  # type: ignore[no-untyped-def]
    emissivity, distance_m, reflected_c, atmospheric_c, humidity, window_c, window_transmission
) -> None:
    t = np.linspace(-20.0, 70.0, 19)
    counts = counts_from_celsius(
        t,
        emissivity=emissivity,
        distance_m=distance_m,
        reflected_c=reflected_c,
        atmospheric_c=atmospheric_c,
        humidity=humidity,
        window_c=window_c,
        window_transmission=window_transmission,
    )
    planck = PlanckConstants(**{k: float(v) for k, v in PLANCK.items()})
    atmosphere = FlirAtmosphere(
        **ATMOSPHERE, ir_window_c=window_c, ir_window_transmission=window_transmission
    )
    back = flir_raw_to_celsius(
        counts,
        planck,
        atmosphere,
        emissivity=emissivity,
        distance_m=distance_m,
        reflected_c=reflected_c,
        atmospheric_c=atmospheric_c,
        humidity_pct=100.0 * humidity,
    )
    np.testing.assert_allclose(back, t, atol=1e-6)


def test_flir_with_a_missing_segment_or_record_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "f.jpg"
    write_flir_jpeg(path, _field(), chunk=2000)
    data = path.read_bytes()
    # cut out the second FLIR segment
    first = data.index(b"FLIR\x00\x01\x01")
    start = first - 4
    (length,) = struct.unpack(">H", data[start + 2 : start + 4])
    (tmp_path / "gap.jpg").write_bytes(data[:start] + data[start + 2 + length :])
    with pytest.raises(ThermalError, match=r"FLIR data incomplete: segment 2 of \d+ is missing") as exc:
        read_thermal(tmp_path / "gap.jpg")
    _one_line(exc)
    # damage the FFF magic
    k = data.index(b"FFF\x00")
    (tmp_path / "fff.jpg").write_bytes(data[:k] + b"XXX\x00" + data[k + 4 :])
    with pytest.raises(ThermalError, match="do not hold an FFF container"):
        read_thermal(tmp_path / "fff.jpg")


# --------------------------------------------------------------------------- DJI R-JPEG
def test_rjpeg_without_the_sdk_is_refused_naming_both_ways(tmp_path: Path) -> None:
    path = tmp_path / "DJI_0001_T.JPG"
    write_dji_rjpeg_standin(path)
    with pytest.raises(DjiSdkError) as exc:
        read_thermal(path)
    assert _one_line(exc) == (
        f"{path}: a DJI R-JPEG (ZH20T) needs DJI Thermal SDK, which damwatch cannot ship: point damwatch at "
        "your copy of DJI Thermal SDK (thermal.dji_sdk in params.yaml, or DAMWATCH_DJI_TSDK, naming "
        "libdirp.so), or export TIFFs with DJI Thermal Analysis Tool and read those"
    )


def test_an_sdk_path_that_is_not_a_loadable_library_is_one_clear_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "DJI_0001_T.JPG"
    write_dji_rjpeg_standin(path)
    fake = tmp_path / "libdirp.so"
    fake.write_text("not a library")
    with pytest.raises(DjiSdkError) as exc:
        read_thermal(path, ThermalParams(dji_sdk=str(fake)))
    text = _one_line(exc)
    assert text.startswith(f"{fake}: not a loadable library (")
    assert text.endswith(
        "); set thermal.dji_sdk to the libdirp.so of DJI Thermal SDK for this machine, "
        "or export TIFFs with DJI Thermal Analysis Tool"
    )
    # the environment variable is the other way to name it, and its name is what the message gives
    monkeypatch.setenv(DJI_TSDK_ENV, str(fake))
    with pytest.raises(DjiSdkError, match=f"set {DJI_TSDK_ENV} to the libdirp.so"):
        read_thermal(path)
    empty = tmp_path / "sdk"
    empty.mkdir()
    with pytest.raises(DjiSdkError, match=r"sdk: no libdirp.so in this folder \(thermal.dji_sdk\)"):
        read_thermal(path, ThermalParams(dji_sdk=str(empty)))
    with pytest.raises(DjiSdkError, match=r"nowhere/libdirp.so: no such file \(thermal.dji_sdk\)"):
        read_thermal(path, ThermalParams(dji_sdk=str(tmp_path / "nowhere" / "libdirp.so")))


@pytest.fixture(scope="module")
def fake_sdk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if CC is None:
        pytest.skip("no C compiler to build the stand-in SDK")
    return build_fake_dirp(tmp_path_factory.mktemp("tsdk"), CC)


def test_rjpeg_through_the_sdk_binding(
    tmp_path: Path, fake_sdk: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ctypes

    import damwatch.thermal.read as reader

    monkeypatch.setattr(reader, "SDK_IN_WORKER", False)  # the stand-in's counters are in this process

    lib = ctypes.CDLL(str(fake_sdk / "libdirp.so"))
    path = tmp_path / "DJI_0004_T.JPG"
    write_dji_rjpeg_standin(path)
    destroyed, sets = lib.fake_destroyed(), lib.fake_sets()
    # the file's own parameters (5 m, 70 %, ε 1.0, 23 °C), found through the folder
    img = read_thermal(path, ThermalParams(dji_sdk=str(fake_sdk)))
    base = 20.0 + 0.5 * np.arange(15, dtype=np.float32).reshape(3, 5)
    np.testing.assert_allclose(img.celsius, base + 0.05 + 0.07 + 2.3, atol=1e-5)
    assert img.source == "dji_rjpeg" and img.shape == (3, 5) and img.celsius.dtype == np.float32
    assert (img.distance_m, img.humidity_pct, img.emissivity, img.reflected_c) == (5.0, 70.0, 1.0, 23.0)
    assert img.measurement_from == "file" and img.camera_model == "ZH20T"
    assert img.capture_time == datetime(2024, 5, 6, 10, 15, 0) and img.capture == "DJI_0004"
    assert (lib.fake_destroyed(), lib.fake_sets()) == (destroyed + 1, sets)  # nothing set
    # override: the parameters are set before measuring; the library named by the environment
    monkeypatch.setenv(DJI_TSDK_ENV, str(fake_sdk / "libdirp.so"))
    p = ThermalParams(
        override_measurement=True, emissivity=0.95, distance_m=20.0, humidity_pct=50.0, reflected_c=10.0
    )
    img = read_thermal(path, p)
    np.testing.assert_allclose(img.celsius, base + 0.5 + 0.2 + 0.05 + 1.0, atol=1e-5)
    assert img.measurement_from == "params" and img.emissivity == 0.95
    assert (lib.fake_destroyed(), lib.fake_sets()) == (destroyed + 2, sets + 1)
    # values the SDK refuses: its error, named, one line, and the handle still destroyed
    with pytest.raises(DjiSdkError, match=r"failed with -3 \(DIRP_ERROR_INVALID_PARAMS\)") as exc:
        read_thermal(path, p.model_copy(update={"distance_m": 40.0}))
    _one_line(exc)
    assert lib.fake_destroyed() == destroyed + 3


def test_rjpeg_measured_in_tenths_where_the_sdk_has_no_float_measure(tmp_path: Path, fake_sdk: Path) -> None:
    assert CC is not None
    folder = tmp_path / "int16"
    folder.mkdir()
    build_fake_dirp(folder, CC, "ONLY_INT16")
    path = tmp_path / "DJI_0009_T.JPG"
    write_dji_rjpeg_standin(path)
    img = read_thermal(path, ThermalParams(dji_sdk=str(folder / "libdirp.so")))
    np.testing.assert_allclose(img.celsius, 20.0 + 0.5 * np.arange(15).reshape(3, 5), atol=1e-5)
    assert img.celsius.dtype == np.float32


def test_rjpeg_the_sdk_cannot_parse_and_a_library_that_is_not_the_sdk(tmp_path: Path, fake_sdk: Path) -> None:
    assert CC is not None
    path = tmp_path / "odd_T.JPG"
    write_dji_rjpeg_standin(path)
    path.write_bytes(path.read_bytes().replace(b"FAKE-RAW", b"OTHERRAW"))
    with pytest.raises(
        DjiSdkError, match=r"dirp_create_from_rjpeg failed with -7 \(DIRP_ERROR_RJPEG_PARSE\)"
    ):
        read_thermal(path, ThermalParams(dji_sdk=str(fake_sdk)))
    (tmp_path / "other.c").write_text("int answer(void) { return 42; }\n")
    other = tmp_path / "libother.so"
    subprocess.run([CC, "-shared", "-fPIC", "-o", str(other), str(tmp_path / "other.c")], check=True)
    with pytest.raises(
        DjiSdkError, match=r"is a library but not DJI Thermal SDK's libdirp \(it has no dirp_"
    ):
        read_thermal(path, ThermalParams(dji_sdk=str(other)))


# --------------------------------------------------------------------------- folders
def test_a_folder_skips_and_names_what_it_cannot_read_and_reads_the_rest(tmp_path: Path) -> None:
    folder = tmp_path / "thermal"
    folder.mkdir()
    c = _field(seed=8)
    write_thermal_tiff(c, folder / "DJI_0001_T.tif")
    tifffile.imwrite(folder / "DJI_0002_T.tif", c.astype(np.float32))
    write_flir_jpeg(folder / "FLIR_0003.jpg", c)
    write_thermal_tiff(c, folder / "DJI_0004_T.tif")
    good = (folder / "DJI_0004_T.tif").read_bytes()
    (folder / "DJI_0004_T.tif").write_bytes(good[:8] + b"\xff" * 64)  # corrupt: IFD offset into garbage
    (folder / "DJI_0005_T.tif").write_bytes(b"II*\x00" + struct.pack("<I", 10**7) + bytes(32))
    cv2.imwrite(str(folder / "DJI_0006_T.png"), (c * 5).astype(np.uint8))
    write_dji_rjpeg_standin(folder / "DJI_0007_T.JPG")
    (folder / "readme.txt").write_text("not an image")
    (folder / "sub.tif").mkdir()
    result = read_thermal_folder(folder)
    assert [i.path.name for i in result.images] == ["DJI_0001_T.tif", "DJI_0002_T.tif", "FLIR_0003.jpg"]
    assert [i.source for i in result.images] == ["tiff_centikelvin", "tiff_celsius", "flir_jpeg"]
    for img in result.images:
        assert np.abs(img.celsius - c).max() < 0.05
    reasons = {s.path.name: s.reason for s in result.skipped}
    assert sorted(reasons) == ["DJI_0004_T.tif", "DJI_0005_T.tif", "DJI_0006_T.png", "DJI_0007_T.JPG"]
    for name in ("DJI_0004_T.tif", "DJI_0005_T.tif"):
        assert reasons[name].startswith(f"{folder / name}: TIFF cannot be decoded (")
        assert reasons[name].endswith("); the file is damaged: copy or export it again")
    assert "not temperatures" in reasons["DJI_0006_T.png"]
    assert "needs DJI Thermal SDK" in reasons["DJI_0007_T.JPG"]
    assert all("\n" not in r for r in reasons.values())


def test_an_empty_folder_and_a_missing_one(tmp_path: Path) -> None:
    empty = read_thermal_folder(tmp_path)
    assert empty.images == [] and empty.skipped == []
    with pytest.raises(ThermalError, match="cannot list the thermal image folder"):
        read_thermal_folder(tmp_path / "absent")


def test_capture_time_zone_of_flir_is_the_recorded_one(tmp_path: Path) -> None:
    when = datetime(2023, 1, 2, 3, 4, 5, tzinfo=timezone(timedelta(hours=-5)))
    write_flir_jpeg(tmp_path / "z.jpg", _field(), when=when, tz_minutes=-300)
    img = read_thermal(tmp_path / "z.jpg")
    assert img.capture_time is not None
    assert img.capture_time.utcoffset() == timedelta(hours=-5)
    assert img.capture_time.replace(microsecond=0) == when


# --------------------------------------------------------------------------- damaged values
def _flir_info_offset(data: bytes) -> int:
    """Where the test FLIR file's CameraInfo record starts (its model name lies at 0xD4)."""
    return data.index(b"FLIR T-damwatch", data.index(b"FFF\x00")) - 0xD4


def test_a_flir_time_offset_beyond_a_day_keeps_the_instant_in_utc(tmp_path: Path) -> None:
    when = datetime(2023, 1, 2, 3, 4, 5, tzinfo=UTC)
    write_flir_jpeg(tmp_path / "z.jpg", _field(), when=when, tz_minutes=-30000)  # ±500 h: damage
    img = read_thermal(tmp_path / "z.jpg")
    assert img.capture_time is not None and img.capture_time.utcoffset() == timedelta(0)
    assert img.capture_time.replace(microsecond=0) == when


def test_flir_constants_that_overflow_are_a_damaged_file(tmp_path: Path) -> None:
    path = tmp_path / "f.jpg"
    write_flir_jpeg(path, _field(), chunk=60000)
    data = bytearray(path.read_bytes())
    struct.pack_into("<f", data, _flir_info_offset(data) + 0x70, -1e30)  # alpha1: exp() overflows
    path.write_bytes(bytes(data))
    with pytest.raises(ThermalError, match="FLIR calibration constants give no temperature") as exc:
        read_thermal(path)
    assert _one_line(exc).startswith(str(path))
    # in a folder, that image is skipped and named; the others are read
    write_flir_jpeg(tmp_path / "g.jpg", _field(seed=3))
    folder = read_thermal_folder(tmp_path)
    assert [i.path.name for i in folder.images] == ["g.jpg"]
    assert [s.path.name for s in folder.skipped] == ["f.jpg"]


def test_implausible_temperatures_are_refused_and_a_few_become_no_data(tmp_path: Path) -> None:
    path = tmp_path / "f.jpg"
    write_flir_jpeg(path, _field(), chunk=60000)
    data = bytearray(path.read_bytes())
    at = _flir_info_offset(data) + 0x58  # R1 a thousandth: every pixel reads hundreds of °C hotter
    struct.pack_into("<f", data, at, struct.unpack_from("<f", data, at)[0] / 1000.0)
    path.write_bytes(bytes(data))
    with pytest.raises(ThermalError, match=r"median of [\d.]+ °C, not an outdoor scene") as exc:
        read_thermal(path)
    assert _one_line(exc).startswith(str(path))

    c = _field(seed=4).astype(np.float32)
    c.flat[:40] = 900.0  # 40 of 3072 pixels (1.3 %): damage, not a scene
    tifffile.imwrite(tmp_path / "hot.tif", c)
    with pytest.raises(ThermalError, match=r"40 of 3072 pixels \(1.3%\) read as 900.0 … 900.0 °C, outside"):
        read_thermal(tmp_path / "hot.tif")
    c.flat[:40] = _field(seed=4).flat[:40]
    c.flat[:5] = -120.0  # a few dead pixels: no data, the image kept
    tifffile.imwrite(tmp_path / "few.tif", c)
    img = read_thermal(tmp_path / "few.tif")
    assert np.isnan(img.celsius.flat[:5]).all() and np.isfinite(img.celsius.flat[5:]).all()
    # the range is the user's to set
    wide = ThermalParams(plausible_c=(-150.0, 500.0))
    assert np.isfinite(read_thermal(tmp_path / "few.tif", wide).celsius).all()
    with pytest.raises(ValueError, match="plausible_c"):
        ThermalParams(plausible_c=(50.0, -50.0))


def test_capture_times_written_with_dashes(tmp_path: Path) -> None:
    c = _field(seed=5).astype(np.float32)
    for name, text in (("colons", "2020:06:23 15:17:15"), ("dashes", "2020-06-23 15:17:15")):
        tifffile.imwrite(tmp_path / f"{name}.tif", c, metadata=None, extratags=[(306, "s", 0, text, True)])
        assert read_thermal(tmp_path / f"{name}.tif").capture_time == datetime(2020, 6, 23, 15, 17, 15)


def test_sdk_parts_beside_libdirp_are_loaded_without_ld_library_path(tmp_path: Path) -> None:
    """SDK 1.7's libdirp needs libMicro*_Release_x64.so beside it, found by name: damwatch
    loads what the SDK folder holds first, so no LD_LIBRARY_PATH is needed."""
    if CC is None:
        pytest.skip("no C compiler to build the stand-in SDK")
    sdk = tmp_path / "sdk"
    sdk.mkdir()
    (sdk / "micro.c").write_text("int micro_part(void) { return 7; }\n")
    subprocess.run(
        [CC, "-shared", "-fPIC", "-Wl,-soname,libMicroFake_Release_x64.so", "-o",
         str(sdk / "libMicroFake_Release_x64.so"), str(sdk / "micro.c")],
        check=True,
    )  # fmt: skip
    (sdk / "fake_dirp.c").write_text(
        FAKE_DIRP_SOURCE + "\nint micro_part(void);\nint fake_micro(void) { return micro_part(); }\n"
    )
    subprocess.run(
        [CC, "-shared", "-fPIC", "-o", str(sdk / "libdirp.so"), str(sdk / "fake_dirp.c"),
         f"-L{sdk}", "-Wl,--no-as-needed", "-lMicroFake_Release_x64"],
        check=True,
    )  # fmt: skip
    path = tmp_path / "DJI_0009_T.JPG"
    write_dji_rjpeg_standin(path)
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    probe = (  # a fresh process: nothing of the SDK loaded yet
        "import sys; from damwatch.params import ThermalParams;"
        "from damwatch.thermal.read import read_thermal;"
        f"print(read_thermal(sys.argv[1], ThermalParams(dji_sdk={str(sdk)!r})).shape)"
    )
    r = subprocess.run(
        [sys.executable, "-c", probe, str(path)], env=env, capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "(3, 5)"


def test_an_sdk_crash_costs_only_its_image(tmp_path: Path, fake_sdk: Path) -> None:
    """DJI's SDK segfaults on some damaged R-JPEGs: it runs in a worker process, so the
    crash skips that image, names it, and the worker is made again for the next."""
    for name in ("DJI_0001_T.JPG", "DJI_0003_T.JPG"):
        write_dji_rjpeg_standin(tmp_path / name)
    bad = tmp_path / "DJI_0002_T.JPG"
    write_dji_rjpeg_standin(bad)
    bad.write_bytes(bad.read_bytes().replace(b"FAKE-RAW", b"SEGFAULT", 1))
    folder = read_thermal_folder(tmp_path, ThermalParams(dji_sdk=str(fake_sdk)))
    assert [i.path.name for i in folder.images] == ["DJI_0001_T.JPG", "DJI_0003_T.JPG"]
    (skipped,) = folder.skipped
    assert skipped.path == bad and "DJI Thermal SDK crashed on this image" in skipped.reason
    assert "\n" not in skipped.reason
