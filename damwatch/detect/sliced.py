"""Sliced inference (SAHI: Akyon, Altinuc, Temizel, ICIP 2022) for tiny people in large frames.

A frame is cut into overlapping square tiles (the last tile of a row or column flush with
the frame's edge), the tiles are run through the detector in batches at their own
resolution, their detections moved to frame pixels, optionally joined by those of one
letterboxed pass over the whole frame (for people too large for a tile), and merged.

Each tile answers for its own share of the frame only (:func:`tile_owners`): a detection
is kept from the tile whose centre is nearest to the detection's, among the searched tiles
that hold it — between neighbours, the middle of their overlap. A person within an
overlap is then reported by the tile that sees it whole, and the pieces of people and of
structures cut by a tile's inner edge, which a detector takes for small person-sized
blobs, are dropped before the merge.

Merging is SAHI's: greedy by score, a detection matched to a kept one of the same class
when their intersection over the smaller box exceeds a threshold, and then either dropped
(``nms``) or merged into it, the kept box growing to the union (``nmm``, SAHI's default,
which mends a person cut by a tile edge in one tile and whole in the next).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from damwatch.detect.boxes import box_iou
from damwatch.detect.letterbox import PAD_VALUE, letterbox

__all__ = ["Predictor", "merge_detections", "sliced_predict", "tile_origins", "tile_owners", "tiles"]

Predictor = Callable[[Tensor], list[Tensor]]
"""A detector on a batch ``(N, 3, h, w)`` returning per image ``(n, 6)`` rows ``x0, y0, x1,
y1, score, class`` in that image's pixels."""


def tile_origins(length: int, tile: int, overlap: int) -> list[int]:
    """Start offsets along one axis: ``0, step, 2·step, …`` with ``step = tile − overlap``,
    the last moved back to ``length − tile`` so that it ends at the edge (one tile at 0
    when ``length ≤ tile``)."""
    if tile <= 0 or not 0 <= overlap < tile:
        raise ValueError(f"a tile of {tile} px needs an overlap in [0, {tile}), not {overlap}")
    if length <= tile:
        return [0]
    step = tile - overlap
    origins = list(range(0, length - tile, step))
    origins.append(length - tile)
    return origins


def tiles(height: int, width: int, tile: int, overlap_ratio: float) -> list[tuple[int, int]]:
    """Tile origins ``(x0, y0)``, pixels, row by row, covering a ``height × width`` frame."""
    overlap = round(tile * overlap_ratio)
    return [(x, y) for y in tile_origins(height, tile, overlap) for x in tile_origins(width, tile, overlap)]


def tile_owners(
    centres: Tensor, origins: Sequence[tuple[int, int]], tile: int, search: Sequence[bool]
) -> Tensor:
    """The tile that answers for each point: of the searched tiles that hold it, the one
    whose centre is nearest (the lowest index on a tie).

    Between two neighbouring tiles that is the middle of their overlap; beside a tile not
    searched, a searched tile answers up to its own edge.

    Parameters
    ----------
    centres
        ``(n, 2)`` points ``x, y``, frame pixels.
    origins, tile
        The tiles' top-left corners (:func:`tiles`) and side, pixels.
    search
        One flag per tile: the searched ones.

    Returns
    -------
    Tensor
        ``(n,)`` int64 indices into ``origins``; ``-1`` for a point no searched tile holds.
    """
    if len(centres) == 0 or len(origins) == 0:
        return torch.full((len(centres),), -1, dtype=torch.int64)
    corner = torch.tensor(origins, dtype=centres.dtype)  # (t, 2)
    d = centres[:, None, :] - corner[None, :, :]  # (n, t, 2): the point in each tile's pixels
    inside = ((d >= 0) & (d < tile)).all(-1) & torch.tensor(list(search), dtype=torch.bool)[None, :]
    dist = ((d - tile / 2) ** 2).sum(-1).masked_fill(~inside, float("inf"))
    owner = dist.argmin(1)
    return torch.where(inside.any(1), owner, torch.full_like(owner, -1))


def merge_detections(dets: Tensor, thres: float = 0.5, *, metric: str = "ios", mode: str = "nmm") -> Tensor:
    """Merge ``(n, 6)`` detections (``x0, y0, x1, y1, score, class``) from overlapping views.

    Parameters
    ----------
    thres
        Detections of one class overlapping a kept one by more than this (by ``metric``:
        ``ios`` or ``iou``) match it.
    mode
        ``nms``: matches are dropped; ``nmm``: the kept box becomes the union of itself and
        its matches (its score stays the highest), and grows on while the grown box
        matches more detections.

    Returns
    -------
    Tensor
        ``(k, 6)``, by decreasing score.
    """
    if mode not in ("nms", "nmm"):
        raise ValueError(f"merge mode must be 'nms' or 'nmm', not {mode!r}")
    if len(dets) == 0:
        return dets
    dets = dets[torch.argsort(dets[:, 4], descending=True, stable=True)]
    same = dets[:, 5, None] == dets[None, :, 5]
    match = (box_iou(dets[:, :4], dets[:, :4], metric=metric) > thres) & same
    free = torch.ones(len(dets), dtype=torch.bool)
    out = []
    for i in range(len(dets)):
        if not free[i]:
            continue
        free[i] = False
        row = dets[i].clone()
        group = match[i] & free
        while group.any():
            free &= ~group
            if mode == "nms":
                break
            members = torch.cat((row[None], dets[group]))
            row[:2] = members[:, :2].min(0).values
            row[2:4] = members[:, 2:4].max(0).values
            # the grown box may now match pieces the first one did not (a big person cut
            # into several tiles): match again against it
            grown = box_iou(row[None, :4], dets[:, :4], metric=metric)[0] > thres
            group = grown & (dets[:, 5] == row[5]) & free
        out.append(row)
    return torch.stack(out)


def sliced_predict(
    image: Tensor,
    predictor: Predictor,
    *,
    tile: int = 640,
    overlap_ratio: float = 0.2,
    batch: int = 8,
    full_frame: bool = False,
    full_frame_size: int | None = None,
    merge_thres: float = 0.5,
    merge_metric: str = "ios",
    merge_mode: str = "nmm",
    search: Sequence[bool] | None = None,
    own_share_only: bool = True,
) -> Tensor:
    """Detections ``(k, 6)`` in frame pixels of ``image (3, H, W)`` (float, 0–1).

    Parameters
    ----------
    predictor
        Runs on ``(N, 3, tile, tile)`` batches (and on the full-frame pass's
        ``(1, 3, s, s)``).
    tile, overlap_ratio
        Tile side, pixels, and the overlap of neighbouring tiles as a share of it. A frame
        smaller than a tile is padded (grey) to one.
    batch
        Tiles per predictor call.
    full_frame
        Also run the whole frame letterboxed to ``full_frame_size`` (default ``tile``).
    merge_thres, merge_metric, merge_mode
        Of :func:`merge_detections`.
    search
        One flag per tile of :func:`tiles` (of the padded frame): the tiles to run; ``None``:
        all (e.g. :func:`damwatch.detect.zones.tiles_to_search`).
    own_share_only
        Keep a tile's detection only when the tile answers for its centre
        (:func:`tile_owners`); ``False``: every tile's detections go to the merge.

    Raises
    ------
    ValueError
        ``search`` does not have one flag per tile.
    """
    _, h, w = image.shape
    if h < tile or w < tile:  # pad to a whole tile (right and bottom: coordinates stay)
        padded = torch.full((image.shape[0], max(h, tile), max(w, tile)), PAD_VALUE, dtype=image.dtype)
        padded[:, :h, :w] = image
        image = padded
    origins = tiles(image.shape[1], image.shape[2], tile, overlap_ratio)
    if search is not None and len(search) != len(origins):
        raise ValueError(f"{len(search)} search flags for the frame's {len(origins)} tiles")
    keep = list(search) if search is not None else [True] * len(origins)
    todo = [k for k, searched in enumerate(keep) if searched]
    found: list[Tensor] = []
    for start in range(0, len(todo), batch):
        chunk = todo[start : start + batch]
        crops = torch.stack([image[:, y : y + tile, x : x + tile] for x, y in (origins[k] for k in chunk)])
        for k, in_tile in zip(chunk, predictor(crops), strict=True):
            if len(in_tile):
                x, y = origins[k]
                mine = torch.ones(len(in_tile), dtype=torch.bool)
                if own_share_only:
                    # a box may reach past its tile: its centre is taken at the tile's edge
                    centres = ((in_tile[:, :2] + in_tile[:, 2:4]) / 2).clamp(0.0, tile - 1e-3)
                    mine = tile_owners(centres + in_tile.new_tensor([x, y]), origins, tile, keep) == k
                found.append(in_tile[mine] + in_tile.new_tensor([x, y, x, y, 0, 0]))
    if full_frame:
        size = full_frame_size or tile
        boxed, lb = letterbox(image[:, :h, :w], (size, size))
        dets = predictor(boxed[None])[0]
        if len(dets):
            dets = dets.clone()
            dets[:, :4] = lb.to_image(dets[:, :4])
            found.append(dets)
    if not found:
        return image.new_zeros(0, 6)
    all_dets = torch.cat(found)
    all_dets[:, [0, 2]] = all_dets[:, [0, 2]].clamp(0, w)
    all_dets[:, [1, 3]] = all_dets[:, [1, 3]].clamp(0, h)
    return merge_detections(all_dets, merge_thres, metric=merge_metric, mode=merge_mode)
