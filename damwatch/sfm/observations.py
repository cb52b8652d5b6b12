"""The GCPs' image observations, from the source ``sfm.registration.observations`` names.

``detect`` finds the coded targets in the images themselves; ``odm`` reads the epoch's
``gcp_list.txt``; ``metashape`` its ``markers.csv``. Pixels come back in the corner
convention whichever the source.
"""

from __future__ import annotations

import csv
from pathlib import Path

from damwatch.dataset import EpochData
from damwatch.errors import InputFileError
from damwatch.ingest.cameras import CameraTable
from damwatch.sfm.gcps import (
    GcpObservation,
    GroundControl,
    detect_in_folder,
    read_metashape_markers,
    read_odm_gcp_list,
)

__all__ = ["gcp_observations", "marker_names", "unused_gcp_files"]


def marker_names(gcp_file: Path, control: list[GroundControl]) -> dict[int, str]:
    """ArUco id → GCP name: the ``marker_id`` column of the GCP file, else the row order.

    Raises
    ------
    InputFileError
        If a ``marker_id`` is not a whole number.
    """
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
    epoch: EpochData,
    table: CameraTable,
    names: dict[int, str],
    *,
    pixel_origin: str,
    max_distance_m: float,
) -> list[GcpObservation]:
    """The GCPs' observations in one epoch's images.

    Parameters
    ----------
    source
        ``detect``, ``odm`` or ``metashape``.
    epoch
        The flight.
    table
        Its cameras (image sizes and GNSS positions check an ODM file's pixels and CRS).
    names
        ArUco id → GCP name (:func:`marker_names`), for ``detect``.
    pixel_origin
        The ODM file's pixel origin: ``corner`` or ``pixel_center``.
    max_distance_m
        An ODM GCP farther than this from the flight means a wrong CRS or zone.
    """
    if source == "detect":
        found, _ = detect_in_folder(sorted(epoch.images().glob("*")), names=names)
        return found
    if source == "odm":
        sizes = {r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in table.records}
        positions = {
            r.path.name: (float(r.meta.lat_deg), float(r.meta.lon_deg))
            for r in table.records
            if r.meta.lat_deg is not None and r.meta.lon_deg is not None
        }
        odm = read_odm_gcp_list(
            epoch.gcp_list,
            image_sizes=sizes,
            image_positions=positions,
            pixel_origin="corner" if pixel_origin == "corner" else "pixel_center",
            max_distance_m=max_distance_m,
        )
        return [row.observation for row in odm.rows]
    return read_metashape_markers(epoch.metashape_markers)


_SOURCES = {
    "detect": "the coded targets found in the images",
    "odm": "ODM's gcp_list.txt",
    "metashape": "Metashape's markers.csv",
}


def unused_gcp_files(epoch: EpochData, source: str, *, gcp_file: Path | None, use_gcps: bool) -> list[str]:
    """One line for each GCP file in the flight's folder that a run leaves out, and why:
    a surveyor who put ODM's ``gcp_list.txt`` (or Metashape's ``markers.csv``) there
    expects it to be used, and must be told when it is not.

    Parameters
    ----------
    epoch
        The flight.
    source
        ``sfm.registration.observations``: ``detect``, ``odm`` or ``metashape``.
    gcp_file
        The GCPs' coordinates file in use (``dam.yaml``'s ``gcp_file`` or ``--gcps``).
    use_gcps
        ``False`` under ``--no-gcps``.
    """
    lines = []
    for path, wanted, what in (
        (epoch.gcp_list, "odm", "ODM's GCP list"),
        (epoch.metashape_markers, "metashape", "Metashape's marker projections"),
    ):
        if not path.is_file():
            continue
        if not use_gcps:
            why = "--no-gcps was given"
        elif gcp_file is None:
            why = (
                "no GCP coordinates file is named (gcp_file in dam.yaml, or --gcps: name,X,Y,Z[,lat,lon,h]); "
                f"with one, set sfm.registration.observations: {wanted} to take the image positions from it"
            )
        elif source != wanted:
            why = (
                f"sfm.registration.observations is {source!r} ({_SOURCES.get(source, source)}); "
                f"set it to {wanted} to take the GCPs' image positions from this file"
            )
        else:
            continue
        lines.append(f"{path} ({what}) was found but not used: {why}")
    return lines
