"""Two demo output folders compared, for a refactor that must change nothing: the printed
summary (times, output and Prefect home folders masked), every parquet table (row counts
and values, the write times aside), every CSV and every JSON document of the runs (times,
cache flags and folders masked).

Usage::

    python benchmarks/compare_demo_outputs.py OLD_OUT NEW_OUT OLD_SUMMARY.txt NEW_SUMMARY.txt

(each ``damwatch demo --out OUT > SUMMARY.txt`` on an empty Prefect home, one from each
commit). What differs is printed; a code hash (``inspection.json``'s ``inputs``,
``twin.json``'s ``code``) and SfM step timings are expected to.
"""

from __future__ import annotations

import difflib
import json
import re
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from damwatch import store

VOLATILE = {"seconds", "seconds_per_image", "per_image", "cached", "sfm_cached", "transform_cached"}
"""JSON keys that change from run to run: wall times and whether a result came from a cache."""


def masked(text: str, out: str) -> list[str]:
    """The summary's lines with times, the output folder and the Prefect home masked, the
    progress lines left out."""
    text = re.sub(r"\d+(\.\d+)? ?s\b", "<s>", text.replace(out, "OUT"))
    text = re.sub(r"database in \S+", "database in HOME", text)
    return [line for line in text.splitlines() if not line.startswith("✓")]


def clean(value: Any, root: str) -> Any:
    """A JSON value without its volatile keys, the output folder masked."""
    if isinstance(value, dict):
        return {k: clean(v, root) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [clean(v, root) for v in value]
    return value.replace(root, "OUT") if isinstance(value, str) else value


def runs_files(root: Path, suffix: str) -> list[Path]:
    """The runs' files (the twin and the caches left out)."""
    return [
        f
        for f in sorted(root.rglob(f"*{suffix}"))
        if ".cache" not in f.parts and f.relative_to(root).parts[0] != "twin"
    ]


def main() -> None:
    old, new = Path(sys.argv[1]), Path(sys.argv[2])
    a = masked(Path(sys.argv[3]).read_text(), str(old))
    b = masked(Path(sys.argv[4]).read_text(), str(new))
    print(f"summary: {len(a)} lines", "the same" if a == b else "DIFFER")
    print("\n".join(difflib.unified_diff(a, b, lineterm="")))
    for name in sorted(store.TABLES):
        x, y = store.read(old / "tables", name), store.read(new / "tables", name)
        cols = [c for c in x.columns if c != "written_at"]
        same = len(x) == len(y) and list(x.columns) == list(y.columns)
        if same and len(x):
            order = cols[: min(6, len(cols))]
            try:
                pd.testing.assert_frame_equal(
                    x[cols].sort_values(order).reset_index(drop=True),
                    y[cols].sort_values(order).reset_index(drop=True),
                )
            except AssertionError as exc:
                same = False
                print(name, str(exc)[:400])
        print(f"table {name}: {len(x)} / {len(y)} rows,", "the same" if same else "DIFFER")
    for suffix in (".csv", ".json"):
        files, differ = runs_files(old, suffix), 0
        for f in files:
            g = new / f.relative_to(old)
            if not g.is_file():
                differ += 1
                print("missing:", g)
            elif suffix == ".csv" and not pd.read_csv(f).equals(pd.read_csv(g)):
                differ += 1
                print("differs:", f.relative_to(old))
            elif suffix == ".json":
                x, y = clean(json.loads(f.read_text()), str(old)), clean(json.loads(g.read_text()), str(new))
                if x != y:
                    differ += 1
                    keys = (
                        sorted(k for k in set(x) | set(y) if x.get(k) != y.get(k))
                        if isinstance(x, dict)
                        else []
                    )
                    print("differs:", f.relative_to(old), keys[:12])
        print(f"{suffix} files: {len(files)} compared, {differ} differ")


if __name__ == "__main__":
    main()
