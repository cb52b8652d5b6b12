"""A fleet by simulation: 1,000 dams × 52 weekly epochs of tables, queried with DuckDB;
and the orchestration overhead of an inspection whose every stage is cached.

1. **Tables.** Synthetic rows at realistic sizes for every dam and epoch — people located
   (``targets``), fence alerts, the detector's boxes (``detections``) and seepage
   anomalies with their outlines — written in the store's layout
   (``ROOT/<table>/dam=<dam>/epoch=<epoch>/part-<producer>.parquet``, each file with its
   table's schema and version, as :func:`damwatch.store.append` writes it; here with
   pyarrow directly, without the per-file fsync, which only matters for a power cut).
   Then the named queries of :mod:`damwatch.query` and one cross-dam SQL joining two
   tables over every partition, each timed

   * *cold*: a fresh process, the fleet's files evicted from the page cache first
     (``posix_fadvise(DONTNEED)`` on each file; the folders' entries stay cached);
   * *warm*: the page cache warm, a fresh connection per query, as ``damwatch query``
     runs it (connect = the schema-version check and the views, then the query);
   * *hot*: the query again on an open connection.

2. **Orchestration.** The tiny twin inspected once by ``inspect_flow`` inside one Prefect
   server, then again three times as a scheduled or repeated run meets it: the
   inspection is on record and up to date (one flow run that hashes the flight, the dam
   file, params, weights and code and checks the outputs are there); and three times with
   ``force=True``: every task a cache hit, so its wall time is the Prefect flow and task
   machinery around the cached stages plus what the inspection always redoes (the cache
   keys hash the flight's files; the trend and the report are written afresh). The task
   runs' own times come from the Prefect API.

    python benchmarks/fleet.py --root /tmp/fleet --out benchmarks/results/fleet.json
    python benchmarks/fleet.py --dams 20 --epochs 4 --no-flow   # a quick look
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from _common import machine, write_result

from damwatch import store

FLEET_TABLES = ("targets", "alerts", "detections", "seepage")
"""The tables written for every dam and epoch."""
ZONES = ("spillway", "crest-road", "downstream-toe", "intake", "left-abutment")
RULES = {"spillway": "alarm", "crest-road": "allowed", "downstream-toe": "alarm", "intake": "warn"}
RULES_DEFAULT = "warn"

QUERIES: dict[str, str | None] = {
    "alerts_per_zone_per_month": None,
    "seepage_per_epoch": None,
    "pedestrian_hotspots": None,
    "cross_dam_sql": """
        WITH people AS (
            SELECT dam, epoch, count(*) AS people FROM targets WHERE kind = 'person' GROUP BY ALL
        ), wet AS (
            SELECT dam, epoch, sum(area_m2) AS seepage_m2 FROM seepage WHERE status = 'alarm' GROUP BY ALL
        )
        SELECT p.dam, count(*) AS flights, sum(people) AS people,
               sum(coalesce(seepage_m2, 0)) AS seepage_m2,
               corr(people, coalesce(seepage_m2, 0)) AS corr_people_seepage
        FROM people p LEFT JOIN wet w USING (dam, epoch)
        GROUP BY p.dam ORDER BY seepage_m2 DESC LIMIT 20
    """,
}
"""What is timed: the named queries by name (``None``) and one SQL across dams and tables."""


def epochs(n: int) -> list[str]:
    """``n`` weekly epoch ids from 2024-01-01 (Mondays)."""
    start = np.datetime64("2024-01-01")
    return [str(start + np.timedelta64(7 * i, "D")) for i in range(n)]


def _keys(dam: str, epoch: np.ndarray, producer: str) -> dict[str, Any]:
    n = len(epoch)
    return {
        "dam": pa.array([dam] * n, pa.string()),
        "epoch": pa.array(epoch.astype(str), pa.string()),
        "crs": pa.array(["EPSG:4544"] * n, pa.string()),
        "frame": pa.array(["local"] * n, pa.string()),
        "producer": pa.array([producer] * n, pa.string()),
    }


def _times(rng: np.random.Generator, epoch: np.ndarray) -> pa.Array:
    """Capture times within each flight (10:00 plus up to 20 minutes), ns."""
    t0 = epoch.astype("datetime64[ns]") + np.timedelta64(10, "h")
    offsets = rng.integers(0, 20 * 60 * 10**9, len(epoch)).astype("timedelta64[ns]")
    return pa.array(t0 + offsets, pa.timestamp("ns"))


def _labels(prefix: str, values: np.ndarray, width: int) -> pa.Array:
    return pa.array(np.char.add(prefix, np.char.zfill(values.astype(str), width)), pa.string())


def _images(rng: np.random.Generator, n: int, n_images: int = 180) -> pa.Array:
    names = np.char.add(
        np.char.add("DJI_", np.char.zfill(rng.integers(1, n_images, n).astype(str), 4)), "_W.JPG"
    )
    return pa.array(names, pa.string())


def _choice(
    rng: np.random.Generator, options: list[str] | tuple[str, ...], n: int, p: list[float] | None = None
) -> pa.Array:
    return pa.array(np.asarray(options)[rng.choice(len(options), n, p=p)], pa.string())


def _targets(rng: np.random.Generator, dam: str, epoch: np.ndarray) -> dict[str, Any]:
    n = len(epoch)
    cov = np.abs(rng.normal(0.02, 0.01, (n, 6)))
    x, y = rng.normal(0, 120, n), rng.normal(0, 40, n)
    return _keys(dam, epoch, "tf" + dam[-4:] + "a1b2c3") | {
        "time": _times(rng, epoch),
        "image": _images(rng, n),
        "target_id": _labels("T", rng.integers(0, 30, n), 3),
        "kind": _choice(rng, ["person", "vehicle"], n, [0.9, 0.1]),
        "method": _choice(rng, ["ray-surface", "laser"], n, [0.7, 0.3]),
        "X": x,
        "Y": y,
        "Z": rng.normal(35, 5, n),
        "cov_xx": cov[:, 0],
        "cov_xy": cov[:, 1] * 0.1,
        "cov_yy": cov[:, 2],
        "cov_zz": cov[:, 3],
        "cov_xz": cov[:, 4] * 0.1,
        "cov_yz": cov[:, 5] * 0.1,
        "ellipse_major_m": np.sqrt(cov[:, 0]) * 2.45,
        "ellipse_minor_m": np.sqrt(cov[:, 2]) * 2.0,
        "ellipse_azimuth_deg": rng.uniform(0, 180, n),
        "X_center": x + rng.normal(0, 0.2, n),
        "Y_center": y + rng.normal(0, 0.2, n),
        "Z_center": rng.normal(35.9, 5, n),
        "u_px": rng.uniform(0, 4000, n),
        "v_px": rng.uniform(0, 3000, n),
        "score": rng.uniform(0.3, 0.99, n),
        "range_m": rng.uniform(40, 160, n),
        "camera_X": x + rng.normal(0, 60, n),
        "camera_Y": y + rng.normal(0, 60, n),
        "camera_Z": rng.normal(110, 5, n),
    }


def _alerts(rng: np.random.Generator, dam: str, epoch: np.ndarray) -> dict[str, Any]:
    n = len(epoch)
    zones = np.asarray(ZONES)[rng.integers(0, len(ZONES), n)]
    rules = np.asarray([RULES.get(z, RULES_DEFAULT) for z in zones.tolist()], dtype=str)
    return _keys(dam, epoch, "tf" + dam[-4:] + "a1b2c3") | {
        "time": _times(rng, epoch),
        "image": _images(rng, n),
        "target_id": _labels("T", rng.integers(0, 30, n), 3),
        "kind": pa.array(["person"] * n, pa.string()),
        "method": pa.array(["ray-surface"] * n, pa.string()),
        "zone": pa.array(zones, pa.string()),
        "rule": pa.array(rules, pa.string()),
        "status": _choice(rng, ["inside", "boundary"], n, [0.8, 0.2]),
        "X": rng.normal(0, 120, n),
        "Y": rng.normal(0, 40, n),
        "Z": rng.normal(35, 5, n),
        "ellipse_major_m": rng.uniform(0.1, 0.6, n),
        "ellipse_minor_m": rng.uniform(0.05, 0.3, n),
        "ellipse_azimuth_deg": rng.uniform(0, 180, n),
    }


def _detections(rng: np.random.Generator, dam: str, epoch: np.ndarray) -> dict[str, Any]:
    n = len(epoch)
    x0, y0 = rng.uniform(0, 3950, n), rng.uniform(0, 2900, n)
    w, h = rng.uniform(8, 40, n), rng.uniform(16, 80, n)
    return _keys(dam, epoch, "m3f9c2d4e5a6") | {
        "image": _images(rng, n),
        "class_name": pa.array(["person"] * n, pa.string()),
        "class_id": np.zeros(n, np.int64),
        "x0_px": x0,
        "y0_px": y0,
        "x1_px": x0 + w,
        "y1_px": y0 + h,
        "score": rng.uniform(0.25, 0.99, n),
        "width_px": np.full(n, 4000, np.int64),
        "height_px": np.full(n, 3000, np.int64),
        "model": pa.array(["m3f9c2d4e5a6"] * n, pa.string()),
    }


def _outline(rng: np.random.Generator, x: float, y: float, r: float) -> str:
    """A closed polygon of 16-32 vertices round (x, y), as WKT."""
    k = int(rng.integers(16, 33))
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rr = r * rng.uniform(0.7, 1.3, k)
    pts = [f"{x + q * np.cos(t):.3f} {y + q * np.sin(t):.3f}" for q, t in zip(rr, a, strict=True)]
    return "POLYGON ((" + ", ".join([*pts, pts[0]]) + "))"


def _seepage(rng: np.random.Generator, dam: str, epoch: np.ndarray) -> dict[str, Any]:
    n = len(epoch)
    x, y = rng.normal(0, 100, n), rng.normal(-20, 10, n)
    area = rng.uniform(0.5, 40, n)
    images = [
        ";".join(f"DJI_{i:04d}_T.JPG" for i in rng.integers(1, 60, int(k))) for k in rng.integers(2, 7, n)
    ]
    return _keys(dam, epoch, "tf" + dam[-4:] + "a1b2c3") | {
        "id": _labels("S", rng.integers(0, 5, n), 1),
        "status": _choice(rng, ["alarm", "excluded"], n, [0.7, 0.3]),
        "zone": _choice(rng, ["downstream-face", "toe", "off-dam"], n),
        "images": pa.array(images, pa.string()),
        "outline_wkt": pa.array(
            [_outline(rng, a, b, np.sqrt(s / np.pi)) for a, b, s in zip(x, y, area, strict=True)], pa.string()
        ),
        "X": x,
        "Y": y,
        "Z": rng.normal(20, 3, n),
        "area_m2": area,
        "dt_mean_k": rng.uniform(-4, -1, n),
        "dt_min_k": rng.uniform(-8, -2, n),
        "score": rng.uniform(0.5, 1, n),
        "views": rng.integers(2, 8, n),
        "spread_xy_m": rng.uniform(0.05, 0.5, n),
        "spread_area_m2": rng.uniform(0.1, 3, n),
        "spread_dt_k": rng.uniform(0.1, 0.8, n),
    }


MAKERS = {"targets": _targets, "alerts": _alerts, "detections": _detections, "seepage": _seepage}
ROWS_PER_EPOCH = {"targets": (4, 25), "alerts": (0, 6), "detections": (5, 40), "seepage": (0, 5)}
"""Rows of each table per dam and epoch, uniform in [low, high)."""


def _write_dams(root: Path, dams: list[str], epoch_ids: list[str], seed: int) -> tuple[int, int, int]:
    """Every table of these dams' epochs, one part per dam, epoch and table; (files, rows, bytes)."""
    files = rows = size = 0
    epoch_days = np.array(epoch_ids, dtype="datetime64[D]")
    for dam in dams:
        rng = np.random.default_rng([seed, int(dam[3:])])
        for table in FLEET_TABLES:
            counts = rng.integers(*ROWS_PER_EPOCH[table], len(epoch_ids))
            epoch = np.repeat(epoch_days, counts)
            cols = MAKERS[table](rng, dam, epoch)
            whole = pa.table(cols, schema=store.TABLES[table].arrow)
            producer = cols["producer"][0].as_py() if len(whole) else "none"
            offsets = np.concatenate([[0], np.cumsum(counts)])
            for i, epoch_id in enumerate(epoch_ids):
                part = whole.slice(offsets[i], counts[i])
                folder = root / table / f"dam={dam}" / f"epoch={epoch_id}"
                folder.mkdir(parents=True, exist_ok=True)
                path = folder / f"part-{producer}.parquet"
                pq.write_table(part, path)
                files, rows, size = files + 1, rows + len(part), size + path.stat().st_size
    return files, rows, size


def write_fleet(root: Path, n_dams: int, n_epochs: int, *, seed: int = 0, workers: int = 2) -> dict[str, Any]:
    """Write the fleet's tables under ``root`` (emptied first); counts and wall time."""
    if root.exists():
        shutil.rmtree(root)
    dams = [f"dam{i:04d}" for i in range(n_dams)]
    epoch_ids = epochs(n_epochs)
    t0 = time.perf_counter()
    chunks = [dams[i::workers] for i in range(workers)]
    with ProcessPoolExecutor(workers) as pool:
        done = list(pool.map(_write_dams, [root] * workers, chunks, [epoch_ids] * workers, [seed] * workers))
    files, rows, size = (sum(c) for c in zip(*done, strict=True))
    return {
        "dams": n_dams,
        "epochs": n_epochs,
        "tables": list(FLEET_TABLES),
        "files": files,
        "rows": rows,
        "bytes": size,
        "write_s": round(time.perf_counter() - t0, 1),
    }


def evict(root: Path) -> int:
    """Drop the fleet's files from the page cache (``POSIX_FADV_DONTNEED``); how many."""
    n = 0
    for dirpath, _dirs, names in os.walk(root):
        for name in names:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            finally:
                os.close(fd)
            n += 1
    return n


def _sql(name: str) -> tuple[str, dict[str, Any]]:
    from damwatch.query import NAMED_QUERIES

    q = QUERIES[name]
    if q is None:
        return NAMED_QUERIES[name].sql, dict(NAMED_QUERIES[name].defaults)
    return q, {}


def time_query(root: Path, name: str, hot_repeats: int = 3) -> dict[str, Any]:
    """One query as ``damwatch query`` runs it — connect (each table it names brought up to
    date, its view made), then the SQL — and again on the open connection (hot)."""
    from damwatch.query import connect, referenced_tables

    sql, params = _sql(name)
    t0 = time.perf_counter()
    con = connect(root, referenced_tables(sql))
    t1 = time.perf_counter()
    frame = con.execute(sql, params).df()
    t2 = time.perf_counter()
    hot = []
    for _ in range(hot_repeats):
        t = time.perf_counter()
        con.execute(sql, params).df()
        hot.append(time.perf_counter() - t)
    con.close()
    return {
        "connect_s": round(t1 - t0, 3),
        "query_s": round(t2 - t1, 3),
        "total_s": round(t2 - t0, 3),
        "hot_query_s": round(statistics.median(hot), 3) if hot else None,
        "result_rows": len(frame),
    }


def _cold(root: Path, name: str) -> dict[str, Any]:
    """One query in a fresh interpreter, the fleet's files evicted from the page cache first."""
    import json

    evict(root)
    code = (
        "import json, sys; sys.path.insert(0, 'benchmarks'); import fleet; "
        f"print(json.dumps(fleet.time_query(fleet.Path({str(root)!r}), {name!r}, 0)))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    doc: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return doc


def _new_epoch(root: Path, dam: str, epoch: str) -> None:
    """One more inspection's rows at one dam, appended through the store as a flow does."""
    rng = np.random.default_rng(99)
    day = np.array([epoch], dtype="datetime64[D]")
    for table in FLEET_TABLES:
        n = int(rng.integers(*ROWS_PER_EPOCH[table])) or 1
        cols = MAKERS[table](rng, dam, np.repeat(day, n))
        rows = pa.table(cols, schema=store.TABLES[table].arrow).to_pandas()
        keys = {k: str(rows[k].iloc[0]) for k in ("dam", "epoch", "crs", "frame", "producer")}
        store.append(root, table, rows.drop(columns=list(keys)), **keys)


def bench_queries(root: Path, *, rebuild: bool) -> dict[str, Any]:
    """Snapshots made (first query of each table), cold, warm and hot queries, and the
    refresh after one new inspection."""
    from damwatch.query import SNAPSHOT_DIR, connect, snapshot_files

    out: dict[str, Any] = {}
    if rebuild:
        shutil.rmtree(root / SNAPSHOT_DIR, ignore_errors=True)
        build = {}
        for table in FLEET_TABLES:
            t0 = time.perf_counter()
            connect(root, {table}).close()
            build[table] = round(time.perf_counter() - t0, 1)
            print(f"snapshot of {table}: {build[table]} s", flush=True)
        out["snapshot_build_s"] = build
    out["snapshot"] = {
        t: {
            "files": len(snapshot_files(root, t)),
            "bytes": sum(p.stat().st_size for p in snapshot_files(root, t)),
        }
        for t in FLEET_TABLES
    }
    cold = {name: _cold(root, name) for name in QUERIES}
    warm_runs = {name: [time_query(root, name) for _ in range(3)] for name in QUERIES}
    out["queries"] = {}
    for name in QUERIES:
        runs = warm_runs[name]
        best = min(runs, key=lambda r: r["total_s"])
        out["queries"][name] = {
            "cold_total_s": cold[name]["total_s"],
            "cold_connect_s": cold[name]["connect_s"],
            "warm_total_s": round(statistics.median(r["total_s"] for r in runs), 3),
            "warm_connect_s": round(statistics.median(r["connect_s"] for r in runs), 3),
            "warm_query_s": round(statistics.median(r["query_s"] for r in runs), 3),
            "hot_query_s": best["hot_query_s"],
            "result_rows": best["result_rows"],
            "target_met": max(cold[name]["total_s"], statistics.median(r["total_s"] for r in runs)) <= 1.0,
        }
        print(f"{name}: {out['queries'][name]}", flush=True)
    # one more inspection at one dam: each table's snapshot refreshed (one bucket rewritten)
    _new_epoch(root, "dam0007", "2025-01-06")
    refresh = {}
    for table in FLEET_TABLES:
        t0 = time.perf_counter()
        connect(root, {table}).close()
        refresh[table] = round(time.perf_counter() - t0, 3)
    out["refresh_after_one_new_inspection_s"] = refresh
    out["after_new_inspection_total_s"] = {name: time_query(root, name, 0)["total_s"] for name in QUERIES}
    return out


def _stand_in_detector(folder: Path) -> Path | None:
    """An untrained model of the params' variant when the shipped one is missing (its
    boxes mean nothing; the flow's per-image detect tasks are what is timed); else None."""
    from damwatch.detect.model import build_model
    from damwatch.detect.weights import resolve_weights, state_tensors, write_tensors
    from damwatch.errors import DamwatchError
    from damwatch.params import Params

    p = Params().detect
    try:
        resolve_weights(p.predict.weights)
        return None
    except DamwatchError:
        pass
    path = folder / "stand-in-detector.safetensors"
    side = {"variant": p.variant, "scale": p.scale, "nc": 1, "imgsz": p.imgsz, "box_loss": p.box_loss}
    write_tensors(path, state_tensors(build_model(p.variant, p.scale, 1, seed=0), "model."), side)
    return path


def bench_flow(work: Path) -> dict[str, Any]:
    """The tiny twin inspected, then again three times, in one Prefect server; and Prefect's
    own cost of a cached task and of a subflow, from a flow of trivial cached tasks."""
    import asyncio
    from datetime import UTC, datetime

    from cli.prefect_server import configure_prefect

    if "prefect" not in sys.modules:  # a Prefect home of its own: its cache starts empty
        os.environ["PREFECT_HOME"] = str(work / "prefect-home")
        shutil.rmtree(work / "prefect-home", ignore_errors=True)
    configure_prefect()

    from cli.prefect_server import prefect_server
    from damwatch.dataset import DamData
    from damwatch.params import Params, SynthParams
    from damwatch.synth.twin import write_twin
    from flows.inspect import inspect_flow

    twin = work / "twin"
    if not DamData(twin).dam_config.is_file():
        write_twin(twin, SynthParams(seed=1))
    data = DamData(twin)
    epoch = data.epoch_ids()[0]
    results = work / "results"
    shutil.rmtree(results, ignore_errors=True)
    params = Params()
    stand_in = _stand_in_detector(work)
    if stand_in is not None:
        predict = params.detect.predict.model_copy(update={"weights": str(stand_in)})
        params = params.model_copy(update={"detect": params.detect.model_copy(update={"predict": predict})})
    with prefect_server():
        t0 = time.perf_counter()
        first = inspect_flow(data.dam_config, epoch, results, params)
        t1 = time.perf_counter()
        current = []
        for _ in range(3):
            since = datetime.now(UTC)
            t = time.perf_counter()
            recorded = inspect_flow(data.dam_config, epoch, results, params)
            current.append(time.perf_counter() - t)
        current_flows, current_tasks = asyncio.run(_runs_since(since))
        runs = []
        for _ in range(3):
            since = datetime.now(UTC)
            t = time.perf_counter()
            again = inspect_flow(data.dam_config, epoch, results, params, force=True)
            runs.append(time.perf_counter() - t)
        flows, tasks = asyncio.run(_runs_since(since))
        machinery = _machinery()
    wall = runs[-1]
    cached = [t for t in tasks if t["state"] == "Cached"]
    worked = [t for t in tasks if t["state"] != "Cached"]
    in_tasks = sum(t["seconds"] for t in worked)
    by_name: dict[str, dict[str, int]] = {}
    for t in tasks:
        name = t["name"].rsplit("-", 1)[0]  # Prefect names a task's runs <task>-<3 hex digits>
        by_name.setdefault(name, {}).setdefault(t["state"], 0)
        by_name[name][t["state"]] += 1
    stages = {n: st.get("seconds") for n, st in again["stages"].items()}
    per_task = machinery["cached_per_task_s"]
    return {
        "twin": "tiny, seed 1, one epoch",
        "detector": "stand-in (untrained; the shipped model is missing)" if stand_in else "shipped",
        "first_run_s": round(t1 - t0, 1),
        "first_status": first["status"],
        "up_to_date_runs_s": [round(r, 3) for r in current],
        "up_to_date_run": {
            "up_to_date": bool(recorded.get("up_to_date")),
            "flow_runs": len(current_flows),
            "task_runs": len(current_tasks),
        },
        "cached_runs_s": [round(r, 2) for r in runs],
        "last_run": {
            "wall_s": round(wall, 2),
            "status": again["status"],
            "stage_seconds": stages,
            "sfm_cached": again["stages"]["sfm"]["cached"],
            "flow_runs": flows,
            "task_runs": len(tasks),
            "task_runs_cached": len(cached),
            "task_runs_by_name_and_state": by_name,
            "seconds_in_tasks_that_ran": round(in_tasks, 2),
            "seconds_outside_tasks": round(wall - in_tasks, 2),
            "prefect_cost_estimate_s": round(per_task * (len(tasks) + len(flows)), 2),
        },
        "prefect_machinery": machinery,
        "target_met": current[-1] <= 1.0,
        "target_met_forced": wall <= 1.0,
    }


async def _runs_since(since: Any) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every flow run (the inspection and its stages' subflows) and task run started since."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterStartTime

    runs = FlowRunFilter(start_time=FlowRunFilterStartTime(after_=since))
    flows: list[Any] = []
    tasks: list[Any] = []
    async with get_client() as client:  # the API gives 200 at a time
        while page := await client.read_flow_runs(flow_run_filter=runs, limit=200, offset=len(flows)):
            flows.extend(page)
        while page := await client.read_task_runs(flow_run_filter=runs, limit=200, offset=len(tasks)):
            tasks.extend(page)
        names = {fid: (await client.read_flow(fid)).name for fid in {f.flow_id for f in flows}}
    flow_rows = [
        {"flow": names[f.flow_id], "seconds": round(f.total_run_time.total_seconds(), 2)} for f in flows
    ]
    wrappers = {f.parent_task_run_id for f in flows}  # the task run standing for a subflow call
    task_rows = [
        {
            "name": t.name,
            "state": t.state.name if t.state else "?",
            "seconds": t.total_run_time.total_seconds(),
        }
        for t in tasks
        if t.id not in wrappers
    ]
    return flow_rows, task_rows


def _machinery(n_subflows: int = 8, n_tasks: int = 8) -> dict[str, Any]:
    """A flow of ``n_subflows`` subflows of ``n_tasks`` trivial tasks each, cached as the
    damwatch tasks are (a key function, results persisted as JSON): run once to fill the
    cache, then timed with every task a cache hit, and with caching off."""
    import hashlib
    import uuid

    from prefect import flow, task

    from tasks.caching import RESULT_SERIALIZER

    salt = uuid.uuid4().hex  # a new cache for each benchmark run

    def key(_context: Any, parameters: dict[str, Any]) -> str:
        return hashlib.sha256(f"{salt}:{parameters['i']}".encode()).hexdigest()

    @task(cache_key_fn=key, persist_result=True, result_serializer=RESULT_SERIALIZER)
    def cached(i: int) -> dict[str, int]:
        return {"i": i}

    @task(persist_result=False)
    def plain(i: int) -> dict[str, int]:
        return {"i": i}

    @flow(persist_result=False)
    def stage(first: int, use_cache: bool) -> int:
        run = cached if use_cache else plain
        return sum(run(first + j)["i"] for j in range(n_tasks))

    @flow(persist_result=False)
    def whole(use_cache: bool) -> int:
        return sum(stage(k * n_tasks, use_cache) for k in range(n_subflows))

    whole(True)  # fills the cache
    out: dict[str, Any] = {"subflows": n_subflows, "tasks": n_subflows * n_tasks}
    for label, use_cache in (("cached", True), ("uncached", False)):
        t = time.perf_counter()
        whole(use_cache)
        wall = time.perf_counter() - t
        out[f"{label}_wall_s"] = round(wall, 2)
        out[f"{label}_per_task_s"] = round(wall / (n_subflows * n_tasks), 4)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dams", type=int, default=1000)
    ap.add_argument("--epochs", type=int, default=52)
    ap.add_argument("--root", type=Path, default=None, help="Tables folder (default: a temporary one).")
    ap.add_argument("--reuse", action="store_true", help="Keep the tables already under --root.")
    ap.add_argument("--keep-snapshots", action="store_true", help="Keep the query snapshots too.")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-flow", action="store_true", help="Leave the orchestration measurement out.")
    ap.add_argument("--no-queries", action="store_true", help="Leave the fleet's tables and queries out.")
    ap.add_argument("--work", type=Path, default=None, help="Folder for the flow's twin and results.")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/fleet.json"))
    args = ap.parse_args()
    doc: dict[str, Any] = {"machine": machine(), "load_average_start": os.getloadavg()}
    if not args.no_queries:
        root = args.root or Path(tempfile.mkdtemp(prefix="fleet-")) / "tables"
        reuse = args.reuse and root.is_dir()
        if reuse:
            files = sum(len(store.part_files(root, t)) for t in FLEET_TABLES)
            doc["fleet"] = {"dams": args.dams, "epochs": args.epochs, "files": files, "reused": True}
        else:
            doc["fleet"] = write_fleet(root, args.dams, args.epochs, workers=args.workers)
        print(f"fleet: {doc['fleet']}", flush=True)
        doc["load_average_queries"] = os.getloadavg()
        doc |= bench_queries(root, rebuild=not (reuse and args.keep_snapshots))
    if not args.no_flow:
        work = args.work or Path(tempfile.mkdtemp(prefix="fleet-flow-"))
        doc["load_average_flow"] = os.getloadavg()
        doc["orchestration"] = bench_flow(work)
        print(f"orchestration: {doc['orchestration']}", flush=True)
    doc["load_average_end"] = os.getloadavg()
    write_result(doc, args.out, default=str)


if __name__ == "__main__":
    main()
