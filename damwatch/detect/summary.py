"""What one detector pass over a folder of images did, as ``detect.json`` holds it.

:class:`DetectSummary` is the ``detect`` stage's result (and ``damwatch detect predict``'s):
the flow builds it, saves it (:func:`damwatch.detect.outputs.save_summary`) and returns
it; ``localise``, the inspection, the demo and the CLI read its fields and print
:meth:`DetectSummary.summary_lines` and :meth:`DetectSummary.warnings`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from damwatch.params import provenance_in

__all__ = ["BoardHit", "DetectSummary", "TileCounts"]

FORMAT = 1
"""``damwatch_detect`` of the JSON this module writes."""


@dataclass(frozen=True)
class BoardHit:
    """A detection on a GCP board the registration stage found (:mod:`damwatch.detect.boards`).

    Attributes
    ----------
    image, line
        The image's file name, and the detection's line in its label file (from 1).
    gcp
        The board's GCP name.
    score
        The detection's score.
    """

    image: str
    line: int
    gcp: str
    score: float


@dataclass(frozen=True)
class TileCounts:
    """The sliced pass's tiles with zone-aware skipping (``detect.predict.zone_tiles_only``).

    Attributes
    ----------
    images
        Images whose zone tiles were known (the others had every tile searched).
    searched, skipped
        Their tiles searched, and skipped as lying outside every fence zone.
    """

    images: int
    searched: int
    skipped: int

    @classmethod
    def of_masks(cls, masks: Sequence[Sequence[bool] | None]) -> TileCounts:
        """The counts of per-image tile masks (``None``: the image's zone tiles unknown)."""
        known = [m for m in masks if m is not None]
        return cls(len(known), sum(map(sum, known)), sum(len(m) - sum(m) for m in known))


@dataclass(frozen=True)
class DetectSummary:
    """One detector pass: the model, what it searched, what it found, what it left out.

    Attributes
    ----------
    weights, model
        The weights' file and hash (:func:`damwatch.detect.weights.model_hash`).
    images, detections
        Images searched and people found in them.
    labels
        The folder of YOLO label files with scores (what ``localise`` locates).
    settings
        The ``detect.predict`` section it ran with.
    skipped
        Image name → why it could not be searched.
    seconds, seconds_per_image
        The search's wall time, and per image listed (searched or skipped), seconds.
    epoch
        The flight's id (``None``: a folder searched by ``damwatch detect predict``).
    task_runner
        ``threads`` or the Dask scheduler's address (``None``: in this process).
    cached
        Images whose result came from the task cache.
    too_coarse
        Image name → its ground sampling distance, m/px, for the frames not searched
        (coarser than ``detect.predict.max_gsd_m``).
    on_gcp_boards
        The detections on the GCP boards the registration stage found (``None``: none known).
    tiles
        The tiles searched and skipped (``None``: every tile searched).
    provenance
        The run's settings (:meth:`damwatch.params.Params.provenance`).
    """

    weights: str
    model: str
    images: int
    detections: int
    labels: str
    settings: Mapping[str, Any]
    skipped: Mapping[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    seconds_per_image: float = 0.0
    epoch: str | None = None
    task_runner: str | None = None
    cached: int = 0
    too_coarse: Mapping[str, float] = field(default_factory=dict)
    on_gcp_boards: tuple[BoardHit, ...] | None = None
    tiles: TileCounts | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def of_pass(
        cls, *, images: int, skipped: Mapping[str, str], seconds: float, **fields: Any
    ) -> DetectSummary:
        """The summary of a pass over ``images`` searched and ``skipped`` in ``seconds``:
        ``seconds_per_image`` over both; ``fields``: the other attributes."""
        per_image = seconds / max(images + len(skipped), 1)
        return cls(
            images=images,
            skipped=dict(skipped),
            seconds=round(seconds, 2),
            seconds_per_image=per_image,
            **fields,
        )

    def to_json(self) -> dict[str, Any]:
        """``detect.json``: these fields (``settings`` as ``detect_predict``), the provenance's
        keys at the top level, ``on_gcp_boards`` and ``tiles`` only where known."""
        doc = asdict(self)
        provenance = doc.pop("provenance")
        doc["detect_predict"] = doc.pop("settings")
        for key in ("on_gcp_boards", "tiles"):
            if doc[key] is None:
                del doc[key]
        return {"damwatch_detect": FORMAT, **doc, **provenance}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> DetectSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not a detection summary (no ``damwatch_detect`` key).
        """
        if "damwatch_detect" not in doc:
            raise ValueError("not a detection summary (no damwatch_detect key)")
        boards, tiles = doc.get("on_gcp_boards"), doc.get("tiles")
        return cls(
            weights=str(doc["weights"]),
            model=str(doc["model"]),
            images=int(doc["images"]),
            detections=int(doc["detections"]),
            labels=str(doc["labels"]),
            settings=dict(doc["detect_predict"]),
            skipped=dict(doc.get("skipped") or {}),
            seconds=float(doc.get("seconds", 0.0)),
            seconds_per_image=float(doc.get("seconds_per_image", 0.0)),
            epoch=doc.get("epoch"),
            task_runner=doc.get("task_runner"),
            cached=int(doc.get("cached", 0)),
            too_coarse={str(k): float(v) for k, v in (doc.get("too_coarse") or {}).items()},
            on_gcp_boards=None if boards is None else tuple(BoardHit(**b) for b in boards),
            tiles=None if tiles is None else TileCounts(**tiles),
            provenance=provenance_in(doc),
        )

    def summary_lines(self) -> list[str]:
        """What a person reads of the pass: the people found, the tiles, the boards."""
        lines = [
            f"detector {self.model}: {self.detections} people in {self.images} images, "
            f"{self.seconds_per_image:.2f} s an image"
        ]
        if self.tiles is not None:
            t = self.tiles
            lines.append(
                f"tiles: {t.searched} searched, {t.skipped} skipped outside every fence zone "
                f"({t.images} images with zones in view)"
            )
        if self.on_gcp_boards is not None:
            lines.append(f"on GCP boards: {len(self.on_gcp_boards)} detections")
        return lines

    def warnings(self) -> list[str]:
        """What was not searched, one line each: unreadable images and too coarse frames."""
        lines = [f"skipped: {n}: {r}" for n, r in self.skipped.items()]
        lines += [f"not searched: {n}: {g * 100:.1f} cm/px, too coarse" for n, g in self.too_coarse.items()]
        return lines
