"""The one module that knows the folder layout."""

from __future__ import annotations

from pathlib import Path

from damwatch.dataset import DamData, DetectorData, EpochData


def test_an_epoch_is_its_rgb_folder_or_a_bare_folder_of_images(tmp_path: Path) -> None:
    bare = EpochData(tmp_path / "flight")
    bare.path.mkdir()
    assert bare.images() == bare.path and bare.labels_if_any() is None and bare.scan_if_any() is None
    epoch = DamData(tmp_path / "dam").epoch("2024-05-06")
    epoch.rgb.mkdir(parents=True)
    epoch.labels.mkdir()
    epoch.scan.mkdir()
    epoch.scan_ply.write_bytes(b"ply\n")
    assert epoch.id == "2024-05-06" and epoch.images() == epoch.rgb
    assert epoch.labels_if_any() == epoch.labels and epoch.scan_if_any() == epoch.scan_ply
    assert epoch.label_file("DJI_0001_W.JPG").name == "DJI_0001_W.txt"
    assert epoch.thermal_image("DJI_0001").name == "DJI_0001_T.tif"


def test_image_keys_are_relative_to_the_dam_and_lead_back_to_the_file(tmp_path: Path) -> None:
    dam = DamData(tmp_path)
    key = dam.image_key("2024-06-05", "DJI_0003_W.JPG")
    assert not Path(key).is_absolute()
    assert dam.image_path(key) == dam.epoch("2024-06-05").rgb_image("DJI_0003_W.JPG")


def test_epochs_are_listed_in_time_order(tmp_path: Path) -> None:
    dam = DamData(tmp_path)
    assert dam.epoch_ids() == []
    for e in ("2024-07-05", "2024-05-06", "2024-06-05"):
        dam.epoch(e).path.mkdir(parents=True)
    (dam.epochs / "notes.txt").write_text("not an epoch")
    assert dam.epoch_ids() == ["2024-05-06", "2024-06-05", "2024-07-05"]


def test_a_detector_dataset_names_its_images_as_ultralytics_does(tmp_path: Path) -> None:
    data = DetectorData(tmp_path)
    assert data.image_key("val", "000007") == "images/val/000007.jpg"
    assert data.label("train", "000001") == tmp_path / "labels" / "train" / "000001.txt"
    assert data.label_caches() == []


def test_the_flight_a_file_lies_in(tmp_path: Path) -> None:
    dam = DamData(tmp_path / "dam")
    scan = dam.epoch("2024-06-05").scan_ply
    assert EpochData.containing(scan) == EpochData((tmp_path / "dam" / "epochs" / "2024-06-05").resolve())
    inner = tmp_path / "epochs" / "2024-01-01" / "copy" / "epochs" / "2024-07-05" / "scan.ply"
    assert EpochData.containing(inner).id == "2024-07-05"  # type: ignore[union-attr]  # the innermost
    assert EpochData.containing(tmp_path / "dam" / "epochs" / "scan.ply") is None  # no flight folder
    assert EpochData.containing(tmp_path / "clouds" / "a.ply") is None
