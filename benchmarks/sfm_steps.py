"""Wall time per image of each SfM step (extraction, matching, mapping) on twin flights.

For each profile, takes (or first writes, with ``python -m cli synth``) a twin under
``--data/<profile>``, reconstructs its first epoch with :func:`damwatch.sfm.reconstruct.reconstruct`
from the RGB JPEGs and GNSS priors (the metadata's RTK antenna position projected with the
dam's CRS, plus the lever arm turned by the grid heading), and reports seconds per image
of each step together with the result: images registered, mean reprojection error and
camera-centre errors against ``truth/cameras.csv``. Writes JSON.

    python benchmarks/sfm_steps.py --data /tmp/twins --out benchmarks/results/sfm_steps.json
    python benchmarks/sfm_steps.py --data /tmp/twins --profiles tiny --out /tmp/sfm_tiny.json
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap
import yaml
from _common import machine, write_result

from damwatch.camera import h20t_wide
from damwatch.dataset import DamData
from damwatch.ingest import read_dji_metadata
from damwatch.params import SfmParams
from damwatch.projection import Projection
from damwatch.sfm.reconstruct import ImageInput, read_report, reconstruct

STEPS = ("screening", "extraction", "matching", "mapping", "alignment", "prior_ba", "final_ba", "export")


def ensure_twin(data: Path, profile: str, seed: int) -> Path:
    """The twin folder of a profile, written with the CLI if it is not there yet."""
    twin = data / profile
    if DamData(twin).truth.synth.is_file():
        return twin
    print(f"writing the {profile} twin into {twin} (minutes for 'small')", flush=True)
    cmd = [sys.executable, "-m", "cli", "synth", "--profile", profile, "--seed", str(seed)]
    subprocess.run([*cmd, "--out", str(twin), "--quiet"], check=True)
    return twin


def flight_inputs(twin: Path) -> tuple[list[ImageInput], np.ndarray, dict[str, np.ndarray], str]:
    """Images with priors (prior frame), the offset, true centres (prior frame), the epoch."""
    dam = DamData(twin)
    synth = json.loads(dam.truth.synth.read_text())
    lever = np.asarray(synth["params"]["sensors"]["lever_arm_m"], dtype=float)
    projection = Projection.from_spec(yaml.safe_load(dam.dam_config.read_text())["projection"])
    epoch = synth["epochs"][0]
    paths = sorted(dam.epoch(epoch).rgb.glob("*.JPG"))
    meta = [read_dji_metadata(p) for p in paths]
    lat, lon = np.array([m.lat_deg for m in meta]), np.array([m.lon_deg for m in meta])
    e, n = projection.forward(lat, lon)
    gamma = projection.convergence_deg(lat, lon)
    centres = []
    for k, m in enumerate(meta):
        a = math.radians(float(m.flight_yaw_deg or 0.0) - gamma[k])
        body = np.array([[math.sin(a), math.cos(a), 0.0], [math.cos(a), -math.sin(a), 0.0], [0.0, 0.0, -1.0]])
        centres.append(np.array([e[k], n[k], float(m.abs_alt_m or 0.0)]) + lever @ body)
    offset = np.asarray(np.round(np.mean(centres, axis=0)), dtype=np.float64)
    images = []
    for p, m, c in zip(paths, meta, centres, strict=True):
        if m.width is None or m.height is None:
            raise SystemExit(f"{p}: no image size in the JPEG")
        images.append(ImageInput(p, h20t_wide().scaled(m.width, m.height), c - offset))
    names = {dam.image_key(epoch, p.name) for p in paths}
    with dam.truth.cameras.open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["image"] in names]
    te, tn = projection.forward([float(r["lat"]) for r in rows], [float(r["lon"]) for r in rows])
    truth = {
        Path(r["image"]).name: np.array([te[k], tn[k], float(r["h"])]) - offset for k, r in enumerate(rows)
    }
    return images, offset, truth, epoch


def bench(twin: Path, params: SfmParams, workdir: Path) -> dict[str, Any]:
    images, offset, truth, epoch = flight_inputs(twin)
    t0 = time.perf_counter()
    model = reconstruct(
        images, workdir, params, offset_m=offset, log=lambda line: print(" ", line, flush=True)
    )
    total = time.perf_counter() - t0
    report = read_report(workdir)
    timings = report["timings_s"]
    n = len(images)
    names, centres = model.centres_m()
    err = centres - np.array([truth[k] for k in names])
    dist = np.linalg.norm(err, axis=1)
    cam = images[0].camera
    return {
        "epoch": epoch,
        "images": n,
        "image_size": [cam.width, cam.height],
        "matcher": report["counts"]["matcher"],
        "features_per_image": round(report["counts"]["features_mean"], 1),
        "verified_pairs": report["counts"]["verified_pairs"],
        "seconds": {k: round(timings.get(k, 0.0), 3) for k in STEPS} | {"total": round(total, 3)},
        "seconds_per_image": {k: round(timings.get(k, 0.0) / n, 4) for k in STEPS}
        | {"total": round(total / n, 4)},
        "registered": len(model.views),
        "registered_fraction": round(len(model.views) / n, 4),
        "points": len(model.points_m),
        "mean_reprojection_error_px": round(report["counts"]["mean_reprojection_error_px"], 4),
        "centre_error_vs_truth_m": {
            "rms_3d": round(float(np.sqrt(np.mean(dist**2))), 4),
            "max_3d": round(float(dist.max()), 4),
            "rms_east_north_up": [round(float(v), 4) for v in np.sqrt(np.mean(err**2, axis=0))],
            "mean_east_north_up": [round(float(v), 4) for v in err.mean(axis=0)],
        },
        "centres_vs_priors": report["counts"].get("centres_vs_priors"),
        "unregistered": model.unregistered,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="cache folder of twins, one per profile")
    ap.add_argument("--out", type=Path, required=True, help="JSON to write")
    ap.add_argument("--profiles", nargs="+", default=["tiny", "small"])
    ap.add_argument("--seed", type=int, default=1, help="twin seed (when a twin must be written)")
    ap.add_argument("--threads", type=int, default=SfmParams().num_threads)
    ap.add_argument("--matcher", choices=["auto", "exhaustive", "spatial"], default=SfmParams().matcher)
    ap.add_argument(
        "--workdir", type=Path, default=None, help="keep the SfM outputs here (default: temporary)"
    )
    args = ap.parse_args()
    params = SfmParams(num_threads=args.threads, matcher=args.matcher)
    results = {}
    for profile in args.profiles:
        twin = ensure_twin(args.data, profile, args.seed)
        print(f"{profile}: reconstructing {twin}", flush=True)
        if args.workdir is not None:
            results[profile] = bench(twin, params, args.workdir / profile)
        else:
            with tempfile.TemporaryDirectory(prefix=f"sfm-{profile}-") as tmp:
                results[profile] = bench(twin, params, Path(tmp))
        summary = {k: results[profile][k] for k in ("images", "seconds_per_image", "registered")}
        print(profile, json.dumps(summary), flush=True)
    doc = {
        "benchmark": "sfm_steps",
        "machine": machine(),
        "pycolmap": str(pycolmap.__version__),
        "params": params.model_dump(mode="json"),
        "profiles": results,
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
