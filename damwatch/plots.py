"""damwatch's figures, drawn with matplotlib in one house style, written as PNG and SVG.

Every stage's plot goes through :func:`figure` and :func:`save`, so that reports share
fonts, sizes and colours. The Agg backend is used: no display is needed.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.ticker import FormatStrFormatter, LogLocator

__all__ = ["FIT_COLOURS", "STYLE", "error_by_height", "figure", "save"]

STYLE: dict[str, Any] = {
    "figure.figsize": (6.4, 4.0),
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "font.size": 10,
    "axes.grid": True,
    "grid.color": "#e6e6e6",
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "svg.hashsalt": "damwatch",  # stable element ids: the same data give the same SVG
}
"""The house style (matplotlib rcParams)."""

FIT_COLOURS: dict[str, str] = {
    "uav_four_param_h2": "#1b6ca8",
    "uav_fixed_anomaly": "#6aa84f",
    "uav_helmert7": "#999999",
    "gcp_four_param_h1": "#cc4125",
    "gcp_fixed_anomaly": "#e69138",
}
"""A colour per fit of the accuracy comparison (UAV-based blue/green/grey, GCP-only red/orange)."""


@contextmanager
def figure() -> Iterator[tuple[Any, Axes]]:
    """A figure and its axes in the house style; closed on leaving."""
    with plt.rc_context(STYLE):  # type: ignore[arg-type]  # a plain dict of valid rcParams keys
        fig, ax = plt.subplots()
        try:
            yield fig, ax
        finally:
            plt.close(fig)


def save(fig: Any, stem: Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg`` (the folder is created); return both paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.tight_layout()
    for path in paths:
        fig.savefig(path, metadata={"Date": None} if path.suffix == ".svg" else None)
    return paths


def error_by_height(results: Mapping[str, Mapping[str, Any]], stem: Path, *, title: str = "") -> list[Path]:
    """The paper's Fig. 5: 3-D RMSE of each fit by height above the crest (log scale).

    Parameters
    ----------
    results
        Fit name → :func:`damwatch.transform.accuracy.accuracy_by_height` result. Fits
        named in :data:`FIT_COLOURS` keep their colour; others get the cycle's.
    stem
        Output path without suffix.
    title
        Optional title.

    Returns
    -------
    list of Path
        The PNG and the SVG.
    """
    with figure() as (fig, ax):
        for name, r in results.items():
            bands = r["by_height"]
            x = [sum(b["above_crest_m"]) / 2 for b in bands]
            y = [1000 * math.hypot(b["rmse_planar_m"], b["rmse_vertical_m"]) for b in bands]
            ax.plot(x, y, marker="o", lw=2, ms=4, label=name, color=FIT_COLOURS.get(name))
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))  # 1-2-5 labels, no crowding
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.set_xlabel("height above the crest, m")
        ax.set_ylabel("3-D RMSE, mm")
        ax.set_xlim(left=0)
        if title:
            ax.set_title(title)
        ax.legend(loc="best", fontsize=8)
        return save(fig, stem)
