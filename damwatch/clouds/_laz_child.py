"""The LAZ decoder's child process (see :func:`damwatch.clouds.las.read_las`).

Run as ``python -c … SRC OUT_DIR VOXEL CHUNK [--abort-for-test]``: reads ``SRC`` with
:func:`damwatch.clouds.las.read_points_chunked` (``VOXEL`` metres or ``none``, ``CHUNK``
points at a time) and writes ``OUT_DIR/points.npy`` (float64, shape (n, 3)),
``OUT_DIR/colours.npy`` (uint8, shape (n, 3) or (0, 3)) and ``OUT_DIR/result.json``
(``{"n_read": n, "error": null}``, or ``{"error": {"kind": "input"|"decode",
"message": …}}`` where the file was refused or laspy/lazrs raised). If the decoder
aborts the process, the parent sees the signal instead. ``--abort-for-test`` makes the
child call :func:`os.abort` first: the tests' way to check that report.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["main"]


def main(argv: list[str]) -> int:
    """Decode one LAZ file (arguments as in the module); the exit status, 0 or 3."""
    src, out_dir, voxel, chunk = Path(argv[0]), Path(argv[1]), argv[2], int(argv[3])
    if "--abort-for-test" in argv[4:]:
        os.abort()
    from damwatch.clouds.las import one_line, read_las_header, read_points_chunked
    from damwatch.errors import InputFileError

    error: dict[str, str] | None = None
    try:
        info = read_las_header(src)
        points, colours, n_read = read_points_chunked(
            src, info, None if voxel == "none" else float(voxel), chunk
        )
    except InputFileError as exc:
        text, prefix = str(exc), f"{exc.path}: "
        error = {"kind": "input", "message": text[len(prefix) :] if text.startswith(prefix) else text}
    except (SystemExit, KeyboardInterrupt):
        raise
    except BaseException as exc:  # lazrs's PanicException is a BaseException
        error = {"kind": "decode", "message": one_line(exc)}
    if error is not None:
        (out_dir / "result.json").write_text(json.dumps({"error": error}), encoding="utf-8")
        return 3
    np.save(out_dir / "points.npy", np.ascontiguousarray(points, dtype=np.float64))
    np.save(out_dir / "colours.npy", np.ascontiguousarray(colours, dtype=np.uint8))
    (out_dir / "result.json").write_text(json.dumps({"n_read": n_read, "error": None}), encoding="utf-8")
    return 0
