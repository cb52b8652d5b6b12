"""SQL over every dam's and epoch's tables, with DuckDB.

Each table of :data:`damwatch.store.TABLES` is a view of the same name over all its
parquet parts (``ROOT/<table>/dam=*/epoch=*/part-*.parquet``); a table with no parts yet
is an empty view with its schema, so a query is valid before the first flight has filled
it. ``compare`` is the ``surface_compare`` table under the name the issue's views use.
The key columns (``dam``, ``epoch``, ``crs``, ``frame``, ``producer``) are in every
row, so one query spans dams and epochs; they are read from the files, not from the
folder names (DuckDB's hive partitioning would type ``epoch=2024-05-06`` as a date).

**Snapshots.** A fleet's tables are many small files — 1,000 dams flown weekly make
52,000 parts a table a year — and DuckDB spends about a millisecond on each file's
footer, so scanning the parts would take tens of seconds per query. The views therefore
read a *snapshot* of each table: its rows in :data:`SNAPSHOT_BUCKETS` parquet files
(``ROOT/.snapshots/<table>/bucket-NN.parquet``, the dams spread over them by a hash of
the name), each holding a manifest of the partition folders it was made from and their
modification times. Before a query the snapshot is brought up to date: a dam folder
whose modification time is the one in the manifest is unchanged (:func:`damwatch.store.append`
touches the dam's folder around each write), else its epoch folders are compared and
only the changed ones are read again; a bucket with a change is rewritten whole
(atomically). A folder modified less than :data:`RACY_S` seconds before a snapshot was
made is looked at again next time (timestamps are coarse). A part written into an
existing epoch folder other than by :func:`~damwatch.store.append` (which every damwatch
stage uses) is not noticed until that dam is next written through the store: delete
``ROOT/.snapshots`` to have every snapshot made again. Where ``ROOT`` cannot be written,
the snapshot is made in memory for the one query. Parts of another schema version than
this damwatch's are refused when they are read; only the tables a query names
(:func:`referenced_tables`) are brought up to date.

A few questions a dam engineer asks every month are :data:`NAMED_QUERIES`:

``alerts_per_zone_per_month``
    Fence alerts (targets inside a zone) per dam, zone, rule and month, with how many
    flights and people they came from.
``seepage_per_epoch``
    Per dam and epoch: the seepage anomalies that raise an alarm, their total area and
    the coldest ΔT (``seepage`` table).
``pedestrian_hotspots``
    Located people counted on a plan grid (``cell_m``, metres, in the local frame) over
    all flights: where they are seen most, and in how many epochs.

Examples
--------
>>> import tempfile
>>> frame = run_query(tempfile.mkdtemp(), "SELECT count(*) AS n FROM alerts")
>>> int(frame["n"][0])
0
"""

from __future__ import annotations

import json
import os
import re
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import duckdb
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from damwatch.atomic import atomic_file
from damwatch.errors import DamwatchError
from damwatch.store import TABLES, TableSchema, check_schema_version

__all__ = [
    "ALIASES",
    "NAMED_QUERIES",
    "RACY_S",
    "SNAPSHOT_BUCKETS",
    "NamedQuery",
    "QueryError",
    "connect",
    "named_query",
    "referenced_tables",
    "run_query",
    "snapshot_files",
]

ALIASES: dict[str, str] = {"compare": "surface_compare"}
"""Views that are another name for a table: view name → table name."""
SNAPSHOT_BUCKETS = 16
"""Snapshot files per table (the dams are spread over them by a hash of the name)."""
RACY_S = 2.0
"""A folder modified less than this before a snapshot was made is read again next time, s."""
SNAPSHOT_DIR = ".snapshots"
_SNAPSHOT_FORMAT = 1
_PARTITION = "_partition"  # the snapshot's own column: "dam=<dam>/epoch=<epoch>"
_MANIFEST_KEY = b"damwatch_snapshot"


class QueryError(DamwatchError):
    """A query that DuckDB cannot run, or a named query that does not exist."""


@dataclass(frozen=True)
class NamedQuery:
    """A stored query: what it answers, its SQL and its parameters' defaults.

    ``sql`` names its parameters as ``$name`` (DuckDB's named parameters).
    """

    description: str
    sql: str
    defaults: dict[str, Any]


NAMED_QUERIES: dict[str, NamedQuery] = {
    "alerts_per_zone_per_month": NamedQuery(
        "fence alerts (inside a zone) per dam, zone, rule and month",
        """
        SELECT dam, zone, rule,
               strftime(coalesce(time, TRY_CAST(epoch AS DATE)), '%Y-%m') AS month,
               count(*) AS alerts,
               count(DISTINCT epoch) AS flights,
               count(DISTINCT epoch || '/' || target_id) AS targets
        FROM alerts
        WHERE status = 'inside'
        GROUP BY ALL
        ORDER BY dam, month, zone
        """,
        {},
    ),
    "seepage_per_epoch": NamedQuery(
        "seepage alarms per dam and epoch: count, total area, coldest dT, views; and the "
        "anomalies one view alone found (unconfirmed)",
        """
        SELECT dam, epoch,
               count(*) FILTER (WHERE status = 'alarm') AS anomalies,
               coalesce(sum(area_m2) FILTER (WHERE status = 'alarm'), 0.0) AS area_m2,
               min(dt_min_k) FILTER (WHERE status = 'alarm') AS coldest_dt_k,
               coalesce(sum(views) FILTER (WHERE status = 'alarm'), 0) AS views,
               count(*) FILTER (WHERE status = 'unconfirmed') AS unconfirmed
        FROM seepage
        WHERE status IN ('alarm', 'unconfirmed')
        GROUP BY dam, epoch
        ORDER BY dam, epoch
        """,
        {},
    ),
    "pedestrian_hotspots": NamedQuery(
        "people located over all flights, counted on a plan grid of cell_m metres",
        """
        WITH per_epoch AS (  -- per epoch first: no count(DISTINCT) over a fleet's cells
            SELECT dam, epoch,
                   (floor(X / $cell_m) + 0.5) * $cell_m AS X,
                   (floor(Y / $cell_m) + 0.5) * $cell_m AS Y,
                   count(*) AS n
            FROM targets
            WHERE kind = 'person' AND X IS NOT NULL AND Y IS NOT NULL
            GROUP BY ALL
        )
        SELECT dam, X, Y, sum(n)::BIGINT AS observations, count(*) AS epochs
        FROM per_epoch
        GROUP BY dam, X, Y
        ORDER BY observations DESC, epochs DESC, dam, X, Y
        """,
        {"cell_m": 5.0},
    ),
}
"""The stored queries, by name."""


def referenced_tables(sql: str) -> set[str]:
    """The views an SQL text may use: each word of it that names one (string literals and
    column names included, so never fewer than it uses)."""
    views = set(TABLES) | set(ALIASES)
    return {w for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", sql.lower()) if w in views}


def connect(root: str | Path, views: set[str] | None = None) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB connection with one view per table over ``root``'s parquet parts.

    Parameters
    ----------
    root
        The tables folder (``data/tables``); it need not exist (every view is then empty).
    views
        The views to make (tables of :data:`~damwatch.store.TABLES` or :data:`ALIASES`);
        all of them when ``None``. Each table's snapshot is brought up to date first.

    Raises
    ------
    QueryError
        ``root`` exists and is not a folder, or a view name is unknown.
    StoreError
        A part written with another schema version than this damwatch reads.
    """
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise QueryError(f"{root}: not a tables folder (expected ROOT/<table>/dam=*/epoch=*/*.parquet)")
    wanted = set(TABLES) | set(ALIASES) if views is None else set(views)
    unknown = wanted - set(TABLES) - set(ALIASES)
    if unknown:
        raise QueryError(f"no table named {', '.join(sorted(unknown))}; known: {', '.join(sorted(TABLES))}")
    tables = sorted({ALIASES.get(v, v) for v in wanted})
    con = duckdb.connect(":memory:")
    for name in tables:
        _create_view(con, root, TABLES[name])
    for alias, name in ALIASES.items():
        if alias in wanted:
            con.execute(f"CREATE VIEW {alias} AS SELECT * FROM {name}")
    return con


def snapshot_files(root: str | Path, table: str) -> list[Path]:
    """The snapshot files of a table under ``root`` (made by :func:`connect`), sorted."""
    return sorted((Path(root) / SNAPSHOT_DIR / table).glob("bucket-*.parquet"))


def _create_view(con: duckdb.DuckDBPyConnection, root: Path, schema: TableSchema) -> None:
    name = schema.name
    buckets = _refresh(root, schema)
    files = [b.path for b in buckets if b.on_disk]
    in_memory = [b.rows for b in buckets if not b.on_disk and b.rows is not None]
    sources = []
    if files:
        listed = ", ".join("'" + str(p).replace("'", "''") + "'" for p in files)
        sources.append(
            f"SELECT * EXCLUDE ({_PARTITION}) FROM read_parquet([{listed}], hive_partitioning = false)"
        )
    if in_memory:
        con.register(f"_{name}_memory", pa.concat_tables(in_memory))
        sources.append(f"SELECT * EXCLUDE ({_PARTITION}) FROM _{name}_memory")
    if not sources:
        con.register(f"_{name}_empty", pa.Table.from_pylist([], schema=schema.arrow))
        sources.append(f"SELECT * FROM _{name}_empty")
    con.execute(f"CREATE VIEW {name} AS " + " UNION ALL ".join(sources))


@dataclass
class _Bucket:
    """One snapshot file of a table: where it is, or its rows where it could not be written."""

    path: Path
    on_disk: bool = True
    rows: pa.Table | None = None


def _snapshot_schema(schema: TableSchema) -> pa.Schema:
    return schema.arrow.append(pa.field(_PARTITION, pa.string(), nullable=False))


def _bucket_of(dam_folder: str) -> int:
    return zlib.crc32(dam_folder.encode("utf-8")) % SNAPSHOT_BUCKETS


def _folders(path: Path, prefix: str) -> dict[str, int]:
    """Sub-folders of ``path`` named ``prefix…``, with their modification times (ns)."""
    found: dict[str, int] = {}
    try:
        with os.scandir(path) as entries:
            for entry in entries:
                if entry.name.startswith(prefix) and entry.is_dir(follow_symlinks=False):
                    found[entry.name] = entry.stat(follow_symlinks=False).st_mtime_ns
    except FileNotFoundError:
        pass
    return found


def _manifest_of(arrow: pa.Schema) -> dict[str, Any] | None:
    try:
        doc: dict[str, Any] = json.loads((arrow.metadata or {})[_MANIFEST_KEY])
    except (KeyError, ValueError):
        return None
    return doc


def _manifest(path: Path, schema: TableSchema) -> dict[str, Any] | None:
    """A snapshot file's manifest, or ``None`` when it is missing, unreadable or of another
    format or schema version (then it is made again)."""
    try:
        doc = _manifest_of(pq.read_schema(path))
    except (OSError, pa.ArrowException):
        return None
    if doc is None or doc.get("format") != _SNAPSHOT_FORMAT or doc.get("schema_version") != schema.version:
        return None
    return doc


def _read_parts(folders: list[Path], schema: TableSchema) -> pa.Table:
    """Every part of these partition folders in the table's schema, with the partition
    column; read by DuckDB in one scan (a Python loop spends milliseconds a file).

    Raises
    ------
    StoreError
        A part of another schema version than this damwatch's.
    """
    files = sorted(str(p) for folder in folders for p in folder.glob("part-*.parquet"))
    full = _snapshot_schema(schema)
    if not files:
        return full.empty_table()
    con = duckdb.connect(":memory:")
    try:
        con.execute("SET parquet_metadata_cache = true")  # the footers once, for both reads
        versions = con.execute(
            "SELECT f.name, v.version FROM (SELECT unnest($files) AS name) f LEFT JOIN ("
            "  SELECT file_name, decode(value) AS version FROM parquet_kv_metadata($files)"
            "  WHERE decode(key) = 'schema_version') v ON f.name = v.file_name"
            " WHERE v.version IS DISTINCT FROM $expected ORDER BY f.name LIMIT 1",
            {"files": files, "expected": str(schema.version)},
        ).fetchall()
        if versions:
            bad = Path(versions[0][0])
            check_schema_version(bad, pq.read_schema(bad), schema.name)  # raises, naming it
        columns = ", ".join(f'"{name}"' for name in schema.arrow.names)
        rows = con.sql(
            f"SELECT {columns}, regexp_extract(filename, '([^/]+/[^/]+)/[^/]+$', 1) AS {_PARTITION}"
            " FROM read_parquet($files, filename = true, union_by_name = true, hive_partitioning = false)",
            params={"files": files},
        ).to_arrow_table()
    finally:
        con.close()
    return rows.cast(full)


def _refresh(root: Path, schema: TableSchema) -> list[_Bucket]:
    """Bring a table's snapshot up to date (see the module's notes); its buckets."""
    started = time.time_ns()
    table_dir = root / schema.name
    dams = _folders(table_dir, "dam=")
    by_bucket: dict[int, dict[str, int]] = {}
    for dam, mtime in dams.items():
        by_bucket.setdefault(_bucket_of(dam), {})[dam] = mtime
    snapshots = root / SNAPSHOT_DIR / schema.name
    for stale in snapshot_files(root, schema.name):  # buckets whose dams are all gone
        if int(stale.stem.rpartition("-")[2]) not in by_bucket:
            stale.unlink(missing_ok=True)
    return [
        _refresh_bucket(snapshots / f"bucket-{b:02d}.parquet", table_dir, schema, by_bucket[b], started)
        for b in sorted(by_bucket)
    ]


def _refresh_bucket(
    path: Path, table_dir: Path, schema: TableSchema, dams: dict[str, int], started: int
) -> _Bucket:
    racy = int(RACY_S * 1e9)
    old = _manifest(path, schema) if path.is_file() else None
    built = old["built_ns"] if old else 0
    before: dict[str, dict[str, Any]] = old["dams"] if old else {}
    now: dict[str, dict[str, Any]] = {}
    stale: set[str] = set()  # partitions whose rows are dropped from the old snapshot
    fresh: list[tuple[str, str]] = []  # partitions to read
    for dam, mtime in dams.items():
        prev = before.get(dam)
        if prev is not None and prev["mtime_ns"] == mtime and mtime < built - racy:
            now[dam] = prev
            continue
        epochs = _folders(table_dir / dam, "epoch=")
        prev_epochs: dict[str, int] = prev["epochs"] if prev else {}
        for epoch, e_mtime in epochs.items():
            if prev_epochs.get(epoch) != e_mtime or e_mtime >= built - racy:
                fresh.append((dam, epoch))
                stale.add(f"{dam}/{epoch}")
        stale.update(f"{dam}/{e}" for e in prev_epochs.keys() - epochs.keys())
        now[dam] = {"mtime_ns": mtime, "epochs": epochs}
    for dam in before.keys() - dams.keys():
        stale.update(f"{dam}/{e}" for e in before[dam]["epochs"])
    if old is not None and not stale and not fresh and now.keys() == before.keys():
        return _Bucket(path)  # up to date
    pieces: list[pa.Table] = []
    if old is not None:
        kept = pq.read_table(path)
        if _manifest_of(kept.schema) != old:  # replaced by another query since its manifest was read
            return _refresh_bucket(path, table_dir, schema, dams, started)
        if stale:
            kept = kept.filter(pc.invert(pc.is_in(kept[_PARTITION], pa.array(sorted(stale), pa.string()))))
        pieces.append(kept.cast(_snapshot_schema(schema)))
    if fresh:
        pieces.append(_read_parts([table_dir / dam / epoch for dam, epoch in fresh], schema))
    manifest = {
        "format": _SNAPSHOT_FORMAT,
        "schema_version": schema.version,
        "built_ns": started,
        "dams": now,
    }
    full = _snapshot_schema(schema)
    meta = dict(full.metadata or {}) | {_MANIFEST_KEY: json.dumps(manifest, separators=(",", ":")).encode()}
    rows = pa.concat_tables(pieces) if pieces else full.empty_table()
    rows = rows.replace_schema_metadata(meta)
    try:
        with atomic_file(path, durable=False) as fh:  # a cache: made again if lost
            pq.write_table(rows, fh)
    except OSError:  # a folder this user cannot write: the snapshot lives for this query
        return _Bucket(path, on_disk=False, rows=rows)
    return _Bucket(path)


def run_query(root: str | Path, sql: str, parameters: dict[str, Any] | None = None) -> pd.DataFrame:
    """Run one read-only query over the tables under ``root`` (see :func:`connect`); the
    result as a DataFrame.

    The query runs in a sandbox: it must be a single ``SELECT`` (``WITH``, ``DESCRIBE``,
    ``SUMMARIZE``, ``SHOW`` and ``EXPLAIN`` included), and once the views are made DuckDB's
    file access is limited to the tables folder (``enable_external_access`` off,
    ``allowed_directories`` the root, the configuration locked), so a query reads the
    tables and nothing else and writes nothing: no ``read_csv('/etc/passwd')``, ``COPY``,
    ``ATTACH``, ``INSTALL`` or ``SET``. The caller writes the result where it is told.

    Raises
    ------
    QueryError
        Not a single SELECT, or DuckDB refused the query (its message, on one line).
    """
    _check_read_only(sql)
    con = connect(root, referenced_tables(sql))
    try:
        _lock_down(con, Path(root))
        return con.execute(sql, parameters or {}).df()
    except duckdb.PermissionException as exc:
        message = " ".join(str(exc).split("\n")[0].split())
        raise QueryError(f"query: {message}; damwatch query reads only the tables under {root}") from None
    except duckdb.Error as exc:
        raise QueryError("query: " + " ".join(str(exc).split())) from None
    finally:
        con.close()


_READ_ONLY = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}


def _check_read_only(sql: str) -> None:
    """Refuse anything but one SELECT (or EXPLAIN) before a connection is made."""
    try:
        statements = duckdb.connect(":memory:").extract_statements(sql)
    except duckdb.Error as exc:
        raise QueryError("query: " + " ".join(str(exc).split())) from None
    if len(statements) != 1:
        raise QueryError(
            f"query: give one SELECT statement, not {len(statements)}; damwatch query only reads the tables"
        )
    kind = statements[0].type
    if kind not in _READ_ONLY:
        what = "INSTALL or LOAD" if kind == duckdb.StatementType.LOAD else kind.name
        raise QueryError(
            f"query: {what} is not allowed; damwatch query only reads the tables "
            "(one SELECT; write the result with --out FILE)"
        )


def _lock_down(con: duckdb.DuckDBPyConnection, root: Path) -> None:
    """Limit a connection's file access to the tables folder, and lock its settings."""
    folder = str(root.resolve()).rstrip("/") + "/"
    con.execute("SET allowed_directories = $dirs", {"dirs": [folder]})
    con.execute("SET enable_external_access = false")
    con.execute("SET autoinstall_known_extensions = false")
    con.execute("SET autoload_known_extensions = false")
    con.execute("SET lock_configuration = true")


def named_query(root: str | Path, name: str, **parameters: Any) -> pd.DataFrame:
    """Run one of :data:`NAMED_QUERIES`, its parameters' defaults overridden by ``parameters``.

    Raises
    ------
    QueryError
        No such query, an unknown parameter, or DuckDB refused it.
    """
    try:
        query = NAMED_QUERIES[name]
    except KeyError:
        raise QueryError(f"no query named {name!r}; known: {', '.join(sorted(NAMED_QUERIES))}") from None
    unknown = set(parameters) - set(query.defaults)
    if unknown:
        known = ", ".join(sorted(query.defaults)) or "none"
        raise QueryError(f"query {name!r} has no parameter {', '.join(sorted(unknown))} (it takes: {known})")
    return run_query(root, query.sql, query.defaults | parameters)
