"""K-fold cross-validation: which images each fold trains and validates on, and the
folds' metrics summarised as mean ± standard deviation (the paper's Table 3).

The fold of each image is assigned once, grouped by source scene
(:func:`damwatch.detect.data.assign_folds`), and saved; fold ``i`` validates on the
images of fold ``i`` and trains on all the others.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from damwatch.errors import ConfigError

__all__ = ["METRICS", "fold_indices", "image_keys", "summarise_folds"]

METRICS = ("precision", "recall", "f1", "map50", "map50_95", "ap50_tiny", "ap50_small", "ap50_large")
"""The metrics a fold reports and :func:`summarise_folds` averages."""


def _root(source: Path) -> Path:
    """A dataset's folder: itself, or a file's folder (above ``annotations/`` for COCO's)."""
    folder = (source if source.is_dir() else source.parent).resolve()
    return folder.parent if folder.name == "annotations" else folder


def image_keys(images: Sequence[Path], sources: Sequence[Path]) -> list[str]:
    """A stable name per image for the saved fold assignment: ``<source>/<path inside it>``
    (``<source>`` the dataset folder's name, or the folder of a file — above its
    ``annotations/`` for a COCO file there), so the same
    data in another clone or working folder gets the same names.

    Raises
    ------
    ConfigError
        An image lies in none of ``sources``, or two images get the same name.
    """
    roots = [_root(s) for s in sources]
    keys = []
    for image in images:
        path = image.resolve()
        root = next((r for r in roots if path.is_relative_to(r)), None)
        if root is None:
            raise ConfigError(f"{image}: not inside any of the datasets {[str(s) for s in sources]}")
        keys.append(f"{root.name}/{path.relative_to(root).as_posix()}")
    dup = sorted(k for k, n in Counter(keys).items() if n > 1)
    if dup:
        raise ConfigError(f"two datasets give images the same name {dup[0]!r}; rename a dataset folder")
    return keys


def fold_indices(folds: Sequence[int], k: int) -> list[tuple[list[int], list[int]]]:
    """``(train, validate)`` image indices of each fold ``0 … k−1``.

    Raises
    ------
    ConfigError
        A fold number outside ``0 … k−1``, or a fold without images.
    """
    bad = sorted({f for f in folds if not 0 <= f < k})
    if bad:
        raise ConfigError(f"fold numbers {bad} outside 0…{k - 1}")
    out = []
    for i in range(k):
        val = [j for j, f in enumerate(folds) if f == i]
        if not val:
            raise ConfigError(f"fold {i} of {k} has no images")
        out.append(([j for j, f in enumerate(folds) if f != i], val))
    return out


def summarise_folds(rows: Sequence[Mapping[str, Any]], keys: Sequence[str] = METRICS) -> dict[str, Any]:
    """Mean, sample standard deviation (``ddof = 1``), min and max of each metric over the
    folds; a fold whose value is ``None``/NaN (no labels in that size band) is left out
    of that metric, and ``n`` says how many counted."""
    out: dict[str, Any] = {}
    for key in keys:
        vals = np.array(
            [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]
        )
        if len(vals) == 0:
            out[key] = {"mean": None, "std": None, "min": None, "max": None, "n": 0}
            continue
        std = float(vals.std(ddof=1)) if len(vals) > 1 else None
        out[key] = {
            "mean": float(vals.mean()),
            "std": std,
            "min": float(vals.min()),
            "max": float(vals.max()),
            "n": len(vals),
        }
    return out
