"""What one ``thermal-detect`` run did, as ``thermal.json`` holds it and a person reads it.

:class:`ThermalSummary` is the stage's result: the flow builds it from the per-image task
documents (:meth:`ThermalSummary.of_flight`), saves it
(:func:`damwatch.thermal.outputs.save_summary`) and returns it; the CLI and the inspection
read its fields and print :meth:`ThermalSummary.summary_lines` and
:meth:`ThermalSummary.warnings`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from damwatch.params import provenance_in
from damwatch.thermal.fuse import FlightSeepage

__all__ = ["ThermalSummary"]

FORMAT = 1
"""``damwatch_thermal`` of the JSON this module writes."""


@dataclass(frozen=True)
class ThermalSummary:
    """One flight's seepage search: what was read, what was found, what was left out.

    Attributes
    ----------
    epoch
        The flight's id.
    transform, surface
        The fitted transform's file and the surface model's.
    images, images_used
        Thermal images listed, and those read and posed.
    anomalies, by_status
        Anomalies fused, and how many of each status (``alarm``, ``unconfirmed``, …).
    regions
        Cold regions over all images, before fusion.
    seconds_per_image
        Median time to search one image, seconds (``None``: none searched).
    dji_sdk
        The DJI Thermal SDK in use (:func:`damwatch.thermal.read.dji_sdk_in_use`).
    unreadable, unposed
        Image name → why it could not be read, or posed.
    per_image
        Per image searched: ``image``, ``regions``, ``rejected`` counts, ``gsd_m`` (m),
        ``seconds``.
    measurement
        Per image read: its radiometric parameters.
    cached
        Images whose result came from the task cache.
    task_runner
        ``threads`` or the Dask scheduler's address.
    provenance
        The run's settings (:meth:`damwatch.params.Params.provenance`).
    seconds
        The run's wall time, seconds.
    """

    epoch: str
    transform: str
    surface: str
    images: int
    images_used: int
    anomalies: int
    by_status: Mapping[str, int]
    regions: int
    seconds_per_image: float | None
    dji_sdk: Mapping[str, str | None]
    unreadable: Mapping[str, str] = field(default_factory=dict)
    unposed: Mapping[str, str] = field(default_factory=dict)
    per_image: tuple[Mapping[str, Any], ...] = ()
    measurement: tuple[Mapping[str, Any], ...] = ()
    cached: int = 0
    task_runner: str = "threads"
    provenance: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    @classmethod
    def of_flight(
        cls,
        docs: Sequence[Mapping[str, Any]],
        fused: FlightSeepage,
        *,
        epoch: str,
        transform: str,
        surface: str,
        dji_sdk: Mapping[str, str | None],
        **run: Any,
    ) -> ThermalSummary:
        """The summary of a flight's per-image documents (:func:`tasks.thermal.thermal_image_task`'s)
        and their fusion; ``run``: the run's fields (``cached``, ``task_runner``,
        ``provenance``, ``seconds``)."""
        unreadable = {d["image"]: d["unreadable"] for d in docs if "unreadable" in d}
        by_status: dict[str, int] = {}
        for a in fused.anomalies:
            by_status[a.status] = by_status.get(a.status, 0) + 1
        seconds = [float(r["seconds"]) for r in fused.per_image]
        return cls(
            epoch=epoch,
            transform=transform,
            surface=surface,
            images=len(docs),
            images_used=sum("figures" in d for d in docs),
            anomalies=len(fused.anomalies),
            by_status=dict(sorted(by_status.items())),
            regions=len(fused.regions),
            seconds_per_image=float(np.median(seconds)) if seconds else None,
            dji_sdk=dict(dji_sdk),
            unreadable=unreadable,
            unposed={d["image"]: d["unposed"] for d in docs if "unposed" in d},
            per_image=tuple(fused.per_image),
            measurement=tuple(d["measurement"] for d in docs if "measurement" in d),
            **run,
        )

    @property
    def status(self) -> Literal["complete", "partial"]:
        """``complete``, or ``partial`` where fewer than half of the images could be read."""
        return (
            "partial" if self.images and self.images - len(self.unreadable) < self.images / 2 else "complete"
        )

    def to_json(self) -> dict[str, Any]:
        """``thermal.json``: these fields and the status, the provenance's keys at the top level."""
        doc = asdict(self)
        provenance = doc.pop("provenance")
        return {"damwatch_thermal": FORMAT, **doc, "status": self.status, **provenance}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> ThermalSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not a thermal summary (no ``damwatch_thermal`` key).
        """
        if "damwatch_thermal" not in doc:
            raise ValueError("not a thermal summary (no damwatch_thermal key)")
        return cls(
            epoch=str(doc["epoch"]),
            transform=str(doc["transform"]),
            surface=str(doc["surface"]),
            images=int(doc["images"]),
            images_used=int(doc["images_used"]),
            anomalies=int(doc["anomalies"]),
            by_status={str(k): int(v) for k, v in doc["by_status"].items()},
            regions=int(doc["regions"]),
            seconds_per_image=doc.get("seconds_per_image"),
            dji_sdk=dict(doc["dji_sdk"]),
            unreadable=dict(doc.get("unreadable") or {}),
            unposed=dict(doc.get("unposed") or {}),
            per_image=tuple(doc.get("per_image", [])),
            measurement=tuple(doc.get("measurement", [])),
            cached=int(doc.get("cached", 0)),
            task_runner=str(doc.get("task_runner", "threads")),
            provenance=provenance_in(doc),
            seconds=float(doc.get("seconds", 0.0)),
        )

    def statuses(self) -> str:
        """``"1 alarm, 2 unconfirmed"``: anomalies by status, or ``none``."""
        return ", ".join(f"{n} {s}" for s, n in sorted(self.by_status.items())) or "none"

    def summary_lines(self) -> list[str]:
        """What a person reads of the run: the SDK where one is in use, the anomalies."""
        lines = []
        sdk = self.dji_sdk
        if sdk.get("sha256"):
            lines.append(
                f"DJI Thermal SDK: {sdk['library']} (sha256 {str(sdk['sha256'])[:16]}…, "
                f"named by {sdk['named_by']})"
            )
        rate = f", {self.seconds_per_image:.2f} s an image" if self.seconds_per_image is not None else ""
        lines.append(
            f"{self.anomalies} anomalies ({self.statuses()}) from {self.images_used} thermal images{rate}"
        )
        return lines

    def warnings(self) -> list[str]:
        """What was left out, one line each: images not read or not posed."""
        return [f"skipped: {n}: {r}" for n, r in {**self.unreadable, **self.unposed}.items()]
