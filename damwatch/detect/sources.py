"""One detector dataset from YOLO folders, COCO instances JSON and VisDrone-DET folders.

:func:`read_dataset` reads one or more paths, telling each one's format from what it
holds, and returns one :class:`DetectionDataset`: its images with their boxes (``class,
cx, cy, w, h`` as fractions of the image, as :mod:`damwatch.detect.data` reads YOLO
labels), one group per image (the source scene, for :func:`~damwatch.detect.data.assign_folds`),
what was skipped and why, and what was dropped.

Formats, tried in this order for each path:

* **YOLO**: a folder with ``data.yaml`` (read by :func:`~damwatch.detect.data.read_split`:
  the split asked for, or every split ``train``/``val``/``test`` it lists). A group is the
  image's ``group``/``scene``/``scene_id``/``sequence``/``video_id`` column in a
  ``meta.csv`` beside ``data.yaml``, where there is one with such a column (the twin's has
  none: its images are independent views), else the image's stem.
* **COCO**: a ``.json`` file in COCO's instances format (``images`` with ``id``,
  ``file_name``, ``width``, ``height``; ``annotations`` with ``id``, ``image_id``,
  ``category_id``, ``bbox`` ``[x, y, w, h]`` in pixels from the top-left corner;
  ``categories``), or a folder with ``annotations/*.json`` (only the ``instances_*`` ones
  where there are any; with a split, those whose name contains it). An image file is
  looked for beside the JSON, in ``images/`` there, in the folder above and its
  ``images/`` (and, for ``instances_NAME.json``, in ``NAME/`` and ``images/NAME/``
  there), then as ``file_name`` is given. A group is the image record's ``video_id`` or
  ``scene``, else the file's stem.
* **VisDrone-DET**: a folder with ``images/`` and ``annotations/``, one ``NAME.txt`` per
  image with lines ``left,top,width,height,score,category,truncation,occlusion`` (pixels).
  A group is the sequence: the first ``_``-separated field of the image's name
  (``0000001_02999_d_0000005.jpg`` → ``0000001``).

Classes: a category or class named ``person``, ``pedestrian`` or ``people`` (any case)
becomes ``person``; VisDrone's 1 (pedestrian) and 2 (people) too. COCO and VisDrone boxes
of other categories, COCO ``iscrowd`` boxes, VisDrone's ignored regions (category 0) and
score-0 lines are not boxes: they are dropped and counted. YOLO classes are kept under
their names. The dataset's class ids are the union of the sources' names, ``person``
first, then the others in the order the sources give them.

Checks: a box needs a positive width and height and must lie inside the image, up to
:data:`EDGE_TOLERANCE_PX` past an edge (it is then clipped to the image); a COCO image
record needs a positive ``width`` and ``height`` that match its file; the image file must
exist and its header be readable. A bad box or line skips only its image, with a reason
naming the file and the annotation id or line; the other images are still read.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from damwatch.detect.data import IMAGE_SUFFIXES, MAX_PIXELS, LabelledImage, read_split
from damwatch.errors import ConfigError, InputFileError
from damwatch.params import read_yaml

__all__ = [
    "EDGE_TOLERANCE_PX",
    "FORMATS",
    "PERSON_NAMES",
    "VISDRONE_CATEGORIES",
    "DatasetSource",
    "DetectionDataset",
    "Format",
    "detect_format",
    "read_dataset",
]

Format = Literal["yolo", "coco", "visdrone"]
FORMATS: tuple[Format, ...] = ("yolo", "coco", "visdrone")
"""The formats :func:`read_dataset` reads."""

PERSON = "person"
PERSON_NAMES = frozenset({"person", "pedestrian", "people"})
"""Class names (lower case) read as ``person``."""

VISDRONE_CATEGORIES = {
    0: "ignored region",
    1: "pedestrian",
    2: "people",
    3: "bicycle",
    4: "car",
    5: "van",
    6: "truck",
    7: "tricycle",
    8: "awning-tricycle",
    9: "bus",
    10: "motor",
    11: "others",
}
"""VisDrone-DET's object categories."""

_VISDRONE_PERSON = (1, 2)
_VISDRONE_FIELDS = "left,top,width,height,score,category,truncation,occlusion"

EDGE_TOLERANCE_PX = 2.0
"""How far a box may reach past the image's edge, pixels, before it is an error (it is
clipped to the image)."""

YOLO_SPLITS = ("train", "val", "test")
"""The ``data.yaml`` keys read as splits when no split is asked for."""

GROUP_COLUMNS = ("group", "scene", "scene_id", "sequence", "video_id")
"""``meta.csv`` columns taken as an image's group, the first one present."""

COCO_GROUP_FIELDS = ("video_id", "scene")
"""COCO image-record fields taken as the image's group, the first one present."""

_FORMATS_ACCEPTED = (
    "a YOLO folder (with data.yaml), a COCO instances JSON (a .json file, or a folder with "
    "annotations/*.json) or a VisDrone-DET folder (images/ and annotations/ with one NAME.txt per image)"
)


@dataclass(frozen=True)
class DatasetSource:
    """One path read into a :class:`DetectionDataset`.

    Attributes
    ----------
    path
        The folder or file given (resolved).
    format
        What it was read as.
    label
        The prefix of its groups (``label/group``): its name, made unique among the sources.
    names
        Its own class id → name (person-like names already ``person``).
    images, boxes
        Images read and their boxes.
    skipped
        Images (or annotation files) put aside.
    dropped
        Reason → count of annotations that are not boxes of the dataset.
    """

    path: Path
    format: Format
    label: str
    names: dict[int, str]
    images: int
    boxes: int
    skipped: int
    dropped: dict[str, int]


@dataclass(frozen=True)
class DetectionDataset:
    """Images and boxes read from one or more sources.

    Attributes
    ----------
    names
        Class id → name; ``0: person`` where any source has people.
    items
        The images read, source after source (each sorted by path), boxes ``(n, 5)``
        float32 ``class, cx, cy, w, h``: the box centre and size as fractions of the
        image's width and height, origin at the top-left corner.
    groups
        One per item: ``label/group``, the source's label and the item's scene (images
        of a group go to one K-fold fold).
    skipped
        ``(file, reason)`` of every image left out; the reason names the file and the
        line or annotation at fault.
    sources
        What each path was read as, and its counts, in the order given.
    """

    names: dict[int, str]
    items: list[LabelledImage]
    groups: list[str]
    skipped: list[tuple[Path, str]]
    sources: list[DatasetSource]

    @property
    def dropped(self) -> dict[str, int]:
        """Reason → count of annotations that are not boxes, over all sources."""
        total: Counter[str] = Counter()
        for s in self.sources:
            total.update(s.dropped)
        return dict(sorted(total.items()))

    def summary(self) -> dict[str, Any]:
        """Counts for logs and JSON: images, boxes (in all and per class), groups,
        skipped and dropped (per reason), and the same per source."""
        per_class = Counter(int(c) for item in self.items for c in item.boxes[:, 0])
        return {
            "images": len(self.items),
            "boxes": sum(len(item.boxes) for item in self.items),
            "boxes_per_class": {self.names[c]: per_class.get(c, 0) for c in sorted(self.names)},
            "names": {str(k): v for k, v in self.names.items()},
            "groups": len(set(self.groups)),
            "skipped": len(self.skipped),
            "dropped": self.dropped,
            "sources": [
                {
                    "path": str(s.path),
                    "format": s.format,
                    "label": s.label,
                    "images": s.images,
                    "boxes": s.boxes,
                    "skipped": s.skipped,
                    "dropped": dict(sorted(s.dropped.items())),
                }
                for s in self.sources
            ],
        }


@dataclass
class _Part:
    """One source as read, in its own class ids."""

    format: Format
    names: dict[int, str]
    items: list[LabelledImage] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)
    skipped: list[tuple[Path, str]] = field(default_factory=list)
    dropped: Counter[str] = field(default_factory=Counter)


class _BadBox(ValueError):
    """A box that cannot be read; its message says why."""


# ---------------------------------------------------------------------- format
def detect_format(path: str | Path) -> Format:
    """The format of a dataset path (see the module for the rules).

    Raises
    ------
    ConfigError
        The path does not exist or is none of the three formats.
    """
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such file or folder; give {_FORMATS_ACCEPTED}")
    if p.is_file():
        if p.suffix.lower() == ".json":
            return "coco"
    elif (p / "data.yaml").is_file():
        return "yolo"
    elif (p / "annotations").is_dir() and any((p / "annotations").glob("*.json")):
        return "coco"
    elif (p / "images").is_dir() and (p / "annotations").is_dir():
        return "visdrone"
    raise ConfigError(f"{p}: not a dataset damwatch reads; give {_FORMATS_ACCEPTED}")


def read_dataset(paths: str | Path | Sequence[str | Path], split: str | None = None) -> DetectionDataset:
    """Read one or more datasets into one.

    Parameters
    ----------
    paths
        Dataset folders or COCO JSON files; the format of each is told by
        :func:`detect_format`.
    split
        YOLO: the ``data.yaml`` split to read (``None``: every split it lists). A COCO
        folder: read the ``annotations/*.json`` whose name contains it (``None``: all).
        A COCO file and a VisDrone folder are one split each: read whole.

    Returns
    -------
    DetectionDataset
        Class ids the union of the sources' names (``person`` first), groups prefixed by
        each source's label so that no two sources share one.

    Raises
    ------
    ConfigError
        No path given, one given twice, a path of no known format, a YOLO ``data.yaml``
        without the split, a COCO folder with no JSON of the split.
    InputFileError
        A COCO JSON that cannot be read or is not in the instances format, a YOLO
        ``meta.csv`` that cannot be read.
    """
    given = [paths] if isinstance(paths, str | Path) else list(paths)
    if not given:
        raise ConfigError(f"no dataset given; give {_FORMATS_ACCEPTED}")
    resolved: list[Path] = []
    for p in given:
        r = Path(p).resolve()
        if r in resolved:
            raise ConfigError(f"{p}: dataset given twice")
        resolved.append(r)
    parts: list[tuple[Path, _Part]] = []
    for path in resolved:
        fmt = detect_format(path)
        if fmt == "yolo":
            part = _read_yolo(path, split)
        elif fmt == "coco":
            part = _read_coco(path, split)
        else:
            part = _read_visdrone(path)
        parts.append((path, part))
    return _combine(parts)


def _combine(parts: list[tuple[Path, _Part]]) -> DetectionDataset:
    """One dataset of the parts: names united (person first), ids remapped, groups prefixed."""
    order: list[str] = []
    for _, part in parts:
        for k in sorted(part.names):
            if part.names[k] not in order:
                order.append(part.names[k])
    if PERSON in order:
        order.remove(PERSON)
        order.insert(0, PERSON)
    new_id = {name: k for k, name in enumerate(order)}
    labels: list[str] = []
    items: list[LabelledImage] = []
    groups: list[str] = []
    skipped: list[tuple[Path, str]] = []
    sources: list[DatasetSource] = []
    for path, part in parts:
        label = _unique_label(path.stem if path.is_file() else path.name, labels)
        labels.append(label)
        lut = {k: new_id[name] for k, name in part.names.items()}
        for item in part.items:
            boxes = item.boxes.copy()
            if len(boxes):
                boxes[:, 0] = [lut[int(c)] for c in boxes[:, 0]]
            items.append(LabelledImage(item.image, boxes))
        groups.extend(f"{label}/{g}" for g in part.groups)
        skipped.extend(part.skipped)
        sources.append(
            DatasetSource(
                path,
                part.format,
                label,
                dict(part.names),
                len(part.items),
                sum(len(i.boxes) for i in part.items),
                len(part.skipped),
                dict(part.dropped),
            )
        )
    return DetectionDataset(dict(enumerate(order)), items, groups, skipped, sources)


def _unique_label(name: str, taken: list[str]) -> str:
    label, n = name or "dataset", 1
    while label in taken:
        n += 1
        label = f"{name}#{n}"
    return label


def _class_name(name: str) -> str:
    return PERSON if name.strip().lower() in PERSON_NAMES else name


# ---------------------------------------------------------------------- boxes
def _normalise(
    x_px: float, y_px: float, w_px: float, h_px: float, width: int, height: int
) -> tuple[float, float, float, float]:
    """A pixel box (top-left corner and size) as ``cx, cy, w, h`` fractions of the image,
    clipped to it where it reaches at most :data:`EDGE_TOLERANCE_PX` past an edge.

    Raises
    ------
    _BadBox
        Not finite, of no size, or too far outside the image.
    """
    if not all(math.isfinite(v) for v in (x_px, y_px, w_px, h_px)):
        raise _BadBox("the box is not four finite numbers")
    if w_px <= 0 or h_px <= 0:
        raise _BadBox(f"a box needs a positive width and height, got {w_px:g} × {h_px:g} px")
    x0, y0, x1, y1 = x_px, y_px, x_px + w_px, y_px + h_px
    t = EDGE_TOLERANCE_PX
    if x0 < -t or y0 < -t or x1 > width + t or y1 > height + t:
        raise _BadBox(f"box x {x0:g}–{x1:g}, y {y0:g}–{y1:g} px lies outside the {width} × {height} px image")
    x0, y0, x1, y1 = max(x0, 0.0), max(y0, 0.0), min(x1, float(width)), min(y1, float(height))
    if x1 <= x0 or y1 <= y0:
        raise _BadBox(f"box x {x0:g}–{x1:g}, y {y0:g}–{y1:g} px has no size inside the image")
    return (x0 + x1) / 2 / width, (y0 + y1) / 2 / height, (x1 - x0) / width, (y1 - y0) / height


def _image_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` of an image file, pixels, from its header.

    Raises
    ------
    InputFileError
        It cannot be opened, is not an image or is larger than data.py decodes.
    """
    try:
        with Image.open(path) as im:
            width, height = im.size
    except FileNotFoundError:
        raise InputFileError(path, "no such image file") from None
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise InputFileError(path, f"cannot read the image's header: {exc}") from None
    if width * height > MAX_PIXELS:
        raise InputFileError(path, f"image of {width}×{height} pixels exceeds {MAX_PIXELS} pixels")
    return int(width), int(height)


def _array(rows: list[tuple[float, ...]]) -> NDArray[np.float32]:
    return np.asarray(rows, np.float64).astype(np.float32).reshape(-1, 5)


# ---------------------------------------------------------------------- YOLO
def _read_yolo(root: Path, split: str | None) -> _Part:
    spec_path = root / "data.yaml"
    if split is None:
        spec = read_yaml(spec_path)
        folders = {s: (root / v).resolve() for s in YOLO_SPLITS if isinstance(v := spec.get(s), str)}
        if not folders:
            raise ConfigError(f"{spec_path}: lists none of the splits {list(YOLO_SPLITS)}")
        first = {f: s for s, f in reversed(folders.items())}  # a folder two splits name is read once
        splits = [s for s, f in folders.items() if first[f] == s]
    else:
        splits = [split]
    reads = [read_split(root, s) for s in splits]
    part = _Part("yolo", {k: _class_name(v) for k, v in reads[0].names.items()})
    for read in reads:
        part.items.extend(read.items)
        part.skipped.extend(read.skipped)
    groups = _meta_groups(root)
    for item in part.items:
        key = item.image.relative_to(root).as_posix() if item.image.is_relative_to(root) else ""
        part.groups.append(groups.get(key, item.image.stem))
    return part


def _meta_groups(root: Path) -> dict[str, str]:
    """Image (relative to the dataset folder) → group, from ``meta.csv``'s first group
    column; empty where there is no such file or column."""
    path = root / "meta.csv"
    if not path.is_file():
        return {}
    try:
        with path.open(encoding="utf-8", newline="") as fh:
            reader = csv.DictReader(fh)
            columns = reader.fieldnames or []
            column = next((c for c in GROUP_COLUMNS if c in columns), None)
            if column is None or "image" not in columns:
                return {}
            return {row["image"]: row[column] for row in reader if row.get("image") and row.get(column)}
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputFileError(path, f"cannot read the image table: {exc}") from None


# ---------------------------------------------------------------------- COCO
def _read_coco(path: Path, split: str | None) -> _Part:
    if path.is_file():
        files = [path]
    else:
        files = sorted((path / "annotations").glob("*.json"))
        instances = [f for f in files if f.name.startswith("instances_")]
        files = instances or files
        if split is not None:
            files = [f for f in files if split in f.stem]
            if not files:
                raise ConfigError(
                    f"{path / 'annotations'}: no JSON of split {split!r} (a name containing it, "
                    f"e.g. instances_{split}.json)"
                )
    part = _Part("coco", {0: PERSON})
    for f in files:
        _read_coco_file(f, part)
    return part


def _coco_doc(path: Path) -> dict[str, list[Any]]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    keys = ("images", "annotations", "categories")
    if not isinstance(doc, dict) or not all(isinstance(doc.get(k), list) for k in keys):
        raise InputFileError(
            path, "not a COCO instances file: needs the lists 'images', 'annotations' and 'categories'"
        )
    return {k: doc[k] for k in keys}


def _coco_categories(path: Path, records: list[Any]) -> dict[int, str]:
    categories: dict[int, str] = {}
    for k, rec in enumerate(records):
        cid = rec.get("id") if isinstance(rec, dict) else None
        name = rec.get("name") if isinstance(rec, dict) else None
        if isinstance(cid, bool) or not isinstance(cid, int) or not isinstance(name, str):
            raise InputFileError(path, f"category record {k}: needs an integer 'id' and a 'name'")
        categories[cid] = name
    return categories


def _coco_image_candidates(json_path: Path, file_name: str) -> list[Path]:
    here = json_path.parent
    bases = [here, here / "images", here.parent, here.parent / "images"]
    if json_path.stem.startswith("instances_"):
        tail = json_path.stem.removeprefix("instances_")
        bases += [here.parent / tail, here.parent / "images" / tail]
    out: list[Path] = []
    for c in [*(b / file_name for b in bases), Path(file_name)]:
        if c not in out:
            out.append(c)
    return out


def _read_coco_file(path: Path, part: _Part) -> None:
    doc = _coco_doc(path)
    categories = _coco_categories(path, doc["categories"])
    images: dict[Any, dict[str, Any]] = {}
    for k, rec in enumerate(doc["images"]):
        iid = rec.get("id") if isinstance(rec, dict) else None
        name = rec.get("file_name") if isinstance(rec, dict) else None
        if not isinstance(iid, int | str) or isinstance(iid, bool) or not isinstance(name, str) or not name:
            part.skipped.append(
                (path, str(InputFileError(path, f"image record {k}: needs an 'id' and a 'file_name'")))
            )
            continue
        if iid in images:
            part.skipped.append((path, str(InputFileError(path, f"image id {iid}: listed twice"))))
            continue
        images[iid] = rec
    by_image: dict[Any, list[tuple[str, dict[str, Any]]]] = {iid: [] for iid in images}
    for k, ann in enumerate(doc["annotations"]):
        if not isinstance(ann, dict):
            part.dropped["annotation record not an object"] += 1
            continue
        aid = ann.get("id")
        where = f"annotation id {aid}" if isinstance(aid, int | str) else f"annotation record {k}"
        target = ann.get("image_id")
        if isinstance(target, int | str) and target in by_image:
            by_image[target].append((where, ann))
        else:
            part.dropped["annotation of no listed image"] += 1
    person = {cid for cid, name in categories.items() if name.strip().lower() in PERSON_NAMES}
    read: list[tuple[LabelledImage, str]] = []
    for iid, rec in images.items():
        name = str(rec["file_name"])
        candidates = _coco_image_candidates(path, name)
        image = next((c for c in candidates if c.is_file()), None)
        if image is None:
            looked = ", ".join(str(c.parent) for c in candidates)
            reason = f"image id {iid}: no image file '{name}' (looked in {looked})"
            part.skipped.append((candidates[0], str(InputFileError(path, reason))))
            continue
        dropped: Counter[str] = Counter()  # counted only where the image is read
        try:
            width, height = _coco_size(path, iid, rec, image)
            rows = [
                _coco_box(path, where, ann, categories, person, width, height, dropped)
                for where, ann in by_image[iid]
            ]
        except InputFileError as exc:
            part.skipped.append((image, str(exc)))
            continue
        part.dropped.update(dropped)
        boxes = [r for r in rows if r is not None]
        group = next((rec[f] for f in COCO_GROUP_FIELDS if isinstance(rec.get(f), int | str)), None)
        read.append((LabelledImage(image, _array(boxes)), Path(name).stem if group is None else str(group)))
    read.sort(key=lambda r: str(r[0].image))
    part.items.extend(r[0] for r in read)
    part.groups.extend(r[1] for r in read)


def _coco_size(path: Path, iid: object, rec: dict[str, Any], image: Path) -> tuple[int, int]:
    """The image record's width and height, pixels, checked against the file's."""
    width, height = rec.get("width"), rec.get("height")
    if (
        not isinstance(width, int)
        or not isinstance(height, int)
        or isinstance(width, bool)
        or isinstance(height, bool)
        or width <= 0
        or height <= 0
    ):
        raise InputFileError(path, f"image id {iid}: needs a positive integer 'width' and 'height'")
    try:
        actual = _image_size(image)
    except InputFileError as exc:
        raise InputFileError(path, f"image id {iid}: {exc}") from None
    if actual != (width, height):
        raise InputFileError(
            path,
            f"image id {iid}: the record says {width} × {height} px, the file {image.name} "
            f"is {actual[0]} × {actual[1]} px",
        )
    return width, height


def _coco_box(
    path: Path,
    where: str,
    ann: dict[str, Any],
    categories: dict[int, str],
    person: set[int],
    width: int,
    height: int,
    dropped: Counter[str],
) -> tuple[float, ...] | None:
    """One annotation as a ``person`` box row, or ``None`` (dropped and counted).

    Raises
    ------
    InputFileError
        Naming the annotation: an unknown category or a bad box.
    """
    cid = ann.get("category_id")
    if isinstance(cid, bool) or not isinstance(cid, int) or cid not in categories:
        raise InputFileError(path, f"{where}: category_id {cid!r} is not one of {sorted(categories)}")
    if ann.get("iscrowd"):
        dropped["iscrowd"] += 1
        return None
    if cid not in person:
        dropped[f"category '{categories[cid]}'"] += 1
        return None
    bbox = ann.get("bbox")
    if (
        not isinstance(bbox, list)
        or len(bbox) != 4
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in bbox)
    ):
        raise InputFileError(path, f"{where}: bbox must be [x, y, width, height] in pixels, not {bbox!r}")
    try:
        x, y, w, h = (float(v) for v in bbox)
        box = _normalise(x, y, w, h, width, height)
    except _BadBox as exc:
        raise InputFileError(path, f"{where}: {exc}") from None
    return (0.0, *box)


# ---------------------------------------------------------------------- VisDrone
def _read_visdrone(root: Path) -> _Part:
    part = _Part("visdrone", {0: PERSON})
    images_dir, ann_dir = root / "images", root / "annotations"
    images = sorted(p for p in images_dir.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    stems = {p.stem for p in images}
    for image in images:
        ann = ann_dir / f"{image.stem}.txt"
        if not ann.is_file():
            part.skipped.append((image, str(InputFileError(ann, "no annotation file for this image"))))
            continue
        try:
            width, height = _image_size(image)
            boxes = _visdrone_boxes(ann, width, height, part.dropped)
        except InputFileError as exc:
            part.skipped.append((image, str(exc)))
            continue
        part.items.append(LabelledImage(image, boxes))
        part.groups.append(image.stem.split("_")[0])
    for ann in sorted(ann_dir.glob("*.txt")):
        if ann.stem not in stems:
            part.skipped.append((ann, str(InputFileError(ann, f"no image {ann.stem}.* in {images_dir}"))))
    return part


def _visdrone_boxes(path: Path, width: int, height: int, dropped: Counter[str]) -> NDArray[np.float32]:
    """The person boxes of one VisDrone-DET annotation file; the rest counted in ``dropped``
    (only once the whole file has been read: a bad file counts nothing).

    Raises
    ------
    InputFileError
        Naming the line of a malformed one.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read the annotation file: {exc}") from None
    rows: list[tuple[float, ...]] = []
    counts: Counter[str] = Counter()
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.split(",")]
        if len(parts) == 9 and not parts[-1]:  # a trailing comma
            parts.pop()
        if len(parts) != 8:
            raise InputFileError(
                path,
                f"expected {_VISDRONE_FIELDS!r}, got {len(parts)} fields",
                line=number,
            )
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputFileError(path, f"not a number in {line.strip()!r}", line=number) from None
        left, top, w, h, score, category = values[:6]
        if not category.is_integer() or int(category) not in VISDRONE_CATEGORIES:
            raise InputFileError(
                path, f"category {parts[5]} is not one of {sorted(VISDRONE_CATEGORIES)}", line=number
            )
        if score not in (0.0, 1.0):
            raise InputFileError(path, f"score {parts[4]} is neither 0 nor 1", line=number)
        c = int(category)
        if c == 0:
            counts["ignored region"] += 1
        elif score == 0:
            counts["score 0"] += 1
        elif c not in _VISDRONE_PERSON:
            counts[f"category {c} ({VISDRONE_CATEGORIES[c]})"] += 1
        else:
            try:
                rows.append((0.0, *_normalise(left, top, w, h, width, height)))
            except _BadBox as exc:
                raise InputFileError(path, str(exc), line=number) from None
    dropped.update(counts)
    return _array(rows)
