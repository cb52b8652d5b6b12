"""Flows ``thermal-detect`` (one flight's seepage anomalies) and ``seepage-trend`` (across epochs).

thermal-detect: thermal images, each paired with its wide capture (its metadata) + the
fitted transform + the surface model → one thermal-detect task per image (its regions on
the dam; cached by content; run in threads or on Dask workers) → the regions fused into
anomalies → the files of :class:`damwatch.dataset.ThermalOutputs`::

    anomalies.csv, anomalies.geojson   one row / feature per anomaly (alarm|unconfirmed|excluded|outside)
    regions.csv                        every cold region of every image, before fusion
    thermal.json                       counts, per image figures and radiometric parameters,
                                       what could not be read or posed
    TABLES/seepage                     the parquet table (by dam and epoch)

seepage-trend: every epoch's ``seepage`` table → :mod:`damwatch.trend` → the files of
:class:`damwatch.dataset.TrendOutputs` and its figures.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from prefect import flow, unmapped

from damwatch import store
from damwatch.damconfig import DamConfig, load_dam_config
from damwatch.dataset import EpochData, ThermalOutputs, TrendOutputs
from damwatch.errors import ConfigError
from damwatch.ingest.dji import list_dji_images
from damwatch.params import IngestParams, LocaliseParams, Params, ThermalParams
from damwatch.thermal.fuse import ImageSeepage, fuse_flight
from damwatch.thermal.outputs import save_anomalies, save_summary
from damwatch.thermal.place import Zones
from damwatch.thermal.read import dji_sdk_in_use, list_thermal_images
from damwatch.thermal.summary import ThermalSummary
from damwatch.transform.io import read_transform
from damwatch.trend.outputs import save_summary as save_trend_summary
from damwatch.trend.outputs import save_trend
from damwatch.trend.summary import TrendSummary
from flows.runners import Gathered, gather, task_runner
from tasks.localise import save_table_task
from tasks.surface import surface_model
from tasks.thermal import thermal_image_task, thermal_producer

__all__ = ["seepage_trend", "thermal_detect_flow"]


@flow(name="thermal-images", persist_result=False)
def _thermal_images(
    thermal: list[Path],
    wide: list[Path | None],
    transform_json: Path,
    surface: Path,
    dam: DamConfig,
    ingest: IngestParams,
    localise: LocaliseParams,
    params: ThermalParams,
    dji_sdk: dict[str, Any],
) -> Gathered:
    """One ``thermal-detect`` task per image, run by the flow's task runner (threads, or Dask)."""
    same = (transform_json, surface, dam, ingest, localise, params, dji_sdk)
    return gather(thermal_image_task.map(thermal, wide, *(unmapped(a) for a in same)), "thermal")


@flow(name="thermal-detect", persist_result=False)
def thermal_detect_flow(
    epoch: Path,
    dam_config: Path,
    transform_json: Path,
    out: Path,
    params: Params | None = None,
    surface: Path | None = None,
    tables: Path | None = None,
    dask: str | None = None,
) -> ThermalSummary:
    """Find one flight's potential seepage and place it on the dam.

    Parameters
    ----------
    epoch
        The epoch folder (``thermal/`` and ``rgb/`` inside).
    dam_config
        ``dam.yaml``: its name, footprint and exclusion zones.
    transform_json
        The fitted transform (``transform.json`` of the sfm flow).
    out
        Output folder.
    params
        Every section (defaults when ``None``).
    surface
        Surface model (a laser scan, an SfM cloud or a mesh); ``EPOCH/scan/scan.ply``
        where it exists.
    tables
        Parquet tables root (``out/tables`` by default).
    dask
        Where the per-image tasks run (:func:`flows.runners.task_runner`).

    Raises
    ------
    ConfigError
        Without thermal images or a surface model.
    """
    t0 = time.perf_counter()
    p = params or Params()
    cfg = load_dam_config(dam_config)
    flight = EpochData(epoch)
    surface = _surface_of(flight, surface)
    outputs = ThermalOutputs(out)
    _, _, transform_doc = read_transform(transform_json)  # a bad transform or surface fails here, once
    surface_model(
        surface, cell_m=p.localise.surface_cell_m, fill_distance_m=p.localise.surface_fill_distance_m
    )
    thermal = list_thermal_images(flight.thermal)
    wide = {EpochData.wide_capture(f): f for f in list_dji_images(flight.images())[0]}
    pairs = [wide.get(EpochData.thermal_capture(f)) for f in thermal]
    run_images = _thermal_images.with_options(task_runner=task_runner(dask))
    sdk = dji_sdk_in_use(p.thermal)
    found = run_images(thermal, pairs, transform_json, surface, cfg, p.ingest, p.localise, p.thermal, sdk)
    seen = [ImageSeepage.from_record(doc) for doc in found.results if "figures" in doc]
    fused = fuse_flight(seen, p.thermal, Zones.from_config(cfg))
    anomalies = save_anomalies(outputs, fused, flight.id)
    producer = thermal_producer(transform_doc, p.thermal, surface)
    crs, tables = str(transform_doc["crs"]["srs"]), tables or outputs.tables
    save_table_task(anomalies, tables, "seepage", dam=cfg.name, epoch=flight.id, crs=crs, producer=producer)
    summary = ThermalSummary.of_flight(
        found.results, fused, epoch=flight.id, transform=str(transform_json), surface=str(surface),
        dji_sdk=sdk, cached=found.cached, task_runner=dask or "threads", provenance=p.provenance(),
        seconds=round(time.perf_counter() - t0, 2),
    )  # fmt: skip
    save_summary(outputs, summary)
    return summary


def _surface_of(flight: EpochData, surface: Path | None) -> Path:
    """The surface model to place the cold areas on: ``surface``, else the flight's scan.

    Raises
    ------
    ConfigError
        The flight has no thermal images, or there is no surface model.
    """
    if not flight.thermal.is_dir():
        raise ConfigError(
            f"{flight.path}: no thermal/ folder; put the flight's radiometric images in {flight.thermal}"
        )
    found = surface if surface is not None else flight.scan_if_any()
    if found is None:
        raise ConfigError(
            f"{flight.path}: no surface model to place the cold areas on; give --surface (a laser scan, "
            f"the SfM cloud or a mesh) or put a scan at {flight.scan_ply}"
        )
    return found


@flow(name="seepage-trend", persist_result=False)
def seepage_trend(dam_config: Path, tables: Path, out: Path, params: Params | None = None) -> TrendSummary:
    """Read every epoch's ``seepage`` table of the dam; write the trend table, summary and plots.

    Parameters
    ----------
    dam_config
        ``dam.yaml`` (its name selects the tables' partition; its footprint bounds the plan view).
    tables
        Parquet tables root.
    out
        Output folder (:class:`damwatch.dataset.TrendOutputs`).
    params
        Every section (defaults when ``None``).
    """
    from damwatch.trend.plots import plot_trend
    from damwatch.trend.series import trend_of

    t0 = time.perf_counter()
    p = params or Params()
    cfg = load_dam_config(dam_config)
    rows = store.read(tables, "seepage", dam=cfg.name, newest_only=True)
    if rows.empty:
        raise ConfigError(
            f"{tables}: no seepage table for dam '{cfg.name}'; "
            "run `damwatch thermal detect` on its epochs first"
        )
    outputs = TrendOutputs(out)
    trend = trend_of(rows, p.trend)
    save_trend(outputs, trend)
    figures = plot_trend(trend, cfg, outputs)
    summary = TrendSummary.of_trend(
        trend, dam=cfg.name, figures=[str(f) for f in figures], provenance=p.provenance(),
        seconds=round(time.perf_counter() - t0, 2),
    )  # fmt: skip
    save_trend_summary(outputs, summary)
    return summary
