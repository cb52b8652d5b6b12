"""Flow ``inspect``: one dam's flight end to end, and the scheduled inspections of every dam.

sfm → register → transform fit (or the dam's current transform when the flight has no
GCPs: a later flight needs none) → detect (the trained detector, sliced) → localise +
fence → thermal (when the flight has thermal images) → compare (when it has a laser
scan) → seepage trend → the report page → ``inspection.json``.
Each stage is its own flow with cached tasks, so a run killed half-way recomputes only
what was unfinished. A later stage that fails (a user mistake in its inputs) is recorded
with its reason and the others still run; the inspection is then ``partial``.

The files are laid out by :class:`damwatch.dataset.InspectionOutputs`: every dam's tables
in one place, each epoch's stages below ``RESULTS/<dam>/<epoch>/``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TypeVar

from prefect import flow

from damwatch import store
from damwatch.atomic import write_json_atomic
from damwatch.compare.summary import CompareSummary
from damwatch.damconfig import DamConfig, load_dam_config
from damwatch.dataset import DamData, EpochData, EpochRun, InspectionOutputs
from damwatch.detect.data import image_files
from damwatch.detect.summary import DetectSummary
from damwatch.detect.weights import resolve_weights
from damwatch.errors import ConfigError, DamwatchError
from damwatch.localise.summary import LocaliseSummary
from damwatch.params import Params, load_params
from damwatch.report import write_report
from damwatch.sfm.summary import SfmSummary
from damwatch.thermal.summary import ThermalSummary
from flows.compare import compare_flow
from flows.detect import detect_flow
from flows.localise import localise_flow
from flows.sfm import sfm_flow
from flows.thermal import seepage_trend, thermal_detect_flow
from tasks.detect import zone_tiles_task

__all__ = [
    "dam_configs",
    "dam_deployments",
    "dam_flights",
    "inspect_flow",
    "inspection_key",
    "pending_epochs",
    "scheduled_inspection",
    "up_to_date",
]


def dam_flights(cfg: DamConfig) -> DamData:
    """The dam's data folder (``dam.yaml``'s ``data``, or its own folder)."""
    return DamData(cfg.data or Path("."))


def pending_epochs(dam_config: Path, results: Path) -> list[str]:
    """The dam's epochs without a finished inspection under ``results``, oldest first."""
    cfg = load_dam_config(dam_config)
    done = set(InspectionOutputs(results, cfg.name).inspected())
    return [e for e in dam_flights(cfg).epoch_ids() if e not in done]


R = TypeVar("R")
"""A later stage's result."""


def _no_transform(dam: InspectionOutputs, epoch: str) -> ConfigError:
    return ConfigError(
        f"{epoch}: no GCPs seen in this flight and no current transform for dam '{dam.dam}' in "
        f"{dam.path}; inspect a flight with GCPs first (it fits the transform later flights use)"
    )


def _zone_tiles(
    images: Path, transform: Path | None, surface: Path | None, cfg: DamConfig, p: Params
) -> dict[str, list[bool] | None] | None:
    """Per image, the tiles that can show a fence zone (``detect.predict.zone_tiles_only``),
    where the transform, a surface model and zones are known; ``None``: search them all."""
    pp = p.detect.predict
    if not (pp.zone_tiles_only and pp.sliced and cfg.fence_zones and surface is not None and transform):
        return None
    files = image_files(images)
    weights = resolve_weights(pp.weights)
    masks = zone_tiles_task(files, transform, surface, list(cfg.fence_zones), weights, p)
    return {f.name: m for f, m in zip(files, masks, strict=True)}


def _choose_transform(sfm: SfmSummary, dam: InspectionOutputs, epoch: str) -> tuple[Path, str]:
    """This flight's fitted transform (which becomes the dam's current one), else the current one."""
    if sfm.transform is not None:
        current = dam.current_transform
        current.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(sfm.transform, current)
        return Path(sfm.transform), f"fitted on this flight ({epoch})"
    if dam.current_transform.is_file():
        return dam.current_transform, "the dam's current transform (this flight has no GCPs)"
    raise _no_transform(dam, epoch)


@flow(name="inspect", persist_result=False)
def inspect_flow(
    dam_config: Path,
    epoch: str,
    results: Path,
    params: Params | None = None,
    use_gcps: bool = True,
    dask: str | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Inspect one flight of one dam: every stage, the tables, ``inspection.json``.

    An epoch whose complete inspection is on record with the same inputs (the flight's
    files, the dam file and its GCP file, the params, the detector's weights, the code of
    the inspection and everything it imports, the results folder) and whose outputs are
    all still there is not run again: its recorded summary is returned, marked
    ``up_to_date`` (:func:`inspection_key`). Any change, or ``force``, runs the stages,
    each of which still takes what it can from the task cache.

    Parameters
    ----------
    dam_config
        ``dam.yaml`` (its ``data`` folder holds ``epochs/<epoch>/``).
    epoch
        The epoch id (its folder's name).
    results
        The results folder (:class:`damwatch.dataset.InspectionOutputs`).
    params
        Every section (defaults when ``None``).
    use_gcps
        ``False``: leave the GCPs out (the flight is placed with the dam's current transform).
    dask
        Where the per-image tasks (detect, localise, thermal) run: a Dask scheduler's
        address, ``local`` (a two-worker cluster here, started for each stage) or ``None``
        (threads here).
    force
        Run the stages even when the recorded inspection is up to date.

    Returns
    -------
    dict
        ``inspection.json``'s contents: ``status`` (``complete`` or ``partial``), per
        stage its status and figures, and the transform used.

    Raises
    ------
    ConfigError
        No such epoch, or neither GCPs nor a current transform to place the flight with.
    """
    p = params or Params()
    cfg = load_dam_config(dam_config)
    data = dam_flights(cfg)
    if epoch not in data.epoch_ids():
        known = ", ".join(data.epoch_ids()) or "none"
        raise ConfigError(f"{data.epochs}: no epoch '{epoch}' (epochs there: {known})")
    flight = data.epoch(epoch)
    dam = InspectionOutputs(Path(results), cfg.name)
    run = dam.epoch(epoch)
    if not use_gcps and not dam.current_transform.is_file():
        raise _no_transform(dam, epoch)  # before minutes of SfM, not after
    t0 = time.perf_counter()
    key = inspection_key(cfg, flight.path, p, use_gcps, Path(results))
    recorded = None if force else up_to_date(dam, epoch, key)
    if recorded is not None:
        return recorded | {"up_to_date": True, "seconds": round(time.perf_counter() - t0, 2)}

    sfm = sfm_flow(
        flight.path, dam_config, run.sfm.path, p, tables=dam.tables, cache_root=run.cache, use_gcps=use_gcps
    )
    transform, transform_source = _choose_transform(sfm, dam, epoch)
    surface = flight.scan_if_any() or (run.sfm.cloud if run.sfm.cloud.is_file() else None)
    later = _Later(
        dam_config, cfg, p, flight, run, dam, transform, surface, dask, {"sfm": _sfm_figures(sfm, t0)}
    )
    later.people()
    later.seepage()
    later.compare()
    if not store.read(dam.tables, "seepage", dam=cfg.name).empty:
        later.stage("trend", lambda: seepage_trend(dam_config, dam.tables, dam.trend.path, p))
    else:
        later.skip("trend", "no seepage rows for this dam yet")
    summary: dict[str, Any] = {
        "damwatch_inspection": 1,
        "dam": cfg.name,
        "epoch": epoch,
        "transform": str(transform),
        "transform_source": transform_source,
        "tables": str(dam.tables),
        "stages": later.stages,
        "inputs": key,
    } | p.provenance()
    _status(summary, t0)
    later.stage(
        "report", lambda: write_report(flight, run, dam, cfg, summary), lambda page: {"page": str(page)}
    )
    _status(summary, t0)
    write_json_atomic(summary, run.summary)  # last: its presence marks the epoch inspected
    return summary


@dataclass
class _Later:
    """One inspection's later stages: what each needs, and their records (``stages``)."""

    dam_config: Path
    cfg: DamConfig
    p: Params
    flight: EpochData
    run: EpochRun
    dam: InspectionOutputs
    transform: Path
    surface: Path | None
    dask: str | None
    stages: dict[str, Any]

    def stage(
        self, name: str, run: Callable[[], R], figures: Callable[[R], dict[str, Any]] | None = None
    ) -> R | None:
        """Run one stage; record its time and ``figures`` of its result (a ``status`` among
        them overrides ``done``); a damwatch error is its recorded failure, not the inspection's."""
        t0 = time.perf_counter()
        try:
            result = run()
        except DamwatchError as exc:
            self.stages[name] = {"status": "failed", "error": " ".join(str(exc).split())}
            return None
        self.stages[name] = {"status": "done", "seconds": round(time.perf_counter() - t0, 1)}
        if figures is not None:
            self.stages[name] |= figures(result)
        return result

    def skip(self, name: str, why: str) -> None:
        """Record a stage that had nothing to work on."""
        self.stages[name] = {"status": "skipped", "note": why}

    def people(self) -> None:
        """Detect (outside the fence zones' tiles only where asked), then locate and fence."""
        f, run, p = self.flight, self.run, self.p
        boards = run.sfm.gcp_boards if run.sfm.gcp_boards.is_file() else None
        detected = self.stage(
            "detect",
            lambda: detect_flow(
                f.images(), run.detect.path, p, dam=self.cfg.name, epoch=f.id, tables=self.dam.tables,
                dask=self.dask, boards=boards,
                search=_zone_tiles(f.images(), self.transform, self.surface, self.cfg, p),
            ),
            lambda d: _detect_figures(d, run.detect.summary),
        )  # fmt: skip
        labels = Path(detected.labels) if detected is not None and detected.images else None
        self.stage(
            "localise",
            lambda: localise_flow(
                f.path, self.dam_config, self.transform, run.localise.path, p, labels=labels, detector=False,
                surface=self.surface, tables=self.dam.tables, dask=self.dask,
            ),
            _localise_figures,
        )  # fmt: skip

    def seepage(self) -> None:
        """Cold anomalies, where the flight has thermal images; one that could use none failed."""
        if not self.flight.thermal.is_dir():
            return self.skip("thermal", f"no thermal images ({self.flight.thermal})")
        self.stage(
            "thermal",
            lambda: thermal_detect_flow(
                self.flight.path, self.dam_config, self.transform, self.run.thermal.path, self.p,
                surface=self.surface, tables=self.dam.tables, dask=self.dask,
            ),
            lambda s: _thermal_figures(s, self.run.thermal.summary),
        )  # fmt: skip
        return None

    def compare(self) -> None:
        """The GNSS-only and registered clouds against the flight's laser scan, where both exist."""
        scan, run = self.flight.scan_if_any(), self.run
        if scan is None or not run.sfm.cloud.is_file():
            return self.skip(
                "compare", "no laser scan in the flight" if scan is None else "no registered SfM cloud"
            )
        self.stage(
            "compare",
            lambda: compare_flow(
                scan, run.compare.path, self.dam_config, sfm=run.sfm.path, params=self.p,
                epoch=self.flight.id, tables=self.dam.tables,
            ),
            _compare_figures,
        )  # fmt: skip
        return None


#: The tables each stage writes rows to (what an up-to-date inspection must still have).
STAGE_TABLES = {
    "detect": "detections",
    "localise": "targets",
    "thermal": "seepage",
    "compare": "surface_compare",
}


def inspection_key(
    cfg: DamConfig, flight: Path, params: Params, use_gcps: bool, results: Path
) -> dict[str, str]:
    """What an inspection's result depends on, hashed: its record in ``inspection.json``.

    Returns
    -------
    dict
        ``key``: SHA-256 over the flight folder's files (names and bytes), the dam file's
        validated values and its GCP file's bytes, every params value, the detector
        weights' bytes, the source of :mod:`flows.inspect` and every damwatch, tasks and
        flows module it imports, ``use_gcps`` and the results folder; ``current_transform``:
        the hash of the dam's current transform as it is now (it matters when the flight is
        placed with it: no GCPs).
    """
    from damwatch.detect.weights import resolve_weights
    from tasks.caching import code_hash, file_hash, value_hash

    try:
        weights = value_hash(resolve_weights(params.detect.predict.weights))
    except DamwatchError as exc:  # the detect stage will say so; the key still differs
        weights = str(exc)
    gcps = value_hash(cfg.gcp_file) if cfg.gcp_file is not None else "no GCP file"
    h = hashlib.sha256()
    for part in (
        file_hash(flight),
        cfg.model_dump_json(),
        gcps,
        params.model_dump_json(),
        weights,
        code_hash("flows.inspect", packages=("damwatch", "tasks", "flows")),
        json.dumps([use_gcps, str(results.resolve())]),
    ):
        h.update(hashlib.sha256(part.encode()).digest())
    current = InspectionOutputs(results, cfg.name).current_transform
    return {"key": h.hexdigest(), "current_transform": file_hash(current)}


def up_to_date(dam: InspectionOutputs, epoch: str, key: dict[str, str]) -> dict[str, Any] | None:
    """The recorded inspection of ``epoch`` when nothing it depends on has changed, else ``None``.

    Up to date: ``inspection.json`` is there, complete, with the same ``key``; when the
    flight was placed with the dam's current transform, that transform is unchanged; and
    the outputs are all still there — the report page, each stage's JSON and each stage's
    rows of this epoch in the tables.
    """
    run = dam.epoch(epoch)
    try:
        summary: dict[str, Any] = json.loads(run.summary.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    inputs = summary.get("inputs") or {}
    if summary.get("status") != "complete" or inputs.get("key") != key["key"]:
        return None
    placed_with_current = summary.get("transform") == str(dam.current_transform)
    if placed_with_current and inputs.get("current_transform") != key["current_transform"]:
        return None
    stages = summary.get("stages", {})
    files = {
        "sfm": run.sfm.registration,
        "detect": run.detect.summary,
        "localise": run.localise.summary,
        "thermal": run.thermal.summary,
        "compare": run.compare.summary,
        "report": dam.report(epoch),
    }
    for name, path in files.items():
        if stages.get(name, {}).get("status") == "done" and not path.is_file():
            return None
    for name, table in STAGE_TABLES.items():
        done = stages.get(name, {}).get("status") == "done"
        if done and not store.part_files(dam.tables, table, dam=dam.dam, epoch=epoch):
            return None
    return summary


def _status(summary: dict[str, Any], t0: float) -> None:
    """The inspection's status from its stages', and its time so far."""
    failed = [name for name, s in summary["stages"].items() if s["status"] == "failed"]
    summary |= {"status": "partial" if failed else "complete", "failed": failed}
    summary["seconds"] = round(time.perf_counter() - t0, 1)


def _sfm_figures(sfm: SfmSummary, t0: float) -> dict[str, Any]:
    """The reconstruction's counts worth a line in the summary."""
    return {
        "status": "done",
        "registered": sfm.registered,
        "images": sfm.images,
        "zoom_images": sfm.zoom_images,
        "skipped": list(sfm.skipped),
        "cached": sfm.sfm_cached,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def _thermal_figures(seepage: ThermalSummary, summary: Path) -> dict[str, Any]:
    """The anomalies by status; a run that could use no image failed."""
    if not seepage.images_used:
        n = len(seepage.unreadable) + len(seepage.unposed)
        return {
            "status": "failed",
            "error": f"no thermal image could be used ({n} unreadable or unposed: {summary})",
        }
    return {"anomalies": seepage.anomalies, "by_status": dict(seepage.by_status)}


def _compare_figures(compared: CompareSummary) -> dict[str, Any]:
    """The signed distances' median and RMS, before (GNSS only) and after the registration."""
    figures: dict[str, Any] = {}
    for c in compared.comparisons:
        figures |= {
            f"{c.label}_median_m": c.headline().get("median_m"),
            f"{c.label}_rms_m": c.headline().get("rms_m"),
        }
    return figures


def _detect_figures(detected: DetectSummary, summary: Path) -> dict[str, Any]:
    """The detector's counts worth a line in the summary; a pass that read nothing failed."""
    figures: dict[str, Any] = {
        "model": detected.model,
        "images": detected.images,
        "detections": detected.detections,
        "seconds_per_image": detected.seconds_per_image,
        "on_gcp_boards": len(detected.on_gcp_boards or ()),
    }
    if detected.tiles is not None:
        figures["tiles"] = asdict(detected.tiles)
    figures["too_coarse"] = len(detected.too_coarse)
    if not detected.images and not detected.too_coarse:
        figures |= {"status": "failed", "error": f"no image could be read ({summary})"}
    return figures


def _localise_figures(located: LocaliseSummary) -> dict[str, Any]:
    """The localise flow's counts worth a line in the summary."""
    return {
        "targets": located.targets,
        "alerts": located.fence.alerts if located.fence is not None else None,
        "by_method": dict(located.by_method),
    }


@flow(name="scheduled-inspection", persist_result=False)
def scheduled_inspection(dam_config: str, results: str, params_file: str | None = None) -> dict[str, Any]:
    """Inspect every flight of the dam not inspected yet (what a scheduled run picks up).

    A new epoch folder under the dam's ``data/epochs/`` is what the next run finds; an
    epoch whose inspection failed outright is tried again on the next run.
    """
    params = load_params(params_file)
    done: dict[str, Any] = {}
    for epoch in pending_epochs(Path(dam_config), Path(results)):
        done[epoch] = inspect_flow(Path(dam_config), epoch, Path(results), params)["status"]
    return {"inspected": done}


def dam_configs(dams: Path) -> dict[str, Path]:
    """Every ``*.yaml`` in ``dams`` (one per dam), by the dam's name.

    Raises
    ------
    ConfigError
        No such folder, no dam file in it, an invalid one (named), or two files for one dam.
    """
    if not dams.is_dir():
        raise ConfigError(f"{dams}: no such folder of dam files (one dam.yaml per dam)")
    found: dict[str, Path] = {}
    for path in sorted([*dams.glob("*.yaml"), *dams.glob("*.yml")]):
        name = load_dam_config(path).name
        if name in found:
            raise ConfigError(f"{path}: dam '{name}' is also configured by {found[name]}; one file per dam")
        found[name] = path
    if not found:
        raise ConfigError(f"{dams}: no dam files (*.yaml) in it")
    return found


def dam_deployments(dams: Path, results: Path, params_file: Path | None = None) -> list[Any]:
    """One Prefect deployment of :func:`scheduled_inspection` per dam, on the dam's schedule.

    A dam without ``schedule`` gets a deployment too, run on demand
    (``prefect deployment run 'scheduled-inspection/<dam>'``).

    Returns
    -------
    list of prefect.deployments.runner.RunnerDeployment
        Named after the dams, their parameters the dam file, ``results`` and ``params_file``
        as absolute paths (a scheduled run starts in the server's working folder).
    """
    out = []
    for name, path in dam_configs(dams).items():
        cfg = load_dam_config(path)
        parameters = {
            "dam_config": str(path.resolve()),
            "results": str(results.resolve()),
            "params_file": str(params_file.resolve()) if params_file is not None else None,
        }
        out.append(
            scheduled_inspection.to_deployment(
                name=name,
                cron=cfg.schedule,
                parameters=parameters,
                description=f"Inspect dam {name}'s new flights ({cfg.data})",
                tags=["damwatch", f"dam:{name}"],
            )
        )
    return out
