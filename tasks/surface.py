"""The surface model a flight's per-image tasks share: read once per process and file contents.

Each per-image ``localise`` and ``thermal-detect`` task needs the dam's surface model (a
laser scan made into a DEM, or a mesh); reading and gridding it takes far longer than one
image's work, so a process reads each file once (by path, contents and DEM settings) and
its tasks share the object. The ray-casting scene is built and committed before the
surface is handed out, so that tasks in threads only ever cast rays into a finished scene.
"""

from __future__ import annotations

import threading
from functools import lru_cache
from pathlib import Path

import numpy as np

from damwatch.localise.surface import Surface
from tasks.caching import file_hash

__all__ = ["surface_model"]

_LOCK = threading.Lock()


def surface_model(path: Path, *, cell_m: float, fill_distance_m: float) -> Surface:
    """The surface model of ``path`` (:meth:`Surface.read` with these DEM settings), shared."""
    with _LOCK:
        return _read(path.resolve(), file_hash(path), cell_m, fill_distance_m)


@lru_cache(maxsize=4)
def _read(path: Path, digest: str, cell_m: float, fill_distance_m: float) -> Surface:
    del digest  # part of the cache key only: a changed file is read afresh
    surface = Surface.read(path, cell_m=cell_m, fill_distance_m=fill_distance_m)
    surface.intersect(np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]))  # builds and commits the scene
    return surface
