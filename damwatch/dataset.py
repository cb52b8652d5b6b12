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
:class:`LocaliseOutputs` and :class:`DemoOutputs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

LOG_NAME = "damwatch.log"
"""The full log of a command, in its output folder."""

__all__ = [
    "LOG_NAME",
    "DamData",
    "DemoOutputs",
    "DetectorData",
    "EpochData",
    "LocaliseOutputs",
    "SfmOutputs",
    "TruthFiles",
]


@dataclass(frozen=True)
class EpochData:
    """One inspection flight's folder.

    Parameters
    ----------
    path
        The epoch folder (``rgb/`` inside), or a bare folder of images.
    """

    path: Path

    @property
    def id(self) -> str:
        """The epoch id: the folder's name (an ISO date, or date + sequence)."""
        return self.path.name

    @property
    def rgb(self) -> Path:
        """``rgb/``: the wide-camera JPEGs."""
        return self.path / "rgb"

    def images(self) -> Path:
        """The folder of the flight's RGB images: ``rgb/`` where there is one, else the folder itself."""
        return self.rgb if self.rgb.is_dir() else self.path

    def rgb_image(self, name: str) -> Path:
        """One RGB image by file name."""
        return self.rgb / name

    @property
    def thermal(self) -> Path:
        """``thermal/``: the radiometric thermal images."""
        return self.path / "thermal"

    def thermal_image(self, capture: str) -> Path:
        """The thermal image of a capture (``DJI_0001`` → ``thermal/DJI_0001_T.tif``)."""
        return self.thermal / f"{capture}_T.tif"

    @property
    def labels(self) -> Path:
        """``labels/``: YOLO label files, one per RGB image."""
        return self.path / "labels"

    def label_file(self, image: str) -> Path:
        """The YOLO label file of an RGB image (``DJI_0001_W.JPG`` → ``labels/DJI_0001_W.txt``)."""
        return self.labels / f"{Path(image).stem}.txt"

    def labels_if_any(self) -> Path | None:
        """``labels/`` where it exists, else ``None``."""
        return self.labels if self.labels.is_dir() else None

    @property
    def scan(self) -> Path:
        """``scan/``: the terrestrial laser scan."""
        return self.path / "scan"

    @property
    def scan_ply(self) -> Path:
        """``scan/scan.ply``."""
        return self.scan / "scan.ply"

    @property
    def scan_las(self) -> Path:
        """``scan/scan.las``."""
        return self.scan / "scan.las"

    def scan_if_any(self) -> Path | None:
        """``scan/scan.ply`` where it exists, else ``None``."""
        return self.scan_ply if self.scan_ply.is_file() else None

    @property
    def gcp_list(self) -> Path:
        """``gcp_list.txt``: ODM GCP observations."""
        return self.path / "gcp_list.txt"

    @property
    def metashape_markers(self) -> Path:
        """``markers.csv``: Metashape marker projections."""
        return self.path / "markers.csv"


@dataclass(frozen=True)
class TruthFiles:
    """The twin's truth folder (``DAM/truth``): what every accuracy figure is scored against."""

    path: Path

    @property
    def transform(self) -> Path:
        """The true WGS-84 ↔ local transform (``transform.json``)."""
        return self.path / "transform.json"

    @property
    def check_points(self) -> Path:
        """``name,lat,lon,h,X,Y,Z`` over the flight volume."""
        return self.path / "check_points.csv"

    @property
    def cameras(self) -> Path:
        """``image,lat,lon,h,X,Y,Z,yaw_deg,pitch_deg,roll_deg``: the true camera centres."""
        return self.path / "cameras.csv"

    @property
    def targets(self) -> Path:
        """``id,epoch,kind,X,Y,Z,X_center,Y_center,Z_center``."""
        return self.path / "targets.csv"

    @property
    def boxes(self) -> Path:
        """Every person's box in every image, with its id."""
        return self.path / "boxes.csv"

    @property
    def seepage(self) -> Path:
        """Seepage and cool-spot outlines per epoch (GeoJSON, local X, Y)."""
        return self.path / "seepage.geojson"

    @property
    def synth(self) -> Path:
        """The ``synth`` parameters and counts the twin was written with."""
        return self.path / "synth.json"


@dataclass(frozen=True)
class DamData:
    """A dam's folder: configuration, GCPs, epochs and (for the twin) the truth.

    Parameters
    ----------
    path
        The dam folder.
    """

    path: Path

    @property
    def dam_config(self) -> Path:
        """``dam.yaml``."""
        return self.path / "dam.yaml"

    @property
    def gcp_file(self) -> Path:
        """``gcps.csv``, the twin's GCP file (``dam.yaml`` says which file a real dam uses)."""
        return self.path / "gcps.csv"

    @property
    def pairs(self) -> Path:
        """``pairs.csv``: control pairs of ``damwatch synth --mode pairs``."""
        return self.path / "pairs.csv"

    @property
    def epochs(self) -> Path:
        """``epochs/``."""
        return self.path / "epochs"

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

    @property
    def cameras(self) -> Path:
        """The cameras table (``cameras.csv``) of the ingest."""
        return self.path / "cameras.csv"

    @property
    def sfm(self) -> Path:
        """``sfm/``: the COLMAP model (``sparse/0``, prior frame) and its reports."""
        return self.path / "sfm"

    @property
    def sparse(self) -> Path:
        """``sfm/sparse``."""
        return self.sfm / "sparse"

    @property
    def registration(self) -> Path:
        """``registration.json``: images registered, GCP residuals, the similarity."""
        return self.path / "registration.json"

    @property
    def control_pairs(self) -> Path:
        """``control_pairs.csv``: one pair per registered camera."""
        return self.path / "control_pairs.csv"

    @property
    def gcp_pairs(self) -> Path:
        """``gcp_pairs.csv``: the GCPs with WGS-84 coordinates."""
        return self.path / "gcp_pairs.csv"

    @property
    def transform(self) -> Path:
        """``transform.json``: the UAV-coordinate-based fit."""
        return self.path / "transform.json"

    @property
    def transform_gcp(self) -> Path:
        """``transform_gcp.json``: the GCP-coordinate-based fit."""
        return self.path / "transform_gcp.json"

    @property
    def cloud(self) -> Path:
        """``cloud_local.ply``: the sparse cloud in the local frame."""
        return self.path / "cloud_local.ply"

    @property
    def tables(self) -> Path:
        """The default parquet tables root."""
        return self.path / "tables"

    @property
    def cache(self) -> Path:
        """The default folder of reconstructions kept by content."""
        return self.path / ".cache"


@dataclass(frozen=True)
class LocaliseOutputs:
    """What the ``localise`` flow writes under its output folder."""

    path: Path

    @property
    def summary(self) -> Path:
        """``localise.json``."""
        return self.path / "localise.json"

    def table(self, name: str, suffix: str) -> Path:
        """``targets``, ``alerts`` or ``dwell`` as ``.csv`` or ``.geojson``."""
        return self.path / f"{name}{suffix}"

    @property
    def hotspots(self) -> Path:
        """``hotspots.geojson``."""
        return self.path / "hotspots.geojson"

    @property
    def tables(self) -> Path:
        """The default parquet tables root."""
        return self.path / "tables"

    @property
    def cache(self) -> Path:
        """The default folder of the localise task's files kept by content."""
        return self.path / ".cache"


@dataclass(frozen=True)
class DemoOutputs:
    """``damwatch demo``'s folder: the twin it made and each flow's outputs."""

    path: Path

    @property
    def twin(self) -> DamData:
        """``twin/``: the digital twin."""
        return DamData(self.path / "twin")

    @property
    def sfm(self) -> SfmOutputs:
        """``sfm/``: the sfm flow's outputs."""
        return SfmOutputs(self.path / "sfm")

    @property
    def localise(self) -> LocaliseOutputs:
        """``localise/``: the localise flow's outputs."""
        return LocaliseOutputs(self.path / "localise")

    @property
    def accuracy(self) -> Path:
        """``accuracy_by_height.json``: the Fig. 5 table."""
        return self.path / "accuracy_by_height.json"

    def figure(self, stem: str) -> Path:
        """A figure's base path (``.png`` and ``.svg`` are written beside each other)."""
        return self.path / "figures" / stem

    @property
    def log(self) -> Path:
        """``damwatch.log``: the full log of the run."""
        return self.path / LOG_NAME


@dataclass(frozen=True)
class DetectorData:
    """A person-detector dataset in the Ultralytics/YOLO layout::

    DATA/images/{train,val}/NNNNNN.jpg   images
    DATA/labels/{train,val}/NNNNNN.txt   ``class cx cy w h`` per box, normalised
    DATA/data.yaml                       the Ultralytics dataset file
    DATA/meta.csv, boxes.csv             one row per image, per labelled person
    DATA/summary.json                    counts and the person-size distribution
    """

    path: Path

    SPLITS = ("train", "val")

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
        return self.labels(split) / f"{stem}.txt"

    def label_caches(self) -> list[Path]:
        """Ultralytics' label caches (``images.cache``, ``labels/*.cache``) left by a training run."""
        return [p for kind in ("images", "labels") for p in (self.path / kind).glob("*.cache") if p.is_file()]

    @property
    def data_yaml(self) -> Path:
        """``data.yaml``."""
        return self.path / "data.yaml"

    @property
    def meta(self) -> Path:
        """``meta.csv``."""
        return self.path / "meta.csv"

    @property
    def boxes(self) -> Path:
        """``boxes.csv``."""
        return self.path / "boxes.csv"

    @property
    def summary(self) -> Path:
        """``summary.json``."""
        return self.path / "summary.json"
