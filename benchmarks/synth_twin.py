"""Render time of the digital twin per image at each profile, on this machine.

For each profile, renders a few of the epoch's images end to end — RGB with people and
GCP boards, thermal, metadata and JPEG/TIFF writing — and reports seconds per image and
the planned number of images (so the time of a whole epoch follows). Writes JSON.

    python benchmarks/synth_twin.py --out benchmarks/results/synth_twin.json
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from _common import machine, write_result

from damwatch.dataset import DamData
from damwatch.params import SynthParams
from damwatch.synth.twin import build_world, plan_epoch, render_epoch

IMAGES = {"tiny": 6, "small": 3, "full": 1}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--profiles", nargs="+", default=list(IMAGES))
    args = ap.parse_args()
    results = {}
    for profile in args.profiles:
        params = SynthParams(profile=profile)  # type: ignore[arg-type]
        t0 = time.perf_counter()
        world = build_world(params)
        content = plan_epoch(world, 0)
        t_plan = time.perf_counter() - t0
        # a mix: nadir first, then obliques/inspection as the flight has them
        shots = content.captures[: IMAGES[profile]]
        with tempfile.TemporaryDirectory() as tmp:
            t1 = time.perf_counter()
            render_epoch(
                world,
                replace(content, captures=shots),
                DamData(Path(tmp)),
                log=lambda _line: None,
                scan=False,
            )
            t_render = time.perf_counter() - t1
            t2 = time.perf_counter()
            render_epoch(world, replace(content, captures=[]), DamData(Path(tmp)), log=lambda _line: None)
            t_scan = time.perf_counter() - t2
        cam = world.profile.rgb_camera()
        per_image = t_render / len(shots)
        results[profile] = {
            "image_size": [cam.width, cam.height],
            "thermal_size": [world.profile.thermal_camera().width, world.profile.thermal_camera().height],
            "planned_images_per_epoch": len(content.captures),
            "images_timed": len(shots),
            "seconds_world_and_plan": round(t_plan, 3),
            "seconds_per_image": round(per_image, 3),
            "seconds_laser_scan": round(t_scan, 3),
            "estimated_seconds_per_epoch": round(t_plan + per_image * len(content.captures) + t_scan, 1),
        }
        print(profile, results[profile])
    doc = {
        "benchmark": "synth_twin",
        "machine": machine(),
        "profiles": results,
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
