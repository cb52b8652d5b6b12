"""People and look-alike distractors, as small meshes placed on the twin's ground.

A person is a low-poly figure — legs, torso, arms, head — 1.55–1.90 m tall, standing or
walking, in clothes drawn from a palette (:class:`Clothing`): a top and trousers of
distinct colours, shoes, skin, hair or a hard hat; some are site workers in hi-vis
orange or yellow with retro-reflective bands, some wear a striped or short-sleeved top.
The clothes are a texture on the figure (:meth:`PlacedObject.albedo`, a function of the
body part and the height above the footpoint), not more triangles. A person is what
damwatch must find in UAV images from a few pixels to large. Distractors of similar
size — fence posts, bushes, boulders — are what a detector must *not* call a person.

Each object keeps its truth: the **footpoint** (where it stands on the surface, which
damwatch locates) and the **centre** of the body (the point the paper's laser method
aims at).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
from numpy.random import Generator
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BodyPart",
    "Clothing",
    "PlacedObject",
    "box_mesh",
    "draw_clothing",
    "make_distractor",
    "make_person",
    "merge_meshes",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]
ObjectKind = Literal["person", "post", "bush", "boulder"]

RGB = tuple[float, float, float]

# Display-referred albedos in [0, 1], like the terrain's (:mod:`damwatch.synth.texture`).
# The first three tables keep the lengths make_person has always drawn indices from, so
# that a person's draws from the caller's generator (and so every later draw) stay as
# they were.
_TOPS = np.array(
    [
        [0.88, 0.88, 0.86],  # white
        [0.07, 0.07, 0.08],  # black
        [0.10, 0.14, 0.30],  # navy
        [0.45, 0.46, 0.48],  # grey
        [0.70, 0.10, 0.10],  # red
        [0.28, 0.33, 0.18],  # olive
        [0.45, 0.62, 0.82],  # light blue
        [0.25, 0.36, 0.55],  # denim jacket
        [0.55, 0.45, 0.30],  # khaki
        [0.40, 0.10, 0.15],  # maroon
    ]
)
_TROUSERS = np.array(
    [
        [0.20, 0.30, 0.50],  # denim
        [0.10, 0.12, 0.20],  # dark navy
        [0.08, 0.08, 0.09],  # black
        [0.60, 0.53, 0.38],  # khaki
    ]
)
_SKIN = np.array([[0.87, 0.70, 0.58], [0.70, 0.51, 0.38], [0.42, 0.28, 0.19]])
_HIVIS = np.array([[0.98, 0.42, 0.05], [0.80, 0.95, 0.12], [0.97, 0.84, 0.08]])  # orange, lime, yellow
_WORK_TROUSERS = np.array([[0.10, 0.12, 0.20], [0.08, 0.08, 0.09], [0.30, 0.31, 0.30], [0.98, 0.42, 0.05]])
_HAIR = np.array(
    [[0.05, 0.04, 0.04], [0.18, 0.11, 0.06], [0.36, 0.24, 0.13], [0.72, 0.60, 0.38], [0.60, 0.60, 0.58]]
)
_HATS = np.array([[0.92, 0.92, 0.90], [0.95, 0.80, 0.08], [0.98, 0.45, 0.05], [0.15, 0.30, 0.70]])
_SHOES = np.array([[0.06, 0.05, 0.05], [0.22, 0.14, 0.08], [0.40, 0.40, 0.40]])
_REFLECTIVE: RGB = (0.80, 0.80, 0.78)
_WORKER_SHARE = 0.45
_STRIPED_SHARE = 0.2  # of the others' tops
_DISTINCT = 0.2  # least difference of top and trousers in some channel

# body proportions, shares of the height
_LEG_H, _TORSO_H, _HEAD_R = 0.47, 0.30, 0.065


class BodyPart(IntEnum):
    """Which part of a figure a triangle belongs to (:attr:`PlacedObject.parts`)."""

    LEG = 0
    ARM = 1
    TORSO = 2
    HEAD = 3


@dataclass(frozen=True)
class Clothing:
    """What a person wears, as colours and a pattern on the figure.

    Attributes
    ----------
    top, trousers, skin, shoes
        Albedo of the top (torso; arms unless ``sleeves`` says otherwise), trousers
        (legs), skin (face, hands, bare forearms) and shoes, RGB in [0, 1].
    sleeves
        Colour of the sleeves (a shirt under a vest differs from the vest).
    hair
        Colour of the top of the head: hair, or the hard hat where ``hard_hat``.
    hard_hat
        The head's top is a hard hat (wider than hair, down to the brow).
    pattern
        ``"plain"``; ``"hivis"``: two retro-reflective bands round the torso (and one
        round each upper arm); ``"stripes"``: horizontal stripes of ``stripe`` across
        the top and sleeves, 6 cm on, 6 cm off.
    stripe
        Colour of the bands or stripes.
    short_sleeves
        The forearms are bare (skin) below the elbow.
    worker
        A site worker (hi-vis top).
    """

    top: RGB
    trousers: RGB
    skin: RGB
    shoes: RGB
    sleeves: RGB
    hair: RGB
    hard_hat: bool
    pattern: Literal["plain", "hivis", "stripes"]
    stripe: RGB
    short_sleeves: bool
    worker: bool


def _rgb(a: FloatArray, shade: float = 1.0) -> RGB:
    r, g, b = (float(v) for v in np.clip(np.asarray(a, dtype=np.float64) * shade, 0.0, 1.0))
    return (r, g, b)


def draw_clothing(rng: Generator, top_index: int, trousers_index: int, skin_index: int) -> Clothing:
    """Draw a person's clothes.

    Parameters
    ----------
    rng
        Source of every draw beyond the three indices.
    top_index, trousers_index, skin_index
        Indices (drawn by :func:`make_person`) into the casual tops (10), trousers (4)
        and skin tones (3); the skin tone is blended toward the next one by a drawn share.

    Returns
    -------
    Clothing
        Top and trousers of distinct colours, at least 0.2 apart in some channel (a draw
        that would give two alike takes the next casual trousers colour that is not).
    """
    worker = bool(rng.random() < _WORKER_SHARE)
    shade = float(rng.uniform(0.9, 1.08))  # fabric and dye differ a little
    t = float(rng.random())
    skin = _SKIN[skin_index] + t * (_SKIN[min(skin_index + 1, len(_SKIN) - 1)] - _SKIN[skin_index])
    shoes = _SHOES[int(rng.integers(len(_SHOES)))]
    hair = _HAIR[int(rng.integers(len(_HAIR)))]
    casual = _TOPS[top_index]
    if worker:
        vest = bool(rng.random() < 0.5)  # a vest over a shirt, else a hi-vis jacket
        top = _HIVIS[int(rng.integers(len(_HIVIS)))]
        sleeves = casual if vest else top
        trousers = _WORK_TROUSERS[int(rng.integers(len(_WORK_TROUSERS)))]
        hard_hat = bool(rng.random() < 0.75)
        if hard_hat:
            hair = _HATS[int(rng.integers(len(_HATS)))]
        pattern: Literal["plain", "hivis", "stripes"] = "hivis" if rng.random() < 0.9 else "plain"
        stripe = np.asarray(_REFLECTIVE)
        short = False
    else:
        top, sleeves = casual, casual
        trousers = _TROUSERS[trousers_index]
        hard_hat = False
        pattern = "stripes" if rng.random() < _STRIPED_SHARE else "plain"
        stripe = _TOPS[(top_index + 1 + int(rng.integers(len(_TOPS) - 1))) % len(_TOPS)]
        short = bool(rng.random() < 0.5)
    for k in range(1, len(_TROUSERS) + 1):  # never one colour head to foot
        if float(np.abs(top - trousers).max()) >= _DISTINCT:
            break
        trousers = _TROUSERS[(trousers_index + k) % len(_TROUSERS)]
    return Clothing(
        top=_rgb(top, shade),
        trousers=_rgb(trousers, shade),
        skin=_rgb(skin),
        shoes=_rgb(shoes),
        sleeves=_rgb(sleeves, shade),
        hair=_rgb(hair),
        hard_hat=hard_hat,
        pattern=pattern,
        stripe=_rgb(stripe),
        short_sleeves=short,
        worker=worker,
    )


def _bands(z: FloatArray, centres: FloatArray, half_width_m: float) -> NDArray[np.bool_]:
    return np.asarray(np.any(np.abs(z[:, None] - centres[None, :]) <= half_width_m, axis=1))


def clothing_albedo(
    clothing: Clothing, parts: NDArray[np.uint8], height_above_foot_m: FloatArray, height_m: float
) -> FloatArray:
    """Albedo of points on a person's figure.

    Parameters
    ----------
    clothing
        What the person wears.
    parts
        :class:`BodyPart` of each point's triangle, shape (n,).
    height_above_foot_m
        Height of each point above the footpoint, metres, shape (n,).
    height_m
        The person's height, metres.

    Returns
    -------
    ndarray, shape (n, 3)
        RGB in [0, 1]: shoes below 7 % of the height, trousers on the legs above; the top
        on the torso, sleeves on the arms (bare forearms in short sleeves, hands below
        the sleeve), the pattern on both; skin on the face, hair or a hard hat on top.
    """
    z = np.asarray(height_above_foot_m, dtype=np.float64)
    h = height_m
    out = np.empty((z.shape[0], 3))
    leg, arm = parts == BodyPart.LEG, parts == BodyPart.ARM
    torso, head = parts == BodyPart.TORSO, parts == BodyPart.HEAD
    out[leg] = clothing.trousers
    out[leg & (z < 0.07 * h)] = clothing.shoes
    out[torso] = clothing.top
    out[arm] = clothing.sleeves
    leg_h, torso_h = _LEG_H * h, _TORSO_H * h
    arm_bottom = leg_h + 0.075 * torso_h  # see make_person: the arm hangs from the shoulder
    elbow = arm_bottom + 0.5 * 0.95 * torso_h
    wrist = elbow if clothing.short_sleeves else arm_bottom + 0.09 * h
    out[arm & (z < wrist)] = clothing.skin
    if clothing.pattern == "hivis":
        bands = _bands(z, leg_h + torso_h * np.array([0.3, 0.62]), 0.025)
        out[torso & bands] = clothing.stripe
        out[arm & _bands(z, np.array([leg_h + 0.78 * torso_h]), 0.022)] = clothing.stripe
    elif clothing.pattern == "stripes":
        on = np.floor((z - leg_h) / 0.06).astype(np.int64) % 2 == 1
        out[(torso | (arm & (z >= wrist))) & on] = clothing.stripe
    head_centre = leg_h + torso_h + _HEAD_R * h * 1.1
    cap = head_centre + (0.0 if clothing.hard_hat else 0.35) * _HEAD_R * h
    out[head] = clothing.skin
    out[head & (z >= cap)] = clothing.hair
    return out


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """A small mesh on the ground with its truth.

    Attributes
    ----------
    name
        Unique id (``P01`` for people, ``D01`` for distractors).
    kind
        ``person``, ``post``, ``bush`` or ``boulder``.
    vertices_m
        Local frame, shape (n_v, 3), metres.
    triangles
        Shape (n_t, 3).
    colours
        Albedo of each triangle in [0, 1], shape (n_t, 3).
    footpoint_m
        Where it stands on the surface, shape (3,).
    centre_m
        Centre of the body (half its height above the footpoint), shape (3,).
    height_m
        Overall height, metres.
    parts
        :class:`BodyPart` of each triangle of a person, shape (n_t,); ``None`` for others.
    clothing
        A person's clothes (the texture :meth:`albedo` paints); ``None`` for others.
    """

    name: str
    kind: ObjectKind
    vertices_m: FloatArray
    triangles: IntArray
    colours: FloatArray
    footpoint_m: FloatArray
    centre_m: FloatArray
    height_m: float
    parts: NDArray[np.uint8] | None = None
    clothing: Clothing | None = None

    def albedo(self, points_m: FloatArray, triangles: NDArray[np.int64]) -> FloatArray:
        """Colour of points on the object.

        Parameters
        ----------
        points_m
            Points on its surface, local frame, shape (n, 3), metres.
        triangles
            Index of each point's triangle in :attr:`triangles`, shape (n,).

        Returns
        -------
        ndarray, shape (n, 3)
            RGB albedo in [0, 1]: the clothing's texture on a person, the triangle's
            colour on anything else.
        """
        tri = np.asarray(triangles, dtype=np.int64)
        if self.clothing is None or self.parts is None:
            return np.asarray(self.colours[tri], dtype=np.float64)
        z = np.asarray(points_m, dtype=np.float64)[:, 2] - float(self.footpoint_m[2])
        return clothing_albedo(self.clothing, self.parts[tri], z, self.height_m)


def box_mesh(
    centre: FloatArray, size: tuple[float, float, float], yaw_rad: float
) -> tuple[FloatArray, IntArray]:
    """A closed box (12 triangles, outward normals) turned by ``yaw_rad`` about Z."""
    sx, sy, sz = (s / 2 for s in size)
    corners = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = corners @ rot.T + np.asarray(centre)
    t = np.array(
        [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ],
        dtype=np.int32,
    )
    return v, t


def _sphere(centre: FloatArray, radius: float, n: int = 6) -> tuple[FloatArray, IntArray]:
    """A low-poly UV sphere."""
    verts = [np.array([0.0, 0.0, -radius])]
    for i in range(1, n):
        phi = math.pi * i / n - math.pi / 2
        for j in range(2 * n):
            th = math.pi * j / n
            verts.append(
                radius * np.array([math.cos(phi) * math.cos(th), math.cos(phi) * math.sin(th), math.sin(phi)])
            )
    verts.append(np.array([0.0, 0.0, radius]))
    v = np.array(verts) + np.asarray(centre)
    tris = []
    m = 2 * n
    for j in range(m):
        tris.append([0, 1 + (j + 1) % m, 1 + j])
    for i in range(n - 2):
        a, b = 1 + i * m, 1 + (i + 1) * m
        for j in range(m):
            j1 = (j + 1) % m
            tris += [[a + j, a + j1, b + j], [a + j1, b + j1, b + j]]
    top = len(v) - 1
    last = 1 + (n - 2) * m
    for j in range(m):
        tris.append([last + j, last + (j + 1) % m, top])
    return v, np.array(tris, dtype=np.int32)


def merge_meshes(
    parts: Sequence[tuple[FloatArray, IntArray, ArrayLike]],
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Concatenate ``(vertices, triangles, colour (3,))`` parts into one coloured mesh."""
    vs, ts, cs = [], [], []
    offset = 0
    for v, t, colour in parts:
        vs.append(v)
        ts.append(t + offset)
        cs.append(np.broadcast_to(np.asarray(colour, dtype=np.float64), (len(t), 3)))
        offset += len(v)
    return np.concatenate(vs), np.concatenate(ts).astype(np.int32), np.concatenate(cs)


def make_person(
    name: str, footpoint_m: FloatArray, rng: Generator, *, walking: bool | None = None
) -> PlacedObject:
    """A person standing (or walking) at a footpoint, facing a random direction.

    Parameters
    ----------
    name
        Id of the person.
    footpoint_m
        Ground point under the person, local frame, shape (3,), metres.
    rng
        Source of height, build, pose and colours. It gives as many draws as it always
        has (7); the clothes' further draws come from a generator spawned from it
        (:meth:`numpy.random.Generator.spawn`), which does not advance it, so the
        caller's later draws (the next person's place …) are as they were.
    walking
        Legs apart in a stride; random when ``None``.
    """
    foot = np.asarray(footpoint_m, dtype=np.float64)
    height = float(rng.uniform(1.55, 1.90))
    yaw = float(rng.uniform(0, 2 * math.pi))
    stride = bool(rng.random() < 0.5) if walking is None else walking
    top_index = int(rng.integers(len(_TOPS)))
    trousers_index = int(rng.integers(len(_TROUSERS)))
    skin_index = int(rng.integers(len(_SKIN)))
    width = height * float(rng.uniform(0.22, 0.26))
    clothing = draw_clothing(_spawn(rng), top_index, trousers_index, skin_index)
    depth = width * 0.55
    leg_h = _LEG_H * height
    torso_h = _TORSO_H * height
    head_r = _HEAD_R * height
    c, s = math.cos(yaw), math.sin(yaw)
    fwd = np.array([-s, c, 0.0])
    side = np.array([c, s, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    parts = []
    kinds = []
    for k in (-1, 1):
        swing = (0.12 * height * k) if stride else 0.0
        leg_c = foot + side * (k * width / 4) + fwd * swing / 2 + up * leg_h / 2
        parts.append((*box_mesh(leg_c, (width * 0.4, depth * 0.8, leg_h), yaw), clothing.trousers))
        kinds.append(BodyPart.LEG)
        arm_c = (
            foot + side * (k * (width / 2 + width * 0.12)) - fwd * swing / 3 + up * (leg_h + torso_h * 0.55)
        )
        parts.append((*box_mesh(arm_c, (width * 0.2, depth * 0.6, torso_h * 0.95), yaw), clothing.sleeves))
        kinds.append(BodyPart.ARM)
    parts.append((*box_mesh(foot + up * (leg_h + torso_h / 2), (width, depth, torso_h), yaw), clothing.top))
    kinds.append(BodyPart.TORSO)
    parts.append((*_sphere(foot + up * (leg_h + torso_h + head_r * 1.1), head_r), clothing.skin))
    kinds.append(BodyPart.HEAD)
    v, t, col = merge_meshes(parts)
    part_ids = np.concatenate(
        [np.full(len(p[1]), kind, dtype=np.uint8) for p, kind in zip(parts, kinds, strict=True)]
    )
    return PlacedObject(name, "person", v, t, col, foot, foot + up * height / 2, height, part_ids, clothing)


def _spawn(rng: Generator) -> Generator:
    """A child generator of ``rng`` (its seed sequence's next child); ``rng``'s stream stays where it is."""
    return rng.spawn(1)[0]


def make_distractor(name: str, kind: ObjectKind, footpoint_m: FloatArray, rng: Generator) -> PlacedObject:
    """A person-sized thing that is not a person: a fence post, a bush or a boulder."""
    foot = np.asarray(footpoint_m, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0])
    yaw = float(rng.uniform(0, 2 * math.pi))
    if kind == "post":
        h = float(rng.uniform(1.1, 1.6))
        colour = np.array([0.85, 0.85, 0.80]) if rng.random() < 0.5 else np.array([0.45, 0.32, 0.20])
        v, t = box_mesh(foot + up * h / 2, (0.14, 0.14, h), yaw)
        return PlacedObject(
            name, kind, v, t, np.broadcast_to(colour, (len(t), 3)).copy(), foot, foot + up * h / 2, h
        )
    if kind == "bush":
        r = float(rng.uniform(0.5, 0.9))
        v, t = _sphere(foot + up * r * 0.8, r, n=5)
        v[:, 2] = np.maximum(v[:, 2], foot[2])
        colour = np.array([0.18, 0.38, 0.12]) * float(rng.uniform(0.8, 1.2))
        return PlacedObject(
            name, kind, v, t, np.broadcast_to(colour, (len(t), 3)).copy(), foot, foot + up * r, 1.8 * r
        )
    if kind == "boulder":
        r = float(rng.uniform(0.4, 0.8))
        v, t = _sphere(np.zeros(3), r, n=4)
        v = v * np.array([1.0, 0.85, 0.7]) + foot + up * r * 0.45  # a flattened stone, partly sunk
        v[:, 2] = np.maximum(v[:, 2], foot[2])
        colour = np.array([0.50, 0.48, 0.45]) * float(rng.uniform(0.8, 1.15))
        return PlacedObject(
            name, kind, v, t, np.broadcast_to(colour, (len(t), 3)).copy(), foot, foot + up * r * 0.6, 1.4 * r
        )
    raise ValueError(f"unknown distractor kind {kind!r}; use post, bush or boulder")
