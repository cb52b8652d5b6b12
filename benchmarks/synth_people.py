"""A before/after montage of people crops from two detector datasets of one seed.

Usage::

    python benchmarks/synth_detector.py --out /tmp/before.json --keep /tmp/before   # old code
    python benchmarks/synth_detector.py --out /tmp/after.json --keep /tmp/after     # new code
    python benchmarks/synth_people.py --before /tmp/before --after /tmp/after \
        --out benchmarks/results/synth_people.png [--people 10]

Both datasets must come from the same seed and image size, so that a person (image and
id in ``boxes.csv``) stands in the same place in both. People seen in both with the same
box are picked across the box heights (smallest to largest, evenly in log size); each
crop is a square window round the box (three box heights a side, at least 24 px),
enlarged with nearest-neighbour sampling to show the pixels. Row one is ``before``, row
two ``after``; each column is labelled with the box height in pixels.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

TILE_PX = 144
LABEL_PX = 18


def _boxes(folder: Path) -> dict[tuple[str, str], tuple[int, int, int, int]]:
    with (folder / "boxes.csv").open(encoding="utf-8") as fh:
        return {
            (r["image"], r["id"]): (int(r["x_min"]), int(r["y_min"]), int(r["x_max"]), int(r["y_max"]))
            for r in csv.DictReader(fh)
            if float(r["visible_fraction"]) >= 0.9 and r["truncated"] == "0"
        }


def _crop(folder: Path, image: str, box: tuple[int, int, int, int]) -> NDArray[np.uint8]:
    img = cv2.imread(str(folder / image))
    if img is None:
        raise SystemExit(f"cannot read {folder / image}")
    x0, y0, x1, y1 = box
    side = max(24, 3 * max(y1 - y0, x1 - x0))
    cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
    pad = cv2.copyMakeBorder(img, side, side, side, side, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    top, left = cy + side - side // 2, cx + side - side // 2  # the window's corner in the padded image
    win = pad[top : top + side, left : left + side]
    return np.asarray(cv2.resize(win, (TILE_PX, TILE_PX), interpolation=cv2.INTER_NEAREST), dtype=np.uint8)


def _label(text: str, width: int) -> NDArray[np.uint8]:
    strip = np.full((LABEL_PX, width, 3), 255, dtype=np.uint8)
    cv2.putText(strip, text, (4, LABEL_PX - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--before", type=Path, required=True)
    ap.add_argument("--after", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--people", type=int, default=10)
    args = ap.parse_args()

    before, after = _boxes(args.before), _boxes(args.after)
    both = sorted((k for k in before if after.get(k) == before[k]), key=lambda k: before[k][3] - before[k][1])
    if not both:
        raise SystemExit("no person has the same box in both datasets: same seed and imgsz?")
    heights = np.array([before[k][3] - before[k][1] for k in both], dtype=np.float64)
    wanted = np.geomspace(max(heights.min(), 4.0), heights.max(), min(args.people, len(both)))
    picks: list[tuple[str, str]] = []
    for h in wanted:
        order = np.argsort(np.abs(np.log(heights) - np.log(h)))
        picks.append(next((both[int(i)] for i in order if both[int(i)] not in picks), both[int(order[0])]))

    rows = []
    for name, folder in (("before", args.before), ("after", args.after)):
        tiles = [_crop(folder, image, before[(image, pid)]) for image, pid in picks]
        gap = np.full((TILE_PX, 4, 3), 255, dtype=np.uint8)
        row = np.hstack([t for tile in tiles for t in (tile, gap)][:-1])
        rows.append(np.vstack([_label(name, row.shape[1]), row]))
    labels = np.hstack(
        [
            t
            for image, pid in picks
            for t in (
                _label(f"{before[(image, pid)][3] - before[(image, pid)][1]} px", TILE_PX),
                np.full((LABEL_PX, 4, 3), 255, dtype=np.uint8),
            )
        ][:-1]
    )
    montage = np.vstack([rows[0], rows[1], labels])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), montage, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise SystemExit(f"cannot write {args.out}")
    shown = [before[k][3] - before[k][1] for k in picks]
    print(f"wrote {args.out}: {len(picks)} people, box heights {shown} px")


if __name__ == "__main__":
    main()
