"""Target localisation on the twin: the remeasurement protocol and the fence, for case1 and case2.

For each dam: a ``small`` twin (written if the folder does not hold one), its epoch
reconstructed and registered by the sfm flow (the UAV-coordinate-based transform), then

* the paper's remeasurement protocol (Tables 1, 6, 7): every GCP measured by laser from
  ``--per-gcp`` random positions, with the fitted transform and with the true one (the
  noise floor), per-GCP mean |ΔX|, |ΔY|, |ΔXY|, |ΔZ| and the ratio fitted / floor;
* the same for the people's footpoints in the oblique shots (box lower end → ray → the
  epoch's laser-scan DEM);
* the localise flow with the fence on that epoch: how many seeded people in alarm zones
  were alerted, how many on the crest road were (should be none), the alerts and dwell
  records, and the wall time.

    python benchmarks/remeasure.py --work /tmp/remeasure --out benchmarks/results/remeasure.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import pandas as pd
from _common import machine, write_result

from cli.prefect_server import configure_prefect, prefect_server
from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData, EpochData, SfmOutputs
from damwatch.fence.zones import Fence
from damwatch.params import Params, load_params
from damwatch.synth.remeasure import remeasurement_report
from damwatch.synth.twin import label_owners, write_twin
from damwatch.transform.io import read_transform

SUMMARY_KEYS = (
    "mean_abs_dxy_m",
    "mean_abs_dz_m",
    "floor_mean_abs_dxy_m",
    "floor_mean_abs_dz_m",
    "ratio_dxy",
    "ratio_dz",
    "n_measurements",
)
"""What the summary shows of the GCPs' and the footpoints' remeasurement."""

os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="damwatch-prefect-"))
configure_prefect()


def _twin(work: Path, dam: str, params: Params) -> Path:
    folder = work / f"{dam}-small"
    if not DamData(folder).truth.synth.is_file():
        write_twin(
            folder, params.synth.model_copy(update={"dam": dam, "profile": "small", "epochs": 1, "seed": 1})
        )
    return folder


def _fence_check(twin: Path, out: Path) -> dict[str, Any]:
    """Seeded people against the alerts: by their true zone, were they alerted?"""
    dam = DamData(twin)
    fence = Fence.from_zones(load_dam_config(dam.dam_config).fence_zones)
    people = pd.read_csv(dam.truth.targets).query("kind == 'person'")
    rules = dict(zip(people["id"], fence.locate(people[["X", "Y", "Z"]].to_numpy()).rule, strict=True))
    owners = label_owners(twin)
    targets = pd.read_csv(out / "targets.csv", dtype={"epoch": str})
    alerts = pd.read_csv(out / "alerts.csv", dtype={"epoch": str})

    def who(rows: pd.DataFrame) -> pd.Series:
        keys = zip(rows["epoch"], rows["target_id"], strict=True)
        return pd.Series([owners.get(k) for k in keys], index=rows.index)

    inside = alerts[alerts["status"] == "inside"]
    footpoints = targets[targets["method"] == "footpoint"]
    per_person = []
    for pid in sorted(set(who(footpoints))):
        rows = inside[who(inside) == pid]
        per_person.append(
            {
                "person": pid,
                "true_rule": rules[pid],
                "sightings": int((who(footpoints) == pid).sum()),
                "alerts_inside": {str(k): int(v) for k, v in rows["rule"].value_counts().items()},
            }
        )
    alarm = [p for p in per_person if p["true_rule"] == "alarm"]
    crest = [p for p in per_person if p["true_rule"] == "allowed"]
    return {
        "people_seen": len(per_person),
        "in_alarm_zones": len(alarm),
        "in_alarm_zones_alerted": sum(1 for p in alarm if p["alerts_inside"].get("alarm", 0) > 0),
        "on_crest_road": len(crest),
        "on_crest_road_alerted": sum(1 for p in crest if p["alerts_inside"]),
        "per_person": per_person,
        "alerts": alerts.groupby(["zone", "rule", "status"])
        .size()
        .rename("n")
        .reset_index()
        .to_dict("records"),
        "dwell": pd.read_csv(out / "dwell.csv").to_dict("records"),
    }


def run_dam(dam: str, work: Path, params: Params, per_gcp: int) -> dict[str, Any]:
    from flows.localise import localise_flow
    from flows.sfm import sfm_flow

    twin = _twin(work, dam, params)
    data = DamData(twin)
    epoch = data.epoch(data.epoch_ids()[0]).path
    sfm_out = SfmOutputs(work / f"{dam}-sfm")
    t0 = time.perf_counter()
    if not sfm_out.transform.is_file():
        sfm_flow(epoch, data.dam_config, sfm_out.path, params)
    sfm_s = time.perf_counter() - t0
    fitted, _, doc = read_transform(sfm_out.transform)
    t0 = time.perf_counter()
    rem = remeasurement_report(
        twin,
        fitted,
        per_gcp=per_gcp,
        seed=0,
        lever_arm_m=params.ingest.lever_arm_m,
        localise=params.localise,
    )
    rem_s = time.perf_counter() - t0
    loc_out = work / f"{dam}-localise"
    t0 = time.perf_counter()
    # the twin's true boxes: this measures placing people, not finding them (detect_end_to_end.py)
    labels = EpochData(epoch).labels_if_any()
    summary = localise_flow(
        epoch, data.dam_config, sfm_out.transform, loc_out, params, labels=labels, detector=False
    )
    loc_s = time.perf_counter() - t0
    return {
        "twin": str(twin),
        "transform": {
            "model": doc["model"],
            "height_order": doc["parameters"].get("anomaly_order"),
            "file": str(sfm_out.transform),
        },
        "remeasure": rem,
        "fence": _fence_check(twin, loc_out),
        "localise": {
            "images_used": summary.images_used,
            "targets": summary.targets,
            "by_method": dict(summary.by_method),
            "unlocated": len(summary.unlocated),
        },
        "seconds": {
            "sfm_flow": round(sfm_s, 1),
            "remeasure": round(rem_s, 1),
            "localise_flow": round(loc_s, 1),
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True, help="folder for the twins and the flows' outputs")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/remeasure.json"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--per-gcp", type=int, default=10)
    ap.add_argument("--dams", nargs="+", default=["case1", "case2"])
    args = ap.parse_args()
    params = load_params(args.params)
    args.work.mkdir(parents=True, exist_ok=True)
    with prefect_server():
        results = {dam: run_dam(dam, args.work, params, args.per_gcp) for dam in args.dams}
    doc = {
        "benchmark": "remeasure",
        "machine": machine(),
        "target_ratio": 1.15,
        "dams": results,
        "summary": {
            dam: {
                "gcps": {k: r["remeasure"][k] for k in SUMMARY_KEYS},
                "pedestrians": {k: r["remeasure"]["pedestrians"].get(k) for k in SUMMARY_KEYS},
                "fence": {
                    k: r["fence"][k]
                    for k in (
                        "in_alarm_zones",
                        "in_alarm_zones_alerted",
                        "on_crest_road",
                        "on_crest_road_alerted",
                    )
                },
            }
            for dam, r in results.items()
        },
    }
    write_result(doc, args.out, default=str)
    print(json.dumps(doc["summary"], indent=2))


if __name__ == "__main__":
    main()
