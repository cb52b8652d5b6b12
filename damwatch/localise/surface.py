"""The dam's surface, where camera rays meet the ground.

A :class:`Surface` is a triangle mesh in the dam's local frame (X, Y metres in plan,
Z height, metres). A target seen in an image (for instance the bottom centre of a
pedestrian's box) lies where the camera ray through that pixel first meets it:
:meth:`Surface.intersect`.

Where the surface comes from
----------------------------
* **A mesh** (:meth:`Surface.from_mesh`, or a PLY with faces): used as it is.
* **A point cloud** (:meth:`Surface.from_points`; a laser scan or the SfM cloud as PLY,
  PCD, XYZ or LAS/LAZ): a 2.5-D elevation model (DEM) on a square grid of ``cell_m``.
  Each cell with enough points gets a robust height at its centre: the median (or
  another percentile, e.g. a low one under grass) of the point heights *reduced to the
  centre along the local slope*, so that a cell only partly covered by points on a
  1:2.5 slope is not biased by where in the cell its points happen to lie. The slope is
  the central difference of the neighbouring cells' heights, first of their plain
  medians, then of the reduced ones (gaps of up to 3 cells bridged for it). Empty cells within
  ``fill_distance_m`` of a measured one are filled from their measured neighbours (a
  plane fitted by inverse-distance-squared weights, their weighted mean where they do
  not span a plane); cells farther away stay empty. The cell centres are joined into
  triangles, two per quad of four filled centres, one where exactly three are filled,
  none across an empty cell, so rays over a gap in the data miss.

  The spread of the points about that surface in each cell (robust σ: 1.4826 × the
  median absolute deviation of the reduced heights from the cell's median) is kept in
  :attr:`DemGrid.sigma_z_m`; its mean over the cells, :attr:`Surface.sigma_z_m`, is a
  figure for the height noise of the surface's data (scanner or SfM noise, grass).
  The median of *n* points is about 1.25 σ / √n uncertain, so the DEM's own height
  error is smaller than this figure.

Precision
---------
open3d casts rays in float32 (about 3e-5 m at 500 m from the mesh's centre). The cast
only chooses the triangle; each hit is then recomputed in float64 as the intersection
of the ray with that triangle's plane, so on an exact mesh a hit is right to well under
1e-6 m. The ray-casting scene is built once per surface, on first use.

Examples
--------
>>> import numpy as np
>>> square = Surface.from_mesh(
...     np.array([[0.0, 0.0, 10.0], [4.0, 0.0, 10.0], [4.0, 4.0, 12.0], [0.0, 4.0, 12.0]]),
...     np.array([[0, 1, 2], [0, 2, 3]]),
... )
>>> hits = square.intersect(np.array([[1.0, 2.0, 50.0]]), np.array([[0.0, 0.0, -2.0]]))
>>> [round(float(v), 9) for v in hits.points_m[0]], round(float(hits.distance_m[0]), 9)
([1.0, 2.0, 11.0], 39.0)
>>> float(square.height_at(5.0, 1.0))
nan
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

from damwatch.clouds.io import LAS_SUFFIXES, PLY_PCD_XYZ_SUFFIXES, ply_face_count, read_points
from damwatch.errors import ConfigError, DegenerateGeometryError, InputFileError
from damwatch.robust import MAD_TO_SIGMA

__all__ = [
    "LAS_SUFFIXES",
    "PLY_PCD_XYZ_SUFFIXES",
    "DemGrid",
    "Surface",
    "SurfaceHits",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_SLOPE_PASSES = 2  # the second slope, from reduced medians, is much less noisy than the first
_SLOPE_FILL_CELLS = 3  # gaps bridged (in cells) when taking the slope for the reduction
_MIN_POINTS_FOR_SPREAD = 3  # a cell's MAD from fewer points says nothing
_FILL_NEIGHBOURS = 12  # measured cells a filled cell is computed from, at most
_MAX_CELLS = 50_000_000  # about 2 GB of grids; beyond this cell_m is surely a mistake
_ABOVE_SURFACE_M = 1.0  # height_at casts down from this far above the highest vertex
_INVALID_PRIMITIVE = 4294967295  # open3d's RaycastingScene.INVALID_ID


# ---------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class SurfaceHits:
    """Where rays first meet a :class:`Surface`, one row per ray.

    Attributes
    ----------
    points_m
        Hit points, local frame, shape (n, 3), metres; NaN where the ray misses.
    distance_m
        Distance from the ray's origin to the hit along the ray, shape (n,), metres;
        ``inf`` where the ray misses.
    normal
        Unit normal of the hit triangle, shape (n, 3), turned to face the ray's origin
        (``normal · direction < 0``); NaN where the ray misses.
    hit
        Whether the ray meets the surface in front of its origin, shape (n,).
    triangle
        Index of the hit triangle in :attr:`Surface.triangles`, shape (n,); −1 for a miss.
    """

    points_m: FloatArray
    distance_m: FloatArray
    normal: FloatArray
    hit: BoolArray
    triangle: IntArray

    def __len__(self) -> int:
        return int(self.hit.shape[0])


@dataclass(frozen=True, eq=False)
class DemGrid:
    """The elevation-model grid a point-cloud :class:`Surface` was built from.

    Cell ``(j, i)`` is the square of side ``cell_m`` centred on ``(x_m[i], y_m[j])``;
    the grid's cell edges lie on multiples of ``cell_m`` in the local frame, so clouds
    of the same dam give aligned grids.

    Attributes
    ----------
    x_m, y_m
        Cell centres, local frame, shapes (n_x,) and (n_y,), metres, increasing.
    z_m
        Height at the cell centres, shape (n_y, n_x), metres; NaN where the cell is
        neither measured nor filled.
    sigma_z_m
        Robust spread of the points about the surface in each cell
        (1.4826 × MAD), shape (n_y, n_x), metres; NaN where a cell has fewer than 3
        points or is not measured.
    n_points
        Points in each cell, shape (n_y, n_x).
    filled
        Whether a cell's height was filled from its neighbours (too few points of its
        own), shape (n_y, n_x).
    """

    x_m: FloatArray
    y_m: FloatArray
    z_m: FloatArray
    sigma_z_m: FloatArray
    n_points: IntArray
    filled: BoolArray

    @property
    def cell_m(self) -> float:
        """Side of a cell, metres."""
        if self.x_m.size > 1:
            return float(self.x_m[1] - self.x_m[0])
        return float(self.y_m[1] - self.y_m[0])


# ---------------------------------------------------------------------- the surface
@dataclass(frozen=True, eq=False)
class Surface:
    """A model of the dam's surface: a triangle mesh in the local frame.

    Build one with :meth:`from_mesh`, :meth:`from_points` or :meth:`read`.

    Attributes
    ----------
    vertices_m
        Vertex positions, local frame, shape (n_v, 3), metres (read-only).
    triangles
        Vertex indices of each triangle, shape (n_t, 3) (read-only).
    source
        Where the surface came from (a file name, ``"mesh"``, ``"points"``).
    cell_m
        DEM cell size, metres; None for a mesh.
    sigma_z_m
        Mean robust height spread of the data about the surface (see :class:`DemGrid`),
        metres; None where unknown (a mesh given without one), NaN where no DEM cell
        holds 3 points.
    dem
        The DEM grid of a surface built from points; None for a mesh.

    Notes
    -----
    Instances compare by identity. The ray-casting scene is built on first use and
    cached.
    """

    vertices_m: FloatArray
    triangles: IntArray
    source: str = "mesh"
    cell_m: float | None = None
    sigma_z_m: float | None = None
    dem: DemGrid | None = None
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v, t = self.vertices_m, self.triangles
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(
                f"Surface needs vertices (n_v, 3) and triangles (n_t, 3); got {v.shape}, {t.shape}"
            )
        # the cached ray-casting scene mirrors these arrays: keep them from changing
        v.setflags(write=False)
        t.setflags(write=False)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_mesh(
        cls,
        vertices_m: ArrayLike,
        triangles: ArrayLike,
        *,
        source: str = "mesh",
        sigma_z_m: float | None = None,
    ) -> Surface:
        """A surface from a triangle mesh, used as it is.

        Parameters
        ----------
        vertices_m
            Vertex positions, local frame, shape (n_v, 3), metres.
        triangles
            Vertex indices, shape (n_t, 3), integers in ``[0, n_v)``. Triangles of zero
            area are dropped.
        source
            Label of where the mesh came from.
        sigma_z_m
            Height uncertainty of the mesh, metres, where known.

        Returns
        -------
        Surface

        Raises
        ------
        ValueError
            If the arrays do not have shapes (n_v, 3) and (n_t, 3), or the triangles are
            not integers.
        DegenerateGeometryError
            If a vertex is not finite, an index is out of range, or no triangle has an
            area.
        """
        v = np.array(vertices_m, dtype=np.float64)
        t_in = np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices_m must have shape (n_v, 3), got {v.shape}")
        if t_in.ndim != 2 or t_in.shape[1] != 3:
            raise ValueError(f"triangles must have shape (n_t, 3), got {t_in.shape}")
        if t_in.size and not np.issubdtype(t_in.dtype, np.integer):
            raise ValueError(f"triangles must hold integer vertex indices, got dtype {t_in.dtype}")
        t = t_in.astype(np.int64)
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
            raise DegenerateGeometryError(
                f"{source}: vertex {bad} is not finite ({v[bad].tolist()}); remove or repair it"
            )
        if t.size and (t.min() < 0 or t.max() >= len(v)):
            raise DegenerateGeometryError(
                f"{source}: triangle vertex indices must lie in [0, {len(v)}), got {t.min()}…{t.max()}"
            )
        t = t[_triangle_normals(v, t).any(axis=1)] if t.size else t
        if len(t) == 0:
            raise DegenerateGeometryError(
                f"{source}: the mesh has no triangle with an area; give a mesh of the dam's surface"
            )
        return cls(v, t, source=source, sigma_z_m=sigma_z_m)

    @classmethod
    def from_points(
        cls,
        points_m: ArrayLike,
        *,
        cell_m: float = 0.5,
        fill_distance_m: float = 2.0,
        min_points_per_cell: int = 1,
        height_percentile: float = 50.0,
        source: str = "points",
    ) -> Surface:
        """A surface from a point cloud: a DEM on a square grid, triangulated.

        Parameters
        ----------
        points_m
            Points, local frame, shape (n, 3), metres. Rows with a non-finite value are
            ignored.
        cell_m
            Side of a DEM cell, metres.
        fill_distance_m
            Empty cells whose centre lies within this distance (metres, centre to
            centre) of a measured cell are filled from the measured cells near them;
            0 fills nothing.
        min_points_per_cell
            A cell with fewer points counts as empty (and may be filled).
        height_percentile
            Percentile (0…100) of a cell's slope-reduced point heights taken as its
            height; 50 (the median) by default. A low percentile (e.g. 10) keeps nearer
            the soil under grass or low vegetation.
        source
            Label of where the points came from.

        Returns
        -------
        Surface
            With :attr:`cell_m`, :attr:`sigma_z_m` and :attr:`dem` set.

        Raises
        ------
        ValueError
            If ``points_m`` does not have shape (n, 3).
        ConfigError
            If a parameter is out of range, or the grid would have over 50 million cells.
        DegenerateGeometryError
            If fewer than 3 points are usable, the points have no area in plan (all on
            one vertical plane or line), or they cover no quad of cell centres.
        """
        _check_dem_parameters(cell_m, fill_distance_m, min_points_per_cell, height_percentile)
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_m must have shape (n, 3), got {pts.shape}")
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        _check_plan_area(pts, cell_m, source)
        dem = _build_dem(pts, cell_m, fill_distance_m, min_points_per_cell, height_percentile, source)
        vertices, triangles = _dem_mesh(dem)
        if len(triangles) == 0:
            raise DegenerateGeometryError(
                f"{source}: the points fill no 2 × 2 block of {cell_m} m DEM cells, so no surface can be "
                "triangulated; use a smaller cell_m or a larger fill_distance_m"
            )
        spread = dem.sigma_z_m[np.isfinite(dem.sigma_z_m)]
        sigma = float(np.mean(spread)) if spread.size else math.nan
        return cls(vertices, triangles, source=source, cell_m=float(cell_m), sigma_z_m=sigma, dem=dem)

    @classmethod
    def read(
        cls,
        path: str | Path,
        *,
        cell_m: float = 0.5,
        fill_distance_m: float = 2.0,
        min_points_per_cell: int = 1,
        height_percentile: float = 50.0,
    ) -> Surface:
        """Read a surface mesh or a point cloud file.

        A PLY with faces is a mesh (:meth:`from_mesh`); a PLY without faces, a PCD or an
        XYZ file (open3d), or a LAS/LAZ file (laspy) is a point cloud, made into a DEM
        with :meth:`from_points` and the parameters given here. Coordinates must be in
        the dam's local frame, metres.

        Parameters
        ----------
        path
            The file.
        cell_m, fill_distance_m, min_points_per_cell, height_percentile
            As for :meth:`from_points`; ignored for a mesh.

        Returns
        -------
        Surface
            Its :attr:`source` is the file's path.

        Raises
        ------
        InputFileError
            If the file is missing, of an unknown type, unreadable, or holds no points.
        DegenerateGeometryError
            If its points or triangles cannot make a surface (see :meth:`from_mesh` and
            :meth:`from_points`); the message names the file.
        ConfigError
            If a DEM parameter is out of range.
        """
        src = Path(path)
        if not src.is_file():
            raise InputFileError(
                src,
                "no such file; give the path of a surface mesh (PLY with faces) or a point cloud "
                "(PLY, PCD, XYZ, LAS or LAZ) in the dam's local frame",
            )
        suffix = src.suffix.lower()
        if suffix == ".ply" and ply_face_count(src) > 0:
            vertices, triangles = _read_ply_mesh(src)
            return cls.from_mesh(vertices, triangles, source=str(src))
        if suffix in PLY_PCD_XYZ_SUFFIXES + LAS_SUFFIXES:
            points = read_points(src)  # the readers of damwatch.clouds.io
        else:
            raise InputFileError(
                src,
                f"unknown file type '{src.suffix}'; give a mesh (.ply with faces) or a point cloud "
                f"({', '.join(PLY_PCD_XYZ_SUFFIXES + LAS_SUFFIXES)})",
            )
        # the builders' messages start with the source, here the file's path
        return cls.from_points(
            points,
            cell_m=cell_m,
            fill_distance_m=fill_distance_m,
            min_points_per_cell=min_points_per_cell,
            height_percentile=height_percentile,
            source=str(src),
        )

    # ------------------------------------------------------------------ properties
    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return int(self.triangles.shape[0])

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the triangles' vertices, local frame, metres."""
        if "extent" not in self._cache:
            used = self.vertices_m[np.unique(self.triangles)]
            lo, hi = used.min(axis=0), used.max(axis=0)
            self._cache["extent"] = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        extent: tuple[float, float, float, float] = self._cache["extent"]
        return extent

    # ------------------------------------------------------------------ queries
    def intersect(self, origins_m: ArrayLike, directions: ArrayLike) -> SurfaceHits:
        """Where rays first meet the surface in front of their origins.

        Parameters
        ----------
        origins_m
            Ray origins (e.g. the camera's centre), local frame, shape (n, 3) or (3,)
            for one origin shared by all rays, metres.
        directions
            Ray directions, local frame, shape (n, 3) or (3,); any length (they are
            normalised). A ray with a zero or non-finite direction or origin misses.

        Returns
        -------
        SurfaceHits
            One row per ray; only hits at a distance > 0 count.

        Raises
        ------
        ValueError
            If the arrays do not have shape (n, 3) or (3,), or their n differ.
        """
        origins, units, usable = _rays(origins_m, directions)
        n = len(origins)
        points = np.full((n, 3), np.nan)
        distance = np.full(n, np.inf)
        normal = np.full((n, 3), np.nan)
        triangle = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return SurfaceHits(points, distance, normal, np.zeros(0, dtype=bool), triangle)
        offset = self._ray_offset_m()
        rays = np.hstack([np.where(usable[:, None], origins - offset, 0.0), units])
        answer = self._raycasting_scene().cast_rays(_cpu_tensor(rays, o3d.core.float32))
        prim = answer["primitive_ids"].numpy().astype(np.int64)
        t32 = answer["t_hit"].numpy().astype(np.float64)
        cand = np.flatnonzero(usable & (prim != _INVALID_PRIMITIVE) & np.isfinite(t32))
        if cand.size:
            tri = self.triangles[prim[cand]]
            t, nrm = _plane_distances(self.vertices_m, tri, origins[cand], units[cand], t32[cand])
            front = np.isfinite(t) & (t > 0)
            rows, t, nrm = cand[front], t[front], nrm[front]
            points[rows] = origins[rows] + t[:, None] * units[rows]
            distance[rows] = t
            facing = np.einsum("ij,ij->i", nrm, units[rows])
            normal[rows] = np.where(facing[:, None] > 0, -nrm, nrm)
            triangle[rows] = prim[rows]
        return SurfaceHits(points, distance, normal, triangle >= 0, triangle)

    def height_at(self, x_m: ArrayLike, y_m: ArrayLike) -> FloatArray:
        """Height of the surface's top at plan positions, by a vertical ray from above.

        Parameters
        ----------
        x_m, y_m
            Local X and Y, metres, broadcastable arrays.

        Returns
        -------
        ndarray
            Z, metres, of the broadcast shape; NaN where there is no surface below.
        """
        x, y = np.broadcast_arrays(np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64))
        top = float(np.max(self.vertices_m[:, 2])) + _ABOVE_SURFACE_M
        origins = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, top)])
        hits = self.intersect(origins, np.array([0.0, 0.0, -1.0]))
        return np.asarray(hits.points_m[:, 2].reshape(x.shape), dtype=np.float64)

    # ------------------------------------------------------------------ ray casting
    def _ray_offset_m(self) -> FloatArray:
        """The shift subtracted before the float32 cast: the centre of the vertices' box."""
        if "offset" not in self._cache:
            lo, hi = self.vertices_m.min(axis=0), self.vertices_m.max(axis=0)
            self._cache["offset"] = np.round(0.5 * (lo + hi), 3)
        offset: FloatArray = self._cache["offset"]
        return offset

    def _raycasting_scene(self) -> o3d.t.geometry.RaycastingScene:
        """open3d's ray-casting scene of the mesh (float32, shifted), built once."""
        if "raycast" not in self._cache:
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(
                _cpu_tensor(self.vertices_m - self._ray_offset_m(), o3d.core.float32),
                _cpu_tensor(self.triangles, o3d.core.uint32),
            )
            self._cache["raycast"] = scene
        cached: o3d.t.geometry.RaycastingScene = self._cache["raycast"]
        return cached


# ---------------------------------------------------------------------- ray helpers
def _cpu_tensor(a: NDArray[Any], dtype: o3d.core.Dtype) -> o3d.core.Tensor:
    """A CPU tensor holding its own copy of ``a``."""
    return o3d.core.Tensor(np.ascontiguousarray(a), dtype, o3d.core.Device("CPU:0"))


def _rays(origins_m: ArrayLike, directions: ArrayLike) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Origins (n, 3), unit directions (n, 3, zero where unusable) and which rays are usable."""
    o = np.asarray(origins_m, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    for label, a in (("origins_m", o), ("directions", d)):
        if a.shape != (3,) and (a.ndim != 2 or a.shape[1] != 3):
            raise ValueError(f"{label} must have shape (n, 3) or (3,), got {a.shape}")
    o2, d2 = np.atleast_2d(o), np.atleast_2d(d)
    if len(o2) == 1:
        n = len(d2)
    elif len(d2) in (1, len(o2)):
        n = len(o2)
    else:
        raise ValueError(f"origins_m has {len(o2)} rows and directions {len(d2)}; give as many, or one")
    o2 = np.broadcast_to(o2, (n, 3)).copy()
    d2 = np.broadcast_to(d2, (n, 3))
    length = np.linalg.norm(d2, axis=1)
    usable = np.all(np.isfinite(o2), axis=1) & np.isfinite(length) & (length > 0)
    units = np.zeros((n, 3))
    units[usable] = d2[usable] / length[usable, None]
    return o2, units, usable


def _triangle_normals(vertices: FloatArray, triangles: IntArray) -> FloatArray:
    """Cross products (v1 − v0) × (v2 − v0), shape (n_t, 3): twice the area along the normal."""
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    return np.asarray(np.cross(v1 - v0, v2 - v0), dtype=np.float64)


def _plane_distances(
    vertices: FloatArray, triangles: IntArray, origins: FloatArray, units: FloatArray, t_cast: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Distance along each ray to its triangle's plane in float64, and the triangles' unit normals.

    A ray parallel to the plane (only possible through float32 rounding) keeps the cast's distance.
    """
    cross = _triangle_normals(vertices, triangles)
    unit_normal = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    along = np.einsum("ij,ij->i", unit_normal, units)
    gap = np.einsum("ij,ij->i", unit_normal, vertices[triangles[:, 0]] - origins)
    grazing = np.abs(along) < 1e-12
    t = np.where(grazing, t_cast, gap / np.where(grazing, 1.0, along))
    return np.asarray(t, dtype=np.float64), unit_normal


# ---------------------------------------------------------------------- DEM
def _check_dem_parameters(
    cell_m: float, fill_distance_m: float, min_points_per_cell: int, height_percentile: float
) -> None:
    if not (math.isfinite(cell_m) and cell_m > 0):
        raise ConfigError(f"DEM cell_m must be a positive number of metres, got {cell_m}")
    if not (math.isfinite(fill_distance_m) and fill_distance_m >= 0):
        raise ConfigError(f"DEM fill_distance_m must be ≥ 0 m, got {fill_distance_m}")
    if int(min_points_per_cell) != min_points_per_cell or min_points_per_cell < 1:
        raise ConfigError(f"DEM min_points_per_cell must be a whole number ≥ 1, got {min_points_per_cell}")
    if not (math.isfinite(height_percentile) and 0 <= height_percentile <= 100):
        raise ConfigError(f"DEM height_percentile must lie in 0…100, got {height_percentile}")


def _check_plan_area(points: FloatArray, cell_m: float, source: str) -> None:
    """Raise unless there are 3 points and they span an area in plan."""
    if len(points) < 3:
        raise DegenerateGeometryError(
            f"{source}: {len(points)} usable point(s); a surface needs at least 3 points with finite X, Y, Z"
        )
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    spread = np.linalg.svd(xy, compute_uv=False) / math.sqrt(len(points))
    if spread[1] <= 1e-9 * max(float(spread[0]), cell_m):
        raise DegenerateGeometryError(
            f"{source}: the points lie on one line in plan (no area to make a surface of); "
            "give a scan or cloud that covers the ground"
        )


def _build_dem(
    points: FloatArray,
    cell_m: float,
    fill_distance_m: float,
    min_points_per_cell: int,
    height_percentile: float,
    source: str,
) -> DemGrid:
    """The DEM grid of a cloud: measured cell heights, spreads, then filled cells."""
    x0 = math.floor(float(points[:, 0].min()) / cell_m) * cell_m
    y0 = math.floor(float(points[:, 1].min()) / cell_m) * cell_m
    nx = max(1, math.ceil((float(points[:, 0].max()) - x0) / cell_m + 1e-9))
    ny = max(1, math.ceil((float(points[:, 1].max()) - y0) / cell_m + 1e-9))
    if nx * ny > _MAX_CELLS:
        raise ConfigError(
            f"{source}: a DEM of {cell_m} m cells over {nx * cell_m:.0f} × {ny * cell_m:.0f} m would have "
            f"{nx * ny} cells; use a larger cell_m or crop the cloud to the dam"
        )
    i = np.clip(np.floor((points[:, 0] - x0) / cell_m).astype(np.int64), 0, nx - 1)
    j = np.clip(np.floor((points[:, 1] - y0) / cell_m).astype(np.int64), 0, ny - 1)
    cells = j * nx + i
    xc = np.asarray(x0 + (np.arange(nx) + 0.5) * cell_m, dtype=np.float64)
    yc = np.asarray(y0 + (np.arange(ny) + 0.5) * cell_m, dtype=np.float64)
    counts = np.bincount(cells, minlength=nx * ny)
    measured = counts >= min_points_per_cell

    offsets = points[:, :2] - np.column_stack([xc[i], yc[j]])
    reduced = _reduced_heights(points[:, 2], cells, offsets, measured.reshape(ny, nx), cell_m)
    centre = _grouped_percentile(cells, reduced, nx * ny, 50.0)
    level = (
        centre
        if height_percentile == 50.0
        else _grouped_percentile(cells, reduced, nx * ny, height_percentile)
    )
    z = np.where(measured, level, np.nan).reshape(ny, nx)
    mad = _grouped_percentile(cells, np.abs(reduced - centre[cells]), nx * ny, 50.0)
    sigma = np.where(measured & (counts >= _MIN_POINTS_FOR_SPREAD), MAD_TO_SIGMA * mad, np.nan).reshape(
        ny, nx
    )
    filled = _fill_from_neighbours(z, measured.reshape(ny, nx), cell_m, fill_distance_m)
    return DemGrid(
        x_m=xc,
        y_m=yc,
        z_m=z,
        sigma_z_m=sigma,
        n_points=counts.reshape(ny, nx).astype(np.int64),
        filled=filled,
    )


def _reduced_heights(
    z: FloatArray, cells: IntArray, offsets: FloatArray, measured: BoolArray, cell_m: float
) -> FloatArray:
    """Point heights carried to their cell's centre along the local slope, metres, shape (n,).

    Parameters
    ----------
    z
        Point heights, shape (n,), metres.
    cells
        Flat cell index of each point, shape (n,).
    offsets
        Point minus cell centre in plan, shape (n, 2), metres.
    measured
        Cells with enough points, shape (n_y, n_x).
    cell_m
        Cell side, metres.

    Notes
    -----
    The slope of a cell is the central difference of its neighbours' medians, gaps of up
    to 3 cells bridged by :func:`_fill_from_neighbours`: first of the plain medians, then
    (``_SLOPE_PASSES`` times in all) of the medians of the heights reduced with the last
    slope. Each pass shrinks the error from uneven sampling within the cells.
    """
    ny, nx = measured.shape
    reduced = z
    for _ in range(_SLOPE_PASSES):
        guide = np.where(measured.ravel(), _grouped_percentile(cells, reduced, nx * ny, 50.0), np.nan)
        guide = guide.reshape(ny, nx)
        _fill_from_neighbours(guide, measured, cell_m, _SLOPE_FILL_CELLS * cell_m)
        gx, gy = _grid_gradient(guide, cell_m)
        reduced = z - gx.ravel()[cells] * offsets[:, 0] - gy.ravel()[cells] * offsets[:, 1]
    return np.asarray(reduced, dtype=np.float64)


def _grouped_percentile(groups: IntArray, values: FloatArray, n_groups: int, percentile: float) -> FloatArray:
    """Percentile (linear interpolation, as numpy's default) of the values in each group; NaN if empty."""
    order = np.lexsort((values, groups))
    ordered = values[order]
    counts = np.bincount(groups, minlength=n_groups)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.full(n_groups, np.nan)
    has = counts > 0
    position = percentile / 100.0 * (counts[has] - 1)
    lo = np.floor(position).astype(np.int64)
    hi = np.minimum(lo + 1, counts[has] - 1)
    frac = position - lo
    first = starts[has]
    out[has] = ordered[first + lo] * (1.0 - frac) + ordered[first + hi] * frac
    return out


def _grid_gradient(z: FloatArray, cell_m: float) -> tuple[FloatArray, FloatArray]:
    """dZ/dX and dZ/dY of a grid with NaN holes, metres per metre, shapes like ``z``.

    Central differences where both neighbours are known, one-sided where one is, 0 where
    neither is.
    """
    return _axis_gradient(z, cell_m, axis=1), _axis_gradient(z, cell_m, axis=0)


def _axis_gradient(z: FloatArray, cell_m: float, *, axis: int) -> FloatArray:
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 1)
    p = np.pad(z, pad, constant_values=np.nan)
    n = z.shape[axis]
    before = np.take(p, np.arange(n), axis=axis)
    after = np.take(p, np.arange(2, n + 2), axis=axis)
    central = (after - before) / (2.0 * cell_m)
    forward = (after - z) / cell_m
    backward = (z - before) / cell_m
    grad = np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward))
    return np.asarray(np.where(np.isfinite(grad), grad, 0.0), dtype=np.float64)


def _fill_from_neighbours(
    z: FloatArray, measured: BoolArray, cell_m: float, fill_distance_m: float
) -> BoolArray:
    """Fill, in place, empty cells within ``fill_distance_m`` of a measured one; return which were filled.

    Each is filled from its nearest measured cells (at most 12, all within the distance):
    the value at its centre of a plane fitted to them with weights 1/d², or their
    1/d²-weighted mean where they do not span a plane (e.g. one row of cells).
    """
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import cKDTree

    filled = np.zeros_like(measured)
    if fill_distance_m <= 0 or measured.all():
        return filled
    reach = fill_distance_m + 1e-9 * cell_m
    gap = np.asarray(distance_transform_edt(~measured, sampling=cell_m), dtype=np.float64)
    todo = ~measured & (gap <= reach)
    if not todo.any():
        return filled
    jm, im = np.nonzero(measured)
    jt, it = np.nonzero(todo)
    k = min(_FILL_NEIGHBOURS, len(jm))
    tree = cKDTree(np.column_stack([im, jm]).astype(np.float64) * cell_m)
    dist, idx = tree.query(
        np.column_stack([it, jt]).astype(np.float64) * cell_m, k=k, distance_upper_bound=reach
    )
    dist, idx = dist.reshape(len(jt), k), idx.reshape(len(jt), k)
    near = np.isfinite(dist)
    idx = np.where(near, idx, 0)
    w = np.where(near, 1.0 / np.maximum(dist, 1e-6 * cell_m) ** 2, 0.0)
    dx = ((im[idx] - it[:, None]) * cell_m).astype(np.float64)
    dy = ((jm[idx] - jt[:, None]) * cell_m).astype(np.float64)
    zn = z[jm[idx], im[idx]]
    z[jt, it] = _weighted_plane_at_origin(w, dx, dy, zn, cell_m)
    filled[jt, it] = True
    return filled


def _weighted_plane_at_origin(
    w: FloatArray, dx: FloatArray, dy: FloatArray, z: FloatArray, cell_m: float
) -> FloatArray:
    """Per row: Z at (0, 0) of the weighted least-squares plane through (dx, dy, z), or the weighted mean.

    Shapes (m, k) in, (m,) out. The plane is used where the weighted spread of the
    neighbours in plan has a least axis of over 0.1 cell (they span an area).
    """
    sw = w.sum(axis=1)
    mx, my, mz = ((w * a).sum(axis=1) / sw for a in (dx, dy, z))
    ex, ey, ez = dx - mx[:, None], dy - my[:, None], z - mz[:, None]
    cxx, cyy, cxy = ((w * a * b).sum(axis=1) / sw for a, b in ((ex, ex), (ey, ey), (ex, ey)))
    cxz, cyz = ((w * a * ez).sum(axis=1) / sw for a in (ex, ey))
    least = 0.5 * (cxx + cyy) - np.sqrt((0.5 * (cxx - cyy)) ** 2 + cxy**2)
    plane = least > (0.1 * cell_m) ** 2
    det = np.where(plane, cxx * cyy - cxy**2, 1.0)
    bx = np.where(plane, (cyy * cxz - cxy * cyz) / det, 0.0)
    by = np.where(plane, (cxx * cyz - cxy * cxz) / det, 0.0)
    return np.asarray(mz - bx * mx - by * my, dtype=np.float64)


def _dem_mesh(dem: DemGrid) -> tuple[FloatArray, IntArray]:
    """Vertices at the known cell centres and triangles over them, counter-clockwise from above.

    Two triangles per quad of four known centres, split along (i, j)–(i+1, j+1); one
    where exactly three are known; none otherwise.
    """
    ny, nx = dem.z_m.shape
    known = np.isfinite(dem.z_m)
    index = np.full((ny, nx), -1, dtype=np.int64)
    index[known] = np.arange(int(known.sum()))
    xx, yy = np.meshgrid(dem.x_m, dem.y_m)
    vertices = np.column_stack([xx[known], yy[known], dem.z_m[known]])
    if nx < 2 or ny < 2:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()  # (i, j), (i+1, j)
    d, c = index[1:, :-1].ravel(), index[1:, 1:].ravel()  # (i, j+1), (i+1, j+1)
    ha, hb, hc, hd = a >= 0, b >= 0, c >= 0, d >= 0
    parts = [
        np.column_stack([a, b, c])[ha & hb & hc],  # whole quad's first half, or d missing
        np.column_stack([a, c, d])[ha & hc & hd],  # whole quad's second half, or b missing
        np.column_stack([b, c, d])[~ha & hb & hc & hd],
        np.column_stack([a, b, d])[ha & hb & ~hc & hd],
    ]
    return vertices, np.concatenate(parts).astype(np.int64)


# ---------------------------------------------------------------------- files
def _read_ply_mesh(path: Path) -> tuple[FloatArray, IntArray]:
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.io.read_triangle_mesh(path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    if len(triangles) == 0:
        raise InputFileError(
            path, "the PLY declares faces but open3d could read no triangles from it; export the mesh again"
        )
    return vertices, triangles
