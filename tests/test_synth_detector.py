"""The twin's detector-dataset mode: YOLO layout, labels that match the truth, variety, determinism."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from damwatch.camera import Intrinsics, Pose, project
from damwatch.synth.detector import (
    CAPTURE_MIX,
    HIGH_HEIGHT_M,
    ZOOM_FOCALS_MM,
    DetectorDatasetError,
    build_detector_world,
    render_detector_sample,
    write_detector_dataset,
)
from damwatch.synth.scene import SceneError

N_IMAGES, IMGSZ, SEED = 36, 192, 3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("detector")
    summary = write_detector_dataset(out, n_images=N_IMAGES, imgsz=IMGSZ, seed=SEED)
    return out, summary


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _labels(out: Path) -> dict[str, list[list[float]]]:
    """Label lines of every image, keyed ``split/stem``."""
    return {
        f"{p.parent.name}/{p.stem}": [[float(v) for v in line.split()] for line in p.read_text().splitlines()]
        for p in sorted((out / "labels").glob("*/*.txt"))
    }


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------- layout
def test_layout_and_data_yaml(dataset: tuple[Path, dict[str, Any]]) -> None:
    out, summary = dataset
    images = sorted(p.relative_to(out / "images") for p in (out / "images").glob("*/*"))
    labels = sorted(p.relative_to(out / "labels") for p in (out / "labels").glob("*/*"))
    assert [p.with_suffix("") for p in images] == [p.with_suffix("") for p in labels]
    assert sorted(p.stem for p in images) == [f"{k:06d}" for k in range(N_IMAGES)]
    assert {p.suffix for p in images} == {".jpg"} and {p.suffix for p in labels} == {".txt"}
    n_val = sum(p.parts[0] == "val" for p in images)
    assert n_val == round(0.2 * N_IMAGES) == 7
    assert {p.parts[0] for p in images} == {"train", "val"}

    data = yaml.safe_load((out / "data.yaml").read_text(encoding="utf-8"))
    assert data == {
        "path": str(out.resolve()),
        "train": "images/train",
        "val": "images/val",
        "names": {0: "person"},
        "nc": 1,
    }
    first = cv2.imread(str(out / "images" / images[0]))
    assert first is not None
    assert first.shape == (IMGSZ, IMGSZ, 3) and first.dtype == np.uint8
    assert 20 < float(first.mean()) < 235  # a rendered scene, not a blank image

    meta = _rows(out / "meta.csv")
    assert [r["image"] for r in meta] == [
        f"images/{p.as_posix()}" for p in sorted(images, key=lambda p: p.stem)
    ]
    for key in (
        "height_above_ground_m",
        "pitch_deg",
        "fx_px",
        "sun_elevation_deg",
        "n_people",
        "min_box_h_px",
    ):
        assert key in meta[0]
    on_disk = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert on_disk == {k: v for k, v in summary.items() if k not in ("seconds_total", "images_per_s")}
    assert on_disk["splits"] == {"train": N_IMAGES - 7, "val": 7}


def test_labels_lie_in_the_image_and_agree_with_the_tables(dataset: tuple[Path, dict[str, Any]]) -> None:
    out, summary = dataset
    labels = _labels(out)
    meta = {r["image"]: r for r in _rows(out / "meta.csv")}
    boxes = _rows(out / "boxes.csv")
    n_lines = 0
    for key, lines in labels.items():
        split, stem = key.split("/")
        row = meta[f"images/{split}/{stem}.jpg"]
        assert row["split"] == split
        assert len(lines) == int(row["n_people"])
        for cls, cx, cy, w, h in lines:
            assert cls == 0
            assert 0 < w <= 1 and 0 < h <= 1
            assert cx - w / 2 >= -1e-6 and cx + w / 2 <= 1 + 1e-6
            assert cy - h / 2 >= -1e-6 and cy + h / 2 <= 1 + 1e-6
        n_lines += len(lines)
        mine = [b for b in boxes if b["image"] == row["image"]]
        got = sorted(tuple(round(v * IMGSZ, 2) for v in line[1:]) for line in lines)
        want = sorted(
            (
                (int(b["x_min"]) + int(b["x_max"])) / 2,
                (int(b["y_min"]) + int(b["y_max"])) / 2,
                int(b["x_max"]) - int(b["x_min"]),
                int(b["y_max"]) - int(b["y_min"]),
            )
            for b in mine
        )
        np.testing.assert_allclose(np.array(got).reshape(-1, 4), np.array(want).reshape(-1, 4), atol=1e-3)
    assert n_lines == len(boxes) == summary["people_labelled"]
    heights = [int(b["y_max"]) - int(b["y_min"]) for b in boxes]
    rows = meta.values()
    assert summary["people_le_8px"] == sum(h <= 8 for h in heights)
    assert all(int(b["visible_px"]) >= 3 and 0 < float(b["visible_fraction"]) <= 1 for b in boxes)
    for r in rows:
        if int(r["n_people"]):
            sizes = [h for b, h in zip(boxes, heights, strict=True) if b["image"] == r["image"]]
            assert int(r["min_box_h_px"]) == min(sizes) and int(r["max_box_h_px"]) == max(sizes)


def test_boxes_hold_the_projected_footpoint_and_head(dataset: tuple[Path, dict[str, Any]]) -> None:
    """An unhidden person's footpoint and head top, projected by the camera in meta.csv,
    fall in its box; seen obliquely, the feet in the lower and the head in the upper third."""
    out, _ = dataset
    meta = {r["image"]: r for r in _rows(out / "meta.csv")}
    checked = oblique = 0
    for b in _rows(out / "boxes.csv"):
        if float(b["visible_fraction"]) < 0.95 or b["truncated"] == "1":
            continue
        m = meta[b["image"]]
        cam = Intrinsics(
            IMGSZ, IMGSZ, *(float(m[k]) for k in ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2"))
        )
        pose = Pose.from_gimbal(
            [float(m[k]) for k in ("camera_x_m", "camera_y_m", "camera_z_m")],
            float(m["azimuth_deg"]),
            float(m["pitch_deg"]),
            float(m["roll_deg"]),
        )
        points = [[float(b[f"{part}_{a}_m"]) for a in "xyz"] for part in ("foot", "head")]
        uv, _, in_front = project(cam, pose, np.array(points))
        assert in_front.all()
        x0, y0, x1, y1 = (int(b[k]) for k in ("x_min", "y_min", "x_max", "y_max"))
        for u, v in uv:
            assert x0 - 1.5 <= u <= x1 + 1.5
            assert y0 - 1.5 <= v <= y1 + 1.5
        (_, foot_v), (_, head_v) = uv
        if float(m["pitch_deg"]) > -60 and y1 - y0 >= 12:
            assert foot_v >= y1 - (y1 - y0) / 3 and head_v <= y0 + (y1 - y0) / 3
            oblique += 1
        checked += 1
    assert checked >= 60 and oblique >= 15


def test_views_and_people_vary(dataset: tuple[Path, dict[str, Any]]) -> None:
    out, summary = dataset
    meta = _rows(out / "meta.csv")
    heights = [int(b["y_max"]) - int(b["y_min"]) for b in _rows(out / "boxes.csv")]
    assert sum(h <= 8 for h in heights) >= 10  # small people
    assert sum(h >= 64 for h in heights) >= 2  # large people
    empty = sum(r["n_people"] == "0" for r in meta)
    assert 2 <= empty <= 0.5 * N_IMAGES  # background images, but most have people
    assert summary["images_without_people"] == empty
    assert {r["dam"] for r in meta} == {"case1", "case2"}
    assert {r["camera"] for r in meta} == {"wide", "zoom"}
    assert {r["capture"] for r in meta} == set(CAPTURE_MIX)
    pitch = [float(r["pitch_deg"]) for r in meta]
    assert -90 <= min(pitch) < -87 and -35 < max(pitch) <= -25  # nadir grid to the laser shots' 25° elevation
    above = [float(r["height_above_ground_m"]) for r in meta]
    # the high grid flies up to 150 m above the crest, which stands up to 21 m above the ground under it
    assert 10 <= min(above) < 30 and 100 < max(above) <= HIGH_HEIGHT_M[1] + 25
    sun = [float(r["sun_elevation_deg"]) for r in meta]
    assert min(sun) >= 20 and max(sun) <= 75 and max(sun) - min(sun) > 30
    for r in meta:
        if r["camera"] == "zoom":
            assert 6.83 <= float(r["focal_mm"]) <= 119.9
        else:
            assert float(r["focal_mm"]) == 4.5 and float(r["scale"]) in (0.25, 0.5, 1.0)
    assert any(float(r["focal_mm"]) in ZOOM_FOCALS_MM for r in meta if r["camera"] == "zoom")
    assert sum(int(r["n_distractors"]) > 0 for r in meta) >= 0.5 * N_IMAGES
    assert max(int(r["n_people_placed"]) for r in meta) >= 10
    assert summary["people_partly_hidden"] >= 3


def test_gcp_boards_show_as_unlabelled_look_alikes(dataset: tuple[Path, dict[str, Any]]) -> None:
    """Every image has the crest's boards; those in view are listed with boxes inside the
    crop, the aim of about a third of the captures, and never labelled as people."""
    out, summary = dataset
    meta = {r["image"]: r for r in _rows(out / "meta.csv")}
    boards = _rows(out / "boards.csv")
    assert summary["gcp_boards_seen"] == len(boards) >= 5
    assert summary["images_with_gcp_boards"] == len({b["image"] for b in boards}) >= 4
    for b in boards:
        x0, y0, x1, y1 = (int(b[k]) for k in ("x_min", "y_min", "x_max", "y_max"))
        assert 0 <= x0 < x1 <= IMGSZ and 0 <= y0 < y1 <= IMGSZ
        assert b["gcp"].startswith("GCP") and b["split"] == meta[b["image"]]["split"]
    assert {float(r["gcp_board_m"]) for r in meta.values()} <= {0.8, 1.2, 2.0}
    aimed = [r for r in meta.values() if r["aimed_at_board"] == "1"]
    assert 0.1 * N_IMAGES <= len(aimed) <= 0.6 * N_IMAGES
    # a board aimed at is in view in most of those images (the crop is cut round it in 70 %)
    assert sum(int(r["gcp_boards_seen"]) > 0 for r in aimed) >= 0.4 * len(aimed)


# ---------------------------------------------------------------------- determinism
def test_same_seed_same_bytes_another_seed_differs(tmp_path: Path) -> None:
    a, b, c, short = (tmp_path / name for name in ("a", "b", "c", "short"))
    (a / "images" / "train").mkdir(parents=True)
    (a / "labels").mkdir()
    (a / "images" / "train" / "000099.jpg").write_bytes(b"stale")
    (a / "labels" / "train.cache").write_bytes(b"stale")
    (a / "notes.txt").write_text("mine")
    for folder in (a, b):
        write_detector_dataset(folder, n_images=4, imgsz=64, seed=5, val_fraction=0.25)
    write_detector_dataset(c, n_images=4, imgsz=64, seed=6, val_fraction=0.25)
    write_detector_dataset(short, n_images=3, imgsz=64, seed=5, val_fraction=0.25)

    files_a, files_b, files_c = _files(a), _files(b), _files(c)
    assert "images/train/000099.jpg" not in files_a and "labels/train.cache" not in files_a
    assert files_a.pop("notes.txt") == b"mine"
    yaml_a, yaml_b = files_a.pop("data.yaml"), files_b.pop("data.yaml")  # they name their folders
    assert yaml_a.replace(str(a.resolve()).encode(), b"") == yaml_b.replace(str(b.resolve()).encode(), b"")
    assert files_a == files_b
    images_a = {k: v for k, v in files_a.items() if k.endswith(".jpg")}
    images_c = {k: v for k, v in files_c.items() if k.endswith(".jpg")}
    assert len(images_a) == 4
    assert sorted(images_a.values()) != sorted(images_c.values())
    assert files_a["meta.csv"] != files_c["meta.csv"]
    # image k depends on the seed and k only, not on how many images there are
    by_stem = {Path(k).name: v for k, v in images_a.items()}
    for k, v in _files(short).items():
        if k.endswith(".jpg"):
            assert by_stem[Path(k).name] == v


def test_sample_is_reproducible_in_memory() -> None:
    world = build_detector_world(11)
    one, two = render_detector_sample(world, 2, 64), render_detector_sample(world, 2, 64)
    assert np.array_equal(one.image, two.image)
    assert one.label_lines() == two.label_lines() and one.meta == two.meta
    assert one.jpeg() == two.jpeg()
    assert not np.array_equal(one.image, render_detector_sample(world, 3, 64).image)


# ---------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_images": 0}, "n_images 0"),
        ({"n_images": -3}, "n_images -3"),
        ({"n_images": 2.5}, "n_images 2.5"),
        ({"imgsz": 100}, "imgsz 100 must be a whole multiple of 32"),
        ({"imgsz": 32}, "imgsz 32 .* in 64…3040"),
        ({"imgsz": 3072}, "imgsz 3072"),
        ({"imgsz": 640.0}, "imgsz 640.0"),
        ({"seed": -1}, "seed -1"),
        ({"val_fraction": 1.0}, r"val_fraction 1.0 must lie in \[0, 1\)"),
        ({"dam": "case9"}, "unknown dam 'case9'.*'case1', 'case2'.*'all'"),
    ],
)
def test_bad_arguments_are_refused(tmp_path: Path, kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"n_images": 2, "imgsz": 64, "seed": 0, **kwargs}
    out = tmp_path / "never"
    with pytest.raises(DetectorDatasetError, match=message) as info:
        write_detector_dataset(out, **args)  # type: ignore[arg-type]
    assert isinstance(info.value, SceneError)
    assert not out.exists()
