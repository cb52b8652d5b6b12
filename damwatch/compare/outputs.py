"""A compare run on disk (:class:`damwatch.dataset.CompareOutputs`): ``compare.json`` (the
run's :class:`~damwatch.compare.summary.CompareSummary` or
:class:`~damwatch.compare.summary.ChangeSummary`); the coloured clouds and figures are
written by the comparison itself (:mod:`tasks.compare`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from damwatch.atomic import write_json_atomic
from damwatch.compare.summary import ChangeSummary, CompareSummary
from damwatch.dataset import CompareOutputs, load_json_as

__all__ = ["load_summary", "save_summary"]


def save_summary(out: CompareOutputs, summary: CompareSummary | ChangeSummary) -> None:
    """Write ``compare.json`` under ``out`` (atomically)."""
    out.path.mkdir(parents=True, exist_ok=True)
    write_json_atomic(summary.to_json(), out.summary)


def load_summary(out: CompareOutputs) -> CompareSummary | ChangeSummary:
    """Read ``compare.json`` from ``out``: a comparison with a scan, or a change.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or neither.
    """
    return load_json_as(out.summary, _comparison, "comparison", "run `damwatch compare`")


def _comparison(doc: Mapping[str, Any]) -> CompareSummary | ChangeSummary:
    return ChangeSummary.from_json(doc) if "epochs" in doc else CompareSummary.from_json(doc)
