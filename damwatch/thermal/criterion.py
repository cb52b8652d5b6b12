"""The stated criterion for potential seepage in one radiometric thermal image.

The criterion (also in the README and in ``params.yaml``'s ``thermal:`` section)
-------------------------------------------------------------------------------
1. **Background.** The robust local background ``B`` is the median temperature over
   square windows of ``background_window_m`` on the ground (converted to pixels with the
   image's ground sampling distance), on a grid of windows overlapping by half,
   interpolated bilinearly between the window centres (linearly extrapolated to the
   image border, so a linear gradient is its own background). The local robust σ is
   1.4826 × the median absolute deviation of ``T − B`` over the same windows, never less
   than ``sigma_floor_k``. The background is computed ``background_passes`` times, each
   pass leaving out the pixels the previous one found cold, so a cold area does not
   pull its own background down.
2. **Cold pixel.** ``ΔT = T − B``; a pixel is cold when ``ΔT < −dt_min_k`` **and**
   ``ΔT < −k_sigma · σ``.
3. **Regions.** Cold pixels form 8-connected regions.
4. **Enclosed.** A region must be colder than its surroundings *all round*: in a ring
   ``ring_gap_m`` to ``ring_gap_m + ring_width_m`` outside it, split into 8 sectors
   about the region's centroid, at least ``enclosure_sectors`` sectors have a median
   temperature above the region's mean by more than ``dt_min_k`` (a sector with fewer
   than 3 valid pixels, off the image or over the sky, does not count). This keeps the
   cool side of a sharp boundary between warm and cool ground (a grass verge beside a
   hot road, which a median background calls cold) out.
   A region touching the image border is dropped: its extent is unknown, and the
   images that see it whole measure it.
5. **Size.** Regions whose area on the ground is below ``min_area_m2`` are dropped.
   The area is the sum of the region's pixel footprints on the surface model
   (:func:`damwatch.thermal.place.pixel_footprints`), or a given pixel area.

Each region has its area (m²), mean and minimum ΔT (kelvin, negative: cooler than its
background), and a score: the matched-filter signal-to-noise ratio
``Σ(−ΔT/σ) / √n`` over its ``n`` pixels.

Units: temperatures in °C (differences in kelvin), image arrays shape (H, W) with
row ``v`` and column ``u``; pixel centres at integer ``(u, v)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator

from damwatch.params import ThermalParams
from damwatch.robust import MAD_TO_SIGMA

__all__ = ["Background", "ColdRegion", "Detection", "background", "detect_cold"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_SECTORS = 8
_MIN_SECTOR_PIXELS = 3


@dataclass(frozen=True, eq=False)
class Background:
    """The robust local background of an image.

    Attributes
    ----------
    celsius
        Background temperature ``B``, °C, shape (H, W).
    sigma_k
        Local robust σ of ``T − B``, kelvin, shape (H, W).
    window_px
        Side of the windows, pixels.
    """

    celsius: FloatArray
    sigma_k: FloatArray
    window_px: int


@dataclass(frozen=True, eq=False)
class ColdRegion:
    """One region of cold pixels that passed the criterion.

    Attributes
    ----------
    label
        Its label in :attr:`Detection.labels` (1, 2, …).
    pixels
        Its pixels ``(v, u)``, shape (n, 2).
    area_m2
        Area on the ground, m².
    dt_mean_k, dt_min_k
        Mean and minimum of ``ΔT = T − B`` over its pixels, kelvin (negative).
    score
        ``Σ(−ΔT/σ) / √n``.
    centroid_px
        Mean ``(u, v)`` of its pixels.
    sectors_warmer
        Sectors of its ring warmer than it by more than ``dt_min_k`` (of 8).
    """

    label: int
    pixels: NDArray[np.int64]
    area_m2: float
    dt_mean_k: float
    dt_min_k: float
    score: float
    centroid_px: tuple[float, float]
    sectors_warmer: int


@dataclass(frozen=True, eq=False)
class Detection:
    """What the criterion found in one image.

    Attributes
    ----------
    regions
        The regions kept, largest first.
    labels
        Label image, shape (H, W): the region's :attr:`ColdRegion.label`, 0 elsewhere.
    cold
        Every cold pixel (step 2), shape (H, W), before regions were tested.
    delta_k
        ``T − B``, kelvin, shape (H, W); NaN where the image is not valid.
    background
        The background.
    rejected
        Count of candidate regions dropped, by reason (``small``, ``at_border``,
        ``not_enclosed``).
    """

    regions: list[ColdRegion]
    labels: NDArray[np.int32]
    cold: BoolArray
    delta_k: FloatArray
    background: Background
    rejected: dict[str, int]


def _grid_nodes(n: int, window: int) -> tuple[FloatArray, list[tuple[int, int]]]:
    """Window centres along one axis (pixel coordinates) and each window's [start, stop)."""
    if n <= window:
        return np.array([(n - 1) / 2.0]), [(0, n)]
    step = window / 2.0
    count = math.ceil((n - window) / step) + 1
    starts = np.rint(np.linspace(0, n - window, count)).astype(int)
    return starts + (window - 1) / 2.0, [(int(s), int(s) + window) for s in starts]


def _fill_nan_nearest(grid: FloatArray) -> FloatArray:
    bad = ~np.isfinite(grid)
    if not bad.any() or bad.all():
        return grid
    _, idx = ndimage.distance_transform_edt(bad, return_indices=True)
    return np.asarray(grid[tuple(idx)], dtype=np.float64)


def _interpolate(
    nodes_v: FloatArray, nodes_u: FloatArray, grid: FloatArray, shape: tuple[int, int]
) -> FloatArray:
    h, w = shape
    if len(nodes_v) == 1 and len(nodes_u) == 1:
        return np.full(shape, grid[0, 0])
    # a single node along an axis: constant along it
    if len(nodes_v) == 1:
        nodes_v, grid = np.array([-1.0, float(h)]), np.vstack([grid, grid])
    if len(nodes_u) == 1:
        nodes_u, grid = np.array([-1.0, float(w)]), np.hstack([grid, grid])
    f = RegularGridInterpolator(
        (nodes_v, nodes_u), grid, method="linear", bounds_error=False, fill_value=None
    )
    vv, uu = np.mgrid[0:h, 0:w]
    return np.asarray(f(np.column_stack([vv.ravel(), uu.ravel()])).reshape(shape), dtype=np.float64)


def _tile_stat(
    t: FloatArray,
    ok: BoolArray,
    rows: list[tuple[int, int]],
    cols: list[tuple[int, int]],
    stat: Callable[[FloatArray], float],
) -> FloatArray:
    out = np.full((len(rows), len(cols)), np.nan)
    for i, (r0, r1) in enumerate(rows):
        for j, (c0, c1) in enumerate(cols):
            vals = t[r0:r1, c0:c1][ok[r0:r1, c0:c1]]
            if vals.size >= 0.1 * (r1 - r0) * (c1 - c0) and vals.size >= 5:
                out[i, j] = stat(vals)
    return out


def background(
    celsius: ArrayLike, window_px: int, *, use: ArrayLike | None = None, sigma_floor_k: float = 0.05
) -> Background:
    """Robust local background and σ of an image (steps 1 of the module's criterion).

    Parameters
    ----------
    celsius
        Temperatures, °C, shape (H, W); NaN where not valid.
    window_px
        Side of the square windows, pixels (at least 3).
    use
        Pixels the medians may use, shape (H, W); default every finite pixel.
    sigma_floor_k
        Smallest σ, kelvin.
    """
    t = np.asarray(celsius, dtype=np.float64)
    ok = np.isfinite(t) if use is None else np.asarray(use, dtype=bool) & np.isfinite(t)
    h, w = t.shape
    window = max(3, int(window_px))
    nv, rows = _grid_nodes(h, window)
    nu, cols = _grid_nodes(w, window)
    med = _tile_stat(t, ok, rows, cols, lambda v: float(np.median(v)))
    if not np.isfinite(med).any():
        return Background(np.full((h, w), np.nan), np.full((h, w), np.nan), window)
    bg = _interpolate(nv, nu, _fill_nan_nearest(med), (h, w))
    resid = t - bg  # the spread about the background itself, not about a tile's median

    def mad(v: FloatArray) -> float:
        return float(np.median(np.abs(v - np.median(v))))

    sig = _interpolate(nv, nu, _fill_nan_nearest(_tile_stat(resid, ok, rows, cols, mad)), (h, w))
    sig = sig * MAD_TO_SIGMA
    return Background(bg, np.maximum(sig, sigma_floor_k), window)


def _sectors_warmer(
    t: FloatArray,
    valid: BoolArray,
    region: BoolArray,
    centroid_vu: tuple[float, float],
    level: float,
    dt_min_k: float,
    gap_px: float,
    width_px: float,
) -> int:
    """Sectors of the ring around ``region`` whose median exceeds ``level + dt_min_k``."""
    h, w = t.shape
    rows, cols = np.nonzero(region)
    pad = math.ceil(gap_px + width_px) + 1
    r0, r1 = max(0, rows.min() - pad), min(h, rows.max() + pad + 1)
    c0, c1 = max(0, cols.min() - pad), min(w, cols.max() + pad + 1)
    sub = region[r0:r1, c0:c1]
    dist = ndimage.distance_transform_edt(~sub)
    ring = (dist > gap_px) & (dist <= gap_px + width_px) & valid[r0:r1, c0:c1]
    rv, ru = np.nonzero(ring)
    if rv.size == 0:
        return 0
    ang = np.arctan2(rv + r0 - centroid_vu[0], ru + c0 - centroid_vu[1])
    sector = np.floor((ang + math.pi) / (2 * math.pi) * _SECTORS).astype(int) % _SECTORS
    vals = t[r0:r1, c0:c1][ring]
    warmer = 0
    for s in range(_SECTORS):
        v = vals[sector == s]
        if v.size >= _MIN_SECTOR_PIXELS and float(np.median(v)) > level + dt_min_k:
            warmer += 1
    return warmer


def detect_cold(
    celsius: ArrayLike,
    params: ThermalParams,
    *,
    pixel_area_m2: float | ArrayLike,
    gsd_m: float | None = None,
    valid: ArrayLike | None = None,
) -> Detection:
    """Apply the criterion (the module's steps 1–5) to one image.

    Parameters
    ----------
    celsius
        Temperatures, °C, shape (H, W); NaN where there is no measurement.
    params
        The ``thermal:`` section.
    pixel_area_m2
        Each pixel's footprint on the ground, m²: a scalar or shape (H, W) (NaN where the
        pixel does not meet the surface; such pixels count no area).
    gsd_m
        Ground sampling distance, metres per pixel, that turns the window and ring sizes
        into pixels; default the square root of the median finite pixel area.
    valid
        Pixels to use, shape (H, W); default every finite one.
    """
    t = np.asarray(celsius, dtype=np.float64)
    if t.ndim != 2:
        raise ValueError(f"a thermal image has shape (H, W), got {t.shape}")
    ok = np.isfinite(t) if valid is None else np.asarray(valid, dtype=bool) & np.isfinite(t)
    area = np.broadcast_to(np.asarray(pixel_area_m2, dtype=np.float64), t.shape)
    if gsd_m is None:
        finite = area[np.isfinite(area) & ok]
        gsd_m = math.sqrt(float(np.median(finite))) if finite.size else 1.0
    window_px = max(3, round(params.background_window_m / gsd_m))
    gap_px = max(1.0, params.ring_gap_m / gsd_m)
    width_px = max(2.0, params.ring_width_m / gsd_m)

    cold = np.zeros(t.shape, dtype=bool)
    bg = background(t, window_px, use=ok, sigma_floor_k=params.sigma_floor_k)
    for _ in range(params.background_passes):
        delta = np.where(ok, t - bg.celsius, np.nan)
        with np.errstate(invalid="ignore"):
            cold = ok & (delta < -params.dt_min_k) & (delta < -params.k_sigma * bg.sigma_k)
        if _ + 1 < params.background_passes:
            bg = background(t, window_px, use=ok & ~cold, sigma_floor_k=params.sigma_floor_k)
    delta = np.where(ok, t - bg.celsius, np.nan)

    lab, n = ndimage.label(cold, structure=np.ones((3, 3), dtype=bool))
    labels = np.zeros(t.shape, dtype=np.int32)
    regions: list[ColdRegion] = []
    rejected = {"small": 0, "at_border": 0, "not_enclosed": 0}
    if n:
        slices = ndimage.find_objects(lab)
        for k, sl in enumerate(slices, start=1):
            if sl is None:
                continue
            local = lab[sl] == k
            rr, cc = np.nonzero(local)
            rr, cc = rr + sl[0].start, cc + sl[1].start
            a = area[rr, cc]
            region_area = float(np.nansum(a))
            if region_area < params.min_area_m2:
                rejected["small"] += 1
                continue
            if rr.min() == 0 or cc.min() == 0 or rr.max() == t.shape[0] - 1 or cc.max() == t.shape[1] - 1:
                rejected["at_border"] += 1  # its extent is unknown: left to the images that see it whole
                continue
            d = delta[rr, cc]
            temps = t[rr, cc]
            centroid = (float(rr.mean()), float(cc.mean()))
            mask = np.zeros(t.shape, dtype=bool)
            mask[rr, cc] = True
            sectors = _sectors_warmer(
                t, ok & ~cold, mask, centroid, float(temps.mean()), params.dt_min_k, gap_px, width_px
            )
            if sectors < params.enclosure_sectors:
                rejected["not_enclosed"] += 1
                continue
            s = bg.sigma_k[rr, cc]
            regions.append(
                ColdRegion(
                    label=0,
                    pixels=np.column_stack([rr, cc]).astype(np.int64),
                    area_m2=region_area,
                    dt_mean_k=float(d.mean()),
                    dt_min_k=float(d.min()),
                    score=float(np.sum(-d / s) / math.sqrt(d.size)),
                    centroid_px=(centroid[1], centroid[0]),
                    sectors_warmer=sectors,
                )
            )
    regions.sort(key=lambda r: -r.area_m2)
    out: list[ColdRegion] = []
    for i, r in enumerate(regions, start=1):
        labels[r.pixels[:, 0], r.pixels[:, 1]] = i
        out.append(
            ColdRegion(
                i, r.pixels, r.area_m2, r.dt_mean_k, r.dt_min_k, r.score, r.centroid_px, r.sectors_warmer
            )
        )
    return Detection(out, labels, cold, delta, bg, rejected)
