"""Paper Fig. 18 on the twin: the SfM cloud against the laser scan, before and after, and the
SfM cloud's own noise against the twin's true surface.

Steps (each skipped when ``--work`` already holds its output):

1. ``damwatch synth --profile small`` → ``WORK/twin`` (one epoch, a laser scan);
2. ``damwatch sfm`` on it → ``WORK/sfm`` (the reconstruction aligned to the GNSS priors,
   registered to the GCPs, the fitted transformation);
3. ``damwatch compare --sfm WORK/sfm --scan …/scan.las --dam …/dam.yaml`` → ``WORK/compare``
   (``before``: the GNSS-only cloud through the fitted transformation; ``after``: the
   GCP-registered cloud; see :mod:`damwatch.compare.georef`);
4. the noise floor: every prepared point of the ``after`` cloud and of the scan against
   the twin's *true* surface (the epoch's scene mesh with its people, trees and rocks):
   the signed distance along the true surface's normal at the closest point (open3d's
   ``RaycastingScene.compute_closest_points``). If the cloud's only error were its own
   noise, the cloud-to-scan distances would be the difference of the two: the expected
   median |signed| is estimated by pairing each cloud point's truth distance with a
   random scan point's truth distance (an independent-noise convolution).

Writes ``benchmarks/results/compare_twin.json`` and
``compare_twin_histogram.{png,svg}`` (signed distances before and after, and the SfM
cloud against the truth).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._common import machine, write_result

RESULTS = Path("benchmarks/results")


def _damwatch(*args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "cli", *args], check=True)
    return time.perf_counter() - t0


def _read_fields(path: Path) -> dict[str, np.ndarray]:
    import open3d as o3d

    pc = o3d.t.io.read_point_cloud(str(path))
    out = {"points": pc.point["positions"].numpy().astype(np.float64)}
    for name in ("signed_m", "c2c_m", "region"):
        out[name] = pc.point[name].numpy().ravel().astype(np.float64)
    return out


def truth_distance(scene: Any, points: np.ndarray) -> np.ndarray:
    """Signed distance of points to the true mesh along its (upward) normal at the closest point, m."""
    import open3d as o3d

    shift = np.round(points.mean(axis=0), 0)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(
        o3d.core.Tensor((scene.vertices_m - shift).astype(np.float32)),
        o3d.core.Tensor(scene.triangles.astype(np.uint32)),
    )
    q = o3d.core.Tensor((points - shift).astype(np.float32))
    ans = rc.compute_closest_points(q)
    closest = ans["points"].numpy().astype(np.float64) + shift
    tri = ans["primitive_ids"].numpy().astype(np.int64)
    v = scene.vertices_m[scene.triangles[tri]]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[n[:, 2] < 0] *= -1
    return np.asarray(np.einsum("ij,ij->i", points - closest, n), dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/damwatch-compare-twin"))
    ap.add_argument("--profile", default="small")
    ap.add_argument("--out", type=Path, default=RESULTS / "compare_twin.json")
    args = ap.parse_args()
    from damwatch.compare.pipeline import distance_histogram
    from damwatch.compare.stats import summary
    from damwatch.dataset import CompareOutputs, DamData, SfmOutputs
    from damwatch.params import SynthParams
    from damwatch.synth.twin import build_world, epoch_id, plan_epoch

    work = args.work
    twin, sfm, cmp_out = DamData(work / "twin"), SfmOutputs(work / "sfm"), CompareOutputs(work / "compare")
    timings: dict[str, float] = {}
    if not twin.dam_config.is_file():
        timings["synth_s"] = _damwatch("synth", "--profile", args.profile, "--out", str(twin.path), "--quiet")
    epoch = twin.epoch(epoch_id(0))
    if not sfm.transform.is_file():
        timings["sfm_s"] = _damwatch(
            "sfm", "--epoch", str(epoch.path), "--dam", str(twin.dam_config), "--out", str(sfm.path)
        )
    if cmp_out.path.exists():
        shutil.rmtree(cmp_out.path)
    timings["compare_s"] = _damwatch(
        "compare",
        "--sfm",
        str(sfm.path),
        "--scan",
        str(epoch.scan_las),
        "--dam",
        str(twin.dam_config),
        "--out",
        str(cmp_out.path),
    )
    doc = json.loads(cmp_out.summary.read_text(encoding="utf-8"))

    params = SynthParams.model_validate(json.loads(twin.truth.synth.read_text(encoding="utf-8"))["params"])
    world = build_world(params)
    scene = plan_epoch(world, 0).scene  # the epoch's surface with its people and distractors
    after = _read_fields(cmp_out.distances_ply("after"))
    before = _read_fields(cmp_out.distances_ply("before"))
    cloud_truth = truth_distance(scene, after["points"])
    from damwatch.clouds.io import read_cloud
    from damwatch.compare.prepare import prepare_cloud
    from damwatch.params import CompareParams

    cp = CompareParams.model_validate(doc["settings"])
    raw = read_cloud(epoch.scan_las)
    scan = prepare_cloud(  # as the comparison prepared it
        raw.points_m,
        raw.colours,
        footprint=doc["footprint"],
        sor_k=cp.sor_k,
        sor_std_ratio=cp.sor_std_ratio,
        vegetation=cp.vegetation,
        vegetation_options={
            "max_height_m": cp.vegetation_max_height_m,
            "cell_m": cp.vegetation_cell_m,
            "ground_percentile": cp.ground_percentile,
            "excess_green_min": cp.excess_green_min,
        },
        label="scan",
    ).points_m
    scan_truth = truth_distance(scene, scan)
    rng = np.random.default_rng(0)
    paired = cloud_truth - rng.choice(scan_truth, size=len(cloud_truth))
    expected = summary(paired)
    table = {}
    for stage in ("before", "after"):
        s = doc[stage]
        table[stage] = {
            k: {
                f: s[k]["overall"][f]
                for f in (
                    "n_points",
                    "median_m",
                    "median_abs_m",
                    "rms_m",
                    "p95_m",
                    "share_within_0.10_m",
                    "share_within_0.20_m",
                )
            }
            for k in ("c2c", "signed", "m3c2")
        }
    figures = distance_histogram(
        {
            "before (GNSS only + transformation)": before["signed_m"],
            "after (GCP registration)": after["signed_m"],
            "after, against the true surface": cloud_truth,
        },
        args.out.with_name(args.out.stem + "_histogram"),
        limit_m=0.5,
        xlabel="signed distance along the normal, m",
        title=f"twin {params.dam}/{params.profile}: SfM cloud against the laser scan",
    )
    after_signed = doc["after"]["signed"]["overall"]
    result = {
        "benchmark": "compare_twin",
        "twin": {"dam": params.dam, "profile": params.profile, "seed": params.seed, "epoch": epoch.id},
        "definitions": {
            "before": doc["before"]["definition"],
            "after": doc["after"]["definition"],
            "projection_only": doc["projection_only"],
            "noise_floor": "the after cloud's signed distance to the twin's true surface; expected "
            "cloud-to-scan figures: that minus an independently drawn (prepared) scan point's distance "
            "to the true surface",
        },
        "preparation": {k: doc[k]["preparation"] for k in ("before", "after")},
        "table": table,
        "after_by_region_signed": doc["after"]["signed"],
        "noise_floor": {
            "cloud_vs_truth": summary(cloud_truth),
            "scan_vs_truth": summary(scan_truth),
            "expected_cloud_vs_scan": expected,
        },
        "check": {
            "after_median_abs_signed_m": after_signed["median_abs_m"],
            "expected_median_abs_m": expected["median_abs_m"],
            "difference_m": after_signed["median_abs_m"] - expected["median_abs_m"],
            "within_a_few_cm": abs(after_signed["median_abs_m"] - expected["median_abs_m"]) < 0.03,
        },
        "figures": [str(p) for p in figures] + doc["before"]["figures"] + doc["after"]["figures"],
        "timings_s": timings,
        "machine": machine(),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
