"""Ray-cast RGB renders of the twin's scene through a distorted camera.

One ray per pixel centre (or ``supersample²`` per pixel for the colour), bent by the
camera's lens distortion, so that the image is what the distorted camera sees: a local
point projected with :func:`damwatch.camera.project` lands where it appears. Colours are
procedural albedos of the hit points (:mod:`damwatch.synth.texture`), lit by a sun
(Lambert, with cast shadows: one occlusion ray toward the sun per colour ray, against
everything in the scene, people and distractors too) and a sky ambient term; optional
Gaussian sensor noise from a Generator passed in. The same inputs give byte-identical
outputs.

**Supersampling where the people are.** A person a few pixels tall aliases badly with
one ray per pixel. :func:`supersample_map` marks the pixels whose footprint may touch a
small object — the bounding box of its projected vertices plus a margin, and its shadow
on the ground plus the margin (only the shadow's outline for a large object) — with a
number of rays per axis (3 for objects under 32 px tall, 2 for larger ones);
:func:`render_rgb` casts ``n × n`` jittered-stratified sub-pixel rays
(:func:`subpixel_offsets`) in those pixels, each with its own texture look-up and shadow
ray, and averages them **in linear light**: the shaded values are display-coded like the
albedos, so each is decoded with the sRGB curve (:func:`decode_srgb`), the mean taken
and coded back (:func:`encode_srgb`) — what a sensor integrating radiance over the pixel
would record. Every other pixel keeps its one
centre ray and is bit-identical to a render without the map; the geometry outputs
(depth, material, triangle) always come from the centre rays, so boxes taken from them
are those of the person's visible pixels and never include the shadow.

**Exposure and white balance** (the detector dataset varies them) scale the image in
linear light after the supersampling; at their defaults the image is untouched.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d
from numpy.random import Generator
from numpy.typing import ArrayLike, NDArray

from damwatch.camera import Intrinsics, Pose, pixel_rays, project
from damwatch.synth.objects import PlacedObject
from damwatch.synth.scene import DamScene, SceneError
from damwatch.synth.texture import TextureParams, albedo

__all__ = [
    "DEFAULT_SUN_DIR",
    "SKY_RGB",
    "AlbedoOverride",
    "PixelCast",
    "RenderResult",
    "cast_pixels",
    "colour_temperature_gains",
    "decode_srgb",
    "encode_srgb",
    "ray_colours",
    "render_rgb",
    "subpixel_offsets",
    "supersample_map",
]

FloatArray = NDArray[np.float64]

DEFAULT_SUN_DIR = (
    math.sin(math.radians(135.0)) * math.cos(math.radians(55.0)),
    math.cos(math.radians(135.0)) * math.cos(math.radians(55.0)),
    math.sin(math.radians(55.0)),
)
"""Unit vector toward the sun, local frame: elevation 55°, bearing 135° from +Y."""

SKY_RGB = (178, 200, 228)
"""Colour of rays that leave the scene, 8-bit RGB."""

_SHADOW_OFFSET_M = 0.02  # lift of shadow-ray origins off the surface, ≫ float32 spacing at 300 m
_MIN_COS_INCIDENCE = 0.05
_SMALL_OBJECT_PX = 32.0  # objects shorter than this in the image get 3 × 3 rays a pixel, others 2 × 2
_SHADOW_STEPS = 48  # samples along a vertex's shadow ray when finding where it meets the ground
_SHADOW_REACH = 6.0  # longest shadow considered, in object heights (beyond: a grazing sun)
_JITTER_SEED = 0x5EED


@dataclass(frozen=True, eq=False)
class RenderResult:
    """A rendered image and what each pixel sees.

    Attributes
    ----------
    image
        RGB, shape (H, W, 3), uint8.
    depth_m
        Distance from the camera centre to the hit along the pixel-centre ray, metres,
        shape (H, W); ``inf`` where the ray hits nothing (sky).
    material
        :class:`~damwatch.synth.scene.Material` id under each pixel centre, shape (H, W),
        uint8; 0 (``SKY``) for no hit.
    hits_m
        Hit point of each pixel-centre ray, local frame, shape (H, W, 3), metres; NaN for sky.
    triangle
        Index of the scene triangle under each pixel centre, shape (H, W), int64; -1 for sky.
    rays_per_pixel
        Colour rays averaged into each pixel, shape (H, W), uint8: ``supersample²``, or
        ``n²`` where a :func:`supersample_map` asked for ``n`` per axis.
    """

    image: NDArray[np.uint8]
    depth_m: FloatArray
    material: NDArray[np.uint8]
    hits_m: FloatArray
    triangle: NDArray[np.int64]
    rays_per_pixel: NDArray[np.uint8]


AlbedoOverride = Callable[[FloatArray, NDArray[np.int64]], tuple[NDArray[np.bool_], FloatArray]]
"""``(hit points (n, 3), triangle ids (n,)) -> (mask (n,), rgb albedo (n, 3))``: colours
that replace the procedural texture where ``mask`` is set (printed targets, clothing)."""


@dataclass(frozen=True, eq=False)
class PixelCast:
    """What the ray through each pixel centre hits, flattened row-major.

    Attributes
    ----------
    depth_m
        Distance along the ray, metres, shape (H·W,); ``inf`` for no hit.
    directions
        Unit ray directions, local frame, shape (H·W, 3).
    points_m
        Hit points, shape (H·W, 3), NaN for no hit.
    normals
        Unit normals at the hits, facing the camera, shape (H·W, 3).
    material, triangle
        Material id (0 for no hit) and triangle index (-1 for no hit), shape (H·W,).
    """

    depth_m: FloatArray
    directions: FloatArray
    points_m: FloatArray
    normals: FloatArray
    material: NDArray[np.uint8]
    triangle: NDArray[np.int64]


@dataclass(frozen=True)
class _Cast:
    """Ray-cast results for a batch of rays; only ``hit`` rows have geometry."""

    t: FloatArray
    dirs: FloatArray
    hit: NDArray[np.bool_]
    points: FloatArray
    normals: FloatArray
    material: NDArray[np.uint8]
    triangle: NDArray[np.int64]


def cast_pixels(
    scene: DamScene, intrinsics: Intrinsics, pose: Pose, *, batch_rays: int = 1 << 20
) -> PixelCast:
    """Cast the ray through every pixel centre of a (distorted) camera into the scene.

    The geometry under each pixel, without colour: for thermal renders, labels, depth.
    """
    uv = intrinsics.pixel_centres()
    rc = scene.raycasting_scene()
    parts = [
        _cast(rc, scene, intrinsics, pose, uv[i : i + batch_rays]) for i in range(0, len(uv), batch_rays)
    ]
    return PixelCast(
        np.concatenate([c.t for c in parts]),
        np.concatenate([c.dirs for c in parts]),
        np.concatenate([c.points for c in parts]),
        np.concatenate([c.normals for c in parts]),
        np.concatenate([c.material for c in parts]),
        np.concatenate([c.triangle for c in parts]),
    )


def render_rgb(
    scene: DamScene,
    intrinsics: Intrinsics,
    pose: Pose,
    *,
    sun_dir: ArrayLike = DEFAULT_SUN_DIR,
    texture_seed: int = 0,
    supersample: int = 1,
    ambient: float = 0.35,
    shadows: bool = True,
    noise_rng: Generator | None = None,
    noise_sigma_dn: float = 1.5,
    sky_rgb: tuple[int, int, int] = SKY_RGB,
    batch_rays: int = 1 << 20,
    albedo_override: AlbedoOverride | None = None,
    subpixel: NDArray[np.uint8] | None = None,
    exposure: float = 1.0,
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> RenderResult:
    """Render the scene as seen by a (distorted) camera.

    Parameters
    ----------
    scene
        What to render.
    intrinsics, pose
        The camera; the image has ``intrinsics.height × intrinsics.width`` pixels.
    sun_dir
        Direction toward the sun, local frame, shape (3,); normalised here. Must point up.
    texture_seed
        Seed of the procedural textures (with the scene's crest layout).
    supersample
        Colour rays per pixel along each axis (``supersample²`` in all, averaged); the
        geometry outputs always come from the pixel-centre rays.
    ambient
        Share of the light that comes from the sky, in [0, 1].
    shadows
        Cast shadows from the sun (one occlusion ray per colour ray).
    noise_rng
        If given, Gaussian noise of ``noise_sigma_dn`` digital numbers is added to each
        channel from this Generator.
    noise_sigma_dn
        Standard deviation of that noise, 8-bit digital numbers.
    sky_rgb
        Colour of rays that hit nothing, 8-bit RGB.
    batch_rays
        Rays cast at once (bounds memory; does not change the result).
    albedo_override
        Colours that replace the texture where it says so (see :data:`AlbedoOverride`).
    subpixel
        Rays per axis in each pixel, shape (H, W), uint8 (:func:`supersample_map`): where
        it is ``n ≥ 2`` the colour is the linear-light mean of ``n²`` jittered rays
        (:func:`subpixel_offsets`) instead; 0 and 1 leave the pixel as it is.
    exposure
        Factor on the image's linear light (1: as rendered), positive.
    white_balance
        Factors on the linear red, green and blue (:func:`colour_temperature_gains`),
        positive.

    Returns
    -------
    RenderResult

    Raises
    ------
    SceneError
        If a parameter is out of range.
    """
    sun = _check_light(sun_dir, ambient)
    if not (isinstance(supersample, int) and 1 <= supersample <= 8):
        raise SceneError(f"supersample {supersample} must be a whole number in 1…8")
    if noise_sigma_dn < 0:
        raise SceneError(f"noise_sigma_dn {noise_sigma_dn} must not be negative")
    if batch_rays < 1:
        raise SceneError(f"batch_rays {batch_rays} must be positive")
    if subpixel is not None and (
        subpixel.shape != (intrinsics.height, intrinsics.width) or int(np.max(subpixel, initial=0)) > 8
    ):
        raise SceneError(
            f"subpixel map of shape {subpixel.shape} must be (H, W) = "
            f"{(intrinsics.height, intrinsics.width)} with at most 8 rays per axis"
        )
    gains = np.asarray(white_balance, dtype=np.float64) * float(exposure)
    if gains.shape != (3,) or not (np.isfinite(gains).all() and (gains > 0).all()):
        raise SceneError(f"exposure {exposure} and white_balance {white_balance} must be positive")

    h, w = intrinsics.height, intrinsics.width
    uv = intrinsics.pixel_centres()
    n_pix = uv.shape[0]
    rc = scene.raycasting_scene()
    texture = TextureParams.for_geometry(scene.geometry, seed=texture_seed)
    rad_per_px = 1.0 / (math.sqrt(intrinsics.fx * intrinsics.fy) * supersample)
    sky = np.asarray(sky_rgb, dtype=np.float64) / 255.0

    depth = np.full(n_pix, np.inf)
    material = np.zeros(n_pix, dtype=np.uint8)
    hits = np.full((n_pix, 3), np.nan)
    triangle = np.full(n_pix, -1, dtype=np.int64)
    colour = np.zeros((n_pix, 3))
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    sub = [(du, dv) for dv in offsets for du in offsets]
    rays = np.full(n_pix, len(sub), dtype=np.uint8)

    def shade(cast: _Cast, per_px: float) -> FloatArray:
        return _shade(rc, cast, sun, ambient, shadows, per_px, texture, sky, albedo_override)

    chunk = max(1, batch_rays // len(sub))
    for start in range(0, n_pix, chunk):
        sl = slice(start, min(start + chunk, n_pix))
        centre = _cast(rc, scene, intrinsics, pose, uv[sl])
        depth[sl] = centre.t
        material[sl] = centre.material
        hits[sl] = centre.points
        triangle[sl] = centre.triangle
        if supersample == 1:
            colour[sl] = shade(centre, rad_per_px)
            continue
        acc = np.zeros((uv[sl].shape[0], 3))
        for du, dv in sub:
            acc += decode_srgb(
                shade(_cast(rc, scene, intrinsics, pose, uv[sl] + np.array([du, dv])), rad_per_px)
            )
        colour[sl] = encode_srgb(acc / len(sub))

    if subpixel is not None:
        flat = subpixel.reshape(-1)
        for n in range(2, 9):
            idx = np.flatnonzero(flat == n)
            if idx.size == 0:
                continue
            step = max(1, batch_rays // (n * n))
            for start in range(0, idx.size, step):
                px = idx[start : start + step]
                sub_uv = (uv[px][:, None, :] + subpixel_offsets(px, n)).reshape(-1, 2)
                shaded = shade(_cast(rc, scene, intrinsics, pose, sub_uv), _rad_per_ray(intrinsics, n))
                colour[px] = encode_srgb(decode_srgb(shaded).reshape(px.size, n * n, 3).mean(axis=1))
            rays[idx] = n * n

    if not (gains == 1.0).all():
        colour = encode_srgb(np.clip(decode_srgb(colour) * gains, 0.0, 1.0))
    img = colour.reshape(h, w, 3) * 255.0
    if noise_rng is not None and noise_sigma_dn > 0:
        img = img + noise_rng.normal(0.0, noise_sigma_dn, img.shape)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return RenderResult(
        image,
        depth.reshape(h, w),
        material.reshape(h, w),
        hits.reshape(h, w, 3),
        triangle.reshape(h, w),
        rays.reshape(h, w),
    )


def ray_colours(
    scene: DamScene,
    intrinsics: Intrinsics,
    pose: Pose,
    uv: ArrayLike,
    *,
    rays_per_axis: int = 1,
    sun_dir: ArrayLike = DEFAULT_SUN_DIR,
    texture_seed: int = 0,
    ambient: float = 0.35,
    shadows: bool = True,
    sky_rgb: tuple[int, int, int] = SKY_RGB,
    albedo_override: AlbedoOverride | None = None,
) -> FloatArray:
    """Colours of single rays through image points, shaded as :func:`render_rgb` shades them.

    Parameters
    ----------
    scene, intrinsics, pose
        As for :func:`render_rgb`.
    uv
        Image points (corner convention), shape (n, 2), pixels.
    rays_per_axis
        The rays' share of a pixel, ``1 / rays_per_axis`` along each axis: it sets the
        footprint that band-limits the texture (a sub-pixel ray of a supersampled pixel
        looks at a finer footprint).
    sun_dir, texture_seed, ambient, shadows, sky_rgb, albedo_override
        As for :func:`render_rgb`.

    Returns
    -------
    ndarray, shape (n, 3)
        Display-coded RGB in [0, 1], before exposure, noise and rounding.
    """
    sun = _check_light(sun_dir, ambient)
    rc = scene.raycasting_scene()
    points = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    return _shade(
        rc,
        _cast(rc, scene, intrinsics, pose, points),
        sun,
        ambient,
        shadows,
        _rad_per_ray(intrinsics, rays_per_axis),
        TextureParams.for_geometry(scene.geometry, seed=texture_seed),
        np.asarray(sky_rgb, dtype=np.float64) / 255.0,
        albedo_override,
    )


def _check_light(sun_dir: ArrayLike, ambient: float) -> FloatArray:
    """The unit vector toward the sun; refuses a sun below the horizon or an ambient out of [0, 1]."""
    sun = np.asarray(sun_dir, dtype=np.float64).reshape(-1)
    if sun.shape != (3,) or not np.isfinite(sun).all() or sun[2] <= 0:
        raise SceneError(f"sun_dir {sun.tolist()} must be a finite 3-vector pointing up (z > 0)")
    if not 0.0 <= ambient <= 1.0:
        raise SceneError(f"ambient {ambient} must lie in [0, 1]")
    return np.asarray(sun / np.linalg.norm(sun), dtype=np.float64)


def _rad_per_ray(intrinsics: Intrinsics, rays_per_axis: int) -> float:
    """Angle a sub-pixel ray stands for, radians (a pixel's, divided by the rays per axis)."""
    return 1.0 / math.sqrt(intrinsics.fx * intrinsics.fy) / rays_per_axis


def decode_srgb(values: ArrayLike) -> FloatArray:
    """Display-coded values in [0, 1] (sRGB curve) to linear light, same shape."""
    v = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def encode_srgb(linear: ArrayLike) -> FloatArray:
    """Linear light in [0, 1] to display-coded values (sRGB curve), same shape."""
    v = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1.0 / 2.4) - 0.055)


def colour_temperature_gains(kelvin: float, reference_k: float = 5500.0) -> tuple[float, float, float]:
    """Linear RGB factors of light of one colour temperature seen with a camera balanced for another.

    The ratio of Planck's law at 610, 550 and 465 nm (the sRGB primaries' rough centres)
    between the two temperatures, scaled to keep the luminance (Rec. 709 weights): below
    the reference the image turns warmer (more red, less blue), above it cooler.

    Parameters
    ----------
    kelvin
        Colour temperature of the light, kelvin, positive.
    reference_k
        Temperature the camera's white balance is set for, kelvin.
    """
    if not (kelvin > 0 and reference_k > 0):
        raise SceneError(f"colour temperatures {kelvin} K, {reference_k} K must be positive")
    lam = np.array([610e-9, 550e-9, 465e-9])
    c2 = 1.438777e-2  # second radiation constant h·c/k, m·K

    def planck(t: float) -> FloatArray:
        return np.asarray(1.0 / (lam**5 * np.expm1(c2 / (lam * t))), dtype=np.float64)

    g = planck(kelvin) / planck(reference_k)
    g /= float(np.dot([0.2126, 0.7152, 0.0722], g))
    return float(g[0]), float(g[1]), float(g[2])


def subpixel_offsets(pixels: ArrayLike, n: int) -> FloatArray:
    """Jittered-stratified sub-pixel ray positions of pixels, relative to their centres.

    Each pixel is cut into ``n × n`` equal cells and one position is drawn in each cell
    by an integer hash of the (flat, row-major) pixel index and the cell, so a pixel's
    rays do not depend on which other pixels are supersampled.

    Parameters
    ----------
    pixels
        Flat pixel indices ``row · W + col``, shape (m,), non-negative.
    n
        Rays per axis, ≥ 1.

    Returns
    -------
    ndarray, shape (m, n², 2)
        ``(du, dv)`` offsets in pixels, each in [−0.5, 0.5); cells row-major.
    """
    p = np.asarray(pixels, dtype=np.uint64).reshape(-1)
    cell = np.arange(n * n, dtype=np.uint64)
    key = (p[:, None] * np.uint64(n * n) + cell[None, :]) * np.uint64(2)
    ju, jv = _uniform_hash(key), _uniform_hash(key + np.uint64(1))
    cu = (cell % np.uint64(n)).astype(np.float64)
    cv = (cell // np.uint64(n)).astype(np.float64)
    du = (cu[None, :] + ju) / n - 0.5
    dv = (cv[None, :] + jv) / n - 0.5
    return np.stack([du, dv], axis=-1)


def _uniform_hash(key: NDArray[np.uint64]) -> FloatArray:
    """Values in [0, 1) from 64-bit keys (a SplitMix64 finaliser), same shape."""
    with np.errstate(over="ignore"):
        z = key + np.uint64(_JITTER_SEED) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return np.asarray((z >> np.uint64(11)).astype(np.float64) / float(1 << 53), dtype=np.float64)


def supersample_map(
    intrinsics: Intrinsics,
    pose: Pose,
    objects: Sequence[PlacedObject],
    *,
    scene: DamScene | None = None,
    sun_dir: ArrayLike | None = None,
    margin_px: int = 2,
) -> NDArray[np.uint8]:
    """Rays per axis for the pixels around small objects and their shadows.

    For each object in front of the camera: the bounding box of its projected vertices,
    grown by ``margin_px`` on each side, gets 3 rays per axis if it is under 32 px tall,
    else 2 (the larger where objects overlap); all other pixels 0. With ``scene`` and
    ``sun_dir``, so does its shadow: each triangle's shadow on the ground (its vertices
    marched along ``-sun_dir`` over :meth:`DamScene.surface_height`, at most
    :data:`_SHADOW_REACH` object heights), filled and grown by the margin — all of it for
    an object under 32 px, only the band of ``margin_px`` either side of its outline for
    a larger one (a large shadow's inside is plain ground that one ray renders well).

    Parameters
    ----------
    intrinsics, pose
        The camera.
    objects
        People and distractors in the scene.
    scene
        The ground the shadows fall on; without it (or ``sun_dir``) only the objects.
    sun_dir
        Direction toward the sun, local frame, shape (3,), pointing up.
    margin_px
        Pixels added round each region (a pixel's footprint, the distortion's bending of
        straight edges between vertices), ≥ 1.

    Returns
    -------
    ndarray of uint8, shape (H, W)
        For :func:`render_rgb`'s ``subpixel``.
    """
    if margin_px < 1:
        raise SceneError(f"margin_px {margin_px} must be at least 1")
    h, w = intrinsics.height, intrinsics.width
    out = np.zeros((h, w), dtype=np.uint8)
    sun = None if sun_dir is None else np.asarray(sun_dir, dtype=np.float64).reshape(3)
    if sun is not None:
        sun = sun / np.linalg.norm(sun)
    kernel = np.ones((2 * margin_px + 1, 2 * margin_px + 1), dtype=np.uint8)
    for obj in objects:
        uv, _, front = project(intrinsics, pose, obj.vertices_m)
        if not front.any():
            continue
        lo, hi = uv[front].min(axis=0), uv[front].max(axis=0)
        n = np.uint8(3 if hi[1] - lo[1] < _SMALL_OBJECT_PX else 2)
        x0, y0 = (max(math.floor(v) - margin_px, 0) for v in lo)
        x1, y1 = (min(math.ceil(v) + margin_px, size) for v, size in zip(hi, (w, h), strict=True))
        if x1 > x0 and y1 > y0:
            np.maximum(out[y0:y1, x0:x1], n, out=out[y0:y1, x0:x1])
        if scene is None or sun is None or sun[2] <= 0:
            continue
        s_uv, _, s_front = project(intrinsics, pose, _shadow_points(scene, obj, sun))
        tris = obj.triangles[s_front[obj.triangles].all(axis=1)]
        if tris.size == 0:
            continue
        corners = s_uv[tris]  # (m, 3, 2)
        lo, hi = corners.reshape(-1, 2).min(axis=0), corners.reshape(-1, 2).max(axis=0)
        pad = margin_px + 1
        x0, y0 = (max(math.floor(v) - pad, 0) for v in lo)
        x1, y1 = (min(math.ceil(v) + pad, size) for v, size in zip(hi, (w, h), strict=True))
        if x1 <= x0 or y1 <= y0:
            continue
        # the shadow in a window round it (far-off corners clamped: OpenCV draws in int32)
        fill = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        big = 4 * max(h, w)
        polys = np.clip(np.rint(corners - [x0, y0]), -big, big).astype(np.int32)
        for tri in polys:  # one by one: fillPoly on a list would cancel where triangles overlap
            cv2.fillConvexPoly(fill, tri, 1)
        region = np.asarray(cv2.dilate(fill, kernel), dtype=np.uint8)
        if n == 2:  # a large object's shadow: the band round its outline only
            region[np.asarray(cv2.erode(fill, kernel)) > 0] = 0
        window = out[y0:y1, x0:x1]
        np.maximum(window, region * n, out=window)
    return out


def _shadow_points(scene: DamScene, obj: PlacedObject, sun: FloatArray) -> FloatArray:
    """Where the shadow of each vertex of ``obj`` meets the ground, shape (n_v, 3), metres.

    Each vertex's ray toward ``-sun`` is sampled at :data:`_SHADOW_STEPS` points up to
    :data:`_SHADOW_REACH` object heights across the ground, and the crossing interpolated
    between the last sample above the ground and the first below it (a ray that runs off
    along a slope ends at its last sample). NaN rows for vertices whose shadow leaves the
    scene's ground.
    """
    v = obj.vertices_m
    reach = _SHADOW_REACH * max(obj.height_m, 0.1) / max(float(np.hypot(sun[0], sun[1])), 1e-3)
    t = np.linspace(0.0, reach, _SHADOW_STEPS)
    path = v[:, None, :] - t[None, :, None] * sun[None, None, :]  # (n_v, steps, 3)
    above = path[..., 2] - scene.surface_height(path[..., 0], path[..., 1])  # NaN off the ground
    rows = np.arange(len(v))
    below = above <= 0
    first = np.where(below.any(axis=1), below.argmax(axis=1), _SHADOW_STEPS - 1)
    prev = np.maximum(first - 1, 0)
    a0, a1 = above[rows, prev], above[rows, first]
    share = np.where((first > 0) & (a0 > a1), a0 / np.where(a0 > a1, a0 - a1, 1.0), 1.0)
    t_hit = t[prev] + np.clip(share, 0.0, 1.0) * (t[first] - t[prev])
    pts = v - t_hit[:, None] * sun[None, :]
    pts[~np.isfinite(a1)] = np.nan
    return np.asarray(pts, dtype=np.float64)


def _cast(
    rc: o3d.t.geometry.RaycastingScene, scene: DamScene, intrinsics: Intrinsics, pose: Pose, uv: FloatArray
) -> _Cast:
    dirs = pixel_rays(intrinsics, pose, uv)
    origin = np.broadcast_to(pose.center_m, dirs.shape)
    rays = np.ascontiguousarray(np.hstack([origin, dirs]), dtype=np.float32)
    out = rc.cast_rays(o3d.core.Tensor(rays, o3d.core.float32, o3d.core.Device("CPU:0")))
    t = out["t_hit"].numpy().astype(np.float64)
    hit = np.isfinite(t)
    prim = out["primitive_ids"].numpy()
    normals = out["primitive_normals"].numpy().astype(np.float64)
    # the hit on the ray actually traced (float32 origin and direction)
    points = np.where(hit[:, None], rays[:, :3] + t[:, None] * rays[:, 3:], np.nan)
    mat = np.zeros(t.shape, dtype=np.uint8)
    mat[hit] = scene.materials[prim[hit]]
    tri = np.where(hit, prim.astype(np.int64), -1)
    # face the normals toward the camera: the sign of a triangle's winding is not shading
    facing = np.where((np.sum(normals * dirs, axis=1) > 0)[:, None], -normals, normals)
    return _Cast(t, dirs, hit, points, facing, mat, tri)


def _shade(
    rc: o3d.t.geometry.RaycastingScene,
    cast: _Cast,
    sun: FloatArray,
    ambient: float,
    shadows: bool,
    rad_per_px: float,
    texture: TextureParams,
    sky: FloatArray,
    override: AlbedoOverride | None,
) -> FloatArray:
    out = np.empty((cast.t.shape[0], 3))
    out[:] = sky
    idx = np.flatnonzero(cast.hit)
    if idx.size == 0:
        return out
    pts, nrm, t = cast.points[idx], cast.normals[idx], cast.t[idx]
    # footprint: the pixel's angle times the distance, stretched by oblique incidence
    # (geometric mean of the two axes' stretch)
    cos_inc = np.abs(np.sum(nrm * cast.dirs[idx], axis=1))
    footprint = t * rad_per_px / np.sqrt(np.maximum(cos_inc, _MIN_COS_INCIDENCE))
    alb = albedo(pts, nrm, cast.material[idx], footprint, texture).astype(np.float64)
    if override is not None:
        mask, rgb = override(pts, cast.triangle[idx])
        alb[mask] = rgb[mask]
    lambert = np.clip(nrm @ sun, 0.0, None)
    if shadows:
        lit_idx = np.flatnonzero(lambert > 0)
        if lit_idx.size:
            origins = pts[lit_idx] + _SHADOW_OFFSET_M * nrm[lit_idx]
            rays = np.hstack([origins, np.broadcast_to(sun, origins.shape)]).astype(np.float32)
            occluded = rc.test_occlusions(o3d.core.Tensor(rays, o3d.core.float32, o3d.core.Device("CPU:0")))
            lambert[lit_idx[occluded.numpy().astype(bool)]] = 0.0
    sky_light = ambient * (0.8 + 0.2 * np.clip(nrm[:, 2], -1.0, 1.0))
    light = sky_light + (1.0 - ambient) * lambert
    out[idx] = alb * light[:, None]
    return out
