"""Flow ``compare``: a cloud against a laser scan (before/after the transformation), or the
surface change between two epochs → ``OUT/compare.json``, figures, coloured PLY, rows.

* ``compare_flow`` with ``cloud``: that cloud against the scan.
* ``compare_flow`` with ``sfm`` (an sfm flow's output folder): ``before`` — the
  reconstruction registered by GNSS only, into the dam frame by the fitted transformation
  (:mod:`damwatch.compare.georef`); ``after`` — the GCP-registered ``cloud_local.ply``;
  the top-level distances are the ``after`` ones.
* ``change_flow``: M3C2 from the first epoch's cloud to the second's, with the significant areas.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from prefect import flow

from damwatch.clouds.io import write_cloud
from damwatch.compare.georef import gnss_cloud
from damwatch.compare.outputs import save_summary
from damwatch.compare.summary import ChangeSummary, CompareSummary, ScanComparison
from damwatch.damconfig import DamConfig, load_dam_config
from damwatch.dataset import CompareOutputs, EpochData, SfmOutputs
from damwatch.errors import DamwatchError
from damwatch.params import CompareParams, Params
from tasks.compare import (
    change_task,
    cloud_compare_task,
    compare_producer,
    compare_rows,
    save_compare_rows_task,
)

__all__ = ["change_flow", "compare_flow"]

GNSS_NOTE = (
    "the SfM reconstruction aligned to the images' GNSS positions only (no GCP), taken from its "
    "Gauss-Krueger/ellipsoidal frame into the dam frame by the fitted transformation (transform.json)"
)
GCP_NOTE = "the SfM cloud after the GCP registration into the dam frame (cloud_local.ply)"
PROJECTION_NOTE = (
    "the GNSS-only cloud through the projection alone (E, N, ellipsoidal h) is not in "
    "the dam frame; its centroid's distance from the scan's, which no comparison can bridge"
)


def _areas(
    cfg: DamConfig | None, cp: CompareParams
) -> tuple[list[tuple[float, float]] | None, dict[str, Any]]:
    """The crop polygon (the footprint grown by ``crop_margin_m``) and the dam's regions."""
    if cfg is None:
        return None, {}
    footprint = cfg.footprint_polygon() if cp.crop else None
    if cp.crop and footprint is None:
        raise DamwatchError(
            "dam.yaml has neither a footprint nor fence zones to crop to; add a footprint or use --no-crop"
        )
    return _crop_area(footprint, cp.crop_margin_m), dict(cfg.regions.polygons())


def _crop_area(
    footprint: list[tuple[float, float]] | None, margin_m: float
) -> list[tuple[float, float]] | None:
    """The footprint grown by ``margin_m`` (the ground just around the dam: ``surroundings``)."""
    if footprint is None or margin_m <= 0:
        return footprint
    from shapely import Polygon

    grown = Polygon(footprint).buffer(margin_m, join_style="mitre")
    return [(float(x), float(y)) for x, y in list(grown.exterior.coords)[:-1]]


@flow(name="compare", persist_result=False)
def compare_flow(
    scan: Path,
    out: Path,
    dam_config: Path | None = None,
    cloud: Path | None = None,
    sfm: Path | None = None,
    params: Params | None = None,
    crop: bool = True,
    epoch: str | None = None,
    tables: Path | None = None,
) -> CompareSummary:
    """A cloud (or an sfm run's before/after clouds) against a laser scan.

    Parameters
    ----------
    scan
        The laser scan (the reference), dam frame.
    out
        Output folder (:class:`damwatch.dataset.CompareOutputs`).
    dam_config
        ``dam.yaml``: the footprint to crop to, the regions, the dam's name.
    cloud
        A cloud to compare, dam frame (give this or ``sfm``).
    sfm
        An sfm flow's output folder: its GNSS-only cloud (``before``) and its registered
        cloud (``after``).
    params
        Every section (defaults when ``None``); ``params.compare`` is used.
    crop
        Crop to the footprint (``False``: whole clouds).
    epoch
        Epoch id of the rows (default: the scan's epoch folder's name).
    tables
        Parquet tables root (``out/tables`` by default).
    """
    if (cloud is None) == (sfm is None):
        raise DamwatchError(
            "give either a cloud (--cloud) or an sfm run's folder (--sfm), not both or neither"
        )
    t0 = time.perf_counter()
    p = params or Params()
    cp: CompareParams = p.compare.model_copy(update={"crop": crop})
    cfg = load_dam_config(dam_config) if dam_config is not None else None
    footprint, regions = _areas(cfg, cp)
    o = CompareOutputs(out)
    out.mkdir(parents=True, exist_ok=True)
    if cloud is not None:
        runs, projection_only = [_against_scan(cloud, scan, cp, footprint, regions, out, "cloud")], None
    else:
        assert sfm is not None
        runs, projection_only = _before_after(SfmOutputs(sfm), scan, cp, footprint, regions, o)
    summary = CompareSummary(
        scan=str(scan), settings=cp.model_dump(mode="json"), footprint=_tuple(footprint),
        regions=tuple(sorted(regions)), comparisons=tuple(runs), projection_only=projection_only,
        provenance=p.provenance(), seconds=round(time.perf_counter() - t0, 2),
    )  # fmt: skip
    save_summary(o, summary)
    producer, dam = compare_producer(summary.to_json()), cfg.name if cfg is not None else "unnamed"
    for run in runs:
        save_compare_rows_task(
            compare_rows(run.to_json(), run.label),
            tables or o.tables,
            dam,
            epoch or _epoch_of(scan),
            producer,
        )
    return summary


@flow(name="compare-epochs", persist_result=False)
def change_flow(
    first: Path,
    second: Path,
    out: Path,
    dam_config: Path | None = None,
    params: Params | None = None,
    crop: bool = True,
    epochs: tuple[str, str] | None = None,
    tables: Path | None = None,
) -> ChangeSummary:
    """The surface change from one epoch's cloud to another's (M3C2, significant areas).

    Parameters
    ----------
    first, second
        The two epochs' clouds, dam frame (the twin's scans, or sfm clouds).
    out, dam_config, params, crop, tables
        As for :func:`compare_flow`.
    epochs
        The two epoch ids (default: each cloud's epoch folder's name); the rows go to the second.
    """
    t0 = time.perf_counter()
    p = params or Params()
    cp: CompareParams = p.compare.model_copy(update={"crop": crop})
    cfg = load_dam_config(dam_config) if dam_config is not None else None
    footprint, regions = _areas(cfg, cp)
    o = CompareOutputs(out)
    out.mkdir(parents=True, exist_ok=True)
    e1, e2 = epochs or (_epoch_of(first), _epoch_of(second))
    change = change_task(first, second, cp, footprint, regions, out, f"{e1} → {e2}")
    summary = ChangeSummary.from_json(
        {"damwatch_compare": 1, "epochs": [e1, e2], "settings": cp.model_dump(mode="json"),
         "footprint": footprint, "regions": sorted(regions), **change, **p.provenance(),
         "seconds": round(time.perf_counter() - t0, 2)}
    )  # fmt: skip
    save_summary(o, summary)
    rows = compare_rows(change, "change", reference_epoch=e1)
    save_compare_rows_task(
        rows,
        tables or o.tables,
        cfg.name if cfg is not None else "unnamed",
        e2,
        compare_producer(summary.to_json()),
    )
    return summary


def _against_scan(
    cloud: Path,
    scan: Path,
    cp: CompareParams,
    footprint: list[tuple[float, float]] | None,
    regions: dict[str, list[tuple[float, float]]],
    out: Path,
    label: str,
    definition: str | None = None,
) -> ScanComparison:
    """One cloud compared with the scan by the compare task."""
    doc = cloud_compare_task(cloud, scan, cp, footprint, regions, out, label)
    return ScanComparison.from_json(label, doc | {"definition": definition})


def _before_after(
    s: SfmOutputs,
    scan: Path,
    cp: CompareParams,
    footprint: list[tuple[float, float]] | None,
    regions: dict[str, list[tuple[float, float]]],
    o: CompareOutputs,
) -> tuple[list[ScanComparison], dict[str, Any]]:
    """An sfm run's GNSS-only cloud (``before``, written to ``o.gnss_cloud``) and its registered
    one (``after``) against the scan, and how far the projection alone leaves the first.

    Raises
    ------
    DamwatchError
        The run's reconstruction, transform or registered cloud is missing.
    """
    for needed in (s.sfm, s.transform, s.cloud):
        if not needed.exists():
            raise DamwatchError(
                f"{needed}: not there; give the output folder of a finished sfm run (with GCPs)"
            )
    g = gnss_cloud(s.sfm, s.transform)
    write_cloud(g.local_m, g.colours, o.gnss_cloud)
    runs = [
        _against_scan(o.gnss_cloud, scan, cp, footprint, regions, o.path, "before", GNSS_NOTE),
        _against_scan(s.cloud, scan, cp, footprint, regions, o.path, "after", GCP_NOTE),
    ]
    offset = np.linalg.norm(g.projected_m.mean(axis=0) - _centroid(scan, cp))
    return runs, {"note": PROJECTION_NOTE, "centroid_offset_m": float(offset)}


def _tuple(footprint: list[tuple[float, float]] | None) -> tuple[tuple[float, float], ...] | None:
    return None if footprint is None else tuple(footprint)


def _epoch_of(path: Path) -> str:
    """The epoch id of a cloud inside a flight folder (else the file's stem)."""
    flight = EpochData.containing(path)
    return flight.id if flight is not None else Path(path).stem


def _centroid(path: Path, cp: CompareParams) -> Any:
    from damwatch.clouds.io import read_points

    return read_points(path, voxel_m=cp.voxel_m).mean(axis=0)
