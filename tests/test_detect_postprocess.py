"""Post-processing: torch NMS against a brute-force reference, letterboxing, and sliced
inference that finds a person straddling a tile border once (each tile answering for its
own share of the frame)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from damwatch.detect.boxes import box_iou
from damwatch.detect.letterbox import PAD_VALUE, letterbox
from damwatch.detect.model import build_model
from damwatch.detect.nms import batched_nms, nms, non_max_suppression
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.sliced import merge_detections, sliced_predict, tile_origins, tile_owners, tiles

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _reference_nms(boxes: np.ndarray, scores: np.ndarray, thr: float, metric: str = "iou") -> list[int]:
    """The textbook loop, one pair at a time."""

    def overlap(a: np.ndarray, b: np.ndarray) -> float:
        iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
        ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
        inter = iw * ih
        area_a = (a[2] - a[0]) * (a[3] - a[1])
        area_b = (b[2] - b[0]) * (b[3] - b[1])
        return inter / (area_a + area_b - inter) if metric == "iou" else inter / min(area_a, area_b)

    order = list(np.argsort(-scores, kind="stable"))
    keep: list[int] = []
    for i in order:
        if all(overlap(boxes[i], boxes[k]) <= thr for k in keep):
            keep.append(int(i))
    return keep


def _random_boxes(seed: int, n: int, extent: float = 200.0) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, extent, (n, 2))
    wh = rng.uniform(5, 60, (n, 2))
    return torch.tensor(np.hstack([xy, xy + wh])), torch.tensor(rng.uniform(0, 1, n))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("thr", "metric"), [(0.5, "iou"), (0.3, "iou"), (0.7, "iou"), (0.5, "ios")])
def test_nms_equals_the_brute_force_reference(seed: int, thr: float, metric: str) -> None:
    boxes, scores = _random_boxes(seed, 150)
    keep = nms(boxes, scores, thr, metric=metric).tolist()
    assert keep == _reference_nms(boxes.numpy(), scores.numpy(), thr, metric)


@pytest.mark.parametrize("seed", range(4))
def test_class_aware_nms_is_nms_per_class(seed: int) -> None:
    boxes, scores = _random_boxes(seed, 120, extent=100)
    classes = torch.tensor(np.random.default_rng(seed + 10).integers(0, 3, 120))
    keep = set(batched_nms(boxes, scores, classes, 0.5).tolist())
    expected = set()
    for c in range(3):
        idx = (classes == c).nonzero().flatten()
        sub = _reference_nms(boxes[idx].numpy(), scores[idx].numpy(), 0.5)
        expected |= {int(idx[i]) for i in sub}
    assert keep == expected


def test_nms_on_known_boxes() -> None:
    boxes = torch.tensor([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10.0]])
    scores = torch.tensor([0.9, 0.95, 0.5, 0.2])
    # box 1 (best) suppresses 0 (IoU 9/11) and 3 (IoU 9/11); box 2 stands alone
    assert nms(boxes, scores, 0.5).tolist() == [1, 2]
    assert nms(boxes, scores, 0.9).tolist() == [1, 0, 2]  # 0 and 3 are identical: IoU 1 > 0.9
    assert nms(boxes[:0], scores[:0], 0.5).tolist() == []
    # different classes never suppress each other
    assert sorted(batched_nms(boxes, scores, torch.tensor([0, 1, 0, 0]), 0.5).tolist()) == [0, 1, 2]


def test_non_max_suppression_on_decoded_output() -> None:
    # (B = 1, 4 + nc = 6, A = 4): xywh, then two class scores
    pred = torch.tensor(
        [
            [50, 50, 20, 40, 0.9, 0.1],
            [51, 50, 20, 40, 0.2, 0.8],  # same place, other class
            [52, 51, 20, 40, 0.7, 0.0],  # suppressed by the first
            [150, 50, 10, 10, 0.1, 0.2],  # below the threshold
        ]
    ).T[None]
    (out,) = non_max_suppression(pred, 0.25, 0.5)
    assert out[:, 4].tolist() == pytest.approx([0.9, 0.8])
    assert out[:, 5].tolist() == [0, 1]
    assert out[0, :4].tolist() == [40, 30, 60, 70]
    (agn,) = non_max_suppression(pred, 0.25, 0.5, agnostic=True)
    assert len(agn) == 1
    (one,) = non_max_suppression(pred, 0.25, 0.5, max_det=1)
    assert len(one) == 1
    (none,) = non_max_suppression(pred, 0.95, 0.5)
    assert none.shape == (0, 6)


def test_letterbox_round_trip() -> None:
    img = torch.rand(3, 50, 100, generator=torch.Generator().manual_seed(0))
    out, lb = letterbox(img, (64, 64))
    assert out.shape == (3, 64, 64)
    assert lb.scale == pytest.approx(0.64) and lb.pad_x == 0 and lb.pad_y == 16
    assert (out[:, :16] == PAD_VALUE).all() and (out[:, 48:] == PAD_VALUE).all()
    boxes = torch.tensor([[10.0, 5.0, 30.0, 45.0], [0.0, 0.0, 100.0, 50.0]])
    torch.testing.assert_close(lb.to_image(lb.to_input(boxes)), boxes)
    assert lb.to_input(boxes)[1].tolist() == pytest.approx([0, 16, 64, 48])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 700), st.integers(1, 700), st.integers(16, 256), st.floats(0.0, 0.6))
def test_tiles_cover_the_frame_with_the_overlap(h: int, w: int, tile: int, ratio: float) -> None:
    origins = tiles(h, w, tile, ratio)
    covered = np.zeros((max(h, tile), max(w, tile)), dtype=bool)
    for x, y in origins:
        assert x >= 0 and y >= 0 and (x + tile <= w or x == 0) and (y + tile <= h or y == 0)
        covered[y : y + tile, x : x + tile] = True
    assert covered[:h, :w].all()
    overlap = round(tile * ratio)
    xs = tile_origins(w, tile, overlap)
    assert all(b - a <= tile - overlap for a, b in itertools.pairwise(xs))
    assert len(set(origins)) == len(origins)


def test_tile_overlap_must_be_smaller_than_the_tile() -> None:
    with pytest.raises(ValueError, match="overlap"):
        tile_origins(100, 32, 32)


def _blob_predictor(images: torch.Tensor) -> list[torch.Tensor]:
    """A stand-in detector: each bright blob's bounding box, score by its visible area."""
    out = []
    for img in images:
        labels, _ = ndimage.label(img[0].numpy() > 0.5)
        rows = []
        for sl in ndimage.find_objects(labels):
            ys, xs = sl
            area = (xs.stop - xs.start) * (ys.stop - ys.start)
            rows.append([xs.start, ys.start, xs.stop, ys.stop, min(0.99, area / 1000), 0.0])
        out.append(torch.tensor(rows, dtype=torch.float32).reshape(-1, 6))
    return out


def _frame(people: list[tuple[int, int, int, int]], h: int = 200, w: int = 300) -> torch.Tensor:
    img = torch.full((3, h, w), 0.2)
    for x0, y0, x1, y1 in people:
        img[0, y0:y1, x0:x1] = 0.9
    return img


def test_a_person_straddling_a_tile_border_is_found_once() -> None:
    # tiles of 128 with 32 px overlap start at x = 0, 96, 172: the person (x 110–130) is cut
    # by the first tile's right edge and whole in the second
    person = (110, 60, 130, 100)
    img = _frame([person])
    assert tile_origins(300, 128, 32) == [0, 96, 172]
    dets = sliced_predict(img, _blob_predictor, tile=128, overlap_ratio=0.25)
    assert len(dets) == 1
    assert dets[0, :4].tolist() == list(person)
    # the first tile's cut piece (x 110–128, centre 119) lies in the second tile's share
    # (from x 112, the middle of their overlap): dropped before any merge
    origins = tiles(200, 300, 128, 0.25)
    for x, owner in ((111.9, 0), (112.1, 1), (119.0, 1)):
        assert tile_owners(torch.tensor([[x, 80.0]]), origins, 128, [True] * len(origins)).item() == owner
    unmerged = sliced_predict(img, _blob_predictor, tile=128, overlap_ratio=0.25, merge_thres=1.0)
    assert unmerged[:, :4].tolist() == [list(map(float, person))]
    # without the shares, the four tiles that see it (two columns, two rows: three of them
    # cut it) report four people, unless the merge joins them
    raw = sliced_predict(
        img, _blob_predictor, tile=128, overlap_ratio=0.25, merge_thres=1.0, own_share_only=False
    )
    assert len(raw) == 4
    merged = sliced_predict(img, _blob_predictor, tile=128, overlap_ratio=0.25, own_share_only=False)
    assert merged[:, :4].tolist() == [list(map(float, person))]


def test_beside_a_tile_not_searched_a_tile_answers_up_to_its_own_edge() -> None:
    person = (110, 60, 126, 100)  # centre x 118: the second tile's share when both are searched
    img = _frame([person])
    n = len(tiles(200, 300, 128, 0.25))
    both = sliced_predict(img, _blob_predictor, tile=128, overlap_ratio=0.25)
    assert both[:, :4].tolist() == [list(map(float, person))]
    # search only the first tile of each row: it sees the person whole and answers for it
    first_only = [k % 3 == 0 for k in range(n)]
    alone = sliced_predict(img, _blob_predictor, tile=128, overlap_ratio=0.25, search=first_only)
    assert alone[:, :4].tolist() == [list(map(float, person))]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 700),
    st.integers(1, 700),
    st.sampled_from([64, 128, 320]),
    st.sampled_from([0.0, 0.1, 0.2, 0.5]),
    st.integers(0, 2**16 - 1),
)
def test_a_point_of_a_searched_tile_belongs_to_the_nearest_searched_tile_holding_it(
    h: int, w: int, tile: int, overlap: float, bits: int
) -> None:
    h, w = max(h, tile), max(w, tile)
    origins = tiles(h, w, tile, overlap)
    search = [bool(bits >> (k % 16) & 1) for k in range(len(origins))]
    points = torch.from_numpy(np.random.default_rng(bits).uniform(0, (w, h), (50, 2)))
    owners = tile_owners(points, origins, tile, search)
    corner = torch.tensor(origins, dtype=points.dtype)
    holds = (((points[:, None] - corner[None]) >= 0) & ((points[:, None] - corner[None]) < tile)).all(-1)
    holds &= torch.tensor(search)[None]
    for p, k, row in zip(points, owners.tolist(), holds, strict=True):
        if not row.any():
            assert k == -1  # in no searched tile: nobody answers
            continue
        assert row[k]  # a searched tile that holds it …
        dist = ((p - corner - tile / 2) ** 2).sum(-1)
        assert dist[k] == dist[row].min()  # … the nearest of those


def test_neighbours_in_different_tiles_stay_two_and_big_people_need_the_full_frame() -> None:
    people = [(20, 20, 40, 60), (60, 20, 80, 60)]
    dets = sliced_predict(_frame(people), _blob_predictor, tile=128, overlap_ratio=0.25)
    assert sorted(d[:4].tolist() for d in dets) == [list(map(float, p)) for p in people]
    big = (20, 10, 280, 190)  # larger than any tile
    sliced = sliced_predict(_frame([big]), _blob_predictor, tile=128, overlap_ratio=0.25, merge_mode="nms")
    assert (box_iou(sliced[:, :4], torch.tensor([big], dtype=torch.float32)) < 0.5).all()
    full = sliced_predict(_frame([big]), _blob_predictor, tile=128, overlap_ratio=0.25, full_frame=True)
    assert len(full) == 1
    assert box_iou(full[:, :4], torch.tensor([big], dtype=torch.float32)).item() > 0.95


def test_small_frames_and_empty_results() -> None:
    img = _frame([(5, 5, 15, 25)], h=40, w=50)  # smaller than a tile: padded
    dets = sliced_predict(img, _blob_predictor, tile=64)
    assert dets[:, :4].tolist() == [[5, 5, 15, 25]]
    assert sliced_predict(_frame([]), _blob_predictor, tile=128).shape == (0, 6)
    assert merge_detections(torch.zeros(0, 6)).shape == (0, 6)
    with pytest.raises(ValueError, match="'nms' or 'nmm'"):
        merge_detections(torch.zeros(1, 6), mode="wbf")


def test_a_real_model_runs_sliced_in_batches() -> None:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = build_model("yolov8", "n", nc=1)
    calls: list[int] = []
    pred = ModelPredictor(model, conf_thres=0.0, max_det=5)

    def counting(images: torch.Tensor) -> list[torch.Tensor]:
        calls.append(images.shape[0])
        return pred(images)

    dets = sliced_predict(torch.rand(3, 100, 150), counting, tile=64, overlap_ratio=0.2, batch=3)
    assert calls == [3, 3]  # 2 rows × 3 columns of tiles
    assert dets.shape[1] == 6 and len(dets) > 0
    assert (dets[:, [0, 2]] >= 0).all() and (dets[:, [0, 2]] <= 150).all()
    assert model.training  # the predictor put it back
