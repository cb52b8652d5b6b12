"""What one ``compare`` run did, as ``compare.json`` holds it and a person reads it.

:class:`CompareSummary` is the stage's result: one :class:`ScanComparison` of a given cloud
against the laser scan, or two of an sfm run's clouds (``before``: GNSS only; ``after``:
GCP-registered). The flow builds it, saves it (:func:`damwatch.compare.outputs.save_summary`)
and returns it; the CLI and the inspection print :meth:`CompareSummary.summary_lines`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from damwatch.params import provenance_in

__all__ = ["ByRegion", "ChangeSummary", "CompareSummary", "ScanComparison"]

FORMAT = 1
"""``damwatch_compare`` of the JSON this module writes."""

ByRegion = Mapping[str, Mapping[str, Any]]
"""One distance's figures (:func:`damwatch.compare.stats.summary`) ``overall`` and per region."""

DISTANCES = ("c2c", "signed", "m3c2")
"""The distances a comparison may hold, in the order a person reads them."""


@dataclass(frozen=True)
class ScanComparison:
    """One cloud against the laser scan.

    Attributes
    ----------
    label
        ``cloud`` (the cloud given), ``before`` (GNSS only) or ``after`` (GCP-registered).
    cloud, scan
        The compared cloud's file and the scan's.
    c2c, signed, m3c2
        Unsigned and signed cloud-to-cloud distances and M3C2 (``None``: not computed),
        metres, ``overall`` and per region.
    icp
        The ICP fit and the distances after it, where asked for.
    preparation
        ``cloud`` and ``scan``: the points each preparation step removed.
    frame_offset_m
        Distance between the two clouds' centroids as read, metres.
    ply, figures
        The coloured cloud and the histogram's files.
    warnings
        Regions M3C2 leaves mostly without a distance.
    definition
        What the compared cloud is, in a sentence (``before`` and ``after``).
    """

    label: str
    cloud: str
    scan: str
    c2c: ByRegion
    signed: ByRegion
    m3c2: ByRegion | None
    icp: Mapping[str, Any] | None
    preparation: Mapping[str, Any]
    frame_offset_m: float
    ply: str
    figures: tuple[str, ...]
    warnings: tuple[str, ...] = ()
    definition: str | None = None

    @classmethod
    def from_json(cls, label: str, doc: Mapping[str, Any]) -> ScanComparison:
        """From :meth:`to_json`'s document, or the compare task's (the same keys)."""
        return cls(
            label=label,
            cloud=str(doc["cloud"]),
            scan=str(doc["scan"]),
            c2c=doc["c2c"],
            signed=doc["signed"],
            m3c2=doc.get("m3c2"),
            icp=doc.get("icp"),
            preparation=doc["preparation"],
            frame_offset_m=float(doc["frame_offset_m"]),
            ply=str(doc["ply"]),
            figures=tuple(doc.get("figures", [])),
            warnings=tuple(doc.get("warnings", [])),
            definition=doc.get("definition"),
        )

    def to_json(self) -> dict[str, Any]:
        """These fields but the label (``m3c2`` and ``definition`` only where there)."""
        doc: dict[str, Any] = {"cloud": self.cloud, "scan": self.scan, "c2c": self.c2c, "signed": self.signed}
        if self.m3c2 is not None:
            doc["m3c2"] = self.m3c2
        doc |= {
            "icp": self.icp,
            "preparation": self.preparation,
            "frame_offset_m": self.frame_offset_m,
            "ply": self.ply,
            "figures": list(self.figures),
            "warnings": list(self.warnings),
        }
        return doc | ({"definition": self.definition} if self.definition is not None else {})

    def headline(self) -> Mapping[str, Any]:
        """The figures a person reads first: the signed distance's overall ones."""
        return self.signed["overall"]

    def line(self) -> str:
        """``after: 9,512 points, signed median +0.4 cm, RMS 2.1 cm, 98 % within 10 cm``."""
        s = self.headline()
        return (
            f"{self.label}: {s['n_points']} points, signed median {100 * (s['median_m'] or 0):+.1f} cm, "
            f"RMS {100 * (s['rms_m'] or 0):.1f} cm, "
            f"{100 * (s['share_within_0.10_m'] or 0):.0f} % within 10 cm"
        )


@dataclass(frozen=True)
class CompareSummary:
    """A cloud, or an sfm run's two clouds, against a laser scan.

    Attributes
    ----------
    scan
        The laser scan's file (the reference), dam frame.
    settings
        The ``compare`` section it ran with.
    footprint
        The crop polygon, local X, Y, metres (``None``: not cropped).
    regions
        The dam's region names.
    comparisons
        ``(cloud,)`` or ``(before, after)``.
    projection_only
        With an sfm run: how far the GNSS-only cloud through the projection alone lies from
        the scan (``note``, ``centroid_offset_m``).
    provenance
        The run's settings (:meth:`damwatch.params.Params.provenance`).
    seconds
        The run's wall time, seconds.
    """

    scan: str
    settings: Mapping[str, Any]
    footprint: tuple[tuple[float, float], ...] | None
    regions: tuple[str, ...]
    comparisons: tuple[ScanComparison, ...]
    projection_only: Mapping[str, Any] | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def final(self) -> ScanComparison:
        """The comparison that stands for the run: ``after`` (or the one cloud)."""
        return self.comparisons[-1]

    def to_json(self) -> dict[str, Any]:
        """``compare.json``: the run's settings, the final comparison's fields at the top level,
        ``before`` and ``after`` each in full with an sfm run, the provenance's keys."""
        doc: dict[str, Any] = {
            "damwatch_compare": FORMAT,
            "frame": "local",
            "scan": self.scan,
            "settings": self.settings,
            "footprint": None if self.footprint is None else [list(p) for p in self.footprint],
            "regions": list(self.regions),
        }
        final = self.final.to_json()
        if len(self.comparisons) == 1:
            doc |= {k: v for k, v in final.items() if k != "scan"}
        else:
            doc |= {"cloud": final["cloud"]} | {c.label: c.to_json() for c in self.comparisons}
            doc |= {"projection_only": self.projection_only}
            doc |= {k: final[k] for k in (*DISTANCES, "icp") if k in final}
        return doc | dict(self.provenance) | {"seconds": self.seconds}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> CompareSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not a comparison with a scan (no ``damwatch_compare`` key, or the
            change between two epochs).
        """
        if "damwatch_compare" not in doc or "scan" not in doc:
            raise ValueError("not a comparison with a scan (no damwatch_compare and scan keys)")
        if isinstance(doc.get("before"), Mapping):
            comparisons = tuple(ScanComparison.from_json(k, doc[k]) for k in ("before", "after"))
        else:
            comparisons = (ScanComparison.from_json("cloud", doc),)
        footprint = doc.get("footprint")
        return cls(
            scan=str(doc["scan"]),
            settings=doc["settings"],
            footprint=None if footprint is None else tuple((float(x), float(y)) for x, y in footprint),
            regions=tuple(doc["regions"]),
            comparisons=comparisons,
            projection_only=doc.get("projection_only"),
            provenance=provenance_in(doc),
            seconds=float(doc.get("seconds", 0.0)),
        )

    def summary_lines(self) -> list[str]:
        """One line per comparison (:meth:`ScanComparison.line`)."""
        return [c.line() for c in self.comparisons]

    def warnings(self) -> list[str]:
        """Each comparison's warnings, named by its label."""
        return [f"{c.label}: {w}" for c in self.comparisons for w in c.warnings]


@dataclass(frozen=True)
class ChangeSummary:
    """The surface change from one epoch's cloud to another's (M3C2).

    Attributes
    ----------
    first, second
        The two clouds' files, dam frame.
    epochs
        Their epoch ids (the rows go to the second).
    settings, footprint, regions
        As :class:`CompareSummary`'s.
    m3c2
        The change, metres, ``overall`` and per region (with the levels of detection).
    significant_areas
        The areas of significant change: ``id``, ``region``, ``area_m2``, ``mean_m``,
        ``median_lod_m``, … each.
    preparation, frame_offset_m, ply, figures
        As :class:`ScanComparison`'s.
    m3c2_gaps
        Regions M3C2 leaves mostly without a distance, one sentence each (``warnings`` in
        the JSON).
    provenance, seconds
        As :class:`CompareSummary`'s.
    """

    first: str
    second: str
    epochs: tuple[str, str]
    settings: Mapping[str, Any]
    footprint: tuple[tuple[float, float], ...] | None
    regions: tuple[str, ...]
    m3c2: ByRegion
    significant_areas: tuple[Mapping[str, Any], ...]
    preparation: Mapping[str, Any]
    frame_offset_m: float
    ply: str
    figures: tuple[str, ...]
    m3c2_gaps: tuple[str, ...] = ()
    provenance: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """``compare.json`` of a change: these fields, the provenance's keys at the top level."""
        return {
            "damwatch_compare": FORMAT,
            "frame": "local",
            "epochs": list(self.epochs),
            "settings": self.settings,
            "footprint": None if self.footprint is None else [list(p) for p in self.footprint],
            "regions": list(self.regions),
            "first": self.first,
            "second": self.second,
            "frame_offset_m": self.frame_offset_m,
            "preparation": self.preparation,
            "m3c2": self.m3c2,
            "significant_areas": [dict(a) for a in self.significant_areas],
            "warnings": list(self.m3c2_gaps),
            "ply": self.ply,
            "figures": list(self.figures),
            **self.provenance,
            "seconds": self.seconds,
        }

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> ChangeSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not the change between two epochs.
        """
        if "damwatch_compare" not in doc or "epochs" not in doc:
            raise ValueError("not the change between two epochs (no damwatch_compare and epochs keys)")
        footprint = doc.get("footprint")
        e1, e2 = doc["epochs"]
        return cls(
            first=str(doc["first"]),
            second=str(doc["second"]),
            epochs=(str(e1), str(e2)),
            settings=doc["settings"],
            footprint=None if footprint is None else tuple((float(x), float(y)) for x, y in footprint),
            regions=tuple(doc["regions"]),
            m3c2=doc["m3c2"],
            significant_areas=tuple(doc["significant_areas"]),
            preparation=doc["preparation"],
            frame_offset_m=float(doc["frame_offset_m"]),
            ply=str(doc["ply"]),
            figures=tuple(doc["figures"]),
            m3c2_gaps=tuple(doc.get("warnings", [])),
            provenance=provenance_in(doc),
            seconds=float(doc.get("seconds", 0.0)),
        )

    def summary_lines(self) -> list[str]:
        """The overall change, then one line per significant area (or that there is none)."""
        m = self.m3c2["overall"]
        lines = [
            f"M3C2 {self.epochs[0]} → {self.epochs[1]}: {m['n_points']} core points, "
            f"median {100 * (m['median_m'] or 0):+.1f} cm, "
            f"{100 * (m['share_significant'] or 0):.1f} % beyond the level of detection"
        ]
        lines += [
            f"  change {a['id']}: {a['area_m2']:.0f} m² on the {a['region'].replace('_', ' ')}, "
            f"mean {100 * a['mean_m']:+.1f} cm (LoD {100 * a['median_lod_m']:.1f} cm)"
            for a in self.significant_areas
        ]
        return lines if self.significant_areas else [*lines, "  no significant change"]

    def warnings(self) -> list[str]:
        """Where M3C2 left a region mostly without a distance."""
        return list(self.m3c2_gaps)
