"""Zone-aware tiling: a tile is searched when it can show someone in a fence zone."""

from __future__ import annotations

import numpy as np
import pytest

from damwatch.camera import Pose, h20t_wide, project
from damwatch.damconfig import FenceZone
from damwatch.detect.sliced import sliced_predict, tiles
from damwatch.detect.zones import PERSON_HEIGHT_M, tiles_to_search, zone_outlines
from damwatch.fence.zones import Fence
from damwatch.localise.surface import Surface

TILE = 320


def _ground(z: float = 100.0, half: float = 200.0) -> Surface:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return Surface.from_mesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def _zones(*squares: tuple[float, float, float]) -> list:
    zones = [
        FenceZone(
            name=f"z{k}",
            rule="alarm",
            polygon=[(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h)],
        )
        for k, (x, y, h) in enumerate(squares)
    ]
    return list(Fence.from_zones(zones).zones)


def test_a_nadir_frame_searches_the_tiles_over_the_zone_and_skips_the_rest() -> None:
    cam = h20t_wide().scaled(2028)  # 1014 px high
    pose = Pose.from_gimbal([0.0, 0.0, 160.0], 0.0, -90.0)  # 60 m above the ground
    surface = _ground()
    outlines = zone_outlines(_zones((0.0, 0.0, 3.0)), surface)
    assert outlines is not None and len(outlines) == 1
    ring = outlines[0]
    assert np.allclose(ring[: len(ring) // 2, 2], 100.0) and np.allclose(
        ring[len(ring) // 2 :, 2], 100 + PERSON_HEIGHT_M
    )
    origins = tiles(cam.height, cam.width, TILE, 0.2)
    keep = tiles_to_search(origins, TILE, cam, pose, outlines, margin_px=0.0)
    uv, _, _ = project(cam, pose, ring)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    for (x, y), k in zip(origins, keep, strict=True):
        meets = x <= hi[0] and x + TILE >= lo[0] and y <= hi[1] and y + TILE >= lo[1]
        assert k == meets, (x, y)
    assert 0 < sum(keep) < len(keep)


def test_unknown_cases_search_every_tile() -> None:
    cam = h20t_wide().scaled(1014)
    origins = tiles(cam.height, cam.width, TILE, 0.2)
    pose = Pose.from_gimbal([0.0, 0.0, 160.0], 0.0, -90.0)
    assert tiles_to_search(origins, TILE, cam, pose, None) == [True] * len(origins)
    # a zone off the surface model: its heights are not known
    assert zone_outlines(_zones((500.0, 0.0, 3.0)), _ground()) is None
    # a zone reaching behind a camera that looks at the horizon
    level = Pose.from_gimbal([0.0, 0.0, 102.0], 0.0, 0.0)
    around = zone_outlines(_zones((0.0, 0.0, 20.0)), _ground())
    assert tiles_to_search(origins, TILE, cam, level, around) == [True] * len(origins)
    # no zone at all: nothing to search for the fence
    assert tiles_to_search(origins, TILE, cam, pose, []) == [False] * len(origins)


def test_the_sliced_pass_runs_only_the_flagged_tiles() -> None:
    import torch

    seen: list[int] = []

    def predictor(batch: torch.Tensor) -> list[torch.Tensor]:
        seen.append(len(batch))
        return [torch.zeros(0, 6) for _ in batch]

    image = torch.rand(3, 600, 900)
    origins = tiles(600, 900, TILE, 0.2)
    flags = [k % 2 == 0 for k in range(len(origins))]
    sliced_predict(image, predictor, tile=TILE, search=flags)
    assert sum(seen) == sum(flags)
    with pytest.raises(ValueError, match="search flags"):
        sliced_predict(image, predictor, tile=TILE, search=flags[:-1])
