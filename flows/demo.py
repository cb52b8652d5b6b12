"""``damwatch demo``: the main job on the digital twin.

1. The twin: a ``tiny`` flight over the ``case1`` dam with its truth (``synth``).
2. The ``inspect`` flow on it (:mod:`flows.inspect`): metadata → pycolmap reconstruction
   → registration to the crest GCPs found in the images → the UAV-coordinate-based
   transformation from every registered camera (and the GCP-coordinate-based one from
   the GCPs alone) → people located and fenced → seepage from the thermal images → the
   cloud against the laser scan → the seepage trend → the report page.
3. Both transformations scored against the twin's truth at random points over the flight
   volume, by height above the crest: the paper's Fig. 5 (table, JSON and PNG/SVG figure);
   and the remeasurement protocol against the noise floor.
"""

from __future__ import annotations

import json
import shutil
from typing import Any

import numpy as np
import pandas as pd

from damwatch.atomic import write_json_atomic
from damwatch.damconfig import load_dam_config
from damwatch.dataset import DemoOutputs, EpochRun, InspectionOutputs
from damwatch.detect.outputs import load_summary as load_detect_summary
from damwatch.fence.outputs import FenceCounts
from damwatch.localise.outputs import load_summary as load_localise_summary
from damwatch.params import Params, SynthParams
from damwatch.plots import error_by_height
from damwatch.synth.remeasure import remeasurement_report
from damwatch.synth.scene import DamGeometry
from damwatch.synth.truth import read_true_cameras
from damwatch.synth.twin import write_twin
from damwatch.transform.accuracy import accuracy_by_height, volume_points
from damwatch.transform.io import read_transform
from damwatch.trend.outputs import load_summary as load_trend_summary
from flows.inspect import inspect_flow
from tasks.caching import code_hash

__all__ = ["run_demo"]

_FITS = {"transform": "UAV-based", "transform_gcp": "GCP-only"}


def _twin(out: DemoOutputs, synth: SynthParams) -> tuple[dict[str, Any], bool]:
    """The demo's twin: written once, reused while its params and the twin's code are the same.

    Returns the twin's ``synth.json`` and whether it was reused.
    """
    stamp = {"params": synth.model_dump(mode="json"), "code": code_hash("damwatch.synth.twin")}
    twin = out.twin
    recorded = json.loads(out.twin_record.read_text(encoding="utf-8")) if out.twin_record.is_file() else None
    if recorded == stamp and twin.truth.synth.is_file():
        return json.loads(twin.truth.synth.read_text(encoding="utf-8")), True
    if twin.path.exists():
        shutil.rmtree(twin.path)  # the demo's own twin, of other params or code
    summary = write_twin(twin.path, synth)
    write_json_atomic(stamp, out.twin_record)
    return summary, False


def run_demo(out: DemoOutputs, params: Params) -> list[str]:
    """Run the demo under ``out``; return the summary lines it prints."""
    out.path.mkdir(parents=True, exist_ok=True)
    twin = out.twin
    summary, reused = _twin(out, params.synth.model_copy(update={"epochs": params.demo.flights}))
    dam = InspectionOutputs(out.results, load_dam_config(twin.dam_config).name)
    inspections = [inspect_flow(twin.dam_config, e, out.results, params) for e in summary["epochs"]]
    epoch = twin.epoch(summary["epochs"][0])
    inspection = inspections[0]
    run = dam.epoch(epoch.id)
    reg = json.loads(run.sfm.registration.read_text())
    sfm = inspection["stages"]["sfm"]

    truth, _, _ = read_transform(twin.truth.transform)
    centres = np.array(list(read_true_cameras(twin.truth.cameras).values()))
    crest_z = DamGeometry.preset(params.synth.dam).crest_z_m
    volume = volume_points(truth, centres, crest_z, 2000, np.random.default_rng(params.synth.seed))
    fits: dict[str, dict[str, Any]] = {}
    for key, path in (("transform", run.sfm.transform), ("transform_gcp", run.sfm.transform_gcp)):
        if path.is_file():
            fitted, _, _ = read_transform(path)
            fits[key] = accuracy_by_height(fitted, volume)
    write_json_atomic({"fits": fits, "points": len(volume.local_m)} | params.provenance(), out.accuracy)
    figure = error_by_height(
        {_FITS[k]: v for k, v in fits.items()},
        out.figure("error_by_height"),
        title="paper Fig. 5 on the twin",
    )

    g = reg["registration"]["report"]["summary"][0] if "registration" in reg else None
    gcps = (
        f"{g['n']} GCPs, RMSE {1000 * g['rmse_planar_m']:.0f} mm planar, "
        f"{1000 * g['rmse_Z_m']:.0f} mm vertical"
        if g
        else "none"
    )
    lines = [
        f"damwatch demo — digital twin {summary['dam']}/{summary['profile']} (seed {summary['seed']}"
        f"{', reused' if reused else ''}): {len(inspections)} flights, "
        f"{summary['images_per_epoch']} images each",
        *(_inspection_line(i, dam) for i in inspections),
        "",
        f"the first flight, {epoch.id}:",
        f"sfm: {sfm['registered']} of {sfm['images']} images registered, mean reprojection error "
        f"{reg['images']['mean_reprojection_error_px']:.2f} px",
        f"  registration to the crest GCPs ({reg.get('registration_mode', '-')}): {gcps}",
        "",
        "transformation against the truth over the flight volume (paper Fig. 5), RMSE mm:",
        *_accuracy_table(fits, len(volume.local_m)),
    ]
    lines.append(f"  table {out.accuracy.name}, figure {figure[0].relative_to(out.path)} (and .svg)")
    if run.sfm.transform.is_file():
        lines += ["", *_stage_lines(out, run, inspection, params)]
    if dam.trend.summary.is_file():
        t = load_trend_summary(dam.trend)
        lines.append(f"seepage trend over {len(t.epochs)} flights: {t.tracks} anomalies; last: {t.classes()}")
    warning = (reg.get("prior_check") or {}).get("warning")
    if warning:
        lines += ["", f"warning: {warning}"]
    return lines


def _accuracy_table(fits: dict[str, dict[str, Any]], n: int) -> list[str]:
    """The Fig. 5 table: overall and per height band, planar and vertical RMSE of each fit."""
    if not fits:
        return ["  (no transformation was fitted)"]
    head = f"  {'height above crest':<20}{'n':>6}" + "".join(f"{_FITS[k] + ' XY':>14}{'Z':>7}" for k in fits)

    def row(label: str, n: int, cells: list[dict[str, Any]]) -> str:
        values = "".join(
            f"{1000 * c['rmse_planar_m']:>14.0f}{1000 * c['rmse_vertical_m']:>7.0f}" for c in cells
        )
        return f"  {label:<20}{n:>6}{values}"

    lines = [head, row("all", n, list(fits.values()))]
    for i, band in enumerate(next(iter(fits.values()))["by_height"]):
        lo, hi = band["above_crest_m"]
        lines.append(row(f"{lo:.0f} … {hi:.0f} m", band["n"], [f["by_height"][i] for f in fits.values()]))
    return lines


def _stage_lines(out: DemoOutputs, run: EpochRun, inspection: dict[str, Any], params: Params) -> list[str]:
    """People and the fence, seepage, the cloud against the scan; the remeasurement."""
    loc = load_localise_summary(run.localise)
    stages = inspection["stages"]
    transform = run.sfm.transform
    fitted, _, _ = read_transform(transform)
    rem = remeasurement_report(
        out.twin.path,
        fitted,
        per_gcp=5,
        seed=0,
        lever_arm_m=params.ingest.lever_arm_m,
        localise=params.localise,
    )
    fence = loc.fence or FenceCounts(alerts=0, alerts_by_rule={}, dwell_records=0, hotspot_cells=0)
    by_rule = ", ".join(f"{k} {v}" for k, v in sorted(fence.alerts_by_rule.items())) or "none"
    people = rem.get("pedestrians", {})
    thermal, compare = stages["thermal"], stages["compare"]
    by_status = ", ".join(f"{n} {k}" for k, n in sorted(thermal.get("by_status", {}).items())) or "none"
    lines = [
        *_detection_lines(out, run, stages["detect"], params.detect.predict.max_gsd_m),
        f"localisation: {loc.targets} targets ({loc.methods()}) from {loc.images_used} images",
        f"fence: {fence.alerts} alerts ({by_rule}), {fence.dwell_records} dwell records",
        f"seepage: {thermal.get('anomalies', 0)} cold areas ({by_status})"
        if thermal["status"] == "done"
        else f"seepage: {_not_done(thermal)}",
        f"cloud against the laser scan: median {1000 * compare['after_median_m']:.0f} mm, RMS "
        f"{1000 * compare['after_rms_m']:.0f} mm (GNSS only: {1000 * compare['before_rms_m']:.0f} mm)"
        if compare["status"] == "done"
        else f"cloud against the laser scan: {_not_done(compare)}",
        f"remeasurement ({rem['n_measurements']} laser shots at the GCPs): mean |dXY| "
        f"{1000 * rem['mean_abs_dxy_m']:.0f} mm, |dZ| {1000 * rem['mean_abs_dz_m']:.0f} mm; "
        f"noise floor {1000 * rem['floor_mean_abs_dxy_m']:.0f} / {1000 * rem['floor_mean_abs_dz_m']:.0f} mm; "
        f"ratio {rem['ratio_dxy']:.2f} / {rem['ratio_dz']:.2f}",
    ]
    if people.get("n_measurements"):
        lines.append(
            f"  footpoints of people in oblique shots ({people['n_measurements']}): mean |dXY| "
            f"{1000 * people['mean_abs_dxy_m']:.0f} mm, ratio to the floor {people['ratio_dxy']:.2f}"
        )
    return lines


def _detection_lines(
    out: DemoOutputs, run: EpochRun, stage: dict[str, Any], max_gsd_m: float | None
) -> list[str]:
    """What the detector found on the first flight, against the twin's true people in the
    frames it searched; the frames too coarse to search."""
    if stage["status"] != "done":
        return [f"people: detector {_not_done(stage)}"]
    from damwatch.detect.score import HEIGHT_BANDS_PX, match_flight, recall_by_size
    from damwatch.ingest.cameras import read_cameras

    coarse = load_detect_summary(run.detect).too_coarse
    epoch = out.twin.epoch(run.path.name)
    records = read_cameras(epoch.images()).records
    sizes = {
        r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in records if r.path.name not in coarse
    }
    truth = pd.read_csv(out.twin.truth.boxes)
    truth = truth[(truth["epoch"] == epoch.id) & truth["image"].isin(sizes)]
    m = match_flight(run.detect.labels, truth, sizes)
    bands = recall_by_size(m.boxes, HEIGHT_BANDS_PX, "height_px")
    by_size = ", ".join(
        f"{k.replace('_', ' ')} px {v['recall']:.2f} of {v['boxes']}" for k, v in bands.items() if v["boxes"]
    )
    precision = f"{len(m.owner) / m.detections:.2f}" if m.detections else "-"
    lines = [
        f"people: the detector ({stage['model']}, {stage['seconds_per_image']:.1f} s an image) searched "
        f"{len(sizes)} of {len(records)} images and found {stage['detections']}: {len(m.owner)} of the "
        f"{len(m.boxes)} people in them at IoU 0.5, precision {precision}; "
        f"{stage.get('on_gcp_boards', 0)} on GCP boards",
        f"  recall by person height: {by_size or 'no people'}",
    ]
    if coarse:
        gsd = sorted(coarse.values())
        lines.append(
            f"  not searched: {len(coarse)} frames at {100 * gsd[0]:.0f}–{100 * gsd[-1]:.0f} cm a pixel, "
            f"coarser than detect.predict.max_gsd_m ({100 * (max_gsd_m or 0):.0f} cm): people a few "
            "pixels wide (the twin's wide frames are 800 px; the H20T's own 4056 px gives 2–3 cm)"
        )
    return lines + ([_tiles_line(stage["tiles"])] if "tiles" in stage else [])


def _tiles_line(tiles: dict[str, int]) -> str:
    """How much of the frames the detector searched (the rest shows no fence zone)."""
    every = tiles["searched"] + tiles["skipped"]
    return f"  tiles searched: {tiles['searched']} of {every} (the others show no fence zone)"


def _not_done(stage: dict[str, Any]) -> str:
    """A stage that did not finish: its status and why."""
    return f"{stage['status']} ({stage.get('error') or stage.get('note')})"


def _inspection_line(inspection: dict[str, Any], dam: InspectionOutputs) -> str:
    """One flight's inspection in a line: status, time, people, alerts, seepage, report page."""
    stages = inspection["stages"]
    loc, thermal = stages["localise"], stages["thermal"]
    took = (
        "up to date (nothing changed since its inspection)"
        if inspection.get("up_to_date")
        else f"{inspection['status']} in {inspection['seconds']:.0f} s"
    )
    return (
        f"  {inspection['epoch']}: {took} — "
        f"{stages.get('detect', {}).get('detections', 0)} people detected, "
        f"{loc.get('targets', 0)} targets, {loc.get('alerts', 0)} alerts, "
        f"{thermal.get('by_status', {}).get('alarm', 0)} seepage alarms → {dam.report(inspection['epoch'])}"
    )
