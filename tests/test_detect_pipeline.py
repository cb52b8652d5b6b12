"""The detector as a product: scoring a model on a dataset, K-fold bookkeeping, the
detections table, the model looked up where it is shipped, and `damwatch detect` run as a
user runs it (predict and evaluate; train and kfold are flows, in test_flow_detect.py)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from damwatch import store
from damwatch.detect.data import LabelledImage
from damwatch.detect.evaluate import EVAL_CONF, evaluate_images, evaluate_weights, evaluation_doc, labels_px
from damwatch.detect.kfold import fold_indices, image_keys, summarise_folds
from damwatch.detect.model import build_model
from damwatch.detect.output import DETECTION_COLUMNS, detections_frame
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.weights import load_model, model_hash, resolve_weights, state_tensors, write_tensors
from damwatch.errors import ConfigError, InputFileError
from damwatch.params import PredictParams
from tests.test_cli import damwatch

SIZE = 64


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _write_yolo(
    root: Path, boxes_per_image: list[list[tuple[float, float, float, float]]]
) -> list[LabelledImage]:
    """Images of SIZE px with the given normalised ``cx, cy, w, h`` boxes; a YOLO dataset."""
    (root / "images" / "train").mkdir(parents=True)
    (root / "labels" / "train").mkdir(parents=True)
    (root / "data.yaml").write_text("names: [person]\ntrain: images/train\n")
    items = []
    for i, boxes in enumerate(boxes_per_image):
        img = root / "images" / "train" / f"{i:03d}.png"
        cv2.imwrite(str(img), np.full((SIZE, SIZE, 3), 100, np.uint8))
        lines = "".join(f"0 {cx} {cy} {w} {h}\n" for cx, cy, w, h in boxes)
        (root / "labels" / "train" / f"{i:03d}.txt").write_text(lines)
        items.append(LabelledImage(img, np.array([[0, *b] for b in boxes], np.float32).reshape(-1, 5)))
    return items


def test_labels_in_pixels() -> None:
    item = LabelledImage(Path("x.png"), np.array([[0, 0.5, 0.25, 0.2, 0.1]], np.float32))
    got = labels_px(item, 200, 100)
    assert torch.allclose(got, torch.tensor([[0.0, 80.0, 20.0, 120.0, 30.0]]))


def test_a_perfect_and_a_blind_detector_score_one_and_zero(tmp_path: Path) -> None:
    items = _write_yolo(tmp_path / "d", [[(0.5, 0.5, 0.25, 0.5)], [(0.25, 0.25, 0.125, 0.25)], []])
    truth = {it.image.name: labels_px(it, SIZE, SIZE) for it in items}
    order = iter(items)

    def perfect(batch: torch.Tensor) -> list[torch.Tensor]:  # the labels themselves, score 0.9
        gt = truth[next(order).image.name]
        return [torch.cat((gt[:, 1:], torch.full((len(gt), 1), 0.9), gt[:, :1]), 1) for _ in batch]

    ev = evaluate_images(perfect, items, imgsz=SIZE)
    r = ev.result
    assert (r.n_images, r.n_boxes) == (3, 2)
    assert r.map50 == pytest.approx(1.0) and r.map50_95 == pytest.approx(1.0)
    assert (r.precision, r.recall, r.f1) == (pytest.approx(1.0), pytest.approx(1.0), pytest.approx(1.0))
    assert r.fp_per_background_image == 0.0
    doc = evaluation_doc(r)
    assert set(doc) >= {"precision", "recall", "f1", "map50", "map50_95", "ap50_tiny", "ap50_small"}
    assert doc["ap50_large"] is None  # no person ≥ 32 px: null, not NaN, in the JSON
    json.dumps(doc, allow_nan=False)

    blind = evaluate_images(lambda b: [torch.zeros(0, 6) for _ in b], items, imgsz=SIZE).result
    assert blind.map50 == 0.0 and blind.recall == 0.0


def test_an_unreadable_image_is_named_and_the_rest_scored(tmp_path: Path) -> None:
    items = _write_yolo(tmp_path / "d", [[(0.5, 0.5, 0.25, 0.5)], [(0.5, 0.5, 0.25, 0.5)]])
    items[1].image.write_bytes(b"not an image")
    ev = evaluate_images(lambda b: [torch.zeros(0, 6) for _ in b], items, imgsz=SIZE)
    assert ev.result.n_images == 1 and list(ev.skipped) == ["001.png"]
    assert "cannot decode" in ev.skipped["001.png"]


def test_fold_indices_and_their_summary() -> None:
    splits = fold_indices([0, 1, 2, 0, 1, 2, 0], 3)
    assert splits[0] == ([1, 2, 4, 5], [0, 3, 6])
    assert all(sorted(t + v) == list(range(7)) for t, v in splits)
    with pytest.raises(ConfigError, match="fold 2 of 3 has no images"):
        fold_indices([0, 1, 0, 1], 3)
    with pytest.raises(ConfigError, match="outside"):
        fold_indices([0, 5], 2)
    rows = [{"map50": 0.5, "f1": 0.4}, {"map50": 0.7, "f1": None}, {"map50": 0.6, "f1": float("nan")}]
    s = summarise_folds(rows, keys=("map50", "f1"))
    assert s["map50"]["mean"] == pytest.approx(0.6) and s["map50"]["std"] == pytest.approx(0.1)
    assert s["map50"]["n"] == 3 and (s["map50"]["min"], s["map50"]["max"]) == (0.5, 0.7)
    assert s["f1"] == {"mean": 0.4, "std": None, "min": 0.4, "max": 0.4, "n": 1}


def test_image_keys_do_not_depend_on_where_the_data_lies(tmp_path: Path) -> None:
    for base in ("a", "b"):
        items = _write_yolo(tmp_path / base / "twin", [[], []])
        keys = image_keys([i.image for i in items], [tmp_path / base / "twin"])
        assert keys == ["twin/images/train/000.png", "twin/images/train/001.png"]
    coco = tmp_path / "coco"
    (coco / "annotations").mkdir(parents=True)
    (coco / "images").mkdir()
    (coco / "images" / "x.jpg").write_bytes(b"")
    assert image_keys([coco / "images" / "x.jpg"], [coco / "annotations" / "i.json"]) == ["coco/images/x.jpg"]
    with pytest.raises(ConfigError, match="not inside"):
        image_keys([tmp_path / "elsewhere.png"], [tmp_path / "a" / "twin"])


def test_detections_table_rows_are_clipped_and_stored(tmp_path: Path) -> None:
    dets = {
        "B.JPG": torch.tensor([[-5.0, 10.0, 20.0, 40.0, 0.8, 0.0], [90.0, 5.0, 120.0, 9.0, 0.3, 0.0]]),
        "A.JPG": torch.zeros(0, 6),
        "C.JPG": torch.tensor([[150.0, 10.0, 160.0, 20.0, 0.9, 0.0]]),  # wholly outside: dropped
    }
    sizes = {"A.JPG": (100, 50), "B.JPG": (100, 50), "C.JPG": (100, 50)}
    frame = detections_frame(dets, sizes, {0: "person"}, "abc123")
    assert list(frame.columns) == list(DETECTION_COLUMNS)
    assert frame["image"].tolist() == ["B.JPG", "B.JPG"]
    assert frame.iloc[0][["x0_px", "y0_px", "x1_px", "y1_px"]].tolist() == [0.0, 10.0, 20.0, 40.0]
    assert frame.iloc[1]["x1_px"] == 100.0 and frame.iloc[1]["class_name"] == "person"
    store.append(tmp_path, "detections", frame, dam="d", epoch="e1", crs="", frame="image", producer="abc123")
    back = store.read(tmp_path, "detections", dam="d")
    assert len(back) == 2 and set(back["model"]) == {"abc123"}


def random_weights(path: Path, variant: str = "yolov8", imgsz: int = SIZE) -> Path:
    """Seeded untrained weights of ``variant`` at scale n in damwatch's format."""
    model = build_model(variant, "n", 1, seed=0)
    side = {
        "variant": variant,
        "scale": "n",
        "nc": 1,
        "imgsz": imgsz,
        "box_loss": "ciou",
        "names": {"0": "person"},
    }
    write_tensors(path, state_tensors(model, "model."), side)
    return path


def test_weights_are_found_here_then_where_damwatch_lies(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    w = random_weights(tmp_path / "m.safetensors")
    monkeypatch.chdir(tmp_path)
    assert resolve_weights("m.safetensors") == Path("m.safetensors")
    assert resolve_weights(w) == w
    assert resolve_weights("pyproject.toml").name == "pyproject.toml"  # damwatch's own folder
    with pytest.raises(InputFileError, match="damwatch detect train"):
        resolve_weights("nowhere/detector.safetensors")
    assert model_hash(w) == model_hash(tmp_path / "m.safetensors") and len(model_hash(w)) == 16


def test_a_model_is_scored_with_the_pipeline_s_overlap_suppression(tmp_path: Path) -> None:
    """evaluate_weights runs the model at ``detect.predict``'s NMS IoU (K-fold validation,
    the ablation and ``detect evaluate`` all score through it) and says which it used."""
    weights = random_weights(tmp_path / "w.safetensors")
    items = _write_yolo(tmp_path / "data", [[(0.5, 0.5, 0.25, 0.5)], [(0.3, 0.3, 0.2, 0.4)]])
    tight, doc = evaluate_weights(weights, items, PredictParams(iou_thres=0.1, max_det=50))
    loose, _ = evaluate_weights(weights, items, PredictParams(iou_thres=0.9, max_det=50))
    assert doc["nms_iou"] == 0.1 and doc["model"] == model_hash(weights)
    assert (doc["variant"], doc["scale"], doc["imgsz"], doc["sliced"]) == ("yolov8", "n", SIZE, False)
    assert sum(map(len, tight.predictions)) < sum(map(len, loose.predictions))
    by_hand = evaluate_images(ModelPredictor(load_model(weights), EVAL_CONF, 0.1, 50), items, imgsz=SIZE)
    assert all(torch.equal(a, b) for a, b in zip(tight.predictions, by_hand.predictions, strict=True))
    assert doc["map50"] == evaluation_doc(by_hand.result)["map50"]


def test_detect_predict_and_evaluate_as_a_user_runs_them(tmp_path: Path) -> None:
    weights = random_weights(tmp_path / "w.safetensors")
    data = tmp_path / "data"
    _write_yolo(data, [[(0.5, 0.5, 0.25, 0.5)], [(0.3, 0.3, 0.2, 0.4)], []])
    images = data / "images" / "train"
    (images / "broken.jpg").write_bytes(b"\xff\xd8 truncated")
    out = tmp_path / "pred"
    r = damwatch(
        "detect",
        "predict",
        "--weights",
        str(weights),
        "--images",
        str(images),
        "--out",
        str(out),
        "--whole",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "skipped: broken.jpg" in r.stderr and "Traceback" not in r.stderr
    labels = sorted(p.name for p in (out / "labels").iterdir())
    assert labels == ["000.txt", "001.txt", "002.txt"]
    table = pd.read_parquet(out / "detections.parquet")
    assert list(table.columns) == list(DETECTION_COLUMNS)
    for line in (out / "labels" / "000.txt").read_text().splitlines():
        assert len(line.split()) == 6  # class cx cy w h score
    summary = json.loads((out / "detect.json").read_text())
    assert summary["images"] == 3 and "broken.jpg" in summary["skipped"]

    e = tmp_path / "E.json"
    r = damwatch(
        "detect", "evaluate", "--weights", str(weights), "--data", str(data), "--out", str(e), cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(e.read_text())
    for key in ("precision", "recall", "f1", "map50", "map50_95", "ap50_tiny", "ap50_small", "ap50_large"):
        assert key in doc and (doc[key] is None or 0.0 <= doc[key] <= 1.0)
    assert (doc["n_images"], doc["n_boxes"]) == (3, 2)
    assert doc["nms_iou"] == 0.7 and doc["model"] == model_hash(weights) and doc["skipped"] == 1
    assert (tmp_path / "E_pr.png").is_file() and (tmp_path / "E_pr.svg").is_file()


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("missing", "no such weights file"),
        ("pickle", "not a readable safetensors file"),
        ("no_images", "no such folder (--images)"),
    ],
)
def test_detect_user_mistakes_are_one_line(tmp_path: Path, setup: str, message: str) -> None:
    images = tmp_path / "imgs"
    images.mkdir()
    weights = random_weights(tmp_path / "w.safetensors")
    if setup == "missing":
        weights = tmp_path / "none.safetensors"
    elif setup == "pickle":
        torch.save({"x": torch.zeros(1)}, weights)  # a pickle where safetensors belong: never loaded
    elif setup == "no_images":
        images = tmp_path / "nope"
    r = damwatch(
        "detect",
        "predict",
        "--weights",
        str(weights),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "o"),
        cwd=tmp_path,
    )
    assert r.returncode == 1, r.stdout + r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_flight_s_detections_matched_to_known_people(tmp_path: Path) -> None:
    from damwatch.detect.score import match_flight, recall_by_size

    truth = pd.DataFrame(
        [
            ("A.JPG", "P1", 10, 10, 20, 30),  # found: the second line overlaps it well
            ("A.JPG", "P2", 60, 10, 64, 14),  # tiny, missed at IoU 0.5 but its centre is hit
            ("B.JPG", "P3", 0, 0, 40, 40),  # no detections in B
        ],
        columns=["image", "id", "x_min", "y_min", "x_max", "y_max"],
    )
    labels = tmp_path / "labels"
    labels.mkdir()
    w, h = 100, 50
    (labels / "A.txt").write_text(
        f"0 {62 / w} {12 / h} {10 / w} {10 / h} 0.4\n"  # around P2: IoU 16/100, centre inside
        f"0 {15 / w} {20 / h} {10 / w} {20 / h} 0.9\n"  # P1 exactly
        f"0 {90 / w} {40 / h} {4 / w} {4 / h} 0.3\n"  # nobody
    )
    m = match_flight(labels, truth, {"A.JPG": (w, h), "B.JPG": (w, h), "C.JPG": (w, h)})
    assert m.owner == {"A.JPG#2": "P1"} and m.detections == 3
    assert m.boxes.set_index("id")["found"].to_dict() == {"P1": True, "P2": False, "P3": False}
    assert m.boxes.set_index("id")["centre_hit"].to_dict() == {"P1": True, "P2": True, "P3": False}
    bands = recall_by_size(m.boxes)
    assert bands["tiny"] == {"boxes": 2, "recall": 0.5, "centre_recall": 1.0}
    assert bands["large"] == {"boxes": 1, "recall": 0.0, "centre_recall": 0.0}
    assert bands["small"]["boxes"] == 0 and bands["small"]["recall"] is None
    from damwatch.detect.score import HEIGHT_BANDS_PX

    tall = recall_by_size(m.boxes, HEIGHT_BANDS_PX, "height_px")  # heights 20, 4, 40
    assert tall["below_8"] == {"boxes": 1, "recall": 0.0, "centre_recall": 1.0}
    assert tall["16_to_32"]["recall"] == 1.0 and tall["from_32"]["boxes"] == 1
    assert tall["8_to_16"] == {"boxes": 0, "recall": None, "centre_recall": None}


def test_a_detection_is_on_what_its_box_covers() -> None:
    from damwatch.detect.boards import covering

    boxes = np.array([[10.0, 10.0, 20.0, 30.0], [50.0, 50.0, 52.0, 52.0]])
    points = np.array([[15.0, 20.0], [21.5, 31.0], [23.0, 20.0], [60.0, 60.0]])
    got = covering(boxes, points, margin_px=2.0)
    assert got.tolist() == [[True, True, False, False], [False, False, False, False]]
    assert covering(boxes, points, margin_px=0.0)[0].tolist() == [True, False, False, False]
    assert covering(np.zeros((0, 4)), points).shape == (0, 4)
    assert covering(boxes, np.zeros((0, 2))).shape == (2, 0)


def test_detections_on_the_gcp_boards_are_listed(tmp_path: Path) -> None:
    from damwatch.detect.boards import detections_on_boards, read_board_sightings, write_board_sightings
    from damwatch.detect.summary import BoardHit
    from damwatch.errors import InputFileError

    path = tmp_path / "gcp_boards.csv"
    write_board_sightings([("GCP01", "A.JPG", 15.0, 20.0), ("GCP02", "A.JPG", 80.0, 80.0)], path)
    boards = read_board_sightings(path)
    assert boards == {"A.JPG": [("GCP01", 15.0, 20.0), ("GCP02", 80.0, 80.0)]}
    dets = {
        "A.JPG": torch.tensor([[0.0, 0.0, 5.0, 5.0, 0.9, 0.0], [10.0, 10.0, 20.0, 30.0, 0.6, 0.0]]),
        "B.JPG": torch.tensor([[10.0, 10.0, 20.0, 30.0, 0.8, 0.0]]),  # no board known in B
    }
    assert detections_on_boards(dets, boards) == (BoardHit("A.JPG", 2, "GCP01", 0.6),)
    assert detections_on_boards({"A.JPG": torch.zeros(0, 6)}, boards) == ()
    (tmp_path / "bad.csv").write_text("gcp,image,u\nGCP01,A.JPG,3\n")
    with pytest.raises(InputFileError, match=r"bad\.csv: no column u_px, v_px"):
        read_board_sightings(tmp_path / "bad.csv")
