"""What the benchmarks share: the machine, the JSON writer, camera centres against a twin's truth."""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def machine() -> dict[str, Any]:
    """Platform, CPU count and the versions of the libraries that set the speed."""
    import numpy as np
    import open3d as o3d
    import pycolmap

    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
        "open3d": o3d.__version__,
        "pycolmap": str(pycolmap.__version__),
    }


def write_result(doc: dict[str, Any], out: Path, *, default: Callable[[Any], Any] | None = None) -> None:
    """Write a benchmark's JSON (indented) to ``out``, creating its folder, and say where."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2, default=default) + "\n", encoding="utf-8")
    print(f"wrote {out}")


def centre_errors(names: list[str], centres: np.ndarray, truth: dict[str, np.ndarray]) -> dict[str, Any]:
    """Registered camera centres (``(n, 3)``, local metres) against the true ones."""
    err = centres - np.array([truth[n] for n in names])
    d = np.linalg.norm(err, axis=1)
    return {
        "registered": len(names),
        "rmse_3d_m": float(np.sqrt((d**2).mean())),
        "median_3d_m": float(np.median(d)),
        "p90_3d_m": float(np.percentile(d, 90)),
        "max_3d_m": float(d.max()),
        "worst_image": names[int(d.argmax())],
        "rmse_xyz_m": np.sqrt((err**2).mean(axis=0)).tolist(),
        "share_below_1cm": float((d < 0.01).mean()),
    }
