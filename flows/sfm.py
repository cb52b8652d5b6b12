"""Flow ``sfm``: an epoch's images → registered reconstruction → UAV- and GCP-based transforms.

ingest (metadata) → sfm (pycolmap, cached by the images' contents, the params and the
code) → georeference (GCP observations, triangulation, similarity, control pairs) →
transform (both fits, cached) → outputs::

    OUT/cameras.csv           the cameras table (ingest)
    OUT/sfm/sparse/0          the COLMAP model (prior frame), OUT/sfm/sfm_report.json
    OUT/registration.json     images registered, GCP triangulations and residuals, similarity
    OUT/control_pairs.csv     name,lat,lon,h,X,Y,Z,role — one per registered camera
    OUT/gcp_pairs.csv         the GCPs with WGS-84 coordinates
    OUT/transform.json        the UAV-coordinate-based fit; OUT/transform_gcp.json beside it
    OUT/cloud_local.ply       the sparse cloud in the local frame, with colours
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from prefect import flow

from damwatch.damconfig import load_dam_config
from damwatch.errors import DamwatchError, InputFileError
from damwatch.ingest.cameras import CameraTable, epoch_images, write_cameras_csv
from damwatch.params import Params
from damwatch.projection import Projection
from damwatch.sfm.gcps import (
    GcpObservation,
    GroundControl,
    detect_in_folder,
    read_gcp_table,
    read_metashape_markers,
    read_odm_gcp_list,
)
from damwatch.sfm.pairs import lever_arm_residual
from damwatch.transform.io import write_json_atomic
from damwatch.transform.models import PlaneAnomalyTransform, transform_from_dict
from damwatch.transform.pairs import ControlPairs, write_pairs_csv
from tasks.sfm import georeference_task, ingest_task, sfm_task
from tasks.transform import fit_transform_task, save_residuals_task

__all__ = ["marker_names", "sfm_flow"]


def marker_names(gcp_file: Path, control: list[GroundControl]) -> dict[int, str]:
    """ArUco id → GCP name: the ``marker_id`` column of the GCP file, else the row order."""
    with gcp_file.open(newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
    if rows and "marker_id" in rows[0]:
        try:
            return {int(r["marker_id"]): r["name"].strip() for r in rows}
        except ValueError as exc:
            raise InputFileError(
                gcp_file, f"marker_id must be whole numbers: {exc}", field="marker_id"
            ) from None
    return {i: g.name for i, g in enumerate(control)}


def gcp_observations(
    source: str,
    epoch: Path,
    images: Path,
    table: CameraTable,
    names: dict[int, str],
    pixel_origin: str,
    max_distance_m: float,
) -> list[GcpObservation]:
    """The GCPs' image observations from ``sfm.registration.observations``: ``detect`` (the
    coded targets found in the images), ``odm`` (``EPOCH/gcp_list.txt``) or ``metashape``
    (``EPOCH/markers.csv``); pixels in the corner convention."""
    if source == "detect":
        found, _ = detect_in_folder(sorted(images.glob("*")), names=names)
        return found
    if source == "odm":
        sizes = {r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in table.records}
        positions = {
            r.path.name: (float(r.meta.lat_deg), float(r.meta.lon_deg))
            for r in table.records
            if r.meta.lat_deg is not None and r.meta.lon_deg is not None
        }
        odm = read_odm_gcp_list(
            epoch / "gcp_list.txt",
            image_sizes=sizes,
            image_positions=positions,
            pixel_origin="corner" if pixel_origin == "corner" else "pixel_center",
            max_distance_m=max_distance_m,
        )
        return [row.observation for row in odm.rows]
    return read_metashape_markers(epoch / "markers.csv")


@flow(name="sfm")
def sfm_flow(
    epoch: Path,
    dam_config: Path,
    out: Path,
    params: Params | None = None,
    gcps: Path | None = None,
    tables: Path | None = None,
    cache_root: Path | None = None,
    use_gcps: bool = True,
) -> dict[str, Any]:
    """Reconstruct and georeference one epoch; fit both transformations.

    Parameters
    ----------
    epoch
        The epoch folder (``rgb/`` inside, or the images themselves).
    dam_config
        ``dam.yaml``: projection, and the GCP file when ``gcps`` is not given.
    out
        Output folder.
    params
        Every section (defaults when ``None``).
    gcps
        GCP file ``name,X,Y,Z[,lat,lon,h][,role][,marker_id]``; none at all means the
        reconstruction is aligned to the GNSS positions only and no transform is fitted.
    tables
        Parquet tables root (``out/tables`` by default).
    cache_root
        Where reconstructions are kept by content (``out/.cache`` by default).
    use_gcps
        ``False`` ignores every GCP: the model stays aligned to the GNSS positions.

    Returns
    -------
    dict
        Paths written, counts, and whether each step came from the cache.
    """
    p = params or Params()
    cfg = load_dam_config(dam_config)
    images = epoch_images(epoch)
    out.mkdir(parents=True, exist_ok=True)
    tables = tables or out / "tables"
    cache_root = cache_root or out / ".cache"

    table = ingest_task(images)
    if not table.records:
        raise DamwatchError(f"{images}: no readable DJI image with GPS")
    write_cameras_csv(table, out / "cameras.csv")
    lon = float(np.mean([r.meta.lon_deg for r in table.records if r.meta.lon_deg is not None]))
    projection = Projection.from_spec(cfg.projection_spec, lon_hint_deg=lon)

    state = sfm_task(images, cfg.projection_spec, p.ingest, p.sfm, str(cache_root), return_state=True)
    sfm: dict[str, Any] = state.result()
    sfm_cached = state.name == "Cached"
    if not (Path(sfm["workdir"]) / "sparse" / "0").is_dir():  # the cache outlived its folder
        sfm = sfm_task.with_options(refresh_cache=True)(
            images, cfg.projection_spec, p.ingest, p.sfm, str(cache_root)
        )
        sfm_cached = False
    workdir = Path(sfm["workdir"])
    if (out / "sfm").exists():
        shutil.rmtree(out / "sfm")
    shutil.copytree(workdir / "sparse", out / "sfm" / "sparse")
    for name in ("sfm_report.json", "sfm_model.json"):
        if (workdir / name).exists():
            shutil.copy(workdir / name, out / "sfm" / name)

    gcp_file = (gcps or cfg.gcp_file) if use_gcps else None
    control = read_gcp_table(gcp_file) if gcp_file is not None else []
    observations: list[GcpObservation] = []
    if control and gcp_file is not None:
        reg = p.sfm.registration
        observations = gcp_observations(
            reg.observations,
            epoch,
            images,
            table,
            marker_names(gcp_file, control),
            reg.odm_pixel_origin,
            reg.max_gcp_distance_m,
        )
    geo = georeference_task(workdir, table, projection, control, observations, p.ingest, p.sfm.registration)
    doc = geo.to_dict(prior_offset_m=np.asarray(sfm["offset_m"]))
    result: dict[str, Any] = {
        "registration": out / "registration.json",
        "sfm_cached": sfm_cached,
        "registered": len(geo.model.views),
        "images": len(table.records) + len(table.skipped),
        "skipped": [s.reason for s in table.skipped],
        "prior_warning": geo.prior_check.warning if geo.prior_check is not None else None,
    }
    if geo.registration is None:
        doc["note"] = "no GCPs: the reconstruction is aligned to the GNSS positions only; no transform fitted"
        write_json_atomic(doc, out / "registration.json")
        return result

    write_pairs_csv(geo.camera_pairs, out / "control_pairs.csv")
    write_pairs_csv(geo.gcp_pairs, out / "gcp_pairs.csv")
    _write_cloud(geo.model.points_m, geo.model.colours, out / "cloud_local.ply")
    epoch_id = epoch.name
    uav_state = fit_transform_task(
        out / "control_pairs.csv", cfg.projection_spec, p.transform, return_state=True
    )
    uav: dict[str, Any] = uav_state.result()
    write_json_atomic(uav, out / "transform.json")
    save_residuals_task(uav, tables, cfg.name, epoch_id)
    result |= {"transform": out / "transform.json", "transform_cached": uav_state.name == "Cached"}

    doc["systematic_offset"] = _systematic_offset(uav, table, geo.camera_pairs)
    gcp_params = p.transform.model_copy(update={"height_order": min(p.transform.height_order, 1)})
    if len(geo.gcp_pairs):
        try:
            gcp_fit: dict[str, Any] = fit_transform_task(
                out / "gcp_pairs.csv", cfg.projection_spec, gcp_params
            )
            write_json_atomic(gcp_fit, out / "transform_gcp.json")
            save_residuals_task(gcp_fit, tables, cfg.name, f"{epoch_id}.gcp")
            result["transform_gcp"] = out / "transform_gcp.json"
        except DamwatchError as exc:  # the GCP-only fit is a baseline: say why it is missing
            doc["gcp_fit_problem"] = str(exc)
    write_json_atomic(doc, out / "registration.json")
    return result


def _systematic_offset(fit: dict[str, Any], table: CameraTable, pairs: ControlPairs) -> dict[str, Any]:
    """The pairs' mean residual (the paper's D_X, D_Y) and any lever arm left in them."""
    fitted = transform_from_dict(fit)
    heading = {r.path.name: r.meta.flight_yaw_deg for r in table.records}
    where = {
        str(n): (float(a), float(b)) for n, a, b in zip(pairs.name, pairs.lat_deg, pairs.lon_deg, strict=True)
    }
    pts = [
        pt
        for pt in fit["report"]["points"]
        if pt["status"] == "control" and heading.get(pt["name"]) is not None
    ]
    if not pts or not isinstance(fitted, PlaneAnomalyTransform):
        return {}
    residuals = np.array([[pt["dX_m"], pt["dY_m"], pt["dZ_m"]] for pt in pts])
    lat = np.array([where[pt["name"]][0] for pt in pts])
    lon = np.array([where[pt["name"]][1] for pt in pts])
    azimuth = fitted.local_azimuth_deg(np.array([heading[pt["name"]] for pt in pts]), lat, lon)
    lever = lever_arm_residual(residuals, azimuth)

    def clean(v: np.ndarray) -> list[float | None]:
        return [None if not np.isfinite(x) else float(x) for x in v]

    return {
        "mean_residual_m": clean(lever.mean_offset_m),
        "uncorrected_lever_arm_body_m": clean(lever.body_m),
        "uncorrected_lever_arm_std_m": clean(lever.std_m),
    }


def _write_cloud(points: np.ndarray, colours: np.ndarray, path: Path) -> None:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if len(colours):
        cloud.colors = o3d.utility.Vector3dVector(np.asarray(colours, dtype=np.float64) / 255.0)
    o3d.io.write_point_cloud(str(path), cloud, write_ascii=False)
