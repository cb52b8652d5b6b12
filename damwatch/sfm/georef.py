"""From a reconstruction to the dam's frame: priors, GCP registration, control pairs.

:func:`sfm_inputs` turns the cameras table into the reconstruction's inputs: each image
with its intrinsics guess and its GNSS prior (antenna + lever arm, projected onto the
dam's plane with ellipsoidal height, minus a round offset). :func:`georeference` then
triangulates the GCPs, registers the model to the local system, and builds the
UAV-coordinate-based control pairs (every registered camera) and the
GCP-coordinate-based ones (the GCPs whose WGS-84 coordinates are known). Without GCPs
the model stays aligned to the GNSS positions alone, and no pairs are made.

Each prior's σ follows what the image carries (:func:`prior_sigma`): an RTK image its
``RtkStd`` tags or ``sfm.prior_position_std_m`` (centimetres), an image without RTK its
EXIF ``GPSHPositioningError`` or ``GPSDOP``, or ``sfm.prior_position_std_plain_gps_m``
(metres). :func:`check_priors` then says whether the reconstruction's camera centres and
their priors agree within those σ: without GCPs it is the only measure of quality there is.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import binom, chi2

from damwatch.camera import Intrinsics, h20t_thermal, h20t_wide
from damwatch.errors import DegenerateGeometryError
from damwatch.ingest.cameras import CameraTable
from damwatch.ingest.dji import RTK_FIXED, RTK_FLOAT, ImageMetadata
from damwatch.params import IngestParams, RegisterParams, SfmParams
from damwatch.projection import Projection
from damwatch.sfm.gcps import GcpObservation, GroundControl
from damwatch.sfm.model import SfmModel
from damwatch.sfm.pairs import camera_geodetic, control_pairs
from damwatch.sfm.reconstruct import ImageInput
from damwatch.sfm.register import (
    RegisterOptions,
    Registration,
    TriangulatedGcp,
    TriangulationOptions,
    level_tilt_rad,
    register,
    triangulate_gcps,
)
from damwatch.transform.pairs import ControlPairs

__all__ = [
    "PRIOR_SOURCES",
    "RTK_SOLUTIONS",
    "Georeference",
    "PriorCheck",
    "PriorSigma",
    "camera_guess",
    "check_priors",
    "gcp_pairs",
    "georeference",
    "gnss_priors",
    "prior_sigma",
    "prior_std",
    "registration_fixed_scale",
    "registration_levelled",
    "sfm_inputs",
]

FloatArray = NDArray[np.float64]

RTK_SOLUTIONS = frozenset({32, 33, RTK_FLOAT, 48, 49, RTK_FIXED})
"""RtkFlag values of an RTK (carrier-phase) solution: float (32–34) and fixed (48–50)."""

PRIOR_SOURCES = ("rtk_std", "rtk_default", "gps_h_error", "gps_dop", "plain_gps_default", "gps_void")
"""Where :func:`prior_sigma` takes an image's σ from, in the order it looks."""

_P_OUTSIDE = 0.05  # the check counts centres outside their prior's 95 % ellipsoid
_CHI2_95_3DOF = float(chi2.ppf(1.0 - _P_OUTSIDE, 3))
_WORST_NAMED = 3


def camera_guess(source: str | None, width: int, height: int) -> Intrinsics:
    """Intrinsics to start bundle adjustment from, by the image's DJI source and size.

    Thermal images get the H20T thermal calibration; every other image the H20T wide
    camera's (a 24-mm-equivalent lens), scaled to the image: SfM refines the focal length
    and distortion.
    """
    base = h20t_thermal() if source == "InfraredCamera" else h20t_wide()
    return base.scaled(width, height)


def prior_std(meta: ImageMetadata, sfm: SfmParams) -> tuple[float, float] | None:
    """An image's GNSS prior σ (horizontal, vertical), metres, from its RTK σ tags.

    ``None`` (the flight's ``prior_position_std_m``) where ``prior_std_from_rtk`` is off
    or the image lacks ``RtkStdLon/Lat/Hgt``; never below ``prior_std_floor_m`` (so a
    zero σ, as the zero-noise twin writes, is the floor).
    """
    horizontal = [s for s in (meta.rtk_std_lon_m, meta.rtk_std_lat_m) if s is not None and s >= 0]
    if not sfm.prior_std_from_rtk or len(horizontal) < 2 or meta.rtk_std_hgt_m is None:
        return None
    sh = math.sqrt((horizontal[0] ** 2 + horizontal[1] ** 2) / 2)
    return max(sh, sfm.prior_std_floor_m[0]), max(meta.rtk_std_hgt_m, sfm.prior_std_floor_m[1])


@dataclass(frozen=True)
class PriorSigma:
    """The σ of one image's GNSS prior and where it came from.

    Attributes
    ----------
    horizontal_m, vertical_m
        σ per horizontal axis (east, north) and vertical, metres; infinite for a void fix.
    source
        One of :data:`PRIOR_SOURCES` (see :func:`prior_sigma`).
    """

    horizontal_m: float
    vertical_m: float
    source: str

    @property
    def std_m(self) -> tuple[float, float]:
        """``(horizontal_m, vertical_m)``."""
        return self.horizontal_m, self.vertical_m


def prior_sigma(meta: ImageMetadata, sfm: SfmParams) -> PriorSigma:
    """An image's GNSS prior σ from what its metadata say of its positioning.

    In this order:

    1. ``rtk_std`` — the image's ``RtkStdLon/Lat/Hgt`` (:func:`prior_std`, floored) where
       ``prior_std_from_rtk`` is on; for a RtkFlag that is no RTK solution (single point,
       none …) only if every σ is positive (a zero σ of such a fix means "unknown").
    2. ``rtk_default`` — an RTK image (RtkFlag float or fixed, :data:`RTK_SOLUTIONS`; or no
       flag but ``RtkStd`` tags or ``GpsStatus="RTK"``) without usable σ tags:
       ``prior_position_std_m``. RTK images are weighted exactly as before plain-GPS
       flights were handled.
    3. ``gps_void`` — an image without RTK whose EXIF ``GPSStatus`` is ``V`` (void): an
       infinite σ (the image gets no prior).
    4. ``gps_h_error`` — EXIF ``GPSHPositioningError`` > 0, taken as the σ per horizontal
       axis (the Exif standard names no statistic; a radial figure taken per axis errs on
       the safe side); the vertical in the proportion of ``prior_position_std_plain_gps_m``.
    5. ``gps_dop`` — EXIF ``GPSDOP`` > 0: ``DOP · prior_gps_uere_m`` is the 2-D error of an
       HDOP (``GPSMeasureMode`` 2) or the 3-D error of a PDOP (mode 3 or none given),
       shared over the axes as ``prior_position_std_plain_gps_m`` shares it.
    6. ``plain_gps_default`` — ``prior_position_std_plain_gps_m``: metres, an uncorrected
       consumer GNSS.

    Every finite σ is at least ``prior_std_floor_m``.

    Parameters
    ----------
    meta
        The image's metadata.
    sfm
        The ``sfm`` section.

    Returns
    -------
    PriorSigma
        σ per horizontal axis and vertical, metres, and its source.
    """
    tags = (meta.rtk_std_lon_m, meta.rtk_std_lat_m, meta.rtk_std_hgt_m)
    tagged = all(t is not None for t in tags)
    flag = meta.rtk_flag
    rtk = flag in RTK_SOLUTIONS or (flag is None and (tagged or meta.gps_status == "RTK"))
    from_tags = prior_std(meta, sfm)
    if from_tags is not None and (rtk or all(t is not None and t > 0 for t in tags)):
        return PriorSigma(*from_tags, "rtk_std")
    if rtk:
        return PriorSigma(*sfm.prior_position_std_m, "rtk_default")
    if meta.exif_gps_status == "V":
        return PriorSigma(math.inf, math.inf, "gps_void")
    default_h, default_v = sfm.prior_position_std_plain_gps_m
    ratio = default_v / default_h  # vertical over horizontal, as the defaults have it
    floor_h, floor_v = sfm.prior_std_floor_m
    if meta.gps_h_error_m is not None and meta.gps_h_error_m > 0:
        sh = meta.gps_h_error_m
        return PriorSigma(max(sh, floor_h), max(ratio * sh, floor_v), "gps_h_error")
    if meta.gps_dop is not None and meta.gps_dop > 0:
        error = meta.gps_dop * sfm.prior_gps_uere_m
        # HDOP: σE² + σN² = error²; PDOP: σE² + σN² + σU² = error², with σU = ratio · σE
        sh = error / math.sqrt(2.0 if meta.gps_measure_mode == "2" else 2.0 + ratio * ratio)
        return PriorSigma(max(sh, floor_h), max(ratio * sh, floor_v), "gps_dop")
    return PriorSigma(max(default_h, floor_h), max(default_v, floor_v), "plain_gps_default")


def _projected_priors(
    table: CameraTable, projection: Projection, ingest: IngestParams
) -> tuple[list[FloatArray | None], FloatArray, FloatArray]:
    """Each record's camera centre ``(E, N, h)`` (``None`` without a position), the round
    offset and the per-axis scale of the prior frame (see :func:`sfm_inputs`)."""
    priors: list[FloatArray | None] = []
    for r in table.records:
        m = r.meta
        heading = m.flight_yaw_deg if m.flight_yaw_deg is not None else (m.gimbal_yaw_deg or 0.0)
        if m.lat_deg is None or m.lon_deg is None or m.abs_alt_m is None:
            priors.append(None)
            continue
        lever = ingest.lever_arm_m
        lat, lon, h = camera_geodetic(projection, m.lat_deg, m.lon_deg, m.abs_alt_m, heading, lever)
        e, n = projection.forward([lat], [lon])
        priors.append(np.array([e[0], n[0], h]))
    known = np.array([p for p in priors if p is not None]).reshape(-1, 3)
    offset = np.floor(known.mean(axis=0) / 100.0) * 100.0 if len(known) else np.zeros(3)
    scale = np.ones(3)
    if len(known):
        lat0, lon0 = projection.inverse([known[:, 0].mean()], [known[:, 1].mean()])
        k = float(projection.scale_factor(lat0, lon0)[0])
        scale = np.array([1.0 / k, 1.0 / k, 1.0])
    return priors, offset, scale


def gnss_priors(
    table: CameraTable,
    projection: Projection,
    ingest: IngestParams,
    sfm: SfmParams,
    offset_m: FloatArray | None = None,
) -> dict[str, tuple[FloatArray, PriorSigma]]:
    """Every image's GNSS prior in the ``prior`` frame and its σ, by file name.

    Parameters
    ----------
    offset_m
        ``(E0, N0, h0)`` of the prior frame, metres, shape (3,); the reconstruction's
        ``offset_m`` (default: the round offset :func:`sfm_inputs` takes).

    Returns
    -------
    dict
        File name → (camera centre in the prior frame, shape (3,), metres; its σ), for
        each image with a position, void fixes included.
    """
    priors, offset, scale = _projected_priors(table, projection, ingest)
    if offset_m is not None:
        offset = np.asarray(offset_m, dtype=np.float64).reshape(3)
    return {
        r.path.name: ((p - offset) * scale, prior_sigma(r.meta, sfm))
        for r, p in zip(table.records, priors, strict=True)
        if p is not None
    }


def sfm_inputs(
    table: CameraTable,
    folder: Path,
    projection: Projection,
    ingest: IngestParams,
    sfm: SfmParams | None = None,
) -> tuple[list[ImageInput], FloatArray]:
    """Images with intrinsics guesses and GNSS priors in the ``prior`` frame.

    The prior frame is ``((E − E0) / k, (N − N0) / k, h − h0)``: the projected camera
    centres with the map's point scale ``k`` at the flight taken out, so that the frame
    is metric alike in plan and height (``k − 1`` reaches 2.6e-4 1.5° from the central
    meridian: 1.6 cm over 60 m of height, otherwise, for a similarity to swallow).

    With ``sfm``, each prior carries the σ of :func:`prior_sigma` (an RTK image without
    σ tags keeps ``None``, which :func:`~damwatch.sfm.reconstruct.reconstruct` reads as
    ``sfm.prior_position_std_m``; an image whose GPS fix is void gets no prior). Without
    ``sfm`` every prior gets the reconstruction's ``prior_position_std_m``.

    Returns
    -------
    images, offset_m
        The inputs, and the ``(E0, N0, h0)`` (whole hundreds of metres) subtracted.
    """
    priors, offset, scale = _projected_priors(table, projection, ingest)
    images = []
    for r, p in zip(table.records, priors, strict=True):
        sigma = None if sfm is None else prior_sigma(r.meta, sfm)
        usable = p is not None and (sigma is None or math.isfinite(sigma.horizontal_m))
        images.append(
            ImageInput(
                folder / r.path.name,
                camera_guess(r.meta.image_source, r.meta.width or 1, r.meta.height or 1),
                (p - offset) * scale if usable and p is not None else None,
                None if sigma is None or sigma.source == "rtk_default" or not usable else sigma.std_m,
            )
        )
    return images, offset


@dataclass(frozen=True)
class PriorCheck:
    """How the reconstruction's camera centres sit against their GNSS priors.

    The centres are those of the model in the ``prior`` frame, after the alignment to the
    priors and the prior-weighted adjustment (:mod:`damwatch.sfm.reconstruct`); each is
    measured by its prior's σ: ``q² = (dE² + dN²) / σh² + dU² / σv²``, χ² with 3 degrees
    of freedom where the σ are right. A common offset of every prior (the slowly varying
    error of an uncorrected GNSS over a short flight) is taken up by the alignment and
    cannot show here; GCPs show it.

    Attributes
    ----------
    n
        Registered images with a finite prior.
    rms_m, rms_horizontal_m, rms_vertical_m
        RMS distance of centre from prior, metres: 3-D, horizontal (2-D) and vertical.
    rms_normalised
        ``sqrt(mean(q²) / 3)``: about 1 where the σ fit the misfit, far above where the
        priors are weighted too tightly.
    n_outside_95
        Centres outside their prior's 95 % ellipsoid (``q² > χ²₃(0.95) = 7.81``).
    expected_outside
        ``0.05 · n``: what chance alone puts outside.
    p_value
        Probability of at least ``n_outside_95`` outside by chance (binomial, p = 0.05).
    sigma_source_counts
        How many of the ``n`` images took their σ from each of :data:`PRIOR_SOURCES`.
    images
        Per image: ``distance_m``, ``normalised`` (q), ``sigma_m`` (horizontal, vertical)
        and ``source``.
    warning
        A sentence naming the worst images where ``p_value < alpha`` (the priors and the
        reconstruction disagree beyond the priors' σ), else ``None``.
    note
        Why there is no check (``n == 0``), or a caveat on the σ used; else ``None``.
    """

    n: int
    rms_m: float | None
    rms_horizontal_m: float | None
    rms_vertical_m: float | None
    rms_normalised: float | None
    n_outside_95: int
    expected_outside: float
    p_value: float
    sigma_source_counts: dict[str, int]
    images: dict[str, dict[str, Any]]
    warning: str | None = None
    note: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``prior_check`` of ``registration.json``."""
        return asdict(self)


def check_priors(
    model: SfmModel, priors: Mapping[str, tuple[FloatArray, PriorSigma]], *, alpha: float
) -> PriorCheck:
    """Compare a reconstruction's camera centres with their GNSS priors (see :class:`PriorCheck`).

    Parameters
    ----------
    model
        The reconstruction in the ``prior`` frame (any other frame gives an empty check).
    priors
        File name → (prior in the model's frame, shape (3,), metres; its σ), as
        :func:`gnss_priors` gives them. Images without a view, or with an infinite σ,
        are left out.
    alpha
        The check warns when ``p_value < alpha``.

    Returns
    -------
    PriorCheck
    """
    if model.frame != "prior":
        return _empty_check(f"the model is in the {model.frame!r} frame, not aligned to GNSS priors")
    names = sorted(n for n in model.views if n in priors and math.isfinite(priors[n][1].horizontal_m))
    if not names:
        return _empty_check("no registered image has a usable GNSS prior")
    centres = np.array([model.views[n].pose.center_m for n in names])
    d = centres - np.array([priors[n][0] for n in names])
    sigma = np.array([[priors[n][1].horizontal_m] * 2 + [priors[n][1].vertical_m] for n in names])
    q = np.sqrt(((d / sigma) ** 2).sum(axis=1))
    dist = np.linalg.norm(d, axis=1)
    outside = q * q > _CHI2_95_3DOF
    n, k = len(names), int(outside.sum())
    p_value = float(binom.sf(k - 1, n, _P_OUTSIDE)) if k else 1.0
    counts = Counter(priors[name][1].source for name in names)
    sources = {src: counts[src] for src in PRIOR_SOURCES if counts[src]}
    per_image = {
        name: {
            "distance_m": float(dist[i]),
            "normalised": float(q[i]),
            "sigma_m": [float(sigma[i, 0]), float(sigma[i, 2])],
            "source": priors[name][1].source,
        }
        for i, name in enumerate(names)
    }
    check = PriorCheck(
        n=n,
        rms_m=float(np.sqrt(np.mean(dist**2))),
        rms_horizontal_m=float(np.sqrt(np.mean((d[:, :2] ** 2).sum(axis=1)))),
        rms_vertical_m=float(np.sqrt(np.mean(d[:, 2] ** 2))),
        rms_normalised=float(np.sqrt(np.mean(q**2) / 3.0)),
        n_outside_95=k,
        expected_outside=_P_OUTSIDE * n,
        p_value=p_value,
        sigma_source_counts=sources,
        images=per_image,
    )
    if p_value >= alpha:
        return check
    order = np.argsort(-q)[:_WORST_NAMED]
    worst = ", ".join(f"{names[i]} {q[i]:.1f}σ ({dist[i]:.2f} m)" for i in order)
    used = ", ".join(f"{src} ×{c}" for src, c in sources.items())
    warning = (
        f"the GNSS priors and the reconstruction disagree beyond the priors' σ: {k} of {n} camera "
        f"centres lie outside their prior's 95 % ellipsoid ({_P_OUTSIDE * n:.1f} expected, "
        f"p = {p_value:.1g}); "
        f"RMS {check.rms_m:.2f} m, {check.rms_normalised:.1f} times the σ (σ from {used}). Worst: {worst}. "
        "Check how the images were positioned (RTK fixed, or plain GPS?) and sfm.prior_position_std_m / "
        "prior_position_std_plain_gps_m"
    )
    return replace(check, warning=warning)


def _empty_check(why: str) -> PriorCheck:
    return PriorCheck(0, None, None, None, None, 0, 0.0, 1.0, {}, {}, note=f"{why}: nothing to check")


def gcp_pairs(control: list[GroundControl]) -> ControlPairs:
    """GCP-coordinate-based pairs: the GCPs with WGS-84 coordinates, their roles kept."""
    known = [g for g in control if g.geodetic is not None]
    return ControlPairs.from_arrays(
        [g.name for g in known],
        [g.geodetic[0] for g in known if g.geodetic is not None],
        [g.geodetic[1] for g in known if g.geodetic is not None],
        [g.geodetic[2] for g in known if g.geodetic is not None],
        np.array([g.local_m for g in known]).reshape(-1, 3),
        [g.role for g in known],
    )


@dataclass(frozen=True, eq=False)
class Georeference:
    """A reconstruction placed in the dam's frame, and the pairs it yields.

    Attributes
    ----------
    model
        The model in the local frame (``"local"``), or still in the GNSS ``"prior"``
        frame when there were no GCPs.
    registration
        The GCP registration, ``None`` without GCPs.
    triangulated
        Every GCP's triangulation (with its problem, where it failed).
    camera_pairs
        UAV-coordinate-based pairs (empty without a registration).
    gcp_pairs
        GCP-coordinate-based pairs (empty when the GCPs have no WGS-84 coordinates).
    levelled
        The registration kept the model's level (see ``level_sigma_rad``).
    fixed_scale
        The registration kept the model's (GNSS) scale.
    level_sigma_rad
        σ of the level prior of a levelled registration, radians (0: turned about the
        vertical only).
    prior_check
        The reconstruction's camera centres against their GNSS priors (before the GCP
        registration; with or without GCPs).
    """

    model: SfmModel
    registration: Registration | None
    triangulated: dict[str, TriangulatedGcp]
    camera_pairs: ControlPairs
    gcp_pairs: ControlPairs
    levelled: bool = False
    fixed_scale: bool = False
    level_sigma_rad: float = 0.0
    prior_check: PriorCheck | None = None

    def to_dict(self, *, prior_offset_m: FloatArray) -> dict[str, Any]:
        """``registration.json``: images, GCP triangulations and residuals, the similarity."""
        views = self.model.views.values()
        errors = [v.reprojection_error_px for v in views if math.isfinite(v.reprojection_error_px)]
        n_total = len(self.model.views) + len(self.model.unregistered)
        doc: dict[str, Any] = {
            "damwatch_registration": 1,
            "frame": self.model.frame,
            "aligned_to": "gcps" if self.registration is not None else "gnss",
            "prior_frame_offset_m": [float(v) for v in prior_offset_m],
            "images": {
                "given": n_total,
                "registered": len(self.model.views),
                "registered_fraction": len(self.model.views) / n_total if n_total else 0.0,
                "unregistered": dict(self.model.unregistered),
                "mean_reprojection_error_px": float(np.mean(errors)) if errors else None,
            },
            "points": len(self.model.points_m),
            "prior_check": None if self.prior_check is None else self.prior_check.to_dict(),
            "gcp_triangulation": {k: v.to_dict() for k, v in self.triangulated.items()},
        }
        if self.registration is not None:
            doc["registration_mode"] = "levelled" if self.levelled else "similarity"
            doc["registration_scale"] = "gnss" if self.fixed_scale else "gcps"
            level = self.level_summary()
            if level is not None:
                doc["registration_level"] = level
            doc["registration"] = self.registration.to_dict()
        return doc

    def level_summary(self) -> dict[str, Any] | None:
        """A levelled registration's prior σ and the tilt the GCPs gave the model, arc-seconds
        (about local X and Y); ``None`` for a free similarity or no registration."""
        if self.registration is None or not self.levelled:
            return None
        tilt = level_tilt_rad(self.registration.similarity.rotation)
        return {
            "sigma_arcsec": math.degrees(self.level_sigma_rad) * 3600.0,
            "tilt_arcsec": [math.degrees(t) * 3600.0 for t in tilt],
        }


def registration_levelled(model: SfmModel, control: list[GroundControl], params: RegisterParams) -> bool:
    """Whether the registration keeps the GNSS level (see ``RegisterParams.mode``)."""
    if params.mode != "auto":
        return params.mode == "levelled"
    plan = np.array([g.local_m[:2] for g in control if g.role == "control"]).reshape(-1, 2)
    if model.frame != "prior" or len(plan) < 2:
        return False
    s = np.linalg.svd(plan - plan.mean(axis=0), compute_uv=False)
    return bool(s[1] < params.thin_ratio * s[0])


def registration_fixed_scale(model: SfmModel, params: RegisterParams, levelled: bool) -> bool:
    """Whether the registration keeps the model's scale (see ``RegisterParams.scale``).

    Raises
    ------
    DegenerateGeometryError
        If ``scale: gnss`` is asked of a model that is not in the GNSS prior frame.
    """
    if params.scale == "auto":
        return levelled and model.frame == "prior"
    if params.scale == "gnss" and model.frame != "prior":
        raise DegenerateGeometryError(
            "sfm.registration.scale is 'gnss' but the model was not aligned to GNSS priors "
            f"(frame {model.frame!r}); use 'gcps' or 'auto', or reconstruct with sfm.use_pose_priors"
        )
    return params.scale == "gnss"


def georeference(
    model: SfmModel,
    table: CameraTable,
    projection: Projection,
    control: list[GroundControl],
    observations: list[GcpObservation],
    *,
    ingest: IngestParams,
    sfm: SfmParams,
) -> Georeference:
    """Register a reconstruction to the GCPs and build both kinds of control pairs.

    The model's camera centres are first checked against their GNSS priors
    (:func:`check_priors`, σ by :func:`prior_sigma` from ``sfm``), GCPs or not.

    Parameters
    ----------
    model
        The reconstruction, in the ``prior`` frame when it was aligned to GNSS priors.
    sfm
        The ``sfm`` section the reconstruction ran with: the priors' σ, and the
        registration's settings (``sfm.registration``).

    Raises
    ------
    DegenerateGeometryError
        Fewer than 3 usable control GCPs (the message names them and why).
    """
    params = sfm.registration
    tri_opts = TriangulationOptions(
        inlier_px=params.inlier_px,
        min_views=params.min_views,
        min_angle_deg=params.min_angle_deg,
        seed=params.seed,
    )
    reg_opts = RegisterOptions(
        ransac_threshold_m=params.ransac_threshold_m,
        outlier_k=params.outlier_k,
        local_sigma_m=params.local_sigma_m,
        leave_one_out=params.leave_one_out,
        seed=params.seed,
        levelled=registration_levelled(model, control, params),
        level_sigma_rad=math.radians(params.level_sigma_arcsec / 3600.0),
    )
    reg_opts = replace(reg_opts, fixed_scale=registration_fixed_scale(model, params, reg_opts.levelled))
    empty = ControlPairs.from_arrays([], [], [], [], np.zeros((0, 3)), [])
    check = check_priors(
        model, gnss_priors(table, projection, ingest, sfm, model.offset_m), alpha=sfm.prior_check_alpha
    )
    if not control:
        return Georeference(model, None, {}, empty, empty, prior_check=check)
    if not observations:
        raise DegenerateGeometryError(
            "no GCP was seen in any image: check the observations source (sfm.registration.observations) "
            "or the marker dictionary"
        )
    triangulated = triangulate_gcps(model, observations, options=tri_opts)
    registration = register(triangulated, control, options=reg_opts)
    local = model.transformed(registration.similarity, "local")
    pairs = control_pairs(
        local,
        table.records,
        projection,
        lever_arm_m=ingest.lever_arm_m,
        require_rtk_fixed=ingest.require_rtk_fixed,
    )
    return Georeference(
        local,
        registration,
        triangulated,
        pairs,
        gcp_pairs(control),
        reg_opts.levelled,
        reg_opts.fixed_scale,
        reg_opts.level_sigma_rad if reg_opts.levelled else 0.0,
        check,
    )
