"""The detector's flows on a tiny twin dataset: K-fold (folds grouped, per-fold scores,
mean ± std), the model to use (its sidecar says what it saw), the ablation, and the
cached train task (a second run trains nothing)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from damwatch.dataset import DetectorModels, DetectOutputs
from damwatch.detect.data import read_folds
from damwatch.detect.outputs import load_summary
from damwatch.detect.weights import load_model, read_sidecar
from damwatch.params import DetectParams, Params

pytestmark = [pytest.mark.flow, pytest.mark.usefixtures("prefect_server", "one_torch_thread")]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from damwatch.synth.detector import write_detector_dataset

    out = tmp_path_factory.mktemp("detector")
    write_detector_dataset(out / "train", n_images=8, imgsz=64, seed=5)
    write_detector_dataset(out / "test", n_images=3, imgsz=64, seed=6, val_fraction=0.0)
    return out


def _params(tmp: Path) -> Params:
    detect = DetectParams(variant="yolov8", imgsz=64, epochs=1, batch=4, kfold={"k": 2, "epochs": 1})  # type: ignore[arg-type]
    return Params(detect=detect)


def test_kfold_then_train(data: Path, tmp_path: Path) -> None:
    from flows.detect import kfold_flow, train_flow

    params, models = _params(tmp_path), DetectorModels(tmp_path / "models")
    cv = kfold_flow([data / "train"], models.path, params)
    assert cv["k"] == 2 and cv["images"] == 8 and [r["fold"] for r in cv["folds"]] == [0, 1]
    assert all(r["n_train"] + r["n_validate"] == 8 for r in cv["folds"])
    folds = read_folds(models.folds)
    assert sorted(set(folds.values())) == [0, 1] and all(k.startswith("train/images/") for k in folds)
    for key in ("map50", "f1"):
        s = cv["summary"][key]
        vals = [r[key] for r in cv["folds"]]
        assert s["mean"] == pytest.approx(sum(vals) / 2) and s["n"] == 2
    assert json.loads(models.kfold.read_text())["summary"] == cv["summary"]

    done = train_flow([data / "train"], models.path, params)
    side = read_sidecar(models.weights)
    assert done["n_images"] == 8 and side["n_images"] == 8 and side["variant"] == "yolov8"
    assert side["kfold"]["summary"] == cv["summary"] and side["names"] == {"0": "person"}
    assert side["training_sha256"] and side["data_sha256"]
    assert models.metrics_csv.read_text().startswith("epoch,box,cls,dfl,loss,lr")
    assert load_model(models.weights, variant="yolov8", imgsz=64).nc == 1

    # the same data and values: the train task is a cache hit (the same weights, no training)
    from tasks.detect import train_task

    state = train_task(
        [data / "train"],
        None,
        None,
        params.detect.training(),
        str(models.path / ".cache"),
        nms_iou=params.detect.predict.iou_thres,
        return_state=True,
    )
    assert state.name == "Cached"
    from damwatch.detect.weights import read_tensors

    cached, shipped = read_tensors(state.result()["weights"]), read_tensors(models.weights)
    assert cached.keys() == shipped.keys() and all(torch.equal(cached[k], shipped[k]) for k in cached)


def test_training_with_a_validation_set_logs_its_curve(data: Path, tmp_path: Path) -> None:
    """``--val`` scores the EMA weights after every epoch: the curve DVC plots; the weights
    are the same as without it (validation chooses nothing)."""
    import pandas as pd

    from flows.detect import train_flow

    params = _params(tmp_path)
    params = params.model_copy(update={"detect": params.detect.model_copy(update={"epochs": 2})})
    models = DetectorModels(tmp_path / "models")
    train_flow([data / "train"], models.path, params, val=[data / "test"])
    curve = pd.read_csv(models.metrics_csv)
    assert list(curve["epoch"]) == [1, 2]
    for col in ("val_map50", "val_map50_95", "val_precision", "val_recall"):
        assert curve[col].between(0, 1).all(), col
    assert (curve["val_map50"] >= curve["val_map50_95"]).all()

    from damwatch.detect.weights import read_tensors

    blind = DetectorModels(tmp_path / "blind")
    train_flow([data / "train"], blind.path, params)
    a, b = read_tensors(models.weights), read_tensors(blind.weights)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert "val_map50" not in pd.read_csv(blind.metrics_csv)


def test_ablation_compares_configurations_on_one_test_set(data: Path, tmp_path: Path) -> None:
    from flows.detect import ablation_flow

    out = tmp_path / "ablation.json"
    doc = ablation_flow(
        [data / "train"], [data / "test"], [("yolov8", "ciou"), ("yolov8", "wiou3")], out, _params(tmp_path)
    )
    assert [(r["variant"], r["box_loss"]) for r in doc["rows"]] == [("yolov8", "ciou"), ("yolov8", "wiou3")]
    assert doc["rows"][0]["map50_minus_first"] == 0.0 and doc["test_images"] == 3
    assert doc["rows"][0]["parameters"] == doc["rows"][1]["parameters"]  # the loss changes no weights' shape
    assert json.loads(out.read_text())["rows"] == doc["rows"]


def test_the_same_tables_from_threads_and_from_a_two_worker_dask_cluster(
    tiny_twin: Path, tmp_path: Path
) -> None:
    """The per-image detection tasks fan out; where they run changes no bit of the table."""
    import cv2
    import pandas as pd
    from prefect.settings import PREFECT_TASKS_REFRESH_CACHE, temporary_settings

    from damwatch.dataset import DamData
    from flows.detect import detect_flow
    from tests.test_detect_pipeline import random_weights

    images = tmp_path / "images"
    images.mkdir()
    flight = DamData(tiny_twin).epoch(DamData(tiny_twin).epoch_ids()[0])
    for jpg in sorted(flight.images().glob("*.JPG"))[:4]:  # a corner of each: 12 tiles, not 192
        cv2.imwrite(str(images / jpg.name), cv2.imread(str(jpg))[:128, :192])
    (images / "broken.jpg").write_bytes(b"\xff\xd8 not a JPEG")
    weights = random_weights(tmp_path / "w.safetensors", imgsz=64)
    predict = {"conf_thres": 0.01, "min_score": 0.0, "weights": str(weights)}
    params = Params(detect=DetectParams(predict=predict))  # type: ignore[arg-type]
    runs = {}
    for runner in (None, "local"):
        out = tmp_path / f"out-{runner}"
        with temporary_settings({PREFECT_TASKS_REFRESH_CACHE: True}):  # each run computes afresh
            runs[runner] = detect_flow(images, out, params, dam="d", epoch="e", dask=runner)
        assert runs[runner].skipped.keys() == {"broken.jpg"} and runs[runner].images == 4
        assert runs[runner].cached == 0 and runs[runner].task_runner == (runner or "threads")
        assert load_summary(DetectOutputs(out)) == runs[runner]
    threads = pd.read_parquet(tmp_path / "out-None" / "detections.parquet")
    dask = pd.read_parquet(tmp_path / "out-local" / "detections.parquet")
    assert len(threads) > 0 and threads.equals(dask)
    for label in (tmp_path / "out-None" / "labels").iterdir():
        assert label.read_bytes() == (tmp_path / "out-local" / "labels" / label.name).read_bytes()


def test_frames_too_coarse_for_people_are_named_not_searched(tiny_twin: Path, tmp_path: Path) -> None:
    """The tiny twin's 800 px wide frames sample the ground at 7-34 cm a pixel (12 cm for the
    nadir grid: a person's shoulders 4 px): counted with their GSD, not searched; its zoom
    shots (1.3 cm) are."""
    from damwatch.dataset import DamData
    from flows.detect import detect_flow
    from tests.test_detect_pipeline import random_weights

    flight = DamData(tiny_twin).epoch(DamData(tiny_twin).epoch_ids()[0])
    weights = random_weights(tmp_path / "w.safetensors", imgsz=64)
    params = Params(detect=DetectParams(predict={"conf_thres": 0.5, "weights": str(weights)}))  # type: ignore[arg-type]
    wide = sorted(p.name for p in flight.images().glob("*_W.JPG"))
    stale = (
        tmp_path / "out" / "labels" / f"{Path(wide[0]).stem}.txt"
    )  # an earlier pass's, at another GSD rule
    stale.parent.mkdir(parents=True)
    stale.write_text("0 0.5 0.5 0.01 0.02 0.9\n")
    res = detect_flow(flight.images(), tmp_path / "out", params, dam="d", epoch="e")
    zoom = sorted(p.name for p in flight.images().glob("*_Z.JPG"))
    assert sorted(res.too_coarse) == wide and res.images == len(zoom) == 8
    assert min(res.too_coarse.values()) > 0.07 and max(res.too_coarse.values()) < 0.4
    assert json.loads((tmp_path / "out" / "detect.json").read_text())["too_coarse"] == res.too_coarse
    assert sorted(p.stem for p in (tmp_path / "out" / "labels").glob("*.txt")) == [Path(z).stem for z in zoom]
