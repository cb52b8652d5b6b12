"""Typed, validated parameters: one frozen section per stage of ``params.yaml``.

Everything is checked once, here, at the boundary. An unknown or misspelt key is an
error that names it; so is a value out of range. The core receives these objects and
never reads YAML itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, Self

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from damwatch.camera import h20t_thermal
from damwatch.errors import ConfigError

__all__ = [
    "CompareParams",
    "DemoParams",
    "DetectParams",
    "DetectorDataParams",
    "FenceParams",
    "GcpParams",
    "IngestParams",
    "KFoldParams",
    "LocaliseParams",
    "PairsParams",
    "Params",
    "PeopleParams",
    "PredictParams",
    "RegisterParams",
    "SeepageParams",
    "SensorParams",
    "SettlementParams",
    "SfmParams",
    "SiteParams",
    "SynthParams",
    "ThermalCameraParams",
    "ThermalParams",
    "TransformParams",
    "TrendParams",
    "format_validation_error",
    "load_params",
    "provenance_in",
    "read_yaml",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TransformParams(_Section):
    """``transform:`` — fitting the geodetic → local transformation.

    Attributes
    ----------
    model
        ``four_param`` (Eq. 10 + 11), ``fixed_anomaly`` (Eq. 3) or ``helmert7`` (Eq. 1).
    height_order
        Order of the altitude-anomaly surface for ``four_param``: 0, 1 or 2.
    equal_scales
        Force mx = my (a conformal plane similarity).
    helmert_frame
        Source frame of ``helmert7``: ``ecef`` or ``projected`` (E, N, h).
    loss
        Robust loss of the first pass: ``linear``, ``huber`` or ``soft_l1``.
    f_scale_m
        Residual size, metres, where the robust loss starts to flatten.
    outlier_k
        A control pair is an outlier when its residual, predicted by a fit without it
        and divided by its standard deviation, fails a ``outlier_k``-sigma test
        (vertical; planar with the same false-alarm rate). Outliers are removed one
        at a time, worst first.
    min_sigma_m
        Floor of the robust residual scale, metres, so that exact data flag nothing.
    leave_one_out
        Also refit without each control pair and score it (a sharper check).
    select_height_order
        Choose the anomaly order (``four_param``), at most ``height_order``, by its
        leave-one-out vertical error: the lowest order within 2 % of the best, so that
        a quadratic is kept only where the pairs show curvature (not noise).
    max_condition
        Condition numbers above this mean the points cannot determine the model.
    """

    model: Literal["four_param", "fixed_anomaly", "helmert7"] = "four_param"
    height_order: Literal[0, 1, 2] = 2
    equal_scales: bool = False
    helmert_frame: Literal["ecef", "projected"] = "ecef"
    loss: Literal["linear", "huber", "soft_l1"] = "soft_l1"
    f_scale_m: float = Field(0.05, gt=0)
    outlier_k: float = Field(3.5, gt=1)
    min_sigma_m: float = Field(0.002, gt=0)
    leave_one_out: bool = True
    select_height_order: bool = False
    max_condition: float = Field(1e6, gt=1)

    @model_validator(mode="after")
    def _fixed_anomaly_is_order_zero(self) -> Self:
        if (
            self.model == "fixed_anomaly"
            and "height_order" in self.model_fields_set
            and self.height_order != 0
        ):
            raise ValueError(
                "fixed_anomaly is a single height offset (order 0); drop height_order or set it to 0"
            )
        return self

    @property
    def effective_height_order(self) -> int:
        """The anomaly order the model really uses (0 for ``fixed_anomaly``)."""
        return 0 if self.model == "fixed_anomaly" else self.height_order


class PairsParams(_Section):
    """``synth.pairs:`` — control pairs drawn from a known transform (``synth --mode pairs``).

    Attributes
    ----------
    n_pairs
        Number of control pairs (the paper: 14 crest GCPs).
    n_check
        Number of independent, exact check points.
    noise_planar_m, noise_vertical_m
        Standard deviation of the noise added to local coordinates, metres.
    """

    n_pairs: int = Field(14, ge=3)
    n_check: int = Field(200, ge=0)
    noise_planar_m: float = Field(0.01, ge=0)
    noise_vertical_m: float = Field(0.015, ge=0)


class SiteParams(_Section):
    """``synth.site:`` — where the twin's dam lies and its true geodetic ↔ local relation.

    Attributes
    ----------
    lat_deg, lon_deg
        Crest origin, degrees (default near 29.6°N, 106.5°E: CGCS2000 zone CM 105°E).
    theta_deg
        Rotation of the local axes from the Gauss–Krüger grid, degrees (counter-clockwise).
    mx_ppm, my_ppm
        Scale corrections along local X and Y, ppm. The local frame is metric (what a
        total station measures), so they take out the map's point scale at the site
        (k ≈ 1.00026 1.5° from the central meridian: −260 ppm), give or take the ±30 ppm
        anisotropy of a legacy local datum that the paper's separate scales model.
    anomaly_m
        Altitude anomaly ζ = Z − h at the crest origin, metres (Z local, h ellipsoidal).
    anomaly_tilt_ppm
        Linear slope of ζ along X and Y, mm per km (= ppm).
    anomaly_curvature_per_km2_m
        Quadratic terms of ζ, metres per km², for xy, x² and y².
    anomaly_wave_amplitude_m, anomaly_wave_length_m
        A smooth non-polynomial term (a sinusoid), so that no fitted order is exact.
    """

    lat_deg: float = Field(29.6, ge=-80, le=80)
    lon_deg: float = Field(106.5, ge=-180, le=180)
    theta_deg: float = Field(32.0, ge=-180, le=180)
    mx_ppm: float = Field(-230.0, ge=-2000, le=2000)
    my_ppm: float = Field(-290.0, ge=-2000, le=2000)
    anomaly_m: float = 28.4
    anomaly_tilt_ppm: tuple[float, float] = (30.0, -45.0)
    anomaly_curvature_per_km2_m: tuple[float, float, float] = (0.01, -0.015, 0.02)
    anomaly_wave_amplitude_m: float = Field(0.012, ge=0)
    anomaly_wave_length_m: float = Field(700.0, gt=0)


class SensorParams(_Section):
    """``synth.sensors:`` — noise of the twin's sensors; every σ at 0 gives exact geometry.

    Defaults follow DJI's published specifications: M300 RTK positioning (RTK fixed)
    1 cm + 1 ppm horizontal, 1.5 cm + 1 ppm vertical; H20T gimbal angular vibration
    ±0.01°; H20T laser rangefinder ±(0.2 m + 0.15 % D) over 3–1200 m; and a 1″,
    1 mm + 1.5 ppm total station for the GCPs.

    Attributes
    ----------
    gnss_horizontal_m, gnss_vertical_m
        Constant part of the RTK position σ per horizontal axis and vertical, metres.
    gnss_ppm
        Distance-proportional part, ppm of ``rtk_base_distance_m``.
    rtk_base_distance_m
        Distance to the RTK base or network reference, metres.
    rtk_float_fraction
        Fraction of images whose RTK solution is float (flag 34) with ``rtk_float_factor``
        times the noise; the rest are fixed (flag 50).
    rtk_float_factor
        Noise multiplier of float solutions.
    gimbal_pitch_roll_deg, gimbal_yaw_deg
        σ of the recorded gimbal pitch/roll and yaw (heading), degrees.
    lrf_constant_m, lrf_relative
        The rangefinder's accuracy bound ±(constant + relative · D).
    lrf_bound_sigmas
        How many σ the bound is taken to be (2: the bound holds for ~95 % of shots).
    total_station_horizontal_m, total_station_vertical_m
        σ of the GCPs' surveyed local coordinates, metres.
    lever_arm_m
        Camera centre relative to the RTK antenna reference, in the aircraft body frame
        (x forward, y right, z down), metres; the metadata carry the antenna position.
    gnss_mode
        ``rtk`` (the M300 RTK: the ``gnss_*``/``rtk_*`` noise, RtkFlag and RtkStd tags) or
        ``plain``: the aircraft's own uncorrected GNSS, metre-level, the JPEGs without any
        RTK tag (``GpsStatus="Normal"``) but with EXIF ``GPSDOP``/``GPSMeasureMode``.
    plain_bias_horizontal_m, plain_bias_vertical_m, plain_bias_time_s
        ``plain``: σ per horizontal axis and vertical, metres, and correlation time,
        seconds, of the slowly varying part of the error (a first-order Gauss–Markov
        process: satellite orbit and clock, ionosphere and troposphere residuals of a
        single-frequency code solution change over tens of minutes).
    plain_noise_horizontal_m, plain_noise_vertical_m
        ``plain``: σ of the white part, metres, independent from fix to fix (code noise,
        multipath, the shutter-to-fix timing of a moving aircraft).
    plain_pdop
        ``plain``: the PDOP written as EXIF ``GPSDOP`` (3-D fix); ``null`` writes none, as
        DJI cameras do. Defaults: 1.5 m + 0.3 m horizontal (≈ 3.8 m at 95 %, the SPS
        Performance Standard's 2008 figure of "3 m or better" for well-designed
        receivers, made worse by a moving, consumer-grade antenna) and 3 m + 0.6 m
        vertical, 15 min, PDOP 1.6 (open sky).
    """

    gnss_horizontal_m: float = Field(0.01, ge=0)
    gnss_vertical_m: float = Field(0.015, ge=0)
    gnss_ppm: float = Field(1.0, ge=0)
    rtk_base_distance_m: float = Field(2000.0, ge=0)
    rtk_float_fraction: float = Field(0.0, ge=0, le=1)
    rtk_float_factor: float = Field(20.0, ge=1)
    gimbal_pitch_roll_deg: float = Field(0.02, ge=0)
    gimbal_yaw_deg: float = Field(0.1, ge=0)
    lrf_constant_m: float = Field(0.2, ge=0)
    lrf_relative: float = Field(0.0015, ge=0)
    lrf_bound_sigmas: float = Field(2.0, gt=0)
    total_station_horizontal_m: float = Field(0.002, ge=0)
    total_station_vertical_m: float = Field(0.003, ge=0)
    lever_arm_m: tuple[float, float, float] = (0.10, 0.0, 0.35)
    gnss_mode: Literal["rtk", "plain"] = "rtk"
    plain_bias_horizontal_m: float = Field(1.5, ge=0)
    plain_bias_vertical_m: float = Field(3.0, ge=0)
    plain_bias_time_s: float = Field(900.0, gt=0)
    plain_noise_horizontal_m: float = Field(0.3, ge=0)
    plain_noise_vertical_m: float = Field(0.6, ge=0)
    plain_pdop: float | None = Field(1.6, gt=0, le=50)

    def exact(self) -> SensorParams:
        """The same sensors without any noise (the lever arm stays: it is geometry)."""
        return self.model_copy(update=dict.fromkeys(_NOISE_FIELDS, 0.0))


_NOISE_FIELDS = (
    "gnss_horizontal_m",
    "gnss_vertical_m",
    "gnss_ppm",
    "rtk_float_fraction",
    "gimbal_pitch_roll_deg",
    "gimbal_yaw_deg",
    "lrf_constant_m",
    "lrf_relative",
    "total_station_horizontal_m",
    "total_station_vertical_m",
    "plain_bias_horizontal_m",
    "plain_bias_vertical_m",
    "plain_noise_horizontal_m",
    "plain_noise_vertical_m",
)


class GcpParams(_Section):
    """``synth.gcps:`` — the crest ground control points.

    Attributes
    ----------
    count
        Number of crest targets (the paper: 14).
    marker_size_m
        Side of the printed coded (ArUco) marker, metres, without its white margin;
        ``null`` for the profile's size, large enough to be found in its images (tiny 2.0 m,
        small 1.2 m, full 0.8 m).
    """

    count: int = Field(14, ge=3, le=50)
    marker_size_m: float | None = Field(None, gt=0.1, le=5.0)


class PeopleParams(_Section):
    """``synth.people:`` — pedestrians and look-alike distractors in each epoch.

    Attributes
    ----------
    count
        People per epoch, spread over the crest, both slopes, the toe and the shore.
    distractors
        Posts, bushes and boulders of a person's size per epoch.
    """

    count: int = Field(8, ge=0, le=200)
    distractors: int = Field(6, ge=0, le=200)


class SeepageParams(_Section):
    """``synth.seepage:`` — cold (seeping) patches on the downstream face, cool ground that is
    not seepage, and the summer background the thermal twin draws them on.

    Attributes
    ----------
    delta_k
        Temperature difference of a seepage patch at its centre, kelvin (negative).
    area_m2
        Plan area of a seepage patch in the first epoch it appears, m².
    growth_per_epoch
        Area factor from one epoch to the next of the growing patch (``S01``).
    appear_epoch
        Epoch index (0, 1, …) from which the appearing patch ``S02`` is there.
    vanish_epoch
        Epoch index from which the vanishing patch ``S03`` is gone.
    varied
        Further seepage patches (``S04`` …) in every epoch, of areas drawn log-uniformly in
        ``varied_area_m2`` and ΔT uniformly in ``varied_delta_k``.
    varied_area_m2, varied_delta_k
        Their ranges, m² and kelvin.
    cool_spots
        Cool areas outside the dam (shaded wet ground) that are not seepage.
    damp_hollows
        Damp hollows off the dam (beyond the toe, on the banks): cool, 1.5–3 K, not seepage.
    wet_soil
        Broad wet soil on the downstream face, 0.3–0.8 K cooler with a 3 m soft edge:
        cool, not seepage.
    hours
        Local time of day of each epoch's flight, hours (cycled): solar loading follows it.
    texture_k
        Amplitude of the temperature texture within grass and soil, kelvin.
    shadow_lag
        Share of the solar loading that a cast shadow keeps (ground cools slowly: thermal lag).
    vignetting_k
        Radiometric fall-off at the image corners, kelvin (radial, squared).
    drift_k
        Amplitude of the slow offset drift from frame to frame, kelvin.
    netd_k
        Sensor noise σ, kelvin (the H20T: ≤ 0.05 K).
    """

    delta_k: float = Field(-4.0, lt=0, ge=-20)
    area_m2: float = Field(12.0, gt=0, le=500)
    growth_per_epoch: float = Field(1.3, ge=1.0, le=5.0)
    appear_epoch: int = Field(1, ge=0, le=20)
    vanish_epoch: int = Field(1, ge=1, le=20)
    varied: int = Field(3, ge=0, le=20)
    varied_area_m2: tuple[float, float] = (2.0, 30.0)
    varied_delta_k: tuple[float, float] = (-5.0, -1.5)
    cool_spots: int = Field(2, ge=0, le=10)
    damp_hollows: int = Field(2, ge=0, le=10)
    wet_soil: int = Field(2, ge=0, le=10)
    hours: list[float] = Field(default_factory=lambda: [14.0, 11.0, 15.5], min_length=1)
    texture_k: float = Field(0.6, ge=0.0, le=5.0)
    shadow_lag: float = Field(0.35, ge=0.0, le=1.0)
    vignetting_k: float = Field(0.5, ge=0.0, le=5.0)
    drift_k: float = Field(0.3, ge=0.0, le=5.0)
    netd_k: float = Field(0.05, ge=0.0, le=1.0)


class SettlementParams(_Section):
    """``synth.settlement:`` — the crest settles by a known amount from one epoch on.

    From epoch ``epoch`` (0-based) on, the dam's ground sinks by ``amount_m`` over the crest
    between ``x_from_m`` and ``x_to_m`` (local X), tapering linearly to nothing over
    ``taper_m`` beyond those ends and down both slopes from the crest's edges. The
    scene, its scan and its images all see it; the GCPs keep their surveyed coordinates.

    Attributes
    ----------
    epoch
        First epoch that has settled; ``null``: no settlement.
    amount_m
        Settlement at the crest, metres (positive: down).
    x_from_m, x_to_m
        Stretch of the crest that settles fully, local X, metres.
    taper_m
        Width of the linear taper around it, metres.
    """

    epoch: int | None = Field(None, ge=0, le=20)
    amount_m: float = Field(0.10, ge=-2.0, le=2.0)
    x_from_m: float = -15.0
    x_to_m: float = 15.0
    taper_m: float = Field(5.0, gt=0, le=100)

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.x_to_m <= self.x_from_m:
            raise ValueError(f"x_to_m {self.x_to_m} must exceed x_from_m {self.x_from_m}")
        return self


class SynthParams(_Section):
    """``synth:`` — the digital twin.

    Attributes
    ----------
    seed
        Seed of every random draw; the same seed gives byte-identical output.
    dam
        Dam preset: ``case1`` (height 13 m, crest 75 m) or ``case2`` (21.12 m, 108 m).
    profile
        ``tiny`` (a dozen or two ~800×600 images, for tests), ``small`` or ``full``
        (hundreds of images at camera resolution).
    image_width
        Width of the RGB images, pixels; ``None`` keeps the profile's (tiny 800, small 1600,
        full 4056). The flight plan stays the profile's: ``full`` at 1600 px flies the
        hundreds of images at a sixth of the pixels, for machines that cannot render or
        reconstruct 12 Mpx images.
    epochs
        Number of inspection epochs of the same dam.
    site, sensors, gcps, people, seepage, pairs
        See :class:`SiteParams`, :class:`SensorParams`, :class:`GcpParams`,
        :class:`PeopleParams`, :class:`SeepageParams`, :class:`PairsParams`.
    settlement
        See :class:`SettlementParams`.
    """

    seed: int = 1
    dam: Literal["case1", "case2"] = "case1"
    profile: Literal["tiny", "small", "full"] = "tiny"
    image_width: int | None = Field(None, ge=320, le=8192)
    epochs: int = Field(1, ge=1, le=20)
    site: SiteParams = SiteParams()
    sensors: SensorParams = SensorParams()
    gcps: GcpParams = GcpParams()
    people: PeopleParams = PeopleParams()
    seepage: SeepageParams = SeepageParams()
    pairs: PairsParams = PairsParams()
    settlement: SettlementParams = SettlementParams()


class IngestParams(_Section):
    """``ingest:`` — how the images' metadata are read into camera positions.

    Attributes
    ----------
    lever_arm_m
        Camera centre relative to the RTK antenna reference in the aircraft body frame
        (x forward, y right, z down), metres. DJI records the antenna; the default is the
        twin's M300 RTK + H20T value (10 cm forward, 35 cm below) — measure your own.
    require_rtk_fixed
        Images whose RTK solution is not *fixed* become check pairs, not control pairs.
    """

    lever_arm_m: tuple[float, float, float] = (0.10, 0.0, 0.35)
    require_rtk_fixed: bool = True


class RegisterParams(_Section):
    """``sfm.registration:`` — GCP observations, their triangulation and the registration.

    Attributes
    ----------
    observations
        Where the GCPs' image positions come from: ``detect`` (the coded ArUco targets,
        found automatically), ``odm`` (the epoch's ``gcp_list.txt``) or ``metashape``
        (a ``markers.csv`` of marker projections).
    odm_pixel_origin
        ``pixel_center`` (ODM/OpenSfM: the origin at the centre of the top-left pixel)
        or ``corner``.
    max_gcp_distance_m
        GCPs farther than this from the flight's GNSS positions mean a wrong CRS/zone.
    inlier_px, min_views, min_angle_deg
        Triangulation: reprojection error of an agreeing observation, fewest views, and
        the smallest largest angle between their rays.
    ransac_threshold_m, outlier_k, local_sigma_m
        Registration: RANSAC inlier distance, k-sigma outlier test, and σ of the GCPs'
        total-station coordinates per axis.
    leave_one_out
        Score every control GCP by a registration without it.
    seed
        Seed of the RANSAC samples.
    mode
        ``similarity`` (7 parameters), ``levelled`` (the model keeps the level of its GNSS
        priors, within ``level_sigma_arcsec``) or ``auto``: levelled when the model is in
        the GNSS prior frame and the control GCPs are thin (their plan spread across is
        below ``thin_ratio`` of the spread along), as crest GCPs are.
    level_sigma_arcsec
        A levelled registration's σ of the GNSS level against the dam's vertical, arc
        seconds: the deflection of the vertical (10–20″ in hilly ground) and the block's
        levelling. The tilts become free parameters with this zero-mean prior, so that
        the GCPs fix the tilt they can (along the crest) and the GNSS the one they cannot
        (across it); 0 turns the model about the vertical only.
    thin_ratio
        See ``mode``.
    scale
        ``gcps`` (the similarity's scale from the GCPs), ``gnss`` (keep the model's scale,
        which the RTK priors fix to a few ppm; crest GCPs along 60–100 m fix it to ~100
        ppm only) or ``auto``: ``gnss`` where the registration is levelled.
    """

    observations: Literal["detect", "odm", "metashape"] = "detect"
    odm_pixel_origin: Literal["pixel_center", "corner"] = "pixel_center"
    max_gcp_distance_m: float = Field(5000.0, gt=0)
    inlier_px: float = Field(4.0, gt=0)
    min_views: int = Field(2, ge=2)
    min_angle_deg: float = Field(2.0, ge=0, le=90)
    ransac_threshold_m: float = Field(0.25, gt=0)
    outlier_k: float = Field(3.5, gt=0)
    local_sigma_m: float = Field(0.005, gt=0)
    leave_one_out: bool = True
    seed: int = 0
    mode: Literal["auto", "similarity", "levelled"] = "auto"
    level_sigma_arcsec: float = Field(20.0, ge=0)
    thin_ratio: float = Field(0.25, gt=0, le=1)
    scale: Literal["auto", "gcps", "gnss"] = "auto"


class SfmParams(_Section):
    """``sfm:`` — reconstructing a flight with pycolmap (CPU).

    Attributes
    ----------
    matcher
        ``exhaustive``, ``spatial`` (pairs chosen from the GNSS positions) or ``auto``
        (exhaustive up to ``exhaustive_max_images``, spatial above).
    exhaustive_max_images
        Largest flight matched exhaustively under ``auto``.
    max_num_features
        SIFT features kept per image.
    spatial_max_neighbors, spatial_max_distance_m
        Spatial matching: neighbours per image, and their largest distance, metres.
    use_pose_priors
        Use the GNSS positions: the free reconstruction is aligned to them by a robust
        similarity, then adjusted once more with them as position priors.
    prior_position_std_m
        σ of those priors (east/north, up), metres, for RTK images without RTK σ tags (or
        for every RTK image with ``prior_std_from_rtk: false``).
    prior_std_from_rtk
        Weight each image's prior by its own ``RtkStdLon/Lat/Hgt`` (DJI's RTK σ), so
        that a fixed solution holds the block's shape and a float one hardly counts.
    prior_std_floor_m
        Smallest prior σ (horizontal, vertical), metres: the RTK σ says nothing of the
        antenna-to-camera timing and lever arm, and a zero σ would freeze the camera.
    prior_position_std_plain_gps_m
        σ (per horizontal axis, vertical), metres, of an image positioned without RTK
        (no RTK flag or σ tags, or a single-point/DGNSS/SBAS RtkFlag) that carries no
        EXIF ``GPSHPositioningError`` or ``GPSDOP``: an uncorrected consumer GNSS. The
        GPS SPS Performance Standard (2008, §3.8) bounds the global average at 9 m
        horizontal, 15 m vertical (95 %: 3.7 m and 7.7 m σ); it reports well-designed
        receivers at 3 m and 5 m (95 %: 1.2 m, 2.6 m σ). 2 m and 5 m lie between, the
        vertical worse for DJI's barometer-aided ``AbsoluteAltitude``.
    prior_gps_uere_m
        User-equivalent range error, metres (1σ), that turns EXIF ``GPSDOP`` into a σ:
        ``σ = DOP · UERE`` split over the axes in the proportions of
        ``prior_position_std_plain_gps_m``. 4 m: the single-frequency code error budget,
        dominated by the ionosphere left after the broadcast model.
    prior_check_alpha
        False-alarm rate of the prior check: it warns when more camera centres lie
        outside their prior's 95 % ellipsoid than a binomial with p = 0.05 allows at
        this level.
    refine_focal, refine_principal_point, refine_distortion
        What bundle adjustment may change in the cameras. The distortion is held at the
        intrinsics guess while mapping and refined in the final adjustment.
    num_threads
        Threads for extraction and matching (mapping and the adjustments run on one
        thread: COLMAP's multi-threaded mapper is not repeatable run to run).
    random_seed
        Seed of the mapper's random choices.
    min_registered_fraction
        Fewer registered images than this fraction is an error.
    registration
        See :class:`RegisterParams`.
    """

    matcher: Literal["auto", "exhaustive", "spatial"] = "auto"
    exhaustive_max_images: int = Field(60, ge=2)
    max_num_features: int = Field(8000, ge=100)
    spatial_max_neighbors: int = Field(30, ge=2)
    spatial_max_distance_m: float = Field(250.0, gt=0)
    use_pose_priors: bool = True
    prior_position_std_m: tuple[float, float] = (0.05, 0.10)
    prior_std_from_rtk: bool = True
    prior_std_floor_m: tuple[float, float] = (0.005, 0.008)
    prior_position_std_plain_gps_m: tuple[float, float] = (2.0, 5.0)
    prior_gps_uere_m: float = Field(4.0, gt=0)
    prior_check_alpha: float = Field(0.01, gt=0, lt=1)
    refine_focal: bool = True
    refine_principal_point: bool = False
    refine_distortion: bool = True
    num_threads: int = Field(2, ge=1)
    random_seed: int = 0
    min_registered_fraction: float = Field(0.5, gt=0, le=1)
    registration: RegisterParams = RegisterParams()


class LocaliseParams(_Section):
    """``localise:`` — locating targets from a capture's pose and laser range.

    The σ values are what the localisation *assumes* of the sensors (for the error
    ellipses); the defaults are the DJI M300 RTK + H20T specification, the same figures
    the twin draws its noise from.

    Attributes
    ----------
    gnss_horizontal_m, gnss_vertical_m
        σ of the RTK antenna position, metres, where an image has no (or a zero)
        ``RtkStdLon/Lat/Hgt``.
    gimbal_yaw_deg, gimbal_pitch_roll_deg
        σ of the gimbal angles (and of the aircraft heading, which turns the lever arm), degrees.
    lrf_constant_m, lrf_relative, lrf_bound_sigmas
        The laser rangefinder's accuracy bound ±(a + b·D), taken as ``lrf_bound_sigmas`` σ.
    pixel_sigma_px
        σ of a box's bottom-centre (or centre) pixel, pixels.
    surface_cell_m, surface_fill_distance_m
        Grid cell of the surface model (DEM) made from a point cloud, and how far holes
        are filled from their neighbours, metres.
    near_nadir_deg
        A capture counts as near-nadir (Eq. 13 applies) when its pitch is within this of −90°.
    person_centre_height_m
        Height of a standing person's centre above the feet, metres: the centre point
        where a near-vertical view cannot measure it.
    confidence
        Probability content of the reported error ellipses.
    """

    gnss_horizontal_m: float = Field(0.012, gt=0)
    gnss_vertical_m: float = Field(0.017, gt=0)
    gimbal_yaw_deg: float = Field(0.1, ge=0)
    gimbal_pitch_roll_deg: float = Field(0.02, ge=0)
    lrf_constant_m: float = Field(0.2, ge=0)
    lrf_relative: float = Field(0.0015, ge=0)
    lrf_bound_sigmas: float = Field(2.0, gt=0)
    pixel_sigma_px: float = Field(1.0, ge=0)
    surface_cell_m: float = Field(0.5, gt=0)
    surface_fill_distance_m: float = Field(2.0, ge=0)
    near_nadir_deg: float = Field(10.0, ge=0, le=45)
    person_centre_height_m: float = Field(0.85, ge=0, le=2)
    confidence: float = Field(0.95, gt=0, lt=1)


class FenceParams(_Section):
    """``fence:`` — alerts, dwell records and hotspots of the electronic fence.

    Attributes
    ----------
    kinds
        Target kinds the fence watches.
    dwell_radius_m
        Sightings within this distance (plan) of each other are the same place.
    dwell_min_images
        A place seen in at least this many images of one flight is a dwell record …
    dwell_min_epochs
        … and so is a place seen in at least this many flights.
    hotspot_cell_m
        Cell size of the hotspot map, metres.
    """

    kinds: tuple[str, ...] = ("person",)
    dwell_radius_m: float = Field(2.0, gt=0)
    dwell_min_images: int = Field(3, ge=1)
    dwell_min_epochs: int = Field(2, ge=1)
    hotspot_cell_m: float = Field(5.0, gt=0)


_H20T_THERMAL = h20t_thermal()


class ThermalCameraParams(_Section):
    """``thermal.camera:`` — the thermal camera and its lens beside the wide camera.

    Defaults: the H20T's 640×512 thermal sensor as :func:`damwatch.camera.h20t_thermal`
    defines it (the one definition the twin renders with), at full size; an image of
    another size (the twin's ``tiny`` profile) uses it scaled to that size. The twin always
    renders with those defaults; set these for a real camera that differs (a calibration).

    Attributes
    ----------
    width, height
        Sensor size, pixels.
    fx, fy, cx, cy
        Focal lengths and principal point, pixels (corner convention, as
        :class:`damwatch.camera.Intrinsics`; the H20T's 13.5 mm over 12 µm pixels: 1125).
    k1, k2, p1, p2
        OpenCV radial-tangential distortion of normalised coordinates (dimensionless).
    lens_offset_m
        Thermal lens centre relative to the wide camera's, in the wide camera's frame
        (x right, y down, z forward), metres. The twin's two cameras share one centre
        (0, 0, 0); on a real H20T the lenses sit a few centimetres apart: measure yours.
    lens_rotation_deg
        Rotation from the wide camera's frame to the thermal camera's, as a rotation
        vector (axis × angle) in the wide camera's frame, degrees; (0, 0, 0) for parallel
        axes (the twin). A real boresight misalignment is a fraction of a degree.
    """

    width: int = Field(_H20T_THERMAL.width, ge=16, le=8192)
    height: int = Field(_H20T_THERMAL.height, ge=16, le=8192)
    fx: float = Field(_H20T_THERMAL.fx, gt=0)
    fy: float = Field(_H20T_THERMAL.fy, gt=0)
    cx: float = _H20T_THERMAL.cx
    cy: float = _H20T_THERMAL.cy
    k1: float = _H20T_THERMAL.k1
    k2: float = _H20T_THERMAL.k2
    p1: float = _H20T_THERMAL.p1
    p2: float = _H20T_THERMAL.p2
    lens_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lens_rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _small_offsets(self) -> Self:
        if max(abs(v) for v in self.lens_offset_m) > 1.0:
            raise ValueError(f"lens_offset_m {self.lens_offset_m} is over 1 m; it is a lens spacing, m")
        if float(np.linalg.norm(self.lens_rotation_deg)) > 10.0:
            raise ValueError(
                f"lens_rotation_deg {self.lens_rotation_deg} turns by over 10°; it is a small boresight angle"
            )
        return self


class ThermalParams(_Section):
    """``thermal:`` — reading thermal images and the stated seepage criterion.

    The criterion (:mod:`damwatch.thermal.criterion`): a pixel is cold when it lies below
    the robust local background (median over ``background_window_m`` windows) by more than
    ``dt_min_k`` and by more than ``k_sigma`` local robust σ; cold pixels form regions; a
    region is kept when it is colder than its surrounding ring in at least
    ``enclosure_sectors`` of 8 sectors and covers at least ``min_area_m2`` on the ground.

    Attributes
    ----------
    background_window_m
        Side of the background's median windows on the ground, metres.
    background_passes
        Times the background is computed, each leaving out the previous pass's cold pixels.
    dt_min_k
        Least temperature deficit below the background, kelvin.
    k_sigma
        Least deficit in local robust σ (1.4826 × MAD).
    sigma_floor_k
        Smallest local σ, kelvin (the H20T's NETD is ≤ 0.05 K).
    min_area_m2
        Smallest region on the ground, m².
    ring_gap_m, ring_width_m
        The ring around a region for the enclosure test: from this far outside it, this wide, metres.
    enclosure_sectors
        Sectors (of 8) of the ring that must be warmer than the region by ``dt_min_k``.
    fuse_overlap
        Two regions of one flight are one anomaly when their dam-frame polygons overlap by
        at least this share of the smaller one's area.
    alarm_min_views
        An anomaly on the dam is an ``alarm`` only when this many thermal images found it;
        with fewer it is ``unconfirmed`` (one frame's glint, a wet patch's edge or a
        misregistration cannot fake a second view). 1 alarms on every single view.
    dji_sdk
        The user's own DJI Thermal SDK (``libdirp.so``, or the folder holding it), needed
        for DJI R-JPEGs only; ``null`` falls back to the environment variable
        ``DAMWATCH_DJI_TSDK``. damwatch cannot ship the SDK (DJI's licence).
    override_measurement
        ``false``: a radiometric JPEG is converted with the measurement values its camera
        recorded, and the four below fill in only what a file lacks; ``true``: the four
        below replace the file's own (FLIR and DJI R-JPEG; a TIFF's temperatures are final).
    emissivity
        Emissivity of the surface (wet grass and soil ≈ 0.95), 0.1–1.
    reflected_c
        Reflected apparent temperature, °C (DJI's default 23 °C).
    humidity_pct
        Relative humidity of the air, percent (DJI's default 70 %).
    distance_m
        Distance to the surface, metres (DJI's SDK accepts 1–25 m for the H20T).
    plausible_c
        The physical range of a surface temperature, °C (low, high): an image whose
        pixels lie outside it (more than 1 % of them) is refused as damaged or misread;
        fewer become no-data. The H20T measures −40 … 550 °C (low gain).
    camera
        See :class:`ThermalCameraParams`.
    """

    background_window_m: float = Field(20.0, gt=0.5, le=500.0)
    background_passes: int = Field(2, ge=1, le=5)
    dt_min_k: float = Field(1.0, gt=0.0, le=20.0)
    k_sigma: float = Field(4.0, gt=0.0, le=20.0)
    sigma_floor_k: float = Field(0.05, ge=0.0, le=5.0)
    min_area_m2: float = Field(1.0, ge=0.0, le=1000.0)
    ring_gap_m: float = Field(0.5, ge=0.0, le=50.0)
    ring_width_m: float = Field(2.0, gt=0.0, le=50.0)
    enclosure_sectors: int = Field(6, ge=0, le=8)
    fuse_overlap: float = Field(0.2, gt=0.0, le=1.0)
    alarm_min_views: int = Field(2, ge=1, le=20)
    dji_sdk: str | None = None
    override_measurement: bool = False
    emissivity: float = Field(0.95, ge=0.1, le=1.0)
    reflected_c: float = Field(23.0, ge=-40.0, le=500.0)
    humidity_pct: float = Field(70.0, ge=0.0, le=100.0)
    distance_m: float = Field(25.0, gt=0.0, le=2000.0)
    plausible_c: tuple[float, float] = (-60.0, 500.0)
    camera: ThermalCameraParams = ThermalCameraParams()

    @model_validator(mode="after")
    def _plausible_range(self) -> ThermalParams:
        lo, hi = self.plausible_c
        if not (-273.15 < lo < hi <= 3000.0):
            raise ValueError(
                f"plausible_c {list(self.plausible_c)}: give [low, high] °C with −273.15 < low < high"
            )
        return self


class CompareParams(_Section):
    """``compare:`` — a cloud against a laser scan, and one epoch against another
    (:mod:`damwatch.compare`).

    Attributes
    ----------
    max_frame_offset_m
        Two clouds whose centroids lie farther apart than this, metres, are in different
        frames: an error.
    crop
        Keep only the points inside the dam's footprint (``dam.yaml``) grown by
        ``crop_margin_m``; ``--no-crop`` turns it off.
    crop_margin_m
        How far around the footprint points are kept (the ``surroundings``), metres.
    voxel_m
        Thin each cloud to one point per cube of this side while reading, metres;
        ``null`` keeps every point.
    sor_k, sor_std_ratio
        Statistical outlier removal: the mean distance to the ``sor_k`` nearest
        neighbours beyond the cloud's mean + ``sor_std_ratio`` σ; ``sor_k`` 0 turns it off.
    vegetation
        ``height`` (points above a fitted ground), ``colour`` (excess green) or ``none``.
    vegetation_max_height_m
        ``height``: points more than this above the ground are vegetation, metres.
    vegetation_cell_m, ground_percentile
        ``height``: the ground's DEM cell, metres, and the percentile of a cell's heights
        taken as ground (low: under grass and shrubs).
    excess_green_min
        ``colour``: points with ``(2G − R − B) / (R + G + B)`` above this are vegetation.
    normal_k
        Neighbours of the local plane that gives the scan's normal for the signed distance.
    m3c2
        Compute M3C2 (py4dgeo) in a cloud-to-scan comparison (always in an epoch change).
    core_spacing_m
        M3C2 core points: the compared cloud thinned to one per cube of this side, metres.
    normal_radii_m
        M3C2 normal radii, metres; several: py4dgeo picks the most planar scale per core point.
    cylinder_radius_m, max_distance_m
        M3C2 projection cylinder: radius and half-length, metres.
    registration_error_m
        Registration error added to M3C2's level of detection, metres (cloud to scan: 0;
        epoch to epoch: the two epochs' registration uncertainty).
    robust
        M3C2 with median and inter-quartile spread instead of mean and σ.
    min_points
        M3C2: core points with fewer points of either cloud in the cylinder get no distance.
    icp
        Also align the cloud to the scan by ICP and report the comparison after it
        separately (the comparison judges the transformation, so off by default).
    icp_max_distance_m
        ICP correspondence distance, metres.
    histogram_limit_m
        Histograms and the PLY's colours run from −limit to +limit, metres.
    change_cell_m
        Epoch change: cells of the significant-change map, metres.
    change_min_area_m2
        Epoch change: significant areas smaller than this are not reported, m².
    change_min_share
        Epoch change: a cell is significant when this share of its core points is.
    """

    max_frame_offset_m: float = Field(250.0, gt=0)
    crop: bool = True
    crop_margin_m: float = Field(5.0, ge=0)
    voxel_m: float | None = Field(None, gt=0)
    sor_k: int = Field(8, ge=0, le=100)
    sor_std_ratio: float = Field(3.0, gt=0)
    vegetation: Literal["height", "colour", "none"] = "height"
    vegetation_max_height_m: float = Field(0.5, gt=0)
    vegetation_cell_m: float = Field(1.0, gt=0)
    ground_percentile: float = Field(10.0, ge=0, le=100)
    excess_green_min: float = Field(0.1, ge=-1, le=1)
    normal_k: int = Field(12, ge=3, le=200)
    m3c2: bool = True
    core_spacing_m: float = Field(0.5, gt=0)
    normal_radii_m: tuple[float, ...] = Field((0.5, 1.0, 2.0), min_length=1)
    cylinder_radius_m: float = Field(0.5, gt=0)
    max_distance_m: float = Field(1.0, gt=0)
    registration_error_m: float = Field(0.0, ge=0)
    robust: bool = True
    min_points: int = Field(5, ge=1)
    icp: bool = False
    icp_max_distance_m: float = Field(0.5, gt=0)
    histogram_limit_m: float = Field(0.5, gt=0)
    change_cell_m: float = Field(1.0, gt=0)
    change_min_area_m2: float = Field(5.0, ge=0)
    change_min_share: float = Field(0.5, gt=0, le=1)


class TrendParams(_Section):
    """``trend:`` — seepage anomalies followed across epochs (:mod:`damwatch.trend.series`).

    Attributes
    ----------
    match_overlap
        An anomaly continues a track when their plan outlines overlap by at least this
        share of the smaller one's area …
    match_distance_m
        … or when their centroids are this close, metres.
    change_sigmas
        Growing / shrinking: the area changed by more than this many σ …
    min_relative_change
        … and by more than this share of the earlier area.
    area_floor_rel
        Relative σ of one epoch's area that its views cannot show (soft edge, pixel grid).
    """

    match_overlap: float = Field(0.2, gt=0.0, le=1.0)
    match_distance_m: float = Field(3.0, ge=0.0, le=100.0)
    change_sigmas: float = Field(2.0, gt=0.0, le=10.0)
    min_relative_change: float = Field(0.15, ge=0.0, le=10.0)
    area_floor_rel: float = Field(0.05, ge=0.0, le=1.0)


class DetectorDataParams(_Section):
    """``detect.data:`` — the twin's detector dataset (DVC stage ``detector_data``).

    Attributes
    ----------
    images, seed
        Training images (K-fold splits them) and the seed they are drawn from.
    val_images, val_seed
        Images scored after every training epoch (the validation curve), from a seed of
        their own; they choose nothing (the last epoch's weights are kept).
    test_images, test_seed
        The held-out test set, from a seed no training or validation image uses.
    dam
        The preset most images show (``case1``, ``case2`` or ``all``).
    """

    images: int = Field(1600, ge=2, le=100000)
    seed: int = Field(2024, ge=0)
    val_images: int = Field(150, ge=1, le=100000)
    val_seed: int = Field(77, ge=0)
    test_images: int = Field(250, ge=1, le=100000)
    test_seed: int = Field(9156, ge=0)
    dam: Literal["case1", "case2", "all"] = "all"

    @model_validator(mode="after")
    def _seeds_differ(self) -> Self:
        if len({self.seed, self.val_seed, self.test_seed}) < 3:
            raise ValueError("seed, val_seed and test_seed must differ (validation and test images unseen)")
        return self


class KFoldParams(_Section):
    """``detect.kfold:`` — K-fold cross-validation (the paper: k = 5).

    Attributes
    ----------
    k
        Folds (the paper: 5); images of one source scene always share a fold.
    seed
        Of the order in which equal-sized scenes are dealt to folds.
    epochs
        Each fold model's epochs, in one schedule; the folds use nothing of the shipped
        model's length (``detect.epochs``, ``detect.extended_from_epochs``). Fewer than the
        shipped model's cost k times less: a cheaper estimate of the spread, of a shorter
        recipe.
    """

    k: int = Field(5, ge=2, le=20)
    seed: int = Field(0, ge=0)
    epochs: int = Field(2, ge=1, le=1000)


class PredictParams(_Section):
    """``detect.predict:`` — running the detector on a flight's images.

    Attributes
    ----------
    weights
        The model: a ``.safetensors`` file with its JSON sidecar; a relative path is
        looked up from the working folder, then from damwatch's own folder (the shipped
        ``data/models/detector.safetensors``).
    conf_thres, iou_thres, max_det
        Score threshold, NMS IoU and the most detections, per tile (or image).
    min_score
        Score a detection needs to be reported, after the tiles are merged: the shipped
        model's operating point, its score of best F1 on the held-out validation set
        (0.375, ``damwatch detect evaluate --data data/detector/val``); a model trained
        anew should have its own chosen the same way. Below ``conf_thres`` it changes
        nothing.
    sliced
        Cut full frames into overlapping tiles of ``tile`` px (tiny people stay as many
        pixels as the model was trained on); ``false``: the whole image letterboxed to the
        model's input size.
    tile
        Tile side, px; ``null``: the model's input size.
    overlap
        Share of a tile that overlaps its neighbour.
    full_frame
        Add a pass over the whole letterboxed frame to the tiles (large people).
    zone_tiles_only
        In an inspection (where the capture's pose and a surface model are known), search
        only the tiles that can show someone in a fence zone
        (:mod:`damwatch.detect.zones`); ``false``: every tile.
    max_gsd_m
        In the detect flow, search only frames whose ground sampling distance at the
        centre (:func:`damwatch.detect.gsd.frame_gsd_m`) is at most this, metres a pixel
        (0.06: a person's half-metre shoulders at least 8 px); coarser ones are counted and
        named, not searched; ``null``: every frame.
    backend
        ``torch``, or ``onnxruntime``: the weights exported to ONNX once (checked against
        torch by :func:`damwatch.detect.export.export_onnx`, kept in the user's cache
        folder by the weights' hash) and run by ONNX Runtime, faster on a CPU; tiles at
        the model's input size only.
    """

    weights: str = "data/models/detector.safetensors"
    conf_thres: float = Field(0.25, ge=0.0, le=1.0)
    iou_thres: float = Field(0.7, gt=0.0, le=1.0)
    max_det: int = Field(300, ge=1, le=10000)
    min_score: float = Field(0.37, ge=0.0, le=1.0)
    sliced: bool = True
    tile: int | None = Field(None, ge=32, le=4096)
    overlap: float = Field(0.2, ge=0.0, lt=1.0)
    full_frame: bool = False
    zone_tiles_only: bool = True
    max_gsd_m: float | None = Field(0.06, gt=0.0)
    backend: Literal["torch", "onnxruntime"] = "torch"


class DetectParams(_Section):
    """``detect:`` — the pedestrian detector (issue 12): model and training.

    Attributes
    ----------
    variant
        ``yolov8``, ``yolov8-p2`` (an extra stride-4 head) or ``dam`` (the paper's:
        ConvNeXt V2 + ODConv + P2).
    scale
        ``n`` or ``s`` (Ultralytics' depth/width multiples).
    box_loss
        ``ciou`` or ``wiou3`` (Wise-IoU v3, the paper's).
    imgsz
        Training input side, pixels, a multiple of 32 (the paper: 960).
    epochs, batch
        Training length and images per step (the paper: 200 epochs at 960 px on a GPU).
    extended_from_epochs
        A schedule lengthened after it ran: a finished run of this many epochs (its rate
        decayed over them to ``lr0 · lrf``) trains on to ``epochs``, the rate restarting where
        a schedule of ``epochs`` is at that epoch (a warm restart; its checkpoint is kept, so
        a lengthened model trains only the new epochs). ``null``: one schedule of ``epochs``,
        which is also what ``epochs`` given without this means. The shipped model: 20
        epochs lengthened to 32.
    lr0, lrf
        SGD learning rate, and the share of it reached at the last epoch (linear decay: the
        last epoch's rate is ``lr0 · lrf``; the paper: ``lr0`` 0.01, weight decay 0.0005).
    momentum, weight_decay
        SGD's (weight decay on conv/linear weights only, not on biases or norms).
    warmup_epochs
        Epochs (may be fractional) of linear warm-up from ``warmup_bias_lr`` (biases),
        0 (other weights) and ``warmup_momentum``.
    warmup_bias_lr, warmup_momentum
        Where the warm-up starts.
    ema_decay, ema_tau
        Exponential moving average of the weights: decay ``ema_decay · (1 − exp(−u/τ))``
        after ``u`` updates.
    box_gain, cls_gain, dfl_gain
        Loss weights λ.
    wiou_momentum
        Of Wise-IoU's running mean of the IoU loss; ``null``: the paper's rule
        ``1 − 0.05^(1/(epochs · batches per epoch))``, so that the start value keeps a
        weight of 5 % at the end of the run.
    augment
        Augment the training images (``damwatch.detect.augment``); the draws of image
        ``i`` in epoch ``e`` come from ``(seed, e, i)``.
    mosaic, fliplr
        Probabilities of a four-image mosaic and of a left–right flip.
    aug_scale, aug_translate
        Random scale ``1 ± aug_scale`` and shift ``± aug_translate · imgsz``.
    hsv_h, hsv_s, hsv_v
        Gains of the hue, saturation and value jitter.
    seed
        Of the weight initialisation and the batch order.
    data, kfold, predict
        The detector dataset, the cross-validation and inference
        (:class:`DetectorDataParams`, :class:`KFoldParams`, :class:`PredictParams`).
    """

    variant: Literal["yolov8", "yolov8-p2", "dam"] = "yolov8"
    scale: Literal["n", "s"] = "n"
    box_loss: Literal["ciou", "wiou3"] = "wiou3"
    imgsz: int = Field(320, ge=32, le=4096, multiple_of=32)
    epochs: int = Field(32, ge=1, le=1000)
    extended_from_epochs: int | None = Field(20, ge=1, le=1000)
    batch: int = Field(16, ge=1, le=512)
    lr0: float = Field(0.01, gt=0, le=1)
    lrf: float = Field(0.01, gt=0, le=1)
    momentum: float = Field(0.937, ge=0, lt=1)
    weight_decay: float = Field(0.0005, ge=0, le=0.1)
    warmup_epochs: float = Field(1.0, ge=0)
    warmup_bias_lr: float = Field(0.1, ge=0, le=1)
    warmup_momentum: float = Field(0.8, ge=0, lt=1)
    ema_decay: float = Field(0.9999, ge=0, lt=1)
    ema_tau: float = Field(2000.0, gt=0)
    box_gain: float = Field(7.5, ge=0)
    cls_gain: float = Field(0.5, ge=0)
    dfl_gain: float = Field(1.5, ge=0)
    wiou_momentum: float | None = Field(None, gt=0, le=1)
    augment: bool = True
    mosaic: float = Field(1.0, ge=0, le=1)
    fliplr: float = Field(0.5, ge=0, le=1)
    aug_scale: float = Field(0.5, ge=0, lt=1)
    aug_translate: float = Field(0.1, ge=0, le=0.5)
    hsv_h: float = Field(0.015, ge=0, le=0.5)
    hsv_s: float = Field(0.7, ge=0, le=1)
    hsv_v: float = Field(0.4, ge=0, le=1)
    seed: int = 0
    data: DetectorDataParams = DetectorDataParams()
    kfold: KFoldParams = KFoldParams()
    predict: PredictParams = PredictParams()

    TRAINING_FIELDS: ClassVar[tuple[str, ...]] = ()  # filled below: what decides the weights
    LENGTH_FIELDS: ClassVar[tuple[str, ...]] = ("epochs", "extended_from_epochs")
    """The shipped model's schedule length: a fold's is ``kfold.epochs`` instead."""

    @model_validator(mode="before")
    @classmethod
    def _epochs_alone_are_one_schedule(cls, data: Any) -> Any:
        if isinstance(data, dict) and "epochs" in data and "extended_from_epochs" not in data:
            return {**data, "extended_from_epochs": None}
        return data

    @model_validator(mode="after")
    def _extension_is_shorter(self) -> Self:
        if self.extended_from_epochs is not None and self.extended_from_epochs >= self.epochs:
            raise ValueError(
                f"extended_from_epochs ({self.extended_from_epochs}) must be fewer than epochs "
                f"({self.epochs}): it is the finished run that the schedule lengthens"
            )
        return self

    def kfold_training(self) -> dict[str, Any]:
        """The fold models' training values: :meth:`training` with one schedule of
        ``kfold.epochs`` (nothing of the shipped model's length)."""
        kept = set(self.TRAINING_FIELDS) - set(self.LENGTH_FIELDS)
        return self.model_dump(mode="json", include=kept) | {"epochs": self.kfold.epochs}

    def training(self) -> dict[str, Any]:
        """The values that decide the trained weights (not the data, folds or inference)."""
        return self.model_dump(mode="json", include=set(self.TRAINING_FIELDS))


DetectParams.TRAINING_FIELDS = tuple(
    n for n in DetectParams.model_fields if n not in ("data", "kfold", "predict")
)


class DemoParams(_Section):
    """``demo:`` — ``damwatch demo``: the main job, run on the digital twin.

    Attributes
    ----------
    flights
        Flights (epochs) of the demo's twin, a month apart, so that the seepage trend and
        the epoch-to-epoch comparison have something to follow; the twin is otherwise
        ``synth``'s (whose ``epochs`` is what ``damwatch synth`` writes).
    """

    flights: int = Field(3, ge=1, le=20)


class Params(_Section):
    """All of ``params.yaml``; every section has defaults."""

    synth: SynthParams = SynthParams()
    ingest: IngestParams = IngestParams()
    sfm: SfmParams = SfmParams()
    transform: TransformParams = TransformParams()
    localise: LocaliseParams = LocaliseParams()
    fence: FenceParams = FenceParams()
    thermal: ThermalParams = ThermalParams()
    trend: TrendParams = TrendParams()
    compare: CompareParams = CompareParams()
    detect: DetectParams = DetectParams()
    demo: DemoParams = DemoParams()

    _source: str | None = PrivateAttr(default=None)

    @property
    def source(self) -> str | None:
        """The file these values were read from, as it was named (``None``: the built-in defaults).

        Not resolved: ``params.yaml`` run from the repository stays ``params.yaml``, so
        that the outputs that record it (``dvc repro``'s among them) are the same on
        every clone.
        """
        return self._source

    def provenance(self) -> dict[str, Any]:
        """What an output JSON records of the run's settings: the file and every value."""
        return {"params_file": self._source, "params": self.model_dump(mode="json")}


def provenance_in(doc: Mapping[str, Any]) -> dict[str, Any]:
    """The run's settings an output JSON recorded (:meth:`Params.provenance`'s keys), where it did."""
    return {k: doc[k] for k in ("params_file", "params") if k in doc}


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line per problem: ``source: key.path: message``."""
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        else:
            msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"{source}: {loc}: {msg}")
    return "; ".join(lines)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping with ``yaml.safe_load``.

    Raises
    ------
    ConfigError
        If the file is missing, is not YAML or is not a mapping.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f", line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    return data


def load_params(path: str | Path | None) -> Params:
    """Load and validate ``params.yaml``; ``None`` gives the defaults.

    Raises
    ------
    ConfigError
        Naming the file and the key of every unknown key or bad value.
    """
    if path is None:
        return Params()
    data = read_yaml(path)
    try:
        params = Params.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, str(path))) from None
    params._source = str(path)
    return params
