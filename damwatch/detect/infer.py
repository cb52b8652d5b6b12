"""Detection over a folder of images: whole images letterboxed, or full frames sliced.

Each image is read (bounded in pixels), run through a :data:`~damwatch.detect.sliced.Predictor`
and its detections written as ``LABELS/<stem>.txt`` (:mod:`damwatch.detect.output`). An
image that cannot be read is skipped and named with the reason; the others are still done.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor

from damwatch.dataset import label_path
from damwatch.detect.data import IMAGE_SUFFIXES, load_image
from damwatch.detect.letterbox import letterbox
from damwatch.detect.output import clear_labels, write_yolo_predictions
from damwatch.detect.sliced import Predictor, sliced_predict
from damwatch.errors import InputFileError
from damwatch.progress import advance

__all__ = ["FolderPrediction", "predict_folder", "predict_image"]


@dataclass
class FolderPrediction:
    """Attributes
    ----------
    detections
        Image file name → ``(n, 6)`` detections ``x0, y0, x1, y1, score, class`` in its pixels.
    sizes
        Image file name → ``(width, height)``.
    skipped
        Image file name → why it was not done.
    """

    detections: dict[str, Tensor] = field(default_factory=dict)
    sizes: dict[str, tuple[int, int]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)


def predict_image(
    image: Tensor,
    predictor: Predictor,
    *,
    imgsz: int = 640,
    sliced: bool = False,
    tile: int = 640,
    overlap_ratio: float = 0.2,
    full_frame: bool = True,
    search: Sequence[bool] | None = None,
    min_score: float = 0.0,
) -> Tensor:
    """Detections ``(n, 6)`` in the pixels of ``image (3, H, W)``: letterboxed to ``imgsz``
    (``sliced=False``) or in ``tile`` px tiles (those ``search`` flags, if given),
    optionally with a full-frame pass; those scoring at least ``min_score`` once the tiles
    are merged (``detect.predict.min_score``)."""
    if sliced:
        dets = sliced_predict(
            image,
            predictor,
            tile=tile,
            overlap_ratio=overlap_ratio,
            full_frame=full_frame,
            full_frame_size=imgsz,
            search=search,
        )
    else:
        boxed, lb = letterbox(image, (imgsz, imgsz))
        dets = predictor(boxed[None])[0].clone()
        dets[:, :4] = lb.to_image(dets[:, :4])
        _, h, w = image.shape
        dets[:, [0, 2]] = dets[:, [0, 2]].clamp(0, w)
        dets[:, [1, 3]] = dets[:, [1, 3]].clamp(0, h)
    return dets[dets[:, 4] >= min_score] if min_score > 0 else dets


def predict_folder(
    images_dir: str | Path,
    labels_dir: str | Path,
    predictor: Predictor,
    *,
    imgsz: int = 640,
    sliced: bool = False,
    tile: int = 640,
    overlap_ratio: float = 0.2,
    full_frame: bool = True,
    min_score: float = 0.0,
    on_image: Callable[[str], None] | None = None,
) -> FolderPrediction:
    """Detect in every image of ``images_dir`` (sorted by name) and write the label files.

    Parameters
    ----------
    on_image
        Called with each image's name when it is done (progress).

    Raises
    ------
    InputFileError
        ``images_dir`` is not a folder.
    """
    src = Path(images_dir)
    if not src.is_dir():
        raise InputFileError(src, "no such folder of images")
    out = FolderPrediction()
    clear_labels(Path(labels_dir))
    paths = sorted(p for p in src.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    for k, path in enumerate(paths):
        advance("detect", k, len(paths))
        try:
            image = load_image(path)
        except InputFileError as exc:
            out.skipped[path.name] = str(exc)
            continue
        with torch.no_grad():
            dets = predict_image(
                image,
                predictor,
                imgsz=imgsz,
                sliced=sliced,
                tile=tile,
                overlap_ratio=overlap_ratio,
                full_frame=full_frame,
                min_score=min_score,
            )
        _, h, w = image.shape
        write_yolo_predictions(label_path(Path(labels_dir), path), dets, w, h)
        out.detections[path.name] = dets
        out.sizes[path.name] = (w, h)
        if on_image is not None:
            on_image(path.name)
    advance("detect", len(paths), len(paths))
    return out
