"""Summary statistics of a set of distances, overall and per region.

For distances ``d`` (metres; NaN values are left out and counted):

* ``n_points`` — finite distances; ``n_nan`` — left out;
* ``mean_m``, ``median_m`` — of ``d`` as it is (signed distances keep their sign);
* ``rms_m`` — ``sqrt(mean(d²))``; ``std_m`` — sample standard deviation (``ddof = 1``);
* ``mean_abs_m``, ``median_abs_m``, ``p95_m`` — of ``|d|`` (``p95_m``: 95th percentile of
  ``|d|``, numpy's linear interpolation);
* ``share_within_0.05_m``, ``share_within_0.10_m``, ``share_within_0.20_m`` — the share of
  points with ``|d| ≤`` 5, 10, 20 cm.

With no finite distance every figure is NaN (written as ``null`` in JSON) and
``n_points`` is 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from damwatch.compare.prepare import REGIONS

__all__ = ["WITHIN_M", "by_region", "summary"]

FloatArray = NDArray[np.float64]

WITHIN_M = (0.05, 0.10, 0.20)
"""Thresholds of the ``share_within_*`` figures, metres."""


def summary(distance_m: FloatArray) -> dict[str, Any]:
    """The figures of the module for one set of distances (see there)."""
    d = np.asarray(distance_m, dtype=np.float64).ravel()
    finite = d[np.isfinite(d)]
    n = int(finite.size)
    out: dict[str, Any] = {"n_points": n, "n_nan": int(d.size - n)}
    if n == 0:
        for key in ("mean_m", "median_m", "rms_m", "std_m", "mean_abs_m", "median_abs_m", "p95_m"):
            out[key] = math.nan
        for t in WITHIN_M:
            out[_within_key(t)] = math.nan
        return out
    a = np.abs(finite)
    out |= {
        "mean_m": float(finite.mean()),
        "median_m": float(np.median(finite)),
        "rms_m": float(math.sqrt(float(np.mean(finite**2)))),
        "std_m": float(finite.std(ddof=1)) if n > 1 else math.nan,
        "mean_abs_m": float(a.mean()),
        "median_abs_m": float(np.median(a)),
        "p95_m": float(np.percentile(a, 95.0)),
    }
    for t in WITHIN_M:
        out[_within_key(t)] = float(np.mean(a <= t + 1e-12))
    return out


def _within_key(t: float) -> str:
    return f"share_within_{t:.2f}_m"


def by_region(
    distance_m: FloatArray, labels: NDArray[np.int8], names: Sequence[str] = REGIONS
) -> dict[str, dict[str, Any]]:
    """:func:`summary` over all points (``overall``) and per region label."""
    out = {"overall": summary(distance_m)}
    for k, name in enumerate(names):
        out[name] = summary(distance_m[labels == k])
    return out
