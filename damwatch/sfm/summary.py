"""What one ``sfm`` run did: the images registered, where the registration and the fitted
transforms went, what came from the cache and what to look at.

:class:`SfmSummary` is the stage's result: the flow builds it and returns it; the CLI and
the inspection read its fields and print :meth:`SfmSummary.summary_lines` and
:meth:`SfmSummary.warnings` (the registration itself is ``registration.json``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["SfmSummary"]


@dataclass(frozen=True)
class SfmSummary:
    """One epoch reconstructed and georeferenced.

    Attributes
    ----------
    epoch
        The flight's id.
    registration
        ``registration.json``'s path.
    images, registered
        Wide-camera images listed (read or skipped) and registered in the reconstruction.
    zoom_images
        Zoom-camera images (laser shots: located, not mapped).
    skipped
        Why each image left out was left out.
    sfm_cached
        The reconstruction came from the cache.
    prior_warning
        The GNSS priors' check, where it found the positions suspect.
    notes
        What a person should know: GCP files not used, no GCPs (then no transform).
    transform, transform_cached
        The UAV-based fit's ``transform.json`` (``None``: no GCPs, none fitted) and
        whether it came from the cache.
    transform_gcp
        The GCP-only baseline's ``transform_gcp.json`` (``None``: not fitted).
    seconds
        The run's wall time, seconds.
    """

    epoch: str
    registration: str
    images: int
    registered: int
    zoom_images: int
    skipped: tuple[str, ...] = ()
    sfm_cached: bool = False
    prior_warning: str | None = None
    notes: tuple[str, ...] = ()
    transform: str | None = None
    transform_cached: bool = False
    transform_gcp: str | None = None
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """These fields as JSON values."""
        return {"damwatch_sfm": 1, **asdict(self)}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> SfmSummary:
        """Back from :meth:`to_json`'s document.

        Raises
        ------
        ValueError
            ``doc`` is not an sfm summary (no ``damwatch_sfm`` key).
        """
        if "damwatch_sfm" not in doc:
            raise ValueError("not an sfm summary (no damwatch_sfm key)")
        fields = {k: v for k, v in doc.items() if k != "damwatch_sfm"}
        return cls(
            **fields | {"skipped": tuple(doc.get("skipped", ())), "notes": tuple(doc.get("notes", ()))}
        )

    def summary_lines(self) -> list[str]:
        """What a person reads of the run: the images registered and the files written."""
        cached = " (cached)" if self.sfm_cached else ""
        lines = [
            f"{self.registered} of {self.images} images registered{cached}",
            f"registration → {self.registration}",
        ]
        if self.transform is not None:
            lines.append(f"transform → {self.transform}")
        if self.transform_gcp is not None:
            lines.append(f"transform gcp → {self.transform_gcp}")
        return lines

    def warnings(self) -> list[str]:
        """What to look at, one line each: the images skipped, the priors' check, the notes."""
        lines = [f"skipped: {r}" for r in self.skipped]
        if self.prior_warning:
            lines.append(f"warning: {self.prior_warning}")
        return lines + [f"note: {n}" for n in self.notes]
