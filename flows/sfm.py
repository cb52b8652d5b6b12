"""Flow ``sfm``: an epoch's images → registered reconstruction → UAV- and GCP-based transforms.

ingest (metadata) → sfm (pycolmap, cached by the images' contents, the params and the
code) → georeference (GCP observations, triangulation, similarity, control pairs) →
transform (both fits, cached) → the files of :class:`damwatch.dataset.SfmOutputs`.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from prefect import flow

from damwatch.atomic import write_json_atomic
from damwatch.clouds.io import write_cloud
from damwatch.damconfig import DamConfig, load_dam_config
from damwatch.dataset import EpochData, SfmOutputs
from damwatch.detect.boards import write_board_sightings
from damwatch.errors import DamwatchError
from damwatch.ingest.cameras import CameraTable, write_cameras_csv
from damwatch.params import Params
from damwatch.projection import Projection
from damwatch.sfm.gcps import GcpObservation, GroundControl, read_gcp_table
from damwatch.sfm.georef import Georeference
from damwatch.sfm.observations import gcp_observations, marker_names, unused_gcp_files
from damwatch.sfm.outputs import has_model, save_model
from damwatch.sfm.pairs import systematic_offset
from damwatch.sfm.summary import SfmSummary
from damwatch.transform import gcp_only_params
from damwatch.transform.pairs import write_pairs_csv
from tasks.georeference import georeference_task
from tasks.sfm import ingest_task, sfm_task
from tasks.transform import fit_transform_task, save_residuals_task, save_transform_task

__all__ = ["sfm_flow"]

NO_GCPS = "no GCPs: the reconstruction is aligned to the GNSS positions only; no transform fitted"


@flow(name="sfm", persist_result=False)
def sfm_flow(
    epoch: Path,
    dam_config: Path,
    out: Path,
    params: Params | None = None,
    gcps: Path | None = None,
    tables: Path | None = None,
    cache_root: Path | None = None,
    use_gcps: bool = True,
) -> SfmSummary:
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
    """
    t0 = time.perf_counter()
    p = params or Params()
    cfg = load_dam_config(dam_config)
    flight = EpochData(epoch)
    images = flight.images()
    o = SfmOutputs(out)
    out.mkdir(parents=True, exist_ok=True)
    every = ingest_task(images)
    write_cameras_csv(every, o.cameras)
    table = every.for_mapping()  # the zoom camera's laser shots are not mapped
    if not table.records:
        raise DamwatchError(f"{images}: no readable DJI wide-camera image with GPS")
    lon = float(np.mean([r.meta.lon_deg for r in table.records if r.meta.lon_deg is not None]))
    projection = Projection.from_spec(cfg.projection_spec, lon_hint_deg=lon)
    sfm, sfm_cached = _reconstruct(images, cfg.projection_spec, p, cache_root or o.cache)
    save_model(o, Path(sfm["workdir"]))
    gcp_file = (gcps or cfg.gcp_file) if use_gcps else None
    control = read_gcp_table(gcp_file) if gcp_file is not None else []
    observations = _observations(flight, table, gcp_file, control, p)
    notes = unused_gcp_files(flight, p.sfm.registration.observations, gcp_file=gcp_file, use_gcps=use_gcps)
    write_board_sightings(((b.gcp, b.image, b.u_px, b.v_px) for b in observations), o.gcp_boards)
    geo = georeference_task(Path(sfm["workdir"]), table, projection, control, observations, p.ingest, p.sfm)
    doc = (
        geo.to_dict(prior_offset_m=np.asarray(sfm["offset_m"])) | p.provenance() | {"unused_gcp_files": notes}
    )
    summary = SfmSummary(
        epoch=flight.id, registration=str(o.registration), images=len(table.records) + len(table.skipped),
        registered=len(geo.model.views), zoom_images=len(every.zoom), sfm_cached=sfm_cached,
        skipped=tuple(s.reason for s in table.skipped), notes=tuple(notes),
        prior_warning=geo.prior_check.warning if geo.prior_check is not None else None,
    )  # fmt: skip
    if geo.registration is None:
        doc["note"] = NO_GCPS
        summary = replace(summary, notes=(*notes, NO_GCPS))
    else:
        write_pairs_csv(geo.camera_pairs, o.control_pairs)
        write_pairs_csv(geo.gcp_pairs, o.gcp_pairs)
        write_cloud(geo.model.points_m, geo.model.colours, o.cloud)
        summary = _fit_transforms(summary, o, cfg, p, tables or o.tables, geo, table, doc)
    summary = replace(summary, seconds=round(time.perf_counter() - t0, 2))
    write_json_atomic(doc | {"seconds": summary.seconds}, o.registration)
    return summary


def _reconstruct(
    images: Path, projection_spec: Any, p: Params, cache_root: Path
) -> tuple[dict[str, Any], bool]:
    """The sfm task's result (its work folder and prior offset), and whether it came from
    the cache; a cached result whose folder is gone is reconstructed again."""
    state = sfm_task(images, projection_spec, p.ingest, p.sfm, str(cache_root), return_state=True)
    sfm: dict[str, Any] = state.result()
    if has_model(Path(sfm["workdir"])):
        return sfm, state.name == "Cached"
    again = sfm_task.with_options(refresh_cache=True)(
        images, projection_spec, p.ingest, p.sfm, str(cache_root)
    )
    return again, False


def _observations(
    flight: EpochData, table: CameraTable, gcp_file: Path | None, control: list[GroundControl], p: Params
) -> list[GcpObservation]:
    """Where the GCPs are seen in the images (none without a GCP file)."""
    if not control or gcp_file is None:
        return []
    reg = p.sfm.registration
    return gcp_observations(
        reg.observations, flight, table, marker_names(gcp_file, control),
        pixel_origin=reg.odm_pixel_origin, max_distance_m=reg.max_gcp_distance_m,
    )  # fmt: skip


def _fit_transforms(
    summary: SfmSummary,
    o: SfmOutputs,
    cfg: DamConfig,
    p: Params,
    tables: Path,
    geo: Georeference,
    table: CameraTable,
    doc: dict[str, Any],
) -> SfmSummary:
    """Fit the UAV-based transform and the GCP-only baseline; save both with their residual
    rows; note the systematic offset (and why the baseline is missing, if it is) in ``doc``."""
    uav_state = fit_transform_task(o.control_pairs, cfg.projection_spec, p.transform, return_state=True)
    uav: dict[str, Any] = uav_state.result()
    save_transform_task(uav, o.transform, p.source)
    save_residuals_task(uav, tables, cfg.name, summary.epoch)
    summary = replace(summary, transform=str(o.transform), transform_cached=uav_state.name == "Cached")
    headings = {r.path.name: r.meta.flight_yaw_deg for r in table.records}
    doc["systematic_offset"] = systematic_offset(uav, headings, geo.camera_pairs)
    if not len(geo.gcp_pairs):
        return summary
    try:
        gcp_fit: dict[str, Any] = fit_transform_task(
            o.gcp_pairs, cfg.projection_spec, gcp_only_params(p.transform)
        )
    except DamwatchError as exc:  # the GCP-only fit is a baseline: say why it is missing
        doc["gcp_fit_problem"] = str(exc)
        return summary
    save_transform_task(gcp_fit, o.transform_gcp, p.source)
    save_residuals_task(gcp_fit, tables, cfg.name, f"{summary.epoch}.gcp")
    return replace(summary, transform_gcp=str(o.transform_gcp))
