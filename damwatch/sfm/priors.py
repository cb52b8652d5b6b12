"""A flight's GNSS priors: each camera's prior centre and σ, and whether SfM agrees with them.

:func:`sfm_inputs` turns the cameras table into the reconstruction's inputs: each image
with its intrinsics guess and its GNSS prior (antenna + lever arm, projected onto the
dam's plane with ellipsoidal height, minus a round offset).

Each prior's σ follows what the image carries (:func:`prior_sigma`): an RTK image its
``RtkStd`` tags or ``sfm.prior_position_std_m`` (centimetres), an image without RTK its
EXIF ``GPSHPositioningError`` or ``GPSDOP``, or ``sfm.prior_position_std_plain_gps_m``
(metres). :func:`check_priors` then says whether the reconstruction's camera centres and
their priors agree within those σ: without GCPs it is the only measure of quality there is.

This module is what the reconstruction task needs (its cache key hashes this module's
imports): it knows nothing of GCPs, registration or the transformation.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import binom, chi2

from damwatch.camera import CameraError, Intrinsics, body_axes, h20t_thermal, h20t_wide, h20t_zoom
from damwatch.ingest.cameras import CameraTable
from damwatch.ingest.dji import RTK_FIXED, RTK_FLOAT, ImageMetadata
from damwatch.params import IngestParams, SfmParams
from damwatch.projection import Projection, enu_basis
from damwatch.sfm.model import SfmModel
from damwatch.sfm.reconstruct import ImageInput

__all__ = [
    "PRIOR_SOURCES",
    "RTK_SOLUTIONS",
    "PriorCheck",
    "PriorSigma",
    "camera_geodetic",
    "camera_guess",
    "check_priors",
    "gnss_priors",
    "image_intrinsics",
    "prior_sigma",
    "prior_std",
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


def camera_geodetic(
    projection: Projection,
    lat_deg: float,
    lon_deg: float,
    h_ellps_m: float,
    heading_true_deg: float,
    lever_arm_m: ArrayLike,
) -> tuple[float, float, float]:
    """Geodetic position of the camera centre from the antenna's and the lever arm.

    Parameters
    ----------
    projection
        Supplies the ellipsoid.
    lat_deg, lon_deg, h_ellps_m
        The RTK antenna, degrees and ellipsoidal metres.
    heading_true_deg
        Aircraft heading (DJI ``FlightYawDegree``), clockwise from true north.
    lever_arm_m
        Camera relative to the antenna in the body frame (x forward, y right, z down).
    """
    enu = np.asarray(lever_arm_m, dtype=np.float64) @ body_axes(heading_true_deg)
    ecef = projection.to_ecef([lat_deg], [lon_deg], [h_ellps_m])[0] + enu @ enu_basis(lat_deg, lon_deg)
    lat, lon, h = projection.from_ecef(ecef[None, :])
    return float(lat[0]), float(lon[0]), float(h[0])


def camera_guess(source: str | None, width: int, height: int, *, focal_mm: float | None = None) -> Intrinsics:
    """Intrinsics to start bundle adjustment from, by the image's DJI source and size.

    Thermal images get the H20T thermal calibration; zoom images the H20T zoom camera at
    their focal length (``focal_mm``, required for them); every other image the H20T
    wide camera's (a 24-mm-equivalent lens); each scaled to the image: SfM refines the
    focal length and distortion.

    Raises
    ------
    CameraError
        A zoom image without a focal length, or one outside the zoom's range.
    """
    if source == "ZoomCamera":
        if focal_mm is None:
            raise CameraError("a zoom image needs its focal length (EXIF FocalLength)")
        return h20t_zoom(focal_mm).scaled(width, height)
    base = h20t_thermal() if source == "InfraredCamera" else h20t_wide()
    return base.scaled(width, height)


def image_intrinsics(meta: ImageMetadata) -> Intrinsics:
    """:func:`camera_guess` for an image by its metadata (source, size, focal length)."""
    return camera_guess(meta.image_source, meta.width or 1, meta.height or 1, focal_mm=meta.focal_length_mm)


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
    """The mapping images (:meth:`~damwatch.ingest.cameras.CameraTable.for_mapping`: not
    the zoom camera's) with intrinsics guesses and GNSS priors in the ``prior`` frame.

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
    table = table.for_mapping()
    priors, offset, scale = _projected_priors(table, projection, ingest)
    images = []
    for r, p in zip(table.records, priors, strict=True):
        sigma = None if sfm is None else prior_sigma(r.meta, sfm)
        usable = p is not None and (sigma is None or math.isfinite(sigma.horizontal_m))
        images.append(
            ImageInput(
                folder / r.path.name,
                image_intrinsics(r.meta),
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
