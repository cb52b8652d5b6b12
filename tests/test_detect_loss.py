"""Assigner and losses on hand-made cases, and a tiny model that overfits one image."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from damwatch.detect.assigner import TaskAlignedAssigner
from damwatch.detect.boxes import ciou, xywh2xyxy
from damwatch.detect.layers import make_anchors
from damwatch.detect.loss import DetectionLoss, WiseIoU, dfl_loss, targets_per_image
from damwatch.detect.model import DetectionModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _t(*rows: tuple[float, ...]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


# ---------------------------------------------------------------- CIoU


def test_ciou_of_identical_boxes_is_one() -> None:
    boxes = _t((0, 0, 2, 3), (10, 5, 14, 30), (-3, -3, 3, 3))
    iou, c = ciou(boxes, boxes)
    torch.testing.assert_close(iou, torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close(c, torch.ones(3, dtype=torch.float64))


def test_ciou_by_hand() -> None:
    # same aspect: IoU = 2/6, centres 1 apart, enclosing 3 × 2 → ρ²/c² = 1/13, v = 0
    iou, c = ciou(_t((0, 0, 2, 2)), _t((1, 0, 3, 2)))
    assert iou.item() == pytest.approx(1 / 3)
    assert c.item() == pytest.approx(1 / 3 - 1 / 13)
    # aspect 1 vs 2: IoU = 4/8, ρ² = 1, c² = 4² + 2², v = 4/π² (atan 2 − atan 1)²
    iou, c = ciou(_t((0, 0, 2, 2)), _t((0, 0, 4, 2)))
    v = 4 / math.pi**2 * (math.atan(2) - math.atan(1)) ** 2
    alpha = v / (1 - 0.5 + v)
    assert iou.item() == pytest.approx(0.5)
    assert c.item() == pytest.approx(0.5 - 1 / 20 - alpha * v)
    # disjoint: IoU 0, centre term still pulls
    iou, c = ciou(_t((0, 0, 1, 1)), _t((3, 0, 4, 1)))
    assert iou.item() == pytest.approx(0, abs=1e-9)
    assert c.item() == pytest.approx(-9 / 17)


# ---------------------------------------------------------------- Wise-IoU v3


def test_wiou_v3_by_hand() -> None:
    w = WiseIoU(momentum=0.5).eval()
    loss = w(_t((0, 0, 2, 2)), _t((1, 0, 3, 2)))
    l_iou = 2 / 3
    beta = l_iou / 1.0  # the running mean starts at 1
    r = beta / (3 * 1.9 ** (beta - 3))
    assert loss.item() == pytest.approx(r * math.exp(1 / 13) * l_iou)
    assert w.iou_mean.item() == 1.0  # evaluation does not update


def test_wiou_running_mean_updates_in_training() -> None:
    w = WiseIoU(momentum=0.25).train()
    pred, target = _t((0, 0, 2, 2), (0, 0, 1, 1)), _t((1, 0, 3, 2), (0, 0, 1, 1))
    mean_l = (2 / 3 + 0) / 2
    w(pred, target)
    assert w.iou_mean.item() == pytest.approx(0.75 * 1 + 0.25 * mean_l)
    w(pred, target)
    assert w.iou_mean.item() == pytest.approx(0.75 * (0.75 + 0.25 * mean_l) + 0.25 * mean_l)
    assert "iou_mean" in w.state_dict()  # saved with a checkpoint


def test_wiou_focusing_is_non_monotonic() -> None:
    # r = β / (δ α^(β − δ)) rises to its peak at β = 1 / ln α and falls after; r(δ) = 1
    w = WiseIoU().eval()
    beta = torch.linspace(0.05, 10, 2000, dtype=torch.float64)
    r = beta / (3 * torch.pow(torch.tensor(1.9, dtype=torch.float64), beta - 3))
    assert beta[r.argmax()].item() == pytest.approx(1 / math.log(1.9), abs=0.01)
    assert (r[-1] < r.max() / 2).item()
    w.iou_mean.fill_(2 / 3 / 3)  # β = 3 for the pair below → r = 1
    loss = w(_t((0, 0, 2, 2)), _t((1, 0, 3, 2)))
    assert loss.item() == pytest.approx(math.exp(1 / 13) * 2 / 3)


def test_wiou_distance_attention_uses_a_detached_enclosing_box() -> None:
    w = WiseIoU().eval()
    pred = torch.tensor([[0.5, 0.0, 2.5, 2.0]], dtype=torch.float64, requires_grad=True)
    target = _t((1, 0, 3, 2))
    w(pred, target).sum().backward()
    assert pred.grad is not None
    # the same loss with the enclosing box as a constant gives the same gradient
    p2 = pred.detach().clone().requires_grad_(True)
    iou, _ = ciou(p2, target)
    cx = (p2[:, 0] + p2[:, 2]) / 2
    r_wiou = torch.exp((cx - 2.0) ** 2 / (2.5**2 + 2.0**2))  # W_g = 2.5, H_g = 2 held fixed
    beta = (1 - iou).detach()
    (beta / (3 * 1.9 ** (beta - 3)) * r_wiou * (1 - iou)).sum().backward()
    torch.testing.assert_close(pred.grad, p2.grad)


# ---------------------------------------------------------------- DFL


def test_dfl_loss_splits_between_the_two_nearest_bins() -> None:
    logits = torch.randn(1, 4, 16, generator=torch.Generator().manual_seed(0))
    target = torch.tensor([[2.25, 0.0, 7.5, 14.0]])
    expected = torch.stack(
        [
            0.75 * F.cross_entropy(logits[0, 0], torch.tensor(2))
            + 0.25 * F.cross_entropy(logits[0, 0], torch.tensor(3)),
            F.cross_entropy(logits[0, 1], torch.tensor(0)),
            0.5 * F.cross_entropy(logits[0, 2], torch.tensor(7))
            + 0.5 * F.cross_entropy(logits[0, 2], torch.tensor(8)),
            F.cross_entropy(logits[0, 3], torch.tensor(14)),
        ]
    ).mean()
    torch.testing.assert_close(dfl_loss(logits, target)[0], expected)
    sharp = torch.full((1, 4, 16), -30.0)
    sharp[0, torch.arange(4), torch.tensor([0, 3, 9, 15])] = 30.0
    assert dfl_loss(sharp, torch.tensor([[0.0, 3.0, 9.0, 14.99]]))[0] < 0.2


# ---------------------------------------------------------------- assigner


def _grid(n: int = 8, stride: float = 8.0) -> torch.Tensor:
    points, s = make_anchors([torch.zeros(1, 1, n, n)], torch.tensor([stride]))
    return points * s  # (n², 2) pixels: 4, 12, 20, …


def _anchor(points: torch.Tensor, x: float, y: float) -> int:
    return int(((points[:, 0] == x) & (points[:, 1] == y)).nonzero()[0, 0])


def test_assigner_takes_the_best_aligned_anchors_and_normalises_their_targets() -> None:
    points = _grid()
    a = len(points)
    # every anchor predicts a 24 × 24 box around itself, score 0.5
    pd_boxes = torch.cat((points - 12, points + 12), 1)[None]
    pd_scores = torch.full((1, a, 2), 0.5)
    gt = torch.tensor([[[0.0, 0.0, 24.0, 24.0]]])
    out = TaskAlignedAssigner(nc=2, topk=5)(
        pd_scores, pd_boxes, points, torch.tensor([[[1.0]]]), gt, torch.ones(1, 1, 1, dtype=torch.bool)
    )
    centre = _anchor(points, 12, 12)  # predicts the GT exactly: IoU 1
    neighbours = {_anchor(points, x, y) for x, y in ((4, 12), (20, 12), (12, 4), (12, 20))}  # IoU 1/2
    assert set(out.fg_mask[0].nonzero().flatten().tolist()) == {centre, *neighbours}
    assert (out.labels[0, out.fg_mask[0]] == 1).all()
    torch.testing.assert_close(out.boxes[0, centre], gt[0, 0])
    assert out.scores[0, centre].tolist() == pytest.approx([0.0, 1.0])
    for n in neighbours:  # t / max t · max IoU = 0.5⁶
        assert out.scores[0, n].tolist() == pytest.approx([0.0, 0.5**6])
    assert out.scores[0, ~out.fg_mask[0]].abs().sum() == 0


def test_assigner_gives_a_shared_anchor_to_the_gt_it_overlaps_most() -> None:
    points = _grid()
    a = len(points)
    pd_boxes = torch.tensor([[1000.0, 1000.0, 1001.0, 1001.0]]).repeat(2, a, 1)  # overlap nothing …
    shared = _anchor(points, 12, 12)
    pd_boxes[0, shared] = torch.tensor([4.0, 4.0, 28.0, 28.0])  # … except here
    pd_scores = torch.full((2, a, 2), 0.5)
    # image 0: GT 0 (IoU 0.53 with the shared anchor's box) and GT 1 (IoU 0.33), one padded slot;
    # image 1: no GT at all
    gt_boxes = torch.tensor([[[0.0, 0.0, 24.0, 24.0], [8.0, 8.0, 40.0, 40.0], [0, 0, 0, 0]], [[0.0] * 4] * 3])
    gt_labels = torch.tensor([[[0.0], [1.0], [0.0]], [[0.0], [0.0], [0.0]]])
    mask = torch.tensor([[[True], [True], [False]], [[False]] * 3])
    out = TaskAlignedAssigner(nc=2, topk=1)(pd_scores, pd_boxes, points, gt_labels, gt_boxes, mask)
    assert out.fg_mask[0].nonzero().flatten().tolist() == [shared]
    assert out.gt_index[0, shared] == 0 and out.labels[0, shared] == 0
    torch.testing.assert_close(out.boxes[0, shared], gt_boxes[0, 0])
    assert not out.fg_mask[1].any() and out.scores[1].sum() == 0


def test_assigner_needs_centres_inside_the_gt() -> None:
    points = _grid()
    a = len(points)
    pd_boxes = torch.cat((points - 4, points + 4), 1)[None]
    gt = torch.tensor(
        [[[5.0, 5.0, 11.0, 11.0], [12.0, 12.0, 20.0, 20.0]]]
    )  # no centre inside; centre on the edge
    out = TaskAlignedAssigner(nc=1, topk=10)(
        torch.full((1, a, 1), 0.9),
        pd_boxes,
        points,
        torch.zeros(1, 2, 1),
        gt,
        torch.ones(1, 2, 1, dtype=torch.bool),
    )
    assert not out.fg_mask.any()


def test_targets_per_image_pads() -> None:
    t = torch.tensor([[1, 0, 1, 2, 3, 4], [1, 0, 5, 6, 7, 8], [0, 0, 9, 9, 10, 10]], dtype=torch.float32)
    labels, boxes, mask = targets_per_image(t, 3)
    assert labels.shape == (3, 2, 1) and mask[:, :, 0].tolist() == [
        [True, False],
        [True, True],
        [False, False],
    ]
    assert boxes[1, 1].tolist() == [5, 6, 7, 8]
    _, boxes, mask = targets_per_image(torch.zeros(0, 6), 2)
    assert boxes.shape == (2, 0, 4) and mask.shape == (2, 0, 1)


# ---------------------------------------------------------------- overfitting one image

TINY = {
    "scales": {"t": [1.0, 1.0, 64]},
    "backbone": [
        [-1, 1, "Conv", [16, 3, 2]],
        [-1, 1, "Conv", [32, 3, 2]],
        [-1, 1, "C2f", [32, True]],
        [-1, 1, "Conv", [32, 3, 2]],
    ],
    "head": [[[-1], 1, "Detect", ["nc"]]],
}


def _image() -> tuple[torch.Tensor, torch.Tensor]:
    img = torch.full((1, 3, 64, 64), 0.3)
    img[:, :, 16:48, 20:36] = torch.tensor([0.9, 0.2, 0.1]).view(1, 3, 1, 1)  # a red "person"
    return img, torch.tensor([[0.0, 0.0, 20.0, 16.0, 36.0, 48.0]])


def _overfit(box_loss: str, steps: int) -> tuple[list[float], list[float], DetectionModel]:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = DetectionModel(TINY, "t", nc=1)
    model.train()
    crit = DetectionLoss(1, model.stride, box_loss=box_loss)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    img, targets = _image()
    losses, box_losses = [], []
    for _ in range(steps):
        opt.zero_grad()
        loss, parts = crit(model(img), targets)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        box_losses.append(parts[0].item())
    return losses, box_losses, model.eval()


@pytest.mark.parametrize("box_loss", ["ciou", "wiou3"])
def test_a_tiny_model_overfits_one_image(box_loss: str) -> None:
    # The total starts low (the soft targets are ~0 while the predicted IoU is) and the DFL
    # term has a floor (the entropy of a target between two bins), so the test asks for the
    # box term to fall tenfold from its peak in 200 Adam steps, and for the found box.
    losses, box_losses, model = _overfit(box_loss, 200)
    assert all(math.isfinite(v) for v in losses)
    assert box_losses[-1] < max(box_losses) / 10, (max(box_losses), box_losses[-1])
    img, targets = _image()
    with torch.no_grad():
        pred = model.predict(img)[0]  # (5, A)
    best = int(pred[4].argmax())
    box = xywh2xyxy(pred[:4, best])
    assert pred[4, best] > 0.5
    assert ciou(box, targets[0, 2:])[0] > 0.8
    assert _overfit(box_loss, 5)[0] == losses[:5]  # seeded and deterministic on CPU


def test_loss_without_targets_is_only_classification() -> None:
    with torch.random.fork_rng():
        torch.manual_seed(1)
        model = DetectionModel(TINY, "t", nc=1)
    loss, parts = DetectionLoss(1, model.stride)(model(torch.rand(2, 3, 64, 64)), torch.zeros(0, 6))
    assert parts[0] == 0 and parts[2] == 0 and parts[1] > 0
    assert loss.item() == pytest.approx(2 * parts.sum().item())


def test_unknown_box_loss_is_refused() -> None:
    with pytest.raises(ValueError, match="'ciou' or 'wiou3'"):
        DetectionLoss(1, torch.tensor([8.0]), box_loss="giou")
