"""Parquet store: explicit schemas, atomic idempotent parts, partitions by dam and epoch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from damwatch import store
from damwatch.errors import StoreError


def _rows(n: int, offset: float = 0.0) -> pd.DataFrame:
    cols = ["dX_m", "dY_m", "dZ_m", "planar_m", "d3_m", "loo_dX_m", "loo_dY_m", "loo_dZ_m", "loo_planar_m"]
    df = pd.DataFrame({c: np.arange(n, dtype=float) + offset for c in cols})
    df.insert(0, "status", "control")
    df.insert(0, "role", "control")
    df.insert(0, "name", [f"P{i}" for i in range(n)])
    df.insert(0, "model", "four_param")
    return df


def _append(root: Path, rows: pd.DataFrame, epoch: str = "2024-05-01", producer: str = "abc123") -> Path:
    return store.append(
        root,
        "transform_residuals",
        rows,
        dam="case1",
        epoch=epoch,
        crs="EPSG:4544",
        frame="local",
        producer=producer,
    )


def test_append_then_read(tmp_path: Path) -> None:
    part = _append(tmp_path, _rows(3))
    assert part == tmp_path / "transform_residuals" / "dam=case1" / "epoch=2024-05-01" / "part-abc123.parquet"
    df = store.read(tmp_path, "transform_residuals")
    assert len(df) == 3
    assert set(df["dam"]) == {"case1"} and set(df["crs"]) == {"EPSG:4544"}
    meta = pq.read_schema(part).metadata
    assert meta[b"schema_version"] == b"1" and meta[b"table"] == b"transform_residuals"


def test_same_producer_replaces_other_producers_add(tmp_path: Path) -> None:
    _append(tmp_path, _rows(3))
    _append(tmp_path, _rows(3, offset=10.0))
    df = store.read(tmp_path, "transform_residuals")
    assert len(df) == 3 and df["dX_m"].min() == 10.0
    _append(tmp_path, _rows(2), producer="other")
    _append(tmp_path, _rows(4), epoch="2024-06-01")
    assert len(store.read(tmp_path, "transform_residuals")) == 9
    assert len(store.read(tmp_path, "transform_residuals", epoch="2024-06-01")) == 4
    assert len(store.read(tmp_path, "transform_residuals", dam="other-dam")) == 0


def test_no_temporary_files_remain(tmp_path: Path) -> None:
    part = _append(tmp_path, _rows(3))
    assert sorted(p.name for p in part.parent.iterdir()) == ["part-abc123.parquet"]


def test_schema_is_enforced(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match=r"missing columns \['dX_m'\]"):
        _append(tmp_path, _rows(2).drop(columns=["dX_m"]))
    with pytest.raises(StoreError, match=r"unexpected columns \['extra'\]"):
        _append(tmp_path, _rows(2).assign(extra=1))
    bad = _rows(2)
    bad["dX_m"] = ["a", "b"]
    with pytest.raises(StoreError, match="do not fit the schema"):
        _append(tmp_path, bad)
    assert not list(tmp_path.rglob("*.parquet"))  # nothing half-written was left


def test_unsafe_names_and_unknown_tables(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="cannot name a table partition"):
        _append(tmp_path, _rows(1), epoch="../../x")
    with pytest.raises(StoreError, match="unknown table"):
        store.read(tmp_path, "nope")


def test_version_mismatch_is_refused(tmp_path: Path) -> None:
    part = _append(tmp_path, _rows(1))
    t = pq.read_table(part)
    pq.write_table(t.replace_schema_metadata({"schema_version": "99", "table": "transform_residuals"}), part)
    with pytest.raises(StoreError, match="schema version 99"):
        store.read(tmp_path, "transform_residuals")


def test_empty_read_has_the_schema_columns(tmp_path: Path) -> None:
    df = store.read(tmp_path, "transform_residuals")
    assert df.empty and {"dam", "epoch", "producer", "dX_m"} <= set(df.columns)


def test_an_append_marks_the_dams_folder_changed(tmp_path: Path) -> None:
    """The query snapshots find a changed dam by its folder's time alone (damwatch.query)."""
    import os

    part = _append(tmp_path, _rows(1))
    dam_folder = part.parent.parent
    os.utime(dam_folder, ns=(0, 0))
    os.utime(part.parent, ns=(0, 0))
    _append(tmp_path, _rows(2))  # the same partition: only its folder would change by itself
    assert dam_folder.stat().st_mtime_ns > 0
