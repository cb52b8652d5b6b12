"""A lengthened training schedule (``detect.extended_from_epochs``): the finished short run,
continued from its last checkpoint with the longer schedule's learning rate — the same
weights however it was reached (in one go, killed and resumed, or by hand)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from damwatch.detect.fit import fit_detector, lengthened
from damwatch.detect.sources import DetectionDataset, read_dataset
from damwatch.detect.train import lr_factor
from damwatch.detect.weights import read_tensors
from damwatch.errors import ConfigError
from damwatch.params import DetectParams

SHORT = DetectParams(imgsz=64, epochs=1, batch=4, warmup_epochs=0.0, augment=False)
LONG = SHORT.model_copy(update={"epochs": 2, "extended_from_epochs": 1})


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> DetectionDataset:
    from damwatch.synth.detector import write_detector_dataset

    out = tmp_path_factory.mktemp("detector")
    write_detector_dataset(out, n_images=4, imgsz=64, seed=5, val_fraction=0.0)
    return read_dataset(out)


def _same(a: Path, b: Path) -> bool:
    ta, tb = read_tensors(a), read_tensors(b)
    return ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


def test_a_lengthened_schedule_continues_the_finished_short_run(
    dataset: DetectionDataset, tmp_path: Path
) -> None:
    names = dataset.names
    short = fit_detector(dataset.items, names, SHORT, tmp_path / "short")
    long = fit_detector(dataset.items, names, LONG, tmp_path / "long")
    assert len(long.history) == 2 and long.history[0] == short.history[0]
    assert _same(tmp_path / "long" / "first-1-epochs" / "best.safetensors", short.weights)
    # the second epoch runs at the longer schedule's rate for it (a warm restart)
    assert long.history[1]["lr"] == pytest.approx(SHORT.lr0 * lr_factor(1, 2, SHORT.lrf))

    # by hand: the short run's checkpoint resumed under a 2-epoch schedule
    hand = tmp_path / "hand"
    shutil.copytree(tmp_path / "short", hand)
    by_hand = fit_detector(dataset.items, names, SHORT.model_copy(update={"epochs": 2}), hand, resume=True)
    assert by_hand.history == long.history and _same(by_hand.weights, long.weights)

    # killed inside the first part, or between the parts, then resumed: the same weights
    longer = SHORT.model_copy(update={"epochs": 3, "extended_from_epochs": 2})
    whole = fit_detector(dataset.items, names, longer, tmp_path / "whole")
    for stop in (1, 2):
        killed = tmp_path / f"killed-{stop}"
        stopped = fit_detector(dataset.items, names, longer, killed, stop_after_epochs=stop)
        assert len(stopped.history) == stop and (killed / "last.safetensors").exists() == (stop == 2)
        resumed = fit_detector(dataset.items, names, longer, killed, resume=True)
        assert resumed.history == whole.history and _same(resumed.weights, whole.weights)

    # one schedule of 2 epochs is another model
    single = fit_detector(dataset.items, names, SHORT.model_copy(update={"epochs": 2}), tmp_path / "single")
    assert not _same(single.weights, long.weights)


def test_the_lengthened_part_must_be_shorter_than_the_whole() -> None:
    with pytest.raises(ValueError, match=r"extended_from_epochs \(20\) must be fewer than epochs \(20\)"):
        DetectParams(epochs=20, extended_from_epochs=20)
    assert lengthened(LONG) == (1, SHORT)
    with pytest.raises(ConfigError, match="not lengthened"):
        lengthened(SHORT)
    with pytest.raises(ConfigError, match=r"extended_from_epochs \(1\) must be fewer than epochs \(1\)"):
        lengthened(LONG.model_copy(update={"epochs": 1}))
    # the shipped recipe, and epochs given alone: one schedule of them
    assert (DetectParams().epochs, DetectParams().extended_from_epochs) == (32, 20)
    assert DetectParams(epochs=12).extended_from_epochs is None
    assert DetectParams.model_validate({"epochs": 40, "extended_from_epochs": 32}).extended_from_epochs == 32
