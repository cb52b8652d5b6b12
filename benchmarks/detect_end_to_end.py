"""Benchmark: people found by the detector on a twin flight, located and fenced — next to
the same flight with the twin's true boxes.

Usage::

    python benchmarks/detect_end_to_end.py --work /tmp/e2e --out benchmarks/results/detect_end_to_end.json \
        [--profile small] [--seed 11] [--image-width 4056] [--weights data/models/detector.safetensors]

A twin flight (``--profile``, a seed no test uses; ``--image-width`` 4056 renders it at the
H20T wide camera's own resolution, where people are as big as the real camera shows them)
is written once (``WORK/twin-<profile>-<seed>[-<width>]``); its people and
distractors (posts, bushes, boulders) are known. The localise flow runs twice on it with
the twin's true transform (so that only finding people differs): once with the detector
(``detect.predict``: sliced, the shipped model unless ``--weights``), once with the true
boxes (``EPOCH/labels``). Scored:

* detection (:func:`damwatch.detect.score.match_flight`): recall of the true boxes (IoU ≥
  0.5, and the looser "a detection's centre lies in the box, 2 px margin") by size band
  (``sqrt(w·h)`` < 16, 16–32, ≥ 32 px), precision at the operating threshold;
* the fence: of the people whose true place is in an alarm zone and who are in at least
  one image, the share alerted (an ``inside``/``alarm`` alert on a target that is them),
  and the alerts on targets that are nobody — split into those within 2 m of a true
  distractor (caused by it) and the rest.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from _common import machine, write_result

from cli.prefect_server import configure_prefect, prefect_server
from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData, LocaliseOutputs
from damwatch.detect.score import match_flight, recall_by_size
from damwatch.detect.weights import model_hash, read_sidecar, resolve_weights
from damwatch.fence.zones import Fence
from damwatch.params import load_params
from damwatch.synth.twin import label_owners, write_twin

os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="damwatch-prefect-"))
configure_prefect()


def fence_scores(
    out: LocaliseOutputs, owner: dict[str, str], truth: pd.DataFrame, fence: Fence, reach_m: float = 1.5
) -> dict[str, Any]:
    """The people in alarm zones alerted (within ``reach_m`` of where they stand), the
    inside alerts on people on allowed ground, and every alert on nobody with its cause."""
    people = truth[truth["kind"] == "person"]
    targets = pd.read_csv(out.table("targets", ".csv"))
    alerts = pd.read_csv(out.table("alerts", ".csv"))
    seen = {owner[t] for t in targets["target_id"] if t in owner}
    where = {r.id: (r.X, r.Y) for r in people.itertuples()}
    rule = dict(zip(people["id"], fence.locate(people[["X", "Y", "Z"]].to_numpy()).rule, strict=True))
    in_alarm = {p for p in seen if rule.get(p) == "alarm"}
    every_in_alarm = {p for p, r in rule.items() if r == "alarm"}
    inside = alerts[(alerts["status"] == "inside") & (alerts["rule"] == "alarm")]
    alerted = set()
    for a in inside.itertuples():
        person = owner.get(a.target_id)
        if person is not None and np.hypot(a.X - where[person][0], a.Y - where[person][1]) <= reach_m:
            alerted.add(person)
    on_allowed = {p for p in seen if rule.get(p) == "allowed"}
    allowed_inside = alerts[
        (alerts["status"] == "inside") & alerts["target_id"].map(lambda t: owner.get(t) in on_allowed)
    ]
    on_nobody = alerts[alerts["kind"].eq("person") & ~alerts["target_id"].isin(owner)]
    causes = truth[truth["kind"].isin(["person", "distractor", "gcp"])]
    false_alerts = []
    for a in on_nobody.itertuples():
        d = np.hypot(causes["X"].to_numpy() - a.X, causes["Y"].to_numpy() - a.Y)
        k = int(np.argmin(d)) if len(d) else -1
        near = k >= 0 and d[k] <= 2.0
        false_alerts.append(
            {
                "image": a.image,
                "target_id": a.target_id,
                "zone": a.zone,
                "rule": a.rule,
                "status": a.status,
                "X": round(float(a.X), 2),
                "Y": round(float(a.Y), 2),
                "cause": str(causes["kind"].iloc[k]) if near else "nothing within 2 m",
                "cause_id": str(causes["id"].iloc[k]) if near else None,
                "distance_m": round(float(d[k]), 2) if k >= 0 else None,
            }
        )
    by_cause: dict[str, int] = {}
    for f in false_alerts:
        by_cause[f["cause"]] = by_cause.get(f["cause"], 0) + 1
    return {
        "people_in_alarm_zones": len(every_in_alarm),
        "seen_in_alarm_zones": len(in_alarm),
        "alerted_in_alarm_zones": len(in_alarm & alerted),
        "not_alerted": sorted(in_alarm - alerted),
        "alarm_reach_m": reach_m,
        "share_alerted": len(in_alarm & alerted) / len(in_alarm) if in_alarm else None,
        "people_on_allowed_ground": len(on_allowed),
        "inside_alerts_on_allowed_people": len(allowed_inside),
        "alerts": len(alerts),
        "false_alerts": len(on_nobody),
        "false_alerts_by_cause": by_cause,
        "false_alert_list": false_alerts,
    }


def main() -> None:
    from damwatch.ingest.cameras import read_cameras
    from flows.localise import localise_flow

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/detect_end_to_end.json"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--profile", default="small")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--image-width", type=int, default=None)
    ap.add_argument("--weights", type=Path, default=None)
    args = ap.parse_args()
    params = load_params(args.params)
    width = f"-{args.image_width}" if args.image_width else ""
    twin = DamData(args.work / f"twin-{args.profile}-{args.seed}{width}")
    t0 = time.perf_counter()
    if not twin.truth.synth.is_file():
        synth = {"profile": args.profile, "seed": args.seed, "epochs": 1, "image_width": args.image_width}
        write_twin(twin.path, params.synth.model_copy(update=synth))
    render_s = time.perf_counter() - t0
    epoch = twin.epoch(twin.epoch_ids()[0])
    weights = resolve_weights(args.weights or params.detect.predict.weights)
    truth_t = twin.truth.transform
    cfg = load_dam_config(twin.dam_config)
    truth = pd.read_csv(twin.truth.targets)
    people, distractors = truth[truth["kind"] == "person"], truth[truth["kind"] == "distractor"]
    boxes = pd.read_csv(twin.truth.boxes)
    sizes = {
        r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in read_cameras(epoch.images()).records
    }
    fence = Fence.from_zones(cfg.fence_zones)
    runs: dict[str, Any] = {}
    with prefect_server():
        for source in ("detector", "true_labels"):
            out = LocaliseOutputs(args.work / f"localise-{source}{width}")
            t0 = time.perf_counter()
            summary = localise_flow(
                epoch.path, twin.dam_config, truth_t, out.path, params, tables=out.tables,
                labels=epoch.labels if source == "true_labels" else None, weights=weights,
            )  # fmt: skip
            seconds = time.perf_counter() - t0
            row: dict[str, Any] = {"seconds": round(seconds, 1), "targets": summary.targets}
            if source == "true_labels":
                owner = {k[1]: v for k, v in label_owners(twin.path).items()}
            else:
                m = match_flight(Path(str(summary.labels)), boxes, sizes)
                owner = m.owner
                row |= {
                    "detections": m.detections,
                    "true_boxes": len(m.boxes),
                    "precision_iou50": len(owner) / m.detections if m.detections else None,
                    "recall_iou50": float(m.boxes["found"].mean()) if len(m.boxes) else None,
                    "recall_centre": float(m.boxes["centre_hit"].mean()) if len(m.boxes) else None,
                    "recall_by_size": recall_by_size(m.boxes),
                    "seconds_per_image": summary.detect.seconds_per_image if summary.detect else None,
                }
            row["fence"] = fence_scores(out, owner, truth[truth["epoch"] == epoch.id], fence)
            runs[source] = row
            print(source, row, flush=True)
    side = read_sidecar(weights)
    doc = {
        "benchmark": "detect_end_to_end",
        "machine": machine(),
        "load_average_end": os.getloadavg(),
        "twin": {
            "profile": args.profile,
            "seed": args.seed,
            "image_width": args.image_width,
            "dam": params.synth.dam,
            "render_s": round(render_s, 1),
        },
        "images": len(sizes),
        "true_people_boxes": len(boxes),
        "people": len(people),
        "distractors": len(distractors),
        "model": {
            "weights": str(args.weights or params.detect.predict.weights),
            "hash": model_hash(weights),
            "variant": side.get("variant"),
            "scale": side.get("scale"),
            "imgsz": side.get("imgsz"),
        },
        "predict": params.detect.predict.model_dump(mode="json"),
        "transform": "the twin's true transform (finding people is what differs)",
        "runs": runs,
    }
    write_result(doc, args.out, default=str)


if __name__ == "__main__":
    main()
