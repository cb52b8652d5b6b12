"""Parquet tables of every epoch's results, partitioned by dam and epoch.

Layout: ``ROOT/<table>/dam=<dam>/epoch=<epoch>/part-<producer>.parquet``. Each part
is written whole — to a temporary file in the same folder, fsynced, then renamed with
``os.replace`` — so a reader never sees half a file. The producer id (the hash of the
transform or model that made the rows) names the part, so running the same producer
again replaces its rows instead of doubling them, and different producers sit side by
side. Every file carries its table's explicit pyarrow schema, whose metadata names the
table and its ``schema_version``. DuckDB and pandas read the folders directly.

Each append also sets the modification time of the dam's folder, just before the part is
renamed into place and again after: a reader that keeps a snapshot of the table
(:mod:`damwatch.query`) finds a dam unchanged by one look at its folder instead of one
per epoch. A writer killed at any moment leaves the old part or the new one, never half
of one; what it leaves besides is a hidden temporary file (``.part-….tmp``), which no
reader reads.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from damwatch.atomic import atomic_file, remove_stale_temporaries
from damwatch.errors import StoreError

__all__ = ["TABLES", "TableSchema", "append", "check_schema_version", "part_files", "read"]

_SAFE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}$")

# Columns every table starts with: which dam and epoch, in which frame, made by what.
_KEY_FIELDS = [
    pa.field("dam", pa.string(), nullable=False),
    pa.field("epoch", pa.string(), nullable=False),
    pa.field("crs", pa.string(), nullable=False),
    pa.field("frame", pa.string(), nullable=False),
    pa.field("producer", pa.string(), nullable=False),
]


@dataclass(frozen=True)
class TableSchema:
    """A named table: its version and its columns after the key columns."""

    name: str
    version: int
    fields: tuple[pa.Field, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the table's own columns, in order (after the key columns)."""
        return tuple(f.name for f in self.fields)

    @property
    def arrow(self) -> pa.Schema:
        """The full pyarrow schema with metadata."""
        return pa.schema(
            [*_KEY_FIELDS, *self.fields],
            metadata={"table": self.name, "schema_version": str(self.version)},
        )


def _f64(*names: str) -> list[pa.Field]:
    return [pa.field(n, pa.float64()) for n in names]


def _str(*names: str) -> list[pa.Field]:
    return [pa.field(n, pa.string(), nullable=False) for n in names]


TABLES: dict[str, TableSchema] = {
    t.name: t
    for t in [
        TableSchema(
            "transform_residuals",
            1,
            (
                pa.field("model", pa.string(), nullable=False),
                pa.field("name", pa.string(), nullable=False),
                pa.field("role", pa.string(), nullable=False),
                pa.field("status", pa.string(), nullable=False),
                *_f64(
                    "dX_m",
                    "dY_m",
                    "dZ_m",
                    "planar_m",
                    "d3_m",
                    "loo_dX_m",
                    "loo_dY_m",
                    "loo_dZ_m",
                    "loo_planar_m",
                ),
            ),
        ),
        TableSchema(
            "targets",
            1,
            (
                pa.field("time", pa.timestamp("ns"), nullable=True),
                *_str("image", "target_id", "kind", "method"),
                *_f64("X", "Y", "Z", "cov_xx", "cov_xy", "cov_yy", "cov_zz", "cov_xz", "cov_yz"),
                *_f64("ellipse_major_m", "ellipse_minor_m", "ellipse_azimuth_deg"),
                *_f64("X_center", "Y_center", "Z_center", "u_px", "v_px", "score", "range_m"),
                *_f64("camera_X", "camera_Y", "camera_Z"),
            ),
        ),
        TableSchema(
            "alerts",
            1,
            (
                pa.field("time", pa.timestamp("ns"), nullable=True),
                *_str("image", "target_id", "kind", "method", "zone", "rule", "status"),
                *_f64("X", "Y", "Z", "ellipse_major_m", "ellipse_minor_m", "ellipse_azimuth_deg"),
            ),
        ),
        TableSchema(
            "dwell",
            1,
            (
                *_str("place_id"),
                *_f64("X", "Y", "Z", "radius_m"),
                *(
                    pa.field(n, pa.int64(), nullable=False)
                    for n in ("n_observations", "n_images", "n_epochs")
                ),
                *_str("epochs"),
                pa.field("first_time", pa.timestamp("ns"), nullable=True),
                pa.field("last_time", pa.timestamp("ns"), nullable=True),
                *_f64("duration_s"),
                pa.field("zone", pa.string(), nullable=True),
                pa.field("rule", pa.string(), nullable=True),
            ),
        ),
        TableSchema(
            "surface_compare",
            1,
            (
                *_str("stage", "reference_epoch", "distance", "region"),
                pa.field("n_points", pa.int64(), nullable=False),
                *_f64("mean_m", "median_m", "rms_m", "std_m", "p95_m"),
                *_f64("within_5cm", "within_10cm", "within_20cm", "median_lod_m", "share_significant"),
            ),
        ),
        TableSchema(
            "detections",
            1,
            (
                *_str("image", "class_name"),
                pa.field("class_id", pa.int64(), nullable=False),
                *_f64("x0_px", "y0_px", "x1_px", "y1_px", "score"),
                pa.field("width_px", pa.int64(), nullable=False),
                pa.field("height_px", pa.int64(), nullable=False),
                *_str("model"),
            ),
        ),
        TableSchema(
            "seepage",
            2,  # 2: status "unconfirmed" and the column "covering"
            (
                *_str("id", "status", "zone", "images", "outline_wkt"),
                *_f64("X", "Y", "Z", "area_m2", "dt_mean_k", "dt_min_k", "score"),
                pa.field("views", pa.int64(), nullable=False),
                pa.field("covering", pa.int64(), nullable=False),
                *_f64("spread_xy_m", "spread_area_m2", "spread_dt_k"),
            ),
        ),
    ]
}
"""Every table damwatch writes, by name."""


def _check_name(kind: str, value: str) -> str:
    if not _SAFE.match(value) or ".." in value:
        raise StoreError(
            f"{kind} '{value}' cannot name a table partition: use letters, digits, '_', '-', '.'"
        )
    return value


def _schema(table: str) -> TableSchema:
    try:
        return TABLES[table]
    except KeyError:
        raise StoreError(f"unknown table '{table}'; known: {', '.join(sorted(TABLES))}") from None


def append(
    root: str | Path,
    table: str,
    rows: pd.DataFrame,
    *,
    dam: str,
    epoch: str,
    crs: str,
    frame: str,
    producer: str,
) -> Path:
    """Write rows of one dam, epoch and producer atomically.

    Parameters
    ----------
    root
        The tables folder (``data/tables``).
    table
        A key of :data:`TABLES`.
    rows
        The table's own columns (without the key columns), one row per record.
    dam, epoch, crs, frame, producer
        Key columns: dam name, epoch id, CRS of the coordinates (``EPSG:4544`` or the
        local system's name), frame (``local``, ``projected``, ``geodetic``), and the
        hash of what produced the rows.

    Returns
    -------
    Path
        The part file written.

    Raises
    ------
    StoreError
        If a column is missing or extra, a value does not fit its type, or a name is
        unsafe.
    """
    schema = _schema(table)
    _check_name("dam", dam)
    _check_name("epoch", epoch)
    _check_name("producer", producer)
    own = [f.name for f in schema.fields]
    missing = [c for c in own if c not in rows.columns]
    extra = [c for c in rows.columns if c not in own]
    if missing or extra:
        raise StoreError(f"table '{table}': missing columns {missing}, unexpected columns {extra}")
    frame_df = rows[own].copy()
    for key, value in (
        ("dam", dam),
        ("epoch", epoch),
        ("crs", crs),
        ("frame", frame),
        ("producer", producer),
    ):
        frame_df.insert(0, key, value)
    try:
        arrow = pa.Table.from_pandas(frame_df, schema=schema.arrow, preserve_index=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError) as exc:
        raise StoreError(f"table '{table}': rows do not fit the schema: {exc}") from None
    target = Path(root) / table / f"dam={dam}" / f"epoch={epoch}" / f"part-{producer}.parquet"
    if target.parent.parent.is_dir():  # what a killed writer left in this dam's epochs
        for folder in target.parent.parent.iterdir():
            if folder.is_dir() and folder != target.parent:  # atomic_file sweeps its own folder
                remove_stale_temporaries(folder)
    with atomic_file(target) as fh:  # creates the partition folder
        pq.write_table(arrow, fh)
        os.utime(target.parent.parent)  # before the rename, and after it:
    os.utime(target.parent.parent)  # the dam's folder changed (damwatch.query's snapshots)
    return target


def read(
    root: str | Path,
    table: str,
    *,
    dam: str | None = None,
    epoch: str | None = None,
    newest_only: bool = False,
) -> pd.DataFrame:
    """Read a table, optionally one dam and/or one epoch, as a DataFrame.

    Parameters
    ----------
    newest_only
        Of each dam and epoch, only the part written last (by file time): the latest
        producer's rows, where an epoch was processed again with another transform or
        model.

    Raises
    ------
    StoreError
        If a part file's schema version differs from this damwatch's.
    """
    schema = _schema(table)
    parts = part_files(root, table, dam=dam, epoch=epoch)
    if newest_only:
        newest: dict[Path, Path] = {}
        for part in parts:
            kept = newest.get(part.parent)
            if kept is None or part.stat().st_mtime_ns > kept.stat().st_mtime_ns:
                newest[part.parent] = part
        parts = sorted(newest.values())
    if not parts:
        empty: pd.DataFrame = schema.arrow.empty_table().to_pandas()
        return empty
    tables = []
    for p in parts:
        t = pq.read_table(p)
        check_schema_version(p, t.schema, table)
        tables.append(t)
    out: pd.DataFrame = pa.concat_tables(tables).to_pandas()
    return out


def part_files(
    root: str | Path, table: str, *, dam: str | None = None, epoch: str | None = None
) -> list[Path]:
    """The part files of a table, optionally of one dam and/or one epoch, sorted by path.

    Raises
    ------
    StoreError
        An unknown table, or a dam or epoch name that cannot name a partition.
    """
    _schema(table)
    dam_glob = _check_name("dam", dam) if dam else "*"
    epoch_glob = _check_name("epoch", epoch) if epoch else "*"
    return sorted((Path(root) / table).glob(f"dam={dam_glob}/epoch={epoch_glob}/part-*.parquet"))


def check_schema_version(path: Path, schema: pa.Schema, table: str) -> None:
    """Refuse a part written with another schema version of ``table`` than this damwatch's.

    Raises
    ------
    StoreError
        Naming the file, both versions and what to do.
    """
    expected = _schema(table).version
    version = (schema.metadata or {}).get(b"schema_version", b"?").decode()
    if version != str(expected):
        raise StoreError(
            f"{path}: schema version {version} of table '{table}', this damwatch reads "
            f"version {expected}; migrate or rewrite the table"
        )
