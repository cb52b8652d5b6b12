"""`dvc repro` runs the pipeline, skips what is unchanged and re-runs what a param touches;
the committed ``dvc.lock`` is what it writes (a stale lock fails CI: run ``dvc repro`` and
commit the lock), and the shipped detector is what the lock says."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.flow
DETECTOR_STAGES = ("detector_data", "kfold", "train", "evaluate")
CODE = ("damwatch", "tasks", "flows", "cli")  # the stages' code dependencies


FLOAT_OUTS = ("transform",)
"""Stages whose outputs are least-squares results: bit-equal on one machine (``dvc repro``
again runs nothing), but their last bits differ between machines (OpenBLAS picks its kernels
by CPU), so their committed output hashes are not compared; their command, dependencies and
params (what makes a lock stale) are."""


def _without_out_hashes(stage: dict[str, Any]) -> dict[str, Any]:
    return stage | {"outs": [{"path": o["path"]} for o in stage.get("outs", [])]}


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> str:
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout + r.stderr


def _env() -> dict[str, str]:
    from prefect.settings import PREFECT_API_URL

    bin_dir = Path(sys.executable).parent
    return {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
        "DVC_NO_ANALYTICS": "1",
        "PREFECT_API_URL": str(PREFECT_API_URL.value()),  # the session's server: no start per stage
        "GIT_AUTHOR_NAME": "t",
        "GIT_AUTHOR_EMAIL": "t@t",
        "GIT_COMMITTER_NAME": "t",
        "GIT_COMMITTER_EMAIL": "t@t",
    }


def _copy(dst: Path, *names: str) -> None:
    for name in names:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".cache"))
        else:
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(src, dst / name)


def _tiny_detector(params: Path) -> None:
    """The detector stages at a budget of seconds (what they compute is tested elsewhere)."""
    doc = yaml.safe_load(params.read_text())
    d = doc["detect"]
    d.update(imgsz=64, epochs=1, extended_from_epochs=None, batch=4, variant="yolov8")
    d["data"].update(images=8, val_images=3, test_images=3)
    d["kfold"].update(k=2, epochs=1)
    params.write_text(yaml.safe_dump(doc, sort_keys=False))


@pytest.mark.usefixtures("prefect_server")
def test_dvc_repro(tmp_path: Path) -> None:
    env, dvc = _env(), str(Path(sys.executable).parent / "dvc")
    _copy(tmp_path, "dvc.yaml", "params.yaml", ".dvcignore", *CODE)
    _run(["git", "init", "-q"], tmp_path, env)
    _run([dvc, "init", "-q"], tmp_path, env)

    # the repository's params: the stages that do not train are what the committed lock says
    first = _run([dvc, "repro", "transform"], tmp_path, env)
    assert "Running stage 'synth'" in first and "Running stage 'transform'" in first
    assert (tmp_path / "data" / "interim" / "transform.json").is_file()
    assert list((tmp_path / "data" / "tables" / "transform_residuals").rglob("*.parquet"))
    lock = yaml.safe_load((tmp_path / "dvc.lock").read_text())
    committed = yaml.safe_load((REPO / "dvc.lock").read_text())
    for stage in ("synth", "transform"):
        ours, theirs = lock["stages"][stage], committed["stages"].get(stage) or {}
        if stage in FLOAT_OUTS:  # a fit's last bits follow the CPU's BLAS kernels: not a stale lock
            ours, theirs = _without_out_hashes(ours), _without_out_hashes(theirs)
        assert ours == theirs, f"dvc.lock is stale at {stage!r}: run dvc repro"
    assert set(committed["stages"]) == {"synth", "transform", *DETECTOR_STAGES}

    # the detector's stages at a budget of seconds: they all run, the others do not
    _tiny_detector(tmp_path / "params.yaml")
    trained = _run([dvc, "repro"], tmp_path, env)
    for stage in DETECTOR_STAGES:
        assert f"Running stage '{stage}'" in trained, stage
    assert "Running stage 'synth'" not in trained and "Running stage 'transform'" not in trained
    models = tmp_path / "data" / "models"
    for name in (
        "detector.safetensors",
        "detector.json",
        "metrics.csv",
        "evaluation.json",
        "kfold/kfold.json",
    ):
        assert (models / name).is_file(), name
    cv = json.loads((models / "kfold" / "kfold.json").read_text())
    assert cv["k"] == 2 and len(cv["folds"]) == 2 and cv["summary"]["map50"]["n"] == 2
    assert json.loads((models / "detector.json").read_text())["kfold"]["k"] == 2
    metrics = _run([dvc, "metrics", "show", "--json"], tmp_path, env)
    assert "map50" in metrics and "evaluation.json" in metrics

    again = _run([dvc, "repro"], tmp_path, env)
    assert "Running stage" not in again

    # an experiment: another variant trained beside the committed pipeline, its scores shown
    _run(["git", "add", "-A"], tmp_path, env)
    _run(["git", "commit", "-qm", "tiny"], tmp_path, env)
    exp = _run([dvc, "exp", "run", "-S", "detect.variant=yolov8-p2"], tmp_path, env)
    assert "Running stage 'kfold'" in exp and "Running stage 'detector_data'" not in exp
    shown = json.loads(_run([dvc, "exp", "show", "--json"], tmp_path, env))
    text = json.dumps(shown)
    assert '"yolov8-p2"' in text and "map50" in text
    assert (
        json.loads((models / "detector.json").read_text())["variant"] == "yolov8-p2"
    )  # run in the workspace

    params = tmp_path / "params.yaml"
    params.write_text(params.read_text().replace("height_order: 2", "height_order: 1"))
    changed = _run([dvc, "repro"], tmp_path, env)
    assert "Running stage 'transform'" in changed and "Running stage 'synth'" not in changed
    assert "Running stage 'train'" not in changed
    from damwatch.params import Params

    shipped = f"conf_thres: {Params().detect.predict.conf_thres}"
    assert shipped in params.read_text()
    params.write_text(params.read_text().replace(shipped, "conf_thres: 0.3"))
    assert "Running stage" not in _run([dvc, "repro"], tmp_path, env)  # inference knobs retrain nothing


def test_the_shipped_detector_is_what_the_lock_says(tmp_path: Path) -> None:
    """`dvc status` of the detector stages in a copy of the repository: their code,
    params, data and the model in git are those the committed lock was made with."""
    env, dvc = _env(), str(Path(sys.executable).parent / "dvc")
    _copy(tmp_path, "dvc.yaml", "dvc.lock", "params.yaml", ".dvcignore", ".dvc/config", *CODE)
    _copy(tmp_path, "data/detector", "data/models")
    _run(["git", "init", "-q"], tmp_path, env)
    status = json.loads(_run([dvc, "status", "--json", *DETECTOR_STAGES], tmp_path, env).strip() or "{}")
    assert status == {}, f"the detector stages are not up to date (run dvc repro, commit): {status}"
    side = json.loads((REPO / "data" / "models" / "detector.json").read_text())
    # small enough for git: yolov8 n in float32 with its batch-norm statistics is 15.1 MB
    assert side["variant"] and (REPO / "data" / "models" / "detector.safetensors").stat().st_size < 20e6


def test_the_training_params_are_those_dvc_watches() -> None:
    """The train and kfold stages list exactly the values that decide the weights, and the
    overlap suppression their scores (the folds', the validation curve's) are made with; the
    folds' length is ``detect.kfold.epochs``, not the shipped model's."""
    from damwatch.params import DetectParams

    spec = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    want = {f"detect.{n}" for n in DetectParams.TRAINING_FIELDS}
    length = {f"detect.{n}" for n in DetectParams.LENGTH_FIELDS}
    for stage, values in (("kfold", want - length), ("train", want)):
        listed = set()
        for entry in spec[stage]["params"]:
            listed |= set(entry["params.yaml"]) if isinstance(entry, dict) else {entry}
        assert listed - {"detect.kfold"} == values | {"detect.predict.iou_thres"}, stage


def test_the_folds_train_nothing_of_the_shipped_models_length() -> None:
    """What the kfold stage does not list cannot change a fold's training values."""
    from damwatch.params import DetectParams

    base = DetectParams(epochs=20)
    longer = DetectParams(epochs=32, extended_from_epochs=20)
    assert base.kfold_training() == longer.kfold_training()
    assert base.kfold_training()["epochs"] == base.kfold.epochs
    assert set(base.kfold_training()) == set(DetectParams.TRAINING_FIELDS) - {"extended_from_epochs"}


STAGE_CODE = {
    "synth": ("damwatch.synth.write",),
    "transform": ("damwatch.transform", "damwatch.transform.io", "damwatch.store", "damwatch.damconfig"),
    "detector_data": ("damwatch.synth.detector",),
    "kfold": (
        "damwatch.detect.kfold",
        "damwatch.detect.fit",
        "damwatch.detect.evaluate",
        "damwatch.detect.sources",
    ),
    "train": ("damwatch.detect.fit", "damwatch.detect.sources", "damwatch.detect.evaluate"),
    "evaluate": ("damwatch.detect.evaluate", "damwatch.detect.sources"),
}
"""The core modules each stage's command computes with (its cli/, flows/ and tasks/
orchestration aside): the fit-transform flow's fit, IO and table; the twin's pairs and
detector images; training, fold scoring and evaluation."""


def test_each_stage_depends_on_the_code_it_runs() -> None:
    """The task caches' rule decides DVC's too: every core module a stage's computation may
    import (:func:`tasks.caching.import_closure`) lies under one of the stage's deps, and
    every code dep holds one of them."""
    from tasks.caching import import_closure

    spec = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    for stage, modules in STAGE_CODE.items():
        deps = [d for d in spec[stage]["deps"] if d.startswith("damwatch")]
        files = {
            path.resolve().relative_to(REPO).as_posix()
            for module in modules
            for path in import_closure(module, packages=("damwatch",)).values()
        }

        def under(f: str, d: str) -> bool:
            return f == d or f.startswith(d + "/")

        uncovered = sorted(f for f in files if not any(under(f, d) for d in deps))
        assert not uncovered, f"{stage}: add to its deps in dvc.yaml: {uncovered}"
        unused = [d for d in deps if not any(under(f, d) for f in files)]
        assert not unused, f"{stage}: deps it does not run: {unused}"
        assert "damwatch/params.py" not in files  # its values are the stage's params
