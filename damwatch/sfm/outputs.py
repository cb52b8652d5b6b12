"""An sfm run's reconstruction on disk (:class:`damwatch.dataset.SfmOutputs`): the COLMAP
model and its reports, copied out of the content-addressed work folder the reconstruction
was made (or found cached) in."""

from __future__ import annotations

import shutil
from pathlib import Path

from damwatch.dataset import SfmOutputs

__all__ = ["REPORTS", "has_model", "save_model"]

REPORTS = ("sfm_report.json", "sfm_model.json")
"""The reconstruction's reports beside its model."""


def has_model(workdir: Path) -> bool:
    """Whether ``workdir`` still holds a reconstruction (``sparse/0``): a cached result can
    outlive its folder."""
    return (workdir / "sparse" / "0").is_dir()


def save_model(out: SfmOutputs, workdir: Path) -> None:
    """Copy the model (``sparse/``) and its reports from ``workdir`` into ``out.sfm``,
    replacing what an earlier run left there."""
    if out.sfm.exists():
        shutil.rmtree(out.sfm)
    shutil.copytree(workdir / "sparse", out.sparse)
    for name in REPORTS:
        if (workdir / name).exists():
            shutil.copy(workdir / name, out.sfm / name)
