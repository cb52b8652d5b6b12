"""Detection over a folder: whole images and sliced frames, a corrupt image skipped and named,
label files the fence's reader takes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy import ndimage

from damwatch.detect.infer import predict_folder, predict_image
from damwatch.errors import InputFileError
from damwatch.localise.detections import read_yolo_folder


def _blobs(images: torch.Tensor) -> list[torch.Tensor]:
    """A stand-in detector: bright red blobs' boxes, score 0.9."""
    out = []
    for img in images:
        labels, _ = ndimage.label(((img[0] > 0.6) & (img[1] < 0.3)).numpy())
        rows = [[s[1].start, s[0].start, s[1].stop, s[0].stop, 0.9, 0] for s in ndimage.find_objects(labels)]
        out.append(torch.tensor(rows, dtype=torch.float32).reshape(-1, 6))
    return out


def _write(path: Path, size: tuple[int, int], rect: tuple[int, int, int, int]) -> None:
    h, w = size
    img = np.full((h, w, 3), 80, np.uint8)
    x0, y0, x1, y1 = rect
    img[y0:y1, x0:x1] = (20, 20, 240)  # BGR red
    cv2.imwrite(str(path), img)


def test_whole_images_map_back_to_their_pixels() -> None:
    img = torch.full((3, 100, 200), 0.2)
    img[0, 40:60, 50:58] = 0.95
    dets = predict_image(img, _blobs, imgsz=64)
    assert dets.shape == (1, 6)
    assert dets[0, :4].tolist() == pytest.approx([50, 40, 58, 60], abs=3.2)  # one 64-px cell = 3.125 px


def test_a_folder_with_a_corrupt_image(tmp_path: Path) -> None:
    images = tmp_path / "images"
    images.mkdir()
    _write(images / "a.png", (120, 160), (30, 40, 40, 80))
    _write(images / "b.png", (300, 400), (200, 100, 212, 130))
    (images / "c.jpg").write_bytes(b"\xff\xd8\xff garbage")
    (images / "notes.txt").write_text("ignored")
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "c.txt").write_text(
        "0 0.5 0.5 0.1 0.1 0.9\n"
    )  # an earlier pass's: c.jpg is unreadable now
    res = predict_folder(images, tmp_path / "labels", _blobs, sliced=True, tile=128, overlap_ratio=0.25)
    assert sorted(res.detections) == ["a.png", "b.png"]
    assert list(res.skipped) == ["c.jpg"] and "cannot decode" in res.skipped["c.jpg"]
    assert res.detections["b.png"][:, :4].tolist() == [[200, 100, 212, 130]]
    assert sorted(p.name for p in (tmp_path / "labels").iterdir()) == ["a.txt", "b.txt"]
    found, bad = read_yolo_folder(tmp_path / "labels", res.sizes)
    assert not bad
    assert found["a.png"][0].box_px == pytest.approx((30, 40, 40, 80), abs=1e-3)
    assert found["b.png"][0].score == pytest.approx(0.9)
    with pytest.raises(InputFileError, match="no such folder"):
        predict_folder(tmp_path / "none", tmp_path / "labels", _blobs)


def _scored(images: torch.Tensor) -> list[torch.Tensor]:
    """:func:`_blobs`, scoring a blob by its redness (0.95 red: 0.9; 0.7 red: 0.3)."""
    out = []
    for img, found in zip(images, _blobs(images), strict=True):
        for row in found:
            x0, y0, x1, y1 = (int(v) for v in row[:4])
            row[4] = 0.9 if float(img[0, y0:y1, x0:x1].mean()) > 0.8 else 0.3
        out.append(found)
    return out


@pytest.mark.parametrize("sliced", [False, True])
def test_min_score_keeps_the_confident_detections(sliced: bool) -> None:
    img = torch.full((3, 200, 300), 0.2)
    img[0, 40:60, 50:58] = 0.95  # a confident one
    img[0, 120:150, 200:210] = 0.7  # a doubtful one
    kw = {"imgsz": 128, "sliced": sliced, "tile": 128, "overlap_ratio": 0.2, "full_frame": False}
    every = predict_image(img, _scored, **kw)
    kept = predict_image(img, _scored, min_score=0.5, **kw)
    assert sorted(every[:, 4].tolist()) == pytest.approx([0.3, 0.9])
    assert kept[:, 4].tolist() == pytest.approx([0.9]) and kept[0, :4].tolist() == pytest.approx(
        [50, 40, 58, 60], abs=3.2
    )
