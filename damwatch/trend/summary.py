"""What one ``seepage-trend`` run found, as ``trend.json`` holds it and a person reads it.

:class:`TrendSummary` is the stage's result: the flow builds it from the dam's
:class:`~damwatch.trend.series.Trend` (:meth:`TrendSummary.of_trend`), saves it
(:func:`damwatch.trend.outputs.save_summary`) and returns it; the CLI and the demo print
:meth:`TrendSummary.summary_lines`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from damwatch.params import provenance_in
from damwatch.trend.series import Trend

__all__ = ["EpochSeepage", "TrendSummary"]

FORMAT = 1
"""``damwatch_trend`` of the JSON this module writes."""


@dataclass(frozen=True)
class EpochSeepage:
    """One epoch's seepage alarms: how many, and their total area (m²)."""

    epoch: str
    alarms: int
    total_area_m2: float


@dataclass(frozen=True)
class TrendSummary:
    """The dam's seepage anomalies followed across its epochs.

    Attributes
    ----------
    dam
        The dam's name.
    epochs
        The epochs, in order.
    tracks
        Anomalies followed (one track each, from its first sighting).
    per_epoch
        Each epoch's alarms and their total area.
    last_epoch_classes
        The last epoch's tracks by class (``new``, ``persisting``, ``growing``,
        ``shrinking``, ``vanished``).
    figures
        The figures' files.
    provenance
        The run's settings (:meth:`damwatch.params.Params.provenance`).
    seconds
        The run's wall time, seconds.
    """

    dam: str
    epochs: tuple[str, ...]
    tracks: int
    per_epoch: tuple[EpochSeepage, ...]
    last_epoch_classes: Mapping[str, int]
    figures: tuple[str, ...] = ()
    provenance: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    @classmethod
    def of_trend(cls, trend: Trend, *, dam: str, figures: Sequence[str], **run: Any) -> TrendSummary:
        """The summary of ``trend`` (:attr:`~damwatch.trend.series.Trend.summary`); ``run``: the
        run's fields (``provenance``, ``seconds``)."""
        s = trend.summary
        return cls(
            dam=dam,
            epochs=tuple(s["epochs"]),
            tracks=int(s["tracks"]),
            per_epoch=tuple(EpochSeepage(**e) for e in s["per_epoch"]),
            last_epoch_classes=dict(s["last_epoch_classes"]),
            figures=tuple(figures),
            **run,
        )

    def to_json(self) -> dict[str, Any]:
        """``trend.json``: these fields, the provenance's keys at the top level."""
        doc = asdict(self)
        provenance = doc.pop("provenance")
        return {"damwatch_trend": FORMAT, **doc, **provenance}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> TrendSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not a trend summary (no ``damwatch_trend`` key).
        """
        if "damwatch_trend" not in doc:
            raise ValueError("not a trend summary (no damwatch_trend key)")
        return cls(
            dam=str(doc["dam"]),
            epochs=tuple(doc["epochs"]),
            tracks=int(doc["tracks"]),
            per_epoch=tuple(EpochSeepage(**e) for e in doc["per_epoch"]),
            last_epoch_classes={str(k): int(v) for k, v in doc["last_epoch_classes"].items()},
            figures=tuple(doc.get("figures", [])),
            provenance=provenance_in(doc),
            seconds=float(doc.get("seconds", 0.0)),
        )

    def classes(self) -> str:
        """``"4 persisting, 1 growing"``: the last epoch's tracks by class, or ``none``."""
        return ", ".join(f"{n} {c}" for c, n in self.last_epoch_classes.items() if n) or "none"

    def summary_lines(self) -> list[str]:
        """What a person reads of the run: the tracks over the epochs, the last epoch's classes."""
        return [f"{self.tracks} anomalies over {len(self.epochs)} epochs; last epoch: {self.classes()}"]
