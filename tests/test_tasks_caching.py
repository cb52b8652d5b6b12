"""Cache keys hash contents, params and the code a task imports; cached results are plain JSON."""

from __future__ import annotations

import base64
import importlib
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from prefect.filesystems import LocalFileSystem

from damwatch.errors import DamwatchError
from damwatch.params import IngestParams, PairsParams, SfmParams, SynthParams, TransformParams
from tasks import caching
from tasks.sfm import sfm_task
from tasks.transform import fit_transform_task

#: What a stored result's file name may be: only the cached tasks persist their results.
STORED_NAME = re.compile(r"(detect|localise|sfm|thermal-detect|train|transform)-[0-9a-f]{64}")


def _context(task: Any, storage: Path) -> SimpleNamespace:
    """What Prefect hands a ``cache_key_fn``: the task and its result store (a real local one)."""
    store = SimpleNamespace(result_storage=LocalFileSystem(basepath=str(storage)), metadata_storage=None)
    return SimpleNamespace(task=task, result_store=store)


def _key(params: dict[str, object], storage: Path) -> str:
    return caching.content_cache_key(_context(fit_transform_task, storage), params)


def test_file_arguments_are_hashed_by_name_and_content(tmp_path: Path) -> None:
    (tmp_path / "moved").mkdir()
    a, b = tmp_path / "a.csv", tmp_path / "moved" / "a.csv"
    a.write_bytes(b"name,lat\n1,2\n")
    b.write_bytes(b"name,lat\n1,2\n")
    p = TransformParams()
    assert _key({"pairs_csv": a, "params": p}, tmp_path) == _key({"pairs_csv": b, "params": p}, tmp_path)
    b.write_bytes(b"name,lat\n1,3\n")
    assert _key({"pairs_csv": a, "params": p}, tmp_path) != _key({"pairs_csv": b, "params": p}, tmp_path)
    # the same bytes under another name: another result (a per-image result names its image)
    c = tmp_path / "c.csv"
    c.write_bytes(a.read_bytes())
    assert _key({"pairs_csv": a, "params": p}, tmp_path) != _key({"pairs_csv": c, "params": p}, tmp_path)


def test_params_and_values_change_the_key(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("x")
    base = _key({"pairs_csv": a, "params": TransformParams(), "projection_spec": "auto"}, tmp_path)
    assert base != _key(
        {"pairs_csv": a, "params": TransformParams(height_order=1), "projection_spec": "auto"}, tmp_path
    )
    assert base != _key(
        {"pairs_csv": a, "params": TransformParams(), "projection_spec": "EPSG:4544"}, tmp_path
    )


def test_the_task_code_is_part_of_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    a = tmp_path / "a.csv"
    a.write_text("x")
    before = _key({"pairs_csv": a}, tmp_path)
    seen: list[str] = []
    monkeypatch.setattr(caching, "code_hash", lambda module: seen.append(module) or "other code")
    assert _key({"pairs_csv": a}, tmp_path) != before
    assert seen == ["tasks.transform"]  # the task's own module's closure


def test_closure_follows_relative_imports_packages_and_lazy_imports(tmp_path: Path) -> None:
    files = {
        "damwatch/__init__.py": "",
        "damwatch/a/__init__.py": "from . import b\n",
        "damwatch/a/b.py": "from ..c import f\nimport numpy as np\n",
        "damwatch/c.py": "def f():\n    from damwatch.e import g\n",
        "damwatch/d.py": "x = 1\n",  # imported by nobody
        "damwatch/e/__init__.py": "",
        "damwatch/e/g.py": "",
        "damwatch/h/__init__.py": "",
        "damwatch/h/i.py": "",
        "tasks/__init__.py": "",
        "tasks/t.py": "import damwatch.h.i\nfrom damwatch.a import b as _b\nfrom damwatch.c import f\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    closure = caching.import_closure("tasks.t", tmp_path)
    assert list(closure) == [
        "damwatch",
        "damwatch.a",
        "damwatch.a.b",
        "damwatch.c",
        "damwatch.e",  # g's package, from an import inside a function
        "damwatch.e.g",
        "damwatch.h",
        "damwatch.h.i",
        "tasks",
        "tasks.t",
    ]
    assert closure["damwatch.a"] == tmp_path / "damwatch" / "a" / "__init__.py"
    before = caching.closure_hash("tasks.t", tmp_path)
    (tmp_path / "damwatch" / "d.py").write_text("x = 2\n")
    assert caching.closure_hash("tasks.t", tmp_path) == before
    (tmp_path / "damwatch" / "e" / "g.py").write_text("y = 1\n")
    assert caching.closure_hash("tasks.t", tmp_path) != before


def test_the_sfm_task_closure_holds_the_reconstruction_not_the_twin() -> None:
    closure = caching.import_closure("tasks.sfm")
    for name in ("tasks.sfm", "tasks.caching", "damwatch", "damwatch.sfm.priors", "damwatch.sfm.reconstruct"):
        assert name in closure
    # nor the registration, the transformation, later stages, or the params' declarations
    # (the key holds the values: a new stage's params section keeps the reconstructions)
    later = ("damwatch.synth", "damwatch.localise", "damwatch.fence", "damwatch.transform")
    later += ("damwatch.sfm.georef",)
    assert not [m for m in closure if m.startswith(later)], closure
    assert "damwatch.params" not in closure and "damwatch.sfm.register" not in closure
    assert all(p.is_file() and p.suffix == ".py" for p in closure.values())


_KEY_SCRIPT = """
import json, sys
from pathlib import Path
from types import SimpleNamespace
from prefect.filesystems import LocalFileSystem
import damwatch
from damwatch.params import IngestParams, SfmParams
from tasks.caching import content_cache_key
from tasks.sfm import sfm_task, sfm_workdir
root, images, storage = (Path(a) for a in sys.argv[1:4])
assert Path(damwatch.__file__).resolve().is_relative_to(root.resolve()), damwatch.__file__
store = SimpleNamespace(result_storage=LocalFileSystem(basepath=str(storage)), metadata_storage=None)
args = {"images": images, "projection_spec": "EPSG:4544", "ingest": IngestParams(),
        "params": SfmParams(), "cache_root": "cache"}
print(json.dumps({
    "key": content_cache_key(SimpleNamespace(task=sfm_task, result_store=store), args),
    "workdir": sfm_workdir(Path("cache"), images, "EPSG:4544", IngestParams(), SfmParams()).name,
    "loaded": sorted(m for m in sys.modules if m.split(".")[0] in ("damwatch", "tasks")),
}))
"""


def _sfm_key_in(root: Path, images: Path, storage: Path) -> dict[str, Any]:
    """The sfm task's cache key and work folder, computed by a process importing ``root``."""
    r = subprocess.run(
        [sys.executable, "-c", _KEY_SCRIPT, str(root), str(images), str(storage)],
        capture_output=True,
        text=True,
        cwd=root,
        env=os.environ | {"PYTHONPATH": str(root), "PREFECT_HOME": str(storage.parent)},
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def test_the_twin_s_textures_keep_the_sfm_cache_and_the_reconstruction_does_not(tmp_path: Path) -> None:
    """Edit a copy of the source tree: the sfm key and work folder follow ``damwatch/sfm`` only."""
    import cv2
    import numpy as np

    images = tmp_path / "flight"  # a user's flight, not the twin's
    images.mkdir()
    for i in range(2):
        cv2.imwrite(str(images / f"DJI_000{i}_W.JPG"), np.full((20, 30, 3), 60 + i, np.uint8))
    src = tmp_path / "src"
    for package in ("damwatch", "tasks"):
        shutil.copytree(
            caching.SOURCE_ROOT / package, src / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    storage = tmp_path / "home" / "storage"
    storage.mkdir(parents=True)

    first = _sfm_key_in(src, images, storage)
    # the copy's key is the installed tree's: names and bytes count, not where they lie
    here = caching.content_cache_key(
        _context(sfm_task, storage),
        {
            "images": images,
            "projection_spec": "EPSG:4544",
            "ingest": IngestParams(),
            "params": SfmParams(),
            "cache_root": "cache",
        },
    )
    assert first["key"] == here
    # what `import tasks.sfm` really loads is in the static closure (and no synth module)
    assert set(first["loaded"]) <= set(caching.import_closure("tasks.sfm", src)) | caching.HASHED_AS_VALUES
    assert not [m for m in first["loaded"] if m.startswith("damwatch.synth")]

    texture = src / "damwatch" / "synth" / "texture.py"
    texture.write_text(texture.read_text() + "\nGRAIN_SCALE = 2.0  # a change to the twin's textures\n")
    after_texture = _sfm_key_in(src, images, storage)
    assert after_texture["key"] == first["key"] and after_texture["workdir"] == first["workdir"]
    # nor does the transformation's fit, or a new stage's section declared in params.py
    fit = src / "damwatch" / "transform" / "fit.py"
    fit.write_text(fit.read_text() + "\n_FIT_NOTE = 1  # a change to the fit\n")
    params = src / "damwatch" / "params.py"
    params.write_text(params.read_text() + "\n\nclass LaterParams(_Section):\n    knob: int = 1\n")
    after_later = _sfm_key_in(src, images, storage)
    assert after_later["key"] == first["key"] and after_later["workdir"] == first["workdir"]

    reconstruct = src / "damwatch" / "sfm" / "reconstruct.py"
    reconstruct.write_text(reconstruct.read_text() + "\n_MAPPER_NOTE = 1  # a change to the mapping\n")
    after_sfm = _sfm_key_in(src, images, storage)
    assert after_sfm["key"] != first["key"] and after_sfm["workdir"] != first["workdir"]


def test_a_stored_record_that_is_not_plain_json_is_refused(tmp_path: Path) -> None:
    def record(serializer: dict[str, Any], result: str) -> bytes:
        return json.dumps({"metadata": {"serializer": serializer}, "result": result}).encode()

    ok = tmp_path / "ok"
    ok.write_bytes(record(caching.RESULT_SERIALIZER.model_dump(), '{"a": 1}'))
    caching.check_stored_record(ok)
    caching.check_stored_record(tmp_path / "absent")  # nothing stored yet: nothing to refuse
    hooked = caching.RESULT_SERIALIZER.model_dump() | {"object_decoder": "builtins.eval"}
    for name, content in (
        ("pickle", record({"type": "pickle", "picklelib": "cloudpickle"}, "gAWVAAAA")),
        ("hooked", record(hooked, "{}")),
        ("no-record", b'["a", 1]'),
    ):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(caching.UnsafeCacheRecordError, match="not stored as plain JSON"):
            caching.check_stored_record(tmp_path / name)
        assert (tmp_path / name).is_file()  # kept for the user to look at


def test_a_torn_record_is_removed_as_if_nothing_were_stored(tmp_path: Path) -> None:
    whole = json.dumps({"metadata": {"serializer": caching.RESULT_SERIALIZER.model_dump()}, "result": "{}"})
    for name, content in (("torn", whole.encode()[: len(whole) // 2]), ("raw", pickle.dumps({"a": 1}))):
        (tmp_path / name).write_bytes(content)
        caching.check_stored_record(tmp_path / name)  # no error: nothing of it is read
        assert not (tmp_path / name).exists()


def storage_folder() -> Path:
    """The Prefect result storage of this test session (``PREFECT_LOCAL_STORAGE_PATH``)."""
    from prefect.settings import get_current_settings

    return Path(get_current_settings().results.local_storage_path).expanduser()


def stored_results(storage: Path) -> dict[str, Any]:
    """Every stored result, by file name, after checking that it is plain JSON, no pickle.

    Besides the cached results (named by their keys) only the exception of a failed task
    may be there (named by a random id), and as a JSON message, not a pickle.
    """
    found: dict[str, Any] = {}
    for path in sorted(p for p in storage.rglob("*") if p.is_file()):
        raw = path.read_bytes()
        assert not raw.startswith(b"\x80") and b"cloudpickle" not in raw, path
        if not STORED_NAME.fullmatch(path.name):  # not a cached result: a failed task's error
            failure = json.loads(raw, parse_constant=_no_constant)
            assert set(failure) == {"__exc_type__", "message"}, path  # a task without a key persisted
            module, _, name = failure["__exc_type__"].rpartition(".")  # a user mistake, not a bug
            assert issubclass(getattr(importlib.import_module(module), name), DamwatchError), path
            continue
        record = json.loads(raw, parse_constant=_no_constant)
        assert record["metadata"]["serializer"] == caching.RESULT_SERIALIZER.model_dump(), path
        inner = record["result"].encode()
        assert not inner.startswith(b"\x80") and not inner.startswith(b"gAW"), path  # nor base64 pickle
        found[path.name] = json.loads(inner, parse_constant=_no_constant)
    return found


def _no_constant(name: str) -> None:
    raise AssertionError(f"{name} is no JSON")


@pytest.mark.flow
@pytest.mark.usefixtures("prefect_server")
def test_cached_results_are_json_and_a_planted_pickle_is_never_loaded(tmp_path: Path) -> None:
    from prefect._internal.result_records import ResultRecord

    from damwatch.synth.write import write_pairs_dataset
    from flows.fit_transform import fit_transform_flow

    # pairs of their own (seed 11): the session's other flow tests fit the default ones, and a
    # first run here must not be their cache hit
    data = SynthParams(seed=11, pairs=PairsParams(n_check=20))
    dam, pairs, _ = write_pairs_dataset(tmp_path / "data", data)
    out, tables = tmp_path / "T.json", tmp_path / "tables"
    first = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    second = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    assert (first["cached"], second["cached"]) == (False, True)
    assert second["document"] == first["document"]  # a hit returns the same document
    stored = stored_results(storage_folder())
    mine = [name for name, doc in stored.items() if doc == first["document"]]
    assert len(mine) == 1 and mine[0].startswith("transform-")

    # someone who can write the storage plants a pickle under the key
    marker = tmp_path / "code-ran"

    class Payload:
        def __reduce__(self) -> tuple[Any, tuple[Path]]:
            return (Path.touch, (marker,))

    planted = json.loads((storage_folder() / mine[0]).read_bytes())
    planted["metadata"]["serializer"] = {"type": "pickle", "picklelib": "cloudpickle"}
    planted["result"] = base64.b64encode(pickle.dumps(Payload())).decode()
    forged = json.dumps(planted).encode()
    (storage_folder() / mine[0]).write_bytes(forged)

    third = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    assert not marker.exists()  # not unpickled: the key function refused the record
    assert third["cached"] is False and third["document"] == first["document"]  # computed afresh
    # the control: Prefect alone decodes a record with the serializer the record names
    ResultRecord.deserialize(forged)
    assert marker.exists()
    (storage_folder() / mine[0]).unlink()  # leave the session's storage all JSON

    # a record torn by a writer killed mid-way is as good as none: computed afresh, stored whole
    fourth = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    whole = (storage_folder() / mine[0]).read_bytes()
    (storage_folder() / mine[0]).write_bytes(whole[: len(whole) // 3])
    fifth = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    sixth = fit_transform_flow(dam, pairs, out, tables, TransformParams(), epoch="e1")
    assert (fourth["cached"], fifth["cached"], sixth["cached"]) == (False, False, True)
    assert fifth["document"] == sixth["document"] == first["document"]
    assert json.loads((storage_folder() / mine[0]).read_bytes())["metadata"]["serializer"]


def test_a_comparison_s_producer_follows_the_clouds_contents_not_their_folder(tmp_path: Path) -> None:
    from tasks.compare import compare_producer

    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "cloud.ply").write_bytes(b"ply 1")
        (tmp_path / folder / "scan.ply").write_bytes(b"ply 2")

    def doc(folder: str, **settings: float) -> dict[str, object]:
        return {
            "cloud": str(tmp_path / folder / "cloud.ply"),
            "scan": str(tmp_path / folder / "scan.ply"),
            "settings": settings or {"voxel_m": 0.1},
        }

    assert compare_producer(doc("a")) == compare_producer(doc("b"))  # another results folder
    assert compare_producer(doc("a")) != compare_producer(doc("a", voxel_m=0.2))
    (tmp_path / "b" / "cloud.ply").write_bytes(b"ply 3")
    assert compare_producer(doc("a")) != compare_producer(doc("b"))  # another cloud
