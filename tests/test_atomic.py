"""Whole files or none: the temporaries a killed writer leaves are removed by the next write."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from damwatch.atomic import atomic_file, remove_stale_temporaries


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_dead_writers_temporaries_go_and_a_live_ones_stay(tmp_path: Path) -> None:
    dead = tmp_path / f".part-a.parquet.pid{_dead_pid()}.x1y2.tmp"
    mine = tmp_path / f".part-b.parquet.pid{os.getpid()}.k3j4.tmp"
    other = tmp_path / ".hidden.tmp"  # not one of atomic_file's: never touched
    for f in (dead, mine, other):
        f.write_bytes(b"half")
    with atomic_file(tmp_path / "part-c.parquet") as fh:  # a write into the folder sweeps it
        fh.write(b"whole")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([mine.name, other.name, "part-c.parquet"])
    assert remove_stale_temporaries(tmp_path) == []
    assert remove_stale_temporaries(tmp_path / "missing") == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "t.json"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_file(target) as fh:
        fh.write(b"new, half")
        raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["t.json"]
