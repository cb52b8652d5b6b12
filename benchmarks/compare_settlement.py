"""The epoch change on the twin's laser scans: a crest settlement of known size, found or not.

For each settlement amount, two scans of the twin's dam (``synth.settlement``: the crest
between X = −15 and 15 m settles, tapering over 5 m), from the same three stations at
the ``--profile``'s angular step (``small``: 0.2°), with independent scanner noise and
vegetation and grass returns; then :func:`damwatch.compare.pipeline.epoch_change` with the
``compare`` defaults (the ``tiny`` profile's 0.5° scan needs ``cylinder_radius_m`` 1 and
``core_spacing_m`` 1, as in ``tests/test_compare_twin.py``). Scored against the true
settlement at each core point: the median M3C2 over the fully settled stretch against
the amount and its level of detection, the share of significant core points where nothing
moved, and the significant areas with where they lie.

Usage: ``.venv/bin/python benchmarks/compare_settlement.py [--profile small]
[--amounts 0.01 0.02 0.05 0.10]`` → ``benchmarks/results/compare_settlement.json`` and
``compare_settlement_map.{png,svg}`` (the change map of the largest amount).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._common import machine, write_result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="small", choices=("tiny", "small", "full"))
    ap.add_argument("--amounts", type=float, nargs="+", default=[0.01, 0.02, 0.05, 0.10])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/compare_settlement.json"))
    args = ap.parse_args()
    from damwatch.clouds.io import Cloud
    from damwatch.compare.pipeline import change_map, epoch_change
    from damwatch.params import CompareParams, SettlementParams, SynthParams
    from damwatch.synth.scan import default_stations, simulate_scan
    from damwatch.synth.settlement import settled, settlement_m
    from damwatch.synth.twin import SCAN_STEP_DEG, _regions, build_world, seeded_rng

    params = CompareParams()
    if args.profile == "tiny":
        params = params.model_copy(update={"cylinder_radius_m": 1.0, "core_spacing_m": 1.0})
    base = SynthParams(profile=args.profile)
    world = build_world(base)
    g = world.geometry
    stations = default_stations(world.scene, angular_step_deg=SCAN_STEP_DEG[args.profile])
    x, y0, y1 = g.crest_length_m / 2 + 5, g.upstream_toe_y_m - 5, g.downstream_toe_y_m + 5
    footprint = [(-x, y0), (x, y0), (x, y1), (-x, y1)]
    empty = np.zeros((0, 3), np.uint8)
    first = simulate_scan(world.scene, stations, seeded_rng(base.seed, 8, 0))
    runs: list[dict[str, Any]] = []
    last = None
    for amount in args.amounts:
        sp = SettlementParams(epoch=1, amount_m=amount)
        t0 = time.perf_counter()
        second = simulate_scan(settled(world.scene, sp, 1), stations, seeded_rng(base.seed, 8, 1))
        change = epoch_change(
            Cloud(first.points_m, empty, "epoch 0", len(first.points_m)),
            Cloud(second.points_m, empty, "epoch 1", len(second.points_m)),
            params,
            footprint=footprint,
            regions=_regions(g),
        )
        wall = time.perf_counter() - t0
        r = change.m3c2
        truth = settlement_m(g, sp, r.core_m[:, 0], r.core_m[:, 1])
        ok = np.isfinite(r.distance_m)
        full, still = ok & (truth >= amount - 1e-9), ok & (truth == 0)
        lod = float(np.median(r.lod_m[full]))
        median = float(np.median(r.distance_m[full]))
        areas = change.areas
        outside = [a for a in areas if not (-20.5 < a["centre_m"][0] < 20.5 and abs(a["centre_m"][1]) < 8.5)]
        runs.append(
            {
                "amount_m": amount,
                "core_points": int(ok.sum()),
                "fully_settled_core_points": int(full.sum()),
                "median_m3c2_fully_settled_m": median,
                "median_lod_fully_settled_m": lod,
                "error_m": median + amount,
                "within_lod": abs(median + amount) <= lod,
                "share_significant_fully_settled": float(r.significant[full].mean()),
                "share_significant_where_nothing_moved": float(r.significant[still].mean()),
                "median_m3c2_where_nothing_moved_m": float(np.median(r.distance_m[still])),
                "areas": areas,
                "areas_away_from_the_settlement": len(outside),
                "by_region": change.document()["m3c2"],
                "wall_s": wall,
            }
        )
        last = change
        print(
            f"{amount:.2f} m: median {median:+.4f} m (LoD {lod:.4f}), {len(areas)} area(s), "
            f"{len(outside)} elsewhere, {100 * runs[-1]['share_significant_where_nothing_moved']:.1f} % "
            "significant where nothing moved",
            flush=True,
        )
    figures: list[str] = []
    if last is not None:
        stem = args.out.with_name(args.out.stem + "_map")
        figures = [
            str(p)
            for p in change_map(
                last, stem, limit_m=0.15, title=f"twin {args.profile}: crest settled {args.amounts[-1]:.2f} m"
            )
        ]
    doc = {
        "benchmark": "compare_settlement",
        "profile": args.profile,
        "scan_step_deg": SCAN_STEP_DEG[args.profile],
        "scan_points": len(first.points_m),
        "settlement": {"x_from_m": -15.0, "x_to_m": 15.0, "taper_m": 5.0, "epoch": 1},
        "compare": params.model_dump(mode="json"),
        "runs": runs,
        "figures": figures,
        "machine": machine(),
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
