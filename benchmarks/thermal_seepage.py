"""Benchmark: the stated seepage criterion on the thermal twin — what it finds, where, how fast.

Usage::

    python benchmarks/thermal_seepage.py --out benchmarks/results/thermal_seepage.json \\
        [--flights case1:1,case1:2,case1:3,case2:1,case2:2] [--grid-reps 3] [--series case1:4] \\
        [--confirm case1:31,case2:32,case1:33] [--skip flights,grid,series,confirm]

Parts (``params.yaml``'s ``thermal:`` criterion unchanged, nothing tuned to the twin):

* **flights** — tiny-profile twin flights (one epoch each), through the product's path:
  wide images' metadata + the twin's true transform → poses, the twin's laser scan as
  surface, :func:`damwatch.thermal.fuse.detect_flight`. Per flight: recall of the seeded
  seepage patches seen in at least one image (centre inside the frame, 10 % margin),
  precision of the alarms, centroid errors (metres), alarms at cool spots, damp hollows,
  wet soil and the drainage channel (should be none), time per image.
* **grid** — the detection limit: one seepage patch of each area × ΔT (3 repeats at
  random places on the downstream face) in a nadir H20T image (640×512) from 60 m over
  the face, on the full background (texture, shadows, wet soil, vignetting, drift, NETD);
  found when an alarm region's centroid lies within 1 m (or the patch's semi-minor
  axis) of the patch centre. Plot: ``thermal_detection_limit.png``.
* **series** — a three-epoch twin (S01 grows ×1.3 a month, S02 appears, S03 vanishes):
  the trend's classes and S01's growth rate against the truth (0.30 per 30 days).
* **confirm** — the confirmation rule (``alarm_min_views``): the same detections fused
  with one view enough for an alarm (the rule before) and with two (the default), on
  three-epoch twins of both dams that no test uses: recall, false alarms, alarms at cool
  ground that is not seepage, and what became ``unconfirmed``.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from _common import machine, write_result

from damwatch.camera import Pose, h20t_thermal, project
from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData
from damwatch.ingest.cameras import read_cameras
from damwatch.localise.surface import Surface
from damwatch.params import Params, SynthParams
from damwatch.plots import figure, save
from damwatch.synth.thermal import CoolPatch, ThermalConditions, render_thermal
from damwatch.synth.twin import build_world, plan_epoch, write_twin
from damwatch.thermal.camera import ThermalCamera
from damwatch.thermal.criterion import detect_cold
from damwatch.thermal.flight import pose_thermal_images
from damwatch.thermal.fuse import ImageSeepage, anomalies_frame, detect_image, fuse_flight
from damwatch.thermal.place import Zones, pixel_footprints, place_regions
from damwatch.thermal.read import read_thermal_folder
from damwatch.transform.io import read_transform
from damwatch.trend.series import trend_of

P = Params()
AREAS_M2 = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
DELTAS_K = (-0.5, -1.0, -1.5, -2.0, -3.0, -5.0)


def _truth(dam: DamData) -> pd.DataFrame:
    doc = json.loads(dam.truth.seepage.read_text(encoding="utf-8"))
    rows = []
    for f in doc["features"]:
        ring = np.asarray(f["geometry"]["coordinates"][0])[:-1]
        rows.append(f["properties"] | {"X": float(ring[:, 0].mean()), "Y": float(ring[:, 1].mean())})
    return pd.DataFrame(rows)


def _detect_images(dam: DamData, epoch: str) -> tuple[list[ImageSeepage], list[Any], Zones]:
    """Every thermal image of an epoch through the criterion and placed on the dam (not fused)."""
    ep = dam.epoch(epoch)
    folder = read_thermal_folder(ep.thermal, P.thermal)
    table = read_cameras(ep.images())
    transform, _, _ = read_transform(dam.truth.transform)
    posed = pose_thermal_images(
        folder.images,
        table.records,
        transform,
        ThermalCamera.from_params(P.thermal.camera),
        lever_arm_m=P.ingest.lever_arm_m,
    )
    surface = Surface.read(
        ep.scan_ply, cell_m=P.localise.surface_cell_m, fill_distance_m=P.localise.surface_fill_distance_m
    )
    zones = Zones.from_config(load_dam_config(dam.dam_config))
    images = [detect_image(v, surface, P.thermal, zones) for v in posed.views]
    return images, posed.views, zones


def _detect_epoch(dam: DamData, epoch: str) -> tuple[pd.DataFrame, list[dict[str, Any]], list[Any]]:
    """:func:`_detect_images` fused with ``params.yaml``'s rule."""
    images, views, zones = _detect_images(dam, epoch)
    flight = fuse_flight(images, P.thermal, zones)
    return anomalies_frame(flight.anomalies), flight.per_image, views


def _seen(p: pd.Series, views: list[Any]) -> bool:
    for v in views:
        uv, depth, _ = project(v.intrinsics, v.pose, np.array([[p["X"], p["Y"], p["Z"]]]))
        w, h = v.intrinsics.width, v.intrinsics.height
        if depth[0] > 0 and 0.1 * w < uv[0, 0] < 0.9 * w and 0.1 * h < uv[0, 1] < 0.9 * h:
            return True
    return False


def _score_flight(
    an: pd.DataFrame, truth: pd.DataFrame, views: list[Any], epoch: str, zgrid: Any
) -> dict[str, Any]:
    here = truth[truth["epoch"] == epoch].copy()
    here["Z"] = [float(zgrid(x, y)) for x, y in zip(here["X"], here["Y"], strict=True)]
    alarms = an[an["status"] == "alarm"]
    seep = here[here["kind"] == "seepage"]
    found, errors, per_patch = 0, [], []
    matched_alarms: set[str] = set()
    n_seen = 0
    for _, p in seep.iterrows():
        seen = _seen(p, views)
        n_seen += seen
        d = np.hypot(alarms["X"] - p["X"], alarms["Y"] - p["Y"]).to_numpy()
        radius = max(1.0, math.sqrt(p["area_m2"] / math.pi))
        hit = bool(d.size and d.min() <= radius)
        if hit:
            k = int(np.argmin(d))
            matched_alarms.add(str(alarms.iloc[k]["id"]))
            errors.append(float(d[k]))
            found += seen
        per_patch.append(
            {
                "name": p["name"],
                "area_m2": p["area_m2"],
                "delta_k": p["delta_k"],
                "seen": seen,
                "found": hit,
                "centroid_error_m": float(d.min()) if hit else None,
                "area_found_m2": float(alarms.iloc[int(np.argmin(d))]["area_m2"]) if hit else None,
            }
        )
    not_seepage = {}
    for kind in ("cool_spot", "damp_hollow", "wet_soil"):
        spots = here[here["kind"] == kind]
        n = 0
        for _, p in spots.iterrows():
            r = 1.5 * math.sqrt(p["area_m2"] / math.pi)
            n += int((np.hypot(alarms["X"] - p["X"], alarms["Y"] - p["Y"]) < r).sum())
        not_seepage[kind] = {"present": len(spots), "alarms": n}
    false = alarms[~alarms["id"].isin(matched_alarms)]
    return {
        "seepage_patches": len(seep),
        "seen": n_seen,
        "found_of_seen": found,
        "recall_seen": found / n_seen if n_seen else None,
        "alarms": len(alarms),
        "true_alarms": len(matched_alarms),
        "precision": len(matched_alarms) / len(alarms) if len(alarms) else None,
        "false_alarms": false[["id", "X", "Y", "area_m2", "dt_mean_k", "views"]].round(3).to_dict("records"),
        "centroid_error_m": {
            "median": float(np.median(errors)) if errors else None,
            "max": float(np.max(errors)) if errors else None,
        },
        "alarms_at_not_seepage": not_seepage,
        "by_status": an["status"].value_counts().to_dict(),
        "excluded_in_drain": int((an["zone"] == "toe drain").sum()),
        "patches": per_patch,
    }


def flights(specs: list[str], work: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    seconds: list[float] = []
    for spec in specs:
        dam_name, seed = spec.split(":")
        root = work / f"{dam_name}_{seed}"
        sp = SynthParams(seed=int(seed), dam=dam_name, epochs=1)
        t0 = time.perf_counter()
        write_twin(root, sp)
        t_twin = time.perf_counter() - t0
        dam = DamData(root)
        world = build_world(sp)
        epoch = dam.epoch_ids()[0]
        an, per_image, views = _detect_epoch(dam, epoch)
        seconds += [r["seconds"] for r in per_image]
        res = _score_flight(an, _truth(dam), views, epoch, world.scene.surface_height)
        res |= {
            "images": len(per_image),
            "seconds_twin": t_twin,
            "seconds_per_image_median": float(np.median([r["seconds"] for r in per_image])),
        }
        out[spec] = res
        print(spec, {k: res[k] for k in ("seen", "found_of_seen", "alarms", "true_alarms", "precision")})
    agg_seen = sum(r["seen"] for r in out.values())
    agg_found = sum(r["found_of_seen"] for r in out.values())
    agg_alarms = sum(r["alarms"] for r in out.values())
    agg_true = sum(r["true_alarms"] for r in out.values())
    errs = [
        p["centroid_error_m"] for r in out.values() for p in r["patches"] if p["centroid_error_m"] is not None
    ]
    return {
        "per_flight": out,
        "recall_seen": agg_found / agg_seen if agg_seen else None,
        "precision": agg_true / agg_alarms if agg_alarms else None,
        "centroid_error_m": {
            "median": float(np.median(errs)),
            "p90": float(np.percentile(errs, 90)),
            "max": float(max(errs)),
        },
        "alarms_at_not_seepage": {
            k: sum(r["alarms_at_not_seepage"][k]["alarms"] for r in out.values())
            for k in ("cool_spot", "damp_hollow", "wet_soil")
        },
        "seconds_per_thermal_image": {
            "median": float(np.median(seconds)),
            "p90": float(np.percentile(seconds, 90)),
            "n": len(seconds),
            "image_px": "320x256 (tiny profile)",
        },
    }


def grid(reps: int, seed: int = 11) -> dict[str, Any]:
    sp = SynthParams(seed=seed, profile="small", seepage={"varied": 0})
    world = build_world(sp)
    content = plan_epoch(world, 0)
    others = [p for p in content.patches if p.kind != "seepage"]  # keep the cool ground that is not seepage
    scene = content.scene
    surface = Surface.from_mesh(world.scene.vertices_m, world.scene.triangles)
    cam = h20t_thermal()
    g = world.geometry
    half = g.crest_width_m / 2
    face = (half + 0.3 * (g.downstream_toe_y_m - half), g.downstream_toe_y_m - 2.0)
    zones = Zones.from_config(load_dam_config(load_dam_config_from_world(world)))
    rng = np.random.default_rng(seed)
    found = np.zeros((len(AREAS_M2), len(DELTAS_K)))
    false_alarms = 0
    images = 0
    seconds: list[float] = []
    cond = ThermalConditions.for_epoch(sp.seepage, 0)
    for i, area in enumerate(AREAS_M2):
        for j, delta in enumerate(DELTAS_K):
            for _ in range(reps):
                aspect = float(rng.uniform(1.3, 2.2))
                b = math.sqrt(area / (math.pi * aspect))
                for _ in range(200):  # on the dam's face, not on the valley's flank by the toe
                    x = float(rng.uniform(-g.crest_length_m / 3, g.crest_length_m / 3))
                    y = float(rng.uniform(*face))
                    xs = np.array([x - aspect * b - 1, x, x + aspect * b + 1])
                    on_face = np.abs(world.scene.surface_height(xs, np.full(3, y)) - g.section_z(y)) < 0.05
                    if on_face.all():
                        break
                z = float(world.scene.surface_height(x, y))
                patch = CoolPatch(
                    "S", "seepage", (x, y, z), (aspect * b, b), float(rng.uniform(-15, 15)), delta
                )
                centre = np.array([x + rng.uniform(-5, 5), y + rng.uniform(-4, 4), z + 60.0])
                pose = Pose.from_gimbal(centre, float(rng.uniform(0, 360)), -90.0)
                r = render_thermal(
                    scene,
                    cam,
                    pose,
                    [patch, *others],
                    seed=seed,
                    noise_rng=rng,
                    conditions=cond,
                    offset_k=float(rng.normal(0, 0.3)),
                )
                t0 = time.perf_counter()
                fp = pixel_footprints(surface, cam, pose)
                t = np.where(r.material == 0, np.nan, r.celsius.astype(np.float64))
                det = detect_cold(
                    t, P.thermal, pixel_area_m2=fp.area_m2, gsd_m=fp.gsd_m, valid=np.isfinite(fp.area_m2)
                )
                placed = place_regions("g", det, fp, surface, cam, pose, zones)
                seconds.append(time.perf_counter() - t0)
                images += 1
                alarms = [q for q in placed if q.status == "alarm"]
                radius = max(1.0, b)
                hit = [q for q in alarms if math.hypot(q.centroid_m[0] - x, q.centroid_m[1] - y) <= radius]
                found[i, j] += bool(hit)
                false_alarms += len(alarms) - len(hit)
        print(f"grid area {area} m²: {found[i] / reps}")
    share = found / reps
    with figure() as (fig, ax):
        im = ax.imshow(share, origin="lower", cmap="viridis", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(DELTAS_K)), [f"{d:g}" for d in DELTAS_K])
        ax.set_yticks(range(len(AREAS_M2)), [f"{a:g}" for a in AREAS_M2])
        ax.set_xlabel("ΔT at the patch centre, K")
        ax.set_ylabel("patch area, m²")
        ax.set_title(f"Share of seeded patches found ({reps} each; H20T 640×512 from 60 m)")
        ax.grid(False)
        for (ii, jj), v in np.ndenumerate(share):
            ax.text(jj, ii, f"{v:.2f}", ha="center", va="center", color="w" if v < 0.6 else "k", fontsize=8)
        fig.colorbar(im, ax=ax, label="share found")
        files = save(fig, Path("benchmarks/results/thermal_detection_limit"))
    return {
        "areas_m2": list(AREAS_M2),
        "deltas_k": list(DELTAS_K),
        "share_found": share.round(3).tolist(),
        "reps": reps,
        "images": images,
        "false_alarms_on_the_dam": false_alarms,
        "gsd_m": 60.0 / cam.fx,
        "seconds_per_image_640x512": {
            "median": float(np.median(seconds)),
            "p90": float(np.percentile(seconds, 90)),
        },
        "figure": [str(f) for f in files],
    }


def load_dam_config_from_world(world: Any) -> Any:
    """The dam.yaml the twin writes for this world (written to a temporary folder)."""
    from damwatch.synth.twin import _dam_yaml

    d = DamData(Path(tempfile.mkdtemp(prefix="dw-thermal-")))
    d.path.mkdir(parents=True, exist_ok=True)
    _dam_yaml(world, d)
    return d.dam_config


def series(spec: str, work: Path) -> dict[str, Any]:
    dam_name, seed = spec.split(":")
    root = work / f"series_{dam_name}_{seed}"
    write_twin(root, SynthParams(seed=int(seed), dam=dam_name, epochs=3))
    dam = DamData(root)
    frames = []
    for e in dam.epoch_ids():
        an, _, _ = _detect_epoch(dam, e)
        frames.append(an.assign(epoch=e, dam="d"))
    tr = trend_of(pd.concat(frames, ignore_index=True), P.trend)
    truth = _truth(dam)
    epochs = dam.epoch_ids()
    classes: dict[str, Any] = {}
    rows = tr.table
    for name, epoch in (("S01", epochs[2]), ("S02", epochs[1]), ("S03", epochs[0])):
        p = truth[(truth["name"] == name) & (truth["epoch"] == epoch)].iloc[0]
        r = rows[rows["epoch"] == epoch]
        d = np.hypot(r["X"] - p["X"], r["Y"] - p["Y"]).to_numpy()
        track = str(r.iloc[int(np.argmin(d))]["anomaly"]) if d.size and d.min() < 1.5 else None
        classes[name] = {
            "track": track,
            "classes": rows[rows["anomaly"] == track][["epoch", "class", "area_m2"]].to_dict("records")
            if track
            else None,
        }
    s01 = classes["S01"]["track"]
    g = tr.anomalies.set_index("anomaly").loc[s01] if s01 else None
    expected = {
        "S01": ["new", "growing", "growing"],
        "S02": ["new", "persisting"],
        "S03": ["new", "vanished", "vanished"],
    }
    ok = {n: [c["class"] for c in (classes[n]["classes"] or [])] == expected[n] for n in expected}
    return {
        "twin": spec,
        "classes": classes,
        "expected": expected,
        "classified_correctly": ok,
        "s01_growth_per_30d": None if g is None else float(g["growth_per_30d"]),
        "s01_growth_sigma": None if g is None else float(g["growth_sigma"]),
        "s01_true_growth_per_30d": 0.3,
        "s01_within_1_sigma": None
        if g is None
        else bool(abs(g["growth_per_30d"] - 0.3) <= g["growth_sigma"]),
        "s01_within_2_sigma": None
        if g is None
        else bool(abs(g["growth_per_30d"] - 0.3) <= 2 * g["growth_sigma"]),
        "tracks": int(tr.summary["tracks"]),
        "summary": tr.summary,
    }


def confirmation(specs: list[str], work: Path) -> dict[str, Any]:
    """Alarms on one view (``alarm_min_views`` 1, the rule before) against two (the default).

    The same detections fused both ways on three-epoch twins no test uses: recall of the
    seen seepage patches, alarms, false alarms (not at a seeded patch) and alarms at cool
    ground that is not seepage, per rule; what the second rule made ``unconfirmed``.
    """
    rules = {"one_view": 1, "two_views": 2}
    per_series: dict[str, Any] = {}
    for spec in specs:
        dam_name, seed = spec.split(":")
        sp = SynthParams(seed=int(seed), dam=dam_name, epochs=3)
        root = work / f"confirm_{dam_name}_{seed}"
        write_twin(root, sp)
        dam, world, truth = DamData(root), build_world(sp), _truth(DamData(root))
        epochs: dict[str, Any] = {}
        for epoch in dam.epoch_ids():
            images, views, zones = _detect_images(dam, epoch)
            epochs[epoch] = {}
            for name, k in rules.items():
                fused = fuse_flight(images, P.thermal.model_copy(update={"alarm_min_views": k}), zones)
                an = anomalies_frame(fused.anomalies)
                score = _score_flight(an, truth, views, epoch, world.scene.surface_height)
                unconfirmed = an[an["status"] == "unconfirmed"]
                epochs[epoch][name] = {
                    key: score[key]
                    for key in ("seen", "found_of_seen", "alarms", "true_alarms", "alarms_at_not_seepage")
                } | {
                    "false_alarms": len(score["false_alarms"]),
                    "false_alarm_list": score["false_alarms"],
                    "unconfirmed": len(unconfirmed),
                    "unconfirmed_list": unconfirmed[
                        ["id", "X", "Y", "area_m2", "dt_mean_k", "views", "covering"]
                    ]
                    .round(3)
                    .to_dict("records"),
                }
            print(
                spec,
                epoch,
                {
                    n: {k: v for k, v in r.items() if not k.endswith("_list")}
                    for n, r in epochs[epoch].items()
                },
            )
        per_series[spec] = epochs
    totals: dict[str, Any] = {}
    for name in rules:
        rows = [e[name] for series in per_series.values() for e in series.values()]
        seen = sum(r["seen"] for r in rows)
        alarms = sum(r["alarms"] for r in rows)
        totals[name] = {
            "epochs": len(rows),
            "seen_patches": seen,
            "found": sum(r["found_of_seen"] for r in rows),
            "recall_seen": sum(r["found_of_seen"] for r in rows) / seen if seen else None,
            "alarms": alarms,
            "false_alarms": sum(r["false_alarms"] for r in rows),
            "precision": sum(r["true_alarms"] for r in rows) / alarms if alarms else None,
            "alarms_at_not_seepage": {
                kind: sum(r["alarms_at_not_seepage"][kind]["alarms"] for r in rows)
                for kind in ("cool_spot", "damp_hollow", "wet_soil")
            },
            "unconfirmed": sum(r["unconfirmed"] for r in rows),
        }
    return {"series": specs, "rules": rules, "totals": totals, "per_series": per_series}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/thermal_seepage.json"))
    ap.add_argument("--flights", default="case1:1,case1:2,case1:3,case2:1,case2:2")
    ap.add_argument("--grid-reps", type=int, default=3)
    ap.add_argument("--series", default="case1:4")
    ap.add_argument(
        "--confirm", default="case1:31,case2:32,case1:33", help="three-epoch twins for the confirmation rule"
    )
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: flights,grid,series,confirm")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    doc: dict[str, Any] = {"machine": machine(), "criterion": P.thermal.model_dump(mode="json")}
    if args.out.is_file():
        doc = json.loads(args.out.read_text(encoding="utf-8")) | doc
    with tempfile.TemporaryDirectory(prefix="dw-thermal-bench-") as tmp:
        work = Path(tmp)
        if "flights" not in skip:
            doc["flights"] = flights(args.flights.split(","), work)
            write_result(doc, args.out, default=str)
        if "grid" not in skip:
            doc["detection_limit"] = grid(args.grid_reps)
            write_result(doc, args.out, default=str)
        if "series" not in skip:
            doc["series"] = series(args.series, work)
            write_result(doc, args.out, default=str)
        if "confirm" not in skip:
            doc["confirmation"] = confirmation(args.confirm.split(","), work)
    write_result(doc, args.out, default=str)


if __name__ == "__main__":
    main()
