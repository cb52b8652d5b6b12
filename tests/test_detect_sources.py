"""One detector dataset from YOLO, COCO JSON and VisDrone-DET: formats told apart, boxes
normalised exactly, person-like classes merged, bad records named and only their image
skipped, groups per scene and disjoint between sources."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from damwatch.detect.data import read_split
from damwatch.detect.sources import EDGE_TOLERANCE_PX, detect_format, read_dataset
from damwatch.errors import ConfigError, InputFileError


def _image(path: Path, width: int, height: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((height, width, 3), 100, np.uint8))
    return path


def _boxes(rows: list[list[float]]) -> np.ndarray:
    return np.asarray(rows, np.float32).reshape(-1, 5)


# ---------------------------------------------------------------------- COCO
CATEGORIES = [
    {"id": 1, "name": "person"},
    {"id": 3, "name": "car"},
    {"id": 5, "name": "Pedestrian"},
]


def _coco(root: Path, images: list[dict[str, Any]], annotations: list[dict[str, Any]], name: str) -> Path:
    path = root / "annotations" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"images": images, "annotations": annotations, "categories": CATEGORIES}))
    return path


def _ann(aid: int, image_id: int, bbox: list[float], category: int = 1, **extra: Any) -> dict[str, Any]:
    return {"id": aid, "image_id": image_id, "category_id": category, "bbox": bbox, **extra}


def test_coco_boxes_normalised_person_kept_others_dropped(tmp_path: Path) -> None:
    _image(tmp_path / "images" / "a.png", 80, 40)
    _image(tmp_path / "images" / "b.png", 64, 64)
    path = _coco(
        tmp_path,
        [
            {"id": 1, "file_name": "a.png", "width": 80, "height": 40, "video_id": 7},
            {"id": 2, "file_name": "b.png", "width": 64, "height": 64},
        ],
        [
            _ann(10, 1, [10, 5, 20, 10]),
            _ann(11, 1, [-1, 0, 21, 40.5], category=5),  # past the left and bottom edges: clipped
            _ann(12, 1, [0, 0, 8, 8], category=3),  # a car
            _ann(13, 1, [30, 10, 8, 8], iscrowd=1),
            _ann(14, 2, [16, 16, 32, 16]),
            _ann(15, 99, [0, 0, 4, 4]),  # no such image
        ],
        "instances_val.json",
    )
    assert detect_format(path) == "coco" and detect_format(tmp_path) == "coco"
    for given in (path, tmp_path):
        data = read_dataset(given)
        assert data.names == {0: "person"}
        assert [i.image.name for i in data.items] == ["a.png", "b.png"]
        np.testing.assert_array_equal(
            data.items[0].boxes, _boxes([[0, 0.25, 0.25, 0.25, 0.25], [0, 0.125, 0.5, 0.25, 1.0]])
        )
        np.testing.assert_array_equal(data.items[1].boxes, _boxes([[0, 0.5, 0.375, 0.5, 0.25]]))
        assert data.skipped == []
        assert data.dropped == {"annotation of no listed image": 1, "category 'car'": 1, "iscrowd": 1}
        label = data.sources[0].label
        assert data.groups == [f"{label}/7", f"{label}/b"]  # video_id, else the stem
    assert data.sources[0].format == "coco" and label == tmp_path.name


def test_coco_bad_records_skip_only_their_image_and_are_named(tmp_path: Path) -> None:
    for name in ("ok", "out", "flat", "nosize", "wrongsize", "badcat"):
        _image(tmp_path / f"{name}.png", 32, 32)
    images = [
        {"id": 1, "file_name": "ok.png", "width": 32, "height": 32},
        {"id": 2, "file_name": "out.png", "width": 32, "height": 32},
        {"id": 3, "file_name": "flat.png", "width": 32, "height": 32},
        {"id": 4, "file_name": "nosize.png"},
        {"id": 5, "file_name": "wrongsize.png", "width": 64, "height": 32},
        {"id": 6, "file_name": "missing.png", "width": 32, "height": 32},
        {"id": 7, "file_name": "badcat.png", "width": 32, "height": 32},
    ]
    t = EDGE_TOLERANCE_PX
    path = tmp_path / "coco.json"  # images beside the JSON
    path.write_text(
        json.dumps(
            {
                "images": images,
                "annotations": [
                    _ann(1, 1, [0, 0, 16, 16]),
                    _ann(16, 2, [0, 0, 8, 8]),
                    _ann(17, 2, [20, 0, 12 + t + 1, 8]),
                    _ann(18, 3, [4, 4, 0, 8]),
                    _ann(19, 4, [0, 0, 8, 8]),
                    _ann(20, 7, [0, 0, 8, 8], category=42),
                ],
                "categories": CATEGORIES,
            }
        )
    )
    data = read_dataset(path)
    assert [i.image.name for i in data.items] == ["ok.png"]
    reasons = {p.name: r for p, r in data.skipped}
    assert set(reasons) == {"out.png", "flat.png", "nosize.png", "wrongsize.png", "missing.png", "badcat.png"}
    assert all(r.startswith(f"{path}: ") for r in reasons.values())
    assert "annotation id 17: box x 20–35" in reasons["out.png"] and "32 × 32 px image" in reasons["out.png"]
    assert "annotation id 18: a box needs a positive width" in reasons["flat.png"]
    assert "image id 4: needs a positive integer 'width'" in reasons["nosize.png"]
    assert "image id 5: the record says 64 × 32 px" in reasons["wrongsize.png"]
    assert "image id 6: no image file 'missing.png'" in reasons["missing.png"]
    assert "annotation id 20: category_id 42" in reasons["badcat.png"]
    assert data.summary()["skipped"] == 6 and data.summary()["boxes"] == 1


def test_coco_folder_split_and_bad_files(tmp_path: Path) -> None:
    root = tmp_path / "coco"
    for split in ("train", "val"):
        _image(root / "images" / split / f"{split}.png", 16, 16)  # COCO-2017 style: images/<split>/
        _coco(
            root,
            [{"id": 1, "file_name": f"{split}.png", "width": 16, "height": 16}],
            [_ann(1, 1, [0, 0, 8, 8])],
            f"instances_{split}.json",
        )
    (root / "annotations" / "captions_train.json").write_text("{}")  # not read: instances_* exist
    assert [i.image.name for i in read_dataset(root).items] == ["train.png", "val.png"]
    assert [i.image.name for i in read_dataset(root, split="val").items] == ["val.png"]
    with pytest.raises(ConfigError, match="no JSON of split 'test'"):
        read_dataset(root, split="test")
    bad = tmp_path / "bad.json"
    bad.write_text('{"images": [\n,]}')
    with pytest.raises(InputFileError, match=r"bad\.json, line 2: not valid JSON"):
        read_dataset(bad)
    bad.write_text('{"images": []}')
    with pytest.raises(InputFileError, match="not a COCO instances file"):
        read_dataset(bad)


# ---------------------------------------------------------------------- VisDrone
def _visdrone(root: Path, files: dict[str, str | None], size: tuple[int, int] = (100, 50)) -> Path:
    (root / "annotations").mkdir(parents=True)
    for name, text in files.items():
        _image(root / "images" / f"{name}.jpg", *size)
        if text is not None:
            (root / "annotations" / f"{name}.txt").write_text(text)
    return root


def test_visdrone_people_kept_ignored_and_others_dropped(tmp_path: Path) -> None:
    root = _visdrone(
        tmp_path / "VisDrone2019-DET-val",
        {
            "0000001_00001_d_0000001": (
                "10,5,20,10,1,1,0,0\n"  # pedestrian
                "50,25,25,25,1,2,0,1,\n"  # people, a trailing comma
                "0,0,30,30,0,0,0,0\n"  # ignored region
                "60,0,10,10,0,1,0,0\n"  # score 0
                "70,10,20,10,1,4,0,0\n"  # car
                "\n"
            ),
            "0000001_00002_d_0000002": "",  # nobody
            "0000002_00001_d_0000001": "99,49,2,2,1,1,1,2\n",  # a pixel past the corner: clipped
        },
    )
    assert detect_format(root) == "visdrone"
    data = read_dataset(root)
    assert data.names == {0: "person"} and data.skipped == []
    np.testing.assert_array_equal(
        data.items[0].boxes, _boxes([[0, 0.2, 0.2, 0.2, 0.2], [0, 0.625, 0.75, 0.25, 0.5]])
    )
    assert data.items[1].boxes.shape == (0, 5)
    np.testing.assert_array_equal(data.items[2].boxes, _boxes([[0, 0.995, 0.99, 0.01, 0.02]]))
    assert data.dropped == {"category 4 (car)": 1, "ignored region": 1, "score 0": 1}
    label = "VisDrone2019-DET-val"
    assert data.groups == [f"{label}/0000001", f"{label}/0000001", f"{label}/0000002"]


def test_visdrone_bad_line_skips_only_its_image(tmp_path: Path) -> None:
    root = _visdrone(
        tmp_path / "vd",
        {
            "0000001_a": "10,5,20,10,1,1,0,0\n",
            "0000002_b": "10,5,20,10,1,1,0,0\n10,5,20,10,1,4,0,0\n10,5,20,1,1\n",  # line 3: 5 fields
            "0000003_c": "10,5,x,10,1,1,0,0\n",
            "0000004_d": "10,5,20,10,1,12,0,0\n",
            "0000005_e": "90,5,20,10,1,2,0,0\n",  # 10 px past the right edge
            "0000006_f": None,  # no annotation file
        },
    )
    (root / "annotations" / "0000009_z.txt").write_text("")  # no image
    data = read_dataset(root)
    assert [i.image.stem for i in data.items] == ["0000001_a"]
    reasons = {p.stem: r for p, r in data.skipped}
    assert set(reasons) == {"0000002_b", "0000003_c", "0000004_d", "0000005_e", "0000006_f", "0000009_z"}
    assert "0000002_b.txt, line 3: expected 'left,top,width" in reasons["0000002_b"]
    assert "got 5 fields" in reasons["0000002_b"]
    assert "0000003_c.txt, line 1: not a number" in reasons["0000003_c"]
    assert "line 1: category 12 is not one of" in reasons["0000004_d"]
    assert "line 1: box x 90–110" in reasons["0000005_e"] and "100 × 50 px image" in reasons["0000005_e"]
    assert "no annotation file" in reasons["0000006_f"]
    assert "no image 0000009_z.*" in reasons["0000009_z"]
    assert data.dropped == {}  # the car of the skipped image is not counted


# ---------------------------------------------------------------------- YOLO and formats
def _yolo(root: Path, names: Any, labels: dict[str, str], spec: dict[str, Any] | None = None) -> Path:
    for name, text in labels.items():
        _image(root / "images" / "train" / f"{name}.png", 40, 40)
        (root / "labels" / "train").mkdir(parents=True, exist_ok=True)
        (root / "labels" / "train" / f"{name}.txt").write_text(text)
    (root / "data.yaml").write_text(yaml.safe_dump({"train": "images/train", "names": names, **(spec or {})}))
    return root


def test_unknown_format_and_bad_arguments_refused(tmp_path: Path) -> None:
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "notes.txt").write_text("hello")
    for path in (tmp_path / "stuff", tmp_path / "stuff" / "notes.txt"):
        with pytest.raises(ConfigError) as info:
            read_dataset(path)
        message = str(info.value)
        assert message.startswith(f"{path}: not a dataset damwatch reads")
        assert all(
            f in message for f in ("YOLO folder (with data.yaml)", "COCO instances JSON", "VisDrone-DET")
        )
    with pytest.raises(ConfigError, match="no such file or folder"):
        read_dataset(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match="no dataset given"):
        read_dataset([])
    root = _yolo(tmp_path / "y", ["person"], {"a": ""})
    with pytest.raises(ConfigError, match="given twice"):
        read_dataset([root, tmp_path / "y" / "."])


def test_yolo_groups_from_meta_csv_and_a_folder_two_splits_name_read_once(tmp_path: Path) -> None:
    root = _yolo(
        tmp_path / "y",
        ["pedestrian", "car"],
        {"a": "0 0.5 0.5 0.25 0.25\n1 0.5 0.5 0.5 0.5\n", "b": "", "c": ""},
        {"val": "images/train"},
    )
    with (root / "meta.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerows([["image", "scene"], ["images/train/a.png", "s1"], ["images/train/b.png", "s1"]])
    data = read_dataset(root)
    assert data.names == {0: "person", 1: "car"}  # pedestrian → person
    assert [i.image.stem for i in data.items] == ["a", "b", "c"]
    assert data.groups == ["y/s1", "y/s1", "y/c"]  # c is not in meta.csv: its stem
    np.testing.assert_array_equal(
        data.items[0].boxes, _boxes([[0, 0.5, 0.5, 0.25, 0.25], [1, 0.5, 0.5, 0.5, 0.5]])
    )


def test_mixed_sources_one_dataset(tmp_path: Path) -> None:
    yolo = _yolo(
        tmp_path / "scene", {0: "car", 1: "person"}, {"a": "0 0.5 0.5 0.5 0.5\n1 0.25 0.25 0.5 0.5\n"}
    )
    _image(tmp_path / "coco" / "images" / "a.png", 32, 32)
    _coco(
        tmp_path / "coco",
        [{"id": 1, "file_name": "a.png", "width": 32, "height": 32, "scene": "scene"}],
        [_ann(1, 1, [0, 0, 16, 16]), _ann(2, 1, [0, 0, 16, 16], category=3)],
        "instances_val.json",
    )
    vd = _visdrone(tmp_path / "vd" / "scene", {"a_1": "0,0,50,25,1,2,0,0\n"})
    data = read_dataset([yolo, tmp_path / "coco", vd])
    assert [s.format for s in data.sources] == ["yolo", "coco", "visdrone"]
    assert data.names == {0: "person", 1: "car"}
    np.testing.assert_array_equal(
        data.items[0].boxes, _boxes([[1, 0.5, 0.5, 0.5, 0.5], [0, 0.25, 0.25, 0.5, 0.5]])
    )
    np.testing.assert_array_equal(data.items[1].boxes, _boxes([[0, 0.25, 0.25, 0.5, 0.5]]))
    np.testing.assert_array_equal(data.items[2].boxes, _boxes([[0, 0.25, 0.25, 0.5, 0.5]]))
    # each source's group would be "a" / "scene" / "a" on its own; two sources share a name
    assert data.groups == ["scene/a", "coco/scene", "scene#2/a"]
    assert len(set(data.groups)) == 3
    summary = data.summary()
    json.dumps(summary)
    assert summary["images"] == 3 and summary["boxes"] == 4 and summary["groups"] == 3
    assert summary["boxes_per_class"] == {"person": 3, "car": 1}
    assert summary["dropped"] == {"category 'car'": 1}
    assert [(s["format"], s["images"], s["boxes"]) for s in summary["sources"]] == [
        ("yolo", 1, 2),
        ("coco", 1, 1),
        ("visdrone", 1, 1),
    ]


@pytest.fixture(scope="module")
def twin_detector(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The twin's detector dataset, two 64 px images with 8 people (one train, one val; ~1 s
    once open3d is imported)."""
    from damwatch.synth.detector import write_detector_dataset

    out = tmp_path_factory.mktemp("twin-detector")
    write_detector_dataset(out, n_images=2, imgsz=64, seed=3)
    return out


def test_twin_detector_dataset_reads_as_read_split(twin_detector: Path) -> None:
    data = read_dataset(twin_detector)
    assert detect_format(twin_detector) == "yolo" and data.names == {0: "person"}
    expected = [i for s in ("train", "val") for i in read_split(twin_detector, s).items]
    assert [i.image for i in data.items] == [i.image for i in expected]
    for got, want in zip(data.items, expected, strict=True):
        np.testing.assert_array_equal(got.boxes, want.boxes)
    # the twin's meta.csv names no scene: every image is its own group
    assert data.groups == [f"{twin_detector.name}/{i.image.stem}" for i in expected]
    assert len(set(data.groups)) == 2 and sum(len(i.boxes) for i in data.items) == 8
    val = read_dataset(twin_detector, split="val")
    assert [i.image for i in val.items] == [i.image for i in read_split(twin_detector, "val").items]
