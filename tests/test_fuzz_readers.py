"""The reader fuzzer's harness (``benchmarks/fuzz_readers.py``): its mutations and how it
classifies a worker's answers. No worker is started and no reader runs here."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def fr() -> ModuleType:
    sys.path.insert(0, str(BENCHMARKS))
    try:
        return importlib.import_module("fuzz_readers")
    finally:
        sys.path.remove(str(BENCHMARKS))


XYZ = b"".join(b"%d.000 %d.500 300.250\n" % (500_000 + k, 3_300_000 + k) for k in range(20))


def _seed(fr: ModuleType, path: Path, **kw: Any) -> Any:
    path.write_bytes(XYZ)
    ref = {"n": 20, "zero_rows": 0}
    end = XYZ.find(b"\n") + 1
    return fr.Seed(
        "clouds",
        "cloud",
        path,
        "text",
        header_end=end,
        last_line_start=fr._last_line_start(XYZ),
        ref=ref,
        **kw,
    )


def _ok(n: int, **facts: Any) -> dict[str, Any]:
    base = {"n": n, "nonfinite": 0, "zero_rows": 0, "mins": [500_000.0] * 3, "maxs": [500_019.0] * 3}
    return {"status": "ok", "facts": base | facts}


def test_mutants_are_reproducible_and_cover_every_text_mutation(fr: ModuleType, tmp_path: Path) -> None:
    seed = _seed(fr, tmp_path / "c.xyz")
    names = set()
    for case in range(200):
        a = fr.mutate(XYZ, seed, fr.case_rng(0, "c.xyz", case))
        b = fr.mutate(XYZ, seed, fr.case_rng(0, "c.xyz", case))
        assert a == b
        names.add(a[1].name)
    assert names == set(fr.mutations_for("text"))
    assert fr.mutate(XYZ, seed, fr.case_rng(1, "c.xyz", 0)) != fr.mutate(
        XYZ, seed, fr.case_rng(0, "c.xyz", 0)
    )


def test_accepted_and_the_cloud_oracle(fr: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "c.xyz"
    seed = _seed(fr, path)
    flip = fr.Mutation("flip_bytes", 3)
    assert fr.classify(_ok(20), seed, flip, path) == ("accepted", "")
    outcome, why = fr.classify(_ok(20, nonfinite=2), seed, flip, path)
    assert outcome == "accepted_wrong" and "non-finite" in why
    assert fr.classify(_ok(20, zero_rows=1), seed, flip, path)[0] == "accepted_wrong"
    # a cut before the last line must lose points; a cut inside the last number cannot be told
    assert fr.classify(_ok(20), seed, fr.Mutation("truncate", 40), path)[0] == "accepted_wrong"
    assert fr.classify(_ok(19), seed, fr.Mutation("truncate", 40), path)[0] == "accepted"
    assert fr.classify(_ok(20), seed, fr.Mutation("truncate", len(XYZ) - 2), path)[0] == "accepted"


def test_las_bounds_oracle(fr: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "c.las"
    seed = _seed(fr, path, las_bounds=([500_000.0] * 3, [500_019.0] * 3, [0.001] * 3))
    seed.kind = "las"
    flip = fr.Mutation("flip_bytes", 300)
    own = [[500_000.0] * 3, [500_019.0] * 3, [0.001] * 3]  # the case file's header, as the seed's
    assert fr.classify(_ok(20, maxs=[500_019.002] * 3, header_bounds=own), seed, flip, path)[0] == "accepted"
    wrong = fr.classify(_ok(20, maxs=[500_019.01] * 3, header_bounds=own), seed, flip, path)
    assert wrong[0] == "accepted_wrong" and "outside its own header's" in wrong[1]
    # the mutation widened the file's own bounds with its offset: inside them, outside the seed's
    widened = [[500_000.0] * 3, [500_020.0] * 3, [0.001] * 3]
    changed = fr.classify(_ok(20, maxs=[500_019.5] * 3, header_bounds=widened), seed, flip, path)
    assert changed[0] == "accepted_changed" and "outside the seed header's" in changed[1]


def test_refusals_crashes_and_hangs(fr: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "c.xyz"
    seed = _seed(fr, path)
    m = fr.Mutation("truncate", 5)

    def refused(message: str, **kw: Any) -> dict[str, Any]:
        return {"status": "refused", "type": "InputFileError", "message": message, "cause": None} | kw

    assert fr.classify(refused(f"{path}: line 3: not a number"), seed, m, path)[0] == "refused"
    assert fr.classify(refused("line 3: not a number"), seed, m, path)[0] == "refused_unnamed"
    assert fr.classify(refused(f"{path}: bad\nsecond line"), seed, m, path)[0] == "refused_multiline"
    assert fr.classify(refused(f"{path}: out of memory", memory=True), seed, m, path)[0] == "memory"
    assert fr.classify({"status": "memory", "message": ""}, seed, m, path)[0] == "memory"
    uncaught = fr.classify({"status": "uncaught", "type": "IndexError", "message": "x" * 500}, seed, m, path)
    assert uncaught[0] == "uncaught" and uncaught[1].startswith("IndexError: ") and len(uncaught[1]) == 200
    crash = {"status": "crash", "how": "signal SIGSEGV", "returncode": -11, "stderr_tail": "Fatal"}
    assert fr.classify(crash, seed, m, path) == ("crash", "worker died (signal SIGSEGV); stderr: Fatal")
    assert fr.classify({"status": "hang", "timeout_s": 10.0}, seed, m, path)[0] == "hang"


def test_thermal_image_and_gcp_oracles(fr: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "t.tif"
    m = fr.Mutation("flip_bytes", 0)
    thermal = fr.Seed("thermal", "thermal", path, "tiff")
    warm = {"n_finite": 10, "min_c": 10.0, "max_c": 30.0, "median_c": 20.0}
    assert fr.classify({"status": "ok", "facts": warm}, thermal, m, path)[0] == "accepted"
    for bad in ({"max_c": 600.0}, {"min_c": -100.0}, {"median_c": 200.0, "max_c": 300.0}, {"n_finite": 0}):
        assert fr.classify({"status": "ok", "facts": warm | bad}, thermal, m, path)[0] == "accepted_wrong"
    image = fr.Seed("images", "dji_metadata", path, "jpeg")
    meta = {"width": 128, "height": 96, "lat": 29.6, "lon": 106.5}
    assert fr.classify({"status": "ok", "facts": meta}, image, m, path)[0] == "accepted"
    assert fr.classify({"status": "ok", "facts": meta | {"height": 0}}, image, m, path)[0] == "accepted_wrong"
    assert fr.classify({"status": "ok", "facts": meta | {"lat": 95.0}}, image, m, path)[0] == "accepted_wrong"
    gcps = fr.Seed("gcps", "odm_gcp_list", path, "text")
    odm = {"n": 3, "finite": True, "pixel_outside": 0}
    assert fr.classify({"status": "ok", "facts": odm}, gcps, m, path)[0] == "accepted"
    assert (
        fr.classify({"status": "ok", "facts": odm | {"pixel_outside": 1}}, gcps, m, path)[0]
        == "accepted_wrong"
    )


def test_header_numbers_of_a_las_header_change_one_field(fr: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "c.las"
    header = bytearray(b"LASF" + bytes(223))
    header[25] = 2  # LAS 1.2
    path.write_bytes(bytes(header))
    seed = fr.Seed("clouds", "cloud", path, "las", header_end=227)
    for case in range(30):
        out, mutation = fr.MUTATORS["header_numbers"](bytes(header), fr.case_rng(0, "c.las", case), seed)
        assert len(out) == len(header) and mutation.name == "header_numbers"
        changed = [k for k in range(len(out)) if out[k] != header[k]]
        assert all(mutation.offset <= k < mutation.offset + 8 for k in changed), (mutation, changed)
