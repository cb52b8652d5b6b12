"""Where every file of a dam, a flight and a run lives: the one module that spells out paths.

Everything else asks these objects for a path and never joins folder names itself (the
model is OpenSfM's ``DataSet``). The layout::

    DAM/dam.yaml                          the dam's configuration (projection, GCP file, fence)
    DAM/gcps.csv                          the twin's GCP file (a real dam names its own in dam.yaml)
    DAM/epochs/<epoch>/                   one inspection flight (:class:`EpochData`)
        rgb/DJI_0001_W.JPG                wide-camera JPEGs with DJI EXIF/XMP metadata
        thermal/DJI_0001_T.tif            radiometric thermal images
        labels/DJI_0001_W.txt             YOLO boxes (class 0: person)
        scan/scan.ply, scan/scan.las      terrestrial laser scan in the local frame
        gcp_list.txt                      ODM GCP observations (optional)
        markers.csv                       Metashape marker projections (optional)
    DAM/truth/                            the twin's truth (:class:`TruthFiles`)
        transform.json check_points.csv cameras.csv targets.csv boxes.csv seepage.geojson synth.json

A user's flight may also be a bare folder of JPEGs: :meth:`EpochData.images` is then the
folder itself. What a run writes (``OUT``) is laid out by :class:`SfmOutputs`,
:class:`LocaliseOutputs` and :class:`DemoOutputs`, a dam's inspections by
:class:`InspectionOutputs`; a detector dataset by :class:`DetectorData`, a trained
detector by :class:`DetectorModels`, its detections by :class:`DetectOutputs`. Each class
lists its files as :class:`At` attributes: the attribute is the file's path under the
object's folder.

>>> SfmOutputs(Path("out")).registration.as_posix()
'out/registration.json'
>>> DamData(Path("D")).epoch("2024-05-06").images().as_posix()  # no rgb/ there: the folder itself
'D/epochs/2024-05-06'
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from damwatch.errors import InputFileError

LOG_NAME = "damwatch.log"
"""The full log of a command, in its output folder."""
_EPOCHS = "epochs"  # a dam folder's flights

__all__ = [
    "LOG_NAME",
    "At",
    "CompareOutputs",
    "DamData",
    "DemoOutputs",
    "DetectOutputs",
    "DetectorData",
    "DetectorModels",
    "EpochData",
    "EpochRun",
    "InspectionOutputs",
    "LocaliseOutputs",
    "SfmOutputs",
    "ThermalOutputs",
    "TrendOutputs",
    "TruthFiles",
    "label_path",
    "load_json_as",
]


class At:
    """A file or folder at a fixed relative path under the owner's ``path`` (see the module)."""

    def __init__(self, relative: str) -> None:
        self.relative = relative

    def __get__(self, owner: Any, kind: type | None = None) -> Path:
        return Path(owner.path) / self.relative


@dataclass(frozen=True)
class EpochData:
    """One inspection flight's folder (``rgb/`` inside), or a bare folder of images."""

    path: Path

    rgb = At("rgb")
    """The wide-camera JPEGs."""
    thermal = At("thermal")
    """The radiometric thermal images."""
    labels = At("labels")
    """YOLO label files, one per RGB image."""
    scan = At("scan")
    """The terrestrial laser scan's folder."""
    scan_ply = At("scan/scan.ply")
    scan_las = At("scan/scan.las")
    gcp_list = At("gcp_list.txt")
    """ODM GCP observations."""
    metashape_markers = At("markers.csv")
    """Metashape marker projections."""

    @property
    def id(self) -> str:
        """The epoch id: the folder's name (an ISO date, or date + sequence)."""
        return self.path.name

    @staticmethod
    def containing(path: str | Path) -> EpochData | None:
        """The flight folder a file lies in (``DAM/epochs/<epoch>/…``, the innermost), or ``None``.

        >>> EpochData.containing(Path("/d/epochs/2024-05-06/scan/scan.ply")).id
        '2024-05-06'
        >>> EpochData.containing(Path("/d/clouds/a.ply")) is None
        True
        """
        parts = Path(path).resolve().parts
        for k in range(len(parts) - 3, -1, -1):  # an epoch folder with something inside it
            if parts[k] == _EPOCHS:
                return EpochData(Path(*parts[: k + 2]))
        return None

    def images(self) -> Path:
        """The folder of the flight's RGB images: ``rgb/`` where there is one, else the folder itself."""
        return self.rgb if self.rgb.is_dir() else self.path

    def rgb_image(self, name: str) -> Path:
        """One RGB image by file name."""
        return self.rgb / name

    def thermal_image(self, capture: str) -> Path:
        """The thermal image of a capture (``DJI_0001`` → ``thermal/DJI_0001_T.tif``)."""
        return self.thermal / f"{capture}_T.tif"

    @staticmethod
    def thermal_capture(image: str | Path) -> str:
        """The capture a thermal image belongs to, pairing it with its wide image.

        DJI names the images of one capture alike but for the lens letter (``_T`` thermal,
        ``_W`` wide, ``_Z`` zoom), and the twin does too; a thermal image pairs with the
        wide image ``rgb/<capture>_W.JPG`` by this name. A name without ``_T`` is its own.

        >>> EpochData.thermal_capture("thermal/DJI_0001_T.tif"), EpochData.thermal_capture("X.JPG")
        ('DJI_0001', 'X')
        """
        stem = Path(image).stem
        return stem[:-2] if stem.upper().endswith("_T") and len(stem) > 2 else stem

    @staticmethod
    def wide_capture(image: str | Path) -> str:
        """The capture a wide image belongs to (``DJI_0001_W.JPG`` → ``DJI_0001``; a name
        without ``_W`` is its own), as :meth:`thermal_capture` names a thermal image's.

        >>> EpochData.wide_capture("rgb/DJI_0001_W.JPG"), EpochData.wide_capture("X.JPG")
        ('DJI_0001', 'X')
        """
        stem = Path(image).stem
        return stem[:-2] if stem.upper().endswith("_W") and len(stem) > 2 else stem

    def label_file(self, image: str) -> Path:
        """The YOLO label file of an RGB image (``DJI_0001_W.JPG`` → ``labels/DJI_0001_W.txt``)."""
        return label_path(self.labels, image)

    def labels_if_any(self) -> Path | None:
        """``labels/`` where it exists, else ``None``."""
        return self.labels if self.labels.is_dir() else None

    def scan_if_any(self) -> Path | None:
        """``scan/scan.ply`` where it exists, else ``None``."""
        return self.scan_ply if self.scan_ply.is_file() else None


@dataclass(frozen=True)
class TruthFiles:
    """The twin's truth folder (``DAM/truth``): what every accuracy figure is scored against."""

    path: Path

    transform = At("transform.json")
    """The true WGS-84 ↔ local transform."""
    check_points = At("check_points.csv")
    """``name,lat,lon,h,X,Y,Z`` over the flight volume."""
    cameras = At("cameras.csv")
    """``image,lat,lon,h,X,Y,Z,yaw_deg,pitch_deg,roll_deg``: the true camera centres."""
    targets = At("targets.csv")
    """``id,epoch,kind,X,Y,Z,X_center,Y_center,Z_center``."""
    boxes = At("boxes.csv")
    """Every person's box in every image, with its id."""
    seepage = At("seepage.geojson")
    """Seepage and cool-spot outlines per epoch (local X, Y)."""
    synth = At("synth.json")
    """The ``synth`` parameters and counts the twin was written with."""


@dataclass(frozen=True)
class DamData:
    """A dam's folder: configuration, GCPs, epochs and (for the twin) the truth."""

    path: Path

    dam_config = At("dam.yaml")
    gcp_file = At("gcps.csv")
    """The twin's GCP file (``dam.yaml`` says which file a real dam uses)."""
    pairs = At("pairs.csv")
    """Control pairs of ``damwatch synth --mode pairs``."""
    epochs = At(_EPOCHS)

    def epoch(self, epoch_id: str) -> EpochData:
        """One epoch's folder."""
        return EpochData(self.epochs / epoch_id)

    def epoch_ids(self) -> list[str]:
        """The epochs present, in order (ISO dates sort by time)."""
        if not self.epochs.is_dir():
            return []
        return sorted(p.name for p in self.epochs.iterdir() if p.is_dir())

    def image_key(self, epoch_id: str, image: str) -> str:
        """An RGB image's name relative to the dam folder, as ``truth/cameras.csv`` lists it."""
        return self.epoch(epoch_id).rgb_image(image).relative_to(self.path).as_posix()

    def image_path(self, key: str) -> Path:
        """The file of an :meth:`image_key`."""
        return self.path / key

    @property
    def truth(self) -> TruthFiles:
        """``truth/``."""
        return TruthFiles(self.path / "truth")


@dataclass(frozen=True)
class SfmOutputs:
    """What the ``sfm`` flow writes under its output folder."""

    path: Path

    cameras = At("cameras.csv")
    """The cameras table of the ingest."""
    sfm = At("sfm")
    """The COLMAP model (``sparse/0``, prior frame) and its reports."""
    sparse = At("sfm/sparse")
    registration = At("registration.json")
    """Images registered, the prior check, GCP residuals, the similarity."""
    control_pairs = At("control_pairs.csv")
    """One pair per registered camera."""
    gcp_pairs = At("gcp_pairs.csv")
    """The GCPs with WGS-84 coordinates."""
    gcp_boards = At("gcp_boards.csv")
    """Where each GCP board was found in each image (:data:`damwatch.detect.boards.BOARD_COLUMNS`)."""
    transform = At("transform.json")
    """The UAV-coordinate-based fit."""
    transform_gcp = At("transform_gcp.json")
    """The GCP-coordinate-based fit."""
    cloud = At("cloud_local.ply")
    """The sparse cloud in the local frame."""
    tables = At("tables")
    """The default parquet tables root."""
    cache = At(".cache")
    """The default folder of reconstructions kept by content."""
    log = At(LOG_NAME)


@dataclass(frozen=True)
class LocaliseOutputs:
    """What the ``localise`` flow writes under its output folder."""

    path: Path

    summary = At("localise.json")
    hotspots = At("hotspots.geojson")
    detect = At("detect")
    """The detector's run (:class:`DetectOutputs`), when it ran."""
    tables = At("tables")
    """The default parquet tables root."""
    log = At(LOG_NAME)

    def table(self, name: str, suffix: str) -> Path:
        """``targets``, ``alerts`` or ``dwell`` as ``.csv`` or ``.geojson``."""
        return self.path / f"{name}{suffix}"


@dataclass(frozen=True)
class CompareOutputs:
    """What ``damwatch compare`` writes under its output folder."""

    path: Path

    summary = At("compare.json")
    """Distances (``c2c``, ``signed``, ``m3c2``) overall and per region; ``before``/``after``;
    or the epoch change and its significant areas."""
    gnss_cloud = At("cloud_gnss_local.ply")
    """The SfM cloud registered by GNSS only, in the dam frame (the ``before`` cloud)."""
    change_ply = At("change_m3c2.ply")
    """Epoch change: the core points with ``m3c2_m``, ``lod_m``, ``significant``, ``region``."""
    tables = At("tables")
    """The default parquet tables root."""
    log = At(LOG_NAME)

    def distances_ply(self, label: str) -> Path:
        """The compared cloud coloured by distance (``c2c_m``, ``signed_m``, ``region`` fields)."""
        return self.path / f"distances_{label}.ply"

    def figure(self, stem: str) -> Path:
        """A figure's base path (``.png`` and ``.svg`` beside each other)."""
        return self.path / "figures" / stem


@dataclass(frozen=True)
class ThermalOutputs:
    """What ``damwatch thermal detect`` writes under its output folder."""

    path: Path

    anomalies_csv = At("anomalies.csv")
    """``id,X,Y,Z,area_m2,dt_mean_k,dt_min_k,views,status`` and the spreads, one row per anomaly."""
    anomalies_geojson = At("anomalies.geojson")
    """The anomalies' outlines in the dam frame."""
    regions_csv = At("regions.csv")
    """Every cold region of every image, before fusion."""
    summary = At("thermal.json")
    """Counts, per-image timings and what could not be read or posed."""
    tables = At("tables")
    """The default parquet tables root."""
    log = At(LOG_NAME)


@dataclass(frozen=True)
class TrendOutputs:
    """What ``damwatch trend`` writes under its output folder."""

    path: Path

    trend_csv = At("trend.csv")
    """``anomaly,epoch,area_m2,dt_mean_k,class`` and more, one row per anomaly and epoch."""
    anomalies_csv = At("trend_anomalies.csv")
    """One row per anomaly across epochs: its class, growth rate and uncertainty."""
    summary = At("trend.json")
    """The dam-level summary."""
    log = At(LOG_NAME)

    def figure(self, stem: str) -> Path:
        """A figure's base path (``.png`` and ``.svg`` beside each other)."""
        return self.path / "figures" / stem


@dataclass(frozen=True)
class DemoOutputs:
    """``damwatch demo``'s folder: the twin it made, its inspection, the Fig. 5 table."""

    path: Path

    accuracy = At("accuracy_by_height.json")
    """The Fig. 5 table."""
    log = At(LOG_NAME)

    @property
    def twin(self) -> DamData:
        """``twin/``: the digital twin."""
        return DamData(self.path / "twin")

    results = At(".")
    """The inspection's results folder (:class:`InspectionOutputs`): the demo's folder itself,
    so that its report is ``OUT/report/<dam>/<epoch>/index.html``."""
    twin_record = At("twin.json")
    """The params and code hash the twin was written with (reused while they hold)."""

    def figure(self, stem: str) -> Path:
        """A figure's base path (``.png`` and ``.svg`` are written beside each other)."""
        return self.path / "figures" / stem


@dataclass(frozen=True)
class InspectionOutputs:
    """One dam's inspections under a results folder (``RESULTS/<dam>/``)::

        RESULTS/tables/                     parquet tables of every dam and epoch
        RESULTS/<dam>/transform.json        the dam's current transform (the last fitted)
        RESULTS/<dam>/trend/                the seepage trend over its epochs
        RESULTS/<dam>/damwatch.log          the full log of its inspections
        RESULTS/<dam>/<epoch>/inspection.json, damwatch.log
        RESULTS/<dam>/<epoch>/sfm/ localise/ thermal/ compare/   each stage's outputs
        RESULTS/report/<dam>/<epoch>/index.html   the epoch's report page

    >>> InspectionOutputs(Path("R"), "case1").epoch("2024-05-06").sfm.transform.as_posix()
    'R/case1/2024-05-06/sfm/transform.json'
    """

    results: Path
    dam: str

    @property
    def path(self) -> Path:
        """``RESULTS/<dam>/``."""
        return self.results / self.dam

    @property
    def tables(self) -> Path:
        """``RESULTS/tables/``: shared by every dam (the key columns tell them apart)."""
        return self.results / "tables"

    current_transform = At("transform.json")
    """The transform the dam's flights without GCPs are placed with (the last one fitted)."""
    log = At(LOG_NAME)
    """The full log of ``damwatch run`` for this dam."""

    @property
    def trend(self) -> TrendOutputs:
        """``<dam>/trend/``: the seepage trend over all epochs."""
        return TrendOutputs(self.path / "trend")

    def epoch(self, epoch_id: str) -> EpochRun:
        """One epoch's inspection folder."""
        return EpochRun(self.path / epoch_id)

    def report(self, epoch_id: str) -> Path:
        """The epoch's report page: ``RESULTS/report/<dam>/<epoch>/index.html``."""
        return self.results / "report" / self.dam / epoch_id / "index.html"

    def inspected(self) -> list[str]:
        """The epochs with a finished inspection (``inspection.json``), sorted."""
        if not self.path.is_dir():
            return []
        return sorted(p.parent.name for p in self.path.glob("*/inspection.json"))


@dataclass(frozen=True)
class EpochRun:
    """One epoch's inspection (``RESULTS/<dam>/<epoch>/``): each stage's outputs below it."""

    path: Path

    summary = At("inspection.json")
    """Every stage's status and key figures."""
    log = At(LOG_NAME)

    @property
    def sfm(self) -> SfmOutputs:
        """``sfm/``."""
        return SfmOutputs(self.path / "sfm")

    @property
    def detect(self) -> DetectOutputs:
        """``detect/``."""
        return DetectOutputs(self.path / "detect")

    @property
    def localise(self) -> LocaliseOutputs:
        """``localise/``."""
        return LocaliseOutputs(self.path / "localise")

    @property
    def thermal(self) -> ThermalOutputs:
        """``thermal/``."""
        return ThermalOutputs(self.path / "thermal")

    @property
    def compare(self) -> CompareOutputs:
        """``compare/``."""
        return CompareOutputs(self.path / "compare")

    @property
    def cache(self) -> Path:
        """``.cache/``: the stages' content-addressed work (shared by the stages of the epoch)."""
        return self.path / ".cache"


@dataclass(frozen=True)
class DetectorModels:
    """A trained detector and its record (``damwatch detect kfold|train|evaluate`` write
    here; the repository's is ``data/models``)::

        MODELS/detector.safetensors, .json    the weights (no pickle) and their sidecar
        MODELS/metrics.csv                     per-epoch training losses (DVC plots)
        MODELS/kfold/folds.json                the fold of each image (assigned once)
        MODELS/kfold/kfold.json                per fold and mean ± std (DVC metrics)
        MODELS/evaluation.json                 the held-out test set's scores (DVC metrics)
        MODELS/pr_curve.png, .svg              its precision–recall curve
    """

    path: Path

    weights = At("detector.safetensors")
    sidecar = At("detector.json")
    metrics_csv = At("metrics.csv")
    folds = At("kfold/folds.json")
    kfold = At("kfold/kfold.json")
    evaluation = At("evaluation.json")
    pr_curve = At("pr_curve")
    """Base path of the PR curve figure (``.png`` and ``.svg``)."""
    cache = At(".cache")
    """Where the fold and training runs are kept by content (resumed after a kill)."""
    log = At(LOG_NAME)


@dataclass(frozen=True)
class DetectOutputs:
    """What ``damwatch detect predict`` writes under its output folder."""

    path: Path

    labels = At("labels")
    """One YOLO file per image: ``class cx cy w h score``."""
    detections = At("detections.parquet")
    """The ``detections`` table's rows (image, box in pixels, score, class, model hash)."""
    summary = At("detect.json")
    """Counts, seconds per image, what could not be read."""
    tables = At("tables")
    """The default parquet tables root."""
    log = At(LOG_NAME)


@dataclass(frozen=True)
class DetectorData:
    """A person-detector dataset in the Ultralytics/YOLO layout::

    DATA/images/{train,val}/NNNNNN.jpg   images
    DATA/labels/{train,val}/NNNNNN.txt   ``class cx cy w h`` per box, normalised
    DATA/data.yaml                       the Ultralytics dataset file
    DATA/meta.csv, boxes.csv             one row per image, per labelled person
    DATA/boards.csv                      one row per GCP board seen (not labelled)
    DATA/summary.json                    counts and the person-size distribution
    """

    path: Path

    SPLITS = ("train", "val")

    data_yaml = At("data.yaml")
    meta = At("meta.csv")
    boxes = At("boxes.csv")
    boards = At("boards.csv")
    summary = At("summary.json")

    def images(self, split: str) -> Path:
        """``images/<split>``."""
        return self.path / "images" / split

    def labels(self, split: str) -> Path:
        """``labels/<split>``."""
        return self.path / "labels" / split

    def image_key(self, split: str, stem: str) -> str:
        """An image's name relative to the dataset folder, as ``meta.csv`` and ``data.yaml`` list it."""
        return self.image(split, stem).relative_to(self.path).as_posix()

    def image(self, split: str, stem: str) -> Path:
        """One image."""
        return self.images(split) / f"{stem}.jpg"

    def label(self, split: str, stem: str) -> Path:
        """One image's label file."""
        return label_path(self.labels(split), stem)

    def label_caches(self) -> list[Path]:
        """Ultralytics' label caches (``images.cache``, ``labels/*.cache``) left by a training run."""
        return [p for kind in ("images", "labels") for p in (self.path / kind).glob("*.cache") if p.is_file()]


T = TypeVar("T")


def load_json_as(path: Path, parse: Callable[[Mapping[str, Any]], T], what: str, remedy: str) -> T:
    """A JSON file read back into its object (a stage's summary, say) by ``parse``.

    Parameters
    ----------
    path
        The file.
    parse
        Its ``from_json``: raises ``ValueError``, ``KeyError`` or ``TypeError`` for a
        document that is not what it reads.
    what, remedy
        What the file should hold (``"thermal summary"``) and the command that writes it
        (``"run `damwatch thermal detect`"``), for the error.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or not what ``parse`` reads.
    """
    try:
        return parse(json.loads(path.read_text(encoding="utf-8")))
    except FileNotFoundError:
        raise InputFileError(path, f"no {what} here: {remedy} first") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(path, f"not a {what} ({exc}): {remedy} again") from None


def label_path(labels: Path, image: str | Path) -> Path:
    """The YOLO label file of ``image`` in the folder ``labels`` (the image's stem, ``.txt``).

    >>> label_path(Path("labels"), "DJI_0001_W.JPG").as_posix()
    'labels/DJI_0001_W.txt'
    """
    return Path(labels) / f"{Path(image).stem}.txt"
