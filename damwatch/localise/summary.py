"""What one ``localise`` run did, as ``localise.json`` holds it and a person reads it.

:class:`LocaliseSummary` is the stage's result: the flow builds it, saves it
(:func:`damwatch.localise.outputs.save_summary`) and returns it; the CLI, the demo and the
inspection read its fields and print :meth:`LocaliseSummary.summary_lines` and
:meth:`LocaliseSummary.warnings`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from damwatch.fence.outputs import FenceCounts
from damwatch.localise.targets import LocaliseResult, Unlocated
from damwatch.params import provenance_in

__all__ = ["DetectorRun", "LocaliseSummary"]

FORMAT = 1
"""``damwatch_localise`` of the JSON this module writes."""


@dataclass(frozen=True)
class DetectorRun:
    """The detector's pass over the flight's images, when it ran.

    Attributes
    ----------
    model
        The weights' hash (:func:`damwatch.detect.weights.model_hash`).
    images, detections
        Images searched and people found in them.
    skipped
        Image name → why it was not searched.
    seconds_per_image
        Wall time per searched image, seconds.
    """

    model: str
    images: int
    detections: int
    skipped: Mapping[str, str] = field(default_factory=dict)
    seconds_per_image: float | None = None

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> DetectorRun:
        """From the detect flow's summary (its other keys are left out)."""
        return cls(
            model=str(doc["model"]),
            images=int(doc["images"]),
            detections=int(doc["detections"]),
            skipped=dict(doc.get("skipped") or {}),
            seconds_per_image=doc.get("seconds_per_image"),
        )


@dataclass(frozen=True)
class LocaliseSummary:
    """One flight's localisation: where its detections came from, what was located, what not.

    Attributes
    ----------
    epoch
        The flight's id.
    transform, surface, labels
        The fitted transform's file, the surface model's (``None``: none, then only
        near-nadir detections are located) and the label files' folder (``None``: none).
    images, images_used
        Images listed, and those whose pose was known.
    targets, by_method
        Targets located, and how many by each method (``laser``, ``footpoint``, …).
    unlocated
        Images and detections left out, with the reasons.
    no_laser_range
        Images whose laser did not fire (only their detections are located).
    put_aside
        Image name → why it was not read at all.
    cached
        Images whose result came from the task cache.
    task_runner
        ``threads`` or the Dask scheduler's address.
    provenance
        The run's settings (:meth:`damwatch.params.Params.provenance`).
    detect, fence
        The detector's run and the fence's counts, where they ran.
    seconds
        The run's wall time, seconds.
    """

    epoch: str
    transform: str
    surface: str | None
    labels: str | None
    images: int
    images_used: int
    targets: int
    by_method: Mapping[str, int]
    unlocated: tuple[Unlocated, ...] = ()
    no_laser_range: tuple[str, ...] = ()
    put_aside: Mapping[str, str] = field(default_factory=dict)
    cached: int = 0
    task_runner: str = "threads"
    provenance: Mapping[str, Any] = field(default_factory=dict)
    detect: DetectorRun | None = None
    fence: FenceCounts | None = None
    seconds: float = 0.0

    @classmethod
    def of_flight(
        cls,
        located: LocaliseResult,
        *,
        labels: str | None,
        detect: DetectorRun | None,
        images: int,
        **fields: Any,
    ) -> LocaliseSummary:
        """The summary of a flight's targets table (:func:`damwatch.localise.targets.targets_table`)
        from ``images`` listed, its detections from ``detect`` (it ran) or ``labels``;
        ``fields``: the other attributes."""
        methods = located.targets["method"].value_counts()
        return cls(
            labels=labels,
            detect=detect,
            images=images,
            images_used=located.images_used,
            targets=len(located.targets),
            by_method={str(k): int(v) for k, v in methods.items()},
            unlocated=tuple(located.unlocated),
            no_laser_range=tuple(located.no_range),
            **fields,
        )

    @property
    def detections_from(self) -> Literal["detector", "labels", "none"]:
        """``detector`` (it ran), ``labels`` (label files given) or ``none`` (laser shots only)."""
        return "detector" if self.detect is not None else ("labels" if self.labels is not None else "none")

    def to_json(self) -> dict[str, Any]:
        """``localise.json``: these fields (``unlocated`` as objects) and where the detections
        came from, the provenance's keys at the top level, ``detect`` and ``fence`` only where
        they ran."""
        doc = asdict(self)
        provenance = doc.pop("provenance")
        ran = {k: v for k in ("detect", "fence") if (v := doc.pop(k)) is not None}
        return {
            "damwatch_localise": FORMAT,
            **doc,
            "detections_from": self.detections_from,
            **provenance,
            **ran,
        }

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> LocaliseSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not a localise summary (no ``damwatch_localise`` key).
        """
        if "damwatch_localise" not in doc:
            raise ValueError("not a localise summary (no damwatch_localise key)")
        return cls(
            epoch=str(doc["epoch"]),
            transform=str(doc["transform"]),
            surface=doc.get("surface"),
            labels=doc.get("labels"),
            images=int(doc["images"]),
            images_used=int(doc["images_used"]),
            targets=int(doc["targets"]),
            by_method={str(k): int(v) for k, v in doc["by_method"].items()},
            unlocated=tuple(Unlocated(**u) for u in doc.get("unlocated", [])),
            no_laser_range=tuple(doc.get("no_laser_range", [])),
            put_aside=dict(doc.get("put_aside") or {}),
            cached=int(doc.get("cached", 0)),
            task_runner=str(doc.get("task_runner", "threads")),
            provenance=provenance_in(doc),
            detect=DetectorRun.from_json(doc["detect"]) if doc.get("detect") else None,
            fence=FenceCounts.from_json(doc["fence"]) if doc.get("fence") else None,
            seconds=float(doc.get("seconds", 0.0)),
        )

    def methods(self) -> str:
        """``"10 footpoint, 11 laser"``: targets by method, or ``none``."""
        return ", ".join(f"{n} {m}" for m, n in sorted(self.by_method.items())) or "none"

    def summary_lines(self) -> list[str]:
        """What a person reads of the run: the detector's pass, the targets, the fence."""
        lines = []
        if self.detect is not None:
            d, rate = self.detect, self.detect.seconds_per_image
            lines.append(
                f"detector {d.model}: {d.detections} people in {d.images} images"
                + (f", {rate:.2f} s an image" if rate is not None else "")
            )
        lines.append(f"{self.targets} targets ({self.methods()}) from {self.images_used} images")
        if self.fence is not None:
            lines.append(f"fence: {self.fence.line()}")
        return lines

    def warnings(self) -> list[str]:
        """What was left out, one line each: images not searched, read or located."""
        lines = [f"not searched: {n}: {r}" for n, r in (self.detect.skipped if self.detect else {}).items()]
        lines += [f"not located: {u.image} {u.item}: {u.reason}" for u in self.unlocated]
        lines += [f"skipped: {n}: {r}" for n, r in self.put_aside.items()]
        if self.no_laser_range:
            lines.append(
                f"no laser range (LRFTargetDistance) in {len(self.no_laser_range)} images: "
                "only their detections are located (see localise.json)"
            )
        return lines
