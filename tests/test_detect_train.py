"""Training: a 2-epoch run lowers the loss, a killed run resumes to the same weights, and
weights load only into the model they were trained for."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from damwatch.detect.augment import Augmenter
from damwatch.detect.model import build_model
from damwatch.detect.train import EMA, batch_order, lr_factor, train
from damwatch.detect.weights import (
    FORMAT,
    load_model,
    read_json_sidecar,
    read_sidecar,
    read_tensors,
    write_tensors,
)
from damwatch.errors import ConfigError, InputFileError
from damwatch.params import DetectParams

SIZE = 64


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _data(n: int = 6, seed: int = 0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Grey images, each with one or two red 'people' (boxes in pixels)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = torch.full((3, SIZE, SIZE), 0.4)
        boxes = []
        for _ in range(int(rng.integers(1, 3))):
            w, h = int(rng.integers(6, 14)), int(rng.integers(14, 28))
            x, y = int(rng.integers(0, SIZE - w)), int(rng.integers(0, SIZE - h))
            img[:, y : y + h, x : x + w] = torch.tensor([0.9, 0.15, 0.1]).view(3, 1, 1)
            boxes.append([0, x, y, x + w, y + h])
        out.append((img, torch.tensor(boxes, dtype=torch.float32)))
    return out


PARAMS = DetectParams(
    variant="yolov8",
    scale="n",
    box_loss="wiou3",
    imgsz=SIZE,
    epochs=2,
    batch=2,
    lr0=0.02,
    warmup_epochs=0.5,
    ema_tau=5.0,
    wiou_momentum=0.05,
    augment=False,
)


def _state(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_two_epochs_lower_the_loss_and_a_killed_run_resumes_to_the_same_weights(tmp_path: Path) -> None:
    data = _data()
    whole = build_model("yolov8", "n", 1, seed=0)
    res = train(whole, data, PARAMS, tmp_path / "whole")
    assert len(res.history) == 2
    assert res.history[1]["loss"] < res.history[0]["loss"]
    assert res.history[0]["lr"] > res.history[1]["lr"]  # linear decay

    # killed after epoch 1: only the checkpoint is left; a new process builds a model
    # (other initial weights, even) and resumes
    first = build_model("yolov8", "n", 1, seed=0)
    part = train(first, data, PARAMS, tmp_path / "killed", stop_after_epochs=1)
    assert len(part.history) == 1 and not part.weights.exists()
    again = build_model("yolov8", "n", 1, seed=123)
    resumed = train(again, data, PARAMS, tmp_path / "killed", resume=True)
    assert resumed.history == res.history
    a, b = _state(whole), _state(again)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), [k for k in a if not torch.equal(a[k], b[k])][:5]
    wa, wb = read_tensors(res.weights), read_tensors(resumed.weights)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert (tmp_path / "killed" / "metrics.csv").read_text().count("\n") == 3  # header + 2 epochs
    # the Wise-IoU running mean moved and travelled with the checkpoint
    assert read_tensors(resumed.checkpoint)["loss.wiou.iou_mean"].item() != 1.0


def test_resume_refuses_a_checkpoint_of_another_model(tmp_path: Path) -> None:
    data = _data(2)
    params = PARAMS.model_copy(update={"epochs": 1})
    train(build_model("yolov8", "n", 1, seed=0), data, params, tmp_path)
    with pytest.raises(
        ConfigError, match="cannot resume: the checkpoint's variant is 'yolov8', this run's 'yolov8-p2'"
    ):
        train(
            build_model("yolov8-p2", "n", 1, seed=0),
            data,
            params.model_copy(update={"variant": "yolov8-p2"}),
            tmp_path,
            resume=True,
        )


def test_weights_load_only_into_their_model(tmp_path: Path) -> None:
    model = build_model("yolov8", "n", 1, seed=0)
    path = tmp_path / "w.safetensors"
    write_tensors(
        path,
        {f"model.{k}": v for k, v in model.state_dict().items()},
        {"variant": "yolov8", "scale": "n", "nc": 1, "imgsz": 640},
    )
    loaded = load_model(path, variant="yolov8", imgsz=640)
    assert all(torch.equal(v, loaded.state_dict()[k]) for k, v in model.state_dict().items())
    with pytest.raises(ConfigError, match="weights of variant 'yolov8', not 'dam'"):
        load_model(path, variant="dam")
    with pytest.raises(ConfigError, match="trained at imgsz 640, not 960"):
        load_model(path, imgsz=960)
    # a sidecar that lies about the variant: the tensors do not fit, and nothing is half-loaded
    side = json.loads(path.with_suffix(".json").read_text())
    path.with_suffix(".json").write_text(json.dumps(side | {"variant": "yolov8-p2"}))
    with pytest.raises(ConfigError, match="do not fit yolov8-p2-n"):
        load_model(path)
    # a pickle is not weights
    bad = tmp_path / "p.safetensors"
    torch.save({"x": torch.zeros(1)}, bad)
    bad.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(InputFileError, match="not a readable safetensors file"):
        load_model(bad)
    with pytest.raises(InputFileError, match="no sidecar"):
        load_model(tmp_path / "none.safetensors")


def test_one_sidecar_reader_names_the_file_and_what_is_wrong(tmp_path: Path) -> None:
    weights = tmp_path / "m.safetensors"
    side = weights.with_suffix(".json")
    side.write_text(json.dumps({"format": FORMAT, "imgsz": 64}))
    assert read_sidecar(weights) == {"format": FORMAT, "imgsz": 64}
    assert read_json_sidecar(side, FORMAT, "x", "y")["imgsz"] == 64
    with pytest.raises(InputFileError, match=r"m\.json.*expected format 'damwatch-onnx"):
        read_json_sidecar(side, "damwatch-onnx-1", "the ONNX file", "NAME.onnx.json")
    side.write_text("{not json")
    with pytest.raises(InputFileError, match="cannot read the sidecar of the weights"):
        read_sidecar(weights)
    side.write_text("[1, 2]")
    with pytest.raises(InputFileError, match="not the sidecar of the weights"):
        read_sidecar(weights)


def test_training_input_checks() -> None:
    model = build_model("yolov8", "n", 1, seed=0)
    with pytest.raises(ConfigError, match="no training images"):
        train(model, [], PARAMS, "unused")
    with pytest.raises(ConfigError, match=r"images must be \(3, 64, 64\)"):
        train(model, [(torch.zeros(3, 32, 32), torch.zeros(0, 5))], PARAMS, "unused")


def test_schedule_ema_and_batch_order() -> None:
    assert lr_factor(0, 10, 0.01) == 1.0
    assert lr_factor(10, 10, 0.01) == pytest.approx(0.01)
    assert torch.equal(batch_order(10, 3, 1), batch_order(10, 3, 1))
    assert not torch.equal(batch_order(10, 3, 1), batch_order(10, 3, 2))
    assert sorted(batch_order(10, 3, 1).tolist()) == list(range(10))
    lin = torch.nn.Linear(1, 1, bias=False)
    lin.weight.data.fill_(0.0)
    ema = EMA(lin, decay=0.5, tau=1e-9)  # d = 0.5 from the first update
    lin.weight.data.fill_(1.0)
    ema.update(lin)
    ema.update(lin)
    assert ema.module.weight.item() == pytest.approx(0.75)


def test_build_model_seed_is_reproducible_and_leaves_the_global_state() -> None:
    before = torch.random.get_rng_state()
    a, b = build_model("yolov8", "n", seed=5), build_model("yolov8", "n", seed=5)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())


def test_augmented_samples_depend_only_on_seed_epoch_and_image() -> None:
    data = _data(4)
    aug = Augmenter(SIZE, seed=1)
    a = aug(data, 2, 3)
    assert a[0].shape == (3, SIZE, SIZE) and a[1].shape[1] == 5
    aug(data, 0, 0)  # asking for others in between changes nothing
    b = aug(data, 2, 3)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    c = aug(data, 3, 3)
    assert not torch.equal(a[0], c[0])
    assert (a[1][:, 1:] >= 0).all() and (a[1][:, 1:] <= SIZE).all()


def test_training_with_augmentation_runs_and_resumes_the_same(tmp_path: Path) -> None:
    data = _data(4)
    params = PARAMS.model_copy(update={"augment": True, "epochs": 2, "batch": 4})
    whole = build_model("yolov8", "n", 1, seed=0)
    res = train(whole, data, params, tmp_path / "a")
    train(build_model("yolov8", "n", 1, seed=0), data, params, tmp_path / "b", stop_after_epochs=1)
    again = build_model("yolov8", "n", 1, seed=7)
    resumed = train(again, data, params, tmp_path / "b", resume=True)
    assert resumed.history == res.history and all(math.isfinite(r["loss"]) for r in res.history)
    assert all(torch.equal(v, again.state_dict()[k]) for k, v in whole.state_dict().items())
