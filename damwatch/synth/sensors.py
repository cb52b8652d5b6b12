"""What the twin's sensors record: noisy DJI metadata from true poses, surveyed GCPs.

The aircraft's RTK antenna, not the camera, is what GNSS positions: the metadata carry
the antenna position, ``camera = antenna + lever arm`` turned by the aircraft heading
(body frame x forward, y right, z down; the aircraft is taken as level). Noise follows
:class:`~damwatch.params.SensorParams`: RTK position (fixed, or float with a larger σ),
gimbal and heading angles, the laser range (its bound ±(a + b·D) taken as
``lrf_bound_sigmas`` σ), and the total station for the GCPs. With every σ at zero the
metadata are exact (to the printed precision of DJI's XMP).

The laser target DJI writes (``LRFTargetLat/Lon/AbsAlt``) is computed the way the
aircraft computes it: from its own (noisy) position, attitude and range.

With ``gnss_mode: plain`` the aircraft flies without RTK: its position error is a slowly
varying bias (:func:`plain_gnss_bias`, a Gauss–Markov process of σ ``plain_bias_*`` and
correlation time ``plain_bias_time_s``) plus white noise (``plain_noise_*``), metres; the
metadata carry no ``RtkFlag``/``RtkStd*``, ``GpsStatus="Normal"``, and the EXIF
``GPSDOP`` (PDOP, ``GPSMeasureMode`` 3) where ``plain_pdop`` is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from numpy.random import Generator, SeedSequence
from numpy.typing import NDArray

from damwatch.camera import body_axes, rotation_from_gimbal
from damwatch.ingest.dji import RTK_FIXED, RTK_FLOAT, ImageMetadata
from damwatch.params import SensorParams
from damwatch.synth.flight import Capture
from damwatch.transform.models import PlaneAnomalyTransform

__all__ = ["TrueCamera", "antenna_position", "lrf_sigma_m", "observe", "plain_gnss_bias", "survey_gcps"]

FloatArray = NDArray[np.float64]
_EARTH_RADIUS_M = 6_371_000.0  # converting metre-sized noise into degrees
_BIAS_STREAM = 0xB1A5  # spawn key of the plain-GNSS bias's stream under the noise generator's seed
_BIAS_TERMS = 64  # random-phase cosines summed for the bias process


def antenna_position(capture: Capture, lever_arm_m: tuple[float, float, float]) -> FloatArray:
    """Local position of the RTK antenna when the camera is at ``capture.center_m``."""
    return np.asarray(capture.center_m) - np.asarray(lever_arm_m) @ body_axes(capture.heading_deg)


def lrf_sigma_m(distance_m: float, sensors: SensorParams) -> float:
    """σ of a laser range, metres: the spec bound ±(a + b·D) over ``lrf_bound_sigmas``."""
    return (sensors.lrf_constant_m + sensors.lrf_relative * distance_m) / sensors.lrf_bound_sigmas


def plain_gnss_bias(sensors: SensorParams, rng: Generator, t_s: float) -> FloatArray:
    """The slowly varying error of an uncorrected GNSS at time ``t_s``: east, north, up, metres.

    A stationary Gaussian process with the covariance of a first-order Gauss–Markov
    process, ``σ² exp(−|Δt| / τ)`` (σ ``plain_bias_horizontal_m`` per horizontal axis,
    ``plain_bias_vertical_m`` vertical, τ ``plain_bias_time_s``), drawn as a sum of
    random-phase cosines whose frequencies follow its (Cauchy) spectrum; so it can be
    read at any time, image by image, and is the same process over one flight.

    Parameters
    ----------
    rng
        The flight's noise generator. The process's own draws come from a stream keyed by
        this generator's seed (not from its draws), so that every image of the flight
        sees one process, and ``rng`` is not advanced.
    t_s
        Time, seconds (any origin: the process is stationary).

    Returns
    -------
    ndarray, shape (3,)
    """
    seq = rng.bit_generator.seed_seq
    if not isinstance(seq, SeedSequence):
        raise ValueError("the noise generator must be seeded through a numpy SeedSequence")
    own = np.random.default_rng(SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, _BIAS_STREAM)))
    omega = own.standard_cauchy((3, _BIAS_TERMS)) / sensors.plain_bias_time_s  # rad/s
    phase = own.uniform(0.0, 2.0 * math.pi, (3, _BIAS_TERMS))
    unit = math.sqrt(2.0 / _BIAS_TERMS) * np.cos(omega * t_s + phase).sum(axis=1)
    sigma = np.array([sensors.plain_bias_horizontal_m] * 2 + [sensors.plain_bias_vertical_m])
    return np.asarray(unit * sigma, dtype=np.float64)


@dataclass(frozen=True)
class TrueCamera:
    """The noise-free record of one image, as ``truth/cameras.csv`` lists it.

    Attributes
    ----------
    image : str
    lat_deg, lon_deg, h_ellps_m : float
        True camera centre, geodetic.
    local_m : tuple of float
        True camera centre, local X, Y, Z.
    yaw_deg, pitch_deg, roll_deg : float
        True gimbal angles as DJI states them (yaw from true north).
    """

    image: str
    lat_deg: float
    lon_deg: float
    h_ellps_m: float
    local_m: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float


def observe(
    capture: Capture,
    truth: PlaneAnomalyTransform,
    sensors: SensorParams,
    rng: Generator,
    *,
    image_name: str,
    width: int,
    height: int,
    when: datetime,
    takeoff_h_m: float,
    true_range_m: float | None = None,
    image_source: str = "WideCamera",
    focal_length_mm: float | None = None,
) -> tuple[ImageMetadata, TrueCamera]:
    """The DJI metadata an image would carry, and its true record.

    Parameters
    ----------
    capture
        True pose and heading.
    truth
        The true geodetic ↔ local transform.
    sensors
        Noise parameters.
    rng
        Source of the noise.
    image_name, width, height, when, image_source
        File name, size in pixels, capture time, DJI ``ImageSource``.
    takeoff_h_m
        Ellipsoidal height of the take-off point (for ``RelativeAltitude``), metres.
    true_range_m
        True laser range along the optical axis, metres, when the laser fired.
    focal_length_mm
        EXIF ``FocalLength``, millimetres (the zoom camera's setting).
    """
    antenna = antenna_position(capture, sensors.lever_arm_m)
    lat, lon, h = (float(v[0]) for v in truth.inverse(antenna[None, :]))
    rtk_flag: int | None = None
    sigma_h: float | None = None
    sigma_v: float | None = None
    pdop: float | None = None
    if sensors.gnss_mode == "plain":
        t_s = (when - datetime(when.year, when.month, when.day)).total_seconds()
        white = rng.normal(0.0, 1.0, 3) * np.array(
            [sensors.plain_noise_horizontal_m] * 2 + [sensors.plain_noise_vertical_m]
        )
        de, dn, du = (float(v) for v in plain_gnss_bias(sensors, rng, t_s) + white)
        pdop = sensors.plain_pdop
    else:
        fixed = rng.random() >= sensors.rtk_float_fraction
        factor = 1.0 if fixed else sensors.rtk_float_factor
        ppm = sensors.gnss_ppm * 1e-6 * sensors.rtk_base_distance_m
        sigma_h = factor * (sensors.gnss_horizontal_m + ppm)
        sigma_v = factor * (sensors.gnss_vertical_m + ppm)
        de, dn = rng.normal(0.0, 1.0, 2) * sigma_h
        du = rng.normal() * sigma_v
        rtk_flag = RTK_FIXED if fixed else RTK_FLOAT
    lat_m = lat + math.degrees(dn / _EARTH_RADIUS_M)
    lon_m = lon + math.degrees(de / (_EARTH_RADIUS_M * math.cos(math.radians(lat))))
    h_m = h + du

    true_yaw = float(truth.true_azimuth_deg(capture.azimuth_deg, lat, lon))
    true_heading = float(truth.true_azimuth_deg(capture.heading_deg, lat, lon))
    yaw = true_yaw + rng.normal() * sensors.gimbal_yaw_deg
    pitch = capture.pitch_deg + rng.normal() * sensors.gimbal_pitch_roll_deg
    roll = capture.roll_deg + rng.normal() * sensors.gimbal_pitch_roll_deg
    heading = true_heading + rng.normal() * sensors.gimbal_yaw_deg

    lrf: dict[str, float | None] = {}
    if true_range_m is not None:
        distance = true_range_m + rng.normal() * lrf_sigma_m(true_range_m, sensors)
        # the aircraft's own estimate: its position and angles, the lever arm, the range
        est_antenna = truth.forward([lat_m], [lon_m], [h_m])[0]
        est_heading = float(truth.local_azimuth_deg(heading, lat_m, lon_m))
        est_camera = est_antenna + np.asarray(sensors.lever_arm_m) @ body_axes(est_heading)
        est_azimuth = float(truth.local_azimuth_deg(yaw, lat_m, lon_m))
        axis = rotation_from_gimbal(est_azimuth, pitch, roll)[2]
        t_lat, t_lon, t_h = truth.inverse((est_camera + distance * axis)[None, :])
        lrf = {
            "lrf_distance_m": distance,
            "lrf_target_lat_deg": float(t_lat[0]),
            "lrf_target_lon_deg": float(t_lon[0]),
            "lrf_target_abs_alt_m": float(t_h[0]),
        }

    meta = ImageMetadata(
        lat_deg=lat_m,
        lon_deg=lon_m,
        abs_alt_m=h_m,
        rel_alt_m=h_m - takeoff_h_m,
        gimbal_yaw_deg=_wrap(yaw),
        gimbal_pitch_deg=pitch,
        gimbal_roll_deg=roll,
        flight_yaw_deg=_wrap(heading),
        flight_pitch_deg=0.0,
        flight_roll_deg=0.0,
        rtk_flag=rtk_flag,
        rtk_std_lon_m=sigma_h,
        rtk_std_lat_m=sigma_h,
        rtk_std_hgt_m=sigma_v,
        width=width,
        height=height,
        camera_model="ZH20T",
        make="DJI",
        datetime_original=when,
        image_source=image_source,
        focal_length_mm=focal_length_mm,
        gps_status=None if rtk_flag is not None else "Normal",
        gps_measure_mode=None if pdop is None else "3",
        gps_dop=pdop,
        lrf_distance_m=lrf.get("lrf_distance_m"),
        lrf_target_lat_deg=lrf.get("lrf_target_lat_deg"),
        lrf_target_lon_deg=lrf.get("lrf_target_lon_deg"),
        lrf_target_abs_alt_m=lrf.get("lrf_target_abs_alt_m"),
    )
    c = np.asarray(capture.center_m)
    c_lat, c_lon, c_h = (float(v[0]) for v in truth.inverse(c[None, :]))
    yaw_true = _wrap(float(truth.true_azimuth_deg(capture.azimuth_deg, c_lat, c_lon)))
    record = TrueCamera(
        image_name,
        c_lat,
        c_lon,
        c_h,
        (float(c[0]), float(c[1]), float(c[2])),
        yaw_true,
        capture.pitch_deg,
        capture.roll_deg,
    )
    return meta, record


def survey_gcps(
    points_m: FloatArray, truth: PlaneAnomalyTransform, sensors: SensorParams, rng: Generator
) -> tuple[FloatArray, FloatArray]:
    """GCP coordinates as surveyed: local by total station, geodetic by RTK rover.

    Parameters
    ----------
    points_m
        True GCP positions, local, (n, 3) metres.

    Returns
    -------
    local_m : ndarray, shape (n, 3)
        Total-station coordinates (noise ``total_station_*``).
    geodetic : ndarray, shape (n, 3)
        ``lat_deg, lon_deg, h_ellps_m`` from an RTK rover on the target (``gnss_*`` noise).
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    local = pts.copy()
    local[:, :2] += rng.normal(0.0, 1.0, (len(pts), 2)) * sensors.total_station_horizontal_m
    local[:, 2] += rng.normal(0.0, 1.0, len(pts)) * sensors.total_station_vertical_m
    lat, lon, h = truth.inverse(pts)
    ppm = sensors.gnss_ppm * 1e-6 * sensors.rtk_base_distance_m
    noise = rng.normal(0.0, 1.0, (len(pts), 3)) * np.array(
        [sensors.gnss_horizontal_m + ppm, sensors.gnss_horizontal_m + ppm, sensors.gnss_vertical_m + ppm]
    )
    lat = lat + np.degrees(noise[:, 1] / _EARTH_RADIUS_M)
    lon = lon + np.degrees(noise[:, 0] / (_EARTH_RADIUS_M * np.cos(np.radians(lat))))
    return local, np.column_stack([lat, lon, h + noise[:, 2]])


def _wrap(angle_deg: float) -> float:
    """Angle in (-180, 180], as DJI writes yaw."""
    return 180.0 - (180.0 - angle_deg) % 360.0
