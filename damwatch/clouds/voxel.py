"""Voxel thinning of point clouds: one point per cube, the same rule for every reader."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def voxel_subsample(points_m: NDArray[np.float64], voxel_m: float) -> NDArray[np.int64]:
    """Indices (increasing) of the first point in each cube of side ``voxel_m``, metres.

    Parameters
    ----------
    points_m : ndarray, shape (n, 3)
        Points, metres, any Cartesian frame.
    voxel_m : float
        Cube side, metres (> 0). The cubes' edges lie on multiples of ``voxel_m``.

    Returns
    -------
    ndarray of int64, shape (k,)
        Row indices into ``points_m``; non-finite rows are never kept.
    """
    pts = np.asarray(points_m, dtype=np.float64)
    finite = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
    if finite.size == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.floor(pts[finite] / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.asarray(np.sort(finite[first]), dtype=np.int64)
