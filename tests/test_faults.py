"""Faults: a writer killed with SIGKILL in the middle of a parquet append, writers appending
to one table at once (``damwatch run`` killed at three stages: tests/test_flow_inspect.py).

The writers are real processes (``python -c``), killed at a random moment; the checks are
on what is left: every part readable and whole, every acknowledged row there, nothing
lost or doubled, the query snapshots (:mod:`damwatch.query`) in step with the parts.
"""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from damwatch import store
from damwatch.query import run_query

TABLE = "detections"
REPEATS = 12
"""Kills during appends (every other one the moment a write is seen under way)."""
ROUNDS = 3
"""Rounds of concurrent writers."""

# A writer: appends parts of N rows, each its epoch e<i>, and replaces one part (epoch
# "same", producer SHARED) with version i; says "ack i" once both appends of i returned.
# Every row is (version, row number), and its model the writer's producer: a part is
# whole when it has N rows, one version, one writer and the numbers 0..N-1.
_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np, pandas as pd
    from damwatch import store

    root, start, n, producer, dam = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
    epochs = int(sys.argv[6]) if len(sys.argv) > 6 else 10**9
    shared = sys.argv[7] if len(sys.argv) > 7 else producer  # the producer of the replaced part

    def rows(version):
        return pd.DataFrame({
            "image": "DJI_0001_W.JPG", "class_name": "person", "class_id": np.arange(n, dtype=np.int64),
            "x0_px": 1.0, "y0_px": 2.0, "x1_px": 3.0, "y1_px": 4.0, "score": float(version),
            "width_px": 4000, "height_px": 3000, "model": producer,
        })

    def put(epoch, part_producer, version):
        store.append(root, "detections", rows(version), dam=dam, epoch=epoch, crs="local",
                     frame="local", producer=part_producer)

    print("ready", flush=True)
    for i in range(start, start + epochs):
        put(f"e{i:04d}", producer, i)
        put("same", shared, i)
        print(f"ack {i}", flush=True)
    """
)


def _writer(root: Path, start: int, n: int, producer: str, dam: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(root), str(start), str(n), producer, dam, *extra],
        stdout=subprocess.PIPE,
        text=True,
    )


def _whole(part: Path, n: int) -> int:
    """The version a part holds, checking that it is whole; raises if it is not."""
    rows = pq.read_table(part).to_pandas()
    assert len(rows) == n, f"{part}: {len(rows)} rows, not {n}"
    assert (rows["class_id"].to_numpy() == np.arange(n)).all(), f"{part}: rows out of order or missing"
    versions, writers = set(rows["score"]), set(rows["model"])
    assert len(versions) == 1, f"{part}: rows of versions {sorted(versions)} mixed"
    assert len(writers) == 1, f"{part}: rows of writers {sorted(writers)} mixed"
    return int(versions.pop())


def _temporaries(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob(".*.tmp") if p.is_file())


def test_a_writer_killed_during_an_append_leaves_whole_parts(tmp_path: Path) -> None:
    rng = random.Random(20240506)
    n = 20_000  # half a megabyte a part
    root = tmp_path / "tables"
    acked: set[int] = set()
    start, mid_write = 0, 0
    same = root / TABLE / "dam=east" / "epoch=same"
    for repeat in range(REPEATS):
        proc = _writer(root, start, n, "p1", "east")
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        if repeat % 2:  # at a random moment
            time.sleep(rng.uniform(0.1, 0.8))
        else:  # the moment a temporary file of the replaced part is seen: inside its write
            time.sleep(rng.uniform(0.0, 0.3))
            deadline = time.monotonic() + 60
            while not same.is_dir() or not any(p.name.endswith(".tmp") for p in same.iterdir()):
                assert proc.poll() is None and time.monotonic() < deadline, "the writer stopped writing"
                time.sleep(0.0005)
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == -signal.SIGKILL
        acks = [int(line.split()[1]) for line in out.splitlines() if line.startswith("ack ")]
        acked.update(acks)
        left = _temporaries(root)
        mid_write += len(left) > 0
        # what the killed writer left: whole parts, every acknowledged one, the replaced
        # part at the last acknowledged version or the one after it
        parts = store.part_files(root, TABLE)
        versions = {p.parent.name: _whole(p, n) for p in parts}
        for i in acked:
            assert versions[f"epoch=e{i:04d}"] == i
        if acks:
            assert versions["epoch=same"] in (max(acks), max(acks) + 1)
        assert all(not p.name.startswith("part-") for p in left)  # no reader reads them
        frame = store.read(root, TABLE)
        assert len(frame) == n * len(parts)
        assert run_query(root, f"SELECT count(*) AS n FROM {TABLE}")["n"][0] == n * len(parts)
        start = max(acked, default=start) + 2
        if left:  # the next writer to this dam removes what the killed one left
            whole = pd.DataFrame({
                "image": "DJI_0001_W.JPG", "class_name": "person", "class_id": np.arange(n, dtype=np.int64),
                "x0_px": 1.0, "y0_px": 2.0, "x1_px": 3.0, "y1_px": 4.0, "score": -1.0,
                "width_px": 4000, "height_px": 3000, "model": "next",
            })  # fmt: skip
            store.append(
                root, TABLE, whole, dam="east", epoch="next", crs="local", frame="local", producer="next"
            )
            assert _temporaries(root) == [], "a killed writer's temporary file outlived the next write"
    print(f"{REPEATS} kills, {mid_write} inside a write, {len(acked)} appends acknowledged")
    assert acked, "no append was acknowledged before a kill: the writer never got going"
    assert mid_write >= 1, f"none of {REPEATS} kills landed inside a write (no temporary file left)"


def test_concurrent_writers_lose_and_double_nothing(tmp_path: Path) -> None:
    n, epochs, writers = 500, 12, 4
    for round_ in range(ROUNDS):
        root = tmp_path / f"round{round_}"
        # four writers: two dams, the same epochs, each its producer; the two of a dam
        # replace one part of the dam together (epoch "same", producer "shared") as well
        procs = [
            _writer(root, 0, n, f"w{w}", "east" if w % 2 else "west", str(epochs), "shared")
            for w in range(writers)
        ]
        sizes: list[int] = []
        while any(p.poll() is None for p in procs):  # read while they write
            rows = store.read(root, TABLE)
            assert len(rows) % n == 0, "a reader saw part of a part"
            sizes.append(int(run_query(root, f"SELECT count(*) AS n FROM {TABLE}")["n"][0]))
            assert sizes[-1] % n == 0
        for p in procs:
            out, _ = p.communicate(timeout=120)
            assert p.returncode == 0 and out.count("ack ") == epochs
        assert _temporaries(root) == []
        frame = store.read(root, TABLE)
        per_writer = frame[frame["epoch"] != "same"].groupby(["dam", "producer", "epoch"]).size()
        assert len(per_writer) == writers * epochs and (per_writer == n).all()
        for part in store.part_files(root, TABLE):
            _whole(part, n)
        # the part both writers of a dam replaced: one part, whole, of one of them
        same = frame[frame["epoch"] == "same"]
        assert same.groupby("dam").size().to_dict() == {"east": n, "west": n}
        assert not frame.duplicated(["dam", "epoch", "producer", "class_id"]).any()
        assert len(frame) == (writers * epochs + 2) * n
        # the query snapshot, refreshed while they wrote, has caught up with every part
        total = run_query(root, f"SELECT count(*) AS n, count(DISTINCT producer) AS p FROM {TABLE}")
        assert (total["n"][0], total["p"][0]) == (len(frame), writers + 1)
