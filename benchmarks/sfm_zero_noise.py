"""Registered camera centres against the truth on a zero-noise twin (every sensor σ = 0).

Writes a twin with exact metadata and GCP coordinates (``--profile``, default ``small``),
runs the sfm flow on it — GCP observations from the exact marker projections
(``gcp_list.txt``) and, separately, from the coded targets found in the images — and
compares every registered camera centre with the truth. What is left is the
reconstruction's own error: image resolution, feature localisation, and the
registration's extrapolation from the crest GCPs to the cameras.

    python benchmarks/sfm_zero_noise.py --work /tmp/zero --out benchmarks/results/sfm_zero_noise.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import centre_errors, machine, write_result

from cli.prefect_server import configure_prefect, prefect_server
from damwatch.dataset import DamData, EpochData, SfmOutputs
from damwatch.ingest.cameras import read_cameras
from damwatch.params import Params, SensorParams, load_params
from damwatch.sfm.gcps import read_gcp_table
from damwatch.sfm.observations import gcp_observations, marker_names
from damwatch.synth.truth import read_true_cameras
from damwatch.synth.twin import write_twin

os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="damwatch-prefect-"))
configure_prefect()


def camera_errors(twin: DamData, out: SfmOutputs) -> dict[str, Any]:
    """Registered camera centres (control_pairs.csv) against the true ones, metres."""
    with out.control_pairs.open() as fh:
        rows = list(csv.DictReader(fh))
    centres = np.array([[float(r[k]) for k in "XYZ"] for r in rows])
    truth = read_true_cameras(twin.truth.cameras)
    reg = json.loads(out.registration.read_text())
    return centre_errors([r["name"] for r in rows], centres, truth) | {
        "images": len(truth),
        "registration_mode": reg.get("registration_mode"),
        "registration_scale": reg.get("registration_scale"),
        "registration_level": reg.get("registration_level"),
        "mean_reprojection_error_px": reg["images"]["mean_reprojection_error_px"],
    }


def target_centring(twin: DamData, epoch: EpochData) -> dict[str, Any]:
    """The coded targets found in the images against their exact projections (gcp_list.txt), pixels."""
    table = read_cameras(epoch.images())
    names = marker_names(twin.gcp_file, read_gcp_table(twin.gcp_file))
    options = {"pixel_origin": "pixel_center", "max_distance_m": 5000.0}
    exact = {
        (o.image, o.gcp): (o.u_px, o.v_px) for o in gcp_observations("odm", epoch, table, names, **options)
    }
    found = gcp_observations("detect", epoch, table, names, **options)
    matched = [(o, exact[(o.image, o.gcp)]) for o in found if (o.image, o.gcp) in exact]
    d = np.array([[o.u_px - u, o.v_px - v] for o, (u, v) in matched])
    return {
        "exact_projections": len(exact),
        "found": len(found),
        "found_without_a_projection": len(found) - len(matched),
        "mean_px": d.mean(axis=0).tolist(),
        "rms_px": np.sqrt((d**2).mean(axis=0)).tolist(),
        "max_abs_px": np.abs(d).max(axis=0).tolist(),
    }


def main() -> None:
    from flows.sfm import sfm_flow

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/sfm_zero_noise.json"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--profile", default="small")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    base: Params = load_params(args.params)
    twin = DamData(args.work / f"exact-{args.profile}-{args.seed}")
    if not twin.truth.synth.is_file():
        write_twin(
            twin.path,
            base.synth.model_copy(
                update={"profile": args.profile, "seed": args.seed, "sensors": SensorParams().exact()}
            ),
        )
    epoch = twin.epoch(twin.epoch_ids()[0])
    results = {}
    for source in ("odm", "detect"):
        reg = base.sfm.registration.model_copy(update={"observations": source})
        params = base.model_copy(update={"sfm": base.sfm.model_copy(update={"registration": reg})})
        out = SfmOutputs(args.work / f"out-{args.profile}-{source}")
        t0 = time.perf_counter()
        with prefect_server():
            sfm_flow(epoch.path, twin.dam_config, out.path, params)
        results[source] = camera_errors(twin, out) | {"seconds": round(time.perf_counter() - t0, 1)}
        print(source, {k: results[source][k] for k in ("rmse_3d_m", "max_3d_m", "share_below_1cm")})
    doc = {
        "benchmark": "sfm_zero_noise",
        "machine": machine(),
        "twin": {"profile": args.profile, "seed": args.seed, "dam": base.synth.dam, "sensors": "exact"},
        "sfm_priors": {
            "prior_std_from_rtk": base.sfm.prior_std_from_rtk,
            "prior_std_floor_m": list(base.sfm.prior_std_floor_m),
        },
        "registration": {
            "mode": base.sfm.registration.mode,
            "level_sigma_arcsec": base.sfm.registration.level_sigma_arcsec,
        },
        "observations": results,
        "target_centring": target_centring(twin, epoch),
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
