"""The fit-transform flow: content-hash caching, outputs, and the residual table."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from damwatch import store
from damwatch.params import PairsParams, SynthParams, TransformParams
from damwatch.synth.write import write_pairs_dataset

pytestmark = [pytest.mark.flow, pytest.mark.usefixtures("prefect_server")]


def test_cache_hits_and_misses(tmp_path: Path) -> None:
    from flows.fit_transform import fit_transform_flow

    data = tmp_path / "data"
    dam, pairs, _ = write_pairs_dataset(data, SynthParams(pairs=PairsParams(n_check=20)))
    tables = tmp_path / "tables"
    out = tmp_path / "T.json"

    first = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1", params_file="p.yaml")
    assert first["cached"] is False
    written = json.loads(out.read_text())
    assert written["model"] == "four_param" and written["params_file"] == "p.yaml"
    assert written["fit_settings"] == TransformParams().model_dump(mode="json")
    rows = store.read(tables, "transform_residuals", dam="demo", epoch="e1")
    assert len(rows) == 34 and set(rows["status"]) == {"control", "check"}

    out.unlink()
    second = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    assert second["cached"] is True
    assert out.exists()  # outputs are written from the cached result
    assert len(store.read(tables, "transform_residuals", dam="demo")) == 34  # replaced, not doubled

    # the same file in another folder: still a hit (name and contents, not the folder)
    moved = tmp_path / "moved" / pairs.name
    moved.parent.mkdir()
    shutil.copy(pairs, moved)
    assert fit_transform_flow(dam, moved, out, tables, TransformParams(), epoch="e1")["cached"] is True
    # the same bytes under another name: a miss (a result may name its input file)
    copy = tmp_path / "copy.csv"
    shutil.copy(pairs, copy)
    assert fit_transform_flow(dam, copy, out, tables, TransformParams(), epoch="e1")["cached"] is False

    # one byte changed: a miss
    text = copy.read_bytes()
    i = text.index(b".", text.index(b"\n") + 1) + 4  # a digit of the first pair's latitude
    changed = text[:i] + (b"0" if text[i : i + 1] != b"0" else b"1") + text[i + 1 :]
    copy.write_bytes(changed)
    assert fit_transform_flow(dam, copy, out, tables, TransformParams(), epoch="e1")["cached"] is False

    # params section changed: a miss
    assert (
        fit_transform_flow(dam, pairs, out, tables, TransformParams(height_order=1), epoch="e1")["cached"]
        is False
    )

    # a dam-config change that does not touch the projection: still a hit
    dam.write_text(dam.read_text() + "schedule: '0 9 * * 1'\n")
    assert fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")["cached"] is True


def test_a_failing_fit_fails_the_flow_with_the_damwatch_error(tmp_path: Path) -> None:
    from damwatch.errors import DegenerateGeometryError
    from flows.fit_transform import fit_transform_flow

    dam, pairs, _ = write_pairs_dataset(tmp_path, SynthParams(pairs=PairsParams(n_pairs=5, n_check=0)))
    with pytest.raises(DegenerateGeometryError, match="at least 6"):
        fit_transform_flow(dam, pairs, tmp_path / "T.json", tmp_path / "tables", TransformParams())
    assert not (tmp_path / "T.json").exists()
