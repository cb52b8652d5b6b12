"""SQL over the parquet tables of several dams and epochs (DuckDB), and the named queries."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from damwatch import query, store
from damwatch.errors import StoreError
from damwatch.query import (
    NAMED_QUERIES,
    QueryError,
    named_query,
    referenced_tables,
    run_query,
    snapshot_files,
)


def _rows(table: str, n: int, **columns: Any) -> pd.DataFrame:
    """``n`` rows of a table's own columns: the given values, the rest blank of their type."""
    out: dict[str, Any] = {}
    for field in store.TABLES[table].fields:
        if field.name in columns:
            out[field.name] = columns[field.name]
        elif pa.types.is_floating(field.type):
            out[field.name] = np.full(n, np.nan)
        elif pa.types.is_integer(field.type):
            out[field.name] = np.ones(n, np.int64)
        elif pa.types.is_timestamp(field.type):
            out[field.name] = pd.Series([pd.NaT] * n, dtype="datetime64[ns]")
        else:
            out[field.name] = ["-"] * n
    return pd.DataFrame(out)


def _append(root: Path, table: str, rows: pd.DataFrame, dam: str, epoch: str, producer: str = "p1") -> None:
    store.append(root, table, rows, dam=dam, epoch=epoch, crs="local", frame="local", producer=producer)


@pytest.fixture
def tables(tmp_path: Path) -> Path:
    """Two dams; the first flown in May (twice) and June, the second in June."""
    root = tmp_path / "tables"
    may = pd.Timestamp("2024-05-06 10:00")
    alerts = {
        ("east", "2024-05-06"): [("slope", "alarm", "inside", "T1"), ("slope", "alarm", "inside", "T2")],
        ("east", "2024-05-20"): [("slope", "alarm", "inside", "T1"), ("channel", "alarm", "boundary", "T3")],
        ("east", "2024-06-05"): [("channel", "warn", "inside", "T1")],
        ("west", "2024-06-10"): [("slope", "alarm", "inside", "T9")],
    }
    for (dam, epoch), found in alerts.items():
        zone, rule, status, target = (list(c) for c in zip(*found, strict=True))
        time = [may if epoch == "2024-05-06" else pd.NaT] * len(found)  # the others by their epoch's date
        rows = _rows(
            "alerts",
            len(found),
            zone=zone,
            rule=rule,
            status=status,
            target_id=target,
            kind=["person"] * len(found),
        )
        rows["time"] = pd.Series(time, dtype="datetime64[ns]")
        _append(root, "alerts", rows, dam, epoch)
    # people: three in one 5 m cell (two epochs), one elsewhere; a car in the same cell
    for epoch, xs, kinds in (
        ("2024-05-06", [1.0, 2.0, 41.0, 3.0], ["person", "person", "person", "car"]),
        ("2024-06-05", [4.0], ["person"]),
    ):
        n = len(xs)
        _append(
            root, "targets", _rows("targets", n, X=xs, Y=[1.0] * n, Z=[0.0] * n, kind=kinds), "east", epoch
        )
    seep = _rows(
        "seepage",
        4,
        id=["A1", "A2", "A3", "A4"],
        status=["alarm", "alarm", "unconfirmed", "excluded"],
        area_m2=[4.0, 6.0, 2.0, 50.0],
        dt_min_k=[-2.5, -4.0, -6.0, -9.0],
        views=[3, 2, 1, 5],
        covering=[3, 2, 4, 5],
    )
    _append(root, "seepage", seep, "east", "2024-05-06")
    return root


def test_every_table_is_a_view_over_all_dams_and_epochs(tables: Path) -> None:
    got = run_query(tables, "SELECT dam, epoch, count(*) AS n FROM alerts GROUP BY ALL ORDER BY dam, epoch")
    assert got.to_dict("list") == {
        "dam": ["east", "east", "east", "west"],
        "epoch": ["2024-05-06", "2024-05-20", "2024-06-05", "2024-06-10"],
        "n": [2, 2, 1, 1],
    }
    # the same rows as the store's reader
    direct = store.read(tables, "alerts")
    assert len(run_query(tables, "SELECT * FROM alerts")) == len(direct)


def test_alerts_per_zone_per_month(tables: Path) -> None:
    got = named_query(tables, "alerts_per_zone_per_month")
    rows = {(r.dam, r.zone, r.month): (r.alerts, r.flights, r.targets) for r in got.itertuples()}
    # May at the east dam: three alerts on the slope from two flights (T1 twice, T2), the
    # boundary case on the channel is not an alert inside the zone
    assert rows == {
        ("east", "slope", "2024-05"): (3, 2, 3),
        ("east", "channel", "2024-06"): (1, 1, 1),
        ("west", "slope", "2024-06"): (1, 1, 1),
    }


def test_pedestrian_hotspots_count_people_per_cell(tables: Path) -> None:
    got = named_query(tables, "pedestrian_hotspots")
    top = got.iloc[0]
    assert (top["X"], top["Y"], top["observations"], top["epochs"]) == (2.5, 2.5, 3, 2)  # the car not counted
    assert got["observations"].sum() == 4
    coarse = named_query(tables, "pedestrian_hotspots", cell_m=100.0)
    assert coarse["observations"].tolist() == [4] and coarse["X"].tolist() == [50.0]


def test_seepage_per_epoch_counts_the_alarms(tables: Path) -> None:
    got = named_query(tables, "seepage_per_epoch")
    assert len(got) == 1
    row = got.iloc[0]
    assert (row["anomalies"], row["area_m2"], row["coldest_dt_k"], row["views"]) == (2, 10.0, -4.0, 5)
    assert row["unconfirmed"] == 1  # counted apart, never as an alarm


def test_no_tables_yet_every_view_is_empty(tmp_path: Path) -> None:
    for name in NAMED_QUERIES:
        assert named_query(tmp_path / "none", name).empty
    assert run_query(tmp_path, "SELECT count(*) AS n FROM targets")["n"].tolist() == [0]


def test_bad_queries_are_one_line_errors(tables: Path, tmp_path: Path) -> None:
    with pytest.raises(QueryError, match=r"^query: .*no_such_table") as bad_table:
        run_query(tables, "SELECT * FROM no_such_table")
    assert "\n" not in str(bad_table.value)
    with pytest.raises(QueryError, match="no query named 'nope'; known: alerts_per_zone_per_month"):
        named_query(tables, "nope")
    with pytest.raises(QueryError, match=r"has no parameter size_m \(it takes: cell_m\)"):
        named_query(tables, "pedestrian_hotspots", size_m=2.0)
    a_file = tmp_path / "tables.txt"
    a_file.write_text("x")
    with pytest.raises(QueryError, match="not a tables folder"):
        run_query(a_file, "SELECT 1")


def test_a_query_reads_the_tables_and_nothing_else(tables: Path, tmp_path: Path) -> None:
    outside = tmp_path / "secret.csv"
    outside.write_text("a\n1\n")
    written = tmp_path / "written.csv"
    for sql, message in (
        (f"SELECT * FROM read_csv('{outside}')", "Permission Error"),
        (f"SELECT * FROM read_csv('{tables}/../secret.csv')", "Permission Error"),
        ("SELECT * FROM glob('/etc/*')", "Permission Error"),
        (f"COPY (SELECT * FROM alerts) TO '{written}'", "COPY is not allowed"),
        (f"COPY (SELECT * FROM alerts) TO '{tables}/alerts/copy.csv'", "COPY is not allowed"),
        (f"ATTACH '{tmp_path / 'other.duckdb'}' AS other", "ATTACH is not allowed"),
        ("INSTALL httpfs", "INSTALL or LOAD is not allowed"),
        ("SET enable_external_access = true", "SET is not allowed"),
        ("CREATE TABLE t AS SELECT 1", "CREATE is not allowed"),
        ("SELECT 1; SELECT 2", "one SELECT statement, not 2"),
    ):
        with pytest.raises(QueryError, match=message) as refused:
            run_query(tables, sql)
        assert "\n" not in str(refused.value), sql
    assert not written.exists() and not (tables / "alerts" / "copy.csv").exists()
    assert not (tmp_path / "other.duckdb").exists()
    # the tables themselves, and ordinary SQL over them, still work
    n = run_query(tables, "WITH a AS (SELECT dam FROM alerts) SELECT count(*) AS n FROM a")
    assert n["n"].tolist() == [6]
    part = store.part_files(tables, "alerts")[0]
    assert len(run_query(tables, f"SELECT * FROM read_parquet('{part}')")) >= 1
    assert not named_query(tables, "alerts_per_zone_per_month").empty


def test_a_part_of_another_schema_version_is_refused(tables: Path) -> None:
    part = store.part_files(tables, "seepage")[0]
    t = pq.read_table(part)
    pq.write_table(t.replace_schema_metadata({"table": "seepage", "schema_version": "99"}), part)
    with pytest.raises(StoreError, match=r"schema version 99 of table 'seepage'.*migrate"):
        run_query(tables, "SELECT count(*) FROM seepage")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", "query", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
        check=False,
    )


def test_the_query_command(tables: Path, tmp_path: Path) -> None:
    listed = _cli("--list", cwd=tmp_path)
    assert (
        listed.returncode == 0
        and "pedestrian_hotspots: " in listed.stdout
        and "[cell_m=5.0]" in listed.stdout
    )

    printed = _cli(
        "SELECT dam, count(*) AS n FROM alerts GROUP BY dam ORDER BY dam",
        "--tables",
        str(tables),
        cwd=tmp_path,
    )
    assert printed.returncode == 0, printed.stderr
    assert printed.stdout.split() == ["dam", "n", "east", "5", "west", "1"]
    as_csv = _cli(
        "SELECT dam, count(*) AS n FROM alerts GROUP BY dam ORDER BY dam",
        "--csv",
        "--tables",
        str(tables),
        cwd=tmp_path,
    )
    assert as_csv.returncode == 0 and as_csv.stdout == "dam,n\neast,5\nwest,1\n"

    out = tmp_path / "hot.csv"
    named = _cli(
        "--named",
        "pedestrian_hotspots",
        "--param",
        "cell_m=100",
        "--tables",
        str(tables),
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert named.returncode == 0 and named.stdout.strip() == f"1 rows → {out}"
    assert pd.read_csv(out)["observations"].tolist() == [4]

    for args, message in (
        (["SELECT * FROM nowhere", "--tables", str(tables)], "query: Catalog Error"),
        (
            ["--named", "pedestrian_hotspots", "--param", "cell_m", "--tables", str(tables)],
            "expected NAME=NUMBER",
        ),
        (["--named", "nope", "--tables", str(tables)], "no query named 'nope'"),
        (["SELECT * FROM read_csv('/etc/passwd')", "--tables", str(tables)], "Permission Error"),
        ([f"COPY alerts TO '{tmp_path / 'x.csv'}'", "--tables", str(tables)], "COPY is not allowed"),
    ):
        r = _cli(*args, cwd=tmp_path)
        assert r.returncode == 1 and r.stderr.startswith("damwatch: error: ") and message in r.stderr, (
            r.stderr
        )
        assert "Traceback" not in r.stderr and len(r.stderr.splitlines()) == 1
    both = _cli("SELECT 1", "--named", "seepage_per_epoch", cwd=tmp_path)
    assert both.returncode == 2 and "either SQL or --named" in both.stderr


def test_compare_is_the_surface_compare_table(tables: Path) -> None:
    rows = _rows(
        "surface_compare",
        2,
        stage=["before", "after"],
        region=["all", "all"],
        median_m=[0.31, 0.02],
        n_points=[100, 100],
    )
    _append(tables, "surface_compare", rows, "east", "2024-05-06")
    got = run_query(tables, "SELECT stage, median_m FROM compare ORDER BY median_m")
    assert got.to_dict("list") == {"stage": ["after", "before"], "median_m": [0.02, 0.31]}
    same = run_query(tables, "SELECT * FROM compare EXCEPT SELECT * FROM surface_compare")
    assert same.empty
    assert run_query(tables / "none", "SELECT count(*) AS n FROM compare")["n"].tolist() == [0]


def _snapshot_times(root: Path, table: str) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in snapshot_files(root, table)}


def test_snapshots_follow_every_change_through_the_store(
    tables: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(query, "RACY_S", 0.0)  # no second look at folders just written

    def count() -> dict[tuple[str, str], int]:
        got = run_query(tables, "SELECT dam, epoch, count(*) AS n FROM alerts GROUP BY ALL")
        return {(r.dam, r.epoch): r.n for r in got.itertuples()}

    first = count()
    assert sum(first.values()) == 6 and len(snapshot_files(tables, "alerts")) == 2  # east's, west's
    before = _snapshot_times(tables, "alerts")
    assert count() == first and _snapshot_times(tables, "alerts") == before  # nothing changed: kept

    one = _rows("alerts", 1, zone=["slope"], rule=["alarm"], status=["inside"], target_id=["T7"])
    _append(tables, "alerts", one, "west", "2024-07-01")  # a new epoch of one dam
    assert count() == first | {("west", "2024-07-01"): 1}
    after = _snapshot_times(tables, "alerts")
    changed = {name for name in after if after[name] != before[name]}
    assert len(changed) == 1  # west's bucket rewritten, east's kept

    three = _rows("alerts", 3, zone=["a", "b", "c"], rule=["alarm"] * 3, status=["inside"] * 3)
    _append(tables, "alerts", three, "east", "2024-05-06")  # the same producer again: replaced
    _append(tables, "alerts", one, "east", "2024-05-06", producer="p2")  # another producer: added
    assert count()[("east", "2024-05-06")] == 4
    shutil.rmtree(tables / "alerts" / "dam=east" / "epoch=2024-05-20")  # an epoch removed
    assert ("east", "2024-05-20") not in count()
    shutil.rmtree(tables / "alerts" / "dam=west")  # a dam removed: its bucket goes
    assert {dam for dam, _ in count()} == {"east"} and len(snapshot_files(tables, "alerts")) == 1
    direct = store.read(tables, "alerts")
    assert len(run_query(tables, "SELECT * FROM alerts")) == len(direct) == 5


def test_a_folder_just_written_is_looked_at_again(tables: Path) -> None:
    """A partition written within RACY_S of a snapshot is read again by the next query,
    whatever the folders' times say (timestamps are coarse)."""
    first = run_query(tables, "SELECT count(*) AS n FROM seepage")["n"][0]
    part = store.part_files(tables, "seepage")[0]
    stamp = part.parent.stat()
    rows = pq.read_table(part)
    with open(part, "wb") as fh:  # in place, and the folders' times put back: no trace
        pq.write_table(rows.slice(0, 1), fh)
    os.utime(part.parent, ns=(stamp.st_atime_ns, stamp.st_mtime_ns))
    os.utime(part.parent.parent, ns=(stamp.st_atime_ns, part.parent.parent.stat().st_mtime_ns))
    assert first == 4 and run_query(tables, "SELECT count(*) AS n FROM seepage")["n"][0] == 1


def test_a_lost_or_broken_snapshot_is_made_again(tables: Path) -> None:
    want = run_query(tables, "SELECT count(*) AS n FROM targets")["n"][0]
    for bucket in snapshot_files(tables, "targets"):
        bucket.write_bytes(b"not parquet")
    assert run_query(tables, "SELECT count(*) AS n FROM targets")["n"][0] == want
    shutil.rmtree(tables / ".snapshots")
    assert run_query(tables, "SELECT count(*) AS n FROM targets")["n"][0] == want


def test_where_the_tables_cannot_be_written_the_snapshot_is_in_memory(
    tables: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def read_only(*_args: Any, **_kwargs: Any) -> Any:
        raise PermissionError("read-only")

    monkeypatch.setattr(query, "atomic_file", read_only)
    got = named_query(tables, "pedestrian_hotspots")
    assert got["observations"].sum() == 4 and not (tables / ".snapshots").exists()


def test_only_the_tables_a_query_names_are_brought_up_to_date(tables: Path) -> None:
    assert referenced_tables("SELECT * FROM alerts a JOIN Targets t USING (dam) -- seepage") == {
        "alerts",
        "targets",
        "seepage",
    }
    run_query(tables, "SELECT count(*) FROM alerts")
    assert snapshot_files(tables, "alerts") and not snapshot_files(tables, "targets")
