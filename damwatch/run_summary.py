"""An inspection's stages in words: what the terminal, the report and the demo print.

An inspection's summary (``inspection.json``) records per stage its status and figures
(``{"status": "done", "registered": 25, "images": 25, "seconds": 58.4, …}``). This module
turns one stage's record into the line a dam engineer reads — counts with what they
count, lengths in millimetres, times in seconds to a sensible precision — so that every
place that shows a run says the same thing in the same words.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["number", "stage_detail", "stage_rows"]

_META = ("status", "note", "error", "seconds")


def number(value: float, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits, without an exponent for everyday sizes
    (``0.31131567283999856`` → ``0.311``, ``7.40`` → ``7.4``, ``1234.5`` → ``1234``)."""
    if not math.isfinite(value):
        return "-"
    if value == 0:
        return "0"
    decimals = max(digits - 1 - math.floor(math.log10(abs(value))), 0)
    text = f"{value:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _mm(value_m: float | None) -> str:
    return "-" if value_m is None else number(1000.0 * value_m, 2)


def _n(count: int, one: str, many: str) -> str:
    return f"{count} {one if count == 1 else many}"


def _counts(counts: Mapping[str, Any]) -> str:
    return ", ".join(f"{n} {what}" for what, n in counts.items() if n)


def _sfm(s: Mapping[str, Any]) -> list[str]:
    parts = [f"{s.get('registered', 0)} of {s.get('images', '?')} images registered"]
    if s.get("zoom_images"):
        parts.append(
            _n(s["zoom_images"], "zoom shot", "zoom shots") + " (not mapped; localised by pose and laser)"
        )
    if s.get("skipped"):
        parts.append(_n(len(s["skipped"]), "image", "images") + " put aside")
    if s.get("cached"):
        parts.append("the reconstruction from the cache")
    return parts


def _detect(s: Mapping[str, Any]) -> list[str]:
    parts = [
        _n(s.get("images", 0), "image", "images")
        + " searched, "
        + _n(s.get("detections", 0), "person", "people")
        + " detected"
    ]
    if s.get("on_gcp_boards"):
        parts.append(f"{s['on_gcp_boards']} of them on GCP boards")
    if s.get("too_coarse"):
        parts.append(_n(s["too_coarse"], "frame", "frames") + " too coarse for people, not searched")
    tiles = s.get("tiles")
    if tiles:
        searched, skipped = tiles.get("searched", 0), tiles.get("skipped", 0)
        parts.append(f"{searched} tiles searched ({skipped} outside every fence zone skipped)")
    if s.get("seconds_per_image") is not None:
        parts.append(f"{number(s['seconds_per_image'])} s an image")
    return parts


def _localise(s: Mapping[str, Any]) -> list[str]:
    how = _counts(s.get("by_method") or {})
    targets = _n(s.get("targets", 0), "target", "targets") + (f" ({how})" if how else "")
    return [targets, _n(s.get("alerts", 0), "fence alert", "fence alerts")]


def _thermal(s: Mapping[str, Any]) -> list[str]:
    how = _counts(s.get("by_status") or {})
    return [_n(s.get("anomalies", 0), "cold anomaly", "cold anomalies") + (f" ({how})" if how else "")]


def _compare(s: Mapping[str, Any]) -> list[str]:
    runs = [
        f"{_mm(s.get(f'{label}_median_m'))} / {_mm(s[f'{label}_rms_m'])} mm {what}"
        for label, what in (("before", "GNSS only"), ("after", "registered to the GCPs"))
        if f"{label}_rms_m" in s
    ]
    return [f"cloud to laser scan, median / RMS: {', '.join(runs)}"] if runs else []


def _report(s: Mapping[str, Any]) -> list[str]:
    return [f"page {s['page']}"] if s.get("page") else []


_STAGES: dict[str, Callable[[Mapping[str, Any]], list[str]]] = {
    "sfm": _sfm,
    "detect": _detect,
    "localise": _localise,
    "thermal": _thermal,
    "compare": _compare,
    "report": _report,
}


def _value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v).lower()
    if isinstance(v, float):
        return number(v)
    if isinstance(v, list | tuple):
        return str(len(v))
    if isinstance(v, Mapping):
        return _counts(v) or "none"
    return str(v)


def _generic(s: Mapping[str, Any]) -> list[str]:
    return [f"{k.replace('_', ' ')} {_value(v)}" for k, v in s.items() if k not in _META]


def stage_detail(name: str, stage: Mapping[str, Any]) -> str:
    """One stage's record in words: its error or note, else its figures and its time.

    Parameters
    ----------
    name
        The stage (``sfm``, ``detect``, ``localise``, ``thermal``, ``compare``, ``trend``,
        ``report``; another name gets its figures as ``key value`` pairs).
    stage
        Its record in the inspection's summary.

    Examples
    --------
    >>> stage_detail("sfm", {"status": "done", "registered": 25, "images": 25, "seconds": 58.43})
    '25 of 25 images registered · 58.4 s'
    """
    if stage.get("error") or stage.get("note"):
        return str(stage.get("error") or stage.get("note"))
    figures = ", ".join(_STAGES.get(name, _generic)(stage))
    if stage.get("seconds") is None:
        return figures
    took = f"{number(float(stage['seconds']))} s"
    return f"{figures} · {took}" if figures else took


def stage_rows(summary: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """Every stage of an inspection's summary as ``(stage, status, detail)``, in run order."""
    return [(name, str(s["status"]), stage_detail(name, s)) for name, s in summary["stages"].items()]
