"""A cloud against a laser scan, and one epoch against another: the whole comparison.

:func:`compare_clouds` — the frame check (on the clouds as read), then each cloud prepared
(:func:`damwatch.compare.prepare.prepare_cloud`), then the distances of
:mod:`damwatch.compare.distances` from the compared cloud to the scan (the reference):
``c2c`` and ``signed`` at every compared point, ``m3c2`` at core points (the compared
cloud thinned to one per ``core_spacing_m`` cube), each summarised overall and per region
(:mod:`damwatch.compare.stats`). With ``icp`` the compared cloud is also aligned to the
scan by point-to-plane ICP (open3d) and the distances after it are reported apart, under
``icp``: the comparison exists to judge the georeferencing, so it never replaces them.

:func:`epoch_change` — M3C2 from the earlier epoch's cloud (reference) to the later one,
core points from the earlier; the level of detection per core point; significant change
(``|d| > LoD``) gathered on a grid of ``change_cell_m`` cells (a cell counts where at least
``change_min_share`` of its core points are significant, all of one sign) into connected
areas (8-neighbour), each reported with its area, mean displacement, extent and region.

Sign convention: positive distances mean the compared (later) cloud lies above / outside
the reference along the reference's upward normal; a settlement is negative.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds.io import Cloud, diverging_colours, voxel_subsample, write_scalar_ply
from damwatch.compare.distances import M3c2Result, local_normals, m3c2, signed_distance
from damwatch.compare.prepare import (
    REGIONS,
    Prepared,
    check_same_frame,
    prepare_cloud,
    region_labels,
)
from damwatch.compare.stats import by_region, summary
from damwatch.fence.geojson import plain_json
from damwatch.params import CompareParams

__all__ = [
    "CloudComparison",
    "EpochChange",
    "change_map",
    "compare_clouds",
    "coverage_warnings",
    "distance_histogram",
    "epoch_change",
]

FloatArray = NDArray[np.float64]
Polygon = Sequence[tuple[float, float]]


def _prepare(cloud: Cloud, params: CompareParams, footprint: Polygon | None, label: str) -> Prepared:
    return prepare_cloud(
        cloud.points_m,
        cloud.colours,
        footprint=footprint,
        sor_k=params.sor_k,
        sor_std_ratio=params.sor_std_ratio,
        vegetation=params.vegetation,
        vegetation_options={
            "max_height_m": params.vegetation_max_height_m,
            "cell_m": params.vegetation_cell_m,
            "ground_percentile": params.ground_percentile,
            "excess_green_min": params.excess_green_min,
        },
        label=label,
    )


def _m3c2(reference: FloatArray, compared: FloatArray, core: FloatArray, params: CompareParams) -> M3c2Result:
    return m3c2(
        reference,
        compared,
        core,
        normal_radii_m=tuple(params.normal_radii_m),
        cylinder_radius_m=params.cylinder_radius_m,
        max_distance_m=params.max_distance_m,
        registration_error_m=params.registration_error_m,
        robust=params.robust,
        min_points=params.min_points,
    )


def _m3c2_stats(result: M3c2Result, labels: NDArray[np.int8]) -> dict[str, Any]:
    out = by_region(result.distance_m, labels)
    sig = result.significant
    for k, name in enumerate(("overall", *REGIONS)):
        mask = np.ones(len(labels), dtype=bool) if k == 0 else labels == k - 1
        finite = mask & np.isfinite(result.distance_m)
        out[name]["median_lod_m"] = float(np.median(result.lod_m[finite])) if finite.any() else math.nan
        out[name]["share_significant"] = float(sig[finite].mean()) if finite.any() else math.nan
        out[name]["share_with_distance"] = float(finite.sum() / mask.sum()) if mask.any() else math.nan
    return out


MIN_COVERAGE = 0.5
"""A region where fewer of the core points than this get an M3C2 distance is warned about."""


def coverage_warnings(stats: Mapping[str, Mapping[str, Any]], params: CompareParams) -> list[str]:
    """One sentence per region where M3C2 leaves most core points without a distance.

    Such a region's figures (and "no significant change" there) rest on few points: the
    cylinders hold fewer than ``min_points`` of a cloud (a sparse scan, a gap in the cloud).
    """
    out = []
    for region in REGIONS:
        s = stats.get(region, {})
        n = int(s.get("n_points", 0)) + int(s.get("n_nan", 0))
        share = s.get("share_with_distance")
        if n >= 20 and share is not None and math.isfinite(share) and share < MIN_COVERAGE:
            out.append(
                f"M3C2 gives {100 * share:.0f} % of the {n} core points on the {region.replace('_', ' ')} a "
                f"distance (fewer than {params.min_points} points in a "
                f"{params.cylinder_radius_m:g} m cylinder): "
                "change there cannot be judged; raise compare.cylinder_radius_m for a sparse cloud"
            )
    return out


# ---------------------------------------------------------------------- cloud to scan
@dataclass(frozen=True, eq=False)
class CloudComparison:
    """A compared cloud against a reference scan, after preparation.

    Attributes
    ----------
    points_m
        The compared cloud's kept points, shape (n, 3), local metres.
    labels
        Region index (:data:`~damwatch.compare.prepare.REGIONS`) of each, shape (n,).
    c2c_m, signed_m
        Unsigned and signed distance of each to the scan, shape (n,), metres.
    m3c2
        M3C2 at the core points, or ``None`` when not computed.
    m3c2_labels
        Region index of each core point.
    preparation
        ``cloud`` and ``scan``: the points each preparation step removed.
    frame_offset_m
        Distance between the two clouds' centroids as read, metres.
    icp
        With ``icp``: the ICP result and the distances after it; else ``None``.
    params
        The ``compare`` section it was computed with.
    """

    points_m: FloatArray
    labels: NDArray[np.int8]
    c2c_m: FloatArray
    signed_m: FloatArray
    m3c2: M3c2Result | None
    m3c2_labels: NDArray[np.int8]
    preparation: dict[str, dict[str, int]]
    frame_offset_m: float
    icp: dict[str, Any] | None
    params: CompareParams

    def document(self) -> dict[str, Any]:
        """The comparison as JSON: ``c2c``, ``signed``, ``m3c2`` each ``overall`` and per region."""
        doc: dict[str, Any] = {
            "frame_offset_m": self.frame_offset_m,
            "preparation": self.preparation,
            "c2c": by_region(self.c2c_m, self.labels),
            "signed": by_region(self.signed_m, self.labels),
        }
        if self.m3c2 is not None:
            doc["m3c2"] = _m3c2_stats(self.m3c2, self.m3c2_labels)
            doc["warnings"] = coverage_warnings(doc["m3c2"], self.params)
        doc["icp"] = self.icp
        return plain_json(doc)  # type: ignore[no-any-return]

    def write_ply(self, path: Path, *, limit_m: float, comment: str = "") -> Path:
        """The compared cloud coloured by signed distance, with ``c2c_m``, ``signed_m`` and ``region``."""
        return write_scalar_ply(
            path,
            self.points_m,
            {"c2c_m": self.c2c_m, "signed_m": self.signed_m, "region": self.labels.astype(np.float64)},
            colours=diverging_colours(self.signed_m, limit_m),
            comment=comment,
        )


def compare_clouds(
    cloud: Cloud,
    scan: Cloud,
    params: CompareParams,
    *,
    footprint: Polygon | None,
    regions: Mapping[str, Polygon],
) -> CloudComparison:
    """Compare a cloud with a laser scan (see the module).

    Parameters
    ----------
    cloud
        The compared cloud (e.g. the SfM cloud), dam frame.
    scan
        The reference (the laser scan), dam frame.
    params
        The ``compare`` section.
    footprint
        Crop polygon (plan, local metres); ``None`` compares the whole clouds.
    regions
        Region polygons by name (``dam.yaml``'s ``regions``).

    Raises
    ------
    FrameMismatchError
        If the clouds' centroids lie farther apart than ``params.max_frame_offset_m``.
    DamwatchError
        If a preparation step leaves a cloud empty.
    """
    offset = check_same_frame(cloud.points_m, scan.points_m, max_offset_m=params.max_frame_offset_m)
    a = _prepare(cloud, params, footprint, f"cloud {cloud.source}")
    b = _prepare(scan, params, footprint, f"scan {scan.source}")
    normals = local_normals(b.points_m, k=params.normal_k)
    signed, unsigned = signed_distance(
        b.points_m, a.points_m, normal_k=params.normal_k, reference_normals=normals
    )
    labels = region_labels(a.points_m, regions)
    result: M3c2Result | None = None
    core_labels = np.zeros(0, dtype=np.int8)
    if params.m3c2:
        core = a.points_m[voxel_subsample(a.points_m, params.core_spacing_m)]
        result = _m3c2(b.points_m, a.points_m, core, params)
        core_labels = region_labels(core, regions)
    icp = _icp(a.points_m, b.points_m, normals, params) if params.icp else None
    return CloudComparison(
        a.points_m,
        labels,
        unsigned,
        signed,
        result,
        core_labels,
        {"cloud": a.counts, "scan": b.counts},
        offset,
        icp,
        params,
    )


def _icp(
    compared: FloatArray, reference: FloatArray, normals: FloatArray, params: CompareParams
) -> dict[str, Any]:
    """Point-to-plane ICP of the compared cloud onto the reference, and the distances after it."""
    import open3d as o3d

    shift = np.round(reference.mean(axis=0), 0)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(compared - shift))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(reference - shift))
    dst.normals = o3d.utility.Vector3dVector(normals)
    reg = o3d.pipelines.registration.registration_icp(
        src,
        dst,
        params.icp_max_distance_m,
        np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
    )
    t = np.asarray(reg.transformation)
    moved = (compared - shift) @ t[:3, :3].T + t[:3, 3] + shift
    signed, unsigned = signed_distance(reference, moved, normal_k=params.normal_k, reference_normals=normals)
    return {
        "note": "the cloud aligned to the scan by point-to-plane ICP; distances after it",
        "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(t[:3, :3]) - 1) / 2, -1, 1)))),
        "shift_at_centre_m": [float(v) for v in t[:3, 3]],  # the move of the scan's (rounded) centre
        "centre_m": [float(v) for v in shift],
        "fitness": float(reg.fitness),
        "inlier_rmse_m": float(reg.inlier_rmse),
        "c2c": summary(unsigned),
        "signed": summary(signed),
    }


# ---------------------------------------------------------------------- epoch to epoch
@dataclass(frozen=True, eq=False)
class EpochChange:
    """M3C2 change from one epoch's cloud to another's, and the significant areas.

    Attributes
    ----------
    m3c2
        At the core points (from the first epoch).
    labels
        Region index of each core point.
    areas
        Significant-change areas, largest first: ``id``, ``sign`` (``+1`` rise, ``−1``
        fall), ``area_m2``, ``n_core``, ``mean_m``, ``median_m``, ``max_abs_m``,
        ``median_lod_m``, ``centre_m`` (X, Y), ``extent_m`` (x_min, x_max, y_min, y_max),
        ``region`` (where most of its core points lie).
    preparation
        ``first`` and ``second``: the points each preparation step removed.
    frame_offset_m
        Distance between the clouds' centroids as read, metres.
    params
        The ``compare`` section it was computed with.
    """

    m3c2: M3c2Result
    labels: NDArray[np.int8]
    areas: list[dict[str, Any]]
    preparation: dict[str, dict[str, int]]
    frame_offset_m: float
    params: CompareParams

    def document(self) -> dict[str, Any]:
        """The change as JSON: ``m3c2`` overall and per region, the significant ``areas``,
        and ``warnings`` (regions M3C2 leaves mostly without a distance)."""
        stats = _m3c2_stats(self.m3c2, self.labels)
        return plain_json(  # type: ignore[no-any-return]
            {
                "frame_offset_m": self.frame_offset_m,
                "preparation": self.preparation,
                "m3c2": stats,
                "significant_areas": self.areas,
                "warnings": coverage_warnings(stats, self.params),
            }
        )

    def write_ply(self, path: Path, *, limit_m: float, comment: str = "") -> Path:
        """The core points coloured by change, with ``m3c2_m``, ``lod_m``, ``significant``, ``region``."""
        r = self.m3c2
        return write_scalar_ply(
            path,
            r.core_m,
            {
                "m3c2_m": r.distance_m,
                "lod_m": r.lod_m,
                "significant": r.significant.astype(np.float64),
                "region": self.labels.astype(np.float64),
            },
            colours=diverging_colours(r.distance_m, limit_m),
            comment=comment,
        )


def epoch_change(
    first: Cloud,
    second: Cloud,
    params: CompareParams,
    *,
    footprint: Polygon | None,
    regions: Mapping[str, Polygon],
) -> EpochChange:
    """M3C2 change from ``first`` to ``second`` and its significant areas (see the module).

    Raises
    ------
    FrameMismatchError
        If the clouds' centroids lie farther apart than ``params.max_frame_offset_m``.
    DamwatchError
        If a preparation step leaves a cloud empty.
    """
    offset = check_same_frame(
        first.points_m,
        second.points_m,
        max_offset_m=params.max_frame_offset_m,
        names=("first epoch", "second epoch"),
    )
    a = _prepare(first, params, footprint, f"first epoch {first.source}")
    b = _prepare(second, params, footprint, f"second epoch {second.source}")
    core = a.points_m[voxel_subsample(a.points_m, params.core_spacing_m)]
    result = _m3c2(a.points_m, b.points_m, core, params)
    labels = region_labels(core, regions)
    areas = significant_areas(
        result,
        labels,
        cell_m=params.change_cell_m,
        min_area_m2=params.change_min_area_m2,
        min_share=params.change_min_share,
    )
    return EpochChange(result, labels, areas, {"first": a.counts, "second": b.counts}, offset, params)


def significant_areas(
    result: M3c2Result, labels: NDArray[np.int8], *, cell_m: float, min_area_m2: float, min_share: float
) -> list[dict[str, Any]]:
    """Connected areas of significant change of one sign on a plan grid (see the module)."""
    from scipy import ndimage

    d = result.distance_m
    ok = np.isfinite(d) & np.isfinite(result.lod_m)
    if not ok.any():
        return []
    xy = result.core_m[ok, :2]
    dd, sig, lab = d[ok], result.significant[ok], labels[ok]
    x0, y0 = np.floor(xy.min(axis=0) / cell_m) * cell_m
    i = np.floor((xy[:, 0] - x0) / cell_m).astype(np.int64)
    j = np.floor((xy[:, 1] - y0) / cell_m).astype(np.int64)
    nx, ny = int(i.max()) + 1, int(j.max()) + 1
    cell = j * nx + i
    total = np.bincount(cell, minlength=nx * ny)
    out: list[dict[str, Any]] = []
    for sign in (-1, 1):
        hits = sig & (np.sign(dd) == sign)
        share = np.bincount(cell, weights=hits.astype(np.float64), minlength=nx * ny) / np.maximum(total, 1)
        flagged = ((total > 0) & (share >= min_share)).reshape(ny, nx)
        comp, n_comp = ndimage.label(flagged, structure=np.ones((3, 3), dtype=int))
        point_comp = comp.ravel()[cell]
        for c in range(1, n_comp + 1):
            area = float((comp == c).sum()) * cell_m * cell_m
            if area < min_area_m2:
                continue
            members = (point_comp == c) & hits
            if not members.any():
                continue
            vals = dd[members]
            pts = xy[members]
            region = np.bincount(lab[members], minlength=len(REGIONS))
            out.append(
                {
                    "sign": sign,
                    "area_m2": area,
                    "n_core": int(members.sum()),
                    "mean_m": float(vals.mean()),
                    "median_m": float(np.median(vals)),
                    "max_abs_m": float(np.max(np.abs(vals))),
                    "median_lod_m": float(np.median(result.lod_m[ok][members])),
                    "centre_m": [float(v) for v in pts.mean(axis=0)],
                    "extent_m": [
                        float(pts[:, 0].min()),
                        float(pts[:, 0].max()),
                        float(pts[:, 1].min()),
                        float(pts[:, 1].max()),
                    ],
                    "region": REGIONS[int(np.argmax(region))],
                }
            )
    out.sort(key=lambda a: -float(a["area_m2"]))
    for k, a in enumerate(out, start=1):
        a["id"] = k
    return out


# ---------------------------------------------------------------------- figures
def distance_histogram(
    series: dict[str, FloatArray], stem: Path, *, limit_m: float, xlabel: str, title: str = ""
) -> list[Path]:
    """Histograms of distance sets on one axis (−limit … +limit, 2 cm bins), PNG and SVG.

    Values beyond the limit are counted in the outermost bins; the legend gives each
    set's median and share within 10 cm.
    """
    from damwatch.plots import figure, save

    bins = np.arange(-limit_m, limit_m + 1e-9, 0.02 if limit_m >= 0.2 else limit_m / 10)
    with figure() as (fig, ax):
        for name, values in series.items():
            v = np.asarray(values, dtype=np.float64)
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            s = summary(v)
            ax.hist(
                np.clip(v, bins[0], bins[-1]),
                bins=list(bins),
                histtype="step",
                lw=1.8,
                density=True,
                label=f"{name}: median {100 * s['median_m']:.1f} cm, "
                f"{100 * s['share_within_0.10_m']:.0f} % within 10 cm",
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel("density, 1/m")
        if title:
            ax.set_title(title)
        ax.legend(loc="upper left", fontsize=8)
        return save(fig, stem)


def change_map(change: EpochChange, stem: Path, *, limit_m: float, title: str = "") -> list[Path]:
    """Plan map of the M3C2 change at the core points; significant areas boxed. PNG and SVG."""
    from matplotlib.patches import Rectangle

    from damwatch.plots import figure, save

    r = change.m3c2
    with figure() as (fig, ax):
        ok = np.isfinite(r.distance_m)
        sc = ax.scatter(
            r.core_m[ok, 0],
            r.core_m[ok, 1],
            c=r.distance_m[ok],
            s=2,
            cmap="RdBu_r",
            vmin=-limit_m,
            vmax=limit_m,
            linewidths=0,
        )
        fig.colorbar(sc, ax=ax, label="M3C2 change, m")
        for a in change.areas:
            x0, x1, y0, y1 = a["extent_m"]
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.2, ec="k"))
            ax.annotate(f"{100 * a['mean_m']:+.1f} cm", (x1, y1), fontsize=7)
        ax.set_aspect("equal")
        ax.set_xlabel("local X, m")
        ax.set_ylabel("local Y, m")
        ax.invert_yaxis()  # Y points downstream: keep the reservoir at the top
        if title:
            ax.set_title(title)
        return save(fig, stem)
